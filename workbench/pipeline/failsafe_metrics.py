"""What the fail-safe study measures, from a run's trace and result (``docs/failsafe.md``).

- *lead time* of a failure of a baseline run: from the first frame in alarm within the last
  :data:`LEAD_WINDOW_S` seconds before its onset, to the onset (None: no alarm in that time);
- *false alarms* of a nominal run: its one-second window maxima (the windows the thresholds
  are calibrated on) above the engage threshold (:func:`is_false_alarm`);
- the study's summary: failures without and with the fail-safe, prevented and caused, nominal
  interventions per km, autonomy ratios, stranded runs, lead-time and time-to-safe percentiles,
  and the measured nominal false-alarm rate next to ``alpha``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from workbench.evaluation.calibration import is_false_alarm
from workbench.evaluation.windows import window_aggregates

LEAD_WINDOW_S = 10.0
PERCENTILES = (10, 50, 90)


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
        "time_to_safe_s": percentiles([t for row in rows for t in row["time_to_safe_s"]]),
        "alpha": None if confidence is None else 1.0 - confidence,
        "held_out_nominal_runs": len(held_out),
        "held_out_nominal_windows": int(windows),
        "nominal_false_alarm_rate": _ratio(_total(held_out, "false_alarms"), windows),
    }
