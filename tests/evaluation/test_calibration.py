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
    threshold_for,
    window_aggregates,
)
from workbench.evaluation.calibration import THRESHOLD_SCHEMA, calibration_groups, fit_thresholds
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


def _sims(*rows: tuple[str, str, str]) -> pl.DataFrame:
    return pl.DataFrame(rows, schema=["simulation", "benchmark", "role"], orient="row")


def test_calibration_groups_own_nominal_runs_and_nominal_only_benchmarks():
    sims = _sims(
        ("anom-a", "a", "anomalous"),
        ("nom-b", "b", "nominal"),
        ("nom-a", "a", "nominal"),
        ("nom-a2", "a", "nominal"),
    )
    # b has no anomalous run: calibrated too (thresholds for an online monitor)
    assert calibration_groups(sims, None).rows() == [
        ("a", "nom-a"),
        ("a", "nom-a2"),
        ("b", "nom-b"),
    ]
    missing = pl.concat([sims, _sims(("anom-c", "c", "anomalous"))])
    with pytest.raises(
        CalibrationError,
        match=r"^benchmark 'c' has no nominal simulation .* present: nom-a, nom-a2, nom-b;",
    ):
        calibration_groups(missing, None)


def test_calibration_groups_of_a_mapping():
    sims = _sims(
        ("anom-a", "a", "anomalous"),
        ("anom-c", "c", "anomalous"),
        ("nom-a", "a", "nominal"),
        ("nom-b", "b", "nominal"),
    )
    # c named, a on its own; b (nominal only, not in the mapping) is not calibrated
    groups = calibration_groups(sims, {"c": ("nom-b", "nom-a")})
    assert groups.rows() == [("a", "nom-a"), ("c", "nom-b"), ("c", "nom-a")]
    assert groups.schema == {"benchmark": pl.String, "simulation": pl.String}
    with pytest.raises(
        CalibrationError,
        match=r"benchmark 'c' is calibrated on anom-a, which is an anomalous simulation \(",
    ):
        calibration_groups(sims, {"c": ("anom-a",)})
    with pytest.raises(
        CalibrationError,
        match=r"on ghost, which is not among the inputs .* present: nom-a, nom-b\)",
    ):
        calibration_groups(sims, {"c": ("ghost", "nom-a")})
    anomalous_only = sims.filter(pl.col("role") == "anomalous")
    with pytest.raises(CalibrationError, match=r"simulations present: none\)$"):
        calibration_groups(anomalous_only, {"a": ("x",), "c": ("x",)})
    with pytest.raises(CalibrationError, match=r"present: none;"):
        calibration_groups(anomalous_only, None)


def test_threshold_rows_count_windows_fits_and_levels():
    # 30 nominal windows, the first five all zero (left out of the fit)
    scores = nominal_scores(300, seed=2)
    scores[:50] = 0.0
    frames = pl.concat(
        [
            make_frames("nom", scores=scores, role="nominal"),
            make_frames("anom", scores=np.ones(80), onsets=[40]),
        ]
    )
    result = evaluate_frames(frames, EvaluationConfig(confidences=(0.9, 0.99), ttfs=(1,)))
    values = result.windows.filter(pl.col("simulation") == "nom")["value"].to_numpy()
    fit = fit_gamma_threshold(values, 0.9)
    rows = result.thresholds.sort("confidence").to_dicts()
    assert [r["confidence"] for r in rows] == [0.9, 0.99]
    # conformal: of the 30 windows (zeros included), the ceil(31 * 0.9) = 28th smallest; at
    # 0.99 the rank ceil(31 * 0.99) = 31 exceeds 30: no finite threshold keeps the bound
    conformal = [float(np.sort(values)[27]), float("inf")]
    for row, confidence, expected in zip(rows, (0.9, 0.99), conformal, strict=True):
        assert row == dict(
            protocol="corrected",
            scorer="s",
            benchmark="bench",
            confidence=confidence,
            threshold=fit.at(confidence).threshold,
            shape=fit.shape,
            scale=fit.scale,
            n_windows=30,
            n_fitted=25,
            aggregation="max",
            nominal_simulations=["nom"],
            conformal_threshold=expected,
            # one nominal run: nothing to hold out of the fit
            heldout_false_alarm_rate=None,
            heldout_ci_low=None,
            heldout_ci_high=None,
            heldout_windows=None,
        )


