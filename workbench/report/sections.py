"""Report sections beyond the paper's tables: results per condition, the condition's intensity
at failures and first alarms of ramped runs, and fail-safe studies.

The first two need the ``condition`` and ``condition_intensity`` columns that ``evaluate`` keeps
in its frame table when the logs have them (simulator logs); without them the sections are
left out.
"""

from __future__ import annotations

from typing import Any

import polars as pl

from workbench.evaluation.calibration import raises_alarm
from workbench.evaluation.protocols import DEFAULT_PROTOCOL, by_protocol, get_protocol
from workbench.evaluation.summary import micro_by
from workbench.report import tables as rt
from workbench.report.failsafe_cost import mode_label

# a run whose intensity changes by more than this is ramped (intensities are logged as floats)
RAMPED_SPAN = 1e-6


def simulation_conditions(frames: pl.DataFrame) -> pl.DataFrame:
    """``simulation`` -> ``condition`` (its first frame's), for frames with the column."""
    return frames.group_by("simulation").agg(pl.col("condition").first()).sort("simulation")


def grouped_table(
    summary: pl.DataFrame, groups: pl.DataFrame, best: pl.DataFrame, by: str
) -> pl.DataFrame:
    """Per protocol, method (at its best confidence) and group (``groups``: ``simulation`` ->
    ``by``): anomalous runs, failures, and precision, recall and F3 in percent, the group's
    counts pooled (micro) and averaged over TTF. Undefined metrics are empty."""
    per_sim = (
        rt.with_method(summary)
        .filter(pl.col("level") == "simulation")
        .join(groups, on="simulation")
    )
    parts = []
    for (protocol,), rows in per_sim.group_by(["protocol"], maintain_order=True):
        rows = rows.join(
            best.filter(pl.col("protocol") == protocol).select("method", "confidence"),
            on=["method", "confidence"],
        )
        pooled = micro_by(rows, by, get_protocol(protocol)).filter(pl.col("ttf").is_null())
        runs = rows.group_by("scorer", by).agg(pl.col("simulation").n_unique().alias("runs"))
        onsets = (
            rows.group_by("scorer", by, "simulation")
            .agg((pl.col("failures") + pl.col("undetectable")).max().alias("onsets"))
            .group_by("scorer", by)
            .agg(pl.col("onsets").sum())
        )
        parts.append(
            pooled.join(runs, on=["scorer", by])
            .join(onsets, on=["scorer", by])
            .with_columns(pl.lit(protocol).alias("protocol"))
        )
    if not parts:
        return pl.DataFrame()
    table = rt.with_method(pl.concat(parts, how="diagonal_relaxed"))
    return table.sort(by_protocol("method", by)).select(
        "protocol",
        "method",
        "confidence",
        by,
        "runs",
        pl.col("onsets").alias("failures"),
        *[(pl.col(m) * 100).round(1).alias(label) for m, label in _METRIC_LABELS],
    )


_METRIC_LABELS = (("precision", "Pr"), ("recall", "Re"), ("f3", "F3"))


def _alarm_windows(
    windows: pl.DataFrame, thresholds: pl.DataFrame, best: pl.DataFrame, protocol: str
) -> pl.DataFrame:
    """The windows (of ``protocol``) that raise an alarm, each method at its best confidence."""
    mine = pl.col("protocol") == protocol
    chosen = (
        rt.with_method(thresholds)
        .filter(mine)
        .join(best.filter(mine).select("method", "confidence"), on=["method", "confidence"])
        .select("method", "benchmark", "threshold")
    )
    return (
        rt.with_method(windows)
        .filter(mine)
        .join(chosen, on=["method", "benchmark"])
        .filter(raises_alarm(pl.col("value"), pl.col("threshold")))
    )


def _state_at(rows: pl.DataFrame, level: pl.DataFrame, event: str) -> pl.DataFrame:
    """``rows`` with the intensity and time of the frame in ``<event>_frame``, as
    ``<event>_intensity`` and ``<event>_t_ns`` (null where the event did not happen)."""
    state = level.select(
        "simulation",
        pl.col("frame").alias(f"{event}_frame"),
        pl.col("condition_intensity").alias(f"{event}_intensity"),
        pl.col("t_ns").alias(f"{event}_t_ns"),
    )
    return rows.join(state, on=["simulation", f"{event}_frame"], how="left")


