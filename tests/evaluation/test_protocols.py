"""Hand-computable cases of both protocols (shared/design/PROTOCOL.md)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from scipy.stats import gamma

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from workbench.errors import CalibrationError, SchemaError
from workbench.evaluation import EvaluationConfig, detection_metrics, evaluate_frames
from workbench.evaluation.metrics import package_ratio

FAITHFUL = dict(protocol="icst2024", fps=10)


def _windows(result, simulation):
    return result.windows.filter(pl.col("simulation") == simulation).sort("window")


def test_three_window_nominal_case_corrected():
    nominal = make_frames("nom", scores=np.arange(30) / 10.0, role="nominal")
    anomalous = make_frames("anom", scores=np.zeros(40), onsets=[20])
    result = evaluate_frames(
        pl.concat([nominal, anomalous]), EvaluationConfig(confidences=(0.9,), ttfs=(1,))
    )
    w = _windows(result, "nom")
    assert w["value"].to_list() == pytest.approx([0.9, 1.9, 2.9])
    shape, _, scale = gamma.fit([0.9, 1.9, 2.9], floc=0)
    th = result.thresholds.row(0, named=True)
    assert th["threshold"] == pytest.approx(gamma.ppf(0.9, shape, scale=scale), rel=1e-12)
    assert th["n_windows"] == 3
    mean = evaluate_frames(
        pl.concat([nominal, anomalous]),
        EvaluationConfig(confidences=(0.9,), ttfs=(1,), aggregation="mean"),
    )
    assert _windows(mean, "nom")["value"].to_list() == pytest.approx([0.45, 1.45, 2.45])


@pytest.mark.parametrize("n, expected", [(35, [0.45, 1.45, 2.45]), (30, [0.45, 1.45, 2.35])])
def test_three_window_nominal_case_faithful(n, expected):
    # rolling mean over 10 frames of 0, 0.1, 0.2, ...: sma[i] = i/20 for i < 10, (i - 4.5)/10 after.
    # n=35: drop 4 rows, emit max(sma[i-10:i]) at i = 10, 20, 30.
    # n=30: at 10, 20 and the last index 29.
    nominal = make_frames("nom", scores=np.arange(n) / 10.0, role="nominal")
    anomalous = make_frames("anom", scores=np.zeros(40), onsets=[20])
    result = evaluate_frames(
        pl.concat([nominal, anomalous]), EvaluationConfig(confidences=(0.9,), ttfs=(1,), **FAITHFUL)
    )
    assert _windows(result, "nom")["value"].to_list() == pytest.approx(expected, rel=1e-12)


def _accumulation_case():
    scores = np.zeros(150)
    scores[40:50] = 100.0  # only the first failure's window is alarming
    anomalous = make_frames("anom", scores=scores, onsets=[50, 100])
    nominal = make_frames("nom", scores=nominal_scores(300), role="nominal")
    return pl.concat([nominal, anomalous])


def _outcomes(result, simulation="anom", ttf=1.0):
    rows = result.failures.filter(
        (pl.col("simulation") == simulation) & (pl.col("ttf") == ttf)
    ).sort("confidence", "failure")
    return rows.filter(pl.col("confidence") == rows["confidence"][0])["outcome"].to_list()


def test_accumulation_makes_the_protocols_disagree():
    frames = _accumulation_case()
    faithful = evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(1,), **FAITHFUL))
    corrected = evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(1,)))
    # faithful: the second failure is judged on frames 40..49 and 90..99 together
    assert _outcomes(faithful) == ["detected", "detected"]
    assert _outcomes(corrected) == ["detected", "missed"]
    f = faithful.failures.sort("failure")
    assert f["window_first_frame"].to_list() == [40, 90]
    assert f["window_last_frame"].to_list() == [49, 99]
    assert f["window_score"].to_list() == [100.0, 0.0]
    assert f["score"].to_list() == [100.0, 100.0]


def test_window_before_the_start_is_undetectable_both_ways():
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(200), role="nominal"),
            make_frames("anom", scores=np.ones(60), onsets=[5, 30]),
        ]
    )
    for config in (
        EvaluationConfig(confidences=(0.95,), ttfs=(1,)),
        EvaluationConfig(confidences=(0.95,), ttfs=(1,), **FAITHFUL),
    ):
        result = evaluate_frames(frames, config)
        assert _outcomes(result)[0] == "undetectable"
        assert result.failures.sort("failure")["reason"][0] == "before_start"


def test_overlap_with_an_earlier_failure_is_undetectable_both_ways():
    # first failure off-track for frames 50..69; the second's window (65..74) holds five of them
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(200), role="nominal"),
            make_frames("anom", scores=np.ones(120), onsets=[50, 75], run=20),
        ]
    )
    for config in (
        EvaluationConfig(confidences=(0.95,), ttfs=(1,)),
        EvaluationConfig(confidences=(0.95,), ttfs=(1,), **FAITHFUL),
    ):
        result = evaluate_frames(frames, config)
        assert _outcomes(result)[1] == "undetectable"
        assert result.failures.sort("failure")["reason"][1] == "overlaps_failure"


def test_faithful_tolerates_two_off_track_frames_the_corrected_none():
    # ttf=2: the second failure's window holds frame 50 (off-track, earlier failure)
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(200), role="nominal"),
            make_frames("anom", scores=np.ones(100), onsets=[50, 61]),
        ]
    )
    faithful = evaluate_frames(frames, EvaluationConfig(confidences=(0.95,), ttfs=(2,), **FAITHFUL))
    corrected = evaluate_frames(frames, EvaluationConfig(confidences=(0.95,), ttfs=(2,)))
    assert _outcomes(faithful, ttf=2.0)[1] != "undetectable"
    assert _outcomes(corrected, ttf=2.0)[1] == "undetectable"


def test_faithful_marks_accepted_windows_in_its_working_copy():
    # ttf=1: the first window (40..50) is written as ones; the second window 48..58 then sums to 4
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(200), role="nominal"),
            make_frames("anom", scores=np.full(100, 100.0), onsets=[50, 58]),
        ]
    )
    faithful = evaluate_frames(frames, EvaluationConfig(confidences=(0.95,), ttfs=(1,), **FAITHFUL))
    assert _outcomes(faithful) == ["detected", "undetectable"]


def test_f3_on_counts_done_on_paper():
    m = detection_metrics(tp=3, fn=1, fp=2, tn=10)
    assert m["precision"] == pytest.approx(0.6)
    assert m["recall"] == pytest.approx(0.75)
    assert m["f3"] == pytest.approx(3 / 4.1)
    assert m["fpr"] == pytest.approx(2 / 12)
    # the corrected protocol: FPR whatever TP is; nothing detectable, no recall and no F3
    assert detection_metrics(tp=0, fn=4, fp=2, tn=10) == {
        "precision": 0.0,
        "recall": 0.0,
        "f3": 0.0,
        "fpr": pytest.approx(2 / 12),
    }
    assert detection_metrics(tp=0, fn=0, fp=0, tn=10) == {
        "precision": None,
        "recall": None,
        "f3": None,
        "fpr": 0.0,
    }
    # the package's convention (faithful protocol): every ratio 0 when TP is 0
    assert detection_metrics(tp=0, fn=4, fp=2, tn=10, convention=package_ratio) == {
        "precision": 0.0,
        "recall": 0.0,
        "f3": 0.0,
        "fpr": 0.0,
    }


def test_summary_counts_and_metrics_of_the_accumulation_case():
    frames = _accumulation_case()
    result = evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(1,), **FAITHFUL))
    nominal_fp = int(
        (
            result.windows.filter(pl.col("role") == "nominal")["value"]
            > result.thresholds["threshold"][0]
        ).sum()
    )
    row = result.summary.filter((pl.col("level") == "simulation") & (pl.col("ttf") == 1.0)).row(
        0, named=True
    )
    assert (row["tp"], row["fn"], row["undetectable"], row["fp"]) == (2, 0, 0, nominal_fp)
    assert row["precision"] == pytest.approx(2 / (2 + nominal_fp))
    assert row["f3"] == pytest.approx(2 / (2 + 0.1 * nominal_fp))
    micro = result.summary.filter(
        (pl.col("level") == "benchmark") & (pl.col("averaging") == "micro") & (pl.col("ttf") == 1.0)
    )
    assert micro["tp"].to_list() == [2]


def test_corrected_false_alarms_on_anomalous_runs_skip_off_track_and_the_guard():
    scores = np.zeros(100)
    scores[20:30] = 50.0  # window 2: a false alarm
    scores[60:70] = 50.0  # window 6: within 3 s before the onset at 8.0 s, not counted
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300), role="nominal"),
            make_frames("anom", scores=scores, onsets=[80], run=5),
        ]
    )
    result = evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(1,)))
    w = _windows(result, "anom")
    assert w.filter(pl.col("eligible"))["window"].to_list() == [0, 1, 2, 3, 4, 9]
    row = result.summary.filter((pl.col("level") == "simulation") & (pl.col("ttf") == 1.0)).row(
        0, named=True
    )
    assert (row["fp_anomalous"], row["tn_anomalous"]) == (1, 5)
    assert row["fp"] == row["fp_nominal"] + 1
    faithful = evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(1,), **FAITHFUL))
    assert faithful.summary.filter(pl.col("level") == "simulation")["fp_anomalous"].sum() == 0


def test_explicit_calibration_mapping():
    frames = pl.concat(
        [
            make_frames("nom-a", scores=nominal_scores(200, 1), benchmark="other", role="nominal"),
            make_frames("anom", scores=np.ones(80), onsets=[40]),
        ]
    )
    with pytest.raises(CalibrationError, match="benchmark 'bench' has no nominal simulation"):
        evaluate_frames(frames, EvaluationConfig())
    result = evaluate_frames(frames, EvaluationConfig(calibration={"bench": ["nom-a"]}))
    assert result.thresholds["nominal_simulations"][0].to_list() == ["nom-a"]
    with pytest.raises(CalibrationError, match="not among the inputs"):
        evaluate_frames(frames, EvaluationConfig(calibration={"bench": ["missing"]}))


def test_all_zero_nominal_scores_are_a_calibration_error():
    frames = pl.concat(
        [
            make_frames("nom", scores=np.zeros(100), role="nominal"),
            make_frames("anom", scores=np.ones(80), onsets=[40]),
        ]
    )
    with pytest.raises(
        CalibrationError, match="scorer 's', benchmark 'bench', nominal simulation\\(s\\) nom"
    ):
        evaluate_frames(frames, EvaluationConfig())


def test_a_simulation_without_the_scorer_is_a_calibration_error():
    frames = pl.concat(
        [
            make_frames(
                "nom",
                scores={"a": nominal_scores(100), "b": nominal_scores(100, 2)},
                role="nominal",
            ),
            make_frames("anom", scores={"a": np.ones(80)}, onsets=[40]),
        ],
        how="diagonal",
    )
    with pytest.raises(CalibrationError, match="anom lacks 'b'"):
        evaluate_frames(frames, EvaluationConfig())
    assert evaluate_frames(frames, EvaluationConfig(), scorers=["a"]).thresholds[
        "scorer"
    ].unique().to_list() == ["a"]


def test_missing_columns_are_schema_errors():
    with pytest.raises(SchemaError, match="off_track"):
        evaluate_frames(make_frames("x", scores=np.ones(10)).drop("off_track"))


def test_two_scorers_are_compared():
    rng = np.random.default_rng(0)
    parts = [
        make_frames(
            "nom", scores={"a": nominal_scores(300), "b": nominal_scores(300, 5)}, role="nominal"
        )
    ]
    for k in range(4):
        parts.append(
            make_frames(
                f"anom{k}",
                scores={"a": rng.gamma(4, 1.0, 200), "b": rng.gamma(4, 0.25, 200)},
                onsets=[60, 150],
            )
        )
    result = evaluate_frames(pl.concat(parts), EvaluationConfig(ttfs=(1, 2)))
    c = result.comparisons
    assert set(c["benchmark"].to_list()) == {"bench", "all"}
    # both scorers on the same simulations: paired tests at each confidence level, no
    # Mann-Whitney; the unit is a simulation (4, not 4 x 2 TTF rows)
    assert set(c["test"].to_list()) == {"wilcoxon", "sign_flip"}
    wilcoxon = c.filter(pl.col("test") == "wilcoxon")
    assert wilcoxon.height == 2 * len(result.config.confidences)
    assert (wilcoxon["n_a"] <= 4).all() and (wilcoxon["n_b"] == wilcoxon["n_a"]).all()
    assert (c["method_a"] == "a").all() and (c["method_b"] == "b").all()
    assert result.auc.filter(pl.col("level") == "window").height == 2 * 2
    assert result.auc.filter(pl.col("level") == "frame").height == 4 * 2 * 2


def test_faithful_fps_is_max_frame_over_whole_seconds():
    # 100 frames at 10 fps: max(frame) = 99, max(time) = 9 whole seconds -> 11 fps
    # (the package's rule)
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300), role="nominal"),
            make_frames("anom", scores=np.ones(100), onsets=[60]),
        ]
    )
    result = evaluate_frames(frames, EvaluationConfig(protocol="icst2024"))
    fps = dict(result.simulations.select("simulation", "fps").iter_rows())
    assert fps == {"nom": 299 // 29, "anom": 11.0}
    corrected = evaluate_frames(frames, EvaluationConfig())
    assert dict(corrected.simulations.select("simulation", "fps").iter_rows())[
        "anom"
    ] == pytest.approx(10.0)


def test_nominal_only_inputs_still_give_thresholds():
    frames = make_frames("nom", scores=nominal_scores(300), role="nominal", benchmark="track1")
    result = evaluate_frames(frames, EvaluationConfig(confidences=(0.95, 0.99)))
    assert result.thresholds.select("benchmark", "confidence").rows() == [
        ("track1", 0.95),
        ("track1", 0.99),
    ]
    assert result.failures.height == 0
