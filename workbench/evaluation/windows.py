"""Windows of simulation time and their score aggregates: the one windowing rule that the
corrected protocol, the viewer's on-the-fly calibration and the online monitor share.

Window ``k`` of length ``window_s`` holds the frames with ``k <= (t - start) / window_s < k + 1``;
its aggregate is the max (or mean) of the raw scores of its scored frames; a window without a
scored frame does not exist; the last, partial window is kept. (The faithful protocol's smoothed
nominal aggregates are its own: ``workbench.evaluation.protocols.icst2024``.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import polars as pl

from workbench.errors import CalibrationError
from workbench.evaluation.frames import NS_PER_S

AGGREGATIONS = ("max", "mean")

# The columns of the ``windows`` table, in order (docs/evaluation.md).
WINDOW_COLUMNS = [
    "protocol",
    "scorer",
    "simulation",
    "benchmark",
    "role",
    "window",
    "start_ns",
    "end_ns",
    "first_frame",
    "last_frame",
    "n_frames",
    "off_track",
    "value",
    "eligible",
]


def aggregate(column: str, aggregation: str) -> pl.Expr:
    """The window aggregate of ``column``: its max or its mean (nulls skipped)."""
    return pl.col(column).max() if aggregation == "max" else pl.col(column).mean()


def aggregate_windows(
    scores: pl.DataFrame,
    keys: Sequence[str],
    *,
    window_s: float,
    aggregation: str,
    carry: Sequence[pl.Expr] = (),
) -> pl.DataFrame:
    """Aggregate raw per-frame scores per non-overlapping window of simulation time.

    Args:
        scores: one row per scored frame with ``t_ns`` (ns since window 0 starts), ``score``
            (null = frame not scored; higher = more uncertain) and the ``keys`` columns.
        keys: columns that separate the series (e.g. ``scorer``, ``simulation``); may be empty.
        window_s: window length in seconds of simulation time.
        aggregation: ``"max"`` or ``"mean"``.
        carry: more aggregations per window (e.g. the first frame), kept as columns.

    Returns:
        One row per (keys, window) holding at least one scored frame, in order of appearance:
        the keys, ``window``, the ``carry`` columns, ``n_frames`` (scored frames), ``value``,
        ``start_ns`` and ``end_ns``.
    """
    window_ns = window_s * NS_PER_S
    return (
        scores.with_columns((pl.col("t_ns") / window_ns).floor().cast(pl.Int64).alias("window"))
        .group_by(*keys, "window", maintain_order=True)
        .agg(
            *carry,
            pl.col("score").is_not_null().sum().cast(pl.Int64).alias("n_frames"),
            aggregate("score", aggregation).alias("value"),
        )
        .filter(pl.col("n_frames") > 0)
        .with_columns(
            (pl.col("window") * window_ns).cast(pl.Int64).alias("start_ns"),
            ((pl.col("window") + 1) * window_ns).cast(pl.Int64).alias("end_ns"),
        )
    )


@dataclass(frozen=True)
class WindowAggregates:
    """Scores aggregated over non-overlapping windows of simulation time.

    Attributes:
        index: ``(k,)`` window number ``floor((t_ns - start_ns) / window)``, increasing; windows
            without any (non-null) score are absent.
        start_ns: ``(k,)`` start of each window, ns.
        value: ``(k,)`` the aggregate (max or mean of the raw scores; higher = more uncertain).
        n_frames: ``(k,)`` number of scored frames in each window.
    """

    index: np.ndarray
    start_ns: np.ndarray
    value: np.ndarray
    n_frames: np.ndarray


def window_aggregates(
    t_ns: np.ndarray,
    scores: np.ndarray,
    *,
    window_s: float = 1.0,
    aggregation: str = "max",
    start_ns: int = 0,
) -> WindowAggregates:
    """:func:`aggregate_windows` of one run, from arrays.

    This is the window of the corrected protocol: the same for nominal and anomalous runs,
    nothing smoothed, the last partial window kept.

    Args:
        t_ns: ``(n,)`` frame timestamps, ns since the start of the run, non-decreasing.
        scores: ``(n,)`` raw scores (higher = more uncertain); NaN = frame not scored.
        window_s: window length in seconds of simulation time.
        aggregation: ``"max"`` (default) or ``"mean"``.
        start_ns: time at which window 0 starts.

    Returns:
        The aggregates of every window that holds at least one scored frame.
    """
    if aggregation not in AGGREGATIONS:
        raise CalibrationError(
            f"aggregation must be one of {', '.join(AGGREGATIONS)}, got '{aggregation}'"
        )
    if window_s <= 0:
        raise CalibrationError(f"window length must be > 0 s, got {window_s}")
    # timestamps are whole ns: as floats they fall in the same windows
    t = np.asarray(t_ns, dtype=np.int64)  # pragma: no mutate
    s = np.asarray(scores, dtype=np.float64)
    if t.shape != s.shape:
        raise CalibrationError(f"t_ns and scores differ in length: {t.shape} vs {s.shape}")
    frames = pl.DataFrame({"t_ns": t - start_ns, "score": s}).filter(pl.col("score").is_not_nan())
    out = aggregate_windows(frames, (), window_s=window_s, aggregation=aggregation).sort("window")
    return WindowAggregates(
        index=out["window"].to_numpy(),
        start_ns=start_ns + out["start_ns"].to_numpy(),
        value=out["value"].to_numpy(),
        n_frames=out["n_frames"].to_numpy(),
    )
