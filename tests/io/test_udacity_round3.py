"""Round-3 probes of `ingest udacity --split-sessions` (issue #33: N4, N9, N22)."""

from __future__ import annotations

import csv

from typer.testing import CliRunner

from cli.main import app
from tests.factories import image_name, write_udacity_log
from workbench.io import read_frame_table

runner = CliRunner()


def _ingest(*args: object):
    return runner.invoke(app, ["ingest", "udacity", *map(str, args), "-q"])


def test_skipped_lines_are_all_counted_and_a_vanished_session_is_named(tmp_path):
    """N4: rows 0-5 a session, rows 6-8 a session whose images are all missing, rows 9-12 a
    third one whose last image is missing too: every missing image is counted in some log,
    and the vanished session is named."""
    run = write_udacity_log(tmp_path / "run", "uq21", 13, sessions=[(6, -120_000), (9, 300_000)])
    for row, offset in ((6, -120_000), (7, -120_000), (8, -120_000), (12, 300_000)):
        (run / "IMG" / image_name(row, "timestamped", offset)).unlink()
    out = tmp_path / "logs"
    result = _ingest(run, "--out", out, "--split-sessions", "--skip-missing-images")
    assert result.exit_code == 0, result.output
    logs = sorted(out.iterdir())
    assert [p.name for p in logs] == ["run-1.mcap", "run-2.mcap"]
    tables = [read_frame_table(p) for p in logs]
    assert [t.n_frames for t in tables] == [6, 3]
    assert sum(t.simulation.extra["skipped_images"] for t in tables) == 4
    assert "lines 8-10" in result.output and "images are all missing" in result.output


def test_a_step_back_shorter_than_a_frame_period_is_an_out_of_order_frame(tmp_path):
    """N9: a 1 ms step back of the clock is a frame out of order (named by its line), not a
    new recording session: one drive must not become many sessions."""
    run = write_udacity_log(tmp_path / "run", "uq21", 12)
    csv_path = run / "driving_log.csv"
    rows = list(csv.reader(csv_path.open()))
    center = rows[0].index("center")
    old = image_name(5, "timestamped")
    new = image_name(4, "timestamped", offset_ms=-1)  # 1 ms before the frame of line 6
    (run / "IMG" / old).rename(run / "IMG" / new)
    rows[6][center] = rows[6][center].replace(old, new)  # row 5 = line 7
    with csv_path.open("w", newline="") as handle:
        csv.writer(handle).writerows(rows)
    result = _ingest(run, "--out", tmp_path / "logs", "--split-sessions")
    assert result.exit_code == 1, result.output
    assert "line 7" in result.output and "0.001 s earlier" in result.output
    assert "out of order" in result.output and "second recording session" not in result.output
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_a_bad_image_in_a_later_session_is_found_before_any_log_is_written(tmp_path):
    """N22: every plan is checked before the first log is written."""
    run = write_udacity_log(tmp_path / "run", "uq21", 11, sessions=[(6, -120_000)])
    (run / "IMG" / image_name(9, "timestamped", -120_000)).write_bytes(b"not an image")
    out = tmp_path / "logs"
    result = _ingest(run, "--out", out, "--split-sessions")
    assert result.exit_code == 1, result.output
    assert "line 11" in result.output and "not a JPEG or PNG image" in result.output
    assert not out.exists() or not any(out.iterdir())


def test_a_folder_named_like_an_image_is_named_a_folder_not_missing(tmp_path):
    """N32: a folder IMG/NAME.jpg (an unpacked archive, a mistaken copy) read "not found"."""
    run = write_udacity_log(tmp_path / "run", "original", 6)
    name = image_name(3, "timestamped")
    (run / "IMG" / name).unlink()
    (run / "IMG" / name).mkdir()
    result = _ingest(run, "--out", tmp_path / "r.mcap")
    said = " ".join(result.output.split())
    assert result.exit_code == 1, result.output
    assert f"image '{name}': {run / 'IMG' / name} is a folder, expected an image file" in said
    assert "not found" not in said
