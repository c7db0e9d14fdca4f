"""Cluster-bootstrap intervals, margins over the reference, held-out false-alarm rates, the
leave-one-family-out operating point and the statistical tools behind them."""

from __future__ import annotations

import json
import math

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from tests.evaluation.test_evaluate_cli import _logs
from workbench.cli.main import app
from workbench.errors import ConfigError
from workbench.evaluation import EvaluationConfig, auc_pr, auc_roc, evaluate_frames
from workbench.evaluation.auc_uncertainty import weighted_aucs
from workbench.evaluation.inference import (
    a12,
    a12_magnitude,
    holm,
    sign_flip_test,
    wilson_interval,
)
from workbench.evaluation.metrics import detection_metrics, metric_exprs
from workbench.evaluation.operating import operating_points
from workbench.evaluation.protocols import get_protocol
from workbench.evaluation.uncertainty import (
    BootstrapConfig,
    simulation_clusters,
    simulation_weights,
)

ALARM = 1000.0
CONFIG = EvaluationConfig(confidences=(0.95, 0.999), ttfs=(1.0, 2.0))


def _anomalous(name: str, alarm_at: list[int], condition: str, scorers=("a",)) -> pl.DataFrame:
    """20 s at 10 fps, failures at 8 s and 16 s; ``ALARM`` over the frames ``alarm_at``."""
    scores = np.zeros(200)
    scores[alarm_at] = ALARM
    frames = make_frames(name, scores={s: scores for s in scorers}, onsets=[80, 160])
    return frames.with_columns(pl.lit(condition).alias("condition"))


def _nominal(scorers=("a",), name: str = "nom", seed: int = 1) -> pl.DataFrame:
    return make_frames(
        name, scores={s: nominal_scores(300, seed=seed) for s in scorers}, role="nominal"
    )


def _campaign(parts: list[pl.DataFrame]) -> pl.DataFrame:
    """Nominal runs log no condition: their column is null."""
    return pl.concat(parts, how="diagonal_relaxed")


def _micro(summary: pl.DataFrame, **keys) -> pl.DataFrame:
    rows = summary.filter((pl.col("level") == "all") & (pl.col("averaging") == "micro"))
    for column, value in keys.items():
        rows = rows.filter(pl.col(column).is_null() if value is None else pl.col(column) == value)
    return rows


def test_identical_clusters_give_intervals_of_zero_width():
    # three runs alike in every count: any resample pools the same ratios
    runs = [_anomalous(f"s{i}", list(range(70, 75)), f"c{i}") for i in range(3)]
    result = evaluate_frames(_campaign([_nominal(), *runs]), CONFIG, bootstrap=BootstrapConfig())
    pooled = result.summary.filter(pl.col("level") != "simulation")
    for metric in ("precision", "recall", "f3", "fpr"):
        defined = pooled.filter(pl.col(metric).is_not_null())
        assert defined.height > 0
        assert (defined[f"{metric}_ci_low"] - defined[metric]).abs().max() < 1e-12
        assert (defined[f"{metric}_ci_high"] - defined[metric]).abs().max() < 1e-12
    per_sim = result.summary.filter(pl.col("level") == "simulation")
    assert per_sim["f3_ci_low"].null_count() == per_sim.height


def test_two_clusters_give_the_interval_of_the_hand_enumeration():
    # s0 detects both failures at TTF 1 (alarms in [7, 8) s and [15, 16) s), s1 none; the
    # resamples are {s0, s0}, {s0, s1}, {s1, s1} with probabilities 1/4, 1/2, 1/4, so the 2.5 %
    # and 97.5 % quantiles are the F3 of {s1, s1} and of {s0, s0}
    s0 = _anomalous("s0", [*range(70, 80), *range(150, 160)], "fog")
    s1 = _anomalous("s1", [], "rain")
    config = EvaluationConfig(confidences=(0.99,), ttfs=(1.0,))
    result = evaluate_frames(
        _campaign([_nominal(), s0, s1]), config, bootstrap=BootstrapConfig(n=4000, seed=3)
    )
    per_sim = result.summary.filter((pl.col("level") == "simulation") & (pl.col("ttf") == 1.0))
    counts = {r["simulation"]: r for r in per_sim.iter_rows(named=True)}
    nominal_fp, nominal_tn = counts["s0"]["fp_nominal"], counts["s0"]["tn_nominal"]

    def f3_twice(name: str) -> float:
        c = counts[name]
        fp = nominal_fp + 2 * c["fp_anomalous"]
        tn = nominal_tn + 2 * c["tn_anomalous"]
        return detection_metrics(2 * c["tp"], 2 * c["fn"], fp, tn)["f3"]

    row = _micro(result.summary, ttf=1.0).row(0, named=True)
    assert (row["f3_ci_low"], row["f3_ci_high"]) == (
        pytest.approx(f3_twice("s1")),
        pytest.approx(f3_twice("s0")),
    )
    assert f3_twice("s1") == 0.0 < row["f3"] < f3_twice("s0")


