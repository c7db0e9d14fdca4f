from __future__ import annotations

import math
import warnings

import numpy as np
import polars as pl
import pytest
from scipy.stats import mannwhitneyu, wilcoxon

from workbench.evaluation import (
    auc_pr,
    auc_roc,
    cohens_d,
    compare_methods,
    detection_metrics,
    mann_whitney,
)
from workbench.evaluation.metrics import package_ratio
from workbench.evaluation.stats import effect_size_label, mann_whitney_many, wilcoxon_signed_rank


def test_auc_roc_by_hand():
    assert auc_roc([2.0, 3.0], [0.0, 1.0]) == 1.0
    assert auc_roc([0.0], [1.0]) == 0.0
    assert auc_roc([1.0], [1.0]) == 0.5  # a tie counts half
    assert auc_roc([1.0, 3.0], [2.0]) == 0.5
    assert math.isnan(auc_roc([], [1.0]))


def test_auc_pr_by_hand():
    assert auc_pr([2.0, 3.0], [0.0, 1.0]) == pytest.approx(1.0)
    # ranking: 3 (pos), 2 (neg), 1 (pos): points (0,1) (0.5,1) (0.5,0.5) (1,2/3)
    assert auc_pr([3.0, 1.0], [2.0]) == pytest.approx(0.5 * 1 + 0.5 * (0.5 + 2 / 3) / 2)


def test_auc_roc_leaves_nan_scores_out():
    assert auc_roc([np.nan, 2.0], [1.0, np.nan]) == 1.0
    assert math.isnan(auc_roc([1.0], []))
    assert math.isnan(auc_roc([np.nan], [1.0]))


def test_auc_pr_of_a_single_positive_ranked_second():
    # ranking 3 (neg), 2 (pos), 1 (neg): points (recall, precision) (0, 1), (0, 0), (1, 1/2);
    # the curve stops at full recall: area 0 + (0 + 1/2) / 2
    assert auc_pr([2.0], [1.0, 3.0]) == pytest.approx(0.25)


def test_auc_pr_merges_tied_scores_into_one_threshold():
    # 2 (pos), then 1 shared by a positive and a negative: one threshold at 1, TP 2, FP 1:
    # points (0, 1), (1/2, 1), (1, 2/3); separating the tie would add the point (1, 1) (area 1)
    assert auc_pr([1.0, 2.0], [1.0]) == pytest.approx(0.5 + 0.5 * (1 + 2 / 3) / 2)


def test_auc_pr_without_one_side_is_nan_and_ignores_nan_scores():
    assert math.isnan(auc_pr([], [1.0]))
    assert math.isnan(auc_pr([1.0], []))
    assert math.isnan(auc_pr([np.nan], [1.0]))
    assert auc_pr([np.nan, 2.0], [1.0, np.nan]) == pytest.approx(1.0)


def test_aucs_of_integer_scores_are_those_of_the_same_floats():
    pos, neg = np.array([3, 1], dtype=np.uint8), np.array([2, 0], dtype=np.uint8)
    assert auc_pr(pos, neg) == auc_pr([3.0, 1.0], [2.0, 0.0]) == pytest.approx(19 / 24)
    assert auc_roc(pos, neg) == auc_roc([3.0, 1.0], [2.0, 0.0]) == 0.75


def test_an_auc_without_one_side_is_nan_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(auc_roc([1.0, 2.0], []))
        assert math.isnan(auc_roc([], [1.0, 2.0]))
        assert math.isnan(auc_pr([1.0, 2.0], []))


def test_false_alarms_without_a_failure_define_precision_but_not_f3():
    # no failure: F3's denominator 0.1 FP is positive, yet F3 (like recall) is undefined
    assert detection_metrics(tp=0, fn=0, fp=2, tn=10) == {
        "precision": 0.0,
        "recall": None,
        "f3": None,
        "fpr": pytest.approx(2 / 12),
    }


def test_package_convention_with_a_single_true_positive():
    # TP = 1 is the smallest TP whose ratios the package reports as ratios (TP = 0: all 0)
    m = detection_metrics(tp=1, fn=1, fp=2, tn=6, convention=package_ratio)
    assert m == {
        "precision": pytest.approx(1 / 3),
        "recall": pytest.approx(1 / 2),
        "f3": pytest.approx(1 / (1 + 0.1 * 2 + 0.9 * 1)),
        "fpr": pytest.approx(2 / 8),
    }


def test_cohens_d_and_labels():
    a, b = np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.0, 4.0])
    assert cohens_d(a, b) == pytest.approx(-1.0)
    assert cohens_d(np.ones(3), np.ones(4)) == 0.0
    assert math.isnan(cohens_d(np.ones(1), np.ones(4)))
    assert [effect_size_label(d) for d in (0.1, -0.3, 0.6, 2.0)] == [
        "negligible",
        "small",
        "medium",
        "large",
    ]


def test_mann_whitney_matches_scipy_and_handles_constants():
    a, b = np.array([0.1, 0.4, 0.5, 0.9]), np.array([0.2, 0.3, 0.35])
    u, p = mann_whitney(a, b)
    ref = mannwhitneyu(a, b, alternative="two-sided")
    assert (u, p) == (pytest.approx(ref.statistic), pytest.approx(ref.pvalue))
    assert mann_whitney(np.ones(3), np.ones(3))[1] == 1.0


