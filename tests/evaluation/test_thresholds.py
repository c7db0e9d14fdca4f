from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from scipy.stats import gamma

from workbench.errors import CalibrationError
from workbench.evaluation import fit_gamma_threshold, threshold_for, window_aggregates


def test_threshold_is_the_gamma_quantile_of_an_explicit_fit():
    x = np.random.default_rng(3).gamma(2.0, 0.5, size=200)
    shape, loc, scale = gamma.fit(x, floc=0)
    fit = fit_gamma_threshold(x, 0.99)
    assert loc == 0
    assert fit.shape == pytest.approx(shape, rel=1e-12)
    assert fit.scale == pytest.approx(scale, rel=1e-12)
    assert fit.threshold == pytest.approx(gamma.ppf(0.99, shape, loc=0, scale=scale), rel=1e-12)
    assert fit.n == 200
    assert fit.at(0.95).threshold == pytest.approx(gamma.ppf(0.95, shape, scale=scale), rel=1e-12)


def test_zeros_are_removed_before_the_fit():
    x = np.array([0.0, 0.0, 1.0, 2.0, 4.0])
    shape, _, scale = gamma.fit([1.0, 2.0, 4.0], floc=0)
    fit = fit_gamma_threshold(x, 0.9)
    assert fit.n == 3
    assert fit.threshold == pytest.approx(gamma.ppf(0.9, shape, scale=scale), rel=1e-12)


@pytest.mark.parametrize(
    "values, message",
    [
        (np.zeros(10), "two distinct non-zero"),
        (np.array([0.0, 3.0, 3.0]), "two distinct non-zero"),
        (np.array([1.0, np.nan, 2.0]), "NaN"),
        (np.array([1.0, -2.0, 2.0]), ">= 0"),
    ],
)
def test_degenerate_aggregates_are_calibration_errors(values, message):
    with pytest.raises(CalibrationError, match=message) as info:
        fit_gamma_threshold(values, 0.95, where="scorer 'de5', nominal 'n1'")
    assert "de5" in str(info.value)


def test_confidence_out_of_range():
    with pytest.raises(CalibrationError, match="between 0 and 1"):
        fit_gamma_threshold(np.array([1.0, 2.0]), 1.0)


def test_window_aggregates_three_windows_by_hand():
    t = np.arange(30) * 100_000_000  # 10 fps
    s = np.arange(30) / 10.0
    w = window_aggregates(t, s)
    assert w.index.tolist() == [0, 1, 2]
    assert w.value.tolist() == pytest.approx([0.9, 1.9, 2.9])
    assert w.n_frames.tolist() == [10, 10, 10]
    assert w.start_ns.tolist() == [0, 1_000_000_000, 2_000_000_000]
    mean = window_aggregates(t, s, aggregation="mean")
    assert mean.value.tolist() == pytest.approx([0.45, 1.45, 2.45])


def test_window_aggregates_keep_the_partial_window_and_skip_unscored_frames():
    t = np.array([0, 500_000_000, 1_200_000_000, 2_100_000_000])
    s = np.array([1.0, 3.0, np.nan, 5.0])
    w = window_aggregates(t, s)
    assert w.index.tolist() == [0, 2]
    assert w.value.tolist() == [3.0, 5.0]


def test_threshold_for_picks_one_row_and_explains_misses():
    table = pl.DataFrame(
        {
            "scorer": ["a", "a", "b"],
            "benchmark": ["x", "x", "x"],
            "confidence": [0.95, 0.99, 0.95],
            "threshold": [1.0, 2.0, 3.0],
            "protocol": ["workbench"] * 3,
        }
    )
    assert threshold_for(table, "a", "x", 0.99) == 2.0
    with pytest.raises(CalibrationError, match="available: a/x@0.95"):
        threshold_for(table, "a", "y", 0.95)
    doubled = pl.concat([table, table.with_columns(pl.lit("icst2024").alias("protocol"))])
    with pytest.raises(CalibrationError, match="restrict by protocol"):
        threshold_for(doubled, "a", "x", 0.95)
    assert threshold_for(doubled, "a", "x", 0.95, protocol="icst2024") == 1.0