def test_families_are_condition_names_and_the_seed_fixes_the_draws():
    runs = [
        _anomalous("s0", list(range(70, 80)), "fog"),
        _anomalous("s1", [], "fog"),
        _anomalous("s2", list(range(150, 160)), "rain"),
    ]
    frames = _campaign([_nominal(), *runs])
    clusters = simulation_clusters(frames, "family")
    assert dict(clusters.iter_rows()) == {"nom": "nom", "s0": "fog", "s1": "fog", "s2": "rain"}
    assert dict(simulation_clusters(frames, "simulation").iter_rows())["s1"] == "s1"
    # a run that logs no condition is its own family
    assert dict(simulation_clusters(frames.drop("condition"), "family").iter_rows())["s1"] == "s1"
    first, again, other = (
        simulation_weights(["s0", "s1", "s2"], clusters, BootstrapConfig(n=50, seed=s))
        for s in (7, 7, 8)
    )
    assert (first == again).all() and not (first == other).all()
    # the runs of a family are drawn together; each draw holds as many families as there are
    assert (first[:, 0] == first[:, 1]).all() and (first[:, 1] + first[:, 2] == 2).all()
    with pytest.raises(ConfigError, match="cluster_by"):
        BootstrapConfig(cluster_by="track")
    with pytest.raises(ConfigError, match=">= 0"):
        BootstrapConfig(n=-1)


def test_every_pooled_f3_lies_in_its_interval_on_a_small_campaign():
    rng = np.random.default_rng(5)
    runs = []
    for i in range(9):
        alarms = sorted(rng.choice(200, size=int(rng.integers(0, 30)), replace=False).tolist())
        runs.append(_anomalous(f"s{i}", alarms, ("fog", "rain", "night")[i % 3], ("a", "b")))
    frames = _campaign([_nominal(("a", "b")), *runs])
    result = evaluate_frames(frames, CONFIG, bootstrap=BootstrapConfig(n=500))
    pooled = result.summary.filter((pl.col("level") != "simulation") & pl.col("f3").is_not_null())
    assert (
        (pooled["f3_ci_low"] <= pooled["f3"] + 1e-12)
        & (pooled["f3"] <= pooled["f3_ci_high"] + 1e-12)
    ).all()
    assert (pooled["f3_ci_high"] - pooled["f3_ci_low"]).max() > 0
    # the comparisons' units are simulations (9) or families (3), never (simulation, TTF) rows
    c = result.comparisons
    assert c["n_a"].max() <= 9 and c.filter(pl.col("test") == "sign_flip")["n_a"].max() == 3
    # a12 recomputed from the summary's per-simulation rows
    per_sim = result.summary.filter(
        (pl.col("level") == "simulation") & pl.col("ttf").is_null() & pl.col("f3").is_not_null()
    )
    for row in c.filter(pl.col("benchmark") == "all").iter_rows(named=True):
        at = per_sim.filter(pl.col("confidence") == row["confidence"]).sort("simulation")
        a = at.filter(pl.col("scorer") == row["method_a"])["f3"].to_numpy()
        b = at.filter(pl.col("scorer") == row["method_b"])["f3"].to_numpy()
        assert row["a12"] == pytest.approx(a12(a, b))
    auc = result.auc.filter(pl.col("level") == "window")
    assert (auc["auc_roc_ci_low"] <= auc["auc_roc"] + 1e-12).all()
    assert (auc["auc_pr"] <= auc["auc_pr_ci_high"] + 1e-12).all()


