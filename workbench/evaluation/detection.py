"""Detection: the window before each failure (the protocol's), its score, and the outcome.

Work is vectorised over frames (``numpy.ufunc.reduceat`` over frame ranges); Python loops run
over simulations, scorers and times to failure only (and, in the faithful protocol, over the
failures of a simulation, which that protocol judges one after the other).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from workbench.evaluation.calibration import raises_alarm
from workbench.evaluation.frames import anomalous_onsets, score_values

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig
    from workbench.evaluation.protocols import Protocol

_WINDOW_BOUNDS = ("window_first_frame", "window_last_frame", "window_start_ns", "window_end_ns")
FAILURE_WINDOW_SCHEMA = {
    "simulation": pl.String,
    "benchmark": pl.String,
    "failure": pl.Int64,
    "onset_frame": pl.Int64,
    "onset_t_ns": pl.Int64,
    "ttf": pl.Float64,
    "lo": pl.Int64,
    "hi": pl.Int64,
    "detectable": pl.Boolean,
    "reason": pl.String,
    **{c: pl.Int64 for c in _WINDOW_BOUNDS},
}
FAILURE_COLUMNS = (
    "protocol",
    "scorer",
    "simulation",
    "benchmark",
    "confidence",
    "ttf",
    "failure",
    "onset_frame",
    "onset_t_ns",
    *_WINDOW_BOUNDS,
    "window_score",
    "score",
    "threshold",
    "outcome",
    "reason",
)


def range_reduce(
    values: np.ndarray, lo: np.ndarray, hi: np.ndarray, how: str
) -> tuple[np.ndarray, np.ndarray]:
    """(aggregate, count of non-NaN) of ``values[lo_k:hi_k]`` for every k, NaN ignored;
    requires ``lo_k < hi_k``."""
    if lo.size == 0:
        return np.empty(0), np.empty(0, dtype=np.int64)
    padded = np.append(values, np.nan)
    idx = np.empty(2 * lo.size, dtype=np.int64)
    idx[0::2], idx[1::2] = lo, hi
    valid = ~np.isnan(padded)
    count = np.add.reduceat(valid.astype(np.int64), idx)[0::2]
    if how == "max":
        agg = np.fmax.reduceat(padded, idx)[0::2]
    else:
        total = np.add.reduceat(np.where(valid, padded, 0.0), idx)[0::2]
        agg = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return agg, count


def _with_window_bounds(result: pl.DataFrame, df: pl.DataFrame) -> pl.DataFrame:
    """First/last frame and time of each detectable failure's window (null otherwise)."""
    frame, t = df["frame"].to_numpy(), df["t_ns"].to_numpy()
    # a detectable window is rows [lo, hi) with 0 <= lo < hi <= len(frame); an undetectable
    # failure (lo = hi = 0) reads row 0 here and is nulled below
    first_row = result["lo"].to_numpy()
    last_row = np.maximum(result["hi"].to_numpy() - 1, 0)
    return result.with_columns(
        pl.Series("window_first_frame", frame[first_row]),
        pl.Series("window_last_frame", frame[last_row]),
        pl.Series("window_start_ns", t[first_row]),
        pl.Series("window_end_ns", t[last_row]),
    ).with_columns(
        [
            pl.when(pl.col("detectable")).then(pl.col(c)).otherwise(None).alias(c)
            for c in _WINDOW_BOUNDS
        ]
    )


