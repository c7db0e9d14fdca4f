"""Reference methods: what knowing the condition, or the car's drift, achieves on its own.

A reference is evaluated like a scorer (a ``score:<name>`` column of the frame table, the same
windows, detection, counts and summary), so every table holds it beside the methods, told
apart by ``kind`` (``"method"`` | ``"reference"``). PROTOCOL.md, "References".

- ``always_anomalous``: 1 on every frame of an anomalous run, 0 on a nominal run (the run's
  role, nothing else). Its threshold is a rule, not a fit (:data:`RULE_THRESHOLDS`).
- ``condition_intensity``: the logged ``/sim/condition`` intensity, 0 on nominal runs; a rule
  threshold too ("alarm when the intensity is above 0"), since its nominal windows are all 0
  and a Gamma fit on them is impossible.
- ``drift_cte``: ``|cte|``, the distance from the centre line: privileged (the simulator's
  ground truth, not what a car knows), fitted on the nominal windows like a method.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl

from workbench.errors import SchemaError
from workbench.evaluation.frames import SCORE_PREFIX

ALWAYS_ANOMALOUS = "always_anomalous"
CONDITION_INTENSITY = "condition_intensity"
DRIFT_CTE = "drift_cte"
REFERENCE_NAMES = (ALWAYS_ANOMALOUS, CONDITION_INTENSITY, DRIFT_CTE)

METHOD_KIND = "method"
REFERENCE_KIND = "reference"

# The threshold of a reference whose nominal windows are all 0, at every confidence level, so
# that it sits beside each method at its level with the same decisions. always_anomalous: any
# value in (0, 1) separates its scores 0 and 1, the midpoint is taken. condition_intensity:
# "alarm when the intensity is above 0", written as the smallest positive float so that both
# comparisons of the protocol (a score at or above the threshold detects, a window above it is
# a false alarm) read "intensity > 0".
RULE_THRESHOLDS = {ALWAYS_ANOMALOUS: 0.5, CONDITION_INTENSITY: float(np.nextafter(0.0, 1.0))}


def is_reference(column: str = "scorer") -> pl.Expr:
    """Whether the method named in ``column`` is a reference."""
    return pl.col(column).is_in(list(REFERENCE_NAMES))


def kind_of(column: str = "scorer") -> pl.Expr:
    """``"reference"`` for a reference named in ``column``, ``"method"`` otherwise."""
    return (
        pl.when(is_reference(column))
        .then(pl.lit(REFERENCE_KIND))
        .otherwise(pl.lit(METHOD_KIND))
        .alias("kind")
    )


def with_kind(table: pl.DataFrame, column: str = "scorer") -> pl.DataFrame:
    """``table`` with ``kind`` right after ``column`` (replaced when present)."""
    base = table.drop("kind", strict=False)
    names = base.columns
    at = names.index(column) + 1
    return base.with_columns(kind_of(column)).select(*names[:at], "kind", *names[at:])


def _reference_score(frames: pl.DataFrame, name: str) -> tuple[pl.Expr, list[str]]:
    """The score of one reference over the frame table, and the runs that need its channel
    but lack it (any: the reference cannot be evaluated)."""
    nominal = pl.col("role") == "nominal"
    if name == ALWAYS_ANOMALOUS:
        return pl.when(nominal).then(0.0).otherwise(1.0), []
    if name == CONDITION_INTENSITY:
        column = CONDITION_INTENSITY
        needs = frames.filter(~nominal)
        score = pl.when(nominal).then(0.0).otherwise(pl.col(column).cast(pl.Float64))
    else:
        column = "cte"
        needs = frames
        score = pl.col(column).cast(pl.Float64).abs()
    if column not in frames.columns:
        return score, sorted(needs["simulation"].unique().to_list())
    logged = needs.group_by("simulation").agg(pl.col(column).is_not_null().any().alias("has"))
    return score, sorted(logged.filter(~pl.col("has"))["simulation"].to_list())


def add_references(
    frames: pl.DataFrame, names: Sequence[str] = REFERENCE_NAMES
) -> tuple[pl.DataFrame, list[str], list[str]]:
    """Add a ``score:<name>`` column for each reference the frame table can give.

    A reference needs its channel in every run that reads it (``condition_intensity``: every
    anomalous run; ``drift_cte``: every run, nominal ones calibrate it); without it the
    reference is left out and said once.

    Returns:
        The frame table, the references added and the notes about those left out.

    Raises:
        SchemaError: an unknown reference, or a score column that already holds its name.
    """
    unknown = [n for n in names if n not in REFERENCE_NAMES]
    if unknown:
        raise SchemaError(
            f"unknown reference(s) {', '.join(unknown)} (known: {', '.join(REFERENCE_NAMES)})"
        )
    added, notes, columns = [], [], []
    for name in names:
        if SCORE_PREFIX + name in frames.columns:
            raise SchemaError(
                f"the frame table already has a column '{SCORE_PREFIX}{name}': a scorer may not"
                f" take the name of the reference '{name}'"
            )
        score, lacking = _reference_score(frames, name)
        if lacking:
            channel = "/sim/condition" if name == CONDITION_INTENSITY else "/track/cte"
            shown = ", ".join(lacking[:5]) + (
                f" and {len(lacking) - 5} more" if len(lacking) > 5 else ""
            )
            notes.append(f"reference '{name}' left out: no {channel} channel in {shown}")
            continue
        added.append(name)
        columns.append(score.alias(SCORE_PREFIX + name))
    return frames.with_columns(columns), added, notes


def rule_thresholds(
    groups: pl.DataFrame,
    windows: pl.DataFrame,
    labels: Sequence[str],
    protocol: str,
    confidences: Sequence[float],
    aggregation: str,
) -> pl.DataFrame:
    """The thresholds of the rule references among ``labels``: one row per (reference,
    benchmark, confidence) with the rule's threshold, no Gamma parameters (null) and no fitted
    window (``n_fitted`` 0); columns of the ``thresholds`` table."""
    nominal_windows = (
        windows.filter(pl.col("role") == "nominal")
        .join(groups, on="simulation", suffix="_calibrated")
        .group_by("scorer", "benchmark_calibrated")
        .agg(pl.len().cast(pl.Int64).alias("n_windows"))
    )
    calibrations = groups.group_by("benchmark").agg(
        pl.col("simulation").alias("nominal_simulations")
    )
    rules = [name for name in labels if name in RULE_THRESHOLDS]
    grid = (
        pl.DataFrame({"scorer": rules}, schema={"scorer": pl.String})
        .join(calibrations, how="cross")
        .join(pl.DataFrame({"confidence": list(confidences)}), how="cross")
        .with_columns(
            pl.col("scorer")
            .replace_strict(RULE_THRESHOLDS, return_dtype=pl.Float64)
            .alias("threshold")
        )
    )
    return grid.join(
        nominal_windows,
        left_on=["scorer", "benchmark"],
        right_on=["scorer", "benchmark_calibrated"],
        how="left",
    ).with_columns(
        pl.lit(protocol).alias("protocol"),
        pl.lit(None, dtype=pl.Float64).alias("shape"),
        pl.lit(None, dtype=pl.Float64).alias("scale"),
        pl.col("n_windows").fill_null(0),
        pl.lit(0, dtype=pl.Int64).alias("n_fitted"),
        pl.lit(aggregation).alias("aggregation"),
        pl.col("threshold").alias("conformal_threshold"),
    )
