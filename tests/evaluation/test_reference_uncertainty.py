"""The references inside the uncertainty tables: intervals, margins, operating points, held-out
false-alarm rates of the rule references and the intervals of the AUCs against anomalous and
intensity-matched negatives, on the small campaign of ``test_references``."""

from __future__ import annotations

import warnings

import numpy as np
import polars as pl
import pytest

from tests.evaluation.evaluation_factories import where
from tests.evaluation.test_references import TOP, campaign
from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.evaluation.auc_uncertainty import matched_aucs
from workbench.evaluation.hard_negatives import matched_auc
from workbench.evaluation.inference import wilson_interval
from workbench.evaluation.references import REFERENCE_NAMES
from workbench.evaluation.uncertainty import BootstrapConfig


@pytest.fixture  # function scope: mutation testing reruns each test alone (docs/testing.md)
def result():
    config = EvaluationConfig(confidences=(TOP, 0.99), ttfs=(1,))
    # by simulation: the two anomalous runs (fail, free) are the two clusters
    bootstrap = BootstrapConfig(n=200, seed=3, cluster_by="simulation")
    return evaluate_frames(campaign(), config, references=REFERENCE_NAMES, bootstrap=bootstrap)


def _one(table: pl.DataFrame, **keys) -> dict:
    rows = table.filter(where(**keys))
    assert rows.height == 1, rows
    return rows.row(0, named=True)


def test_references_get_intervals_like_methods(result):
    pooled = result.summary.filter(
        (pl.col("level") == "all") & (pl.col("averaging") == "micro") & pl.col("f3").is_not_null()
    )
    for name in REFERENCE_NAMES:
        rows = pooled.filter(pl.col("scorer") == name)
        assert rows.height > 0 and (rows["kind"] == "reference").all()
        assert rows["f3_ci_low"].null_count() == 0
        assert ((rows["f3_ci_low"] <= rows["f3"]) & (rows["f3"] <= rows["f3_ci_high"])).all()
    # always_anomalous detects every failure of any draw that holds one: recall [1, 1]
    row = _one(pooled, scorer="always_anomalous", confidence=TOP, ttf=None)
    assert (row["recall"], row["recall_ci_low"], row["recall_ci_high"]) == (1.0, 1.0, 1.0)


def test_margins_and_operating_points_hold_the_references_with_their_kind(result):
    margins = result.margins
    assert set(margins["scorer"]) == {"s", "condition_intensity", "drift_cte"}
    kinds = dict(zip(margins["scorer"], margins["kind"], strict=False))
    assert kinds == {"s": "method", "condition_intensity": "reference", "drift_cte": "reference"}
    row = _one(margins, level="all", scorer="drift_cte", confidence=TOP, ttf=None)
    f3 = {
        r["scorer"]: r["f3"]
        for r in result.summary.filter(
            where(level="all", averaging="micro", confidence=TOP, ttf=None)
        ).iter_rows(named=True)
    }
    assert row["f3_margin"] == pytest.approx(f3["drift_cte"] - f3["always_anomalous"])
    assert row["f3_margin_ci_low"] <= row["f3_margin"] <= row["f3_margin_ci_high"]
    operating = result.operating_points
    assert set(operating["scorer"]) == {"s", *REFERENCE_NAMES}
    assert operating.columns[:3] == ["protocol", "scorer", "kind"]
    assert set(operating.filter(pl.col("scorer") != "s")["kind"]) == {"reference"}


def test_rule_references_have_a_heldout_rate_with_one_nominal_run(result):
    thresholds = result.thresholds
    # one nominal run of 30 windows: nothing to hold out of a fit ...
    assert thresholds.filter(pl.col("scorer") == "s")["heldout_false_alarm_rate"].is_null().all()
    # ... but a rule is fitted on none: its rate is its rule's on every nominal window (0 of 30)
    low, high = wilson_interval(0, 30)
    for name in ("always_anomalous", "condition_intensity"):
        for row in thresholds.filter(pl.col("scorer") == name).iter_rows(named=True):
            assert row["heldout_false_alarm_rate"] == 0.0 and row["heldout_windows"] == 30
            assert row["heldout_ci_low"] == low and row["heldout_ci_high"] == pytest.approx(high)


