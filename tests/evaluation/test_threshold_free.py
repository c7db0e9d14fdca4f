"""AUC-ROC and AUC-PR of an evaluation by hand: the window level (detection windows against
nominal windows) and the frame level (frames before an onset against the others)."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from tests.evaluation.evaluation_factories import (
    make_frames,
    nominal_scores,
    two_benchmark_campaign,
    where,
)
from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.evaluation.auc_uncertainty import AUC_INTERVALS
from workbench.evaluation.threshold_free import AUC_SCHEMA, frame_positives


# function scope, not module: mutation testing credits a function to the tests that call it,
# and a module fixture calls it in the first of them only
@pytest.fixture
def auc() -> pl.DataFrame:
    # two confidence levels: the window level reads the failures of the first one only
    config = EvaluationConfig(confidences=(0.99999, 0.9999), ttfs=(1, 2))
    return evaluate_frames(two_benchmark_campaign(), config, compare=False).auc


def _row(auc, level, benchmark, ttf, simulation=None):
    rows = auc.filter(
        where(level=level, scorer="s", benchmark=benchmark, ttf=ttf, simulation=simulation)
    )
    assert rows.height == 1, rows
    return rows.row(0, named=True)


def test_window_aucs_by_hand(auc):
    # x, TTF 1: positives 1000 (x1's first failure) and 0 (its second); negatives: the 30
    # nominal windows of nom-x, all distinct and in (0, 1000). ROC: 1/2. PR: (0, 1), (1/2, 1),
    # then 30 negatives at recall 1/2 down to precision 1/31, then (1, 2/32)
    x1 = _row(auc, "window", "x", 1.0)
    assert (x1["n_positive"], x1["n_negative"], x1["simulation"]) == (2, 30, None)
    assert x1["auc_roc"] == pytest.approx(0.5)
    assert x1["auc_pr"] == pytest.approx(0.5 + 0.5 * (1 / 31 + 2 / 32) / 2)
    # x, TTF 2: both positives are 0, below every negative
    x2 = _row(auc, "window", "x", 2.0)
    assert (x2["auc_roc"], x2["auc_pr"]) == (0.0, pytest.approx((0 + 2 / 32) / 2))
    # y: one positive at 1000 above all 30 negatives
    y = _row(auc, "window", "y", 1.0)
    assert (y["n_positive"], y["n_negative"], y["auc_roc"], y["auc_pr"]) == (1, 30, 1.0, 1.0)


def test_frame_aucs_by_hand(auc):
    # x1, TTF 1 (span 10 frames at 10 fps): positives are frames 40..50 and 140..150 (22):
    # ten at 1000, twelve at 0; negatives (178): ten at 1000 (frames 0..9), 168 at 0.
    # Pairs won (ties 1/2): 10 * (168 + 10/2) + 12 * (168/2)
    row = _row(auc, "frame", "x", 1.0, "x1")
    assert (row["n_positive"], row["n_negative"]) == (22, 178)
    assert row["auc_roc"] == pytest.approx((10 * 173 + 12 * 84) / (22 * 178))
    # TTF 2 (span 20): positives 30..50 and 130..150 (42: ten at 1000), negatives 158
    row = _row(auc, "frame", "x", 2.0, "x1")
    assert (row["n_positive"], row["n_negative"]) == (42, 158)
    assert row["auc_roc"] == pytest.approx((10 * (148 + 5) + 32 * 74) / (42 * 158))
    # y1, TTF 1: positives 40..50 (ten at 1000, frame 50 at 0), negatives: 30..39 at 1000
    row = _row(auc, "frame", "y", 1.0, "y1")
    assert (row["n_positive"], row["n_negative"]) == (11, 89)
    assert row["auc_roc"] == pytest.approx((10 * (79 + 5) + 1 * 79 / 2) / (11 * 89))
    # x2 has no failure: no positive frame, no AUC
    row = _row(auc, "frame", "x", 1.0, "x2")
    assert (row["n_positive"], row["n_negative"]) == (0, 100)
    assert math.isnan(row["auc_roc"]) and math.isnan(row["auc_pr"])


def _auc_schema() -> dict[str, pl.DataType]:
    """The columns of the auc table: AUC_SCHEMA with ``kind`` after ``scorer``, the protocol
    and the intervals."""
    names = list(AUC_SCHEMA)
    at = names.index("scorer") + 1
    columns = [*names[:at], "kind", *names[at:]]
    intervals = {c: pl.Float64 for c in AUC_INTERVALS}
    schema = {c: AUC_SCHEMA.get(c, pl.String) for c in columns}
    return {**schema, "protocol": pl.String, **intervals}


def test_auc_table_has_one_row_per_level_benchmark_ttf_and_simulation(auc):
    assert auc.columns == list(_auc_schema())
    assert auc["protocol"].unique().to_list() == ["corrected"]
    # (benchmarks + the pooled "all") x TTFs
    assert auc.filter(pl.col("level") == "window").height == 3 * 2
    assert auc.filter(pl.col("level") == "window_anomalous").height == 3 * 2
    assert auc.filter(pl.col("level") == "frame").height == 3 * 2  # anomalous runs x TTFs
    assert auc["scorer"].unique().to_list() == ["s"]


def test_frame_positives_by_hand():
    off = np.array([0, 0, 0, 0, 1, 1, 0, 0, 1], dtype=bool)
    # span 1: frames i on track with i + 1 off track are 3 and 7: positives [3, 4] and [7, 8]
    assert np.flatnonzero(frame_positives(off, 1)).tolist() == [3, 4, 7, 8]
    # span 2: i = 2, 3 (frame 5 is off track too) and 6: [2, 4], [3, 5], [6, 8]
    assert np.flatnonzero(frame_positives(off, 2)).tolist() == [2, 3, 4, 5, 6, 7, 8]
    # span 0: no frame is on and off track at once
    assert not frame_positives(off, 0).any()
    # span 8: frame 0 is on track, frame 8 off: every frame within 8 of frame 0; span 9: none
    assert frame_positives(off, 8).all()
    assert not frame_positives(off, 9).any()


def test_auc_table_keeps_its_schema_without_an_anomalous_run():
    # nominal runs only: no failure and no anomalous frame, so no row; the columns and their
    # types stay those of AUC_SCHEMA (whole-second TTFs included: ttf is Float64)
    frames = make_frames("nom", scores=nominal_scores(300), role="nominal")
    auc = evaluate_frames(frames, EvaluationConfig(ttfs=(1, 2))).auc
    assert auc.height == 0
    assert auc.schema == pl.Schema(_auc_schema())


def test_window_rows_are_ordered_by_scorer_benchmark_and_ttf():
    frames = two_benchmark_campaign().with_columns((pl.col("score:s") * 2).alias("score:r"))
    config = EvaluationConfig(confidences=(0.99999,), ttfs=(1, 2))
    auc = evaluate_frames(frames, config, compare=False).auc
    rows = auc.filter(pl.col("level") == "window").select("scorer", "benchmark", "ttf").rows()
    assert rows == [(s, b, t) for s in ("r", "s") for b in ("all", "x", "y") for t in (1.0, 2.0)]


def test_pooled_rows_by_hand(auc):
    # every benchmark pooled. window, TTF 1: positives 1000, 0 (x1) and 1000 (y1) against the
    # 60 nominal windows of nom-x and nom-y, all in (0, 1000): (60 + 0 + 60) / (3 * 60)
    row = _row(auc, "window", "all", 1.0)
    assert (row["n_positive"], row["n_negative"]) == (3, 60)
    assert row["auc_roc"] == pytest.approx(2 / 3)
    # TTF 2: x1's two positives are 0, y1's 1000 (detected at TTF 2 too)
    assert _row(auc, "window", "all", 2.0)["auc_roc"] == pytest.approx(1 / 3)
    # window_anomalous, TTF 1: the same positives against the 28 eligible anomalous windows
    # (x1: 12, one at 1000; x2: 10 and y1: 6, all 0). A positive at 1000 wins 27 and ties 1,
    # the one at 0 ties 27: (2 * 27.5 + 13.5) / (3 * 28)
    row = _row(auc, "window_anomalous", "all", 1.0)
    assert (row["n_positive"], row["n_negative"]) == (3, 28)
    assert row["auc_roc"] == pytest.approx((2 * 27.5 + 13.5) / 84)


def test_pooled_rows_get_the_bootstrap_interval_of_their_simulations():
    from workbench.evaluation.uncertainty import BootstrapConfig

    config = EvaluationConfig(confidences=(0.99999,), ttfs=(1, 2))
    draws = BootstrapConfig(n=400, seed=0, cluster_by="simulation")
    auc = evaluate_frames(two_benchmark_campaign(), config, compare=False, bootstrap=draws).auc
    # window, TTF 1: with weights w of the drawn runs, AUC = (w_x1 + w_y1) / (2 w_x1 + w_y1):
    # 1/2 when y1 is not drawn, 1 when x1 is not, each in 7 of 27 draws of three runs
    row = _row(auc, "window", "all", 1.0)
    assert (row["auc_roc_ci_low"], row["auc_roc_ci_high"]) == (0.5, 1.0)
    # TTF 2: AUC = w_y1 / (2 w_x1 + w_y1), from 0 (no y1) to 1 (no x1)
    row = _row(auc, "window", "all", 2.0)
    assert (row["auc_roc_ci_low"], row["auc_roc_ci_high"]) == (0.0, 1.0)


def test_one_benchmark_has_no_pooled_row():
    frames = two_benchmark_campaign().filter(pl.col("benchmark") == "x")
    auc = evaluate_frames(frames, EvaluationConfig(ttfs=(1, 2)), compare=False).auc
    assert auc["benchmark"].unique().to_list() == ["x"]


def test_a_benchmark_named_all_is_not_pooled_over():
    frames = two_benchmark_campaign().with_columns(pl.col("benchmark").replace({"y": "all"}))
    auc = evaluate_frames(frames, EvaluationConfig(ttfs=(1,)), compare=False).auc
    window = auc.filter(pl.col("level") == "window")
    assert sorted(window["benchmark"].to_list()) == ["all", "x"]
    assert window.filter(pl.col("benchmark") == "all")["n_positive"].to_list() == [1]  # y1's


def test_pooled_matched_rows_pair_across_benchmarks():
    from workbench.evaluation.uncertainty import BootstrapConfig

    # one intensity everywhere: every (positive, negative) pair matches, so the matched AUC is
    # the anomalous-negative one, (2 * 27.5 + 13.5) / 84 at TTF 1 (test_pooled_rows_by_hand)
    frames = two_benchmark_campaign().with_columns(
        pl.when(pl.col("role") == "nominal").then(0.0).otherwise(0.5).alias("condition_intensity")
    )
    draws = BootstrapConfig(n=50, seed=0, cluster_by="simulation")
    config = EvaluationConfig(confidences=(0.99999,), ttfs=(1,))
    auc = evaluate_frames(frames, config, compare=False, bootstrap=draws).auc
    row = _row(auc, "window_matched", "all", 1.0)
    assert (row["n_positive"], row["n_negative"]) == (3, 28)
    assert row["auc_roc"] == pytest.approx((2 * 27.5 + 13.5) / 84)
    assert row["auc_roc_ci_low"] <= row["auc_roc"] <= row["auc_roc_ci_high"]