def test_margins_over_the_reference_are_paired():
    # "a" decides as the always_anomalous reference does: ALARM on every anomalous frame, and
    # nominal windows whose maxima alternate 1.0 / 1.2, below the Gamma threshold of both
    # levels (about 1.26 at 0.95); its margin and the margin's interval are exactly 0
    runs = [
        _anomalous(f"s{i}", list(range(200)), f"c{i % 2}", ("a", "b")).with_columns(
            pl.col("score:b") * 0
        )
        for i in range(4)
    ]
    nominal = _nominal(("a", "b")).with_columns(
        pl.Series("score:a", np.repeat(np.tile([1.0, 1.2], 15), 10))
    )
    frames = _campaign([nominal, *runs])
    result = evaluate_frames(
        frames, CONFIG, bootstrap=BootstrapConfig(n=300), references=("always_anomalous",)
    )
    assert (result.summary.filter(pl.col("scorer") == "a")["fp_nominal"].drop_nulls() == 0).all()
    margins = result.margins
    same = margins.filter(pl.col("scorer") == "a")
    assert same.height > 0 and (same["f3_margin"] == 0).all()
    assert (same["f3_margin_ci_low"] == 0).all() and (same["f3_margin_ci_high"] == 0).all()
    assert not same["failure_predictor"].any()
    assert set(margins["kind"]) == {"method"}
    silent = margins.filter((pl.col("scorer") == "b") & (pl.col("level") == "all"))
    row = silent.filter(pl.col("ttf").is_null() & (pl.col("confidence") == 0.95)).row(0, named=True)
    summary = _micro(result.summary, ttf=None, confidence=0.95)
    f3 = dict(zip(summary["scorer"], summary["f3"], strict=True))
    assert row["f3_margin"] == pytest.approx(f3["b"] - f3["always_anomalous"])
    assert row["ci_excludes_zero"] == (row["f3_margin_ci_high"] < 0 or row["f3_margin_ci_low"] > 0)
    # no reference rows: an empty table of the same columns
    plain = evaluate_frames(_campaign([_nominal(), _anomalous("s0", [], "fog")]), CONFIG)
    assert plain.margins.height == 0 and plain.margins.columns == margins.columns


def test_a_run_whose_complement_cannot_be_fitted_is_left_out_of_the_heldout_rate():
    # nom0 varied, nom1 and nom2 all zero: leaving nom0 out leaves no non-zero window to fit,
    # so only nom1 and nom2 are judged (by fits on nom0 and a zero run), 60 windows, no alarm
    zero = np.zeros(300)
    noms = [
        make_frames("nom0", scores={"a": nominal_scores(300, seed=1)}, role="nominal"),
        make_frames("nom1", scores={"a": zero}, role="nominal"),
        make_frames("nom2", scores={"a": zero}, role="nominal"),
    ]
    # one confidence level: the held-out fit needs no second one
    config = EvaluationConfig(confidences=(0.99,), ttfs=(1.0,))
    result = evaluate_frames(_campaign([*noms, _anomalous("s0", [], "fog")]), config)
    row = result.thresholds.row(0, named=True)
    assert (row["heldout_windows"], row["heldout_false_alarm_rate"]) == (60, 0.0)


def test_heldout_false_alarm_rate_leaves_each_nominal_run_out():
    from workbench.evaluation.calibration import is_false_alarm
    from workbench.evaluation.thresholds import fit_gamma_threshold

    noms = [_nominal(name=f"nom{i}", seed=i) for i in range(3)]
    result = evaluate_frames(_campaign([*noms, _anomalous("s0", [], "fog")]), CONFIG)
    windows = result.windows.filter(pl.col("role") == "nominal")
    values = {
        n: windows.filter(pl.col("simulation") == n)["value"].to_numpy()
        for n in windows["simulation"].unique()
    }
    for row in result.thresholds.iter_rows(named=True):
        alarms = 0
        for name, held in values.items():
            others = np.concatenate([v for n, v in values.items() if n != name])
            fit = fit_gamma_threshold(others, CONFIG.confidences[0]).at(row["confidence"])
            alarms += int(is_false_alarm(held, fit.threshold).sum())
        assert row["heldout_windows"] == 90
        assert row["heldout_false_alarm_rate"] == pytest.approx(alarms / 90)
        low, high = wilson_interval(alarms, 90)
        assert (row["heldout_ci_low"], row["heldout_ci_high"]) == (
            pytest.approx(low),
            pytest.approx(high),
        )


