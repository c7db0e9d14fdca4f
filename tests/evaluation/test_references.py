"""Reference methods, AUCs against anomalous negatives, the alarms table and the warm-up, by hand
on a small campaign of a nominal run, a failing anomalous run and a failure-free anomalous run.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import polars as pl
import pytest

from tests.evaluation.evaluation_factories import (
    make_frames,
    nominal_scores,
    two_benchmark_campaign,
    where,
)
from workbench.errors import ConfigError, SchemaError
from workbench.evaluation import EvaluationConfig, evaluate_frames
from workbench.evaluation.hard_negatives import matched_auc, positive_windows
from workbench.evaluation.references import (
    ALWAYS_ANOMALOUS,
    CONDITION_INTENSITY,
    DRIFT_CTE,
    REFERENCE_NAMES,
    RULE_THRESHOLDS,
    add_references,
    with_kind,
)

ALARM = 1000.0  # far above any threshold of the nominal run at 0.99999
TOP = 0.99999


def campaign(*, intensity: bool = True, cte: bool = True) -> pl.DataFrame:
    """10 fps. ``nom`` (30 s, seed 1: no alarm at 0.99999); ``fail`` (20 s, one onset at 10 s,
    off track for one frame): scorer ``s`` alarms in windows 0, 1 (the warm-up) and 12, scores
    500 over [9, 10) s (its TTF 1 window) and 0 elsewhere; ``free`` (10 s, no failure): ``s``
    alarms in window 5 only.

    Eligible windows (no off-track frame, not within 3 s before the onset): fail 0..6 and
    11..19 (16), free 0..9 (10): 26, four of them (fail 0, 1, 12; free 5) at ``ALARM``.

    Intensity: 0.5 in fail but 0.9 in its window 12; 0.52 in free but 0.6 in its window 5.
    CTE: nominal from a Gamma; fail 0.1 but -2.0 over frames 95..99 (|cte| 2 in its TTF 1
    window); free 0.1.
    """
    fail = np.zeros(200)
    fail[0:20] = ALARM
    fail[120:130] = ALARM
    fail[90:100] = 500.0
    free = np.zeros(100)
    free[50:60] = ALARM
    parts = [
        make_frames("nom", scores=nominal_scores(300, seed=1), role="nominal"),
        make_frames("fail", scores=fail, onsets=[100]),
        make_frames("free", scores=free),
    ]
    if intensity:
        fail_level = np.full(200, 0.5)
        fail_level[120:130] = 0.9
        free_level = np.full(100, 0.52)
        free_level[50:60] = 0.6
        levels = [np.zeros(300), fail_level, free_level]
        parts = [
            p.with_columns(pl.Series("condition_intensity", v))
            for p, v in zip(parts, levels, strict=True)
        ]
    if cte:
        fail_cte = np.full(200, 0.1)
        fail_cte[95:100] = -2.0
        values = [nominal_scores(300, seed=3), fail_cte, np.full(100, 0.1)]
        parts = [p.with_columns(pl.Series("cte", v)) for p, v in zip(parts, values, strict=True)]
    return pl.concat(parts)


def _evaluate(protocol: str = "corrected", **kwargs) -> object:
    config = EvaluationConfig(protocol=protocol, confidences=(TOP, 0.99), ttfs=(1,), **kwargs)
    return evaluate_frames(campaign(), config, references=REFERENCE_NAMES)


def _one(table: pl.DataFrame, **keys) -> dict:
    rows = table.filter(where(**keys))
    assert rows.height == 1, rows
    return rows.row(0, named=True)


def _all_micro(result, scorer: str, confidence: float = TOP) -> dict:
    return _one(
        result.summary,
        level="all",
        averaging="micro",
        scorer=scorer,
        confidence=confidence,
        ttf=1.0,
    )


def test_always_anomalous_scores_f3_1_under_the_faithful_protocol():
    result = _evaluate("icst2024")
    for confidence in (TOP, 0.99):
        row = _all_micro(result, ALWAYS_ANOMALOUS, confidence)
        assert (row["tp"], row["fn"], row["fp"], row["kind"]) == (1, 0, 0, "reference")
        assert row["f3"] == 1.0


def test_always_anomalous_corrected_has_recall_1_and_every_eligible_window_as_fp():
    result = _evaluate("corrected")
    row = _all_micro(result, ALWAYS_ANOMALOUS)
    # 26 eligible anomalous windows, all alarming; none of the 30 nominal ones
    assert (row["tp"], row["fn"], row["fp_anomalous"], row["tn_anomalous"]) == (1, 0, 26, 0)
    assert (row["fp_nominal"], row["tn_nominal"]) == (0, 30)
    assert row["recall"] == 1.0
    assert row["f3"] == pytest.approx(1 / (1 + 0.1 * 26))
    assert row["precision"] == pytest.approx(1 / 27)
    # the method beside it is a method
    assert _all_micro(result, "s")["kind"] == "method"


def test_rule_references_carry_every_level_with_one_threshold_and_no_fit():
    th = _evaluate().thresholds
    for name in (ALWAYS_ANOMALOUS, CONDITION_INTENSITY):
        rows = th.filter(pl.col("scorer") == name).sort("confidence")
        assert rows["confidence"].to_list() == [0.99, TOP]
        assert rows["threshold"].to_list() == [RULE_THRESHOLDS[name]] * 2
        assert rows["conformal_threshold"].to_list() == [RULE_THRESHOLDS[name]] * 2
        assert rows["shape"].is_null().all() and rows["scale"].is_null().all()
        assert rows["n_fitted"].to_list() == [0, 0]
        assert rows["n_windows"].to_list() == [30, 30]  # the nominal run's windows
        assert rows["nominal_simulations"].to_list() == [["nom"], ["nom"]]
        assert rows["aggregation"].to_list() == ["max", "max"]  # the config's, as a fit's
    # intensity > 0 alarms; the smallest positive float is the rule's threshold
    assert 0.0 < RULE_THRESHOLDS[CONDITION_INTENSITY] < 1e-300
    # drift_cte is fitted on its nominal windows, like a method
    cte = th.filter(pl.col("scorer") == DRIFT_CTE)
    assert cte["shape"].is_not_null().all() and (cte["n_fitted"] == 30).all()


def test_reference_scores_read_the_role_the_intensity_and_the_absolute_cte():
    failures = _evaluate().failures.filter(pl.col("confidence") == TOP)
    scores = dict(failures.select("scorer", "window_score").iter_rows())
    assert scores[ALWAYS_ANOMALOUS] == 1.0
    assert scores[CONDITION_INTENSITY] == 0.5
    assert scores[DRIFT_CTE] == 2.0  # |-2.0|
    frames, added, notes = add_references(campaign(), REFERENCE_NAMES)
    nominal = frames.filter(pl.col("role") == "nominal")
    assert added == list(REFERENCE_NAMES) and notes == []
    assert (nominal[f"score:{ALWAYS_ANOMALOUS}"] == 0.0).all()
    assert (nominal[f"score:{CONDITION_INTENSITY}"] == 0.0).all()
    anomalous = frames.filter(pl.col("role") == "anomalous")
    assert (anomalous[f"score:{ALWAYS_ANOMALOUS}"] == 1.0).all()


def test_a_reference_without_its_channel_is_left_out_and_said_once():
    frames, added, notes = add_references(campaign(intensity=False, cte=False))
    assert added == [ALWAYS_ANOMALOUS]
    assert notes == [
        "reference 'condition_intensity' left out: no /sim/condition channel in fail, free",
        "reference 'drift_cte' left out: no /track/cte channel in fail, free, nom",
    ]
    # an anomalous run whose intensity is all null lacks the channel too; a nominal one needs
    # none (its intensity reference is 0); drift_cte needs the nominal runs' CTE (its fit)
    partial = campaign().with_columns(
        pl.when(pl.col("simulation") == "nom").then(None).otherwise(pl.col(c)).alias(c)
        for c in ("condition_intensity", "cte")
    )
    _, added, notes = add_references(partial)
    assert added == [ALWAYS_ANOMALOUS, CONDITION_INTENSITY]
    assert notes == ["reference 'drift_cte' left out: no /track/cte channel in nom"]
    # many runs without the channel: five named, the others counted
    many = pl.concat([make_frames(f"r{k}", scores=np.zeros(20)) for k in range(7)])
    assert add_references(many, [DRIFT_CTE])[2] == [
        "reference 'drift_cte' left out: no /track/cte channel in r0, r1, r2, r3, r4 and 2 more"
    ]
    assert add_references(many.head(100), [DRIFT_CTE])[2][0].endswith("in r0, r1, r2, r3, r4")
    assert add_references(many.head(120), [DRIFT_CTE])[2][0].endswith("r4 and 1 more")
    lacking = campaign().with_columns(
        pl.when(pl.col("simulation") == "free")
        .then(None)
        .otherwise(pl.col("condition_intensity"))
        .alias("condition_intensity")
    )
    assert add_references(lacking)[1] == [ALWAYS_ANOMALOUS, DRIFT_CTE]
    result = evaluate_frames(
        campaign(intensity=False, cte=False),
        EvaluationConfig(ttfs=(1,)),
        references=REFERENCE_NAMES,
    )
    assert result.references == [ALWAYS_ANOMALOUS] and result.notes == notes_of(result)
    assert set(result.summary["scorer"]) == {"s", ALWAYS_ANOMALOUS}


def notes_of(result) -> list[str]:
    return [n for n in result.notes if "left out" in n]


def test_a_scorer_named_as_a_reference_and_an_unknown_reference_are_refused():
    frames = campaign().with_columns(pl.col("score:s").alias(f"score:{DRIFT_CTE}"))
    with pytest.raises(SchemaError, match="drift_cte"):
        add_references(frames)
    with pytest.raises(SchemaError, match="unknown reference"):
        add_references(campaign(), ["oracle"])


def test_without_references_nothing_is_added():
    result = evaluate_frames(campaign(), EvaluationConfig(ttfs=(1,)))
    assert set(result.summary["scorer"]) == {"s"} and set(result.summary["kind"]) == {"method"}
    assert set(result.alarms["kind"]) == {"method"}


def test_kind_follows_the_named_column_and_replaces_an_old_one():
    table = pl.DataFrame({"model": ["always_anomalous", "de5"], "kind": ["x", "x"], "v": [1, 2]})
    out = with_kind(table, "model")
    assert out.columns == ["model", "kind", "v"]
    assert out["kind"].to_list() == ["reference", "method"]


def test_comparisons_say_whether_a_reference_is_compared():
    comparisons = _evaluate().comparisons
    kinds = {(a, b): k for a, b, k in comparisons.select("method_a", "method_b", "kind").rows()}
    assert kinds[(ALWAYS_ANOMALOUS, "s")] == "reference"
    assert kinds[(CONDITION_INTENSITY, DRIFT_CTE)] == "reference"
    plain = evaluate_frames(
        campaign().with_columns((pl.col("score:s") + 1).alias("score:t")),
        EvaluationConfig(ttfs=(1,)),
    ).comparisons
    assert plain.height and set(plain["kind"]) == {"method"}


# ---------------------------------------------------------------------------------------------
# harder negatives


@pytest.mark.parametrize("protocol", ["corrected", "icst2024"])
def test_anomalous_negatives_by_hand(protocol):
    # positive: 500 (fail's TTF 1 window); negatives: the 26 eligible windows, 4 at 1000 and
    # 22 at 0. ROC 22/26. PR: at 1000 precision 0 (recall 0), at 500 precision 1/5 (recall 1):
    # (0, 1), (0, 0), (1, 1/5): area 1/10
    auc = _evaluate(protocol).auc
    row = _one(auc, level="window_anomalous", scorer="s", benchmark="bench", ttf=1.0)
    assert (row["n_positive"], row["n_negative"], row["kind"]) == (1, 26, "method")
    assert row["auc_roc"] == pytest.approx(22 / 26)
    assert row["auc_pr"] == pytest.approx(0.1)
    assert row["protocol"] == protocol and row["simulation"] is None


def test_matched_negatives_by_hand():
    # the positive's intensity is 0.5: fail's window 12 (0.9) and free's window 5 (0.6) are too
    # far, the other 24 eligible windows (0.5, 0.52) match: two at 1000 (fail 0, 1), 22 at 0
    auc = _evaluate().auc
    row = _one(auc, level="window_matched", scorer="s", benchmark="bench", ttf=1.0)
    assert (row["n_positive"], row["n_negative"]) == (1, 24)
    assert row["auc_roc"] == pytest.approx(22 / 24)
    assert row["auc_pr"] is None
    # a reference reads the same negatives: always_anomalous ties every one of them
    ref = _one(auc, level="window_matched", scorer=ALWAYS_ANOMALOUS, benchmark="bench", ttf=1.0)
    assert ref["auc_roc"] == 0.5 and ref["kind"] == "reference"


def test_no_matched_level_without_the_intensity():
    result = evaluate_frames(campaign(intensity=False), EvaluationConfig(ttfs=(1,)))
    levels = set(result.auc["level"])
    assert {"window", "window_anomalous", "frame"} <= levels and "window_matched" not in levels


def test_matched_auc_pairs_by_hand():
    # positives 3 (level 0.1) and 1 (level 0.5); negatives 2 (0.12), 1 (0.5), 0 (0.9)
    pos, pos_level = np.array([3.0, 1.0]), np.array([0.1, 0.5])
    neg, neg_level = np.array([2.0, 1.0, 0.0]), np.array([0.12, 0.5, 0.9])
    # pairs: (3, 2) won, (1, 1) tied: (1 + 0.5) / 2
    assert matched_auc(pos, pos_level, neg, neg_level) == (0.75, 2, 2)
    # 0.55 - 0.5 is a match (the tolerance, up to rounding), 0.5501 is not
    assert matched_auc(pos[1:], np.array([0.55]), neg[1:2], np.array([0.5]))[1:] == (1, 1)
    assert matched_auc(pos[1:], np.array([0.5501]), neg[1:2], np.array([0.5]))[1:] == (0, 0)
    roc, n_pos, n_neg = matched_auc(pos, pos_level + 5, neg, neg_level)
    assert math.isnan(roc) and (n_pos, n_neg) == (0, 0)


# ---------------------------------------------------------------------------------------------
# alarms and the warm-up


def test_alarms_by_hand():
    alarms = _evaluate().alarms
    assert alarms.columns[:3] == ["protocol", "scorer", "kind"]
    fail = _one(alarms, scorer="s", simulation="fail", confidence=TOP)
    # alarm windows 0, 1 (in the 2 s warm-up), 9 (500: the window before the failure, not
    # eligible; it ends with frame 99 at 9.9 s) and 12; among the 16 eligible: 0, 1 and 12
    assert (fail["role"], fail["failures"], fail["alarmed"]) == ("anomalous", 1, True)
    assert (fail["alarm_windows"], fail["warmup_alarms"]) == (4, 2)
    assert (fail["eligible_windows"], fail["alarmed_window_share"]) == (16, pytest.approx(3 / 16))
    assert (fail["first_alarm_s"], fail["first_alarm_frame"]) == (pytest.approx(9.9), 99)
    free = _one(alarms, scorer="s", simulation="free", confidence=TOP)
    assert (free["failures"], free["alarm_windows"], free["eligible_windows"]) == (0, 1, 10)
    assert free["alarmed_window_share"] == pytest.approx(0.1)
    assert (free["first_alarm_s"], free["warmup_alarms"]) == (pytest.approx(5.9), 0)
    nom = _one(alarms, scorer="s", simulation="nom", confidence=TOP)
    assert (nom["role"], nom["alarmed"], nom["alarm_windows"]) == ("nominal", False, 0)
    assert (nom["eligible_windows"], nom["alarmed_window_share"]) == (30, 0.0)
    assert nom["first_alarm_s"] is None and nom["first_alarm_frame"] is None
    # always_anomalous: every anomalous window alarms, the first after the warm-up is window 2
    ref = _one(alarms, scorer=ALWAYS_ANOMALOUS, simulation="fail", confidence=0.99)
    assert (ref["alarm_windows"], ref["warmup_alarms"], ref["kind"]) == (20, 2, "reference")
    assert (ref["alarmed_window_share"], ref["first_alarm_s"]) == (1.0, pytest.approx(2.9))


def test_a_warmup_of_0_takes_the_first_alarm_at_the_start():
    alarms = _evaluate(warmup_s=0.0).alarms
    fail = _one(alarms, scorer="s", simulation="fail", confidence=TOP)
    assert (fail["first_alarm_s"], fail["first_alarm_frame"], fail["warmup_alarms"]) == (
        pytest.approx(0.9),
        9,
        0,
    )


def test_excluding_the_warmup_leaves_its_windows_out_of_the_counts():
    result = _evaluate(exclude_warmup=True)
    fail = _one(result.alarms, scorer="s", simulation="fail", confidence=TOP)
    assert (fail["alarm_windows"], fail["eligible_windows"], fail["warmup_alarms"]) == (2, 14, 2)
    assert fail["alarmed_window_share"] == pytest.approx(1 / 14)
    nom = _one(result.alarms, scorer="s", simulation="nom", confidence=TOP)
    assert nom["eligible_windows"] == 28
    # the summary: the warm-up windows 0 and 1 of fail (both alarming) and of free no longer
    # count: 22 eligible windows, 2 alarming (fail 12, free 5)
    row = _all_micro(result, "s")
    assert (row["fp_anomalous"], row["tn_anomalous"], row["tn_nominal"]) == (2, 20, 28)
    row = _all_micro(result, ALWAYS_ANOMALOUS)
    assert row["fp_anomalous"] == 22
    auc = _one(result.auc, level="window_anomalous", scorer="s", ttf=1.0)
    assert (auc["n_negative"], auc["auc_roc"]) == (22, pytest.approx(20 / 22))
    # without the option the warm-up counts
    assert _all_micro(_evaluate(), "s")["fp_anomalous"] == 4


def test_a_failure_judged_in_the_warmup_is_undetectable_only_when_excluded():
    # onset at 2.5 s: its TTF 1 window [1.5, 2.5) s starts in the 2 s warm-up
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300, seed=1), role="nominal"),
            make_frames("early", scores=np.full(100, ALARM), onsets=[25]),
        ]
    )
    for exclude, outcome, reason in ((False, "detected", None), (True, "undetectable", "warmup")):
        config = EvaluationConfig(confidences=(TOP,), ttfs=(1,), exclude_warmup=exclude)
        row = evaluate_frames(frames, config).failures.row(0, named=True)
        assert (row["outcome"], row["reason"]) == (outcome, reason)
    # a failure undetectable for another reason keeps it: its window would start before the
    # log (TTF 3 s before an onset at 2.5 s), not in the warm-up
    config = EvaluationConfig(confidences=(TOP,), ttfs=(3,))
    kept = evaluate_frames(frames, config).failures.row(0, named=True)
    excluded = evaluate_frames(frames, replace(config, exclude_warmup=True)).failures
    assert kept["outcome"] == "undetectable" and kept["reason"] not in (None, "warmup")
    assert excluded.row(0, named=True)["reason"] == kept["reason"]


def test_warmup_must_be_a_finite_non_negative_number():
    for bad in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ConfigError, match="warmup_s"):
            EvaluationConfig(warmup_s=bad)
    assert EvaluationConfig(warmup_s=3).to_dict()["warmup_s"] == 3
    assert EvaluationConfig(exclude_warmup=True).to_dict()["exclude_warmup"] is True


def test_a_nominal_warmup_spike_is_left_out_of_the_fit_but_counted_apart():
    # the nominal run's first window holds a spike of 50, far above its other windows
    spiky = nominal_scores(300, seed=1)
    spiky[0:10] = 50.0
    frames = pl.concat(
        [
            make_frames("nom", scores=spiky, role="nominal"),
            make_frames("fail", scores=np.zeros(200), onsets=[100]),
        ]
    )
    config = EvaluationConfig(confidences=(TOP,), ttfs=(1,), exclude_warmup=True)
    result = evaluate_frames(frames, config)
    threshold = result.thresholds["threshold"][0]
    assert result.thresholds["n_windows"][0] == 28 and threshold < 50.0
    nom = _one(result.alarms, simulation="nom")
    assert (nom["warmup_alarms"], nom["alarm_windows"], nom["alarmed"]) == (1, 0, False)
    assert _one(result.summary, level="all", averaging="micro", ttf=1.0)["tn_nominal"] == 28


def test_a_positive_windows_intensity_is_the_mean_over_its_own_frames_by_hand():
    # run a ramps 0.00, 0.01, ... per frame; run b holds 0.5; rows keep the failures' order
    df = pl.DataFrame(
        {
            "simulation": ["a"] * 30 + ["b"] * 10,
            "frame": list(range(30)) + list(range(10)),
            "condition_intensity": [f / 100 for f in range(30)] + [0.5] * 10,
        }
    )

    def failure(sim, first, last, confidence=0.99, outcome="detected", score=1.0):
        return {
            "simulation": sim,
            "confidence": confidence,
            "outcome": outcome,
            "window_score": score,
            "window_first_frame": first,
            "window_last_frame": last,
        }

    failures = pl.DataFrame(
        [
            failure("b", 2, 5),
            failure("a", 10, 19),
            failure("a", 0, 3, outcome="undetectable"),  # left out: no window to score
            failure("a", 0, 3, confidence=0.999),  # another level: the same windows again
            failure("a", 0, 3, score=None),  # no window score
        ]
    )
    config = EvaluationConfig(confidences=(0.99, 0.999))
    rows = positive_windows(df, failures, config)
    assert rows["simulation"].to_list() == ["b", "a"]
    # frames 10..19 of a: (0.10 + ... + 0.19) / 10 = 0.145, not 0.15 (one frame more)
    assert rows["intensity"].to_list() == pytest.approx([0.5, 0.145])
    plain = positive_windows(df.drop("condition_intensity"), failures, config)
    assert plain.height == 2 and plain["intensity"].is_null().all()  # no channel: no level


def test_run_level_shares_and_times_on_one_window_runs_and_a_late_first_frame():
    # "one": failure-free, a single window, alarming, its first frame at 7 s (window 7);
    # "none": onset at 1.5 s, so its window 0 is in the guard and window 1 off track
    one = make_frames("one", scores=np.full(10, ALARM)).with_columns(pl.col("t_ns") + 7_000_000_000)
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300, seed=1), role="nominal"),
            one,
            make_frames("none", scores=np.zeros(20), onsets=[15]),
        ]
    )
    config = EvaluationConfig(confidences=(TOP,), ttfs=(1,), warmup_s=0.0)
    alarms = evaluate_frames(frames, config).alarms
    row = _one(alarms, simulation="one")
    assert (row["alarm_windows"], row["alarmed"], row["eligible_windows"]) == (1, True, 1)
    assert row["alarmed_window_share"] == 1.0
    # from the run's own first frame: its last frame at 7.9 s, 0.9 s after the first
    assert (row["first_alarm_s"], row["first_alarm_frame"]) == (pytest.approx(0.9), 9)
    row = _one(alarms, simulation="none")
    assert (row["eligible_windows"], row["alarmed_window_share"]) == (0, None)


def test_alarm_and_anomalous_auc_rows_come_in_key_order():
    config = EvaluationConfig(confidences=(TOP, 0.99), ttfs=(1, 2))
    result = evaluate_frames(two_benchmark_campaign(), config, references=(ALWAYS_ANOMALOUS,))
    keys = ["scorer", "benchmark", "simulation", "confidence"]
    alarms = result.alarms.select(keys)
    assert alarms.height == 2 * 5 * 2  # scorers, runs (each judged for its benchmark), levels
    assert alarms.equals(alarms.sort(keys))
    hard = result.auc.filter(pl.col("level") == "window_anomalous")
    keys = ["scorer", "benchmark", "ttf"]
    # scorers, benchmarks and their pooled "all", TTFs
    assert hard.height == 2 * 3 * 2 and hard.select(keys).equals(hard.select(keys).sort(keys))


def test_a_benchmark_whose_anomalous_runs_have_no_eligible_window_keeps_its_auc_row():
    # z1 (4 s): onset at 3.5 s, off track to the end: windows 0-2 lie in the 3 s guard and
    # window 3 is off track, so no negative; its TTF 1 window [2.5, 3.5) s is a positive
    z1 = np.zeros(40)
    z1[25:35] = ALARM
    frames = pl.concat(
        [
            make_frames("nom", scores=nominal_scores(300, seed=1), benchmark="z", role="nominal"),
            make_frames("z1", scores=z1, benchmark="z", onsets=[35], run=5),
        ]
    )
    auc = evaluate_frames(frames, EvaluationConfig(confidences=(TOP,), ttfs=(1,))).auc
    row = _one(auc, level="window_anomalous", scorer="s", benchmark="z", ttf=1.0)
    assert (row["n_positive"], row["n_negative"]) == (1, 0)
    assert math.isnan(row["auc_roc"])
