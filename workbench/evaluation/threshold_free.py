"""Threshold-free metrics of an evaluation: AUC-ROC and AUC-PR per window and per frame."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.evaluation.frames import SCORE_PREFIX, per_simulation
from workbench.evaluation.metrics import auc_pr, auc_roc

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig
    from workbench.evaluation.protocols import Protocol

AUC_SCHEMA = {
    "level": pl.String,
    "scorer": pl.String,
    "benchmark": pl.String,
    "simulation": pl.String,
    "ttf": pl.Float64,
    "n_positive": pl.Int64,
    "n_negative": pl.Int64,
    "auc_roc": pl.Float64,
    "auc_pr": pl.Float64,
}


def _auc_row(
    level: str,
    scorer: str,
    benchmark: str,
    simulation: str | None,
    ttf: float,
    pos: np.ndarray,
    neg: np.ndarray,
    n_positive: int,
    n_negative: int,
) -> dict[str, Any]:
    return {
        "level": level,
        "scorer": scorer,
        "benchmark": benchmark,
        "simulation": simulation,
        "ttf": ttf,
        "n_positive": n_positive,
        "n_negative": n_negative,
        "auc_roc": auc_roc(pos, neg),
        "auc_pr": auc_pr(pos, neg),
    }


def window_aucs(
    failures: pl.DataFrame, windows: pl.DataFrame, groups: pl.DataFrame, config: EvaluationConfig
) -> list[dict[str, Any]]:
    """Per (scorer, benchmark, ttf): positives are the detection-window aggregates of the
    detectable failures, negatives the nominal windows of the calibration."""
    positives = (
        failures.filter(
            (pl.col("confidence") == config.confidences[0]) & (pl.col("outcome") != "undetectable")
        )
        .group_by("scorer", "benchmark", "ttf", maintain_order=True)
        .agg(pl.col("window_score").drop_nulls().alias("pos"))
    )
    negatives = (
        windows.filter(pl.col("role") == "nominal")
        .select("scorer", "simulation", "value")
        .join(groups, on="simulation")
        .group_by("scorer", "benchmark")
        .agg(pl.col("value").drop_nulls().alias("neg"))
    )
    rows = []
    joined = positives.join(negatives, on=["scorer", "benchmark"], how="left")
    for r in joined.iter_rows(named=True):
        pos = np.asarray(r["pos"], dtype=np.float64)
        neg = np.asarray(r["neg"] or [], dtype=np.float64)
        rows.append(
            _auc_row(
                "window",
                r["scorer"],
                r["benchmark"],
                None,
                r["ttf"],
                pos,
                neg,
                int(pos.size),
                int(neg.size),
            )
        )
    return rows


def frame_positives(off: np.ndarray, span: int) -> np.ndarray:
    """``(n,)`` bool: frame ``j`` is positive when some frame ``i`` in ``[j - span, j]`` is on
    track while frame ``i + span`` is off track (the replication package's per-frame label)."""
    n = off.size
    starts = np.zeros(n, dtype=np.int64)
    if n > span:
        starts[: n - span] = (~off[: n - span] & off[span:]).astype(np.int64)
    # frame j is positive when a start lies in [j - span, j]
    cum = np.concatenate([[0], np.cumsum(starts)])
    j = np.arange(n)
    return (cum[j + 1] - cum[np.maximum(j - span, 0)]) > 0


def frame_aucs(
    df: pl.DataFrame,
    sims: pl.DataFrame,
    labels: list[str],
    protocol: Protocol,
    config: EvaluationConfig,
) -> list[dict[str, Any]]:
    """Per anomalous simulation, scorer and ttf: the raw per-frame scores of the frames
    :func:`frame_positives` labels positive against the others; the protocol says how many
    frames before an onset are positive (``Protocol.frame_label_span``: the package counts 15
    per second whatever the frame rate, the corrected protocol the simulation's own fps)."""
    fps_of = per_simulation(sims, "fps")
    anomalous = df.filter(pl.col("role") == "anomalous")
    off_all = anomalous["off_track"].to_numpy()
    score_all = {
        s: anomalous[SCORE_PREFIX + s].fill_null(np.nan).to_numpy().astype(np.float64)
        for s in labels
    }
    bounds = anomalous.group_by("simulation", maintain_order=True).agg(
        pl.col("benchmark").first(), pl.len().alias("n")
    )
    rows = []
    begin = 0
    for name, benchmark, n in bounds.iter_rows():
        off = off_all[begin : begin + n]
        for ttf in config.ttfs:
            label = frame_positives(off, protocol.frame_label_span(fps_of[name], ttf))
            for scorer in labels:
                s = score_all[scorer][begin : begin + n]
                rows.append(
                    _auc_row(
                        "frame",
                        scorer,
                        benchmark,
                        name,
                        ttf,
                        s[label],
                        s[~label],
                        int(label.sum()),
                        int((~label).sum()),
                    )
                )
        begin += n
    return rows


def threshold_free(
    df: pl.DataFrame,
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    groups: pl.DataFrame,
    sims: pl.DataFrame,
    labels: list[str],
    protocol: Protocol,
    config: EvaluationConfig,
) -> pl.DataFrame:
    """AUC-ROC and AUC-PR: the ``window`` level (:func:`window_aucs`) and the ``frame`` level
    (:func:`frame_aucs`, the replication package's variant)."""
    rows = window_aucs(failures, windows, groups, config)
    rows += frame_aucs(df, sims, labels, protocol, config)
    return pl.DataFrame(rows, schema=AUC_SCHEMA).with_columns(
        pl.lit(config.protocol).alias("protocol")
    )
