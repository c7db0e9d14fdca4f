"""Run-level alarms (``alarms``) and the warm-up of a run.

A nominal run is judged on the protocol's own windows (those its false alarms are counted
on); an anomalous run, in both protocols, on the corrected protocol's one-second windows of raw
scores (:func:`anomalous_windows`; the faithful protocol has no windows of anomalous runs, and
compares their raw scores with its thresholds too). An alarm window is one whose aggregate
raises an alarm (:func:`~workbench.evaluation.calibration.raises_alarm`) against the protocol's
threshold.

Warm-up: the first ``warmup_s`` seconds of a run (from its first frame) are the simulator's
transient (the car starts at cruising speed), not the condition's. A window is in the warm-up
when it starts before the warm-up ends. First alarms are taken after it and alarms inside it
counted apart (``warmup_alarms``); only ``exclude_warmup`` takes the warm-up out of detection
and false-alarm counts (:func:`exclude_warmup_windows`, :func:`exclude_warmup_failures`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import polars as pl

from workbench.evaluation.calibration import raises_alarm
from workbench.evaluation.frames import NS_PER_S
from workbench.evaluation.protocols.corrected import corrected_windows, mark_eligible
from workbench.evaluation.references import with_kind

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig

WARMUP_REASON = "warmup"
ALARM_COLUMNS = (
    "protocol",
    "scorer",
    "kind",
    "benchmark",
    "simulation",
    "role",
    "confidence",
    "failures",
    "alarmed",
    "alarm_windows",
    "eligible_windows",
    "alarmed_window_share",
    "first_alarm_s",
    "first_alarm_frame",
    "warmup_alarms",
)


def in_warmup(start: str, config: EvaluationConfig) -> pl.Expr:
    """Whether the window (or frame) starting at column ``start`` lies in the warm-up of its
    run, over rows holding the run's ``t_first_ns``."""
    warmup_ns = int(round(config.warmup_s * NS_PER_S))
    return pl.col(start) < pl.col("t_first_ns") + warmup_ns


def _with_first_frame_time(table: pl.DataFrame, sims: pl.DataFrame) -> pl.DataFrame:
    return table.join(sims.select("simulation", "t_first_ns"), on="simulation", how="left")


def anomalous_windows(
    df: pl.DataFrame, sims: pl.DataFrame, labels: list[str], config: EvaluationConfig
) -> pl.DataFrame:
    """One-second windows of every anomalous run and scorer, as the corrected protocol has
    them, with ``eligible`` (no off-track frame, not within ``guard_s`` before an onset),
    ``intensity`` (the mean condition intensity of their frames, null without the column),
    ``t_first_ns`` of the run and ``in_warmup``."""
    runs = df.filter(pl.col("role") == "anomalous")
    windows = corrected_windows(runs, labels, config)  # the corrected protocol's own windows
    windows = mark_eligible(windows, runs, config.guard_s)
    if "condition_intensity" in df.columns:
        window_ns = config.window_s * NS_PER_S
        intensity = runs.group_by(
            "simulation", (pl.col("t_ns") / window_ns).floor().cast(pl.Int64).alias("window")
        ).agg(pl.col("condition_intensity").mean().alias("intensity"))
        windows = windows.join(intensity, on=["simulation", "window"], how="left")
    else:
        windows = windows.with_columns(pl.lit(None, dtype=pl.Float64).alias("intensity"))
    return _with_first_frame_time(windows, sims).with_columns(
        in_warmup("start_ns", config).alias("in_warmup")
    )


def exclude_warmup_windows(
    windows: pl.DataFrame, sims: pl.DataFrame, config: EvaluationConfig
) -> pl.DataFrame:
    """``--exclude-warmup``: the nominal windows of the warm-up left out (no threshold is fitted
    on them, no false alarm counted), the anomalous ones made ineligible as false alarms."""
    flagged = _with_first_frame_time(windows, sims).with_columns(
        in_warmup("start_ns", config).alias("_warm")
    )
    return (
        flagged.filter(~((pl.col("role") == "nominal") & pl.col("_warm")))
        .with_columns(pl.col("eligible") & ~pl.col("_warm"))
        .select(windows.columns)
    )


def exclude_warmup_failures(
    fw: pl.DataFrame, sims: pl.DataFrame, config: EvaluationConfig
) -> pl.DataFrame:
    """``--exclude-warmup``: a failure whose detection window starts in the warm-up is
    undetectable (reason ``warmup``)."""
    flagged = _with_first_frame_time(fw, sims).with_columns(
        (pl.col("detectable") & in_warmup("window_start_ns", config)).alias("_warm")
    )
    return flagged.with_columns(
        pl.col("detectable") & ~pl.col("_warm"),
        pl.when(pl.col("_warm"))
        .then(pl.lit(WARMUP_REASON))
        .otherwise(pl.col("reason"))
        .alias("reason"),
    ).select(fw.columns)


