"""Simulation logs as MCAP files: the writer (embeds the schemas) and the reader (validates).

This is the only module that opens MCAP files. Everything downstream gets a polars frame table
(:mod:`workbench.io.frame_table`) or batches of camera frames from here.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from workbench.errors import LogFormatError, MissingChannelError, SchemaError
from workbench.io import channels, schemas
from workbench.io.atomic import atomic_output, write_failure
from workbench.io.images import CameraBatch, compressed_image, image_descriptor
from workbench.io.metadata import SimulationInfo, encode_record

PROFILE = "workbench"
LIBRARY = "misbehaviour-workbench"
_JSON_SCHEMAS = (
    channels.SCALAR_SCHEMA,
    channels.FLAG_SCHEMA,
    channels.CONDITION_SCHEMA,
    channels.SCORE_SCHEMA,
)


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


# ---------------------------------------------------------------------------------------------
# Reading


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log as its summary describes it."""

    topic: str
    schema_name: str
    message_encoding: str
    message_count: int


class LogReader:
    """Read a simulation log. Opens with the seeking reader (uses the summary and indexes, so a
    time range or one topic is read without scanning the file); a truncated or foreign file is
    a :class:`LogFormatError`."""

    def __init__(self, path: str | Path) -> None:
        from workbench.io.log_checks import open_log

        self.path = Path(path)
        # Chunk CRCs are checked on every read: damage is reported, never copied onwards.
        self._stream, self._reader, self._summary = open_log(self.path)

    def close(self) -> None:
        self._stream.close()

    def check_chunks(self) -> None:
        """Read every chunk with its CRC checked (a summary alone does not show a damaged
        chunk: what a resume must do before it keeps a log).

        Raises:
            LogFormatError: naming the first damaged chunk.
        """
        from workbench.io.log_checks import first_damaged_chunk

        damage = first_damaged_chunk(self.path, self._stream, self._summary)
        if damage is not None:
            raise damage

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- summary --------------------------------------------------------------------------

    def topics(self) -> dict[str, TopicInfo]:
        """Every topic with its schema name and message count."""
        summary = self._summary
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        result = {}
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            result[channel.topic] = TopicInfo(
                topic=channel.topic,
                schema_name=schema.name if schema else "",
                message_encoding=channel.message_encoding,
                message_count=int(counts.get(channel_id, 0)),
            )
        return result

    def time_range(self) -> tuple[int, int]:
        """(first, last) message log time in ns."""
        stats = self._summary.statistics
        return (int(stats.message_start_time), int(stats.message_end_time)) if stats else (0, 0)

    def metadata(self) -> dict[str, dict[str, str]]:
        """All metadata records by name (a later record of the same name wins)."""
        from mcap.exceptions import McapError

        try:
            return {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}
        except (McapError, EOFError, ValueError) as error:
            raise LogFormatError(f"{self.path}: corrupt metadata ({error})") from None

    def simulation(self) -> SimulationInfo:
        """The ``simulation`` metadata record, validated."""
        record = self.metadata().get(channels.SIMULATION_METADATA)
        if record is None:
            raise SchemaError(
                f"{self.path}: no 'simulation' metadata record; expected a log written by the "
                "workbench (ingest or simulate it first)"
            )
        return SimulationInfo.from_record(record, str(self.path))

    def require(self, topic: str) -> TopicInfo:
        """The topic's info, or :class:`MissingChannelError` listing what the log has."""
        topics = self.topics()
        info = topics.get(topic)
        if info is None or info.message_count == 0:
            raise MissingChannelError(self.path, topic, list(topics))
        return info

    # -- messages -------------------------------------------------------------------------

    def iter_raw(
        self,
        topics: list[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[tuple[Any, Any, Any]]:
        """(schema, channel, message) in log-time order, without decoding."""
        try:
            yield from self._reader.iter_messages(
                topics=topics, starting_at=start_ns, ending_before=end_ns, log_time_order=True
            )
        except Exception as error:  # noqa: BLE001 - zstandard, mcap, struct raise their own
            raise self._damage(error) from None

    def _damage(self, error: Exception) -> LogFormatError:
        from workbench.io.log_checks import damage_error

        return damage_error(self.path, self._stream, self._summary, error)

    def iter_json(
        self, topic: str, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[tuple[int, dict[str, Any]]]:
        """(log_time, payload) of a JSON topic, each payload validated against its schema."""
        self._check_schema(topic)
        for schema, _channel, message in self.iter_raw([topic], start_ns, end_ns):
            yield message.log_time, self._payload(schema, topic, message)

    def _payload(self, schema: Any, topic: str, message: Any) -> dict[str, Any]:
        where = f"{self.path}: {topic} message at t={message.log_time} ns"
        try:
            payload = json.loads(message.data)
        except ValueError:
            raise SchemaError(f"{where}: not valid JSON") from None
        schemas.validate(schema.name, payload, where)
        return payload

    def read_frames_and_json(
        self, topics: list[str]
    ) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, list[dict[str, Any]]]]]:
        """Camera timestamps and every message of the JSON ``topics``, in one pass over the file
        (each chunk is decompressed once, not once per topic).

        Returns:
            ``(camera_t_ns, {topic: (t_ns, payloads)})``; camera timestamps are checked to
            strictly increase and payloads validated against their schemas.
        """
        self.require(channels.CAMERA)
        for topic in topics:
            self._check_schema(topic)
        camera: list[int] = []
        found: dict[str, tuple[list[int], list[dict[str, Any]]]] = {t: ([], []) for t in topics}
        for schema, channel, message in self.iter_raw([channels.CAMERA, *topics]):
            if channel.topic == channels.CAMERA:
                camera.append(message.log_time)
                continue
            times, payloads = found[channel.topic]
            times.append(message.log_time)
            payloads.append(self._payload(schema, channel.topic, message))
        camera_t = self._increasing(np.asarray(camera, dtype=np.int64))
        return camera_t, {t: (np.asarray(ts, dtype=np.int64), ps) for t, (ts, ps) in found.items()}

    def _check_schema(self, topic: str) -> None:
        for channel in self._summary.channels.values():
            if channel.topic != topic:
                continue
            schema = self._summary.schemas.get(channel.schema_id)
            where = f"{self.path}: {topic}"
            if (
                schema is None
                or schema.encoding != "jsonschema"
                or channel.message_encoding != "json"
            ):
                raise SchemaError(f"{where}: expected a JSON channel with a jsonschema schema")
            if schema.name not in _JSON_SCHEMAS:
                raise SchemaError(
                    f"{where}: unknown schema '{schema.name}' "
                    f"(expected one of {', '.join(_JSON_SCHEMAS)})"
                )
            schemas.check_embedded(schema.name, schema.data, where)

    def camera_times(self) -> np.ndarray:
        """Timestamps (ns) of every camera frame, in order; checks they strictly increase."""
        self.require(channels.CAMERA)
        times = np.fromiter(
            (message.log_time for _s, _c, message in self.iter_raw([channels.CAMERA])),
            dtype=np.int64,
        )
        return self._increasing(times)

    def _increasing(self, times: np.ndarray) -> np.ndarray:
        bad = np.flatnonzero(np.diff(times) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise LogFormatError(
                f"{self.path}: {channels.CAMERA}: timestamps must strictly increase; frame {i} "
                f"at {times[i]} ns follows frame {i - 1} at {times[i - 1]} ns"
            )
        return times

    def iter_camera(
        self,
        batch_size: int = 64,
        start_ns: int | None = None,
        end_ns: int | None = None,
        topic: str = channels.CAMERA,
    ) -> Iterator[CameraBatch]:
        """Camera frames in batches of JPEG bytes (decode with :meth:`CameraBatch.decode`).

        Frame indexes count from the first frame of the log even when ``start_ns`` skips some.
        """
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

        self.require(topic)
        first_index = 0
        if start_ns is not None:
            first_index = int(np.searchsorted(self.camera_times(), start_ns, side="left"))
        frames: list[int] = []
        times: list[int] = []
        jpegs: list[bytes] = []
        index = first_index
        message_cls = CompressedImage
        for schema, _channel, message in self.iter_raw([topic], start_ns, end_ns):
            if schema is None or schema.name != channels.IMAGE_SCHEMA:
                raise SchemaError(
                    f"{self.path}: {topic}: expected schema {channels.IMAGE_SCHEMA}, "
                    f"found {getattr(schema, 'name', None)}"
                )
            image = message_cls()
            try:
                image.ParseFromString(message.data)
            except Exception:  # noqa: BLE001 - protobuf raises its own DecodeError
                raise LogFormatError(
                    f"{self.path}: {topic} frame {index}: not a valid CompressedImage"
                ) from None
            frames.append(index)
            times.append(message.log_time)
            jpegs.append(image.data)
            index += 1
            if len(jpegs) == batch_size:
                yield CameraBatch(np.asarray(frames, np.int64), np.asarray(times, np.int64), jpegs)
                frames, times, jpegs = [], [], []
        if jpegs:
            yield CameraBatch(np.asarray(frames, np.int64), np.asarray(times, np.int64), jpegs)
