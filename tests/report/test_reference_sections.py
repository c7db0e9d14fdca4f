"""The report's reference rows, the run-level alarm table and the intensity medians per set of
runs (failing, failure-free), and the warm-up of the first alarm."""

from __future__ import annotations

import polars as pl
import pytest

from tests.report.test_report_sections import ALARM_FROM, RAMP_FRAMES, tables  # noqa: F401
from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.evaluation.references import REFERENCE_NAMES
from workbench.report import sections
from workbench.report import tables as rt
from workbench.report.render import build_report, to_markdown


def test_the_first_alarm_is_taken_after_the_warmup(tables):  # noqa: F811
    best = rt.best_confidence(tables["summary"])
    args = (tables["frames"], tables["windows"], tables["thresholds"], best)
    early = sections.intensity_rows(*args).row(0, named=True)
    # the ramped run alarms from frame 60 (6 s) on: with a 7 s warm-up its first alarm window
    # after it is [7, 8) s, which ends with frame 79
    late = sections.intensity_rows(*args, warmup_s=7.0).row(0, named=True)
    assert late["alarm_intensity"] == pytest.approx(79 / (RAMP_FRAMES - 1))
    assert late["alarm_intensity"] > early["alarm_intensity"]
    assert sections.intensity_rows(*args, warmup_s=ALARM_FROM / 10)["alarm_intensity"][
        0
    ] == pytest.approx(69 / (RAMP_FRAMES - 1))


def test_intensity_medians_say_over_which_runs():
    rows = pl.DataFrame(
        {
            "simulation": ["a", "b", "c", "d"],
            "condition": ["fog"] * 4,
            "method": ["m"] * 4,
            # a, b fail; c, d do not
            "failure_intensity": [0.8, 0.6, None, None],
            "alarm_intensity": [0.5, 0.3, 0.9, 0.7],
            "lead_s": [2.0, 4.0, None, None],
        }
    )
    row = sections.intensity_table(rows).row(0, named=True)
    assert (row["ramped_runs"], row["with_failure"], row["with_alarm"]) == (4, 2, 4)
    assert row["intensity_alarm_p50"] == pytest.approx(0.6)  # all four
    assert row["intensity_alarm_p50_failing"] == pytest.approx(0.4)
    assert row["intensity_alarm_p50_failure_free"] == pytest.approx(0.8)
    assert row["intensity_failure_p50"] == pytest.approx(0.7)
    assert row["lead_s_p50"] == pytest.approx(3.0)


def test_alarmed_runs_table_by_hand():
    def run(simulation, role, failures, alarmed, share, confidence=0.99):
        return {
            "protocol": "corrected",
            "scorer": "m",
            "kind": "method",
            "simulation": simulation,
            "role": role,
            "confidence": confidence,
            "failures": failures,
            "alarmed": alarmed,
            "alarmed_window_share": share,
        }

    alarms = pl.DataFrame(
        [
            run("f1", "anomalous", 0, True, 0.2),
            run("f2", "anomalous", 0, False, 0.0),
            run("f3", "anomalous", 0, True, 0.6),
            run("x1", "anomalous", 2, True, 0.1),
            run("n1", "nominal", 0, False, 0.0),
            # another level: not the method's best, left out
            run("f2", "anomalous", 0, True, 1.0, confidence=0.95),
        ]
    )
    best = pl.DataFrame({"protocol": ["corrected"], "method": ["m"], "confidence": [0.99]})
    row = sections.alarmed_runs_table(alarms, best).row(0, named=True)
    assert (row["method"], row["kind"], row["confidence"]) == ("m", "method", 0.99)
    assert row["failure_free alarmed"] == "2 of 3"
    assert row["failure_free alarm windows %"] == 20.0  # median of 0.2, 0.0, 0.6
    assert (row["failing alarmed"], row["failing alarm windows %"]) == ("1 of 1", 10.0)
    assert (row["nominal alarmed"], row["nominal alarm windows %"]) == ("0 of 1", 0.0)


def test_report_shows_the_references_and_the_alarm_table(tables):  # noqa: F811
    parts: dict[str, list[pl.DataFrame]] = {}
    for protocol in ("icst2024", "corrected"):
        config = EvaluationConfig(protocol=protocol, fps=10.0, confidences=(0.99,))
        result = evaluate_frames(tables["frames"], config, references=REFERENCE_NAMES)
        for name, df in result.tables().items():
            parts.setdefault(name, []).append(df)
    evaluated = {k: pl.concat(v, how="diagonal_relaxed") for k, v in parts.items()}
    evaluated["frames"] = result.frames
    text = to_markdown(build_report(evaluated, {"command": "test"}), "figs")
    assert "Rows of kind reference" in text and "privileged" in text
    assert "| corrected | always_anomalous | reference |" in text
    assert "## Failure-free anomalous runs with an alarm" in text
    assert "auc_roc_anomalous" in text and "auc_roc_matched" in text
    # without references (the fixture's tables), no note
    plain = to_markdown(build_report(tables, {"command": "test"}), "figs")
    assert "Rows of kind reference" not in plain
