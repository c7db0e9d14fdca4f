"""Checks of log files beyond reading them: that a file is a finished MCAP log (and why not:
missing, cut short, damaged), which chunk of a damaged log is broken, and what an existing file
is before an output replaces it."""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO, Any

from workbench.errors import LogFormatError, no_such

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
    except Exception:  # noqa: BLE001 - mcap, struct and zstandard raise their own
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
