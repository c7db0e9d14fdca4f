"""One home per calibration rule: the alarm comparison, the windows, the threshold of a table,
shared by evaluation, viewer and monitor; and the onset flag of the evaluation."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from workbench.errors import CalibrationError
from workbench.evaluation import (
    EvaluationConfig,
    calibrated_threshold,
    evaluate_frames,
    fit_gamma_threshold,
    fit_nominal_threshold,
    is_false_alarm,
    raises_alarm,
    window_aggregates,
)
from workbench.evaluation.events import onset_mask
from workbench.monitoring import WindowMaxAlarm, alarm_series


def test_alarm_at_the_threshold_false_alarm_above_it():
    assert raises_alarm(2.0, 2.0) and not raises_alarm(1.999, 2.0)
    assert not is_false_alarm(2.0, 2.0) and is_false_alarm(2.001, 2.0)
    assert raises_alarm(np.array([1.0, 2.0, np.nan]), 2.0).tolist() == [False, True, False]


def test_monitor_and_evaluation_share_the_alarm_rule():
    t = (np.arange(4) * 250_000_000).astype(np.int64)
    scores = np.array([0.0, 2.0, 0.0, 0.0])
    assert alarm_series(t, scores, threshold=2.0).tolist() == [False, True, True, True]
    assert WindowMaxAlarm(2.0).update(0, 2.0).alarm


@pytest.mark.parametrize("aggregation", ["max", "mean"])
def test_viewer_windows_are_the_corrected_protocols_windows(aggregation):
    nominal = make_frames("nom", scores=nominal_scores(95, seed=3), role="nominal", fps=9.5)
    anomalous = make_frames("anom", scores=nominal_scores(60, seed=4), onsets=[40])
    result = evaluate_frames(
        pl.concat([nominal, anomalous]),
        EvaluationConfig(confidences=(0.9,), ttfs=(1,), aggregation=aggregation),
    )
    evaluated = result.windows.filter(pl.col("simulation") == "nom").sort("window")
    viewer = window_aggregates(
        nominal["t_ns"].to_numpy(), nominal["score:s"].to_numpy(), aggregation=aggregation
    )
    assert viewer.index.tolist() == evaluated["window"].to_list()
    assert viewer.value.tolist() == evaluated["value"].to_list()
    assert viewer.n_frames.tolist() == evaluated["n_frames"].to_list()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.one_of(st.floats(0, 5), st.just(float("nan"))), min_size=1, max_size=80))
def test_window_aggregates_by_definition(values):
    scores = np.array(values)
    t = (np.arange(scores.size) * 130_000_000).astype(np.int64)  # 7.7 frames per second
    for how, reduce in (("max", np.max), ("mean", np.mean)):
        w = window_aggregates(t, scores, aggregation=how)
        index = t // 1_000_000_000
        expected = [
            (k, reduce(scores[(index == k) & ~np.isnan(scores)]))
            for k in np.unique(index)
            if ((index == k) & ~np.isnan(scores)).any()
        ]
        assert w.index.tolist() == [k for k, _ in expected]
        assert w.value == pytest.approx([v for _, v in expected], rel=1e-12)


def test_fit_on_nominal_runs_pools_their_windows():
    runs = [((np.arange(n) * 1e8).astype(np.int64), nominal_scores(n, seed=n)) for n in (50, 73)]
    pooled = np.concatenate([window_aggregates(t, s).value for t, s in runs])
    assert fit_nominal_threshold(runs, 0.99) == fit_gamma_threshold(pooled, 0.99)


def _table(rows):
    base = {"shape": 2.0, "scale": 0.1, "n_windows": 30, "aggregation": "max"}
    return pl.DataFrame([{**base, **r} for r in rows])


def test_threshold_of_a_table_defaults_old_names_and_aggregation():
    table = _table(
        [
            {
                "scorer": "a",
                "benchmark": "b",
                "confidence": 0.9,
                "threshold": 1.0,
                "protocol": "workbench",
            },
            {
                "scorer": "a",
                "benchmark": "b",
                "confidence": 0.9,
                "threshold": 9.0,
                "protocol": "icst2024",
            },
            {
                "scorer": "a",
                "benchmark": "b",
                "confidence": 0.9,
                "threshold": 3.0,
                "protocol": "workbench",
                "aggregation": "mean",
            },
        ]
    )
    found = calibrated_threshold(table, "a", 0.9)
    assert (found.value, found.benchmark, found.protocol) == (1.0, "b", "corrected")
    assert calibrated_threshold(table, "a", 0.9, protocol="icst2024").value == 9.0
    assert calibrated_threshold(table, "a", 0.9, protocol="workbench").value == 1.0
    single = table.filter(pl.col("protocol") == "icst2024")
    assert calibrated_threshold(single, "a", 0.9).protocol is None  # nothing to choose
    two = pl.concat([table, table.with_columns(pl.lit("c").alias("benchmark"))])
    with pytest.raises(CalibrationError, match=r"benchmarks \['b', 'c'\]"):
        calibrated_threshold(two, "a", 0.9, where="results")


def test_onset_flags_of_runs_laid_end_to_end():
    off = np.array([1, 1, 0, 1, 0, 1, 1, 0], dtype=bool)
    first = np.array([1, 0, 0, 0, 0, 1, 0, 0], dtype=bool)  # runs of 5 and 3 frames
    assert np.flatnonzero(onset_mask(off)).tolist() == [3, 5]
    assert np.flatnonzero(onset_mask(off, first_of_run=first)).tolist() == [3]
