"""Cluster-bootstrap intervals of the summary's metrics and of the F3 margin over the
``always_anomalous`` reference (PROTOCOL.md, "Uncertainty and tests").

The resampling unit is a cluster of anomalous simulations (:func:`simulation_clusters`: the
condition family, or each simulation). A replicate draws as many clusters as there are, with
replacement; each simulation then weighs as often as its cluster was drawn. The replicate's
counts are the weighted sums of the per-simulation count rows of the summary (vectorised: one
matrix product per replicate set), so any scorer whose rows the summary holds (references
too) gets its interval, with the same draws for every scorer (paired differences).

Nominal runs are held fixed: their false alarms are judged against thresholds fitted on them,
so a resample of them would have to refit the thresholds and re-detect every failure; the
intervals are conditional on the calibration runs. The uncertainty of the nominal false-alarm
rate itself is the held-out rate of :mod:`workbench.evaluation.operating`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.defaults import BOOTSTRAP_CLUSTER_BY, BOOTSTRAP_REPLICATES, BOOTSTRAP_SEED
from workbench.errors import ConfigError
from workbench.evaluation.metrics import defined_exprs, metric_exprs, metric_names
from workbench.evaluation.summary import mean_over_ttf

if TYPE_CHECKING:
    from workbench.evaluation.protocols import Protocol

CLUSTER_BY = ("family", "simulation")
# the two tails of a 95 % percentile interval
TAILS = (0.025, 0.975)
REFERENCE = "always_anomalous"
CELL = ("level", "averaging", "scorer", "benchmark", "confidence", "ttf")
_ANOMALOUS_COUNTS = ("tp", "fn", "fp_anomalous", "tn_anomalous")


@dataclass(frozen=True)
class BootstrapConfig:
    """How the intervals are drawn: ``n`` replicates (0 = no intervals), the seed of the
    generator, and the cluster (``family``: runs sharing the condition name, intensity and ramp
    aside; ``simulation``: each run alone)."""

    n: int = BOOTSTRAP_REPLICATES
    seed: int = BOOTSTRAP_SEED
    cluster_by: str = BOOTSTRAP_CLUSTER_BY

    def __post_init__(self) -> None:
        if self.n < 0:
            raise ConfigError(f"the number of bootstrap replicates must be >= 0, got {self.n}")
        if self.cluster_by not in CLUSTER_BY:
            raise ConfigError(
                f"cluster_by must be one of {', '.join(CLUSTER_BY)}, got '{self.cluster_by}'"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (``run.json``'s ``bootstrap``)."""
        return {"n": self.n, "seed": self.seed, "cluster_by": self.cluster_by}


def interval_columns(names: tuple[str, ...]) -> list[str]:
    """``<name>_ci_low``, ``<name>_ci_high`` for each name, in order."""
    return [f"{n}_ci_{side}" for n in names for side in ("low", "high")]


def simulation_clusters(frames: pl.DataFrame, by: str) -> pl.DataFrame:
    """``simulation``, ``cluster`` of every simulation of a prepared frame table: its condition
    name (the frame table's ``condition``, which carries neither intensity nor ramp, so runs of
    one weather on any track share it) for ``family``, else its own name. A run that logs no
    condition is its own family."""
    if by not in CLUSTER_BY:
        raise ConfigError(f"cluster_by must be one of {', '.join(CLUSTER_BY)}, got '{by}'")
    if by == "simulation" or "condition" not in frames.columns:
        own = frames.select("simulation").unique(maintain_order=True)
        return own.with_columns(pl.col("simulation").alias("cluster"))
    return frames.group_by("simulation", maintain_order=True).agg(
        pl.coalesce(pl.col("condition").drop_nulls().first(), pl.col("simulation").first())
        .cast(pl.String)
        .alias("cluster")
    )


def simulation_weights(
    simulations: list[str], clusters: pl.DataFrame, config: BootstrapConfig
) -> np.ndarray:
    """``(n, len(simulations))``: how often each simulation is drawn in each replicate (its
    cluster's multiplicity in a draw of as many clusters as there are, with replacement)."""
    of = dict(zip(clusters["simulation"].to_list(), clusters["cluster"].to_list(), strict=True))
    names = sorted({of.get(s, s) for s in simulations})
    index = {name: i for i, name in enumerate(names)}
    rng = np.random.default_rng(config.seed)
    draws = rng.multinomial(len(names), np.full(len(names), 1.0 / len(names)), size=config.n)
    return draws[:, [index[of.get(s, s)] for s in simulations]].astype(np.float64)


def _dense(
    rows: pl.DataFrame, simulations: list[str], keys: list[str], columns: list[str]
) -> tuple[pl.DataFrame, np.ndarray]:
    """The distinct ``keys`` of ``rows`` (cells) and a ``(simulation, cell, column)`` array of
    their values (0 where a simulation has no row of a cell)."""
    cells = rows.select(keys).unique(maintain_order=True).with_row_index("cell")
    at = rows.join(cells, on=keys, nulls_equal=True).join(
        pl.DataFrame({"simulation": simulations}).with_row_index("sim"), on="simulation"
    )
    values = np.zeros((len(simulations), cells.height, len(columns)))
    values[at["sim"].to_numpy(), at["cell"].to_numpy()] = (
        at.select(columns).fill_null(0).to_numpy().astype(np.float64)
    )
    return cells, values


