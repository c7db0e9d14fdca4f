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
from workbench.evaluation.metrics import (
    DEFINED_PREFIX,
    defined_exprs,
    metric_exprs,
    metric_names,
)
from workbench.evaluation.references import kind_of

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig
    from workbench.evaluation.inputs import EvaluationInputs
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
    "kind",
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
    """False alarms and true negatives: per (scorer, benchmark, nominal simulation,
    confidence) on the nominal windows of the benchmark's calibration (with the threshold they
    were judged against), and per (scorer, simulation, confidence) on the ``eligible`` windows
    of anomalous runs."""
    th = thresholds.select("scorer", "benchmark", "confidence", "threshold")
    nominal = (
        windows.filter(pl.col("role") == "nominal")
        .select("scorer", "simulation", "value")
        .join(groups, on="simulation")
        .join(th, on=["scorer", "benchmark"])
        .group_by("scorer", "benchmark", "simulation", "confidence", "threshold")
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


def nominal_counts(nominal: pl.DataFrame, keys: list[str]) -> pl.DataFrame:
    """Nominal FP and TN per ``keys`` (``scorer``, ``confidence`` and maybe ``benchmark``),
    each nominal simulation counted once: benchmarks that share it and its threshold (the same
    calibration) pool one set of windows. Judged against different thresholds, its windows are
    different decisions and count once per threshold."""
    # rows alike in keys, simulation and threshold hold the same counts: any one would do
    subset = [*keys, "simulation", "threshold"]
    once = nominal.unique(subset=subset, keep="first")  # pragma: no mutate
    return once.group_by(keys).agg(pl.col("fp_nominal", "tn_nominal").sum())


def _per_simulation(
    failures: pl.DataFrame,
    anomalous_fp: pl.DataFrame,
    nominal_fp: pl.DataFrame,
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
    nominal = nominal_counts(nominal_fp, ["scorer", "benchmark", "confidence"])
    return (
        grid.join(counts, on=["scorer", "simulation", "confidence", "ttf"], how="left")
        # every benchmark with an anomalous run has calibrated nominal windows (else no
        # threshold): the left join (and the fill of its nulls below) never misses
        .join(nominal, on=["scorer", "benchmark", "confidence"], how="left")  # pragma: no mutate
        .join(anomalous_fp, on=["scorer", "simulation", "confidence"], how="left")
        .with_columns(pl.col(*_FILLED).fill_null(0))
        .with_columns((pl.col("tp") + pl.col("fn")).alias("failures"))
    )


def _with_metrics(counts: pl.DataFrame, protocol: Protocol) -> pl.DataFrame:
    """The metrics of each row's counts (the protocol's convention) and whether each is
    defined (``defined:<metric>``)."""
    return counts.with_columns(*metric_exprs(convention=protocol.metric_value), *defined_exprs())


def _macro(per_sim: pl.DataFrame, keys: list[str], detectable: pl.Expr) -> pl.DataFrame:
    """Per ``keys``: the mean of each per-simulation metric over the simulations where it is
    defined, and ``n_simulations``: those with a detectable failure (recall and F3 defined)."""
    return per_sim.group_by(keys).agg(
        *[pl.col(m).filter(pl.col(DEFINED_PREFIX + m)).mean() for m in metric_names()],
        detectable.sum().cast(pl.Int64).alias("n_simulations"),
    )


def _pooled(
    per_sim: pl.DataFrame, nominal: pl.DataFrame, keys: list[str], protocol: Protocol
) -> pl.DataFrame:
    """Micro (pooled counts) and macro (mean of per-simulation metrics) rows per ``keys``;
    ``nominal`` holds the nominal FP/TN per ``keys`` but ``ttf``."""
    sums = per_sim.group_by(keys).agg(
        pl.col("failures", "tp", "fn", "undetectable", "fp_anomalous", "tn_anomalous").sum(),
        pl.len().cast(pl.Int64).alias("n_simulations"),
    )
    on = [k for k in keys if k != "ttf"]
    # every benchmark with an anomalous run has calibrated nominal windows: the join never
    # misses, the fill is a guard
    with_nominal = sums.join(nominal, on=on, how="left").fill_null(0)  # pragma: no mutate
    counts = protocol.false_alarms(with_nominal)
    micro = _with_metrics(counts, protocol).with_columns(pl.lit("micro").alias("averaging"))
    macro = counts.drop("n_simulations").join(
        _macro(per_sim, keys, pl.col("failures") > 0), on=keys
    )
    return pl.concat(
        [micro, macro.with_columns(pl.lit("macro").alias("averaging"))], how="diagonal_relaxed"
    )


def _mean_over_ttf(rows: pl.DataFrame, keys: list[str]) -> pl.DataFrame:
    """Each metric's mean over the TTFs where it is defined (``ttf`` null); defined when it is
    at some TTF."""
    names = metric_names()
    return (
        rows.group_by(keys, maintain_order=True)  # pragma: no mutate (the summary is sorted)
        .agg(
            *[pl.col(m).filter(pl.col(DEFINED_PREFIX + m)).mean() for m in names],
            *[pl.col(DEFINED_PREFIX + m).any() for m in names],
            (pl.col("failures") > 0).any().alias("_detectable"),
            pl.col("n_simulations").first(),
        )
        # the summary's relaxed concat would give the same null Float64 ttf
        .with_columns(pl.lit(None, dtype=pl.Float64).alias("ttf"))  # pragma: no mutate
    )


# the bootstrap (workbench.evaluation.uncertainty) averages its replicated rows by the same rule
mean_over_ttf = _mean_over_ttf


def summarise(
    inputs: EvaluationInputs,
    *,
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    thresholds: pl.DataFrame,
) -> pl.DataFrame:
    """Per simulation, per benchmark (micro: pooled counts; macro: mean of per-simulation
    metrics where defined) and over all benchmarks, for each ttf and averaged over them (``ttf``
    null). PROTOCOL.md, "Aggregation"."""
    sims, labels, protocol, config = inputs.sims, inputs.labels, inputs.protocol, inputs.config
    nominal_fp, anomalous_fp = false_alarms(windows, thresholds, inputs.groups)
    counts = _per_simulation(failures, anomalous_fp, nominal_fp, sims, labels, config)
    per_sim = _with_metrics(protocol.false_alarms(counts), protocol).with_columns(
        pl.lit(1, dtype=pl.Int64).alias("n_simulations")  # pragma: no mutate (cast below)
    )
    used = nominal_fp.join(per_sim.select("benchmark").unique(), on="benchmark")
    per_ttf, averaged = [], []
    sim_keys = ["scorer", "benchmark", "simulation", "confidence"]
    per_sim_avg = _mean_over_ttf(per_sim, sim_keys)
    for level, extra in (("benchmark", ["benchmark"]), ("all", [])):
        keys = ["scorer", "confidence", *extra]
        pooled = _pooled(per_sim, nominal_counts(used, keys), [*keys, "ttf"], protocol)
        micro = pooled.filter(pl.col("averaging") == "micro")
        macro = _macro(per_sim_avg, keys, pl.col("_detectable"))
        named = [pl.lit(level).alias("level")]
        if not extra:
            named.append(pl.lit("all").alias("benchmark"))
        per_ttf.append(pooled.with_columns(named))
        averaged.append(
            _mean_over_ttf(micro, keys).with_columns(*named, pl.lit("micro").alias("averaging"))
        )
        averaged.append(
            macro.with_columns(
                *named,
                pl.lit("macro").alias("averaging"),
                # the relaxed concat below gives the same null Float64 ttf
                pl.lit(None, dtype=pl.Float64).alias("ttf"),  # pragma: no mutate
            )
        )
    simulation = [pl.lit("simulation").alias("level"), pl.lit("none").alias("averaging")]
    summary = pl.concat(
        [
            per_sim.drop("onsets").with_columns(simulation),
            per_sim_avg.with_columns(simulation),
            *per_ttf,
            *averaged,
        ],
        how="diagonal_relaxed",
    )
    return (
        summary.with_columns(pl.lit(config.protocol).alias("protocol"), kind_of("scorer"))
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


def micro_by(per_simulation: pl.DataFrame, by: str, protocol: Protocol) -> pl.DataFrame:
    """Micro rows per (scorer, confidence, ``by``), for each TTF and their mean (``ttf`` null),
    from a summary's per-simulation rows of one protocol with a grouping column ``by`` added
    (a set of runs, a condition): the counts of the group's simulations pooled as a benchmark's
    are, each benchmark's nominal windows counted once per threshold."""
    rows = per_simulation.filter(pl.col("ttf").is_not_null())
    keys = ["scorer", "confidence", by]
    # the simulations of one benchmark hold the same nominal counts (one threshold): any one
    # will do, so which one `unique` keeps is not a decision
    nominal = (
        rows.unique(subset=[*keys, "benchmark"], keep="first")  # pragma: no mutate
        .group_by(keys)
        .agg(pl.col("fp_nominal", "tn_nominal").sum())
    )
    pooled = _pooled(rows.with_columns(*defined_exprs()), nominal, [*keys, "ttf"], protocol)
    micro = pooled.filter(pl.col("averaging") == "micro")
    return pl.concat([micro, _mean_over_ttf(micro, keys)], how="diagonal_relaxed")
