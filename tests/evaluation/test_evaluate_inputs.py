"""What `evaluate` refuses or warns about in its inputs: an anomalous log without the off-track
channel, NaN scores, a time to failure longer than a log; and how it prints confidences."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from tests.evaluation.test_evaluate_cli import _logs
from tests.factories import make_simulation, write_log
from workbench.cli.main import app

runner = CliRunner()


def _evaluate(logs, out: Path, *extra: str):
    return runner.invoke(app, ["evaluate", *map(str, logs), "--out", str(out), "-q", *extra])


def _anomalous(tmp_path: Path, name: str, a: np.ndarray, **simulation) -> Path:
    """A 10 s anomalous log (failure at frame 70) with scores ``a`` and random ``b``."""
    rng = np.random.default_rng(3)
    return write_log(
        tmp_path / f"{name}.mcap",
        make_simulation(
            name=name,
            n_frames=100,
            fps=10,
            onsets=[70],
            scores={"a": a, "b": rng.gamma(4, 0.5, 100)},
            image_shape=(4, 4),
            **simulation,
        ),
    )


def _anomalous_without_off_track(tmp_path: Path) -> Path:
    a = np.random.default_rng(4).gamma(4, 0.25, 100)
    return _anomalous(tmp_path, "blind", a, off_track_channel=False)


def test_an_anomalous_log_without_off_track_is_an_error_naming_it(tmp_path):
    logs = [*_logs(tmp_path), _anomalous_without_off_track(tmp_path)]
    result = _evaluate(logs, tmp_path / "res")
    assert result.exit_code == 1, result.output
    assert f"{tmp_path / 'blind.mcap'}: no messages on topic '/track/off_track'" in result.output
    assert "anomalous simulation 'blind' records no failures" in result.output
    assert not (tmp_path / "res").exists()


def test_a_nominal_log_without_off_track_is_evaluated_with_a_warning(tmp_path):
    logs = [*_logs(tmp_path), _anomalous_without_off_track(tmp_path)]
    result = _evaluate(logs, tmp_path / "res", "--nominal", "nom", "--nominal", "blind")
    assert result.exit_code == 0, result.output
    assert "warning:" in result.output and "nominal simulation 'blind' has no" in result.output
    assert "failure-free" in result.output


def test_info_and_view_say_no_off_track_channel_not_zero_failures(tmp_path):
    log = _anomalous_without_off_track(tmp_path)
    info = runner.invoke(app, ["info", str(log)])
    assert info.exit_code == 0, info.output
    assert "no off-track channel" in info.output and "0 failures" not in info.output
    [summary] = json.loads(runner.invoke(app, ["info", str(log), "--json"]).output)
    assert summary["failures"] is None
    view = runner.invoke(app, ["view", str(log), "--save", str(tmp_path / "v.rrd"), "-q"])
    assert view.exit_code == 0, view.output
    assert "no off-track channel" in view.output and "0 failures" not in view.output


def _with_nan(tmp_path: Path, frames=(5, 9, 40)) -> Path:
    a = np.random.default_rng(4).gamma(4, 0.25, 100) + np.where(np.arange(100) > 55, 5.0, 0.0)
    a[list(frames)] = np.nan
    return _anomalous(tmp_path, "nanny", a, off_track_frames=5)


def test_a_nan_score_is_refused_naming_log_scorer_and_frame(tmp_path):
    logs = [*_logs(tmp_path), _with_nan(tmp_path)]
    result = _evaluate(logs, tmp_path / "res")
    assert result.exit_code == 1, result.output
    assert f"{tmp_path / 'nanny.mcap'}: scorer 'a': frame 5 has a NaN score" in result.output
    assert "3 frame(s) in all" in result.output and "--drop-nan" in result.output


def test_drop_nan_evaluates_without_them_and_counts_them(tmp_path):
    logs = [*_logs(tmp_path), _with_nan(tmp_path)]
    result = _evaluate(logs, tmp_path / "res", "--drop-nan")
    assert result.exit_code == 0, result.output
    assert "scorer 'a': dropped 3 frame(s) with a NaN score" in result.output
    run = json.loads((tmp_path / "res" / "run.json").read_text())
    [entry] = [i for i in run["inputs"] if i["simulation"] == "nanny"]
    assert entry["dropped_nan"] == {"a": 3}


def test_a_ttf_longer_than_a_log_warns(tmp_path):
    result = _evaluate(_logs(tmp_path), tmp_path / "res", "--ttf", "1,30")
    assert result.exit_code == 0, result.output
    assert "--ttf 30 s is longer than simulation 'anom0' (9.90 s)" in result.output


def test_the_summary_table_prints_confidences_with_every_digit(tmp_path):
    # without the references, whose recall of 1 would print as 1.000 beside the confidence
    args = ("--confidence", "0.99999", "--no-references")
    result = _evaluate(_logs(tmp_path), tmp_path / "res", *args)
    assert result.exit_code == 0, result.output
    table = result.output.split("best confidence", 1)[1]
    assert "0.99999" in table and "1.000" not in table, table
