"""The long frame table an evaluation starts from: validation, sorting, onsets, simulations.

Input: one polars frame of many simulations, one row per camera frame, with the columns
``simulation``, ``benchmark``, ``role`` (``nominal`` | ``anomalous``), ``frame``, ``t_ns``,
``off_track`` and one or more ``score:<label>`` columns (higher = more uncertain): what
``FrameTable.with_identity()`` gives, concatenated.
"""

from __future__ import annotations

import numpy as np
import polars as pl

from workbench.errors import CalibrationError, SchemaError
from workbench.evaluation.events import onset_mask

# The frame-table column prefix of scores. Spelled again here (workbench.io.channels holds the
# same rule) because evaluation does not import io.
SCORE_PREFIX = "score:"
IDENTITY = ("simulation", "benchmark", "role")
REQUIRED = (*IDENTITY, "frame", "t_ns", "off_track")
# kept when present (simulator logs): the weather and its intensity, for per-condition and
# per-intensity views of the results, and the cross-track error; no rule of the evaluation
# reads them, the reference methods (workbench.evaluation.references) score with them
OPTIONAL = ("condition", "condition_intensity", "cte")
ROLES = ("nominal", "anomalous")
NS_PER_S = 1_000_000_000


def score_labels(columns: list[str] | tuple[str, ...]) -> list[str]:
    """Scorer labels of the ``score:<label>`` columns (not ``score:<label>:<field>``)."""
    return [
        c[len(SCORE_PREFIX) :]
        for c in columns
        if c.startswith(SCORE_PREFIX) and ":" not in c[len(SCORE_PREFIX) :]
    ]


def _scorers_to_evaluate(frames: pl.DataFrame, scorers: list[str] | None) -> list[str]:
    labels = score_labels(frames.columns)
    if scorers is not None:
        unknown = [s for s in scorers if s not in labels]
        if unknown:
            raise CalibrationError(
                f"no score column for scorer(s) {', '.join(unknown)}"
                f" (score columns present: {', '.join(labels) or 'none'})"
            )
        labels = list(scorers)
    if not labels:
        raise CalibrationError(
            f"frame table has no 'score:<label>' column (columns: {', '.join(frames.columns)})"
        )
    return labels


def _check_identity(frames: pl.DataFrame) -> None:
    """Each simulation has one benchmark and one role, and roles are known ones."""
    bad_roles = frames.filter(~pl.col("role").is_in(list(ROLES)))["role"].unique().to_list()
    if bad_roles:
        raise SchemaError(f"role must be 'nominal' or 'anomalous', found {bad_roles}")
    per_sim = frames.group_by("simulation").agg(
        pl.col("benchmark").n_unique().alias("b"), pl.col("role").n_unique().alias("r")
    )
    ambiguous = per_sim.filter((pl.col("b") > 1) | (pl.col("r") > 1))["simulation"].to_list()
    if ambiguous:
        raise SchemaError(
            f"simulation(s) {', '.join(map(str, ambiguous))} appear with several benchmarks"
            " or roles"
        )


def _check_every_simulation_scored(df: pl.DataFrame, labels: list[str]) -> None:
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
            f"{empty.height} simulation(s) have no scores of a scorer"
            f" (no /uncertainty/<scorer> channel?): {pairs}"
        )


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
            f"frame table lacks the column(s) {', '.join(missing)}"
            f" (has: {', '.join(frames.columns)})"
        )
    labels = _scorers_to_evaluate(frames, scorers)
    _check_identity(frames)
    df = (
        frames.select(
            *REQUIRED,
            *[c for c in OPTIONAL if c in frames.columns],
            *[pl.col(SCORE_PREFIX + s).cast(pl.Float64) for s in labels],
        )
        .with_columns(
            pl.col("off_track").cast(pl.Boolean).fill_null(False),
            pl.col("t_ns").cast(pl.Int64),
            pl.col("frame").cast(pl.Int64),
        )
        .sort("simulation", "frame")
        .with_columns(pl.int_range(pl.len()).over("simulation").alias("pos"))
    )
    first_of_run = (df["pos"] == 0).to_numpy()
    onsets = onset_mask(df["off_track"].to_numpy(), first_of_run=first_of_run)
    df = df.with_columns(pl.Series("onset", onsets, dtype=pl.Boolean))
    _check_every_simulation_scored(df, labels)
    return df, labels


