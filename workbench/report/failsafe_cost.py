"""What a fail-safe costs for what it prevents (``docs/failsafe.md``), from the summaries of
``workbench study failsafe --json``: the cost table, the verdict of each monitor against the
reference triggers, and the cost curve (prevented fraction against the handover share of
failure-free anomalous driving).

A monitor is worth its cost only if it prevents more than a trigger that does not look at the
network (``condition``: the weather's intensity; ``random``: nothing at all) handing over the
same share of driving in which there was nothing to prevent (:func:`verdicts`).
"""

from __future__ import annotations

from typing import Any

import polars as pl

EQUAL_SHARE = 0.05
"""Handover shares this close count as equal: the precision the random trigger reaches on a
campaign of a few runs (``tests/monitoring/test_failsafe_study.py``)."""

GOAL = {"prevented": 0.90, "failure_free_share": 0.10, "nominal_per_km": 0.2}
"""The issue's target: at least 90 % of failures prevented, at most 10 % of failure-free
anomalous driving handed over, at most 0.2 nominal interventions per km, camera-only fallback."""

COST_COLUMNS = (
    "arm",
    "prevented",
    "failing runs: handover share",
    "failure-free runs (km)",
    "failure-free interventions (/km)",
    "failure-free handover share",
    "failure-free added time",
    "failure-free autonomy",
    "nominal interventions in km (/km; 95 % interval)",
    "alarm to failure s p50/p90/max (on from start; none at onset)",
    "goal",
)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f} %"