def failure_windows(
    df: pl.DataFrame, sims: pl.DataFrame, protocol: Protocol, config: EvaluationConfig
) -> pl.DataFrame:
    """Detection window and detectability of every (failure, time to failure), scorer-free.

    Columns: simulation, benchmark, failure (index within its simulation), onset_frame,
    onset_t_ns, ttf, lo/hi (global row range of the window, ``[lo, hi)``), window_first_frame,
    window_last_frame, window_start_ns, window_end_ns, detectable, reason (why undetectable:
    ``before_start``, ``overlaps_failure``, ``no_frames``).
    """
    onsets = anomalous_onsets(df, sims)
    # the protocols sum and copy it as int64 whatever its dtype (a bool or float reads the same)
    off = df["off_track"].to_numpy().astype(np.int64)  # pragma: no mutate
    t = df["t_ns"].to_numpy()
    # sims is in the order of df (group_by maintain_order over a sorted frame)
    sim_start = dict(
        zip(
            sims["simulation"].to_list(),
            np.concatenate([[0], np.cumsum(sims["n_frames"].to_numpy())[:-1]]).tolist(),
            strict=True,  # pragma: no mutate (two columns of one table: the same pairs)
        )
    )
    # any group order gives the same table: groups are keyed by name, failures sorted later
    by_simulation = [
        (
            group["_row"].to_numpy(),
            int(sim_start[name]),
            int(group["n_frames"][0]),
            group["pos"].to_numpy(),
            group["onset_t_ns"].to_numpy(),
            float(group["fps"][0]),
        )
        for (name,), group in onsets.with_row_index("_row").group_by(
            ["simulation"],
            # which simulation comes first is not read: _scored_by and score_failures sort the
            # rows by simulation, ttf and failure
            maintain_order=True,  # pragma: no mutate
        )
    ]
    rows, ttfs, los, his, detectables = [], [], [], [], []
    reasons: list[str | None] = []
    # one table at the end, not one per (simulation, ttf): the windows are numpy arrays
    for ttf in config.ttfs:
        for row, start, n, pos, onset_t_ns, fps in by_simulation:
            lo, hi, reason = protocol.detection_windows(
                off[start : start + n], t[start : start + n], pos, onset_t_ns, fps, ttf, config
            )
            detectable = np.array([r is None for r in reason], dtype=bool)
            # rows 0 for an undetectable failure (any row would do: _with_window_bounds nulls it)
            los.append((lo + start) * detectable)
            his.append((hi + start) * detectable)
            rows.append(row)
            ttfs.append(np.full(row.size, ttf, dtype=np.float64))
            detectables.append(detectable)
            reasons.extend(reason)
    if not rows:
        return pl.DataFrame(schema=FAILURE_WINDOW_SCHEMA)
    result = (
        onsets[np.concatenate(rows)]
        .select("simulation", "benchmark", "failure", "onset_frame", "onset_t_ns")
        .with_columns(
            pl.Series("ttf", np.concatenate(ttfs), dtype=pl.Float64),
            pl.Series("lo", np.concatenate(los), dtype=pl.Int64),
            pl.Series("hi", np.concatenate(his), dtype=pl.Int64),
            pl.Series("detectable", np.concatenate(detectables), dtype=pl.Boolean),
            pl.Series("reason", reasons, dtype=pl.String),
            # int_range numbers failures as Int64 already; the cast states the schema
            pl.col("failure").cast(pl.Int64),  # pragma: no mutate
        )
    )
    return _with_window_bounds(result, df)


def _scored_by(
    df: pl.DataFrame, fw: pl.DataFrame, scorer: str, protocol: Protocol, config: EvaluationConfig
) -> pl.DataFrame:
    """The failures of ``fw`` with the ``window_score`` and compared ``score`` of one scorer."""
    det = fw.filter(pl.col("detectable"))
    lo, hi = det["lo"].to_numpy(), det["hi"].to_numpy()
    values = score_values(df, scorer)
    agg, count = range_reduce(values, lo, hi, config.aggregation)
    if config.aggregation == "mean":
        total = np.where(count > 0, agg * count, 0.0)
    else:
        total = np.zeros_like(agg)
    # the dtypes numpy gives: float64 aggregates, int64 counts
    window_score = pl.Series("window_score", agg, dtype=pl.Float64)  # pragma: no mutate
    sums = pl.Series("_sum", total, dtype=pl.Float64)  # pragma: no mutate
    counts = pl.Series("_n", count, dtype=pl.Int64)  # pragma: no mutate
    # failure_windows gives the failures of each (simulation, ttf) in order, the only order
    # compared_score reads; the sort states its contract
    by_failure = ["simulation", "ttf", "failure"]  # pragma: no mutate
    scored = (
        det.with_columns(pl.lit(scorer).alias("scorer"), window_score.fill_nan(None), sums, counts)
        .sort(by_failure)
        # no score (null, as window_score) when the compared windows hold no scored frame
        .with_columns(protocol.compared_score(config).fill_nan(None).alias("score"))
    )
    no_score = pl.lit(None, dtype=pl.Float64)  # pragma: no mutate (concat casts a null column)
    undet = fw.filter(~pl.col("detectable")).with_columns(
        pl.lit(scorer).alias("scorer"), no_score.alias("window_score"), no_score.alias("score")
    )
    return pl.concat([scored.drop("_sum", "_n"), undet])


def score_failures(
    df: pl.DataFrame,
    fw: pl.DataFrame,
    labels: list[str],
    thresholds: pl.DataFrame,
    protocol: Protocol,
    config: EvaluationConfig,
) -> pl.DataFrame:
    """Outcome of every (failure, scorer, confidence, ttf).

    ``window_score`` aggregates the failure's own window; ``score`` is what the protocol
    compares with the threshold (``Protocol.compared_score``); a failure is detected when its
    score raises an alarm (:func:`~workbench.evaluation.calibration.raises_alarm`).
    """
    scored_all = pl.concat([_scored_by(df, fw, scorer, protocol, config) for scorer in labels])
    th = thresholds.select("scorer", "benchmark", "confidence", "threshold")
    return (
        scored_all.join(th, on=["scorer", "benchmark"], how="inner")  # pragma: no mutate (default)
        .with_columns(
            pl.when(~pl.col("detectable"))
            .then(pl.lit("undetectable"))
            .when(raises_alarm(pl.col("score"), pl.col("threshold")))
            .then(pl.lit("detected"))
            .otherwise(pl.lit("missed"))
            .alias("outcome"),
            pl.lit(config.protocol).alias("protocol"),
        )
        .select(FAILURE_COLUMNS)
        .sort("scorer", "simulation", "confidence", "ttf", "failure")
    )
