from __future__ import annotations

import warnings

import numpy as np
import polars as pl
import pytest
from scipy.stats import gamma

from workbench.errors import CalibrationError
from workbench.evaluation import fit_gamma_threshold, threshold_for, window_aggregates
from workbench.evaluation.windows import aggregate_windows


def test_threshold_is_the_gamma_quantile_of_an_explicit_fit():
    x = np.random.default_rng(3).gamma(2.0, 0.5, size=200)
    shape, loc, scale = gamma.fit(x, floc=0)
    fit = fit_gamma_threshold(x, 0.99)
    assert loc == 0
    assert fit.shape == pytest.approx(shape, rel=1e-12)
    assert fit.scale == pytest.approx(scale, rel=1e-12)
    assert fit.threshold == pytest.approx(gamma.ppf(0.99, shape, loc=0, scale=scale), rel=1e-12)
    assert fit.n == 200
    at = fit.at(0.95)
    assert at.threshold == pytest.approx(gamma.ppf(0.95, shape, scale=scale), rel=1e-12)
    # the same fit at another level
    assert (at.shape, at.scale, at.n, at.confidence) == (fit.shape, fit.scale, 200, 0.95)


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


def test_a_heavy_tailed_fit_with_shape_under_one_is_valid():
    # Gamma(0.5) aggregates: most near 0, a long tail; the fit's shape is below 1, which is a
    # valid Gamma (only shape <= 0 is not)
    x = np.random.default_rng(1).gamma(0.5, 1.0, size=300)
    shape, _, scale = gamma.fit(x, floc=0)
    fit = fit_gamma_threshold(x, 0.95)
    assert fit.shape == pytest.approx(shape, rel=1e-12) and fit.shape < 1
    assert fit.threshold == pytest.approx(gamma.ppf(0.95, shape, scale=scale), rel=1e-12)


def test_two_distinct_non_zero_aggregates_are_enough():
    # the documented minimum: zeros dropped, 1 and 2 remain
    shape, _, scale = gamma.fit([1.0, 2.0], floc=0)
    fit = fit_gamma_threshold(np.array([0.0, 1.0, 2.0]), 0.9)
    assert (fit.n, fit.confidence) == (2, 0.9)
    assert fit.threshold == pytest.approx(gamma.ppf(0.9, shape, scale=scale), rel=1e-12)


@pytest.mark.parametrize("confidence", [0.0, 1.0, -0.5, 1.5])
def test_confidence_must_lie_strictly_inside_0_1(confidence):
    # confidence 0 would give threshold 0 (every window alarms), 1 an infinite one
    with pytest.raises(CalibrationError, match=f"between 0 and 1, got {confidence}"):
        fit_gamma_threshold(np.array([1.0, 2.0, 3.0]), confidence)
    fit = fit_gamma_threshold(np.array([1.0, 2.0, 3.0]), 0.5)
    with pytest.raises(CalibrationError, match=f"between 0 and 1, got {confidence}"):
        fit.at(confidence)


def test_calibration_errors_say_what_was_found():
    with pytest.raises(CalibrationError, match=r"^cannot fit a threshold \(de5\): 2 aggregates"):
        fit_gamma_threshold(np.array([1.0, np.nan, np.nan, 2.0]), 0.9, where="de5")
    with pytest.raises(CalibrationError, match=r"^cannot fit a threshold: .* minimum -2$"):
        fit_gamma_threshold(np.array([1.0, -2.0, 2.0]), 0.9)
    with pytest.raises(CalibrationError, match="found 1 among 3 windows"):
        fit_gamma_threshold(np.array([0.0, 3.0, 3.0]), 0.9)
    with pytest.raises(CalibrationError, match="found 0 among 4 windows"):
        fit_gamma_threshold(np.zeros(4), 0.9)


def _fit_returning(monkeypatch, *result, warn=None):
    """Make scipy's Gamma fit return ``result`` (shape, loc, scale), warning with ``warn``."""
    from scipy.stats import gamma as scipy_gamma

    def fit(data, floc):
        if warn is not None:
            warnings.warn("from the fit", warn, stacklevel=2)
        if isinstance(result[0], Exception):
            raise result[0]
        return result

    monkeypatch.setattr(scipy_gamma, "fit", fit)


@pytest.mark.parametrize(
    "shape, scale", [(np.nan, 1.0), (2.0, np.inf), (0.0, 1.0), (2.0, 0.0), (-1.0, 1.0)]
)
def test_a_fit_with_a_non_positive_or_non_finite_parameter_is_refused(monkeypatch, shape, scale):
    _fit_returning(monkeypatch, shape, 0.0, scale)
    with pytest.raises(
        CalibrationError, match=rf"^Gamma fit failed \(n1\): shape={shape}, scale={scale}$"
    ):
        fit_gamma_threshold(np.array([1.0, 2.0, 3.0]), 0.9, where="n1")


def test_a_failing_fit_is_a_calibration_error_naming_the_cause(monkeypatch):
    _fit_returning(monkeypatch, ValueError("no convergence"))
    with pytest.raises(
        CalibrationError, match=r"^Gamma fit failed \(n1\): ValueError: no convergence$"
    ):
        fit_gamma_threshold(np.array([1.0, 2.0, 3.0]), 0.9, where="n1")


