"""Every row of a summary worked out by hand: per simulation, per benchmark and over all of
them, micro and macro, per TTF and averaged over the TTFs (PROTOCOL.md, "Aggregation")."""

from __future__ import annotations

import warnings

import polars as pl
import pytest

from tests.evaluation.evaluation_factories import two_benchmark_campaign, where
from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.evaluation.metrics import metric_names
from workbench.evaluation.summary import summary_columns
from workbench.evaluation.uncertainty import interval_columns

# (level, benchmark, simulation, averaging, ttf) -> counts and metrics
# per simulation: x1 TTF 1: TP 1, FN 1, FP 0 + 1, TN 30 + 11; TTF 2: both missed
EXPECTED = {
    ("simulation", "x", "x1", "none", 1.0): dict(
        failures=2, tp=1, fn=1, undetectable=0, fp_nominal=0, tn_nominal=30,
        fp_anomalous=1, tn_anomalous=11, fp=1, tn=41, n_simulations=1,
        precision=1 / 2, recall=1 / 2, f3=1 / 2, fpr=1 / 42,
    ),
    ("simulation", "x", "x1", "none", 2.0): dict(
        failures=2, tp=0, fn=2, fp=1, tn=41, precision=0.0, recall=0.0, f3=0.0, fpr=1 / 42,
    ),
    # no failure, no alarm: only the FPR is defined
    ("simulation", "x", "x2", "none", 1.0): dict(
        failures=0, tp=0, fn=0, fp_anomalous=0, tn_anomalous=10, fp=0, tn=40,
        precision=None, recall=None, f3=None, fpr=0.0,
    ),
    ("simulation", "y", "y1", "none", 2.0): dict(
        failures=1, tp=1, fn=0, fp=0, tn=36, precision=1.0, recall=1.0, f3=1.0, fpr=0.0,
    ),
    # a simulation's mean over the TTFs where a metric is defined (no counts)
    ("simulation", "x", "x1", "none", None): dict(
        tp=None, n_simulations=1, precision=1 / 4, recall=1 / 4, f3=1 / 4, fpr=1 / 42,
    ),
    ("simulation", "x", "x2", "none", None): dict(
        precision=None, recall=None, f3=None, fpr=0.0,
    ),
    # benchmark x pooled: nominal TN 30 counted once, anomalous TN 11 + 10
    ("benchmark", "x", None, "micro", 1.0): dict(
        failures=2, tp=1, fn=1, undetectable=0, fp_nominal=0, tn_nominal=30,
        fp_anomalous=1, tn_anomalous=21, fp=1, tn=51, n_simulations=2,
        precision=1 / 2, recall=1 / 2, f3=1 / 2, fpr=1 / 52,
    ),
    ("benchmark", "x", None, "micro", 2.0): dict(
        tp=0, fn=2, fp=1, tn=51, precision=0.0, recall=0.0, f3=0.0, fpr=1 / 52,
    ),
    # macro: means over the simulations where each metric is defined (x2: FPR only);
    # n_simulations counts those with a detectable failure
    ("benchmark", "x", None, "macro", 1.0): dict(
        tp=1, fn=1, fp=1, tn=51, n_simulations=1,
        precision=1 / 2, recall=1 / 2, f3=1 / 2, fpr=(1 / 42 + 0) / 2,
    ),
    ("benchmark", "x", None, "micro", None): dict(
        tp=None, n_simulations=2, precision=1 / 4, recall=1 / 4, f3=1 / 4, fpr=1 / 52,
    ),
    ("benchmark", "x", None, "macro", None): dict(
        tp=None, n_simulations=1, precision=1 / 4, recall=1 / 4, f3=1 / 4, fpr=1 / 84,
    ),
    ("benchmark", "y", None, "micro", 1.0): dict(
        tp=1, fn=0, fp=0, tn=36, n_simulations=1, precision=1.0, recall=1.0, f3=1.0, fpr=0.0,
    ),
    # every benchmark pooled: TP 1 + 1, nominal TN 30 + 30, anomalous TN 11 + 10 + 6
    ("all", "all", None, "micro", 1.0): dict(
        failures=3, tp=2, fn=1, undetectable=0, fp_nominal=0, tn_nominal=60,
        fp_anomalous=1, tn_anomalous=27, fp=1, tn=87, n_simulations=3,
        precision=2 / 3, recall=2 / 3, f3=2 / 3, fpr=1 / 88,
    ),
    ("all", "all", None, "micro", 2.0): dict(
        tp=1, fn=2, fp=1, tn=87, precision=1 / 2, recall=1 / 3, f3=1 / (1 + 0.1 + 1.8),
        fpr=1 / 88,
    ),
    ("all", "all", None, "macro", 1.0): dict(
        n_simulations=2, precision=3 / 4, recall=3 / 4, f3=3 / 4, fpr=(1 / 42) / 3,
    ),
    ("all", "all", None, "macro", 2.0): dict(
        n_simulations=2, precision=1 / 2, recall=1 / 2, f3=1 / 2, fpr=(1 / 42) / 3,
    ),
    ("all", "all", None, "micro", None): dict(
        n_simulations=3, precision=(2 / 3 + 1 / 2) / 2, recall=(2 / 3 + 1 / 3) / 2,
        f3=(2 / 3 + 1 / 2.9) / 2, fpr=1 / 88,
    ),
    # per-simulation means over the TTFs (x1 1/4, y1 1), then over the simulations
    ("all", "all", None, "macro", None): dict(
        n_simulations=2, precision=(1 / 4 + 1) / 2, recall=(1 / 4 + 1) / 2,
        f3=(1 / 4 + 1) / 2, fpr=(1 / 42) / 3,
    ),
}  # fmt: skip