def intensity_rows(
    frames: pl.DataFrame,
    windows: pl.DataFrame,
    thresholds: pl.DataFrame,
    best: pl.DataFrame,
    warmup_s: float = 0.0,
) -> pl.DataFrame:
    """Per ramped anomalous simulation and method: the condition's intensity and time at the
    first failure onset and at the first alarm (the end of the first window at or above the
    method's threshold, default protocol, best confidence, that starts after the run's first
    ``warmup_s`` seconds), and the lead (s) of that alarm."""
    protocol = DEFAULT_PROTOCOL
    if "condition_intensity" not in frames.columns or protocol not in windows["protocol"]:
        return pl.DataFrame()
    level = frames.select("simulation", "frame", "t_ns", "condition_intensity")
    ramped = (
        frames.filter(pl.col("role") == "anomalous")
        .group_by("simulation")
        .agg(
            (pl.col("condition_intensity").max() - pl.col("condition_intensity").min()).alias(
                "span"
            )
        )
        .filter(pl.col("span") > RAMPED_SPAN)
        .select("simulation")
    )
    first_failure = (
        frames.join(ramped, on="simulation")
        .filter(pl.col("onset"))
        .group_by("simulation")
        .agg(pl.col("frame").min().alias("failure_frame"))
    )
    starts = frames.group_by("simulation").agg(pl.col("t_ns").min().alias("t_first_ns"))
    first_alarm = (
        _alarm_windows(windows, thresholds, best, protocol)
        .join(ramped, on="simulation")
        .join(starts, on="simulation")
        .filter(pl.col("start_ns") >= pl.col("t_first_ns") + int(round(warmup_s * 1e9)))
        .group_by("simulation", "method")
        .agg(pl.col("last_frame").min().alias("alarm_frame"))
    )
    methods = rt.with_method(windows).select("method").unique()
    rows = (
        ramped.join(methods, how="cross")
        .join(first_failure, on="simulation", how="left")
        .join(first_alarm, on=["simulation", "method"], how="left")
    )
    rows = _state_at(_state_at(rows, level, "failure"), level, "alarm")
    conditions = simulation_conditions(frames)
    return (
        rows.join(conditions, on="simulation")
        .with_columns(((pl.col("failure_t_ns") - pl.col("alarm_t_ns")) / 1e9).alias("lead_s"))
        .select(
            "simulation",
            "condition",
            "method",
            "failure_intensity",
            "alarm_intensity",
            "lead_s",
        )
        .sort("simulation", "method")
    )


def intensity_table(rows: pl.DataFrame) -> pl.DataFrame:
    """Per method, over the ramped runs: runs, runs with a failure, those alarmed before it,
    and the median intensity at the first failure and at the first alarm (over every ramped
    run with an alarm, and apart over those with a failure and those without), and the median
    lead over the runs with a failure."""
    alarmed_first = pl.col("lead_s") > 0
    failing = pl.col("failure_intensity").is_not_null()
    return (
        rows.group_by("method")
        .agg(
            pl.len().alias("ramped_runs"),
            pl.col("failure_intensity").is_not_null().sum().alias("with_failure"),
            alarmed_first.sum().alias("alarm_before_failure"),
            pl.col("alarm_intensity").is_not_null().sum().alias("with_alarm"),
            pl.col("failure_intensity").median().round(3).alias("intensity_failure_p50"),
            pl.col("alarm_intensity").median().round(3).alias("intensity_alarm_p50"),
            pl.col("alarm_intensity")
            .filter(failing)
            .median()
            .round(3)
            .alias("intensity_alarm_p50_failing"),
            pl.col("alarm_intensity")
            .filter(~failing)
            .median()
            .round(3)
            .alias("intensity_alarm_p50_failure_free"),
            pl.col("lead_s")
            .filter(pl.col("failure_intensity").is_not_null())
            .median()
            .round(2)
            .alias("lead_s_p50"),
        )
        .sort("method")
    )


def alarmed_runs_table(alarms: pl.DataFrame, best: pl.DataFrame) -> pl.DataFrame:
    """Per protocol and method (at its best confidence level): the failure-free anomalous runs,
    how many of them raise an alarm and the median share of their windows that alarm, beside
    the same for the failing runs and the nominal runs (``alarms`` table)."""
    chosen = rt.with_method(alarms).join(
        best.select("protocol", "method", "confidence"), on=["protocol", "method", "confidence"]
    )
    group = (
        pl.when(pl.col("role") == "nominal")
        .then(pl.lit("nominal"))
        .when(pl.col("failures") > 0)
        .then(pl.lit("failing"))
        .otherwise(pl.lit("failure_free"))
        .alias("runs")
    )
    per_group = (
        chosen.with_columns(group)
        .group_by("protocol", "method", "kind", "confidence", "runs")
        .agg(
            pl.col("simulation").n_unique().alias("n"),
            pl.col("simulation").filter(pl.col("alarmed")).n_unique().alias("alarmed"),
            (pl.col("alarmed_window_share").median() * 100).round(1).alias("share"),
        )
    )
    parts = []
    for runs in ("failure_free", "failing", "nominal"):
        part = per_group.filter(pl.col("runs") == runs).select(
            "protocol",
            "method",
            "kind",
            "confidence",
            pl.format("{} of {}", "alarmed", "n").alias(f"{runs} alarmed"),
            pl.col("share").alias(f"{runs} alarm windows %"),
        )
        parts.append(part)
    keys = ["protocol", "method", "kind", "confidence"]
    table = parts[0]
    for part in parts[1:]:
        table = table.join(part, on=keys, how="full", coalesce=True)
    return table.sort(by_protocol("method"))


