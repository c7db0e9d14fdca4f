"""Window AUCs against negatives taken from the anomalous runs themselves (PROTOCOL.md,
"Threshold-free metrics").

Nominal negatives (level ``window``) let any detector of the condition score about 1. Here the
positives are the same (the detection windows of the detectable failures, at each TTF) and the
negatives come from the anomalous runs of the benchmark:

- ``window_anomalous``: their eligible windows (no off-track frame, not within ``guard_s``
  before an onset), the windows the corrected protocol counts FP/TN on;
- ``window_matched``: the same windows, each positive compared only with those whose mean
  condition intensity lies within :data:`MATCH_TOLERANCE` of its own window's (logs with
  ``/sim/condition`` only). AUC-ROC is the share of matched (positive, negative) pairs the
  positive wins (ties 1/2); AUC-PR has no matched-pair form and is null. ``n_positive`` counts
  the positives with a match, ``n_negative`` the negatives matched to some positive.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.evaluation.detection import range_reduce
from workbench.evaluation.metrics import auc_pr, auc_roc

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig

MATCH_TOLERANCE = 0.05
ANOMALOUS_LEVEL = "window_anomalous"
MATCHED_LEVEL = "window_matched"


def positive_windows(
    df: pl.DataFrame, failures: pl.DataFrame, config: EvaluationConfig
) -> pl.DataFrame:
    """The scored detection windows of the detectable failures (first confidence level: the
    window score does not depend on it), with ``intensity``, the mean condition intensity of
    their frames (null without the column)."""
    rows = failures.filter(
        (pl.col("confidence") == config.confidences[0])
        & (pl.col("outcome") != "undetectable")
        & pl.col("window_score").is_not_null()
    )
    if "condition_intensity" not in df.columns:
        return rows.with_columns(pl.lit(None, dtype=pl.Float64).alias("intensity"))
    index = df.select("simulation", "frame").with_row_index("row")
    lo, hi = (
        rows.join(
            index,
            left_on=["simulation", column],
            right_on=["simulation", "frame"],
            how="left",
            maintain_order="left",
        )["row"].to_numpy()
        for column in ("window_first_frame", "window_last_frame")
    )
    level = df["condition_intensity"].cast(pl.Float64).fill_null(np.nan).to_numpy()
    mean, _ = range_reduce(level, lo.astype(np.int64), hi.astype(np.int64) + 1, "mean")
    return rows.with_columns(pl.Series("intensity", mean, dtype=pl.Float64).fill_nan(None))


def matched_auc(
    pos: np.ndarray, pos_level: np.ndarray, neg: np.ndarray, neg_level: np.ndarray
) -> tuple[float, int, int]:
    """(AUC-ROC over the matched pairs, positives matched, negatives matched): a pair matches
    when the two intensities differ by at most :data:`MATCH_TOLERANCE`; NaN without a pair."""
    # the tolerance keeps a difference that is 0.05 in exact arithmetic (0.55 - 0.5) a match
    match = np.abs(pos_level[:, None] - neg_level[None, :]) <= MATCH_TOLERANCE + 1e-12
    pairs = int(match.sum())
    if pairs == 0:
        return float("nan"), 0, 0
    won = (pos[:, None] > neg[None, :]) + 0.5 * (pos[:, None] == neg[None, :])
    auc = float((won * match).sum() / pairs)
    return auc, int(match.any(axis=1).sum()), int(match.any(axis=0).sum())


def _row(level: str, key: dict[str, Any], n_pos: int, n_neg: int, roc: float, pr: float | None):
    return {
        "level": level,
        **key,
        "simulation": None,
        "n_positive": n_pos,
        "n_negative": n_neg,
        "auc_roc": roc,
        "auc_pr": pr,
    }


def anomalous_negative_aucs(
    df: pl.DataFrame, failures: pl.DataFrame, windows: pl.DataFrame, config: EvaluationConfig
) -> list[dict[str, Any]]:
    """The ``window_anomalous`` rows, and the ``window_matched`` ones when the frame table has
    the condition intensity, per (scorer, benchmark, ttf) with a positive.

    Args:
        windows: :func:`workbench.evaluation.alarms.anomalous_windows` (both protocols judge
            the same anomalous windows; with ``exclude_warmup`` the warm-up's are left out).
    """
    negative = pl.col("eligible")
    if config.exclude_warmup:
        negative = negative & ~pl.col("in_warmup")
    negatives = (
        windows.filter(negative & pl.col("value").is_not_null())
        .group_by("scorer", "benchmark")
        .agg(pl.col("value").alias("neg"), pl.col("intensity").alias("neg_level"))
    )
    positives = (
        positive_windows(df, failures, config)
        .group_by("scorer", "benchmark", "ttf")
        .agg(pl.col("window_score").alias("pos"), pl.col("intensity").alias("pos_level"))
        .sort("scorer", "benchmark", "ttf")
    )
    matched = "condition_intensity" in df.columns
    rows = []
    for r in positives.join(negatives, on=["scorer", "benchmark"], how="left").iter_rows(
        named=True
    ):
        key = {"scorer": r["scorer"], "benchmark": r["benchmark"], "ttf": r["ttf"]}
        pos = np.asarray(r["pos"], dtype=np.float64)
        neg = np.asarray(r["neg"] or [], dtype=np.float64)
        rows.append(
            _row(ANOMALOUS_LEVEL, key, pos.size, neg.size, auc_roc(pos, neg), auc_pr(pos, neg))
        )
        if matched:
            levels = [np.asarray(r[c] or [], dtype=np.float64) for c in ("pos_level", "neg_level")]
            roc, n_pos, n_neg = matched_auc(pos, levels[0], neg, levels[1])
            rows.append(_row(MATCHED_LEVEL, key, n_pos, n_neg, roc, None))
    return rows
