"""Writing simulation logs as MCAP files (the writer embeds the schemas).

With :mod:`workbench.io.log_reader` the only code that opens MCAP files; the split follows the
mcap library's own (``mcap.writer`` / ``mcap.reader``).
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from workbench.errors import LogFormatError, SchemaError
from workbench.io import channels, schemas
from workbench.io.atomic import atomic_output, write_failure
from workbench.io.images import compressed_image, image_descriptor
from workbench.io.metadata import SimulationInfo, encode_record

PROFILE = "workbench"
LIBRARY = "misbehaviour-workbench"


class LogWriter:
    """Write one simulation log, atomically (temporary file renamed on a clean ``close``).

    Use as a context manager; an exception inside the block leaves no file behind.

    Example:
        >>> with LogWriter(path, info) as log:          # doctest: +SKIP
        ...     log.camera(t_ns, jpeg_bytes)
        ...     log.scalar(channels.STEERING, t_ns, 0.1)
    """

    def __init__(
        self,
        path: str | Path,
        simulation: SimulationInfo | None,
        *,
        chunk_size: int = 4 * 1024 * 1024,
    ) -> None:
        from mcap.writer import CompressionType, IndexType, Writer

        self.path = Path(path)
        self._atomic = atomic_output(self.path)
        self._stream: IO[bytes] = self._atomic.__enter__()
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
        )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schema_ids: dict[tuple[str, str, bytes], int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._closed = False
        if simulation is not None:
            self.metadata(channels.SIMULATION_METADATA, simulation.to_record())

    # -- registration ---------------------------------------------------------------------

    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        if key not in self._schema_ids:
            self._schema_ids[key] = self._writer.register_schema(name, encoding, data)
        return self._schema_ids[key]

    def channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        metadata: dict[str, str] | None = None,
    ) -> int:
        """Register (once) and return the channel id of ``topic`` with any schema."""
        if topic not in self._channel_ids:
            schema_id = (
                self._schema_id(schema_name, schema_encoding, schema_data) if schema_name else 0
            )
            self._channel_ids[topic] = self._writer.register_channel(
                topic, message_encoding, schema_id, metadata or {}
            )
        return self._channel_ids[topic]

    def _json_channel(self, topic: str, schema_name: str) -> int:
        if topic in self._channel_ids:
            return self._channel_ids[topic]
        return self.channel(
            topic, schema_name, "jsonschema", schemas.schema_bytes(schema_name), "json"
        )

    def _image_channel(self, topic: str) -> int:
        if topic in self._channel_ids:
            return self._channel_ids[topic]
        _cls, descriptor = image_descriptor()
        return self.channel(topic, channels.IMAGE_SCHEMA, "protobuf", descriptor, "protobuf")

    # -- messages -------------------------------------------------------------------------

    def raw(self, channel_id: int, t_ns: int, data: bytes, publish_time: int | None = None) -> None:
        """Append an already-encoded message (used to copy source messages byte for byte)."""
        if t_ns < 0:
            raise LogFormatError(f"{self.path}: negative timestamp {t_ns} ns")
        seq = self._sequence.get(channel_id, 0)
        self._sequence[channel_id] = seq + 1
        self._writer.add_message(
            channel_id=channel_id,
            log_time=int(t_ns),
            publish_time=int(t_ns if publish_time is None else publish_time),
            data=data,
            sequence=seq,
        )

    def json(self, topic: str, schema_name: str, t_ns: int, payload: dict[str, Any]) -> None:
        """A JSON message on ``topic`` with one of the workbench schemas (validated)."""
        schemas.validate(schema_name, payload, f"{self.path}: {topic} at t={t_ns} ns")
        self.raw(self._json_channel(topic, schema_name), t_ns, json.dumps(payload).encode())

    def image(
        self, topic: str, t_ns: int, jpeg: bytes, frame_id: str = "camera_front", fmt: str = "jpeg"
    ) -> None:
        """A ``foxglove.CompressedImage`` holding ``jpeg`` as it is (never re-encoded)."""
        self.raw(self._image_channel(topic), t_ns, compressed_image(t_ns, jpeg, fmt, frame_id))

    def camera(self, t_ns: int, jpeg: bytes) -> None:
        """One front-camera frame."""
        self.image(channels.CAMERA, t_ns, jpeg)

    def scalar(self, topic: str, t_ns: int, value: float) -> None:
        """One ``workbench.Scalar`` sample (steering, throttle, speed, cte, ...)."""
        self.scalars(t_ns, {topic: value})

    def scalars(self, t_ns: int, values: Mapping[str, float]) -> None:
        """One ``workbench.Scalar`` sample on each topic of ``values``, all at ``t_ns``.

        A frame's scalar channels in one call: they are most of a log's messages, so the
        timestamp is checked once and each message goes straight to the MCAP writer.
        """
        if t_ns < 0:
            raise LogFormatError(f"{self.path}: negative timestamp {t_ns} ns")
        t = int(t_ns)
        for topic, raw_value in values.items():
            value = float(raw_value)
            if not math.isfinite(value):
                raise SchemaError(f"{self.path}: {topic} at t={t} ns: value {value} is not finite")
            channel_id = self._channel_ids.get(topic)
            if channel_id is None:
                channel_id = self._json_channel(topic, channels.SCALAR_SCHEMA)
            sequence = self._sequence.get(channel_id, 0)
            self._sequence[channel_id] = sequence + 1
            # Built by hand: the payload is valid by construction.
            self._writer.add_message(
                channel_id=channel_id,
                log_time=t,
                publish_time=t,
                data=b'{"value": %s}' % repr(value).encode(),
                sequence=sequence,
            )

    def flag(self, topic: str, t_ns: int, value: bool) -> None:
        """One ``workbench.Flag`` sample (off-track)."""
        payload = b'{"value": true}' if value else b'{"value": false}'
        self.raw(self._json_channel(topic, channels.FLAG_SCHEMA), t_ns, payload)

    def condition(self, t_ns: int, name: str, intensity: float) -> None:
        """The driving condition in force from ``t_ns`` on."""
        self.json(
            channels.CONDITION,
            channels.CONDITION_SCHEMA,
            t_ns,
            {"name": name, "intensity": float(intensity)},
        )

    def score(
        self, label: str, t_ns: int, value: float, **fields: float | int | bool | str
    ) -> None:
        """One frame's score of scorer ``label`` on ``/uncertainty/<label>``."""
        payload: dict[str, Any] = {"value": float(value)}
        for key, item in fields.items():
            payload[key] = item if isinstance(item, (bool, str, int)) else float(item)
        self.json(channels.uncertainty_topic(label), channels.SCORE_SCHEMA, t_ns, payload)

    def metadata(self, name: str, record: dict[str, Any]) -> None:
        """A metadata record (non-string values are stored as JSON text)."""
        self._writer.add_metadata(name, encode_record(record))

    # -- lifecycle ------------------------------------------------------------------------

    def close(self) -> None:
        """Finish the file (summary, indexes) and rename it into place."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        except BaseException as error:  # the summary did not fit (a full disk): no file left
            self._atomic.__exit__(type(error), error, error.__traceback__)
            raise
        self._atomic.__exit__(None, None, None)

    def abort(self) -> None:
        """Discard everything written (no file is left)."""
        if self._closed:
            return
        self._closed = True
        try:
            raise LogFormatError("aborted")
        except LogFormatError as error:
            self._atomic.__exit__(type(error), error, error.__traceback__)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self._closed = True
            # The temporary file is removed; the caller's exception propagates unchanged,
            # unless it is a full disk: then the error names the log, not a bare OSError.
            with contextlib.suppress(BaseException):
                self._atomic.__exit__(exc_type, exc, tb)
            failure = write_failure(self.path, exc) if exc is not None else None
            if failure is not None:
                raise failure from None