def simulation_table(df: pl.DataFrame, frame_rate: pl.Expr) -> pl.DataFrame:
    """One row per simulation: n_frames, duration, the fps the protocol uses, number of onsets.

    Args:
        df: the prepared frame table (:func:`prepare_frames`).
        frame_rate: the protocol's fps, an expression over ``n_frames``, ``t_first_ns``,
            ``t_last_ns`` and ``max_frame`` (``Protocol.frame_rate``).

    Raises:
        CalibrationError: a simulation whose frame rate is undefined or under 1 fps.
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
    sims = sims.with_columns(
        ((pl.col("t_last_ns") - pl.col("t_first_ns")) / NS_PER_S).alias("duration_s"),
        frame_rate.alias("fps"),
    ).drop("max_frame")
    bad = sims.filter(pl.col("fps").is_null() | (pl.col("fps") < 1))
    if bad.height:
        named = ", ".join(
            f"'{row['simulation']}' ({row['n_frames']} frame(s) over {row['duration_s']:.3g} s)"
            for row in bad.head(10).iter_rows(named=True)
        )
        raise CalibrationError(
            f"cannot determine a frame rate of at least 1 fps for simulation(s) {named}: the "
            "corrected protocol measures it from two or more frames at most a second apart, "
            "the icst2024 protocol from a second of data unless --fps fixes it; leave such a "
            "log out of the inputs"
        )
    return sims


def per_simulation(sims: pl.DataFrame, column: str) -> dict[str, object]:
    """``simulation -> value`` of one column of the simulation table."""
    return dict(zip(sims["simulation"].to_list(), sims[column].to_list(), strict=True))


def score_values(df: pl.DataFrame, scorer: str) -> np.ndarray:
    """``(n,)`` float64 scores of ``scorer`` over the rows of ``df``, NaN where unscored."""
    return df[SCORE_PREFIX + scorer].fill_null(np.nan).to_numpy().astype(np.float64)


def long_scores(df: pl.DataFrame, labels: list[str]) -> pl.DataFrame:
    """One row per (frame, scorer): the identity and time columns, ``scorer`` and ``score``."""
    return df.unpivot(
        index=["simulation", "benchmark", "role", "frame", "t_ns", "off_track", "pos"],
        on=[SCORE_PREFIX + s for s in labels],
        variable_name="scorer",
        value_name="score",
    ).with_columns(pl.col("scorer").str.slice(len(SCORE_PREFIX)))


def anomalous_onsets(df: pl.DataFrame, sims: pl.DataFrame) -> pl.DataFrame:
    """Onsets of the anomalous simulations with their global row, position and time, and
    ``failure`` (index of the onset within its simulation)."""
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


# --------------------------------------------------------------------------------------------
# the input policy of an evaluation: what a log without failures or with NaN scores means


def check_off_track(
    where: object, simulation: str, role: str, *, topic: str, topics: list[str] | tuple[str, ...]
) -> list[str]:
    """A log recorded without its off-track ``topic`` (its ``topics`` are those it has): an
    anomalous one cannot be evaluated (its recall would silently read 0), so that is an error;
    a nominal one has no failures by definition, so that is a warning (returned).

    Raises:
        MissingChannelError: ``role`` is anomalous.
    """
    from workbench.errors import MissingChannelError

    if role == "anomalous":
        raise MissingChannelError(
            where,
            topic,
            topics,
            why=f"anomalous simulation '{simulation}' records no failures, so its recall cannot "
            "be measured (ingest it from a CSV with a 'crashed' column, or pass "
            f"--nominal {simulation} if it is nominal driving)",
        )
    return [
        f"{where}: nominal simulation '{simulation}' has no {topic} channel; evaluated "
        "as failure-free (nominal driving has no failures by definition)"
    ]


def nan_scores(
    where: object, df: pl.DataFrame, *, drop: bool
) -> tuple[pl.DataFrame, dict[str, int]]:
    """Refuse a NaN score naming the log (``where``), scorer and first frame, or (``drop``)
    turn NaN scores into missing ones (a frame without a score) and count them per scorer."""
    from workbench.errors import LogFormatError

    dropped: dict[str, int] = {}
    for label in score_labels(df.columns):
        column = pl.col(SCORE_PREFIX + label)
        bad = df.filter(column.is_nan())
        if not bad.height:
            continue
        if not drop:
            raise LogFormatError(
                f"{where}: scorer '{label}': frame {bad['frame'][0]} has a NaN score "
                f"({bad.height} frame(s) in all); expected a number for every scored frame "
                "(pass --drop-nan to evaluate without them)"
            )
        dropped[label] = bad.height
        df = df.with_columns(pl.when(column.is_nan()).then(None).otherwise(column).name.keep())
    return df, dropped