def _judged_windows(
    windows: pl.DataFrame,
    anomalous: pl.DataFrame,
    df: pl.DataFrame,
    sims: pl.DataFrame,
    groups: pl.DataFrame,
    config: EvaluationConfig,
) -> pl.DataFrame:
    """The windows each run is judged on, with the benchmark it is judged for (an anomalous
    run its own, a nominal run each benchmark it calibrates), ``last_t_ns`` (the time of the
    window's last frame), ``t_first_ns`` and ``in_warmup``."""
    keep = ["scorer", "simulation", "role", "eligible", "value", "start_ns", "last_frame"]
    nominal = _with_first_frame_time(
        windows.filter(pl.col("role") == "nominal").select(keep), sims
    ).with_columns(in_warmup("start_ns", config).alias("in_warmup"))
    pairs = pl.concat(
        [
            sims.filter(pl.col("role") == "anomalous").select("benchmark", "simulation"),
            groups.select("benchmark", "simulation"),
        ]
    ).unique()
    judged = pl.concat([nominal, anomalous.select(nominal.columns)]).join(pairs, on="simulation")
    # only the frames that end a window: a join against every frame of the table (over a
    # million rows) was most of the alarm table's time; the rows kept are those it matched
    last = judged["last_frame"].unique()
    times = df.select("simulation", pl.col("frame").alias("last_frame"), "t_ns").filter(
        pl.col("last_frame").is_in(last.implode())
    )
    return judged.join(times, on=["simulation", "last_frame"], how="left").rename(
        {"t_ns": "last_t_ns"}
    )


def alarm_table(
    windows: pl.DataFrame,
    anomalous: pl.DataFrame,
    df: pl.DataFrame,
    thresholds: pl.DataFrame,
    sims: pl.DataFrame,
    groups: pl.DataFrame,
    config: EvaluationConfig,
) -> pl.DataFrame:
    """One row per (scorer, benchmark, simulation, confidence): ``failures`` (onsets of the
    run), ``alarmed`` (an alarm window), ``alarm_windows``, ``eligible_windows`` (the run's
    negative windows: those eligible as false alarms, every window of a nominal run),
    ``alarmed_window_share`` (alarm windows among them; null without any), ``first_alarm_s``
    and ``first_alarm_frame`` (the last frame of the first alarm window after the warm-up, its
    time in seconds from the run's first frame) and ``warmup_alarms``.

    Args:
        windows: the protocol's windows (its nominal ones are read).
        anomalous: :func:`anomalous_windows`.
        df: the prepared frame table.
        thresholds: the protocol's thresholds.
    """
    th = thresholds.select("scorer", "benchmark", "confidence", "threshold")
    alarm = raises_alarm(pl.col("value"), pl.col("threshold"))
    counted = ~pl.col("in_warmup") if config.exclude_warmup else pl.lit(True)
    negative = ((pl.col("role") == "nominal") | pl.col("eligible")) & counted
    after = alarm & ~pl.col("in_warmup")
    rows = (
        _judged_windows(windows, anomalous, df, sims, groups, config)
        .join(th, on=["scorer", "benchmark"])
        .sort("start_ns")
        .group_by("scorer", "benchmark", "simulation", "role", "confidence")
        .agg(
            (alarm & counted).sum().cast(pl.Int64).alias("alarm_windows"),
            negative.sum().cast(pl.Int64).alias("eligible_windows"),
            (alarm & negative).sum().cast(pl.Int64).alias("_negative_alarms"),
            (alarm & pl.col("in_warmup")).sum().cast(pl.Int64).alias("warmup_alarms"),
            pl.col("last_t_ns").filter(after).first().alias("_first_t"),
            pl.col("last_frame").filter(after).first().alias("first_alarm_frame"),
            pl.col("t_first_ns").first(),
        )
    )
    share = pl.col("_negative_alarms") / pl.col("eligible_windows")
    return with_kind(
        rows.join(sims.select("simulation", pl.col("n_onsets").alias("failures")), on="simulation")
        .with_columns(
            (pl.col("alarm_windows") > 0).alias("alarmed"),
            pl.when(pl.col("eligible_windows") > 0)
            .then(share)
            .otherwise(None)
            .alias("alarmed_window_share"),
            ((pl.col("_first_t") - pl.col("t_first_ns")) / NS_PER_S).alias("first_alarm_s"),
            pl.lit(config.protocol).alias("protocol"),
        )
        .select([c for c in ALARM_COLUMNS if c != "kind"])
    ).sort("scorer", "benchmark", "simulation", "confidence")
