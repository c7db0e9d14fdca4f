"""``icst2024``: the replication package of the ICST 2024 paper, quirk for quirk.

Frame counts instead of time, smoothed nominal aggregates, detection windows written into a
working copy of the off-track series failure after failure, a failure judged on the accumulated
windows of every earlier one, false alarms on nominal runs only (PROTOCOL.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from workbench.errors import ConfigError
from workbench.evaluation.frames import NS_PER_S, SCORE_PREFIX, per_simulation
from workbench.evaluation.metrics import package_ratio
from workbench.evaluation.protocols.base import Protocol

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig

# The package's per-frame AUC (auc_results.ipynb) hard-codes 15 frames per second, whatever the
# frame rate of the simulation.
PACKAGE_FRAME_AUC_FPS = 15

_CARRIED = ("simulation", "benchmark", "role", "frame", "t_ns", "off_track", "pos")
_WINDOW_INDEX = (
    "simulation",
    "benchmark",
    "role",
    "window",
    "first_frame",
    "last_frame",
    "start_ns",
    "end_ns",
    "window_off_track",
)


def _nominal_windows_of(
    sim: pl.DataFrame, fps: int, labels: list[str], aggregation: str
) -> pl.DataFrame:
    """The package's aggregates of one nominal simulation, one column per scorer."""
    n = sim.height
    nw = n // fps
    keep = n if n % fps == 0 else nw * fps + 1
    sim = sim.head(keep)
    cols = [SCORE_PREFIX + s for s in labels]
    smoothed = sim.select(
        *_CARRIED, *[pl.col(c).rolling_mean(fps, min_samples=1).alias(c) for c in cols]
    )
    prior = [pl.col(c).shift(1) for c in cols]
    roll = [
        (
            p.rolling_max(fps, min_samples=1)
            if aggregation == "max"
            else p.rolling_mean(fps, min_samples=1)
        ).alias(c)
        for p, c in zip(prior, cols, strict=True)  # pragma: no mutate (prior is built from cols)
    ]
    return (
        smoothed.with_columns(
            *roll,
            pl.col("frame").shift(fps).alias("first_frame"),
            pl.col("t_ns").shift(fps).alias("start_ns"),
            pl.col("frame").shift(1).alias("last_frame"),
            pl.col("t_ns").shift(1).alias("end_ns"),
            pl.col("off_track")
            .cast(pl.Int64)
            .shift(1)
            .rolling_max(fps, min_samples=1)
            .cast(pl.Boolean)
            .alias("window_off_track"),
        )
        .filter(((pl.col("pos") > 0) & (pl.col("pos") % fps == 0)) | (pl.col("pos") == keep - 1))
        .with_columns(pl.int_range(pl.len()).alias("window"))
    )


def faithful_nominal_windows(
    df: pl.DataFrame, sims: pl.DataFrame, labels: list[str], names: list[str], aggregation: str
) -> pl.DataFrame:
    """The replication package's nominal aggregates of each simulation in ``names``.

    With ``n`` frames and ``nw = n // fps``: drop the last ``n - nw*fps - 1`` rows when ``n`` is
    not a multiple of ``fps``; smooth with a rolling mean over ``fps`` frames (``min_periods=1``);
    at every index ``i > 0`` with ``i % fps == 0``, and at the last index, emit the max (or mean)
    of ``sma[i-fps:i]``. That gives ``nw`` aggregates per simulation.
    """
    fps_of = per_simulation(sims, "fps")
    parts = [
        _nominal_windows_of(
            df.filter(pl.col("simulation") == name), int(fps_of[name]), labels, aggregation
        )
        for name in names
    ]
    if not parts:
        return pl.DataFrame()
    return (
        pl.concat(parts)
        .unpivot(
            index=list(_WINDOW_INDEX),
            on=[SCORE_PREFIX + s for s in labels],
            variable_name="scorer",
            value_name="value",  # pragma: no mutate (unpivot's default name)
        )
        .with_columns(
            pl.col("scorer").str.slice(len(SCORE_PREFIX)),
            pl.lit(None, dtype=pl.Int64).alias("n_frames"),
        )
        .rename({"window_off_track": "off_track"})
        .with_columns(pl.col("first_frame").fill_null(0), pl.col("start_ns").fill_null(0))
    )


