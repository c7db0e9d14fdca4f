from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
from scipy.stats import mannwhitneyu

from workbench.evaluation import auc_pr, auc_roc, cohens_d, compare_methods, mann_whitney
from workbench.evaluation.stats import effect_size_label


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


def test_compare_methods_rows():
    per_sim = pl.DataFrame(
        {
            "protocol": ["workbench"] * 6,
            "scorer": ["a", "a", "a", "b", "b", "b"],
            "benchmark": ["x"] * 6,
            "confidence": [0.95] * 6,
            "simulation": ["s1", "s2", "s3"] * 2,
            "f3": [0.9, 0.8, 0.85, 0.1, 0.2, 0.15],
        }
    )
    out = compare_methods(per_sim)
    assert out["benchmark"].to_list() == ["all", "x"]
    row = out.row(0, named=True)
    assert row["mean_f3_a"] == pytest.approx(0.85) and row["mean_f3_b"] == pytest.approx(0.15)
    assert row["effect_size"] == "large"
    assert compare_methods(per_sim.filter(pl.col("scorer") == "a")).height == 0
