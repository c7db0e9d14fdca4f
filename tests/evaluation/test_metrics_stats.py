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
from workbench.evaluation.stats import (
    effect_size_label,
    mann_whitney_many,
    wilcoxon_many,
    wilcoxon_signed_rank,
)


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


def test_wilcoxon_many_gives_each_pair_its_own_answer():
    rng = np.random.default_rng(11)
    # F3-like pairs: ties and zero differences (the asymptotic test), none (exact up to 50
    # pairs, asymptotic beyond), one size holding both kinds, different zero counts per size
    pairs = []
    for n in (7, 7, 7, 18, 18, 28, 53, 53):
        a = rng.integers(0, 6, n) / 5.0
        pairs.append((a, np.where(rng.random(n) < 0.3, a, rng.integers(0, 6, n) / 5.0)))
    for n in (7, 7, 12, 53, 60):
        pairs.append((rng.random(n), rng.random(n)))
    pairs.append((np.full(5, 0.5), np.full(5, 0.5)))  # every difference zero: p = 1
    pairs.append((np.array([]), np.array([])))
    pairs.append((np.array([0.2, np.nan, 0.4]), np.array([0.1, 0.3, 0.2])))
    many = wilcoxon_many(pairs)
    own = [wilcoxon_signed_rank(a, b) for a, b in pairs]
    assert many[:-3] == own[:-3] and many[-3] == (0.0, 1.0)
    assert all(math.isnan(v) for v in many[-2]) and all(math.isnan(v) for v in own[-2])
    assert [math.isnan(v) for v in many[-1]] == [math.isnan(v) for v in own[-1]]
    assert wilcoxon_many([]) == []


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


def _means(f3: dict[str, list[float | None]], confidence: float = 0.95) -> dict[str, list]:
    """Per-simulation rows (F3 averaged over TTF) of methods over s1, s2, ..."""
    rows: dict[str, list] = {k: [] for k in ("scorer", "confidence", "simulation", "ttf", "f3")}
    for scorer, values in f3.items():
        for i, value in enumerate(values):
            rows["scorer"].append(scorer)
            rows["confidence"].append(confidence)
            rows["simulation"].append(f"s{i + 1}")
            rows["ttf"].append(None)
            rows["f3"].append(value)
    return rows


def test_paired_tests_over_per_simulation_mean_f3():
    a, b = [0.9, 0.8, 0.85, 0.7, 0.95, 0.6], [0.1, 0.2, 0.15, 0.3, 0.0, 0.65]
    summary = _summary(_means({"a": a, "b": b}), {("a", 0.95): 0.8, ("b", 0.95): 0.2})
    out = compare_methods(summary)
    # the same simulations on both sides: paired tests only
    assert set(out["test"].to_list()) == {"wilcoxon", "sign_flip"}
    assert out["benchmark"].unique().sort().to_list() == ["all", "x"]
    row = out.filter((pl.col("test") == "wilcoxon") & (pl.col("benchmark") == "all")).row(
        0, named=True
    )
    ref = wilcoxon(a, b)
    assert (row["n_a"], row["n_b"], row["unit"]) == (6, 6, "simulation")
    assert row["statistic"] == pytest.approx(ref.statistic)
    assert row["p_value"] == pytest.approx(ref.pvalue)
    assert row["mean_f3_a"] == pytest.approx(np.mean(a))
    # A12 by hand: a beats b in 35 of the 36 pairs (0.6 < 0.65 is the one loss)
    assert row["a12"] == pytest.approx(35 / 36) and row["a12_magnitude"] == "large"
    assert row["effect_size"] == "large" and row["cohens_d"] == pytest.approx(cohens_d(a, b))
    # without families every simulation is a unit of the sign-flip test: 2 of 2**6 patterns
    # are as extreme as the observed one (all differences positive but one)
    flip = out.filter((pl.col("test") == "sign_flip") & (pl.col("benchmark") == "all")).row(
        0, named=True
    )
    d = np.array(a) - np.array(b)
    assert flip["statistic"] == pytest.approx(d.mean())
    assert (flip["n_a"], flip["unit"]) == (6, "simulation")
    assert compare_methods(summary.filter(pl.col("scorer") == "a")).height == 0


def test_sign_flip_units_are_families():
    a, b = [0.9, 0.8, 0.85, 0.7], [0.1, 0.2, 0.15, 0.3]
    summary = _summary(_means({"a": a, "b": b}), {("a", 0.95): 0.8, ("b", 0.95): 0.2})
    clusters = pl.DataFrame({"simulation": ["s1", "s2", "s3", "s4"], "cluster": list("ffgg")})
    out = compare_methods(summary, clusters=clusters, unit="family")
    flip = out.filter((pl.col("test") == "sign_flip") & (pl.col("benchmark") == "all")).row(
        0, named=True
    )
    # two families, both positive: 2 of the 4 sign patterns are as far from 0
    assert (flip["n_a"], flip["n_b"], flip["unit"]) == (2, 2, "family")
    assert flip["p_value"] == pytest.approx(0.5)


def test_mann_whitney_only_for_samples_on_different_simulations():
    # s3 has no F3 for b (null: no detectable failure there): the samples are not paired
    a, b = [0.9, 0.8, 0.85], [0.1, 0.2, None]
    summary = _summary(_means({"a": a, "b": b}), {("a", 0.95): 0.85, ("b", 0.95): 0.15})
    out = compare_methods(summary)
    assert out["test"].unique().to_list() == ["mann_whitney"]
    row = out.row(0, named=True)
    ref = mannwhitneyu(a, b[:2], alternative="two-sided")
    assert (row["n_a"], row["n_b"]) == (3, 2)
    assert row["p_value"] == pytest.approx(ref.pvalue)
    assert (row["mean_f3_a"], row["mean_f3_b"]) == (pytest.approx(0.85), pytest.approx(0.15))


def test_holm_within_each_test_and_benchmark():
    # three methods: three pairs per (test, benchmark) family
    f3 = {"a": [0.9, 0.8, 0.7, 0.95], "b": [0.1, 0.2, 0.3, 0.0], "c": [0.5, 0.4, 0.6, 0.45]}
    out = compare_methods(_summary(_means(f3), {("a", 0.95): 0.8}))
    for _, family in out.group_by("protocol", "test", "benchmark"):
        p = family.sort("p_value")
        expected = np.maximum.accumulate(
            np.minimum(1.0, (p.height - np.arange(p.height)) * p["p_value"].to_numpy())
        )
        assert p["p_holm"].to_numpy() == pytest.approx(expected)
        assert (p["significant"] == (p["p_holm"] < 0.05)).all()


def test_wilcoxon_of_identical_pairs_is_not_significant():
    assert wilcoxon_signed_rank(np.ones(4), np.ones(4)) == (0.0, 1.0)
    assert math.isnan(wilcoxon_signed_rank(np.ones(0), np.ones(0))[1])