def test_fit_on_nominal_runs_uses_the_window_and_aggregation_given():
    t, s = (np.arange(80) * 1e8).astype(np.int64), nominal_scores(80, seed=4)
    half = window_aggregates(t, s, window_s=0.5, aggregation="mean").value
    assert half.size == 16
    assert fit_nominal_threshold(
        [(t, s)], 0.95, window_s=0.5, aggregation="mean"
    ) == fit_gamma_threshold(half, 0.95)
    with pytest.raises(CalibrationError, match=r"^cannot fit a threshold \(monitor 'a'\)"):
        fit_nominal_threshold([(t, np.zeros(80))], 0.95, where="monitor 'a'")


def test_threshold_of_a_table_by_benchmark_and_default_protocol():
    rows = [
        {"scorer": "a", "benchmark": "b", "confidence": 0.9, "threshold": 1.0, "protocol": p}
        for p in ("corrected", "icst2024")
    ]
    table = _table(rows)
    # the faithful protocol also calibrated benchmark c: the default protocol's rows decide
    extra = _table([{**rows[1], "benchmark": "c", "threshold": 7.0}])
    with_c = pl.concat([table, extra])
    found = calibrated_threshold(with_c, "a", 0.9)
    assert (found.value, found.benchmark, found.protocol) == (1.0, "b", "corrected")
    assert calibrated_threshold(with_c, "a", 0.9, benchmark="c", protocol="icst2024").value == 7.0
    # a table of the default protocol alone needs no choice
    only = table.filter(pl.col("protocol") == "corrected")
    assert calibrated_threshold(only, "a", 0.9).protocol is None
    # two protocols, neither the default: nothing says which
    other = table.with_columns(pl.Series("protocol", ["icst2024", "icst2024-v2"]))
    with pytest.raises(CalibrationError, match="2 thresholds match .* restrict by protocol$"):
        calibrated_threshold(other, "a", 0.9)
    two = pl.concat([only, only.with_columns(pl.lit("c").alias("benchmark"))])
    assert calibrated_threshold(two, "a", 0.9, benchmark="c").benchmark == "c"
    with pytest.raises(CalibrationError, match=r"^results: scorer 'a' is calibrated for"):
        calibrated_threshold(two, "a", 0.9, where="results")


def test_no_calibration_group_fits_no_threshold_and_keeps_the_schema():
    groups = pl.DataFrame(schema={"benchmark": pl.String, "simulation": pl.String})
    windows = pl.DataFrame(
        schema={
            "role": pl.String,
            "simulation": pl.String,
            "scorer": pl.String,
            "value": pl.Float64,
        }
    )
    thresholds = fit_thresholds(windows, groups, ["s"], EvaluationConfig())
    assert (thresholds.height, thresholds.schema) == (0, pl.Schema(THRESHOLD_SCHEMA))


# -- the split-conformal threshold ------------------------------------------------------------


def test_conformal_threshold_is_the_hand_computed_order_statistic():
    from workbench.evaluation.calibration import conformal_rank, conformal_threshold

    values = np.array([0.5, 0.1, 0.9, 0.3, 0.7, 0.2, 0.8, 0.4, 0.6])  # n = 9, sorted 0.1..0.9
    # alpha 0.2: ceil(10 * 0.8) = 8 -> the 8th smallest, 0.8
    assert conformal_rank(9, 0.8) == 8
    assert conformal_threshold(values, 0.8) == 0.8
    # alpha 0.5: ceil(10 * 0.5) = 5 -> 0.5; alpha 0.25: ceil(7.5) = 8 -> 0.8
    assert conformal_threshold(values, 0.5) == 0.5
    assert conformal_threshold(values, 0.75) == 0.8
    # alpha 0.1: ceil(10 * 0.9) = 9 -> the largest; alpha 0.05: rank 10 > n -> +inf
    assert conformal_threshold(values, 0.9) == 0.9
    assert conformal_threshold(values, 0.95) == float("inf")
    # NaN windows (not scored) are left out: the same 9 values
    assert conformal_threshold(np.append(values, np.nan), 0.8) == 0.8


def test_conformal_rank_is_exact_where_the_product_is_an_integer():
    from workbench.evaluation.calibration import conformal_rank, windows_needed

    assert conformal_rank(999, 0.999) == 999  # 1000 * 0.999 = 999 exactly
    assert conformal_rank(998, 0.999) == 999  # > n: undefined
    assert windows_needed(0.999) == 999 and windows_needed(0.95) == 19 and windows_needed(0.5) == 1
    with pytest.raises(CalibrationError, match="strictly between 0 and 1"):
        conformal_rank(10, 1.0)


