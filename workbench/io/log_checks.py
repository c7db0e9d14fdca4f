"""Checks of log files beyond reading them: which chunk of a damaged log is broken, and what an
existing file is before an output replaces it."""

from __future__ import annotations

from pathlib import Path
from typing import IO, Any

from workbench.errors import LogFormatError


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
        except Exception as damage:  # noqa: BLE001 - zstandard, mcap and struct raise their own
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


def describe_log(path: str | Path) -> str | None:
    """``"a workbench log of simulation 'x'"`` when ``path`` is one, else None (what the
    overwrite guard, :func:`workbench.io.atomic.guard_overwrite`, tells the user)."""
    from workbench.io.mcap_log import LogReader

    try:
        with LogReader(path) as log:
            return f"a workbench log of simulation '{log.simulation().name}'"
    except (LogFormatError, OSError):
        return None
