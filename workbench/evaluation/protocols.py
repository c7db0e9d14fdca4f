"""The two evaluation protocols of ``shared/design/PROTOCOL.md`` over one long frame table.

Input: one polars frame of many simulations, one row per camera frame, with the columns
``simulation``, ``benchmark``, ``role`` (``nominal`` | ``anomalous``), ``frame``, ``t_ns``,
``off_track`` and one or more ``score:<label>`` columns (higher = more uncertain): what
``FrameTable.with_identity()`` gives, concatenated.

Output (:class:`EvaluationResult`): the tables ``frames``, ``windows``, ``thresholds``,
``failures``, ``summary``, ``auc``, ``simulations`` and ``comparisons`` (schemas in
``docs/evaluation.md``).

Work is vectorised over frames (polars group-bys and joins, ``numpy.ufunc.reduceat`` over frame
ranges); Python loops run over simulations, scorers, failures and times to failure only. The one
loop over failures is the faithful protocol's working copy of the off-track series, which is
sequential by definition (each accepted window is written into it before the next failure is
judged).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import polars as pl

from workbench.errors import CalibrationError, SchemaError
from workbench.evaluation.config import EvaluationConfig
from workbench.evaluation.metrics import auc_pr, auc_roc, metric_exprs
from workbench.evaluation.stats import compare_methods
from workbench.evaluation.thresholds import NS_PER_S, fit_gamma_threshold

# The frame-table column prefix of scores. Spelled again here (workbench.io.channels holds the
# same rule) because evaluation does not import io.
SCORE_PREFIX = "score:"
IDENTITY = ("simulation", "benchmark", "role")
REQUIRED = (*IDENTITY, "frame", "t_ns", "off_track")
OUTCOMES = ("detected", "missed", "undetectable")


def score_labels(columns: list[str] | tuple[str, ...]) -> list[str]:
    """Scorer labels of the ``score:<label>`` columns (not ``score:<label>:<field>``)."""
    return [
        c[len(SCORE_PREFIX) :]
        for c in columns
        if c.startswith(SCORE_PREFIX) and ":" not in c[len(SCORE_PREFIX) :]
    ]


@dataclass
class EvaluationResult:
    """Every table of one evaluation (see ``docs/evaluation.md`` for the columns)."""

    frames: pl.DataFrame
    windows: pl.DataFrame
    thresholds: pl.DataFrame
    failures: pl.DataFrame
    summary: pl.DataFrame
    auc: pl.DataFrame
    simulations: pl.DataFrame
    comparisons: pl.DataFrame
    config: EvaluationConfig
    notes: list[str] = field(default_factory=list)

    TABLES = (
        "frames",
        "windows",
        "thresholds",
        "failures",
        "summary",
        "auc",
        "simulations",
        "comparisons",
    )

    def tables(self) -> dict[str, pl.DataFrame]:
        """Name -> table, in the order they are written."""
        return {name: getattr(self, name) for name in self.TABLES}


# --------------------------------------------------------------------------------------------
# input


def prepare_frames(
    frames: pl.DataFrame, scorers: list[str] | None = None
) -> tuple[pl.DataFrame, list[str]]:
    """Validate the long frame table and sort it; add ``pos`` (row within its simulation) and
    ``onset`` (``off_track`` rises from false to true; frame 0 is never an onset).

    Raises:
        SchemaError: a required column is missing, or a simulation has several benchmarks/roles.
        CalibrationError: no score column, or a simulation without any score of a scorer.
    """
    missing = [c for c in REQUIRED if c not in frames.columns]
    if missing:
        raise SchemaError(
            f"frame table lacks the column(s) {', '.join(missing)} (has: {', '.join(frames.columns)})"
        )
    labels = score_labels(frames.columns)
    if scorers is not None:
        unknown = [s for s in scorers if s not in labels]
        if unknown:
            raise CalibrationError(
                f"no score column for scorer(s) {', '.join(unknown)} (score columns present: {', '.join(labels) or 'none'})"
            )
        labels = list(scorers)
    if not labels:
        raise CalibrationError(
            f"frame table has no 'score:<label>' column (columns: {', '.join(frames.columns)})"
        )
    bad_roles = (
        frames.filter(~pl.col("role").is_in(["nominal", "anomalous"]))["role"].unique().to_list()
    )
    if bad_roles:
        raise SchemaError(f"role must be 'nominal' or 'anomalous', found {bad_roles}")
    per_sim = frames.group_by("simulation").agg(
        pl.col("benchmark").n_unique().alias("b"), pl.col("role").n_unique().alias("r")
    )
    ambiguous = per_sim.filter((pl.col("b") > 1) | (pl.col("r") > 1))["simulation"].to_list()
    if ambiguous:
        raise SchemaError(
            f"simulation(s) {', '.join(map(str, ambiguous))} appear with several benchmarks or roles"
        )
    df = (
        frames.select(*REQUIRED, *[pl.col(SCORE_PREFIX + s).cast(pl.Float64) for s in labels])
        .with_columns(
            pl.col("off_track").cast(pl.Boolean).fill_null(False),
            pl.col("t_ns").cast(pl.Int64),
            pl.col("frame").cast(pl.Int64),
        )
        .sort("simulation", "frame")
        .with_columns(pl.int_range(pl.len()).over("simulation").alias("pos"))
        .with_columns(
            (
                pl.col("off_track")
                & ~pl.col("off_track").shift(1, fill_value=True).over("simulation")
            ).alias("onset")
        )
    )
    # A scorer that a simulation lacks entirely is a missing channel, not a column of nulls.
    empty = (
        df.group_by("simulation")
        .agg([pl.col(SCORE_PREFIX + s).is_not_null().sum().alias(s) for s in labels])
        .unpivot(index="simulation", variable_name="scorer", value_name="n")
        .filter(pl.col("n") == 0)
        .sort("scorer", "simulation")
    )
    if empty.height:
        pairs = "; ".join(
            f"{r['simulation']} lacks '{r['scorer']}'" for r in empty.head(10).iter_rows(named=True)
        )
        raise CalibrationError(
            f"{empty.height} simulation(s) have no scores of a scorer (no /uncertainty/<scorer> channel?): {pairs}"
        )
    return df, labels


def simulation_table(df: pl.DataFrame, config: EvaluationConfig) -> pl.DataFrame:
    """One row per simulation: n_frames, duration, the fps the protocol uses, number of onsets.

    Faithful protocol: the fixed ``config.fps``, or ``max(frame) // max(time)`` with ``time``
    in whole seconds. Corrected protocol: measured, ``(n - 1) / (t_last - t_first)``.
    """
    sims = df.group_by("simulation", maintain_order=True).agg(
        pl.col("benchmark").first(),
        pl.col("role").first(),
        pl.len().alias("n_frames"),
        pl.col("t_ns").first().alias("t_first_ns"),
        pl.col("t_ns").last().alias("t_last_ns"),
        pl.col("frame").max().alias("max_frame"),
        pl.col("onset").sum().cast(pl.Int64).alias("n_onsets"),
    )
    if config.protocol == "icst2024":
        if config.fps is not None:
            fps = pl.lit(float(int(config.fps)))
        else:
            seconds = pl.col("t_last_ns") // NS_PER_S
            fps = (
                pl.when(seconds > 0)
                .then((pl.col("max_frame") // seconds).cast(pl.Float64))
                .otherwise(None)
            )
    else:
        span = (pl.col("t_last_ns") - pl.col("t_first_ns")).cast(pl.Float64) / NS_PER_S
        fps = pl.when(span > 0).then((pl.col("n_frames") - 1) / span).otherwise(None)
    sims = sims.with_columns(
        ((pl.col("t_last_ns") - pl.col("t_first_ns")) / NS_PER_S).alias("duration_s"),
        fps.alias("fps"),
    ).drop("max_frame")
    bad = sims.filter(pl.col("fps").is_null() | (pl.col("fps") < 1))["simulation"].to_list()
    if bad:
        raise CalibrationError(
            f"cannot determine a frame rate of at least 1 fps for simulation(s) {', '.join(bad[:10])}"
            " (fewer than two frames, a constant timestamp, or under a second of data); pass a fixed fps"
        )
    return sims


def calibration_groups(
    sims: pl.DataFrame, calibration: Mapping[str, tuple[str, ...]] | None
) -> pl.DataFrame:
    """``(benchmark, simulation)`` pairs: which nominal simulations calibrate each benchmark (every
    benchmark of an anomalous simulation, and of a nominal one or of the mapping).

    Raises:
        CalibrationError: a benchmark without nominal simulation, or a named simulation that is
            absent or not nominal.
    """
    nominal = sims.filter(pl.col("role") == "nominal")
    benchmarks = set(sims.filter(pl.col("role") == "anomalous")["benchmark"].to_list())
    if calibration is None:
        # nominal-only benchmarks are calibrated too: thresholds for an online monitor
        benchmarks |= set(nominal["benchmark"].to_list())
    else:
        benchmarks |= set(calibration)
    benchmarks = sorted(benchmarks)
    pairs: list[tuple[str, str]] = []
    for benchmark in benchmarks:
        if calibration is not None and benchmark in calibration:
            names = list(calibration[benchmark])
            known = set(nominal["simulation"].to_list())
            absent = [n for n in names if n not in known]
            if absent:
                anomalous = set(sims.filter(pl.col("role") == "anomalous")["simulation"].to_list())
                kind = (
                    "an anomalous simulation" if absent[0] in anomalous else "not among the inputs"
                )
                raise CalibrationError(
                    f"benchmark '{benchmark}' is calibrated on {', '.join(absent)}, which is {kind}"
                    f" (nominal simulations present: {', '.join(sorted(known)) or 'none'})"
                )
        else:
            names = nominal.filter(pl.col("benchmark") == benchmark)["simulation"].to_list()
            if not names:
                raise CalibrationError(
                    f"benchmark '{benchmark}' has no nominal simulation to calibrate its thresholds"
                    f" (nominal simulations present: {', '.join(sorted(nominal['simulation'].to_list())) or 'none'};"
                    " add one with role 'nominal' or give a calibration mapping)"
                )
        pairs.extend((benchmark, n) for n in names)
    return pl.DataFrame(
        pairs, schema={"benchmark": pl.String, "simulation": pl.String}, orient="row"
    )


# --------------------------------------------------------------------------------------------
# windows


def _long_scores(df: pl.DataFrame, labels: list[str]) -> pl.DataFrame:
    return df.unpivot(
        index=["simulation", "benchmark", "role", "frame", "t_ns", "off_track", "pos"],
        on=[SCORE_PREFIX + s for s in labels],
        variable_name="scorer",
        value_name="score",
    ).with_columns(pl.col("scorer").str.slice(len(SCORE_PREFIX)))


def corrected_windows(
    df: pl.DataFrame, labels: list[str], config: EvaluationConfig
) -> pl.DataFrame:
    """Non-overlapping windows of ``config.window_s`` seconds of simulation time (window k holds
    the frames with ``k <= t / window_s < k + 1``), aggregated the same way for every role from
    the raw scores; the last, partial window is kept."""
    window_ns = config.window_s * NS_PER_S
    agg = pl.col("score").max() if config.aggregation == "max" else pl.col("score").mean()
    long = _long_scores(df, labels).with_columns(
        (pl.col("t_ns") / window_ns).floor().cast(pl.Int64).alias("window")
    )
    return (
        long.group_by("scorer", "simulation", "window", maintain_order=True)
        .agg(
            pl.col("benchmark").first(),
            pl.col("role").first(),
            pl.col("frame").first().alias("first_frame"),
            pl.col("frame").last().alias("last_frame"),
            pl.col("score").is_not_null().sum().cast(pl.Int64).alias("n_frames"),
            pl.col("off_track").any().alias("off_track"),
            agg.alias("value"),
        )
        .filter(pl.col("n_frames") > 0)
        .with_columns(
            (pl.col("window") * window_ns).cast(pl.Int64).alias("start_ns"),
            ((pl.col("window") + 1) * window_ns).cast(pl.Int64).alias("end_ns"),
        )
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
    parts = []
    fps_of = dict(zip(sims["simulation"].to_list(), sims["fps"].to_list(), strict=True))
    for name in names:
        fps = int(fps_of[name])
        sim = df.filter(pl.col("simulation") == name)
        n = sim.height
        nw = n // fps
        keep = n if n % fps == 0 else nw * fps + 1
        sim = sim.head(keep)
        cols = [SCORE_PREFIX + s for s in labels]
        smoothed = sim.select(
            "simulation",
            "benchmark",
            "role",
            "frame",
            "t_ns",
            "off_track",
            "pos",
            *[pl.col(c).rolling_mean(fps, min_samples=1).alias(c) for c in cols],
        )
        prior = [pl.col(c).shift(1) for c in cols]
        roll = [
            (
                p.rolling_max(fps, min_samples=1)
                if aggregation == "max"
                else p.rolling_mean(fps, min_samples=1)
            ).alias(c)
            for p, c in zip(prior, cols, strict=True)
        ]
        emitted = (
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
            .filter(
                ((pl.col("pos") > 0) & (pl.col("pos") % fps == 0)) | (pl.col("pos") == keep - 1)
            )
            .with_columns(pl.int_range(pl.len()).alias("window"))
        )
        parts.append(emitted)
    if not parts:
        return pl.DataFrame()
    wide = pl.concat(parts)
    return (
        wide.unpivot(
            index=[
                "simulation",
                "benchmark",
                "role",
                "window",
                "first_frame",
                "last_frame",
                "start_ns",
                "end_ns",
                "window_off_track",
            ],
            on=[SCORE_PREFIX + s for s in labels],
            variable_name="scorer",
            value_name="value",
        )
        .with_columns(
            pl.col("scorer").str.slice(len(SCORE_PREFIX)),
            pl.lit(None, dtype=pl.Int64).alias("n_frames"),
        )
        .rename({"window_off_track": "off_track"})
        .with_columns(pl.col("first_frame").fill_null(0), pl.col("start_ns").fill_null(0))
    )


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


# --------------------------------------------------------------------------------------------
# calibration


def fit_thresholds(
    windows: pl.DataFrame, groups: pl.DataFrame, labels: list[str], config: EvaluationConfig
) -> pl.DataFrame:
    """One row per (scorer, benchmark, confidence) from the nominal windows of each benchmark's
    calibration simulations (Gamma fit once per scorer and benchmark, quantile per level)."""
    rows = []
    nominal = windows.filter(pl.col("role") == "nominal").join(
        groups, on="simulation", suffix="_calibrated"
    )
    for benchmark in groups["benchmark"].unique().sort().to_list():
        names = groups.filter(pl.col("benchmark") == benchmark)["simulation"].to_list()
        for scorer in labels:
            values = nominal.filter(
                (pl.col("benchmark_calibrated") == benchmark) & (pl.col("scorer") == scorer)
            )["value"]
            where = f"scorer '{scorer}', benchmark '{benchmark}', nominal simulation(s) {', '.join(names)}"
            fit = fit_gamma_threshold(
                values.drop_nulls().to_numpy(), config.confidences[0], where=where
            )
            for confidence in config.confidences:
                at = fit.at(confidence)
                rows.append(
                    {
                        "protocol": config.protocol,
                        "scorer": scorer,
                        "benchmark": benchmark,
                        "confidence": confidence,
                        "threshold": at.threshold,
                        "shape": at.shape,
                        "scale": at.scale,
                        "n_windows": int(values.len()),
                        "n_fitted": at.n,
                        "aggregation": config.aggregation,
                        "nominal_simulations": names,
                    }
                )
    return pl.DataFrame(
        rows,
        schema={
            "protocol": pl.String,
            "scorer": pl.String,
            "benchmark": pl.String,
            "confidence": pl.Float64,
            "threshold": pl.Float64,
            "shape": pl.Float64,
            "scale": pl.Float64,
            "n_windows": pl.Int64,
            "n_fitted": pl.Int64,
            "aggregation": pl.String,
            "nominal_simulations": pl.List(pl.String),
        },
    )


# --------------------------------------------------------------------------------------------
# failures


def _range_reduce(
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


def _onsets(df: pl.DataFrame, sims: pl.DataFrame) -> pl.DataFrame:
    """Onsets of the anomalous simulations with their global row, position and time."""
    return (
        df.with_row_index("row")
        .filter(pl.col("onset") & (pl.col("role") == "anomalous"))
        .select(
            "simulation",
            "benchmark",
            pl.col("frame").alias("onset_frame"),
            pl.col("t_ns").alias("onset_t_ns"),
            "pos",
            "row",
        )
        .join(sims.select("simulation", "fps", "t_first_ns", "n_frames"), on="simulation")
        .with_columns(pl.int_range(pl.len()).over("simulation").alias("failure"))
    )


def failure_windows(df: pl.DataFrame, sims: pl.DataFrame, config: EvaluationConfig) -> pl.DataFrame:
    """Detection window and detectability of every (failure, time to failure), scorer-free.

    Columns: simulation, benchmark, failure (index within its simulation), onset_frame,
    onset_t_ns, ttf, lo/hi (global row range of the window, ``[lo, hi)``), window_first_frame,
    window_last_frame, detectable, reason (why undetectable: ``before_start``,
    ``overlaps_failure``, ``no_frames``).
    """
    onsets = _onsets(df, sims)
    off = df["off_track"].to_numpy().astype(np.int64)
    t = df["t_ns"].to_numpy()
    frame = df["frame"].to_numpy()
    sim_start = dict(
        zip(
            sims["simulation"].to_list(),
            np.concatenate([[0], np.cumsum(sims["n_frames"].to_numpy())[:-1]]).tolist(),
            strict=True,
        )
    )
    # sims is in the order of df (group_by maintain_order over a sorted frame)
    out = []
    for ttf in config.ttfs:
        for (name,), group in onsets.group_by(["simulation"], maintain_order=True):
            start, n = int(sim_start[name]), int(group["n_frames"][0])
            pos = group["pos"].to_numpy()
            k = pos.size
            lo = np.zeros(k, dtype=np.int64)
            hi = np.zeros(k, dtype=np.int64)
            reason = np.full(k, None, dtype=object)
            if config.protocol == "icst2024":
                fps = int(group["fps"][0])
                a, b = int(fps * ttf), int(fps * (ttf - 1))
                work = off[start : start + n].copy()
                for j, f in enumerate(
                    pos
                ):  # sequential by definition: accepted windows are written into `work`
                    if f - a < 0:
                        reason[j] = "before_start"
                    elif work[f - a : f - b + 1].sum() > 2:
                        reason[j] = "overlaps_failure"
                    else:
                        work[f - a : f - b + 1] = 1
                        lo[j], hi[j] = f - a, f - b
            else:
                ts = t[start : start + n]
                on_t = group["onset_t_ns"].to_numpy()
                w0 = on_t - int(round(ttf * NS_PER_S))
                w1 = w0 + int(round(config.window_s * NS_PER_S))
                lo = np.searchsorted(ts, w0, side="left")
                hi = np.searchsorted(ts, w1, side="left")
                cum = np.concatenate([[0], np.cumsum(off[start : start + n])])
                before = w0 < ts[0]
                overlaps = (cum[hi] - cum[lo]) > 0
                empty = hi <= lo
                reason = np.where(
                    before,
                    "before_start",
                    np.where(overlaps, "overlaps_failure", np.where(empty, "no_frames", None)),
                )
            detectable = np.array([r is None for r in reason])
            glo = np.where(detectable, lo + start, 0)
            ghi = np.where(detectable, hi + start, 0)
            out.append(
                group.select(
                    "simulation", "benchmark", "failure", "onset_frame", "onset_t_ns"
                ).with_columns(
                    pl.lit(ttf).alias("ttf"),
                    pl.Series("lo", glo, dtype=pl.Int64),
                    pl.Series("hi", ghi, dtype=pl.Int64),
                    pl.Series("detectable", detectable, dtype=pl.Boolean),
                    pl.Series("reason", list(reason), dtype=pl.String),
                )
            )
    if not out:
        return pl.DataFrame(
            schema={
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
                "window_first_frame": pl.Int64,
                "window_last_frame": pl.Int64,
                "window_start_ns": pl.Int64,
                "window_end_ns": pl.Int64,
            }
        )
    result = pl.concat(out).with_columns(pl.col("failure").cast(pl.Int64))
    lo_g, hi_g = result["lo"].to_numpy(), result["hi"].to_numpy()
    first_row = np.minimum(lo_g, len(frame) - 1)
    last_row = np.clip(hi_g - 1, 0, len(frame) - 1)
    return result.with_columns(
        pl.Series("window_first_frame", frame[first_row]),
        pl.Series("window_last_frame", frame[last_row]),
        pl.Series("window_start_ns", t[first_row]),
        pl.Series("window_end_ns", t[last_row]),
    ).with_columns(
        [
            pl.when(pl.col("detectable")).then(pl.col(c)).otherwise(None).alias(c)
            for c in ("window_first_frame", "window_last_frame", "window_start_ns", "window_end_ns")
        ]
    )


def score_failures(
    df: pl.DataFrame,
    fw: pl.DataFrame,
    labels: list[str],
    thresholds: pl.DataFrame,
    config: EvaluationConfig,
) -> pl.DataFrame:
    """Outcome of every (failure, scorer, confidence, ttf).

    ``window_score`` aggregates the failure's own window; ``score`` is what is compared with the
    threshold: the same in the corrected protocol, and in the faithful one the aggregate over the
    accumulated windows of this and every earlier detectable failure of the simulation.
    """
    det = fw.filter(pl.col("detectable"))
    lo, hi = det["lo"].to_numpy(), det["hi"].to_numpy()
    parts = []
    for scorer in labels:
        values = df[SCORE_PREFIX + scorer].fill_null(np.nan).to_numpy().astype(np.float64)
        agg, count = _range_reduce(values, lo, hi, config.aggregation)
        if config.aggregation == "mean":
            total = np.where(count > 0, agg * count, 0.0)
        else:
            total = np.zeros_like(agg)
        scored = det.with_columns(
            pl.lit(scorer).alias("scorer"),
            pl.Series("window_score", agg, dtype=pl.Float64).fill_nan(None),
            pl.Series("_sum", total, dtype=pl.Float64),
            pl.Series("_n", count, dtype=pl.Int64),
        ).sort("simulation", "ttf", "failure")
        if config.protocol == "icst2024":
            keys = ["simulation", "ttf"]
            if config.aggregation == "max":
                accumulated = pl.col("window_score").cum_max().over(keys)
            else:
                accumulated = pl.col("_sum").cum_sum().over(keys) / pl.col("_n").cum_sum().over(
                    keys
                )
            scored = scored.with_columns(accumulated.alias("score"))
        else:
            scored = scored.with_columns(pl.col("window_score").alias("score"))
        undet = fw.filter(~pl.col("detectable")).with_columns(
            pl.lit(scorer).alias("scorer"),
            pl.lit(None, dtype=pl.Float64).alias("window_score"),
            pl.lit(None, dtype=pl.Float64).alias("score"),
        )
        parts.append(pl.concat([scored.drop("_sum", "_n"), undet], how="diagonal_relaxed"))
    scored_all = pl.concat(parts, how="diagonal_relaxed")
    th = thresholds.select("scorer", "benchmark", "confidence", "threshold")
    out = (
        scored_all.join(th, on=["scorer", "benchmark"], how="inner")
        .with_columns(
            pl.when(~pl.col("detectable"))
            .then(pl.lit("undetectable"))
            .when(pl.col("score") >= pl.col("threshold"))
            .then(pl.lit("detected"))
            .otherwise(pl.lit("missed"))
            .alias("outcome"),
            pl.lit(config.protocol).alias("protocol"),
        )
        .select(
            "protocol",
            "scorer",
            "simulation",
            "benchmark",
            "confidence",
            "ttf",
            "failure",
            "onset_frame",
            "onset_t_ns",
            "window_first_frame",
            "window_last_frame",
            "window_start_ns",
            "window_end_ns",
            "window_score",
            "score",
            "threshold",
            "outcome",
            "reason",
        )
        .sort("scorer", "simulation", "confidence", "ttf", "failure")
    )
    return out


# --------------------------------------------------------------------------------------------
# false alarms and summary


def mark_eligible(windows: pl.DataFrame, df: pl.DataFrame, guard_s: float) -> pl.DataFrame:
    """Corrected protocol: a window of an anomalous run counts as a possible false alarm when it
    holds no off-track frame and does not overlap the ``guard_s`` seconds before an onset."""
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


def _false_alarms(
    windows: pl.DataFrame, thresholds: pl.DataFrame, groups: pl.DataFrame
) -> tuple[pl.DataFrame, pl.DataFrame]:
    th = thresholds.select("scorer", "benchmark", "confidence", "threshold")
    nominal = (
        windows.filter(pl.col("role") == "nominal")
        .select("scorer", "simulation", "value")
        .join(groups, on="simulation")
        .join(th, on=["scorer", "benchmark"])
        .group_by("scorer", "benchmark", "confidence")
        .agg(
            (pl.col("value") > pl.col("threshold")).sum().cast(pl.Int64).alias("fp_nominal"),
            (pl.col("value") <= pl.col("threshold")).sum().cast(pl.Int64).alias("tn_nominal"),
        )
    )
    anomalous = (
        windows.filter(pl.col("eligible"))
        .select("scorer", "simulation", "benchmark", "value")
        .join(th, on=["scorer", "benchmark"])
        .group_by("scorer", "simulation", "confidence")
        .agg(
            (pl.col("value") > pl.col("threshold")).sum().cast(pl.Int64).alias("fp_anomalous"),
            (pl.col("value") <= pl.col("threshold")).sum().cast(pl.Int64).alias("tn_anomalous"),
        )
    )
    return nominal, anomalous


COUNT_COLUMNS = (
    "failures",
    "tp",
    "fn",
    "undetectable",
    "fp_nominal",
    "tn_nominal",
    "fp_anomalous",
    "tn_anomalous",
    "fp",
    "tn",
)


def _with_false_alarms(frame: pl.DataFrame, protocol: str) -> pl.DataFrame:
    """``fp``/``tn``: the corrected protocol counts false alarms on nominal and anomalous runs,
    the faithful one on nominal runs only."""
    if protocol == "workbench":
        return frame.with_columns(
            (pl.col("fp_nominal") + pl.col("fp_anomalous")).alias("fp"),
            (pl.col("tn_nominal") + pl.col("tn_anomalous")).alias("tn"),
        )
    return frame.with_columns(pl.col("fp_nominal").alias("fp"), pl.col("tn_nominal").alias("tn"))


def summarise(
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    thresholds: pl.DataFrame,
    groups: pl.DataFrame,
    sims: pl.DataFrame,
    labels: list[str],
    config: EvaluationConfig,
) -> pl.DataFrame:
    """Per simulation, per benchmark (micro: pooled counts; macro: mean of per-simulation
    metrics) and over all benchmarks, for each ttf and averaged over them (``ttf`` null)."""
    anomalous = sims.filter(pl.col("role") == "anomalous").select("simulation", "benchmark")
    grid = (
        anomalous.join(pl.DataFrame({"scorer": labels}), how="cross")
        .join(pl.DataFrame({"confidence": list(config.confidences)}), how="cross")
        .join(pl.DataFrame({"ttf": list(config.ttfs)}), how="cross")
    )
    counts = failures.group_by("scorer", "simulation", "confidence", "ttf").agg(
        pl.len().cast(pl.Int64).alias("onsets"),
        (pl.col("outcome") == "detected").sum().cast(pl.Int64).alias("tp"),
        (pl.col("outcome") == "missed").sum().cast(pl.Int64).alias("fn"),
        (pl.col("outcome") == "undetectable").sum().cast(pl.Int64).alias("undetectable"),
    )
    nominal, anom = _false_alarms(windows, thresholds, groups)
    per_sim = (
        grid.join(counts, on=["scorer", "simulation", "confidence", "ttf"], how="left")
        .join(nominal, on=["scorer", "benchmark", "confidence"], how="left")
        .join(anom, on=["scorer", "simulation", "confidence"], how="left")
        .with_columns(
            pl.col(
                "onsets",
                "tp",
                "fn",
                "undetectable",
                "fp_nominal",
                "tn_nominal",
                "fp_anomalous",
                "tn_anomalous",
            ).fill_null(0)
        )
        .with_columns((pl.col("tp") + pl.col("fn")).alias("failures"))
    )
    per_sim = _with_false_alarms(per_sim, config.protocol).with_columns(
        *metric_exprs(), pl.lit("simulation").alias("level"), pl.lit("none").alias("averaging")
    )

    def pooled(frame: pl.DataFrame, keys: list[str]) -> pl.DataFrame:
        # the nominal counts of a benchmark are shared by its simulations: count them once
        nominal_once = (
            frame.group_by(list(dict.fromkeys([*keys, "benchmark"])))
            .agg(pl.col("fp_nominal").first(), pl.col("tn_nominal").first())
            .group_by(keys)
            .agg(pl.col("fp_nominal").sum(), pl.col("tn_nominal").sum())
        )
        sums = frame.group_by(keys).agg(
            pl.col("failures", "tp", "fn", "undetectable", "fp_anomalous", "tn_anomalous").sum(),
            pl.len().alias("n_simulations"),
        )
        out = _with_false_alarms(sums.join(nominal_once, on=keys), config.protocol)
        micro = out.with_columns(*metric_exprs(), pl.lit("micro").alias("averaging"))
        macro_metrics = frame.group_by(keys).agg(pl.col("precision", "recall", "f3", "fpr").mean())
        macro = out.join(macro_metrics, on=keys).with_columns(pl.lit("macro").alias("averaging"))
        return pl.concat([micro, macro], how="diagonal_relaxed")

    keys = ["scorer", "confidence", "ttf"]
    bench = pooled(per_sim, [*keys, "benchmark"]).with_columns(pl.lit("benchmark").alias("level"))
    everything = pooled(per_sim, keys).with_columns(
        pl.lit("all").alias("benchmark"), pl.lit("all").alias("level")
    )
    per_ttf = pl.concat(
        [
            per_sim.with_columns(pl.lit(1, dtype=pl.UInt32).alias("n_simulations")).drop("onsets"),
            bench,
            everything,
        ],
        how="diagonal_relaxed",
    )
    group_keys = ["level", "averaging", "scorer", "benchmark", "simulation", "confidence"]
    averaged = (
        per_ttf.group_by(group_keys, maintain_order=True)
        .agg(pl.col("precision", "recall", "f3", "fpr").mean(), pl.col("n_simulations").first())
        .with_columns(pl.lit(None, dtype=pl.Float64).alias("ttf"))
    )
    summary = pl.concat([per_ttf, averaged], how="diagonal_relaxed").with_columns(
        pl.lit(config.protocol).alias("protocol")
    )
    order = [
        "protocol",
        "level",
        "averaging",
        "scorer",
        "benchmark",
        "simulation",
        "confidence",
        "ttf",
        "n_simulations",
        *COUNT_COLUMNS,
        "precision",
        "recall",
        "f3",
        "fpr",
    ]
    return (
        summary.select(order)
        .with_columns(pl.col("n_simulations").cast(pl.Int64))
        .sort(
            "scorer",
            "level",
            "averaging",
            "benchmark",
            "simulation",
            "confidence",
            "ttf",
            nulls_last=True,
        )
    )


# --------------------------------------------------------------------------------------------
# threshold-free metrics


def threshold_free(
    df: pl.DataFrame,
    failures: pl.DataFrame,
    windows: pl.DataFrame,
    groups: pl.DataFrame,
    sims: pl.DataFrame,
    labels: list[str],
    config: EvaluationConfig,
) -> pl.DataFrame:
    """AUC-ROC and AUC-PR.

    ``window`` level, per (scorer, benchmark, ttf): positives are the detection-window
    aggregates of the detectable failures, negatives the nominal windows of the calibration.
    ``frame`` level, per anomalous simulation (the replication package's variant): a frame is
    positive when it lies in ``[i, i + fps*s]`` for some frame ``i`` that is not off-track while
    frame ``i + fps*s`` is; scores are the raw per-frame scores.
    """
    rows = []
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
    for r in positives.join(negatives, on=["scorer", "benchmark"], how="left").iter_rows(
        named=True
    ):
        pos = np.asarray(r["pos"], dtype=np.float64)
        neg = np.asarray(r["neg"] or [], dtype=np.float64)
        rows.append(
            {
                "level": "window",
                "scorer": r["scorer"],
                "benchmark": r["benchmark"],
                "simulation": None,
                "ttf": r["ttf"],
                "n_positive": int(pos.size),
                "n_negative": int(neg.size),
                "auc_roc": auc_roc(pos, neg),
                "auc_pr": auc_pr(pos, neg),
            }
        )
    fps_of = dict(zip(sims["simulation"].to_list(), sims["fps"].to_list(), strict=True))
    anomalous = df.filter(pl.col("role") == "anomalous")
    off_all = anomalous["off_track"].to_numpy()
    score_all = {
        s: anomalous[SCORE_PREFIX + s].fill_null(np.nan).to_numpy().astype(np.float64)
        for s in labels
    }
    bounds = anomalous.group_by("simulation", maintain_order=True).agg(
        pl.col("benchmark").first(), pl.len().alias("n")
    )
    begin = 0
    for name, benchmark, n in bounds.iter_rows():
        off = off_all[begin : begin + n]
        for ttf in config.ttfs:
            span = int(round(fps_of[name] * ttf))
            starts = np.zeros(n, dtype=np.int64)
            if n > span:
                starts[: n - span] = (~off[: n - span] & off[span:]).astype(np.int64)
            # frame j is positive when a start lies in [j - span, j]
            cum = np.concatenate([[0], np.cumsum(starts)])
            j = np.arange(n)
            label = (cum[j + 1] - cum[np.maximum(j - span, 0)]) > 0
            for scorer in labels:
                s = score_all[scorer][begin : begin + n]
                rows.append(
                    {
                        "level": "frame",
                        "scorer": scorer,
                        "benchmark": benchmark,
                        "simulation": name,
                        "ttf": ttf,
                        "n_positive": int(label.sum()),
                        "n_negative": int((~label).sum()),
                        "auc_roc": auc_roc(s[label], s[~label]),
                        "auc_pr": auc_pr(s[label], s[~label]),
                    }
                )
        begin += n
    schema = {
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
    return pl.DataFrame(rows, schema=schema).with_columns(pl.lit(config.protocol).alias("protocol"))


# --------------------------------------------------------------------------------------------
# the whole evaluation


def evaluate_frames(
    frames: pl.DataFrame,
    config: EvaluationConfig | None = None,
    *,
    scorers: list[str] | None = None,
    compare: bool = True,
) -> EvaluationResult:
    """Evaluate every scorer of a long frame table under one protocol.

    Args:
        frames: the concatenated frame tables (see the module docstring).
        config: protocol, confidence levels, times to failure, aggregation, calibration groups.
        scorers: restrict to these scorer labels (default: every ``score:<label>`` column).
        compare: compute the pairwise comparisons of the scorers.

    Raises:
        CalibrationError: no nominal simulation for a benchmark, degenerate nominal scores, a
            simulation without scores of a scorer.
        SchemaError: missing columns, inconsistent identities.
    """
    config = config or EvaluationConfig()
    df, labels = prepare_frames(frames, scorers)
    sims = simulation_table(df, config)
    groups = calibration_groups(sims, config.calibration)
    if config.protocol == "icst2024":
        names = groups["simulation"].unique().sort().to_list()
        windows = faithful_nominal_windows(
            df, sims, labels, names, config.aggregation
        ).with_columns(pl.lit(False).alias("eligible"))
    else:
        windows = mark_eligible(corrected_windows(df, labels, config), df, config.guard_s)
    windows = (
        windows.with_columns(pl.lit(config.protocol).alias("protocol"))
        .select(WINDOW_COLUMNS)
        .sort("scorer", "simulation", "window")
    )
    thresholds = fit_thresholds(windows, groups, labels, config)
    fw = failure_windows(df, sims, config)
    failures = score_failures(df, fw, labels, thresholds, config)
    summary = summarise(failures, windows, thresholds, groups, sims, labels, config)
    auc = threshold_free(df, failures, windows, groups, sims, labels, config)
    per_sim = summary.filter((pl.col("level") == "simulation") & pl.col("ttf").is_null()).select(
        "protocol", "scorer", "benchmark", "confidence", "simulation", "f3"
    )
    comparisons = (
        compare_methods(per_sim, key="scorer") if compare else compare_methods(per_sim.head(0))
    )
    out_frames = df.drop("pos")
    return EvaluationResult(
        frames=out_frames,
        windows=windows,
        thresholds=thresholds,
        failures=failures,
        summary=summary,
        auc=auc,
        simulations=sims.with_columns(pl.lit(config.protocol).alias("protocol")),
        comparisons=comparisons,
        config=config,
    )