def _num(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def mode_label(summary: dict[str, Any]) -> str:
    """``mode fallback``, the expert marked privileged: it steers from the true lane geometry,
    which no car has."""
    s = summary
    label = s["mode"] + (f" {s['fallback']}" if s.get("fallback") else "")
    if s.get("fallback") == "expert" and s["mode"] == "handover":
        label += ", privileged (ground truth)"
    return label


def arm_label(summary: dict[str, Any]) -> str:
    """:func:`mode_label`, the trigger and its setting."""
    s, label = summary, mode_label(summary)
    trigger = s.get("trigger", "monitor")
    if trigger == "condition":
        return f"{label}, condition >= {s['condition_level']:.2f}"
    if trigger == "random":
        return f"{label}, random {s['handover_share_target']:.2f}"
    return f"{label}, monitor {s['calibration_method']} {s['confidence']}"


def _group(summary: dict[str, Any], key: str) -> dict[str, Any]:
    return summary.get(key) or {}


def goal_verdict(summary: dict[str, Any]) -> str:
    """``met``, or which parts of :data:`GOAL` the arm misses."""
    s, free = summary, _group(summary, "anomalous_failure_free")
    misses = []
    if (s.get("prevented_fraction") or 0.0) < GOAL["prevented"]:
        misses.append("prevented")
    share = free.get("handover_share")
    if share is None or share > GOAL["failure_free_share"]:
        misses.append("handover share")
    per_km = s.get("nominal_interventions_per_km")
    if per_km is None:
        misses.append("nominal /km not measured")  # no nominal run: the part is unknown
    elif per_km > GOAL["nominal_per_km"]:
        misses.append("nominal /km")
    if s.get("mode") != "handover" or s.get("fallback") != "lanekeeper":
        misses.append("not the lanekeeper")
    return "met" if not misses else "missed: " + ", ".join(misses)


def _nominal_cell(summary: dict[str, Any]) -> str:
    """Nominal interventions, the km they were counted in, the rate and its exact Poisson
    interval (``nominal_interventions_per_km_ci95``; absent from older summaries)."""
    s, interval = summary, summary.get("nominal_interventions_per_km_ci95")
    rate = _num(s.get("nominal_interventions_per_km"))
    if interval is not None:
        rate += f"; {_num(interval[0])}-{_num(interval[1])}"
    return f"{s.get('nominal_interventions', '-')} in {_num(s.get('nominal_km'), 1)} ({rate})"


def cost_cells(summary: dict[str, Any]) -> list[str]:
    """One study's row of the cost table, as text in the order of :data:`COST_COLUMNS`."""
    s = summary
    failing, free = _group(s, "anomalous_failing"), _group(s, "anomalous_failure_free")
    timing = s.get("alarm_to_failure_s") or {}
    added = free.get("added_time_share")
    return [
        arm_label(s),
        f"{s.get('prevented', '-')} of {s.get('failures_without', '-')}"
        f" ({_pct(s.get('prevented_fraction'))})",
        _pct(failing.get("handover_share")),
        f"{free.get('runs', 0)} ({_num(free.get('km'))})",
        f"{free.get('interventions', 0)} ({_num(free.get('interventions_per_km'))})",
        _pct(free.get("handover_share")),
        "-" if added is None else f"{100 * added:+.0f} %",
        _num(free.get("autonomy_ratio")),
        _nominal_cell(s),
        f"{_num(timing.get('p50'), 1)}/{_num(timing.get('p90'), 1)}/{_num(timing.get('max'), 1)}"
        f" ({timing.get('alarm_on_from_start', '-')}; {timing.get('no_alarm_at_onset', '-')})",
        goal_verdict(s),
    ]


def cost_table(summaries: list[dict[str, Any]]) -> pl.DataFrame:
    """One row per study, the columns of :data:`COST_COLUMNS` (text)."""
    rows = [cost_cells(s) for s in summaries]
    return pl.DataFrame(rows, schema=list(COST_COLUMNS), orient="row")


def _point(summary: dict[str, Any]) -> tuple[float | None, float | None]:
    """(handover share of failure-free anomalous driving, prevented fraction)."""
    share = _group(summary, "anomalous_failure_free").get("handover_share")
    return share, summary.get("prevented_fraction")


def compare(monitor: dict[str, Any], reference: dict[str, Any]) -> str:
    """Whether the monitor's arm beats a reference trigger's arm: at equal handover share
    (within :data:`EQUAL_SHARE`) the one preventing more wins; at different shares only an
    arm that prevents at least as much for no more handover beats the other."""
    (share_m, prevented_m), (share_r, prevented_r) = _point(monitor), _point(reference)
    if share_m is None or prevented_m is None or share_r is None or prevented_r is None:
        return "not comparable (a share or a prevented fraction is undefined)"
    at = (
        f"{_pct(prevented_m)} against {_pct(prevented_r)} prevented at {_pct(share_m)} "
        f"against {_pct(share_r)} handed over"
    )
    if abs(share_m - share_r) <= EQUAL_SHARE:
        if prevented_m > prevented_r:
            return f"beats it at equal handover share ({at})"
        if prevented_m == prevented_r:
            return f"ties it at equal handover share ({at})"
        return f"loses to it at equal handover share ({at})"
    if prevented_m >= prevented_r and share_m <= share_r:
        return f"beats it: as much prevented for less handover ({at})"
    if prevented_r >= prevented_m and share_r <= share_m:
        return f"loses to it: as much prevented for less handover ({at})"
    return f"not comparable at these shares ({at}); run the reference at the monitor's share"


def verdicts(summaries: list[dict[str, Any]]) -> list[str]:
    """One line per (monitor arm, reference arm) of the same mode and fallback."""

    def kind(s: dict[str, Any]) -> tuple[Any, Any]:
        return s["mode"], s.get("fallback")

    monitors = [s for s in summaries if s.get("trigger", "monitor") == "monitor"]
    references = [s for s in summaries if s.get("trigger", "monitor") != "monitor"]
    return [
        f"{arm_label(m)} against {arm_label(r)}: {compare(m, r)}"
        for m in monitors
        for r in references
        if kind(m) == kind(r)
    ]


TRIGGER_MARKERS = {"monitor": "o", "condition": "s", "random": "^"}


def cost_figure(summaries: list[dict[str, Any]]) -> bytes:
    """The cost curve: prevented fraction against the handover share of failure-free anomalous
    driving, one point per study (confidence level and trigger), the goal's corner shaded."""
    from workbench.report.figures import _png, _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    top = 105.0
    ax.axvspan(
        0, GOAL["failure_free_share"] * 100, ymin=GOAL["prevented"] * 100 / top, color="#c8e6c9"
    )
    for s in summaries:
        share, prevented = _point(s)
        if share is None or prevented is None:
            continue
        trigger = s.get("trigger", "monitor")
        ax.plot(100 * share, 100 * prevented, TRIGGER_MARKERS.get(trigger, "x"), ms=8,
                label=arm_label(s))  # fmt: skip
    ax.set_xlim(0, 100)
    ax.set_ylim(0, top)
    ax.set_xlabel("handover share of failure-free anomalous driving (%)")
    ax.set_ylabel("failures prevented (%)")
    ax.set_title("What the fail-safe prevents for what it hands over (goal: shaded)")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="lower right")
    return _png(fig)