def _summary(**config) -> pl.DataFrame:
    config = EvaluationConfig(confidences=(0.99999,), ttfs=(1, 2), **config)
    return evaluate_frames(two_benchmark_campaign(), config, compare=False).summary


# function scope, not module: mutation testing credits a function to the tests that call it,
# and a module fixture calls it in the first of them only
@pytest.fixture
def summary() -> pl.DataFrame:
    return _summary()


# function scope, not module: mutation testing credits a function to the tests that call it,
# and a module fixture calls it in the first of them only
@pytest.fixture
def faithful_summary() -> pl.DataFrame:
    return _summary(protocol="icst2024", fps=10)


def _check_row(summary: pl.DataFrame, key: tuple, expected: dict) -> None:
    level, benchmark, simulation, averaging, ttf = key
    rows = summary.filter(
        where(level=level, benchmark=benchmark, simulation=simulation, averaging=averaging, ttf=ttf)
    )
    assert rows.height == 1, rows
    row = rows.row(0, named=True)
    assert row["confidence"] == 0.99999
    for column, value in expected.items():
        if value is None or isinstance(value, int):
            assert row[column] == value, column
        else:
            assert row[column] == pytest.approx(value, rel=1e-12), column


@pytest.mark.parametrize("key", list(EXPECTED), ids=lambda k: "-".join(map(str, k)))
def test_summary_row_by_hand(summary, key):
    assert summary["protocol"].unique().to_list() == ["corrected"]
    _check_row(summary, key, EXPECTED[key])


def test_summary_has_every_row_and_column_once(summary):
    # per simulation: 3 simulations x (2 TTFs + their mean); per benchmark: 2 x 2 averagings x
    # (2 + 1); all: 2 averagings x (2 + 1)
    assert summary.columns == [*summary_columns(), *interval_columns(metric_names())]
    assert summary.group_by("level").len().sort("level").rows() == [
        ("all", 6),
        ("benchmark", 12),
        ("simulation", 9),
    ]
    assert summary.select(pl.col("n_simulations").is_null().sum()).item() == 0
    assert summary["n_simulations"].dtype == pl.Int64
    ordered = summary.sort(
        "scorer", "level", "averaging", "benchmark", "simulation", "confidence", "ttf",
        nulls_last=True,
    )  # fmt: skip
    assert summary.equals(ordered)


# The same campaign under the faithful protocol: x1's second failure at TTF 1 is judged on both
# windows (detected); false alarms on nominal runs only (none); every ratio 0 when TP is 0.
FAITHFUL_EXPECTED = {
    ("simulation", "x", "x1", "none", 1.0): dict(
        tp=2, fn=0, fp_anomalous=0, tn_anomalous=0, fp=0, tn=30,
        precision=1.0, recall=1.0, f3=1.0, fpr=0.0,
    ),
    ("simulation", "x", "x1", "none", 2.0): dict(
        tp=0, fn=2, fp=0, tn=30, precision=0.0, recall=0.0, f3=0.0, fpr=0.0,
    ),
    ("simulation", "x", "x2", "none", 1.0): dict(
        tp=0, fn=0, fp=0, tn=30, precision=0.0, recall=0.0, f3=0.0, fpr=0.0,
    ),
    ("benchmark", "x", None, "micro", 2.0): dict(
        tp=0, fn=2, fp=0, tn=30, precision=0.0, recall=0.0, f3=0.0, fpr=0.0,
    ),
    # macro means skip what is undefined (x2: no TP + FP, no failure), whatever the convention
    ("benchmark", "x", None, "macro", 1.0): dict(
        n_simulations=1, precision=1.0, recall=1.0, f3=1.0, fpr=0.0,
    ),
    ("all", "all", None, "micro", 1.0): dict(
        tp=3, fn=0, fp=0, tn=60, n_simulations=3, precision=1.0, recall=1.0, f3=1.0,
    ),
}  # fmt: skip


