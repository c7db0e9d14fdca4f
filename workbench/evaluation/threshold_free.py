"""Threshold-free metrics of an evaluation: AUC-ROC and AUC-PR per window and per frame.

With anomalous runs of more than one benchmark, every window level also gets a pooled row per
(scorer, TTF) with ``benchmark == "all"`` (:func:`with_pooled_benchmark`), as the summary and
the comparisons pool: every benchmark's positives against every benchmark's negatives (a nominal
window once, even where it calibrates several benchmarks), its interval from the same cluster
bootstrap draws as the per-benchmark rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.evaluation.frames import per_simulation, score_values
from workbench.evaluation.metrics import auc_pr, auc_roc, ranked_aucs

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig
    from workbench.evaluation.inputs import EvaluationInputs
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
    aucs = (auc_roc(pos, neg), auc_pr(pos, neg))
    return _row(level, scorer, benchmark, simulation, ttf, n_positive, n_negative, aucs)


def _row(
    level: str,
    scorer: str,
    benchmark: str,
    simulation: str | None,
    ttf: float,
    n_positive: int,
    n_negative: int,
    aucs: tuple[float, float],
) -> dict[str, Any]:
    return {
        "level": level,
        "scorer": scorer,
        "benchmark": benchmark,
        "simulation": simulation,
        "ttf": ttf,
        "n_positive": n_positive,
        "n_negative": n_negative,
        "auc_roc": aucs[0],
        "auc_pr": aucs[1],
    }


POOLED_BENCHMARK = "all"


def with_pooled_benchmark(
    failures: pl.DataFrame, anomalous: pl.DataFrame, groups: pl.DataFrame
) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    """``failures``, the anomalous windows and the calibration groups, each with a copy of its
    rows under :data:`POOLED_BENCHMARK` when the anomalous runs belong to more than one
    benchmark (the groups' copy: each calibrating nominal simulation once); unchanged with one
    benchmark, or when a benchmark is itself named ``all`` (its rows would be mistaken for the
    pooled ones)."""
    benchmarks = set(anomalous["benchmark"].unique().to_list())
    if len(benchmarks) < 2 or POOLED_BENCHMARK in benchmarks:
        return failures, anomalous, groups
    pooled = pl.lit(POOLED_BENCHMARK).alias("benchmark")
    nominal = groups.select(pooled, "simulation").unique("simulation", maintain_order=True)
    return (
        pl.concat([failures, failures.with_columns(pooled)]),
        pl.concat([anomalous, anomalous.with_columns(pooled)]),
        pl.concat([groups, nominal]),
    )


def window_aucs(
    failures: pl.DataFrame, windows: pl.DataFrame, groups: pl.DataFrame, config: EvaluationConfig
) -> list[dict[str, Any]]:
    """Per (scorer, benchmark, ttf): positives are the detection-window aggregates of the
    detectable failures, negatives the nominal windows of the calibration."""
    positives = (
        failures.filter(
            (pl.col("confidence") == config.confidences[0]) & (pl.col("outcome") != "undetectable")
        )
        .group_by("scorer", "benchmark", "ttf")
        .agg(pl.col("window_score").drop_nulls().alias("pos"))
        .sort("scorer", "benchmark", "ttf")
    )
    negatives = (
        windows.filter(pl.col("role") == "nominal")
        .select("scorer", "simulation", "value")
        .join(groups, on="simulation")
        .group_by("scorer", "benchmark")
        .agg(pl.col("value").drop_nulls().alias("neg"))
    )
    rows = []
    # every benchmark with a failure has calibrated nominal windows (else no threshold): the
    # join never misses; lists of floats (empty ones too) read as float64 without a dtype
    joined = positives.join(negatives, on=["scorer", "benchmark"], how="left")  # pragma: no mutate
    for r in joined.iter_rows(named=True):
        pos = np.asarray(r["pos"], dtype=np.float64)  # pragma: no mutate
        neg = np.asarray(r["neg"] or [], dtype=np.float64)  # pragma: no mutate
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
    # counted as int64 or as numpy's default float64 alike; with n == span the slice is empty
    starts = np.zeros(n, dtype=np.int64)  # pragma: no mutate
    if n > span:  # pragma: no mutate
        starts[: n - span] = (~off[: n - span] & off[span:]).astype(np.int64)  # pragma: no mutate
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
    score_all = {s: score_values(anomalous, s) for s in labels}
    # sims is in the order of df (one row per simulation, in a frame table sorted by
    # simulation): each anomalous run's rows follow the previous run's
    runs = sims.filter(pl.col("role") == "anomalous").select("simulation", "benchmark", "n_frames")
    rows = []
    begin = 0
    for name, benchmark, n in runs.iter_rows():
        off = off_all[begin : begin + n]
        spans = [protocol.frame_label_span(fps_of[name], ttf) for ttf in config.ttfs]
        positives = np.array([frame_positives(off, s) for s in spans], dtype=bool).reshape(
            len(spans), n
        )
        # one sort of each scorer's scores serves every TTF's labelling
        aucs = {s: ranked_aucs(score_all[s][begin : begin + n], positives) for s in labels}
        for t, (ttf, label) in enumerate(zip(config.ttfs, positives, strict=True)):
            n_positive = int(label.sum())
            for scorer in labels:
                rows.append(
                    _row(
                        "frame",
                        scorer,
                        benchmark,
                        name,
                        ttf,
                        n_positive,
                        n - n_positive,
                        aucs[scorer][t],
                    )
                )
        begin += n
    return rows


def threshold_free(
    inputs: EvaluationInputs, *, failures: pl.DataFrame, windows: pl.DataFrame
) -> pl.DataFrame:
    """AUC-ROC and AUC-PR: the ``window`` level (:func:`window_aucs`) and the ``frame`` level
    (:func:`frame_aucs`, the replication package's variant)."""
    config = inputs.config
    rows = window_aucs(failures, windows, inputs.groups, config)
    rows += frame_aucs(inputs.frames, inputs.sims, inputs.labels, inputs.protocol, config)
    return pl.DataFrame(rows, schema=AUC_SCHEMA).with_columns(
        pl.lit(config.protocol).alias("protocol")
    )