def weighted_sums(weights: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``(replicate, cell, column)``: each replicate's weighted sum over the simulations of a
    ``(simulation, cell, column)`` array (one matrix product)."""
    s, c, k = values.shape
    return (weights @ values.reshape(s, c * k)).reshape(weights.shape[0], c, k)


def _long(cells: pl.DataFrame, replicated: np.ndarray, columns: list[str]) -> pl.DataFrame:
    """``(replicate, cell, column)`` values as rows: the cell's keys, ``replicate``, columns."""
    n, c = replicated.shape[:2]
    flat = replicated.reshape(n * c, len(columns))
    table = pl.DataFrame(
        {
            "cell": np.tile(np.arange(c, dtype=np.uint32), n),
            "replicate": np.repeat(np.arange(n, dtype=np.int64), c),
            **{name: flat[:, i] for i, name in enumerate(columns)},
        }
    )
    return table.join(cells, on="cell").drop("cell")


def _micro(
    per_sim: pl.DataFrame,
    micro: pl.DataFrame,
    simulations: list[str],
    weights: np.ndarray,
    protocol: Protocol,
) -> pl.DataFrame:
    """Replicated micro rows (per TTF and their mean): weighted sums of the anomalous counts,
    the nominal ones of the summary's own row, metrics as the protocol writes them."""
    parts = []
    for level in micro["level"].unique().sort().to_list():
        rows = per_sim if level != "all" else per_sim.with_columns(pl.lit("all").alias("benchmark"))
        keys = ["scorer", "benchmark", "confidence", "ttf"]
        cells, values = _dense(rows, simulations, keys, list(_ANOMALOUS_COUNTS))
        summed = weighted_sums(weights, values)
        nominal = micro.filter(pl.col("level") == level).select(*keys, "fp_nominal", "tn_nominal")
        parts.append(
            _long(cells, summed, list(_ANOMALOUS_COUNTS))
            .join(nominal, on=keys)
            .with_columns(pl.lit(level).alias("level"))
        )
    counts = protocol.false_alarms(pl.concat(parts)).with_columns(
        failures=pl.col("tp") + pl.col("fn"), n_simulations=pl.lit(0)
    )
    rows = counts.with_columns(*metric_exprs(convention=protocol.metric_value), *defined_exprs())
    averaged = mean_over_ttf(rows, ["level", "scorer", "benchmark", "confidence", "replicate"])
    return pl.concat(
        [rows.select(_replicated_columns()), averaged.select(_replicated_columns())]
    ).with_columns(pl.lit("micro").alias("averaging"))


def _replicated_columns() -> list[str]:
    return ["level", "scorer", "benchmark", "confidence", "ttf", "replicate", *metric_names()]


def _macro(per_sim: pl.DataFrame, simulations: list[str], weights: np.ndarray) -> pl.DataFrame:
    """Replicated macro rows: each simulation's metrics averaged with its weight, over the
    simulations where a metric is defined (per TTF and over the TTFs)."""
    names = list(metric_names())
    defined = [
        pl.coalesce(d, pl.col(m).is_not_null()).alias(f"defined_{m}")
        for d, m in zip(defined_exprs(), names, strict=True)
    ]
    rows = per_sim.with_columns(defined)
    parts = []
    for level in ("benchmark", "all"):
        at = rows if level == "benchmark" else rows.with_columns(pl.lit("all").alias("benchmark"))
        columns = [*names, *[f"defined_{m}" for m in names]]
        cells, values = _dense(
            at, simulations, ["scorer", "benchmark", "confidence", "ttf"], columns
        )
        metric, mask = values[..., : len(names)], values[..., len(names) :]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = weighted_sums(weights, metric * mask) / weighted_sums(weights, mask)
        parts.append(_long(cells, mean, names).with_columns(pl.lit(level).alias("level")))
    return (
        pl.concat(parts)
        .with_columns(pl.col(names).fill_nan(None), pl.lit("macro").alias("averaging"))
        .select(*_replicated_columns(), "averaging")
    )


def replicate_summary(
    summary: pl.DataFrame,
    clusters: pl.DataFrame,
    protocol: Protocol,
    config: BootstrapConfig,
) -> pl.DataFrame:
    """Every micro and macro row of one protocol's ``summary``, once per replicate: the
    :data:`CELL` keys, ``replicate`` and each metric (null where undefined in that replicate)."""
    per_sim = summary.filter(pl.col("level") == "simulation")
    simulations = sorted(per_sim["simulation"].unique().to_list())
    if config.n == 0 or not simulations:
        return pl.DataFrame()
    weights = simulation_weights(simulations, clusters, config)
    micro = summary.filter((pl.col("averaging") == "micro") & pl.col("ttf").is_not_null())
    at_ttf = per_sim.filter(pl.col("ttf").is_not_null())
    return pl.concat(
        [
            _micro(at_ttf, micro, simulations, weights, protocol),
            _macro(per_sim, simulations, weights),
        ],
        how="diagonal_relaxed",
    )


def percentile_intervals(
    replicates: pl.DataFrame, keys: list[str], values: list[str]
) -> pl.DataFrame:
    """Per ``keys``: the 95 % percentile interval of each column of ``values`` over the
    replicates (``<value>_ci_low``, ``<value>_ci_high``; null when undefined in every one)."""
    return replicates.group_by(keys).agg(
        *[
            pl.col(v).quantile(q, interpolation="linear").alias(f"{v}_ci_{side}")
            for v in values
            for q, side in zip(TAILS, ("low", "high"), strict=True)
        ]
    )


def with_intervals(summary: pl.DataFrame, replicates: pl.DataFrame) -> pl.DataFrame:
    """The summary with ``<metric>_ci_low``/``_ci_high`` of every micro and macro row (null on
    per-simulation rows, which have no resampling unit below them, and without replicates)."""
    names = list(metric_names())
    columns = interval_columns(tuple(names))
    if replicates.height == 0:
        return summary.with_columns(pl.lit(None, dtype=pl.Float64).alias(c) for c in columns)
    intervals = percentile_intervals(replicates, list(CELL), names)
    return summary.join(intervals, on=list(CELL), how="left", nulls_equal=True).select(
        *summary.columns, *columns
    )


MARGIN_SCHEMA: dict[str, Any] = {
    "protocol": pl.String,
    "level": pl.String,
    "scorer": pl.String,
    "benchmark": pl.String,
    "confidence": pl.Float64,
    "ttf": pl.Float64,
    "f3": pl.Float64,
    "f3_reference": pl.Float64,
    "f3_margin": pl.Float64,
    "f3_margin_ci_low": pl.Float64,
    "f3_margin_ci_high": pl.Float64,
    "ci_excludes_zero": pl.Boolean,
    "failure_predictor": pl.Boolean,
}


def _against_reference(rows: pl.DataFrame, extra: list[str]) -> pl.DataFrame:
    """Each method's F3 beside the reference's of the same level, benchmark, TTF and
    confidence (any confidence when the reference's rows have none)."""
    reference = rows.filter(pl.col("scorer") == REFERENCE).drop("scorer")
    keys = ["level", "benchmark", "ttf", *extra]
    if reference["confidence"].is_not_null().any():
        keys.append("confidence")
    else:
        reference = reference.drop("confidence")
    return rows.filter(pl.col("scorer") != REFERENCE).join(
        reference, on=keys, suffix="_reference", nulls_equal=True
    )


def reference_margins(summary: pl.DataFrame, replicates: pl.DataFrame) -> pl.DataFrame:
    """Per method, level (``benchmark``, ``all``), benchmark, TTF (null: their mean) and
    confidence: micro F3 minus the ``always_anomalous`` reference's, with the paired bootstrap
    interval of that difference (the same draws for both). ``failure_predictor``: the margin's
    interval lies above 0 (PROTOCOL.md, "References"). Empty without reference rows."""
    micro = summary.filter(
        (pl.col("averaging") == "micro") & pl.col("level").is_in(["benchmark", "all"])
    )
    if not (micro["scorer"] == REFERENCE).any():
        return pl.DataFrame(schema=MARGIN_SCHEMA)
    point = _against_reference(micro.select(*CELL, "f3").drop("averaging"), [])
    point = point.with_columns((pl.col("f3") - pl.col("f3_reference")).alias("f3_margin"))
    keys = ["level", "scorer", "benchmark", "confidence", "ttf"]
    if replicates.height:
        paired = _against_reference(
            replicates.filter(pl.col("averaging") == "micro").select(*keys, "replicate", "f3"),
            ["replicate"],
        ).with_columns((pl.col("f3") - pl.col("f3_reference")).alias("f3_margin"))
        point = point.join(
            percentile_intervals(paired, keys, ["f3_margin"]), on=keys, how="left", nulls_equal=True
        )
    else:
        point = point.with_columns(
            pl.lit(None, dtype=pl.Float64).alias(c) for c in interval_columns(("f3_margin",))
        )
    low, high = pl.col("f3_margin_ci_low"), pl.col("f3_margin_ci_high")
    return (
        point.with_columns(
            pl.lit(summary["protocol"][0]).alias("protocol"),
            ((low > 0) | (high < 0)).alias("ci_excludes_zero"),
            (low > 0).alias("failure_predictor"),
        )
        .select(list(MARGIN_SCHEMA))
        .cast(MARGIN_SCHEMA)
        .sort("level", "scorer", "benchmark", "confidence", "ttf", nulls_last=True)
    )
