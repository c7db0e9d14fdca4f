"""Reading simulation logs as MCAP files: the reader (validates against the schemas) and the
diagnosis of a file that is not a finished log (missing, cut short, damaged: which chunk).

With :mod:`workbench.io.log_writer` the only code that opens MCAP files. Everything downstream
gets a polars frame table (:mod:`workbench.io.frame_table`) or batches of camera frames from
here.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from workbench.errors import LogFormatError, MissingChannelError, SchemaError, no_such
from workbench.io import channels, schemas
from workbench.io.images import CameraBatch
from workbench.io.metadata import SimulationInfo

# ---------------------------------------------------------------------------------------------
# Is it a finished log, and where is it damaged


MAGIC = b"\x89MCAP0\r\n"  # an MCAP file starts and ends with it


def open_log(path: Path) -> tuple[IO[bytes], Any, Any]:
    """Open ``path`` as a finished MCAP log: ``(stream, seeking reader, summary)``.

    Raises:
        LogFormatError: missing (or a symbolic link loop), a folder, unreadable, empty, not
            MCAP, cut short (no footer: a recording or a copy that did not finish), with a
            damaged summary, or without one; the message says which, never the MCAP
            library's record internals.
    """
    from mcap.reader import make_reader

    if not path.exists():
        raise LogFormatError(no_such(path))
    if path.is_dir():
        raise LogFormatError(f"{path}: is a folder, expected an .mcap file")
    try:
        stream = open(path, "rb")  # noqa: SIM115 - the caller closes it
    except OSError as error:
        raise LogFormatError(f"{path}: cannot read ({error.strerror})") from None
    try:
        head = stream.read(8)
        if not head:
            raise LogFormatError(f"{path}: empty file (0 bytes), expected an MCAP log")
        if head != MAGIC:
            raise LogFormatError(f"{path}: not an MCAP file (bad magic {head!r})")
        _check_end(path, stream)
        stream.seek(0)
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
    except LogFormatError:
        stream.close()
        raise
    except Exception:
        stream.close()
        raise LogFormatError(
            f"{path}: corrupt MCAP log: it ends as a finished log does, but its summary "
            "section cannot be read; restore it from a copy or record it again"
        ) from None
    if summary is None:
        stream.close()
        raise LogFormatError(
            f"{path}: MCAP without a summary section (truncated or written without "
            "indexes); expected a finished log"
        )
    return stream, reader, summary


def _check_end(path: Path, stream: IO[bytes]) -> None:
    """A finished MCAP file ends with the magic bytes after its footer; a cut one does not."""
    size = os.fstat(stream.fileno()).st_size
    stream.seek(max(0, size - len(MAGIC)))
    if size < 2 * len(MAGIC) or stream.read(len(MAGIC)) != MAGIC:
        raise LogFormatError(
            f"{path}: truncated MCAP log: its {size} bytes end without the MCAP footer (the "
            "recording or a copy of it was cut short); record it again, or recover the "
            "messages before the cut with `mcap recover`"
        )


def damage_error(path: Path, stream: IO[bytes], summary: Any, error: Exception) -> LogFormatError:
    """The error of a failed read of ``path``, naming its first damaged chunk (byte offset and
    the time range of its messages) and what is wrong with it.

    Every chunk is read again with its CRC checked, which only happens after a failure.
    """
    found = first_damaged_chunk(path, stream, summary)
    if found is not None:
        return found
    return LogFormatError(f"{path}: corrupt MCAP data ({type(error).__name__}: {error})")


def first_damaged_chunk(path: Path, stream: IO[bytes], summary: Any) -> LogFormatError | None:
    """The error naming the first chunk of ``path`` whose data does not decompress or whose
    CRC does not match, or None when every chunk is intact."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        try:
            stream.seek(index.chunk_start_offset + 1 + 8)  # past the opcode and record length
            breakup_chunk(Chunk.read(ReadDataStream(stream)), validate_crc=True)
        except Exception as damage:
            start, end = index.message_start_time, index.message_end_time
            return LogFormatError(
                f"{path}: damaged chunk at byte {index.chunk_start_offset} holding the messages "
                f"from t={start} ns to t={end} ns ({start / 1e9:.3f} s to {end / 1e9:.3f} s): "
                f"{_what_is_wrong(damage)}; the file is corrupt (restore it from a copy or "
                "record it again)"
            )
    return None


def _what_is_wrong(error: Exception) -> str:
    from mcap.stream_reader import CRCValidationError

    if isinstance(error, CRCValidationError):
        return "its CRC does not match its contents"
    if type(error).__name__ == "ZstdError":
        return f"its zstd data cannot be decompressed ({error})"
    return f"{type(error).__name__}: {error}"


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
        except Exception as error:
            raise self._damage(error) from None

    def _damage(self, error: Exception) -> LogFormatError:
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
            if schema.name not in channels.JSON_SCHEMAS:
                raise SchemaError(
                    f"{where}: unknown schema '{schema.name}' "
                    f"(expected one of {', '.join(channels.JSON_SCHEMAS)})"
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
            except Exception:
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


def describe_log(path: str | Path) -> str | None:
    """``"a workbench log of simulation 'x'"`` when ``path`` is one, else None (what the
    overwrite guard, :func:`workbench.io.atomic.guard_overwrite`, tells the user)."""
    try:
        with LogReader(path) as log:
            return f"a workbench log of simulation '{log.simulation().name}'"
    except (LogFormatError, OSError):
        return None
