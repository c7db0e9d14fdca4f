"""Udacity recordings with several sessions in one driving_log.csv (the simulator appends a
second recording: image-name timestamps step back, or jump forward by minutes), and several
recording folders in one `ingest` call. The fixture has Windows image paths with spaces."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from tests.factories import write_udacity_log
from workbench.cli.main import app
from workbench.io import read_frame_table

runner = CliRunner()


def _two_sessions(folder, offset_ms):
    """Rows 0-5 a first session, rows 6-10 a second one ``offset_ms`` away on the clock."""
    return write_udacity_log(
        folder, "uq21", 11, path_style="windows-spaces", sessions=[(6, offset_ms)], crashed=[8]
    )


def _ingest(*args: str):
    return runner.invoke(app, ["ingest", "udacity", *map(str, args), "-q"])


@pytest.mark.parametrize(
    ("offset_ms", "says"),
    [(-120_000, "119.950 s earlier"), (300_000, "by 300.1 s, more than --session-gap 10 s")],
)
def test_without_the_flag_the_error_names_the_first_line_of_the_new_session(
    tmp_path, offset_ms, says
):
    run = _two_sessions(tmp_path / "Track 1 Run", offset_ms)
    result = _ingest(run, "--out", tmp_path / "o.mcap")
    assert result.exit_code == 1, result.output
    assert "line 8: timestamp from the image file names" in result.output  # row 6 = line 8
    assert says in result.output
    assert "a second recording session seems to start at line 8" in result.output
    assert "--split-sessions" in result.output
    assert not (tmp_path / "o.mcap").exists()


@pytest.mark.parametrize("offset_ms", [-120_000, 300_000])
def test_split_sessions_writes_one_log_per_session(tmp_path, offset_ms):
    run = _two_sessions(tmp_path / "Track 1 Run", offset_ms)
    out = tmp_path / "logs"
    result = _ingest(run, "--out", out, "--split-sessions")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["Track 1 Run-1.mcap", "Track 1 Run-2.mcap"]
    first = read_frame_table(out / "Track 1 Run-1.mcap")
    second = read_frame_table(out / "Track 1 Run-2.mcap")
    assert (first.n_frames, second.n_frames) == (6, 5)
    assert (first.simulation.name, second.simulation.name) == ("Track 1 Run-1", "Track 1 Run-2")
    assert first.df["t_ns"].to_list() == [i * 50_000_000 for i in range(6)]
    assert second.df["t_ns"].to_list() == [i * 50_000_000 for i in range(5)]
    assert second.df["off_track"].to_list() == [False, False, True, False, False]
    assert second.simulation.extra["csv_lines"] == [8, 12]
    assert "from line 8" in result.output


def test_a_larger_session_gap_keeps_a_pause_in_one_log(tmp_path):
    run = _two_sessions(tmp_path / "run", 300_000)
    result = _ingest(run, "--out", tmp_path / "o.mcap", "--session-gap", "600")
    assert result.exit_code == 0, result.output
    assert read_frame_table(tmp_path / "o.mcap").n_frames == 11


def test_several_recording_folders_in_one_call(tmp_path):
    a = write_udacity_log(tmp_path / "in" / "Lake Fog", "icse20", 6, path_style="windows-spaces")
    b = write_udacity_log(tmp_path / "in" / "Lake Rain", "icse20", 4)
    out = tmp_path / "logs"
    result = _ingest(a, b, "--out", out)
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["Lake Fog.mcap", "Lake Rain.mcap"]
    assert read_frame_table(out / "Lake Rain.mcap").n_frames == 4


def test_several_recordings_refuse_name_and_same_names(tmp_path):
    a = write_udacity_log(tmp_path / "x" / "run", "icse20", 4)
    b = write_udacity_log(tmp_path / "y" / "run", "icse20", 4)
    clash = _ingest(a, b, "--out", tmp_path / "logs")
    assert clash.exit_code == 2 and "the same name" in clash.output and "run.mcap" in clash.output
    named = _ingest(a, b, "--out", tmp_path / "logs", "--name", "n")
    assert named.exit_code == 2 and "--name names one log" in named.output
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_sessions_of_several_folders_and_the_overwrite_guard(tmp_path):
    a = _two_sessions(tmp_path / "in" / "a", -120_000)
    b = write_udacity_log(tmp_path / "in" / "b", "uq21", 5)
    out = tmp_path / "logs"
    assert _ingest(a, b, "--out", out, "--split-sessions").exit_code == 0
    assert sorted(p.name for p in out.iterdir()) == ["a-1.mcap", "a-2.mcap", "b-1.mcap"]
    again = _ingest(a, b, "--out", out, "--split-sessions")
    assert again.exit_code == 2 and "pass --force" in again.output
