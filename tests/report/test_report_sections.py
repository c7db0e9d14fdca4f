"""Report sections per condition, per intensity of ramped runs and of fail-safe studies."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from tests.report.test_report import _frames as plain_frames
from workbench.cli.main import app
from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.evaluation.protocols import get_protocol
from workbench.evaluation.summary import micro_by
from workbench.io.tables import write_results
from workbench.report import sections
from workbench.report import tables as rt
from workbench.report.render import build_report, to_markdown

FPS = 10.0
RAMP_FRAMES = 120
ALARM_FROM, ONSET = 60, 90  # the ramped run's score jumps at frame 60; it leaves the road at 90


def _frames(name, score, role, condition, intensity, onsets=()):
    """test_report's frames with a logged condition and its intensity per frame."""
    return plain_frames(name, {"x": score}, role=role, onsets=onsets, fps=FPS).with_columns(
        pl.lit(condition).alias("condition"),
        pl.Series("condition_intensity", np.asarray(intensity, dtype=np.float64)),
    )


@pytest.fixture(scope="module")
def tables():
    rng = np.random.default_rng(1)
    ramp_score = rng.gamma(4, 0.25, RAMP_FRAMES)
    ramp_score[ALARM_FROM:] += 50.0
    fixed_score = rng.gamma(4, 0.25, 100)
    fixed_score[50:] += 50.0
    frames = pl.concat(
        [
            _frames("nom", rng.gamma(4, 0.25, 300), "nominal", "nominal", np.zeros(300)),
            _frames(
                "ramp-fog", ramp_score, "anomalous", "fog",
                np.arange(RAMP_FRAMES) / (RAMP_FRAMES - 1), onsets=[ONSET],
            ),
            _frames("fixed-snow", fixed_score, "anomalous", "snow", np.full(100, 0.5), [80]),
        ]
    )  # fmt: skip
    parts: dict[str, list[pl.DataFrame]] = {}
    for protocol in ("icst2024", "corrected"):
        config = EvaluationConfig(protocol=protocol, fps=FPS, confidences=(0.99,))
        result = evaluate_frames(frames, config)
        for name, df in result.tables().items():
            parts.setdefault(name, []).append(df)
    out = {k: pl.concat(v, how="diagonal_relaxed") for k, v in parts.items()}
    out["frames"] = result.frames
    return out


def test_evaluation_keeps_the_condition_columns(tables):
    assert {"condition", "condition_intensity"} <= set(tables["frames"].columns)


def test_micro_by_benchmark_reproduces_the_benchmark_rows(tables):
    """Grouping the per-simulation rows by their own benchmark gives the summary's micro rows
    of that benchmark, for each protocol (the nominal windows counted once)."""
    summary = tables["summary"]
    for protocol in ("icst2024", "corrected"):
        own = summary.filter(pl.col("protocol") == protocol)
        per_sim = own.filter(pl.col("level") == "simulation").with_columns(
            pl.col("benchmark").alias("group")
        )
        mine = micro_by(per_sim, "group", get_protocol(protocol))
        theirs = own.filter((pl.col("level") == "benchmark") & (pl.col("averaging") == "micro"))
        keys = ["scorer", "confidence", "ttf"]
        joined = mine.join(theirs, on=keys, nulls_equal=True, suffix="_b")
        assert joined.height == theirs.height == mine.height
        for metric in ("precision", "recall", "f3", "fpr"):
            a, b = joined[metric].to_numpy(), joined[f"{metric}_b"].to_numpy()
            np.testing.assert_allclose(a.astype(float), b.astype(float), rtol=1e-12)


def test_grouped_table_per_condition(tables):
    best = rt.best_confidence(tables["summary"])
    groups = sections.simulation_conditions(tables["frames"])
    table = sections.grouped_table(tables["summary"], groups, best, "condition")
    corrected = table.filter(pl.col("protocol") == "corrected")
    assert sorted(corrected["condition"].to_list()) == ["fog", "snow"]
    assert corrected["runs"].to_list() == [1, 1]
    assert corrected["failures"].to_list() == [1, 1]
    # each failure is preceded by at least 2 s of alarms: detected at every TTF
    assert corrected["Re"].to_list() == [100.0, 100.0]