def faithful_detection_windows(
    off_track: np.ndarray, onset_pos: np.ndarray, fps: float, ttf: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The package's detection windows: frames ``[f - fps*s, f - fps*(s-1))`` before onset
    ``f``; undetectable before the start, or when the working copy of the off-track series
    holds more than two off-track frames in the window (both ends inclusive); an accepted
    window is written into the working copy. Which failures are undetectable therefore depends
    on the off-track series and the onsets only, never on a score.

    Returns:
        ``(lo, hi, reason)`` as :meth:`Protocol.detection_windows`.
    """
    k = onset_pos.size
    # as floats the rows are whole numbers, which the caller casts to Int64; a None fill is an
    # object array anyway; a bool or float off-track series sums and is written the same
    lo = np.zeros(k, dtype=np.int64)  # pragma: no mutate
    hi = np.zeros(k, dtype=np.int64)  # pragma: no mutate
    reason = np.full(k, None, dtype=object)  # pragma: no mutate
    a, b = int(int(fps) * ttf), int(int(fps) * (ttf - 1))
    work = np.asarray(off_track, dtype=np.int64).copy()  # pragma: no mutate
    # sequential by definition: accepted windows are written into `work`
    for j, f in enumerate(onset_pos):
        if f - a < 0:
            reason[j] = "before_start"
        elif work[f - a : f - b + 1].sum() > 2:
            reason[j] = "overlaps_failure"
        else:
            work[f - a : f - b + 1] = 1
            lo[j], hi[j] = f - a, f - b
    return lo, hi, reason


class Icst2024Protocol(Protocol):
    """The protocol of the paper's replication package (faithful)."""

    name = "icst2024"
    description = "faithful to the paper's package"
    reproduces_published = True

    def check_config(self, config: EvaluationConfig) -> None:
        if config.fps is not None and float(config.fps) != int(config.fps):
            raise ConfigError(
                f"the {self.name} protocol counts frames: fps must be whole, got {config.fps}"
            )
        for s in config.ttfs:
            if s != int(s):
                raise ConfigError(
                    f"the {self.name} protocol needs whole-second times to failure, got {s}"
                )

    def frame_rate(self, config: EvaluationConfig) -> pl.Expr:
        """The fixed ``config.fps``, or ``max(frame) // max(time)`` with ``time`` in whole
        seconds."""
        if config.fps is not None:
            return pl.lit(float(int(config.fps)))
        seconds = pl.col("t_last_ns") // NS_PER_S
        return (
            pl.when(seconds > 0)
            .then((pl.col("max_frame") // seconds).cast(pl.Float64))
            .otherwise(None)
        )

    def windows(
        self,
        df: pl.DataFrame,
        sims: pl.DataFrame,
        labels: list[str],
        groups: pl.DataFrame,
        config: EvaluationConfig,
    ) -> pl.DataFrame:
        """The smoothed aggregates of the calibration's nominal simulations only; no window
        of an anomalous run counts as a false alarm."""
        names = groups["simulation"].unique().sort().to_list()
        return faithful_nominal_windows(df, sims, labels, names, config.aggregation).with_columns(
            pl.lit(False).alias("eligible")
        )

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
        """:func:`faithful_detection_windows`."""
        return faithful_detection_windows(off_track, onset_pos, fps, ttf)

    def compared_score(self, config: EvaluationConfig) -> pl.Expr:
        """The aggregate over this and every earlier detectable window of the simulation."""
        keys = ["simulation", "ttf"]
        if config.aggregation == "max":
            return pl.col("window_score").cum_max().over(keys)
        return pl.col("_sum").cum_sum().over(keys) / pl.col("_n").cum_sum().over(keys)

    def false_alarms(self, counts: pl.DataFrame) -> pl.DataFrame:
        """False alarms on the nominal runs of the benchmark only."""
        return counts.with_columns(
            pl.col("fp_nominal").alias("fp"), pl.col("tn_nominal").alias("tn")
        )

    def metric_value(self, num: pl.Expr, den: pl.Expr, tp: pl.Expr, defined: pl.Expr) -> pl.Expr:
        """Every ratio 0 when TP is 0, the package's convention (its published tables)."""
        return package_ratio(num, den, tp, defined)  # pragma: no mutate (reads no `defined`)

    def frame_label_span(self, fps: float, ttf: float) -> int:
        """``15 * ttf`` frames, the package's hard-coded rate, whatever ``fps`` is."""
        return int(PACKAGE_FRAME_AUC_FPS * ttf)
