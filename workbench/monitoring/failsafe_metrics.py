"""What the fail-safe study measures, from a run's trace and result (``docs/failsafe.md``).

- *lead time* of a failure of a baseline run: from the first frame in alarm within the last
  :data:`LEAD_WINDOW_S` seconds before its onset, to the onset (None: no alarm in that time);
- *alarm to failure* of a failure of a baseline run: from the start of the alarm that was on at
  its onset to the onset, uncapped (None: no alarm on at the onset; :func:`alarm_to_failure`),
  with whether that alarm had been on since the run's first frame;
- *false alarms* of a nominal run: its one-second window maxima (the windows the thresholds
  are calibrated on) above the engage threshold (:func:`is_false_alarm`);
- the study's summary: failures without and with the fail-safe, prevented and caused, nominal
  interventions per km, autonomy ratios, stranded runs, lead-time, alarm-to-failure and
  time-to-safe percentiles, the measured nominal false-alarm rate next to ``alpha``, and the cost
  of the anomalous runs split by the baseline's outcome (:func:`outcome_group`: failing runs
  and failure-free ones, where every intervention is a cost with nothing to prevent).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from workbench.evaluation.calibration import is_false_alarm
from workbench.evaluation.windows import window_aggregates

LEAD_WINDOW_S = 10.0
PERCENTILES = (10, 50, 90)
RATE_LEVEL = 0.95  # of the interval of interventions per km (poisson_rate_interval)


def lead_times(
    t_ns: np.ndarray, alarm: np.ndarray, failure_ns: Sequence[int], window_s: float = LEAD_WINDOW_S
) -> list[float | None]:
    """Per failure onset (``failure_ns``), seconds from the first alarming frame in the
    ``window_s`` seconds up to the onset (inclusive) to the onset; None where none alarmed.

    An alarm that has been on for longer than the window counts as ``window_s``.
    """
    t_ns, alarm = np.asarray(t_ns, dtype=np.int64), np.asarray(alarm, dtype=bool)
    leads: list[float | None] = []
    for onset in failure_ns:
        inside = (t_ns >= onset - int(window_s * 1e9)) & (t_ns <= onset) & alarm
        if not inside.any():
            leads.append(None)
            continue
        first = int(t_ns[np.argmax(inside)])
        leads.append((onset - first) / 1e9)
    return leads


def alarm_to_failure(
    t_ns: np.ndarray, alarm: np.ndarray, failure_ns: Sequence[int]
) -> list[tuple[float | None, bool]]:
    """Per failure onset, (seconds from the start of the alarm on at the onset to the onset,
    whether that alarm was on from the run's first frame); (None, False) where no alarm was on
    at the onset. Unlike :func:`lead_times` nothing is capped: an alarm on for 40 s counts 40.
    """
    t_ns, alarm = np.asarray(t_ns, dtype=np.int64), np.asarray(alarm, dtype=bool)
    out: list[tuple[float | None, bool]] = []
    for onset in failure_ns:
        at = int(np.searchsorted(t_ns, onset, side="right")) - 1  # the onset's frame
        if at < 0 or not alarm[at]:
            out.append((None, False))
            continue
        off_before = np.flatnonzero(~alarm[:at])
        start = int(off_before[-1]) + 1 if off_before.size else 0
        out.append(((onset - int(t_ns[start])) / 1e9, start == 0))
    return out


def false_alarm_windows(
    t_ns: np.ndarray, scores: np.ndarray, threshold: float, window_s: float = 1.0
) -> tuple[int, int]:
    """(windows, false alarms) of a nominal run: its window maxima above ``threshold``."""
    values = window_aggregates(
        np.asarray(t_ns, dtype=np.int64), np.asarray(scores, dtype=float), window_s=window_s
    ).value
    values = values[np.isfinite(values)]
    return int(values.size), int(np.sum(is_false_alarm(values, threshold)))


def percentiles(values: Sequence[float]) -> dict[str, Any]:
    """``n`` and the :data:`PERCENTILES` (``p10``, ...) and ``max`` of ``values`` (None when
    empty)."""
    array = np.asarray([v for v in values if v is not None], dtype=float)
    out: dict[str, Any] = {"n": int(array.size)}
    for q in PERCENTILES:
        out[f"p{q}"] = float(np.percentile(array, q)) if array.size else None
    out["max"] = float(array.max()) if array.size else None
    return out


def _ratio(numerator: float, denominator: float) -> float | None:
    return numerator / denominator if denominator > 0 else None


def poisson_rate_interval(
    count: float, exposure: float, level: float = RATE_LEVEL
) -> list[float] | None:
    """The exact (Garwood) two-sided ``level`` interval of a Poisson rate: ``count`` events in
    ``exposure`` (km), as [low, high] per unit; None without exposure. Exact rather than
    normal-approximate because the counts here are small (a few interventions), where the
    normal interval goes negative; it is conservative (covers at least ``level``)."""
    from scipy.stats import chi2

    if exposure <= 0:
        return None
    tail = (1.0 - level) / 2.0
    low = 0.0 if count == 0 else float(chi2.ppf(tail, 2 * count)) / 2.0
    high = float(chi2.ppf(1.0 - tail, 2 * count + 2)) / 2.0
    return [low / exposure, high / exposure]


def _of_role(rows: list[dict[str, Any]], role: str) -> list[dict[str, Any]]:
    return [row for row in rows if row["role"] == role]


def _total(rows: list[dict[str, Any]], key: str) -> float:
    return sum(row[key] for row in rows)


def summarise(rows: list[dict[str, Any]], setting: dict[str, Any]) -> dict[str, Any]:
    """The study's summary over its per-run rows (``FailSafeStudy.runs``); ``setting`` (mode,
    fallback, thresholds, confidence, method) is copied in."""
    nominal, anomalous = _of_role(rows, "nominal"), _of_role(rows, "anomalous")
    without, prevented = _total(rows, "failures_without"), _total(rows, "prevented")
    nominal_km = _total(nominal, "distance_m") / 1000.0
    interventions = _total(nominal, "interventions")
    held_out = [row for row in nominal if row["held_out"]]
    windows = _total(held_out, "nominal_windows")
    leads = [lead for row in rows for lead in row["lead_time_s"]]
    confidence = setting.get("confidence")
    return {
        **setting,
        "runs": len(rows),
        "nominal_runs": len(nominal),
        "anomalous_runs": len(anomalous),
        "failures_without": int(without),
        "failures_with": int(_total(rows, "failures_with")),
        "prevented": int(prevented),
        "caused": int(_total(rows, "caused")),
        "prevented_fraction": _ratio(prevented, without),
        "nominal_km": nominal_km,
        "nominal_interventions": int(interventions),
        "nominal_interventions_per_km": _ratio(interventions, nominal_km),
        "nominal_interventions_per_km_ci95": poisson_rate_interval(interventions, nominal_km),
        "autonomy_ratio_anomalous": _ratio(
            _total(anomalous, "autonomous_m"), _total(anomalous, "distance_m")
        ),
        "autonomy_ratio_nominal": _ratio(
            _total(nominal, "autonomous_m"), _total(nominal, "distance_m")
        ),
        "stranded": sum(int(row["stranded"]) for row in rows),
        "lead_time_s": {
            **percentiles(leads),
            "unwarned": sum(lead is None for lead in leads),
        },
        "alarm_to_failure_s": _alarm_to_failure_summary(rows),
        "time_to_safe_s": percentiles([t for row in rows for t in row["time_to_safe_s"]]),
        "alpha": None if confidence is None else 1.0 - confidence,
        "held_out_nominal_runs": len(held_out),
        "held_out_nominal_windows": int(windows),
        "nominal_false_alarm_rate": _ratio(_total(held_out, "false_alarms"), windows),
        "anomalous_failing": outcome_group([r for r in anomalous if r["failures_without"] > 0]),
        "anomalous_failure_free": outcome_group(
            [r for r in anomalous if r["failures_without"] == 0]
        ),
    }


def _alarm_to_failure_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Percentiles of the uncapped alarm-to-failure times, with how many failures had an alarm
    on from the run's start and how many had none on at their onset."""
    seconds = [s for row in rows for s in row.get("alarm_to_failure_s", [])]
    from_start = [f for row in rows for f in row.get("alarm_on_from_start", [])]
    return {
        **percentiles(seconds),
        "alarm_on_from_start": int(sum(from_start)),
        "no_alarm_at_onset": sum(s is None for s in seconds),
    }


def outcome_group(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The cost of the fail-safe over a group of runs (arm with the fail-safe, against the
    baseline): runs, km, interventions (per km), handover seconds (engaged: handed over, slowed
    or stopped by the mode), their share of the driven seconds, the time added to the trips
    (driven seconds with / without - 1) and the autonomy ratio."""
    km = _total(rows, "distance_m") / 1000.0
    seconds, interventions = _total(rows, "duration_s"), _total(rows, "interventions")
    handover = _total(rows, "intervention_s")
    added = _ratio(seconds, _total(rows, "baseline_duration_s"))
    return {
        "runs": len(rows),
        "km": km,
        "interventions": int(interventions),
        "interventions_per_km": _ratio(interventions, km),
        "handover_s": handover,
        "handover_share": _ratio(handover, seconds),
        "added_time_share": None if added is None else added - 1.0,
        "autonomy_ratio": _ratio(_total(rows, "autonomous_m"), _total(rows, "distance_m")),
    }
