"""Operating points out of sample: the held-out nominal false-alarm rate of each threshold
(leave one nominal run out of the fit) and each method's confidence level chosen by leaving one
condition family out (PROTOCOL.md, "Uncertainty and tests")."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.errors import CalibrationError
from workbench.evaluation.calibration import is_false_alarm
from workbench.evaluation.inference import wilson_interval
from workbench.evaluation.metrics import defined_exprs, metric_exprs
from workbench.evaluation.summary import mean_over_ttf, micro_by
from workbench.evaluation.thresholds import fit_gamma_threshold

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig
    from workbench.evaluation.protocols import Protocol

HELDOUT_COLUMNS = ("heldout_false_alarm_rate", "heldout_ci_low", "heldout_ci_high")


def _heldout_alarms(
    runs: dict[str, np.ndarray], confidences: tuple[float, ...]
) -> tuple[np.ndarray, int]:
    """False alarms at each confidence of every run judged by the Gamma fitted on the others'
    windows, and how many windows were judged. A run whose complement cannot be fitted
    (constant scores) is left out: it has no held-out threshold."""
    # float counts would give the same rates and intervals: the dtype is not a decision
    alarms, judged = np.zeros(len(confidences), dtype=np.int64), 0  # pragma: no mutate
    for name, values in runs.items():
        others = np.concatenate([v for n, v in runs.items() if n != name])
        try:
            fit = fit_gamma_threshold(others, confidences[0])
        except CalibrationError:
            continue
        for i, confidence in enumerate(confidences):
            alarms[i] += int(is_false_alarm(values, fit.at(confidence).threshold).sum())
        judged += values.size
    return alarms, judged


def _rule_alarms(
    runs: dict[str, np.ndarray], threshold: float, confidences: tuple[float, ...]
) -> tuple[np.ndarray, int]:
    """A rule's threshold is fitted on nothing, so every nominal window is held out already:
    its false alarms (the same at each confidence) among all of them."""
    values = np.concatenate(list(runs.values()))
    alarms = int(is_false_alarm(values, threshold).sum())
    return np.full(len(confidences), alarms, dtype=np.int64), values.size


def heldout_false_alarms(
    windows: pl.DataFrame,
    groups: pl.DataFrame,
    config: EvaluationConfig,
    rules: Mapping[str, float] | None = None,
) -> pl.DataFrame:
    """Per (scorer, benchmark, confidence) with at least two calibration runs: each nominal run
    in turn left out of the Gamma fit and its windows judged by the threshold of the others
    (``heldout_windows`` judged in all), the share raising a false alarm
    (``heldout_false_alarm_rate``) and its 95 % Wilson interval (``heldout_ci_low/high``).
    A scorer of ``rules`` (scorer -> rule threshold, a reference's) is judged by its rule on
    all its nominal windows, with any number of calibration runs."""
    rules = rules or {}
    nominal = (
        windows.filter((pl.col("role") == "nominal") & pl.col("value").is_not_null())
        .select("scorer", "simulation", "value")
        .join(groups, on="simulation")
    )
    rows: list[dict[str, Any]] = []
    for (scorer, benchmark), part in nominal.group_by(["scorer", "benchmark"]):
        runs = {
            str(name): sub["value"].to_numpy()
            for (name,), sub in part.group_by(["simulation"], maintain_order=True)
        }
        if scorer in rules:
            alarms, judged = _rule_alarms(runs, rules[scorer], config.confidences)
        elif len(runs) < 2:
            continue
        else:
            alarms, judged = _heldout_alarms(runs, config.confidences)
        for confidence, k in zip(config.confidences, alarms.tolist(), strict=True):
            low, high = wilson_interval(k, judged)
            rate = k / judged if judged else None
            rows.append(
                {
                    "scorer": scorer,
                    "benchmark": benchmark,
                    "confidence": confidence,
                    **dict(zip(HELDOUT_COLUMNS, (rate, low, high), strict=True)),
                    "heldout_windows": judged,
                }
            )
    schema = {"scorer": pl.String, "benchmark": pl.String, "confidence": pl.Float64}
    schema |= {c: pl.Float64 for c in HELDOUT_COLUMNS} | {"heldout_windows": pl.Int64}
    return pl.DataFrame(rows, schema=schema)


def with_heldout_rates(thresholds: pl.DataFrame, heldout: pl.DataFrame) -> pl.DataFrame:
    """The thresholds table with its held-out columns (null where a benchmark is calibrated
    on a single nominal run: nothing to hold out)."""
    return thresholds.join(heldout, on=["scorer", "benchmark", "confidence"], how="left")


OPERATING_SCHEMA: dict[str, Any] = {
    "protocol": pl.String,
    "scorer": pl.String,
    "choice": pl.String,
    "held_out": pl.String,
    "confidence": pl.Float64,
    "precision": pl.Float64,
    "recall": pl.Float64,
    "f3": pl.Float64,
    "n_folds": pl.Int64,
}


def _best(micro: pl.DataFrame, keys: list[str]) -> pl.DataFrame:
    """Per ``keys``: the confidence with the highest F3 averaged over TTF (ties: the lower
    level; undefined F3 last), as :func:`workbench.evaluation.headlines.best_confidence`."""
    return (
        micro.filter(pl.col("ttf").is_null())
        .sort(["f3", "confidence"], descending=[True, False], nulls_last=True)
        .group_by(keys, maintain_order=True)
        .first()
    )


def _pooled_at_choice(rows: pl.DataFrame, protocol: Protocol) -> pl.DataFrame:
    """Micro metrics per scorer of per-simulation rows each at its own fold's level: counts
    pooled, each (benchmark, level) of nominal windows counted once."""
    anomalous = rows.group_by("scorer", "ttf").agg(
        pl.col("tp", "fn", "fp_anomalous", "tn_anomalous").sum()
    )
    nominal = (
        # a benchmark's simulations hold the same nominal counts at a level: any one will do
        rows.unique(subset=["scorer", "benchmark", "confidence"], keep="first")  # pragma: no mutate
        .group_by("scorer")
        .agg(pl.col("fp_nominal", "tn_nominal").sum())
    )
    # mean_over_ttf reads failures and n_simulations; the operating points keep neither
    unread = pl.col("tp") + pl.col("fn")  # pragma: no mutate
    counts = protocol.false_alarms(anomalous.join(nominal, on="scorer")).with_columns(
        failures=unread,  # pragma: no mutate
        n_simulations=pl.lit(0),  # pragma: no mutate
    )
    rows = counts.with_columns(*metric_exprs(convention=protocol.metric_value), *defined_exprs())
    # means are order-free and operating_points sorts its rows: no sort here
    return mean_over_ttf(rows, ["scorer"])


def operating_points(
    summary: pl.DataFrame, clusters: pl.DataFrame, protocol: Protocol
) -> pl.DataFrame:
    """Per scorer: the in-sample best confidence (highest micro F3 over all benchmarks, mean
    over TTF) and the out-of-sample one: for each condition family, the level best on the
    other families with the F3 it gets on the held-out one (``held_out``), and those choices
    pooled (``held_out`` null; ``confidence``: the most frequent choice, ties to the lower).
    No out-of-sample rows with fewer than two families."""
    in_sample = _best(
        summary.filter((pl.col("level") == "all") & (pl.col("averaging") == "micro")), ["scorer"]
    ).select("scorer", "confidence", "precision", "recall", "f3")
    parts = [in_sample.with_columns(choice=pl.lit("in_sample"), n_folds=pl.lit(1))]
    rows = (
        summary.filter((pl.col("level") == "simulation") & pl.col("ttf").is_not_null())
        .join(clusters.select("simulation", "cluster"), on="simulation", how="left")
        .with_columns(pl.coalesce("cluster", "simulation").alias("cluster"))
    )
    folds = sorted(rows["cluster"].unique().to_list())
    if len(folds) >= 2:
        training = pl.concat(
            [rows.filter(pl.col("cluster") != f).with_columns(fold=pl.lit(f)) for f in folds]
        )
        chosen = _best(micro_by(training, "fold", protocol), ["scorer", "fold"]).select(
            "scorer", "fold", "confidence"
        )
        held = rows.rename({"cluster": "fold"}).join(chosen, on=["scorer", "fold", "confidence"])
        per_fold = micro_by(held, "fold", protocol).filter(pl.col("ttf").is_null())
        mode = chosen.group_by("scorer").agg(pl.col("confidence").mode().min())
        pooled = _pooled_at_choice(held, protocol).join(mode, on="scorer")
        out = pl.lit("out_of_sample").alias("choice")
        parts += [
            per_fold.rename({"fold": "held_out"}).with_columns(out, n_folds=pl.lit(1)),
            pooled.with_columns(out, n_folds=pl.lit(len(folds))),
        ]
    table = pl.concat(parts, how="diagonal_relaxed").with_columns(
        pl.lit(summary["protocol"][0] if summary.height else None).alias("protocol")
    )
    missing = [pl.lit(None).alias(c) for c in OPERATING_SCHEMA if c not in table.columns]
    return (
        table.with_columns(missing)
        .select(list(OPERATING_SCHEMA))
        .cast(OPERATING_SCHEMA)
        .sort("scorer", "choice", "held_out", nulls_last=False)
    )
