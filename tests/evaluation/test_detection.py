"""Detection windows, their scores and the outcome of each failure, by hand (PROTOCOL.md,
"Detection")."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from tests.evaluation.evaluation_factories import make_frames, nominal_scores
from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.evaluation.detection import range_reduce
from workbench.evaluation.protocols import CorrectedProtocol
from workbench.evaluation.protocols.icst2024 import faithful_detection_windows

NAN = float("nan")
S = 1_000_000_000  # ns per second


def test_range_reduce_by_hand():
    values = np.array([1.0, NAN, 3.0, NAN, NAN, 5.0])
    lo, hi = np.array([0, 3, 2]), np.array([3, 5, 6])
    top, count = range_reduce(values, lo, hi, "max")
    assert top.tolist() == pytest.approx([3.0, NAN, 5.0], nan_ok=True)
    assert count.tolist() == [2, 0, 2]
    # the mean of the scored frames only: (1 + 3) / 2, none, (3 + 5) / 2
    mean, count = range_reduce(values, lo, hi, "mean")
    assert mean.tolist() == pytest.approx([2.0, NAN, 4.0], nan_ok=True)
    assert count.tolist() == [2, 0, 2]
    # a range that ends at the last value, and none at all
    assert range_reduce(values, np.array([5]), np.array([6]), "mean")[0].tolist() == [5.0]
    empty, none = range_reduce(values, np.array([], dtype=np.int64), np.array([]), "max")
    assert (empty.size, none.size, none.dtype) == (0, 0, np.int64)


def _corrected_windows(off, t_ns, onset_pos, ttf):
    config = EvaluationConfig(ttfs=(ttf,))
    onset_pos = np.asarray(onset_pos)
    return CorrectedProtocol().detection_windows(
        np.asarray(off, dtype=np.int64), t_ns, onset_pos, t_ns[onset_pos], 10.0, ttf, config
    )


def test_corrected_detection_windows_by_hand():
    # 10 fps with a gap: frames at 0.0 .. 0.9 s and 3.0 .. 3.9 s; the onset at 3.5 s (row 15)
    t = np.concatenate([np.arange(10), np.arange(30, 40)]) * (S // 10)
    off = np.zeros(20)
    off[15:] = 1
    # ttf 3: [0.5, 1.5) s holds rows 5..9
    lo, hi, reason = _corrected_windows(off, t, [15], 3.0)
    assert (lo.tolist(), hi.tolist(), reason.tolist()) == ([5], [10], [None])
    # ttf 2: [1.5, 2.5) s falls in the gap
    lo, hi, reason = _corrected_windows(off, t, [15], 2.0)
    assert (lo.tolist(), hi.tolist(), reason.tolist()) == ([10], [10], ["no_frames"])
    # ttf 4: [-0.5, 0.5) s starts before the first frame
    assert _corrected_windows(off, t, [15], 4.0)[2].tolist() == ["before_start"]
    # an off-track frame at 0.7 s inside the ttf 3 window
    off[7] = 1
    assert _corrected_windows(off, t, [15], 3.0)[2].tolist() == ["overlaps_failure"]


def test_corrected_window_may_start_at_the_first_frame_and_excludes_its_end():
    # 10 fps from 0 s, onset at 3.0 s (row 30); ttf 3: [0, 1) s = rows 0..9 (1.0 s excluded)
    t = np.arange(40) * (S // 10)
    off = np.zeros(40)
    off[30:] = 1
    lo, hi, reason = _corrected_windows(off, t, [30], 3.0)
    assert (lo.tolist(), hi.tolist(), reason.tolist()) == ([0], [10], [None])
    # the frame at the window's end (1.0 s) off track: outside the window, still detectable
    off[10] = 1
    assert _corrected_windows(off, t, [30], 3.0)[2].tolist() == [None]
    # one off-track frame inside a window that starts at the first frame
    off[5] = 1
    assert _corrected_windows(off, t, [30], 3.0)[2].tolist() == ["overlaps_failure"]


def test_faithful_detection_windows_by_hand():
    # fps 10, ttf 1: frames [f - 10, f); the check reads the working copy over [f - 10, f]
    off = np.zeros(40, dtype=np.int64)
    off[[10, 20]] = 1  # two off-track frames in [10, 20] (the onset's own): tolerated
    lo, hi, reason = faithful_detection_windows(off, np.array([20]), 10.0, 1.0)
    assert (lo.tolist(), hi.tolist(), reason.tolist()) == ([10], [20], [None])
    off[15] = 1  # three: overlaps an earlier failure
    assert faithful_detection_windows(off, np.array([20]), 10.0, 1.0)[2].tolist() == [
        "overlaps_failure"
    ]
    # an onset at frame 10 has its window from frame 0; at frame 9 it would start before it
    lo, hi, reason = faithful_detection_windows(np.zeros(40), np.array([9, 10]), 10.0, 1.0)
    assert (lo.tolist(), hi.tolist(), reason.tolist()) == ([0, 0], [0, 10], ["before_start", None])
    # frame counts: int(fps) frames a second (10.9 -> 10); ttf 2: [f - 20, f - 10), checked
    # over [5, 15]: off-track frames at 16..18 are outside it
    off = np.zeros(40, dtype=np.int64)
    off[16:19] = 1
    lo, hi, reason = faithful_detection_windows(off, np.array([25]), 10.9, 2.0)
    assert (lo.tolist(), hi.tolist(), reason.tolist()) == ([5], [15], [None])
    # the check ends at the onset: a run going on after it is not counted
    off = np.zeros(40, dtype=np.int64)
    off[[10, 20, 21]] = 1
    assert faithful_detection_windows(off, np.array([20]), 10.0, 1.0)[2].tolist() == [None]


def test_faithful_windows_are_written_as_ones_into_the_working_copy():
    # ttf 1: the window [10, 20] of the onset at 20 is accepted and written as ones. The onset
    # at 30 then reads [20, 30]: frame 20 (written) and its own onset, 2: detectable; the onset
    # at 29 reads [19, 29]: frames 19 and 20 (written) and its own onset, 3: overlaps
    def reasons(onsets):
        off = np.zeros(40, dtype=np.int64)
        off[onsets] = 1
        return faithful_detection_windows(off, np.array(onsets), 10.0, 1.0)[2].tolist()

    assert reasons([20, 30]) == [None, None]
    assert reasons([20, 29]) == [None, "overlaps_failure"]


def _one_failure_after_a_nominal_run(scores, **config):
    # "a-nom" sorts first: the anomalous run's rows start at 300 in the frame table
    frames = pl.concat(
        [
            make_frames("a-nom", scores=nominal_scores(300), role="nominal"),
            make_frames("b-anom", scores=scores, onsets=[50]),
        ]
    )
    return evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(1, 2), **config))


def test_failure_rows_of_a_simulation_after_another():
    scores = np.zeros(100)
    scores[40:50] = 100.0  # the second before the onset at 5.0 s alarms
    result = _one_failure_after_a_nominal_run(scores)
    threshold = result.thresholds["threshold"][0]
    rows = result.failures.sort("ttf").to_dicts()
    common = dict(
        protocol="corrected",
        scorer="s",
        simulation="b-anom",
        benchmark="bench",
        confidence=0.99,
        failure=0,
        onset_frame=50,
        onset_t_ns=5 * S,
        threshold=threshold,
        reason=None,
    )
    # TTF s: frames 10 (5 - s) .. 10 (5 - s) + 9, scored 100 at TTF 1, 0 at TTF 2
    expected = [(1, 100.0, "detected"), (2, 0.0, "missed")]
    for row, (ttf, score, outcome) in zip(rows, expected, strict=True):
        start = 5 - ttf
        assert row == dict(
            common,
            ttf=float(ttf),
            window_first_frame=10 * start,
            window_last_frame=10 * start + 9,
            window_start_ns=start * S,
            window_end_ns=start * S + 9 * S // 10,
            window_score=score,
            score=score,
            outcome=outcome,
        )


def test_a_one_frame_window_at_the_first_row_of_the_frame_table():
    # "a-anom" sorts first; frames at 0 s and from 1.0 s on: ttf 2 before the onset at 2.0 s
    # reads [0, 1) s, the first row alone
    anomalous = make_frames("a-anom", scores=np.full(40, 100.0), onsets=[20]).filter(
        (pl.col("frame") == 0) | (pl.col("frame") >= 10)
    )
    frames = pl.concat([anomalous, make_frames("nom", scores=nominal_scores(300), role="nominal")])
    result = evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(2,)))
    row = result.failures.row(0, named=True)
    assert (row["window_first_frame"], row["window_last_frame"]) == (0, 0)
    assert (row["window_start_ns"], row["window_end_ns"], row["outcome"]) == (0, 0, "detected")


def test_a_frame_gap_before_an_onset_leaves_it_undetectable():
    # frames 10..39 (1.0 .. 3.9 s) missing; the onset at 5.0 s: ttf 2 reads [3, 4) s, empty
    scores = np.full(100, 100.0)
    frames = pl.concat(
        [
            make_frames("a-nom", scores=nominal_scores(300), role="nominal"),
            make_frames("b-anom", scores=scores, onsets=[50]).filter(
                (pl.col("frame") < 10) | (pl.col("frame") >= 40)
            ),
        ]
    )
    result = evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(1, 2)))
    rows = result.failures.sort("ttf")
    assert rows["outcome"].to_list() == ["detected", "undetectable"]
    assert rows["reason"].to_list() == [None, "no_frames"]
    gap = rows.row(1, named=True)
    assert [gap[c] for c in ("window_first_frame", "window_score", "score")] == [None] * 3
    row = result.summary.filter((pl.col("level") == "simulation") & (pl.col("ttf") == 2.0))
    assert row.select("tp", "fn", "undetectable").row(0) == (0, 0, 1)
    # an undetectable failure is no positive of the window AUC: no TTF 2 row at all
    window_auc = result.auc.filter(pl.col("level") == "window")
    assert window_auc.select("ttf", "n_positive").rows() == [(1.0, 1)]


def test_mean_aggregation_leaves_unscored_frames_out():
    # window [4, 5) s: 100 on five frames, the other five not scored (NaN): mean 100, not 50
    scores = np.zeros(100)
    scores[40:50] = [100.0, NAN] * 5
    result = _one_failure_after_a_nominal_run(scores, aggregation="mean")
    window = result.failures.filter(pl.col("ttf") == 1.0).row(0, named=True)
    assert (window["window_score"], window["outcome"]) == (100.0, "detected")


def test_faithful_mean_pools_the_scored_frames_of_every_earlier_window():
    # fps 10, ttf 1: windows 40..49 (ten frames of 6) and 90..99 (five of 0, five not scored);
    # the second failure is judged on (10 * 6 + 5 * 0) / 15 = 4, its own window on 0
    scores = np.full(150, 6.0)
    scores[90:100] = [0.0, NAN] * 5
    frames = pl.concat(
        [
            make_frames("a-nom", scores=nominal_scores(300), role="nominal"),
            make_frames("b-anom", scores=scores, onsets=[50, 100]),
        ]
    )
    config = EvaluationConfig(
        protocol="icst2024", fps=10, confidences=(0.99,), ttfs=(1,), aggregation="mean"
    )
    rows = evaluate_frames(frames, config).failures.sort("failure")
    assert rows["window_score"].to_list() == [6.0, 0.0]
    assert rows["score"].to_list() == pytest.approx([6.0, 4.0])


def test_each_failure_is_judged_on_its_own_benchmarks_and_scorers_threshold():
    # benchmark "low" is calibrated on small nominal scores, "high" on scores 100 times larger;
    # both anomalous runs score 30 before their failure: above "low"'s threshold only. Scorer
    # "b" scores 100 times less everywhere: the same outcomes against its own thresholds.
    def both(scores):
        return {"a": scores, "b": np.asarray(scores) / 100}

    before = np.zeros(100)
    before[40:50] = 30.0
    frames = pl.concat(
        [
            make_frames("nom-high", scores=both(nominal_scores(300, scale=100)), benchmark="high"),
            make_frames("nom-low", scores=both(nominal_scores(300)), benchmark="low"),
            make_frames("anom-high", scores=both(before), benchmark="high", onsets=[50]),
            make_frames("anom-low", scores=both(before), benchmark="low", onsets=[50]),
        ]
    ).with_columns(
        pl.when(pl.col("simulation").str.starts_with("nom"))
        .then(pl.lit("nominal"))
        .otherwise(pl.lit("anomalous"))
        .alias("role")
    )
    result = evaluate_frames(frames, EvaluationConfig(confidences=(0.99,), ttfs=(1,)))
    th = {(r["scorer"], r["benchmark"]): r["threshold"] for r in result.thresholds.to_dicts()}
    assert th[("a", "low")] < 30 < th[("a", "high")]
    outcomes = {
        (r["scorer"], r["simulation"]): (r["threshold"], r["outcome"])
        for r in result.failures.to_dicts()
    }
    for scorer in ("a", "b"):
        assert outcomes[(scorer, "anom-low")] == (th[(scorer, "low")], "detected")
        assert outcomes[(scorer, "anom-high")] == (th[(scorer, "high")], "missed")
