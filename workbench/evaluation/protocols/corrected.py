"""``corrected``: the protocol with the faithful one's defects fixed (PROTOCOL.md, the default).

Time instead of frame counts, the same one-second windows for nominal and anomalous runs, each
failure judged on its own window, and false alarms counted on the anomalous runs too. Result
tables written before it had this name call it ``workbench``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from workbench.evaluation.frames import NS_PER_S, long_scores
from workbench.evaluation.protocols.base import Protocol
from workbench.evaluation.windows import aggregate_windows

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig


def corrected_windows(
    df: pl.DataFrame, labels: list[str], config: EvaluationConfig
) -> pl.DataFrame:
    """Non-overlapping windows of ``config.window_s`` seconds of simulation time (window k holds
    the frames with ``k <= t / window_s < k + 1``), aggregated the same way for every role from
    the raw scores; the last, partial window is kept."""
    return aggregate_windows(
        long_scores(df, labels),
        ("scorer", "simulation"),
        window_s=config.window_s,
        aggregation=config.aggregation,
        carry=(
            pl.col("benchmark").first(),
            pl.col("role").first(),
            pl.col("frame").first().alias("first_frame"),
            pl.col("frame").last().alias("last_frame"),
            pl.col("off_track").any().alias("off_track"),
        ),
    )


def mark_eligible(windows: pl.DataFrame, df: pl.DataFrame, guard_s: float) -> pl.DataFrame:
    """A window of an anomalous run counts as a possible false alarm when it holds no off-track
    frame and does not overlap the ``guard_s`` seconds before an onset."""
    onsets = (
        df.filter(pl.col("onset") & (pl.col("role") == "anomalous"))
        .select("simulation", pl.col("t_ns").alias("next_onset_ns"))
        .sort("next_onset_ns")
    )
    guard = int(round(guard_s * NS_PER_S))
    with_next = windows.sort("start_ns").join_asof(
        onsets,
        left_on="start_ns",
        right_on="next_onset_ns",
        by="simulation",
        strategy="forward",
        check_sortedness=False,
    )
    near = pl.col("next_onset_ns").is_not_null() & (
        (pl.col("next_onset_ns") - guard) < pl.col("end_ns")
    )
    return with_next.with_columns(
        pl.when(pl.col("role") == "anomalous")
        .then(~pl.col("off_track") & ~near)
        .otherwise(pl.lit(False))
        .alias("eligible")
    ).drop("next_onset_ns")


class CorrectedProtocol(Protocol):
    """The corrected protocol (default)."""

    name = "corrected"
    aliases = ("workbench",)
    description = "corrected, default"

    def frame_rate(self, config: EvaluationConfig) -> pl.Expr:
        """Measured from the timestamps: ``(n - 1) / (t_last - t_first)``."""
        span = (pl.col("t_last_ns") - pl.col("t_first_ns")).cast(pl.Float64) / NS_PER_S
        return pl.when(span > 0).then((pl.col("n_frames") - 1) / span).otherwise(None)

    def windows(
        self,
        df: pl.DataFrame,
        sims: pl.DataFrame,
        labels: list[str],
        groups: pl.DataFrame,
        config: EvaluationConfig,
    ) -> pl.DataFrame:
        """One-second windows of every simulation, anomalous ones marked ``eligible`` for false
        alarms away from failures."""
        return mark_eligible(corrected_windows(df, labels, config), df, config.guard_s)

    def detection_windows(
        self,
        off_track: np.ndarray,
        t_ns: np.ndarray,
        onset_pos: np.ndarray,
        onset_t_ns: np.ndarray,
        fps: float,
        ttf: float,
        config: EvaluationConfig,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frames in ``[onset - s, onset - s + window_s)`` seconds; undetectable when that
        starts before the first frame, holds an off-track frame or holds no frame."""
        w0 = onset_t_ns - int(round(ttf * NS_PER_S))
        w1 = w0 + int(round(config.window_s * NS_PER_S))
        # side="left" is the default, spelled out: the window is [w0, w1)
        lo = np.searchsorted(t_ns, w0, side="left")  # pragma: no mutate
        hi = np.searchsorted(t_ns, w1, side="left")  # pragma: no mutate
        cum = np.concatenate([[0], np.cumsum(off_track)])
        before = w0 < t_ns[0]
        overlaps = (cum[hi] - cum[lo]) > 0
        empty = hi <= lo
        reason = np.where(
            before,
            "before_start",
            np.where(overlaps, "overlaps_failure", np.where(empty, "no_frames", None)),
        )
        return lo, hi, reason

    def compared_score(self, config: EvaluationConfig) -> pl.Expr:
        """The failure's own window only."""
        return pl.col("window_score")

    def false_alarms(self, counts: pl.DataFrame) -> pl.DataFrame:
        """False alarms on the nominal runs of the benchmark and on the run itself."""
        return counts.with_columns(
            (pl.col("fp_nominal") + pl.col("fp_anomalous")).alias("fp"),
            (pl.col("tn_nominal") + pl.col("tn_anomalous")).alias("tn"),
        )
