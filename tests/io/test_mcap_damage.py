"""Damaged MCAP files: chunk CRCs are checked on every read, a broken zstd chunk names the file
and the chunk's time range, and nothing downstream copies the damage into a new file."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.factories import make_simulation, write_log
from workbench.errors import LogFormatError
from workbench.io import LogReader, read_frame_table

runner = CliRunner()

# A chunk record: opcode (1), length (8), message start and end time (8 + 8), uncompressed size
# (8), uncompressed CRC (4), compression (4-byte length + "zstd"), compressed size (8), data.
CRC_OFFSET = 1 + 8 + 8 + 8 + 8
DATA_OFFSET = CRC_OFFSET + 4 + 4 + len("zstd") + 8


def _chunks(path):
    with LogReader(path) as log:
        return sorted(log._summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def _log_with_chunks(tmp_path):
    """A log of several chunks (small chunk size), so that one in the middle can be damaged."""
    from tests.factories import make_jpeg
    from workbench.io import LogWriter, SimulationInfo
    from workbench.io import channels as ch

    path = tmp_path / "run.mcap"
    info = SimulationInfo(name="run", benchmark="b", role="anomalous", origin="test")
    with LogWriter(path, info, chunk_size=2048) as log:
        for i in range(60):
            t = i * 50_000_000
            log.camera(t, make_jpeg(i, 16, 32))
            log.scalar(ch.STEERING, t, 0.0)
            log.flag(ch.OFF_TRACK, t, False)
    assert len(_chunks(path)) >= 3
    return path


def _patch(path, offset, data):
    raw = bytearray(path.read_bytes())
    raw[offset : offset + len(data)] = data
    path.write_bytes(bytes(raw))


def test_a_chunk_whose_crc_does_not_match_is_an_error_naming_its_time_range(tmp_path):
    path = _log_with_chunks(tmp_path)
    chunk = _chunks(path)[1]
    start = chunk.chunk_start_offset + CRC_OFFSET
    crc = path.read_bytes()[start : start + 4]
    _patch(path, start, bytes(b ^ 0xFF for b in crc))
    with pytest.raises(LogFormatError) as caught:
        read_frame_table(path)
    message = str(caught.value)
    assert str(path) in message and "CRC does not match" in message
    assert f"t={chunk.message_start_time} ns to t={chunk.message_end_time} ns" in message


def test_flipped_bytes_inside_a_zstd_chunk_fail_info_and_score_naming_file_and_chunk(tmp_path):
    path = _log_with_chunks(tmp_path)
    chunk = _chunks(path)[1]
    middle = chunk.chunk_start_offset + DATA_OFFSET + 200
    _patch(path, middle, bytes(64))
    info = runner.invoke(app, ["info", str(path)])
    assert info.exit_code == 1, info.output
    assert "damaged chunk" in info.output and str(path) in info.output
    assert f"t={chunk.message_start_time} ns" in info.output and "Traceback" not in info.output
    out = tmp_path / "o"
    scored = runner.invoke(
        app, ["score", str(path), "-s", "deep_ensemble", "--out", str(out), "-q"]
    )
    assert scored.exit_code == 1 and "damaged chunk" in scored.output, scored.output
    assert not (tmp_path / "o" / "run.mcap").exists()


def test_zero_byte_log_says_empty_file(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    result = runner.invoke(app, ["info", str(empty)])
    assert result.exit_code == 1 and "empty file (0 bytes)" in result.output, result.output


def test_an_undamaged_log_reads_as_before(tmp_path):
    path = write_log(tmp_path / "ok.mcap", make_simulation(n_frames=30))
    assert read_frame_table(path).n_frames == 30


INTERNALS = ("opcode", "RecordLengthLimitExceeded", "EndOfFile", "Errno", "exceeds limit")


@pytest.mark.parametrize("keep", ["half", "all but 10", "all but 100", 30, 9])
def test_a_truncated_log_says_so_without_the_mcap_records_internals(tmp_path, keep):
    """N32 (issue #33): a cut log printed "RecordLengthLimitExceeded: unknown (opcode 0) record
    has length 7198... that exceeds limit" or "EndOfFile: "."""
    data = write_log(tmp_path / "whole.mcap", make_simulation(n_frames=40)).read_bytes()
    size = {"half": len(data) // 2, "all but 10": len(data) - 10, "all but 100": len(data) - 100}
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: size.get(keep, keep)])
    result = runner.invoke(app, ["info", str(cut)])
    said = " ".join(result.output.split())
    assert result.exit_code == 1, result.output
    assert f"{cut}: truncated MCAP log: its {cut.stat().st_size} bytes end without" in said
    assert "mcap recover" in said and not any(word in said for word in INTERNALS)


def test_a_damaged_summary_behind_an_intact_footer_is_named_without_internals(tmp_path):
    log = write_log(tmp_path / "log.mcap", make_simulation(n_frames=40))
    data = bytearray(log.read_bytes())
    # the footer record (opcode, length, summary start, ...) sits before the closing magic
    footer = len(data) - 8 - (1 + 8 + 8 + 8 + 4)
    data[footer + 9 : footer + 17] = (len(data) - 40).to_bytes(8, "little")  # summary start
    log.write_bytes(bytes(data))
    with pytest.raises(LogFormatError) as caught:
        read_frame_table(log)
    message = str(caught.value)
    assert f"{log}: corrupt MCAP log" in message and "summary section cannot be read" in message
    assert not any(word in message for word in INTERNALS)
