"""Round-3 probes of `evaluate` and its results folder (issue #33: N5, N6, N8, N19, N27)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.evaluation.test_evaluate_cli import _logs
from workbench.errors import LogFormatError
from workbench.io.tables import read_run, read_table

runner = CliRunner()


def _evaluate(logs, out: Path, *extra: str):
    return runner.invoke(app, ["evaluate", *map(str, logs), "--out", str(out), "-q", *extra])


def test_a_table_without_run_id_is_refused_once_run_json_has_one(tmp_path):
    """N5: an old writer's table (no run id) mixed into a folder of a newer run is not trusted."""
    out = tmp_path / "res"
    assert _evaluate(_logs(tmp_path), out).exit_code == 0
    table = read_table(out, "summary")
    table.write_parquet(out / "summary.parquet")  # as an older workbench wrote it: no run id
    with pytest.raises(LogFormatError) as caught:
        read_table(out, "summary")
    message = str(caught.value)
    assert str(out / "summary.parquet") in message and "no run id" in message
    assert read_run(out)["run_id"] in message
    stand_alone = tmp_path / "alone"
    stand_alone.mkdir()
    table.write_parquet(stand_alone / "summary.parquet")  # no run.json: a stand-alone table
    assert read_table(stand_alone, "summary").height == table.height


def test_re_evaluating_a_folder_does_not_keep_the_previous_report(tmp_path):
    """N6: the report carries its run id, and a new run into the folder removes the old one."""
    out = tmp_path / "res"
    first = _evaluate(_logs(tmp_path), out, "--report")
    assert first.exit_code == 0, first.output
    run_id = read_run(out)["run_id"]
    assert run_id in (out / "report.md").read_text() and run_id in (out / "report.html").read_text()
    again = _evaluate(_logs(tmp_path), out)
    assert again.exit_code == 0, again.output
    assert not (out / "report.md").exists() and not (out / "report.html").exists()
    assert not (out / "report_figures").exists()


def test_a_nominal_name_that_matches_no_input_is_an_error_naming_it(tmp_path):
    """N8: `--nominal NAME` for no input would silently evaluate every log as anomalous."""
    result = _evaluate(_logs(tmp_path), tmp_path / "res", "--nominal", "nom", "--nominal", "nmo")
    assert result.exit_code == 2, result.output
    assert "--nominal nmo matches no input" in result.output
    assert "nom, anom0, anom1" in result.output
    assert not (tmp_path / "res").exists()


def test_a_scores_only_sidecar_is_refused_saying_what_it_is(tmp_path):
    """N27: a sidecar has scores but no off-track flags: say it is a sidecar, as view does."""
    from workbench.io import LogWriter, SimulationInfo, channels

    sidecar = tmp_path / "x.scores.mcap"
    info = SimulationInfo(name="x", benchmark="bench", role="anomalous", origin="test")
    with LogWriter(sidecar, info) as log:
        log.metadata(channels.SOURCE_METADATA, {"path": "runs/x.mcap", "sha256": "0" * 64})
        log.score("a", 0, 0.1)
    result = _evaluate([*_logs(tmp_path), sidecar], tmp_path / "res")
    assert result.exit_code == 2, result.output
    assert f"{sidecar} is a scores-only sidecar of runs/x.mcap" in result.output
    assert "without --scores-only" in result.output


def test_a_log_too_short_for_a_frame_rate_is_named_with_what_to_do(tmp_path):
    """N19: the message named no log's size and advised --fps, which the corrected protocol
    does not use."""
    from tests.factories import make_simulation, write_log

    short = write_log(
        tmp_path / "short.mcap",
        make_simulation(name="short", n_frames=1, fps=10, scores={"a": [0.2]}, image_shape=(4, 4)),
    )
    result = _evaluate([*_logs(tmp_path, with_b=False), short], tmp_path / "res")
    assert result.exit_code == 1, result.output
    text = " ".join(result.output.split())
    assert "'short' (1 frame(s) over 0 s)" in text and "leave such a log out" in text
