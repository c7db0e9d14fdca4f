"""The fail-safe study's measures on hand-made traces: lead times, false alarms, the summary."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.monitoring.failsafe_metrics import (
    alarm_to_failure,
    false_alarm_windows,
    lead_times,
    percentiles,
    poisson_rate_interval,
    summarise,
)

S = 1_000_000_000  # one second in ns


def test_lead_time_runs_from_the_first_alarm_in_the_last_ten_seconds():
    t = np.arange(0, 30 * S, S // 2)  # 2 frames per second for 30 s
    alarm = np.zeros(t.size, dtype=bool)
    alarm[(t >= 12 * S) & (t < 14 * S)] = True  # an alarm 12-14 s
    alarm[(t >= 17 * S) & (t <= 20 * S)] = True  # and one 17-20 s
    # onset at 20 s: the first alarming frame within 10-20 s is at 12 s -> 8 s ahead
    # onset at 29 s: window 19-29 s, first alarm in it at 19 s -> 10 s
    # onset at 5 s: no alarm before it -> unwarned
    assert lead_times(t, alarm, [20 * S, 29 * S, 5 * S]) == [8.0, 10.0, None]
    # an alarm on for longer than the window counts as the window
    always = np.ones(t.size, dtype=bool)
    assert lead_times(t, always, [25 * S]) == [10.0]


def test_alarm_to_failure_runs_back_to_the_start_of_the_alarm_on_at_the_onset_uncapped():
    t = np.arange(0, 60 * S, S // 2)
    alarm = np.zeros(t.size, dtype=bool)
    alarm[(t >= 12 * S) & (t < 14 * S)] = True
    alarm[(t >= 17 * S) & (t <= 20 * S)] = True
    alarm[t >= 30 * S] = True  # on from 30 s to the end
    # 20 s: the alarm on since 17 s -> 3 s (the earlier one, 12-14 s, had ended);
    # 15 s: none on at the onset; 55 s: on since 30 s -> 25 s, beyond the 10 s lead window
    assert alarm_to_failure(t, alarm, [20 * S, 15 * S, 55 * S]) == [
        (3.0, False),
        (None, False),
        (25.0, False),
    ]
    assert lead_times(t, alarm, [55 * S]) == [10.0]  # the capped lead time
    always = np.ones(t.size, dtype=bool)
    assert alarm_to_failure(t, always, [40 * S]) == [(40.0, True)]  # on from the first frame


def test_false_alarms_are_window_maxima_above_the_threshold():
    t = np.arange(0, 4 * S, S // 4)  # 4 windows of 4 frames
    scores = np.zeros(t.size)
    scores[1], scores[6], scores[12] = 2.0, 1.0, 0.5  # window maxima 2, 1, 0, 0.5
    # above 1 (strictly, as false positives are counted): only the first window
    assert false_alarm_windows(t, scores, 1.0) == (4, 1)
    assert false_alarm_windows(t, scores, 0.4) == (4, 3)


def test_percentiles_of_nothing_are_none():
    assert percentiles([]) == {"n": 0, "p10": None, "p50": None, "p90": None, "max": None}
    assert percentiles([1.0, None, 3.0])["p50"] == 2.0


def _run(role, without, with_, **extra):
    base = {
        "role": role, "failures_without": without, "failures_with": with_,
        "prevented": max(0, without - with_), "caused": max(0, with_ - without),
        "distance_m": 1000.0, "autonomous_m": 1000.0, "interventions": 0, "stranded": False,
        "intervention_s": 0.0, "duration_s": 100.0, "baseline_duration_s": 100.0,
        "lead_time_s": [], "time_to_safe_s": [], "held_out": role == "nominal",
        "nominal_windows": 100 if role == "nominal" else 0, "false_alarms": 0,
    }  # fmt: skip
    return {**base, **extra}


def test_summary_counts_prevented_caused_per_km_and_autonomy():
    rows = [
        _run("nominal", 0, 0, interventions=1, autonomous_m=900.0, false_alarms=2),
        _run("nominal", 0, 0, held_out=False, nominal_windows=0),
        _run("anomalous", 3, 0, autonomous_m=250.0, lead_time_s=[2.0, None, 4.0]),
        _run("anomalous", 1, 2, stranded=True, time_to_safe_s=[1.5]),
    ]
    summary = summarise(rows, {"mode": "stop", "confidence": 0.99})
    assert (summary["failures_without"], summary["failures_with"]) == (4, 2)
    assert (summary["prevented"], summary["caused"]) == (3, 1)
    assert summary["prevented_fraction"] == 0.75
    assert summary["nominal_km"] == 2.0 and summary["nominal_interventions"] == 1
    assert summary["nominal_interventions_per_km"] == 0.5
    assert summary["autonomy_ratio_nominal"] == pytest.approx(1900 / 2000)
    assert summary["autonomy_ratio_anomalous"] == pytest.approx(1250 / 2000)
    assert summary["stranded"] == 1 and summary["mode"] == "stop"
    assert summary["lead_time_s"]["n"] == 2 and summary["lead_time_s"]["unwarned"] == 1
    assert summary["lead_time_s"]["p50"] == 3.0 and summary["time_to_safe_s"]["max"] == 1.5
    # only the held-out nominal run's windows count: 2 of 100
    assert summary["held_out_nominal_windows"] == 100
    assert summary["nominal_false_alarm_rate"] == 0.02
    assert summary["alpha"] == pytest.approx(0.01)


def test_summary_splits_the_anomalous_runs_by_the_baselines_outcome():
    rows = [
        _run("nominal", 0, 0, interventions=1, duration_s=50.0, baseline_duration_s=50.0),
        _run(
            "anomalous", 2, 0, interventions=2, intervention_s=30.0, duration_s=60.0,
            baseline_duration_s=50.0, autonomous_m=400.0, alarm_to_failure_s=[4.0, 12.0],
            alarm_on_from_start=[False, True],
        ),
        _run(
            "anomalous", 0, 0, interventions=3, intervention_s=20.0, duration_s=80.0,
            baseline_duration_s=50.0, autonomous_m=800.0,
        ),
        _run(
            "anomalous", 0, 0, interventions=1, intervention_s=4.0, duration_s=40.0,
            baseline_duration_s=40.0, autonomous_m=900.0, alarm_to_failure_s=[None],
            alarm_on_from_start=[False],
        ),
    ]  # fmt: skip
    summary = summarise(rows, {"mode": "handover"})
    failing, free = summary["anomalous_failing"], summary["anomalous_failure_free"]
    assert (failing["runs"], failing["km"], failing["interventions"]) == (1, 1.0, 2)
    assert failing["handover_s"] == 30.0 and failing["handover_share"] == 0.5
    assert failing["added_time_share"] == pytest.approx(0.2)  # 60 s against 50 s
    assert (free["runs"], free["km"], free["interventions"]) == (2, 2.0, 4)
    assert free["interventions_per_km"] == 2.0 and free["handover_s"] == 24.0
    assert free["handover_share"] == pytest.approx(24 / 120)  # sum of engaged / driven seconds
    assert free["added_time_share"] == pytest.approx(120 / 90 - 1)
    assert free["autonomy_ratio"] == pytest.approx(1700 / 2000)
    assert summary["nominal_interventions"] == 1  # the nominal keys stay
    timing = summary["alarm_to_failure_s"]
    assert (timing["n"], timing["max"], timing["alarm_on_from_start"]) == (2, 12.0, 1)
    assert timing["no_alarm_at_onset"] == 1


def test_an_empty_group_has_no_ratios():
    summary = summarise([_run("nominal", 0, 0, duration_s=1.0, baseline_duration_s=1.0)], {})
    assert summary["anomalous_failure_free"] == {
        "runs": 0, "km": 0.0, "interventions": 0, "interventions_per_km": None,
        "handover_s": 0, "handover_share": None, "added_time_share": None,
        "autonomy_ratio": None,
    }  # fmt: skip


def test_interventions_per_km_have_an_exact_poisson_interval():
    # Garwood's 95 % limits for 0, 2 and 10 events (tables: 0-3.689, 0.242-7.225, 4.795-18.39)
    assert poisson_rate_interval(0, 1.0) == pytest.approx([0.0, 3.689], abs=1e-3)
    assert poisson_rate_interval(2, 10.0) == pytest.approx([0.0242, 0.7225], abs=1e-4)
    assert poisson_rate_interval(10, 2.0) == pytest.approx([2.398, 9.196], abs=1e-3)
    assert poisson_rate_interval(3, 0.0) is None
    summary = summarise([_run("nominal", 0, 0, interventions=2, distance_m=5000.0)], {})
    assert summary["nominal_interventions_per_km_ci95"] == pytest.approx([0.0484, 1.445], abs=1e-3)
