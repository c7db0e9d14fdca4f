"""`ingest udacity` never destroys data and names what is wrong: an output that is an input
(also through links), an existing file without --force, frames of another size, a bad --fps,
a CSV with another delimiter."""

from __future__ import annotations

import os

import cv2
import numpy as np
from typer.testing import CliRunner

from tests.factories import image_name, write_udacity_log
from workbench.cli.main import app
from workbench.io import LogReader

runner = CliRunner()


def _ingest(*args: str):
    return runner.invoke(app, ["ingest", "udacity", *map(str, args), "-q"])


def test_the_output_may_not_be_the_input_csv(tmp_path):
    run = write_udacity_log(tmp_path / "RUN", "icse20", 6)
    csv = run / "driving_log.csv"
    before = csv.read_bytes()
    for force in ((), ("--force",)):
        result = _ingest(run, "--out", csv, *force)
        assert result.exit_code == 2, result.output
        assert f"{csv}: is the input {csv}" in result.output
    assert csv.read_bytes() == before


def test_the_output_may_not_be_an_input_through_a_link(tmp_path):
    run = write_udacity_log(tmp_path / "RUN", "icse20", 6)
    image = run / "IMG" / image_name(2, "timestamped")
    before = image.read_bytes()
    symbolic, hard = tmp_path / "soft.mcap", tmp_path / "hard.mcap"
    os.symlink(run / "driving_log.csv", symbolic)
    os.link(image, hard)
    for target in (symbolic, hard):
        result = _ingest(run, "--out", target, "--force")
        assert result.exit_code == 2 and "is the input" in result.output, result.output
    assert image.read_bytes() == before and symbolic.resolve() == run / "driving_log.csv"


def test_a_file_that_is_not_a_workbench_log_is_replaced_only_with_force(tmp_path):
    run = write_udacity_log(tmp_path / "RUN", "icse20", 6)
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes")
    refused = _ingest(run, "--out", notes)
    assert refused.exit_code == 2, refused.output
    assert "exists and is not a workbench log" in refused.output and "--force" in refused.output
    assert notes.read_text() == "my notes"
    forced = _ingest(run, "--out", notes, "--force")
    assert forced.exit_code == 0 and f"replaced {notes}" in forced.output, forced.output


def test_an_existing_workbench_log_is_replaced_only_with_force_and_says_so(tmp_path):
    run = write_udacity_log(tmp_path / "RUN", "icse20", 6)
    out = tmp_path / "run.mcap"
    assert _ingest(run, "--out", out).exit_code == 0
    again = _ingest(run, "--out", out)
    assert again.exit_code == 2, again.output
    assert "exists (a workbench log of simulation 'RUN'); pass --force to replace it" in (
        again.output
    )
    forced = _ingest(run, "--out", out, "--force")
    assert forced.exit_code == 0 and f"replaced {out}: 6 frames" in forced.output


def test_a_frame_of_another_size_is_named_at_the_first_that_differs(tmp_path):
    run = write_udacity_log(tmp_path / "RUN", "icse20", 8)
    small = cv2.imencode(".png", np.zeros((32, 64, 3), np.uint8))[1].tobytes()
    (run / "IMG" / image_name(5, "timestamped")).write_bytes(small)
    result = _ingest(run, "--out", tmp_path / "o.mcap")
    assert result.exit_code == 1, result.output
    assert f"line 7: image {image_name(5, 'timestamped')} is 64x32 pixels" in result.output
    assert "frames are 32x16 (line 2" in result.output
    assert not (tmp_path / "o.mcap").exists()


def test_fps_nan_and_inf_are_clear_usage_errors(tmp_path):
    run = write_udacity_log(tmp_path / "RUN", "original", 4, names="plain")
    for value in ("nan", "inf", "-inf"):
        result = _ingest(run, "--out", tmp_path / "o.mcap", "--fps", value)
        assert result.exit_code == 2, result.output
        assert "--fps must be a finite positive number" in result.output
        assert "Traceback" not in result.output and "does not increase" not in result.output


def test_a_semicolon_csv_gets_a_delimiter_hint(tmp_path):
    run = write_udacity_log(tmp_path / "RUN", "icse20", 4)
    csv = run / "driving_log.csv"
    csv.write_text(csv.read_text().replace(",", ";"))
    result = _ingest(run, "--out", tmp_path / "o.mcap")
    assert result.exit_code == 1, result.output
    assert "line 1: the fields are separated by ';', expected commas" in result.output


def test_an_ingested_log_still_reads_back(tmp_path):
    run = write_udacity_log(tmp_path / "RUN", "icse20", 6)
    assert _ingest(run, "--out", tmp_path / "o.mcap").exit_code == 0
    with LogReader(tmp_path / "o.mcap") as log:
        assert log.simulation().extra["csv_lines"] == [2, 7]
