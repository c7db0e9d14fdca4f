"""Cluster-bootstrap intervals of the threshold-free metrics (``auc_roc_ci_low/high``,
``auc_pr_ci_low/high``), with the draws of :mod:`workbench.evaluation.uncertainty`.

An AUC row pools scored items (positives and negatives). Items of anomalous simulations weigh
as often as their simulation is drawn; nominal items are held fixed (weight 1), as in the
summary's intervals. A weighted AUC of integer weights is the AUC of the data set with each
item repeated that often, so each replicate is exact and all replicates of a row come from one
sort: cumulative weights per distinct score, then the trapezoids of the ROC and the PR curve
(the PR curve from (recall 0, precision 1), as :func:`workbench.evaluation.metrics.auc_pr`).

Rows of one simulation (``simulation`` not null: the frame level) get no interval: there is no
resampling unit below a simulation. The items of each pooled level are built by an entry of
:data:`ITEM_BUILDERS`; a new pooled level adds one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from workbench.evaluation.uncertainty import (
    TAILS,
    BootstrapConfig,
    interval_columns,
    simulation_weights,
)

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig

AUC_INTERVALS = interval_columns(("auc_roc", "auc_pr"))
GROUP = ("level", "scorer", "benchmark", "ttf")


def window_items(
    failures: pl.DataFrame, windows: pl.DataFrame, groups: pl.DataFrame, config: EvaluationConfig
) -> pl.DataFrame:
    """The items of the ``window`` level (:func:`workbench.evaluation.threshold_free.window_aucs`):
    the detection-window aggregates of detectable failures (positives, of their simulation)
    and the nominal windows of the benchmark's calibration (negatives, held fixed)."""
    positives = failures.filter(
        (pl.col("confidence") == config.confidences[0])
        & (pl.col("outcome") != "undetectable")
        & pl.col("window_score").is_not_null()
    ).select(
        "scorer",
        "benchmark",
        "ttf",
        "simulation",
        pl.col("window_score").alias("score"),
        pl.lit(True).alias("positive"),
    )
    negatives = (
        windows.filter((pl.col("role") == "nominal") & pl.col("value").is_not_null())
        .select("scorer", "simulation", pl.col("value").alias("score"))
        .join(groups, on="simulation")
        .join(positives.select("scorer", "benchmark", "ttf").unique(), on=["scorer", "benchmark"])
        .select(
            "scorer",
            "benchmark",
            "ttf",
            pl.lit(None, dtype=pl.String).alias("simulation"),
            "score",
            pl.lit(False).alias("positive"),
        )
    )
    return pl.concat([positives, negatives]).with_columns(pl.lit("window").alias("level"))


# level -> its items: scorer, benchmark, ttf, simulation (null: held fixed), score, positive
ITEM_BUILDERS: dict[str, Callable[..., pl.DataFrame]] = {"window": window_items}


def weighted_aucs(
    scores: np.ndarray, positive: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """AUC-ROC and AUC-PR of each row of ``weights`` (``(n, items)``: how often each item
    counts); NaN where a replicate holds no positive or no negative."""
    order = np.argsort(-scores, kind="stable")
    scores, positive, weights = scores[order], positive[order], weights[:, order]
    last = np.flatnonzero(np.append(np.diff(scores) != 0, True))
    tp = np.cumsum(weights * positive, axis=1)[:, last]
    fp = np.cumsum(weights * ~positive, axis=1)[:, last]
    p, q = tp[:, -1:], fp[:, -1:]
    zeros = np.zeros((weights.shape[0], 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        tpr, fpr = np.hstack([zeros, tp / p]), np.hstack([zeros, fp / q])
        roc = np.sum(np.diff(fpr, axis=1) * (tpr[:, 1:] + tpr[:, :-1]) / 2, axis=1)
        # before the first weighted item the curve is still at its start: precision 1
        precision = np.where(tp + fp > 0, tp / np.where(tp + fp > 0, tp + fp, 1), 1.0)
        precision = np.hstack([np.ones_like(zeros), precision])
        recall = np.hstack([zeros, tp / p])
        pr = np.sum(np.diff(recall, axis=1) * (precision[:, 1:] + precision[:, :-1]) / 2, axis=1)
    undefined = (p[:, 0] == 0) | (q[:, 0] == 0)
    return np.where(undefined, np.nan, roc), np.where(undefined, np.nan, pr)


def _intervals(items: pl.DataFrame, simulations: list[str], weights: np.ndarray) -> list[dict]:
    index = {s: i for i, s in enumerate(simulations)}
    rows = []
    for keys, part in items.group_by(list(GROUP), maintain_order=True):
        owner = np.array([index.get(o, -1) for o in part["simulation"].to_list()], dtype=np.int64)
        # an item held fixed (or of a simulation outside the draws) weighs 1 in every replicate
        w = np.ones((weights.shape[0], owner.size))
        drawn = owner >= 0
        w[:, drawn] = weights[:, owner[drawn]]
        roc, pr = weighted_aucs(
            part["score"].to_numpy().astype(np.float64), part["positive"].to_numpy(), w
        )
        row = dict(zip(GROUP, keys, strict=True))
        for name, values in (("auc_roc", roc), ("auc_pr", pr)):
            defined = values[~np.isnan(values)]
            low, high = np.quantile(defined, TAILS) if defined.size else (None, None)
            row |= {f"{name}_ci_low": low, f"{name}_ci_high": high}
        rows.append(row)
    return rows


def with_auc_intervals(
    auc: pl.DataFrame,
    items: pl.DataFrame,
    simulations: list[str],
    clusters: pl.DataFrame,
    config: BootstrapConfig,
) -> pl.DataFrame:
    """The ``auc`` table with the intervals of its pooled rows (null elsewhere and without
    replicates). ``items``: :data:`ITEM_BUILDERS`' tables, concatenated; ``simulations``: the
    anomalous ones, in the order the summary's draws use (then both get the same draws)."""
    if config.n == 0 or items.height == 0 or not simulations:
        return auc.with_columns(pl.lit(None, dtype=pl.Float64).alias(c) for c in AUC_INTERVALS)
    weights = simulation_weights(simulations, clusters, config)
    schema = {"level": pl.String, "scorer": pl.String, "benchmark": pl.String, "ttf": pl.Float64}
    schema |= {c: pl.Float64 for c in AUC_INTERVALS}
    intervals = pl.DataFrame(_intervals(items, simulations, weights), schema=schema)
    joined = auc.join(intervals, on=list(GROUP), how="left", nulls_equal=True)
    return joined.with_columns(
        pl.when(pl.col("simulation").is_null()).then(pl.col(c)).alias(c) for c in AUC_INTERVALS
    ).select(*auc.columns, *AUC_INTERVALS)