def test_intensity_at_first_alarm_and_failure(tables):
    best = rt.best_confidence(tables["summary"])
    rows = sections.intensity_rows(tables["frames"], tables["windows"], tables["thresholds"], best)
    assert rows["simulation"].to_list() == ["ramp-fog"]  # the fixed run is not ramped
    row = rows.row(0, named=True)
    windows = tables["windows"].filter(
        (pl.col("protocol") == "corrected") & (pl.col("simulation") == "ramp-fog")
    )
    # the first alarm is raised at the end of the window holding frame 60
    alarm_end = windows.filter(
        (pl.col("first_frame") <= ALARM_FROM) & (pl.col("last_frame") >= ALARM_FROM)
    )["last_frame"].min()
    assert row["alarm_intensity"] == pytest.approx(alarm_end / (RAMP_FRAMES - 1))
    assert row["failure_intensity"] == pytest.approx(ONSET / (RAMP_FRAMES - 1))
    assert row["lead_s"] == pytest.approx((ONSET - alarm_end) / FPS)
    summary = sections.intensity_table(rows).row(0, named=True)
    assert summary["ramped_runs"] == summary["alarm_before_failure"] == 1


def _study(mode: str, fallback: str | None = None) -> dict:
    return {
        "summary": {
            "mode": mode, "fallback": fallback, "calibration_method": "gamma",
            "confidence": 0.999, "failures_without": 4, "failures_with": 1, "prevented": 3,
            "caused": 0, "prevented_fraction": 0.75, "nominal_km": 1.5,
            "nominal_interventions": 1, "nominal_interventions_per_km": 1 / 1.5,
            "autonomy_ratio_anomalous": 0.5, "autonomy_ratio_nominal": 0.99, "stranded": 0,
            "lead_time_s": {"p10": 1.0, "p50": 2.0, "p90": 3.0, "unwarned": 1},
            "time_to_safe_s": {"p50": 1.2, "max": 2.0}, "alpha": 0.001,
            "held_out_nominal_windows": 100, "nominal_false_alarm_rate": 0.01,
        },
        "runs": [],
    }  # fmt: skip


def test_report_has_the_sections(tables):
    report = build_report(
        tables, {"command": "test"}, failsafe=[_study("handover", "expert")["summary"]]
    )
    text = to_markdown(report, "figs")
    assert "## Results per condition" in text
    assert "## Intensity at the first failure and the first alarm (ramped runs)" in text
    assert "intensity" in report.figures()
    assert (
        "| handover expert, privileged (ground truth) | gamma 0.999 | 4 | 1 | 3 (75 %) | 0 | 1.50"
        " | 1 (0.67) |" in text
    )
    # the cost table reads a summary from before the outcome split, with dashes where it has
    # no figure
    assert (
        "| handover expert, privileged (ground truth), monitor gamma 0.999 | 3 of 4 (75 %) |"
        in text
    )
    assert "failsafe_cost" in report.figures()


def test_report_without_condition_columns_leaves_the_sections_out(tables):
    plain = {**tables, "frames": tables["frames"].drop("condition", "condition_intensity")}
    text = to_markdown(build_report(plain, {"command": "test"}), "figs")
    assert "Results per condition" not in text and "Fail-safe studies" not in text


def test_report_cli_failsafe_option(tables, tmp_path):
    results = tmp_path / "results"
    write_results(results, tables, {"command": "test", "config": {}})
    good = tmp_path / "slow.json"
    good.write_text(json.dumps(_study("slow")))
    runner = CliRunner()
    ok = runner.invoke(app, ["report", str(results), "--failsafe", str(good), "--quiet"])
    assert ok.exit_code == 0, ok.output
    assert "| slow | gamma 0.999 |" in (results / "report.md").read_text()
    bad = tmp_path / "bad.json"
    bad.write_text('{"runs": []}')
    failed = runner.invoke(app, ["report", str(results), "--failsafe", str(bad), "--quiet"])
    assert failed.exit_code != 0
    assert "bad.json" in failed.output and "study failsafe --json" in failed.output


def test_a_new_report_removes_the_figures_it_no_longer_draws(tables, tmp_path):
    results = tmp_path / "results"
    write_results(results, tables, {"command": "test", "config": {}})
    stale = results / "report_figures" / "timeline_999.png"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old")
    other = results / "report_figures" / "notes.txt"
    other.write_text("kept")
    result = CliRunner().invoke(app, ["report", str(results), "--quiet"])
    assert result.exit_code == 0, result.output
    assert not stale.exists() and other.exists()
    assert (results / "report_figures" / "intensity.png").exists()