def test_hard_negative_auc_intervals_by_enumeration(result):
    # two clusters: a replicate holds both runs once (the point estimate), 'fail' twice (its
    # items alone) or 'free' twice (no positive: undefined, dropped); with 200 draws both
    # defined cases occur, so the interval spans exactly their two AUCs.
    # window_anomalous, s, TTF 1: positive 500; fail's 16 eligible windows, 2 at ALARM before
    # the onset and 1 after (3 win over it), free's 10, 1 at ALARM.
    row = _one(result.auc, level="window_anomalous", scorer="s", ttf=1.0)
    assert row["auc_roc"] == pytest.approx(22 / 26)
    assert row["auc_roc_ci_low"] == pytest.approx(13 / 16)
    assert row["auc_roc_ci_high"] == pytest.approx(22 / 26)
    assert row["auc_pr_ci_low"] <= row["auc_pr"] <= row["auc_pr_ci_high"]
    # window_matched: the positive's intensity 0.5 matches fail's 15 windows at 0.5 (2 at
    # ALARM) and free's 9 at 0.52 (none): 22 / 24, and 13 / 15 for fail alone
    row = _one(result.auc, level="window_matched", scorer="s", ttf=1.0)
    assert row["auc_roc"] == pytest.approx(22 / 24)
    assert row["auc_roc_ci_low"] == pytest.approx(13 / 15)
    assert row["auc_roc_ci_high"] == pytest.approx(22 / 24)
    assert row["auc_pr"] is None and row["auc_pr_ci_low"] is None


def test_weighted_matched_auc_is_the_matched_auc_of_repeated_items():
    rng = np.random.default_rng(5)
    scores = rng.integers(0, 4, 30).astype(float)
    positive = np.arange(30) < 8
    intensity = rng.choice([0.1, 0.13, 0.2, 0.5], 30)
    weights = rng.integers(0, 3, (6, 30)).astype(float)
    got = matched_aucs(scores, positive, intensity, np.vstack([np.ones(30), weights]))
    assert got[0] == pytest.approx(
        matched_auc(scores[positive], intensity[positive], scores[~positive], intensity[~positive])[
            0
        ]
    )
    for w, value in zip(weights, got[1:], strict=True):
        keep = np.repeat(np.arange(30), w.astype(int))
        s, p, i = scores[keep], positive[keep], intensity[keep]
        expected = matched_auc(s[p], i[p], s[~p], i[~p])[0]
        assert (np.isnan(value) and np.isnan(expected)) or value == pytest.approx(expected)


def test_weighted_matched_auc_keeps_the_tolerance_edge_and_warns_for_no_pair():
    # |0.55 - 0.5| is 0.05 in exact arithmetic: a match, as in matched_auc
    scores, positive = np.array([2.0, 1.0]), np.array([True, False])
    intensity = np.array([0.5, 0.55])
    weights = np.array([[1.0, 1.0], [1.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a replicate without a pair is NaN, not a warning
        got = matched_aucs(scores, positive, intensity, weights)
    assert got[0] == 1.0 and np.isnan(got[1])


def test_window_auc_intervals_by_enumeration(result):
    # nominal negatives are held fixed and all lie below the positive's 500: every replicate
    # holding 'fail' (the one positive) has AUC 1, the others none
    row = _one(result.auc, level="window", scorer="s", ttf=1.0)
    assert row["auc_roc"] == 1.0
    assert (row["auc_roc_ci_low"], row["auc_roc_ci_high"]) == (1.0, 1.0)
    assert (row["auc_pr_ci_low"], row["auc_pr_ci_high"]) == (1.0, 1.0)


def test_anomalous_auc_intervals_leave_the_warmup_out_when_excluded():
    # without the warm-up windows: fail keeps 14 eligible windows (window 12 at ALARM), free 8
    # (window 5 at ALARM): 20 / 22 for both runs, 13 / 14 for fail alone
    config = EvaluationConfig(confidences=(TOP,), ttfs=(1,), exclude_warmup=True)
    bootstrap = BootstrapConfig(n=200, seed=3, cluster_by="simulation")
    auc = evaluate_frames(campaign(), config, bootstrap=bootstrap).auc
    row = _one(auc, level="window_anomalous", scorer="s", ttf=1.0)
    assert row["auc_roc"] == pytest.approx(20 / 22)
    assert row["auc_roc_ci_low"] == pytest.approx(20 / 22)
    assert row["auc_roc_ci_high"] == pytest.approx(13 / 14)