def test_only_the_fits_runtime_warnings_are_silenced(monkeypatch):
    _fit_returning(monkeypatch, 2.0, 0.0, 1.0, warn=RuntimeWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fit_gamma_threshold(np.array([1.0, 2.0, 3.0]), 0.9).shape == 2.0
    _fit_returning(monkeypatch, 2.0, 0.0, 1.0, warn=UserWarning)
    with pytest.warns(UserWarning, match="from the fit"):
        fit_gamma_threshold(np.array([1.0, 2.0, 3.0]), 0.9)


def test_window_aggregates_from_a_later_start():
    # window 0 starts at 5 s: frames at 5.0 and 5.5 s are window 0, 6.2 s is window 1
    t = np.array([5_000_000_000, 5_500_000_000, 6_200_000_000])
    w = window_aggregates(t, np.array([1.0, 3.0, 2.0]), start_ns=5_000_000_000)
    assert w.index.tolist() == [0, 1]
    assert w.start_ns.tolist() == [5_000_000_000, 6_000_000_000]
    assert w.value.tolist() == [3.0, 2.0]
    assert w.n_frames.tolist() == [2, 1]


def test_window_aggregates_of_integer_scores_are_floats():
    w = window_aggregates(np.array([0, 500_000_000, 1_200_000_000]), np.array([1, 3, 2]))
    assert w.value.dtype == np.float64 and w.value.tolist() == [3.0, 2.0]


def test_aggregate_windows_keeps_the_order_of_appearance_and_drops_unscored_windows():
    # two series laid out one after the other; window 1 of "b" has no scored frame
    scores = pl.DataFrame(
        {
            "key": ["b"] * 4 + ["a"] * 4,
            "t_ns": [0, 1_100_000_000, 1_200_000_000, 2_000_000_000] * 2,
            "score": [1.0, None, None, 4.0, 5.0, 6.0, None, 8.0],
        }
    )
    out = aggregate_windows(scores, ["key"], window_s=1.0, aggregation="max")
    assert out.select("key", "window", "n_frames", "value").rows() == [
        ("b", 0, 1, 1.0),
        ("b", 2, 1, 4.0),
        ("a", 0, 1, 5.0),
        ("a", 1, 1, 6.0),
        ("a", 2, 1, 8.0),
    ]
    assert out["start_ns"].to_list() == [0, 2_000_000_000, 0, 1_000_000_000, 2_000_000_000]
    assert out["end_ns"].to_list() == [1_000_000_000, 3_000_000_000, 1_000_000_000] + [
        2_000_000_000,
        3_000_000_000,
    ]

    # many series and windows: the order of appearance is kept, not only by chance
    keys = [k for k in ("c", "b", "a") for _ in range(40)]
    many = pl.DataFrame(
        {"key": keys, "t_ns": [w * 1_000_000_000 for w in range(40)] * 3, "score": 1.0}
    )
    out = aggregate_windows(many, ["key"], window_s=1.0, aggregation="max")
    assert out.select("key", "window").rows() == list(zip(keys, list(range(40)) * 3, strict=True))


def test_window_aggregates_refuse_bad_arguments_saying_why():
    t, s = np.arange(3) * 100_000_000, np.ones(3)
    with pytest.raises(CalibrationError, match="aggregation must be one of max, mean, got 'sum'"):
        window_aggregates(t, s, aggregation="sum")
    for window_s in (0.0, -1.0):
        with pytest.raises(CalibrationError, match=f"window length must be > 0 s, got {window_s}"):
            window_aggregates(t, s, window_s=window_s)
    with pytest.raises(CalibrationError, match=r"differ in length: \(3,\) vs \(2,\)"):
        window_aggregates(t, s[:2])


def test_threshold_for_restricts_by_model_and_by_protocol():
    # two models and two protocols with four different thresholds: each restriction matters
    table = pl.DataFrame(
        {
            "model": ["m1", "m1", "m2", "m2"],
            "protocol": ["icst2024", "corrected", "icst2024", "corrected"],
            "scorer": ["a"] * 4,
            "benchmark": ["x"] * 4,
            "confidence": [0.95] * 4,
            "threshold": [1.0, 2.0, 3.0, 4.0],
        }
    )
    assert threshold_for(table, "a", "x", 0.95, model="m2", protocol="icst2024") == 3.0
    assert threshold_for(table, "a", "x", 0.95, model="m1", protocol="workbench") == 2.0
    with pytest.raises(CalibrationError, match="4 thresholds .* restrict by model, protocol$"):
        threshold_for(table, "a", "x", 0.95)
    with pytest.raises(CalibrationError, match="restrict by protocol$"):
        threshold_for(table, "a", "x", 0.95, model="m1")
    # a table without a model column ignores the model (it holds one)
    single = table.filter(pl.col("model") == "m1").drop("model")
    assert threshold_for(single, "a", "x", 0.95, model="m9", protocol="icst2024") == 1.0
    # confidence matched to 1e-12, not more loosely
    assert threshold_for(table, "a", "x", 0.95 + 1e-13, model="m1", protocol="icst2024") == 1.0
    with pytest.raises(CalibrationError, match="no threshold"):
        threshold_for(table, "a", "x", 0.95 + 1e-9, model="m1", protocol="icst2024")
