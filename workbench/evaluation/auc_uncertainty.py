"""Cluster-bootstrap intervals of the threshold-free metrics (``auc_roc_ci_low/high``,
``auc_pr_ci_low/high``), with the draws of :mod:`workbench.evaluation.uncertainty`.

An AUC row pools scored items (positives and negatives). Items of anomalous simulations weigh
as often as their simulation is drawn; nominal items are held fixed (weight 1), as in the
summary's intervals. A weighted AUC of integer weights is the AUC of the data set with each
item repeated that often, so each replicate is exact and all replicates of a row come from one
sort: cumulative weights per distinct score, then the trapezoids of the ROC and the PR curve
(the PR curve from (recall 0, precision 1), as :func:`workbench.evaluation.metrics.auc_pr`).

Rows of one simulation (``simulation`` not null: the frame level) get no interval: there is no
resampling unit below a simulation. The items of each pooled level are built by
:func:`auc_items`; a new pooled level adds its builder there. The ``window_matched`` level
weighs each matched (positive, negative) pair by the product of its items' weights and has no
AUC-PR interval (nor an AUC-PR).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from workbench.evaluation.hard_negatives import (
    ANOMALOUS_LEVEL,
    MATCH_TOLERANCE,
    MATCHED_LEVEL,
    positive_windows,
)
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
_KEYS = ("scorer", "benchmark", "ttf", "simulation")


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


def anomalous_items(
    df: pl.DataFrame, failures: pl.DataFrame, anomalous: pl.DataFrame, config: EvaluationConfig
) -> pl.DataFrame:
    """The items of the ``window_anomalous`` level
    (:func:`workbench.evaluation.hard_negatives.anomalous_negative_aucs`): the same positives
    as ``window``, negatives the eligible windows of the benchmark's anomalous runs (of their
    simulation: drawn with it), each item with its mean condition ``intensity`` (null without
    the channel), on which the ``window_matched`` level pairs them."""
    positives = positive_windows(df, failures, config).select(
        *_KEYS, pl.col("window_score").alias("score"), pl.lit(True).alias("positive"), "intensity"
    )
    negative = pl.col("eligible") & pl.col("value").is_not_null()
    if config.exclude_warmup:
        negative = negative & ~pl.col("in_warmup")
    negatives = (
        anomalous.filter(negative)
        .join(positives.select("scorer", "benchmark", "ttf").unique(), on=["scorer", "benchmark"])
        .select(
            *_KEYS,
            pl.col("value").alias("score"),
            pl.lit(False).alias("positive"),
            pl.col("intensity").cast(pl.Float64),
        )
    )
    return pl.concat([positives, negatives]).with_columns(pl.lit(ANOMALOUS_LEVEL).alias("level"))


def auc_items(
    df: pl.DataFrame,
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    anomalous: pl.DataFrame,
    groups: pl.DataFrame,
    config: EvaluationConfig,
) -> pl.DataFrame:
    """The items of every pooled level: ``window``, ``window_anomalous`` and, when the frame
    table has the condition intensity, ``window_matched`` (the anomalous level's items)."""
    hard = anomalous_items(df, failures, anomalous, config)
    parts = [window_items(failures, windows, groups, config), hard]
    if "condition_intensity" in df.columns:
        parts.append(hard.with_columns(pl.lit(MATCHED_LEVEL).alias("level")))
    return pl.concat(parts, how="diagonal_relaxed")


def matched_aucs(
    scores: np.ndarray, positive: np.ndarray, intensity: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """The matched-pair AUC-ROC (:func:`workbench.evaluation.hard_negatives.matched_auc`) of
    each row of ``weights``: a pair weighs the product of its two items' weights; NaN where
    a replicate keeps no matched pair."""
    pos, neg = scores[positive], scores[~positive]
    match = np.abs(intensity[positive][:, None] - intensity[~positive][None, :])
    close = match <= MATCH_TOLERANCE + 1e-12
    match = close.astype(np.float64)  # pragma: no mutate (float64 is astype(None)'s type too)
    won = ((pos[:, None] > neg[None, :]) + 0.5 * (pos[:, None] == neg[None, :])) * match
    wp, wn = weights[:, positive], weights[:, ~positive]
    pairs = np.sum((wp @ match) * wn, axis=1)
    # a replicate without a pair divides 0 by 0 (invalid); no other division by 0 can occur
    with np.errstate(invalid="ignore"):
        return np.where(pairs > 0, np.sum((wp @ won) * wn, axis=1) / pairs, np.nan)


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
        scores = part["score"].to_numpy().astype(np.float64)
        positive = part["positive"].to_numpy()
        if keys[0] == MATCHED_LEVEL:
            intensity = part["intensity"].cast(pl.Float64).fill_null(np.nan).to_numpy()
            roc, pr = matched_aucs(scores, positive, intensity, w), np.full(w.shape[0], np.nan)
        else:
            roc, pr = weighted_aucs(scores, positive, w)
        row = dict(zip(GROUP, keys, strict=True))
        for name, values in (("auc_roc", roc), ("auc_pr", pr)):
            defined = values[~np.isnan(values)]
            low, high = np.quantile(defined, TAILS) if defined.size else (None, None)
            row |= {f"{name}_ci_low": low, f"{name}_ci_high": high}
        rows.append(row)
    return rows


def with_auc_intervals(
    auc: pl.DataFrame,
    items: pl.DataFrame | None,
    simulations: list[str],
    clusters: pl.DataFrame,
    config: BootstrapConfig,
) -> pl.DataFrame:
    """The ``auc`` table with the intervals of its pooled rows (null elsewhere and without
    replicates). ``items``: :func:`auc_items` (None: no intervals); ``simulations``: the
    anomalous ones, in the order the summary's draws use (then both get the same draws)."""
    if config.n == 0 or items is None or items.height == 0 or not simulations:
        return auc.with_columns(pl.lit(None, dtype=pl.Float64).alias(c) for c in AUC_INTERVALS)
    weights = simulation_weights(simulations, clusters, config)
    schema = {"level": pl.String, "scorer": pl.String, "benchmark": pl.String, "ttf": pl.Float64}
    schema |= {c: pl.Float64 for c in AUC_INTERVALS}
    intervals = pl.DataFrame(_intervals(items, simulations, weights), schema=schema)
    joined = auc.join(intervals, on=list(GROUP), how="left", nulls_equal=True)
    return joined.with_columns(
        pl.when(pl.col("simulation").is_null()).then(pl.col(c)).alias(c) for c in AUC_INTERVALS
    ).select(*auc.columns, *AUC_INTERVALS)