def _fold_rows() -> pl.DataFrame:
    """Per-simulation rows of three families (one run each), one TTF, two levels: every run
    detects its failure at 0.9 (10 nominal false alarms of 100), s3 misses it at 0.99 (1 of
    100)."""
    rows = []
    for confidence, fp in ((0.9, 10), (0.99, 1)):
        for sim in ("s1", "s2", "s3"):
            tp = 0 if (sim == "s3" and confidence == 0.99) else 1
            rows.append(
                dict(
                    scorer="m",
                    benchmark="x",
                    simulation=sim,
                    confidence=confidence,
                    ttf=1.0,
                    tp=tp,
                    fn=1 - tp,
                    undetectable=0,
                    failures=1,
                    fp_nominal=fp,
                    tn_nominal=100 - fp,
                    fp_anomalous=0,
                    tn_anomalous=0,
                    fp=fp,
                    tn=100 - fp,
                )
            )
    per_sim = pl.DataFrame(rows).with_columns(
        *metric_exprs(),
        level=pl.lit("simulation"),
        averaging=pl.lit("none"),
        protocol=pl.lit("corrected"),
    )
    # in sample: F3 3 / (3 + 1) at 0.9 against 2 / (2 + 0.1 + 0.9) at 0.99
    overall = pl.DataFrame(
        dict(
            scorer=["m", "m"],
            confidence=[0.9, 0.99],
            f3=[0.75, 2 / 3.0],
            precision=[3 / 13, 2 / 3],
            recall=[1.0, 2 / 3],
        )
    ).with_columns(
        level=pl.lit("all"),
        averaging=pl.lit("micro"),
        benchmark=pl.lit("all"),
        ttf=pl.lit(None, dtype=pl.Float64),
        protocol=pl.lit("corrected"),
    )
    return pl.concat([per_sim, overall], how="diagonal_relaxed")


def test_leave_one_family_out_choice_on_a_constructed_case():
    clusters = pl.DataFrame({"simulation": ["s1", "s2", "s3"], "cluster": ["f", "g", "h"]})
    table = operating_points(_fold_rows(), clusters, get_protocol("corrected"))
    rows = {(r["choice"], r["held_out"]): r for r in table.iter_rows(named=True)}
    assert rows[("in_sample", None)]["confidence"] == 0.9
    # without h (s3), 0.99 wins (F3 2 / 2.1 against 2 / 3); without f or g, 0.9 wins
    assert rows[("out_of_sample", "h")]["confidence"] == 0.99
    assert rows[("out_of_sample", "h")]["f3"] == 0.0
    assert rows[("out_of_sample", "f")]["confidence"] == 0.9
    assert rows[("out_of_sample", "f")]["f3"] == pytest.approx(1 / (1 + 0.1 * 10))
    # pooled: s1, s2 at 0.9 and s3 at 0.99 -> TP 2, FN 1, FP 10 + 1 (each level's nominal once)
    pooled = rows[("out_of_sample", None)]
    assert pooled["f3"] == pytest.approx(2 / (2 + 0.1 * 11 + 0.9))
    assert (pooled["confidence"], pooled["n_folds"]) == (0.9, 3)
    one = operating_points(
        _fold_rows(), clusters.with_columns(cluster=pl.lit("f")), get_protocol("corrected")
    )
    assert one["choice"].to_list() == ["in_sample"]


