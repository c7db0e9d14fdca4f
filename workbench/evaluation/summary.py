"""Counts and metrics per simulation, per benchmark and over every benchmark (Table I).

Per simulation and time to failure: detected / missed / undetectable failures and the false
alarms (on the nominal runs of its benchmark, and on its own windows where the protocol counts
them); per benchmark and over all of them pooled (``micro``) and as the mean of per-simulation
metrics (``macro``); and each of those averaged over the times to failure (``ttf`` null).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import polars as pl

from workbench.evaluation.calibration import is_false_alarm
from workbench.evaluation.metrics import metric_exprs, metric_names

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig
    from workbench.evaluation.protocols import Protocol

COUNT_COLUMNS = (
    "failures",
    "tp",
    "fn",
    "undetectable",
    "fp_nominal",
    "tn_nominal",
    "fp_anomalous",
    "tn_anomalous",
    "fp",
    "tn",
)
_FILLED = ("onsets", "tp", "fn", "undetectable", *COUNT_COLUMNS[4:8])
_IDENTITY_COLUMNS = (
    "protocol",
    "level",
    "averaging",
    "scorer",
    "benchmark",
    "simulation",
    "confidence",
    "ttf",
    "n_simulations",
)


def summary_columns() -> tuple[str, ...]:
    """The columns of the ``summary`` table, in order: identity, counts, every metric."""
    return (*_IDENTITY_COLUMNS, *COUNT_COLUMNS, *metric_names())


def _alarm_counts(prefix: str) -> list[pl.Expr]:
    alarm = is_false_alarm(pl.col("value"), pl.col("threshold"))
    return [
        alarm.sum().cast(pl.Int64).alias(f"fp_{prefix}"),
        (~alarm).sum().cast(pl.Int64).alias(f"tn_{prefix}"),
    ]


def false_alarms(
    windows: pl.DataFrame, thresholds: pl.DataFrame, groups: pl.DataFrame
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """False alarms and true negatives: per (scorer, benchmark, confidence) on the nominal
    windows of its calibration, and per (scorer, simulation, confidence) on the ``eligible``
    windows of anomalous runs."""
    th = thresholds.select("scorer", "benchmark", "confidence", "threshold")
    nominal = (
        windows.filter(pl.col("role") == "nominal")
        .select("scorer", "simulation", "value")
        .join(groups, on="simulation")
        .join(th, on=["scorer", "benchmark"])
        .group_by("scorer", "benchmark", "confidence")
        .agg(_alarm_counts("nominal"))
    )
    anomalous = (
        windows.filter(pl.col("eligible"))
        .select("scorer", "simulation", "benchmark", "value")
        .join(th, on=["scorer", "benchmark"])
        .group_by("scorer", "simulation", "confidence")
        .agg(_alarm_counts("anomalous"))
    )
    return nominal, anomalous


def _per_simulation(
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    thresholds: pl.DataFrame,
    groups: pl.DataFrame,
    sims: pl.DataFrame,
    labels: list[str],
    config: EvaluationConfig,
) -> pl.DataFrame:
    """Counts of every (anomalous simulation, scorer, confidence, ttf), without metrics."""
    anomalous = sims.filter(pl.col("role") == "anomalous").select("simulation", "benchmark")
    grid = (
        anomalous.join(pl.DataFrame({"scorer": labels}), how="cross")
        .join(pl.DataFrame({"confidence": list(config.confidences)}), how="cross")
        .join(pl.DataFrame({"ttf": list(config.ttfs)}), how="cross")
    )
    counts = failures.group_by("scorer", "simulation", "confidence", "ttf").agg(
        pl.len().cast(pl.Int64).alias("onsets"),
        (pl.col("outcome") == "detected").sum().cast(pl.Int64).alias("tp"),
        (pl.col("outcome") == "missed").sum().cast(pl.Int64).alias("fn"),
        (pl.col("outcome") == "undetectable").sum().cast(pl.Int64).alias("undetectable"),
    )
    nominal, anom = false_alarms(windows, thresholds, groups)
    return (
        grid.join(counts, on=["scorer", "simulation", "confidence", "ttf"], how="left")
        .join(nominal, on=["scorer", "benchmark", "confidence"], how="left")
        .join(anom, on=["scorer", "simulation", "confidence"], how="left")
        .with_columns(pl.col(*_FILLED).fill_null(0))
        .with_columns((pl.col("tp") + pl.col("fn")).alias("failures"))
    )


def _pooled(frame: pl.DataFrame, keys: list[str], protocol: Protocol) -> pl.DataFrame:
    """Micro (pooled counts) and macro (mean of per-simulation metrics) rows per ``keys``."""
    # the nominal counts of a benchmark are shared by its simulations: count them once
    nominal_once = (
        frame.group_by(list(dict.fromkeys([*keys, "benchmark"])))
        .agg(pl.col("fp_nominal").first(), pl.col("tn_nominal").first())
        .group_by(keys)
        .agg(pl.col("fp_nominal").sum(), pl.col("tn_nominal").sum())
    )
    sums = frame.group_by(keys).agg(
        pl.col("failures", "tp", "fn", "undetectable", "fp_anomalous", "tn_anomalous").sum(),
        pl.len().alias("n_simulations"),
    )
    out = protocol.false_alarms(sums.join(nominal_once, on=keys))
    micro = out.with_columns(*metric_exprs(), pl.lit("micro").alias("averaging"))
    macro_metrics = frame.group_by(keys).agg(pl.col(*metric_names()).mean())
    macro = out.join(macro_metrics, on=keys).with_columns(pl.lit("macro").alias("averaging"))
    return pl.concat([micro, macro], how="diagonal_relaxed")


def _averaged_over_ttf(per_ttf: pl.DataFrame) -> pl.DataFrame:
    group_keys = ["level", "averaging", "scorer", "benchmark", "simulation", "confidence"]
    return (
        per_ttf.group_by(group_keys, maintain_order=True)
        .agg(pl.col(*metric_names()).mean(), pl.col("n_simulations").first())
        .with_columns(pl.lit(None, dtype=pl.Float64).alias("ttf"))
    )


def summarise(
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    thresholds: pl.DataFrame,
    groups: pl.DataFrame,
    sims: pl.DataFrame,
    labels: list[str],
    protocol: Protocol,
    config: EvaluationConfig,
) -> pl.DataFrame:
    """Per simulation, per benchmark (micro: pooled counts; macro: mean of per-simulation
    metrics) and over all benchmarks, for each ttf and averaged over them (``ttf`` null)."""
    per_sim = _per_simulation(failures, windows, thresholds, groups, sims, labels, config)
    per_sim = protocol.false_alarms(per_sim).with_columns(
        *metric_exprs(), pl.lit("simulation").alias("level"), pl.lit("none").alias("averaging")
    )
    keys = ["scorer", "confidence", "ttf"]
    bench = _pooled(per_sim, [*keys, "benchmark"], protocol).with_columns(
        pl.lit("benchmark").alias("level")
    )
    everything = _pooled(per_sim, keys, protocol).with_columns(
        pl.lit("all").alias("benchmark"), pl.lit("all").alias("level")
    )
    per_ttf = pl.concat(
        [
            per_sim.with_columns(pl.lit(1, dtype=pl.UInt32).alias("n_simulations")).drop("onsets"),
            bench,
            everything,
        ],
        how="diagonal_relaxed",
    )
    summary = pl.concat([per_ttf, _averaged_over_ttf(per_ttf)], how="diagonal_relaxed")
    return (
        summary.with_columns(pl.lit(config.protocol).alias("protocol"))
        .select(summary_columns())
        .with_columns(pl.col("n_simulations").cast(pl.Int64))
        .sort(
            "scorer",
            "level",
            "averaging",
            "benchmark",
            "simulation",
            "confidence",
            "ttf",
            nulls_last=True,
        )
    )