@pytest.mark.parametrize("key", list(FAITHFUL_EXPECTED), ids=lambda k: "-".join(map(str, k)))
def test_faithful_summary_row_by_hand(faithful_summary, key):
    assert faithful_summary["protocol"].unique().to_list() == ["icst2024"]
    _check_row(faithful_summary, key, FAITHFUL_EXPECTED[key])


def test_an_evaluation_warns_about_nothing():
    # e.g. polars warns when asked to check the sortedness of an as-of join by groups
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _summary()
    assert [str(w.message) for w in caught] == []


def test_summary_is_ordered_by_scorer_level_averaging_benchmark_simulation_confidence_ttf():
    # two scorers and two confidence levels; x1 and x2 renamed z1 and z2, so that the
    # simulations of benchmark x sort after y's (a1) by name but before them by benchmark
    names = {"x1": "z1", "x2": "z2", "y1": "a1"}
    frames = two_benchmark_campaign().with_columns(
        pl.col("simulation").replace(names), (pl.col("score:s") * 2).alias("score:r")
    )
    config = EvaluationConfig(confidences=(0.9999, 0.99999), ttfs=(1, 2))
    summary = evaluate_frames(frames, config, compare=False).summary
    keys = ["scorer", "level", "averaging", "benchmark", "simulation", "confidence", "ttf"]
    rows = summary.select(keys).rows()

    def nulls_last(row):
        return [(value is None, value) for value in row]

    assert len(set(rows)) == len(rows) == 2 * 2 * (9 + 12 + 6)
    assert rows == sorted(rows, key=nulls_last)
    assert summary.filter(pl.col("level") == "simulation")["simulation"].unique(
        maintain_order=True
    ).to_list() == ["z1", "z2", "a1"]


def test_micro_by_pools_a_group_of_runs_across_benchmarks_by_hand(summary):
    """x1 and y1 in one group: their counts add, and each benchmark's nominal windows count
    once (30 + 30 TN); x2 alone keeps its benchmark's 30 nominal TN. The mean over TTF is the
    mean of the TTF rows."""
    from workbench.evaluation.protocols import get_protocol
    from workbench.evaluation.summary import micro_by

    per_sim = summary.filter(pl.col("level") == "simulation").with_columns(
        pl.col("simulation").replace_strict({"x1": "g", "y1": "g", "x2": "h"}).alias("group")
    )
    rows = micro_by(per_sim, "group", get_protocol("corrected"))
    assert rows.height == 6  # 2 groups x (2 TTFs + their mean)
    g1 = rows.filter(where(group="g", ttf=1.0)).row(0, named=True)
    # TTF 1: x1 TP 1 FN 1 FP 1 TN 11, y1 TP 1 TN 6, nominal TN 30 (x) + 30 (y)
    assert (g1["tp"], g1["fn"], g1["fp"], g1["tn"], g1["n_simulations"]) == (2, 1, 1, 77, 2)
    assert g1["precision"] == pytest.approx(2 / 3) and g1["recall"] == pytest.approx(2 / 3)
    assert g1["f3"] == pytest.approx(2 / 3) and g1["fpr"] == pytest.approx(1 / 78)
    g2 = rows.filter(where(group="g", ttf=2.0)).row(0, named=True)
    # TTF 2: x1's failures both missed, y1's detected
    assert (g2["tp"], g2["fn"], g2["fp"], g2["tn"]) == (1, 2, 1, 77)
    mean = rows.filter(where(group="g", ttf=None)).row(0, named=True)
    assert mean["f3"] == pytest.approx((2 / 3 + 1 / (1 + 0.1 + 1.8)) / 2)
    h = rows.filter(where(group="h", ttf=1.0)).row(0, named=True)
    assert (h["tp"], h["fn"], h["fp"], h["tn"]) == (0, 0, 0, 40)
    assert h["recall"] is None and h["fpr"] == 0.0