def test_holm_a12_sign_flip_and_wilson_by_hand():
    # sorted 0.005, 0.01, 0.03, 0.04 (m = 4): 4 * 0.005, 3 * 0.01, 2 * 0.03, max(0.04, 0.06)
    adjusted = holm(np.array([0.01, 0.04, 0.03, 0.005, np.nan]))
    assert adjusted[:4] == pytest.approx([0.03, 0.06, 0.06, 0.02]) and math.isnan(adjusted[4])
    assert holm(np.array([0.5, 0.9])) == pytest.approx([1.0, 1.0])
    # 3 > 1, 3 = 3, 4 > 1, 4 > 3: (3 + 1/2) / 4
    assert a12([3, 4], [1, 3]) == 0.875 and a12([1, 2, 3], [2, 2]) == 0.5
    assert math.isnan(a12([], [1]))
    labels = [a12_magnitude(a) for a in (0.5, 0.56, 0.37, 0.70, 0.71, 0.2, float("nan"))]
    assert labels == ["negligible", "small", "small", "medium", "large", "large", "n/a"]
    # three positive units: of the 8 sign patterns only +++ and --- are as far from 0
    assert sign_flip_test(np.array([1.0, 2.0, 3.0])) == (2.0, 0.25)
    assert sign_flip_test(np.zeros(4))[1] == 1.0
    many = sign_flip_test(np.ones(20), seed=1)
    assert many[1] == pytest.approx(1 / 20_001, rel=0.5)
    # k = 0 of 90: the upper Wilson bound is z^2 / (n + z^2)
    assert wilson_interval(0, 90)[1] == pytest.approx(1.959964**2 / (90 + 1.959964**2))
    assert wilson_interval(0, 0) == (None, None)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(0, 5), min_size=2, max_size=12),
    st.lists(st.integers(0, 3), min_size=2, max_size=12),
    st.data(),
)
def test_weighted_aucs_equal_the_aucs_of_the_repeated_items(scores, weights, data):
    n = min(len(scores), len(weights))
    s, w = np.array(scores[:n], dtype=float), np.array(weights[:n])
    positive = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    roc, pr = weighted_aucs(s, positive, w[None, :].astype(float))
    pos, neg = np.repeat(s[positive], w[positive]), np.repeat(s[~positive], w[~positive])
    if pos.size == 0 or neg.size == 0:
        assert math.isnan(roc[0]) and math.isnan(pr[0])
    else:
        assert roc[0] == pytest.approx(auc_roc(pos, neg))
        assert pr[0] == pytest.approx(auc_pr(pos, neg))


def test_cli_bootstrap_options_and_run_record(tmp_path):
    runner = CliRunner()
    logs = _logs(tmp_path)
    out = tmp_path / "res"
    args = ["evaluate", *map(str, logs), "--out", str(out), "--confidence", "0.9,0.99"]
    result = runner.invoke(
        app,
        [
            *args,
            "--ttf",
            "1",
            "--bootstrap",
            "50",
            "--seed",
            "4",
            "--cluster-by",
            "simulation",
            "-q",
        ],
    )
    assert result.exit_code == 0, result.output
    run = json.loads((out / "run.json").read_text())
    assert run["bootstrap"] == {"n": 50, "seed": 4, "cluster_by": "simulation"}
    for name in ("margins", "operating_points"):
        assert (out / f"{name}.parquet").is_file()
    summary = pl.read_parquet(out / "summary.parquet")
    assert summary.filter(pl.col("level") == "all")["f3_ci_low"].null_count() == 0
    off = runner.invoke(app, [*args, "--bootstrap", "0", "-q"])
    assert off.exit_code == 0, off.output
    assert pl.read_parquet(out / "summary.parquet")["f3_ci_low"].null_count() > 0
    bad = runner.invoke(app, [*args, "--cluster-by", "track"])
    assert bad.exit_code == 2 and "cluster_by" in bad.output


def test_sign_patterns_are_the_product_order_and_the_seeded_sample():
    from itertools import product

    from workbench.evaluation.inference import _sign_patterns

    for n in (1, 2, 5, 16):
        assert np.array_equal(_sign_patterns(n, 0), np.array(list(product((1.0, -1.0), repeat=n))))
    sample = np.random.default_rng(7).choice((1.0, -1.0), size=(20_000, 17))
    assert np.array_equal(_sign_patterns(17, 7), sample)
    # made once and shared: a caller cannot change it
    assert _sign_patterns(17, 7) is _sign_patterns(17, 7)
    assert not _sign_patterns(17, 7).flags.writeable