FAILSAFE_COLUMNS = (
    "mode",
    "calibration",
    "failures without",
    "with",
    "prevented",
    "caused",
    "nominal km",
    "nominal interventions (/km)",
    "autonomy anomalous",
    "autonomy nominal",
    "stranded",
    "lead time s p10/p50/p90 (unwarned)",
    "time to safe s p50/max",
    "false-alarm rate (windows) vs alpha",
)


def _f(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def seconds_text(value: float | None) -> str:
    """Seconds of a lead time or a time to safe, to 0.01 s: a frame period (0.05 s at 20 fps)
    must show, and a value is rounded as written, half up (2.05 is "2.05", 1.025 is "1.03"),
    not as its binary float (1.02499...)."""
    import decimal

    if value is None:
        return "-"
    exact = decimal.Decimal(repr(float(value)))
    return str(exact.quantize(decimal.Decimal("0.01"), rounding=decimal.ROUND_HALF_UP))


FAILSAFE_KEYS = (
    "mode", "calibration_method", "confidence", "failures_without", "failures_with",
    "prevented", "prevented_fraction", "caused", "nominal_km", "nominal_interventions",
    "nominal_interventions_per_km", "autonomy_ratio_anomalous", "autonomy_ratio_nominal",
    "stranded", "lead_time_s.p10", "lead_time_s.p50", "lead_time_s.p90", "lead_time_s.unwarned",
    "time_to_safe_s.p50", "time_to_safe_s.max", "nominal_false_alarm_rate",
    "held_out_nominal_windows",
)  # fmt: skip
"""What :func:`failsafe_cells` reads from a summary (``a.b``: key ``b`` of the record ``a``)."""


def missing_failsafe_keys(summary: dict[str, Any]) -> list[str]:
    """The :data:`FAILSAFE_KEYS` that ``summary`` lacks (an older or hand-edited one)."""
    missing = []
    for key in FAILSAFE_KEYS:
        record, _, inner = key.partition(".")
        value = summary.get(record)
        if record not in summary or (inner and not (isinstance(value, dict) and inner in value)):
            missing.append(key)
    return missing


def failsafe_cells(summary: dict[str, Any]) -> list[str]:
    """One fail-safe study's row (the ``summary`` of ``study failsafe --json``), as text in the
    order of :data:`FAILSAFE_COLUMNS`."""
    s = summary
    trigger = s.get("trigger", "monitor")
    mode = mode_label(s) + ("" if trigger == "monitor" else f", {trigger} trigger")
    lead, safe = s["lead_time_s"], s["time_to_safe_s"]
    fraction = s["prevented_fraction"]
    alpha = "-" if s.get("alpha") is None else f"{s['alpha']:.3g}"
    return [
        mode,
        f"{s['calibration_method']} {s['confidence']}",
        str(s["failures_without"]),
        str(s["failures_with"]),
        f"{s['prevented']} ({_f(None if fraction is None else 100 * fraction, 0)} %)",
        str(s["caused"]),
        _f(s["nominal_km"]),
        f"{s['nominal_interventions']} ({_f(s['nominal_interventions_per_km'])})",
        _f(s["autonomy_ratio_anomalous"]),
        _f(s["autonomy_ratio_nominal"]),
        str(s["stranded"]),
        "/".join(seconds_text(lead[q]) for q in ("p10", "p50", "p90")) + f" ({lead['unwarned']})",
        f"{seconds_text(safe['p50'])}/{seconds_text(safe['max'])}",
        f"{_f(s['nominal_false_alarm_rate'], 4)} ({s['held_out_nominal_windows']}) vs {alpha}",
    ]


def failsafe_table(summaries: list[dict[str, Any]]) -> pl.DataFrame:
    """One row per fail-safe study, the columns of :data:`FAILSAFE_COLUMNS` (text)."""
    rows = [failsafe_cells(s) for s in summaries]
    return pl.DataFrame(rows, schema=list(FAILSAFE_COLUMNS), orient="row")