def test_mann_whitney_many_gives_each_pair_its_own_answer():
    rng = np.random.default_rng(5)
    # F3-like samples with ties, sizes on both sides of scipy's exact/asymptotic switch (8)
    sizes = [(12, 12), (12, 12), (12, 9), (5, 12), (4, 3), (30, 30), (12, 12)]
    pairs = [(rng.integers(0, 6, n) / 5.0, rng.integers(0, 6, m) / 5.0) for n, m in sizes]
    pairs.append((rng.random(6), rng.random(7)))  # no ties, small: the exact test
    pairs.append((np.full(10, 0.5), np.full(11, 0.5)))  # all equal: p = 1, not scipy's NaN
    pairs.append((rng.random(10), rng.random(10) + 0.5))
    many = mann_whitney_many(pairs)
    assert many == [mann_whitney(a, b) for a, b in pairs]
    assert many[-2] == (55.0, 1.0)
    assert mann_whitney_many([]) == []


def _summary(per_sim: dict[str, list], best_f3: dict[tuple[str, float], float]) -> pl.DataFrame:
    """A summary table of per-simulation rows and the `all` rows that pick the best levels."""
    rows = pl.DataFrame(per_sim).with_columns(
        pl.lit("corrected").alias("protocol"),
        pl.lit("simulation").alias("level"),
        pl.lit("none").alias("averaging"),
        pl.lit("x").alias("benchmark"),
    )
    overall = pl.DataFrame(
        {
            "scorer": [k[0] for k in best_f3],
            "confidence": [k[1] for k in best_f3],
            "f3": list(best_f3.values()),
        }
    ).with_columns(
        pl.lit("corrected").alias("protocol"),
        pl.lit("all").alias("level"),
        pl.lit("micro").alias("averaging"),
        pl.lit("all").alias("benchmark"),
        pl.lit(None, dtype=pl.Float64).alias("ttf"),
        pl.lit(None, dtype=pl.Float64).alias("precision"),
        pl.lit(None, dtype=pl.Float64).alias("recall"),
    )
    return pl.concat([rows, overall], how="diagonal_relaxed")


def test_mann_whitney_rows_over_per_simulation_f3():
    summary = _summary(
        {
            "scorer": ["a"] * 3 + ["b"] * 3,
            "confidence": [0.95] * 6,
            "simulation": ["s1", "s2", "s3"] * 2,
            "ttf": [None] * 6,
            "failures": [None] * 6,
            "f3": [0.9, 0.8, 0.85, 0.1, 0.2, 0.15],
        },
        {("a", 0.95): 0.85, ("b", 0.95): 0.15},
    )
    out = compare_methods(summary).filter(pl.col("test") == "mann_whitney")
    assert out["benchmark"].to_list() == ["all", "x"]
    row = out.row(0, named=True)
    assert row["mean_f3_a"] == pytest.approx(0.85) and row["mean_f3_b"] == pytest.approx(0.15)
    assert row["effect_size"] == "large"
    assert compare_methods(summary.filter(pl.col("scorer") == "a")).height == 0
    # a simulation without F3 (no detectable failure: null) is left out, not counted as 0
    undefined = summary.with_columns(
        pl.when(pl.col("simulation") == "s3").then(None).otherwise(pl.col("f3")).alias("f3")
    )
    row = compare_methods(undefined).filter(pl.col("test") == "mann_whitney").row(0, named=True)
    assert (row["n_a"], row["mean_f3_a"]) == (2, pytest.approx(0.85))


def test_wilcoxon_pairs_simulation_and_ttf_rows_at_each_methods_best_level():
    # a does best at 0.95, b at 0.99 (their `all` rows); s3 has no detectable failure at TTF 2
    f3 = {
        ("a", 0.95): [0.9, 0.7, 0.8, 0.6, 0.5, 0.0],
        ("a", 0.99): [0.1] * 6,
        ("b", 0.95): [0.9] * 6,
        ("b", 0.99): [0.2, 0.3, 0.1, 0.35, 0.45, 0.0],
    }
    per_sim: dict[str, list] = {k: [] for k in ("scorer", "confidence", "simulation", "ttf")}
    per_sim.update(failures=[], f3=[])
    for (scorer, confidence), values in f3.items():
        for i, value in enumerate(values):
            per_sim["scorer"].append(scorer)
            per_sim["confidence"].append(confidence)
            per_sim["simulation"].append(f"s{i // 2 + 1}")
            per_sim["ttf"].append(float(i % 2 + 1))
            per_sim["failures"].append(0 if i == 5 else 2)
            per_sim["f3"].append(value)
    best = {("a", 0.95): 0.6, ("a", 0.99): 0.1, ("b", 0.95): 0.1, ("b", 0.99): 0.3}
    out = compare_methods(_summary(per_sim, best)).filter(
        (pl.col("test") == "wilcoxon") & (pl.col("benchmark") == "all")
    )
    row = out.row(0, named=True)
    assert (row["confidence_a"], row["confidence_b"]) == (0.95, 0.99)
    a, b = np.array(f3[("a", 0.95)][:5]), np.array(f3[("b", 0.99)][:5])
    ref = wilcoxon(a, b)
    assert row["n_a"] == row["n_b"] == 5
    assert row["statistic"] == pytest.approx(ref.statistic)
    assert row["p_value"] == pytest.approx(ref.pvalue)
    assert row["cohens_d"] == pytest.approx(cohens_d(a, b))


def test_wilcoxon_of_identical_pairs_is_not_significant():
    assert wilcoxon_signed_rank(np.ones(4), np.ones(4)) == (0.0, 1.0)
    assert math.isnan(wilcoxon_signed_rank(np.ones(0), np.ones(0))[1])