@settings(max_examples=80, deadline=None)
@given(
    st.lists(st.floats(0, 100, allow_nan=False), min_size=1, max_size=200),
    st.floats(0.01, 0.99),
)
def test_conformal_threshold_keeps_the_false_alarm_bound_on_its_own_sample(values, confidence):
    # on the calibration sample itself at most floor(alpha (n + 1)) values lie above the
    # threshold: the finite-sample form of the guarantee
    from workbench.evaluation.calibration import conformal_threshold

    threshold = conformal_threshold(np.array(values), confidence)
    above = int(np.sum(np.array(values) > threshold))
    if np.isfinite(threshold):
        assert threshold in values
        # n - rank values at most lie above the rank-th smallest: alpha (n + 1) - 1
        assert above <= (1 - confidence) * (len(values) + 1) - 1 + 1e-9
    else:
        assert (len(values) + 1) * confidence > len(values)  # the rank exceeded n


def test_evaluation_writes_both_thresholds_and_the_lookup_picks_by_method():
    from workbench.evaluation.calibration import conformal_threshold

    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300, seed=5), role="nominal"),
            make_frames("anom", scores=np.ones(80), onsets=[40]),
        ]
    )
    result = evaluate_frames(frames, EvaluationConfig(confidences=(0.95,), ttfs=(1,)))
    table = result.thresholds
    assert "threshold" in table.columns and "conformal_threshold" in table.columns
    row = table.row(0, named=True)
    windows = result.windows.filter(
        (pl.col("role") == "nominal") & (pl.col("scorer") == row["scorer"])
    )
    assert row["conformal_threshold"] == conformal_threshold(windows["value"].to_numpy(), 0.95)
    gamma = threshold_for(table, row["scorer"], row["benchmark"], 0.95)
    conformal = threshold_for(table, row["scorer"], row["benchmark"], 0.95, method="conformal")
    assert (gamma, conformal) == (row["threshold"], row["conformal_threshold"])
    with pytest.raises(CalibrationError, match="gamma, conformal"):
        threshold_for(table, row["scorer"], row["benchmark"], 0.95, method="median")
    with pytest.raises(CalibrationError, match="rerun `workbench evaluate`"):
        threshold_for(table.drop("conformal_threshold"), row["scorer"], row["benchmark"], 0.95,
                      method="conformal")  # fmt: skip


def test_conformal_edges_by_hand():
    from workbench.evaluation.calibration import conformal_rank, conformal_threshold, windows_needed

    # confidence 0 is no level (its quantile would be the smallest value: every window alarms)
    with pytest.raises(CalibrationError, match="strictly between 0 and 1, got 0.0"):
        conformal_rank(10, 0.0)
    with pytest.raises(CalibrationError, match="no finite nominal window aggregate"):
        conformal_threshold(np.array([np.nan, np.inf]), 0.9)
    # c / (1 - c) = 9.0000005, just above 9: the estimate 9 falls short by one. Rank
    # ceil(10 c) = 10 > 9 windows; ceil(11 c) = 10 <= 10: ten windows are needed
    confidence = 9.0000005 / 10.0000005
    assert (conformal_rank(9, confidence), conformal_rank(10, confidence)) == (10, 10)
    assert windows_needed(confidence) == 10


def test_calibrated_threshold_by_method():
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300, seed=5), role="nominal"),
            make_frames("anom", scores=np.ones(80), onsets=[40]),
        ]
    )
    table = evaluate_frames(frames, EvaluationConfig(confidences=(0.95,), ttfs=(1,))).thresholds
    row = table.row(0, named=True)
    assert row["threshold"] != row["conformal_threshold"]
    for method, column in (("gamma", "threshold"), ("conformal", "conformal_threshold")):
        chosen = calibrated_threshold(table, "s", 0.95, method=method)
        assert chosen.value == row[column]


def test_nominal_thresholds_pool_the_runs_that_carry_each_scorer():
    from workbench.evaluation.calibration import fit_nominal_threshold, fit_nominal_thresholds

    rng = np.random.default_rng(3)
    t_ns = np.arange(100, dtype=np.int64) * 50_000_000  # 5 s at 20 fps
    a, b = rng.gamma(2.0, 0.1, 100), rng.gamma(2.0, 0.1, 100)
    runs = [
        ("n1", pl.DataFrame({"t_ns": t_ns, "score:s": a, "score:only1": b})),
        ("n2", pl.DataFrame({"t_ns": t_ns, "score:s": b})),
    ]
    fits = fit_nominal_thresholds(runs, ["s", "only1", "absent"], 0.99, benchmark="x")
    assert set(fits) == {"s", "only1"}  # a scorer no run carries gets no threshold
    pooled = fit_nominal_threshold([(t_ns, a), (t_ns, b)], 0.99)
    assert (fits["s"].threshold, fits["s"].runs, fits["s"].windows) == (pooled.threshold, 2, 10)
    assert fits["only1"].runs == 1 and fits["only1"].windows == 5
