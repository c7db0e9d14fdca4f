"""Aggregation (PROTOCOL.md): simulations without failures, FPR without detections, the `all`
rows, the per-frame AUC's frame rate; hand-computable cases."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from workbench.evaluation import EvaluationConfig, evaluate_frames

HIGH = dict(confidences=(0.99999,), ttfs=(1,))


def _row(summary: pl.DataFrame, **where) -> dict:
    rows = summary.filter(pl.all_horizontal([pl.col(k) == v for k, v in where.items()]))
    assert rows.height == 1, rows
    return rows.row(0, named=True)


def _with_and_without_a_failure_free_run(protocol: str):
    # anom1 at 10 fps: onsets at 5 s and 15 s; only the window [4, 5) s before the first is
    # alarming, and no false alarm anywhere (scores 0 elsewhere, far below a threshold at
    # 0.99999): corrected TP 1, FN 1: precision 1, recall 1/2, F3 = 1 / (1 + 0.9) at TTF 1.
    scores = np.zeros(200)
    scores[40:50] = 1000.0
    nominal = make_frames("nom", scores=nominal_scores(300), role="nominal")
    anom1 = make_frames("anom1", scores=scores, onsets=[50, 150])
    quiet = make_frames("quiet", scores=np.zeros(200))  # anomalous, no failure, no alarm
    config = EvaluationConfig(
        protocol=protocol, **HIGH, **({"fps": 10} if protocol == "icst2024" else {})
    )
    with_quiet = evaluate_frames(pl.concat([nominal, anom1, quiet]), config).summary
    without = evaluate_frames(pl.concat([nominal, anom1]), config).summary
    return with_quiet, without


@pytest.mark.parametrize("protocol", ["corrected", "icst2024"])
def test_a_failure_free_run_has_no_recall_and_does_not_move_the_macro_rows(protocol):
    with_quiet, without = _with_and_without_a_failure_free_run(protocol)
    quiet = _row(with_quiet, level="simulation", simulation="quiet", ttf=1.0)
    assert (quiet["failures"], quiet["tp"], quiet["fp"]) == (0, 0, 0)
    if protocol == "corrected":
        assert (quiet["precision"], quiet["recall"], quiet["f3"]) == (None, None, None)
        assert quiet["fpr"] == 0.0
    else:  # the package's convention in its per-simulation rows: every ratio 0 when TP is 0
        assert (quiet["precision"], quiet["recall"], quiet["f3"]) == (0.0, 0.0, 0.0)
    for ttf in (1.0, None):
        where = dict(level="benchmark", averaging="macro")
        a = with_quiet.filter(pl.col("ttf").is_null() if ttf is None else pl.col("ttf") == ttf)
        b = without.filter(pl.col("ttf").is_null() if ttf is None else pl.col("ttf") == ttf)
        mine, reference = _row(a, **where), _row(b, **where)
        assert mine["n_simulations"] == reference["n_simulations"] == 1
        for metric in ("precision", "recall", "f3"):
            assert mine[metric] == pytest.approx(reference[metric])
    # the faithful protocol judges the second failure on both windows: detected too
    recall, f3 = (0.5, 1 / 1.9) if protocol == "corrected" else (1.0, 1.0)
    macro = _row(with_quiet, level="benchmark", averaging="macro", ttf=1.0)
    assert (macro["precision"], macro["recall"]) == (pytest.approx(1.0), pytest.approx(recall))
    assert macro["f3"] == pytest.approx(f3)
    micro = _row(with_quiet, level="benchmark", averaging="micro", ttf=1.0)
    assert micro["n_simulations"] == 2  # micro rows pool every simulation
    assert micro["recall"] == pytest.approx(recall)


def _missed_with_false_alarms(protocol: str):
    # 20 s at 10 fps, one failure at 15 s (window [14, 15) s: scores 0, missed).
    # Corrected protocol, eligible windows: not off track (15), not within 3 s before the onset
    # (12, 13, 14): windows 0..11 and 16..19, 16 in all; windows 0 and 1 alarm: FP 2, TN 14.
    scores = np.zeros(200)
    scores[0:20] = 1000.0
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300), role="nominal"),
            make_frames("anom", scores=scores, onsets=[150]),
        ]
    )
    extra = {"fps": 10} if protocol == "icst2024" else {}
    result = evaluate_frames(frames, EvaluationConfig(protocol=protocol, **HIGH, **extra))
    return _row(result.summary, level="simulation", simulation="anom", ttf=1.0)


def test_fpr_of_the_corrected_protocol_does_not_need_a_detection():
    row = _missed_with_false_alarms("corrected")
    assert (row["tp"], row["fn"]) == (0, 1)
    assert (row["fp_nominal"], row["tn_nominal"]) == (0, 30)  # 30 nominal windows, none alarms
    assert (row["fp_anomalous"], row["tn_anomalous"]) == (2, 14)
    assert row["fpr"] == pytest.approx(2 / 46)
    assert (row["precision"], row["recall"], row["f3"]) == (0.0, 0.0, 0.0)
    # the faithful protocol keeps the package's "0 when TP is 0" (and counts nominal FP only)
    assert _missed_with_false_alarms("icst2024")["fpr"] == 0.0


def test_the_all_rows_count_a_shared_nominal_simulation_once():
    # ood and mutants are both calibrated on "nom"; at 0.9 some of its 30 windows alarm
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300, seed=3), role="nominal", benchmark="nom"),
            make_frames("a", scores=np.ones(200), onsets=[100], benchmark="ood"),
            make_frames("b", scores=np.ones(200), onsets=[100], benchmark="mutants"),
        ]
    )
    calibration = {"ood": ("nom",), "mutants": ("nom",)}
    config = EvaluationConfig(confidences=(0.9,), ttfs=(1,), calibration=calibration)
    result = evaluate_frames(frames, config)
    threshold = result.thresholds["threshold"].unique()
    assert threshold.len() == 1  # one calibration set, one threshold
    nominal = result.windows.filter(pl.col("simulation") == "nom")["value"]
    alarms = int((nominal > threshold[0]).sum())
    assert alarms > 0
    for level, benchmark in (("benchmark", "ood"), ("benchmark", "mutants"), ("all", "all")):
        row = _row(result.summary, level=level, benchmark=benchmark, averaging="micro", ttf=1.0)
        assert (row["fp_nominal"], row["tn_nominal"]) == (alarms, 30 - alarms)
    everything = _row(result.summary, level="all", averaging="micro", ttf=1.0)
    anomalous = result.summary.filter((pl.col("level") == "simulation") & (pl.col("ttf") == 1.0))
    assert everything["fp"] == alarms + anomalous["fp_anomalous"].sum()


@pytest.mark.parametrize("protocol, span_per_s", [("icst2024", 15), ("corrected", 35)])
def test_frame_auc_labels_15_frames_a_second_in_the_faithful_protocol(protocol, span_per_s):
    # a 35 fps simulation with one failure at frame 400: positives are the frames
    # [400 - span, 400] (one frame off track), span = 15 * s (the package) or 35 * s
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(700), role="nominal", fps=35.0),
            make_frames("anom", scores=nominal_scores(700, seed=1), onsets=[400], fps=35.0),
        ]
    )
    extra = {"fps": 35} if protocol == "icst2024" else {}
    config = EvaluationConfig(protocol=protocol, confidences=(0.95,), ttfs=(1, 2), **extra)
    auc = evaluate_frames(frames, config).auc.filter(pl.col("level") == "frame").sort("ttf")
    assert auc["n_positive"].to_list() == [span_per_s + 1, 2 * span_per_s + 1]
