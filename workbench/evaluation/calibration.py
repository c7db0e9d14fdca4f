"""Calibration: which nominal runs calibrate a benchmark, the thresholds fitted on their
windows, how a score is compared with a threshold, and which threshold of a table applies.

One home for each rule, used by the evaluation, the viewer (``workbench.pipeline.view``,
``workbench.viz``) and the online monitor (``workbench.monitoring``) alike:

- windows: :mod:`workbench.evaluation.windows` (:func:`fit_nominal_threshold` fits on them);
- the two threshold methods (:data:`METHODS`): the paper's Gamma fit
  (:mod:`workbench.evaluation.thresholds`) and the distribution-free split-conformal quantile
  (:func:`conformal_threshold`), both on the same nominal windows;
- the alarm comparison: :func:`raises_alarm` (a score at or above the threshold: an alarm, a
  detection) and :func:`is_false_alarm` (a window aggregate above it: a false positive), as
  PROTOCOL.md and the replication package have it;
- the threshold of a results table: :func:`calibrated_threshold`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.errors import CalibrationError
from workbench.evaluation.protocols import DEFAULT_PROTOCOL, canonical_name, canonical_protocols
from workbench.evaluation.thresholds import GammaThreshold, fit_gamma_threshold
from workbench.evaluation.windows import window_aggregates

if TYPE_CHECKING:
    from workbench.evaluation.config import EvaluationConfig

# Thresholds the viewer and the monitor prefer: the aggregation an online alarm computes.
ONLINE_AGGREGATION = "max"

THRESHOLD_SCHEMA = {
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
    "conformal_threshold": pl.Float64,
}
# The threshold methods and the column of the thresholds table each one reads.
METHODS = {"gamma": "threshold", "conformal": "conformal_threshold"}


def raises_alarm(score: Any, threshold: Any) -> Any:
    """An alarm, and a detection: the score is at or above the threshold.

    Works on floats, numpy arrays and polars expressions alike (NaN: numpy never alarms).
    """
    return score >= threshold


def is_false_alarm(value: Any, threshold: Any) -> Any:
    """A window without a failure counts as a false positive when its aggregate is above the
    threshold (and as a true negative otherwise)."""
    return value > threshold


def conformal_rank(n: int, confidence: float) -> int:
    """The rank ``ceil((n + 1) * confidence)`` of the split-conformal quantile among ``n``
    calibration values (``confidence = 1 - alpha``); it may exceed ``n``."""
    if not 0.0 < confidence < 1.0:
        raise CalibrationError(f"confidence must lie strictly between 0 and 1, got {confidence}")
    # the tolerance keeps a product that is an integer in exact arithmetic (1000 * 0.999) from
    # being rounded up by the floating-point error
    return int(np.ceil((n + 1) * confidence - 1e-9))


def conformal_threshold(values: np.ndarray, confidence: float) -> float:
    """The split-conformal threshold: the ``ceil((n + 1)(1 - alpha))``-th smallest of ``n``
    nominal window aggregates, ``alpha = 1 - confidence``.

    Under exchangeability of the calibration windows and a new nominal window ``V``,
    ``P(V > threshold) <= alpha`` whatever their distribution (Vovk et al. 2005; Lei et al.
    2018, split conformal). When the rank exceeds ``n`` (fewer than ``confidence / (1 -
    confidence)`` windows) no calibration value is high enough to carry the guarantee: the
    threshold is ``+inf`` (never alarms), which is the only threshold that keeps it; the online
    monitor refuses such a threshold with an error that says how many windows it needs.

    Args:
        values: nominal window aggregates; NaN (windows without score) are left out.
        confidence: ``1 - alpha``, in (0, 1).

    Raises:
        CalibrationError: a confidence outside (0, 1), or no finite value.
    """
    # window aggregates are float arrays already: the dtype only states it
    values = np.asarray(values, dtype=float)  # pragma: no mutate
    values = np.sort(values[np.isfinite(values)])
    if values.size == 0:
        raise CalibrationError("conformal threshold: no finite nominal window aggregate")
    rank = conformal_rank(values.size, confidence)
    return float("inf") if rank > values.size else float(values[rank - 1])


def windows_needed(confidence: float) -> int:
    """The fewest calibration windows with a finite conformal threshold at ``confidence``."""
    # an estimate from below: a lower start only costs steps of the loop, which finds the same n
    n = max(1, int(np.ceil(confidence / (1 - confidence) - 1e-6)))  # pragma: no mutate
    while conformal_rank(n, confidence) > n:
        n += 1
    return n


# --------------------------------------------------------------------------------------------
# calibration groups and the thresholds of an evaluation


def _named_group(
    sims: pl.DataFrame, nominal: pl.DataFrame, benchmark: str, names: list[str]
) -> list[str]:
    known = set(nominal["simulation"].to_list())
    absent = [n for n in names if n not in known]
    if absent:
        anomalous = set(sims.filter(pl.col("role") == "anomalous")["simulation"].to_list())
        kind = "an anomalous simulation" if absent[0] in anomalous else "not among the inputs"
        raise CalibrationError(
            f"benchmark '{benchmark}' is calibrated on {', '.join(absent)}, which is {kind}"
            f" (nominal simulations present: {', '.join(sorted(known)) or 'none'})"
        )
    return names


def _own_group(nominal: pl.DataFrame, benchmark: str) -> list[str]:
    names = nominal.filter(pl.col("benchmark") == benchmark)["simulation"].to_list()
    if not names:
        present = ", ".join(sorted(nominal["simulation"].to_list())) or "none"
        raise CalibrationError(
            f"benchmark '{benchmark}' has no nominal simulation to calibrate its thresholds"
            f" (nominal simulations present: {present};"
            " add one with role 'nominal' or give a calibration mapping)"
        )
    return names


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
    pairs: list[tuple[str, str]] = []
    for benchmark in sorted(benchmarks):
        if calibration is not None and benchmark in calibration:
            names = _named_group(sims, nominal, benchmark, list(calibration[benchmark]))
        else:
            names = _own_group(nominal, benchmark)
        pairs.extend((benchmark, n) for n in names)
    return pl.DataFrame(
        pairs, schema={"benchmark": pl.String, "simulation": pl.String}, orient="row"
    )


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
            where = (
                f"scorer '{scorer}', benchmark '{benchmark}',"
                f" nominal simulation(s) {', '.join(names)}"
            )
            nominal_values = values.drop_nulls().to_numpy()
            fit = fit_gamma_threshold(nominal_values, config.confidences[0], where=where)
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
                        "conformal_threshold": conformal_threshold(nominal_values, confidence),
                    }
                )
    return pl.DataFrame(rows, schema=THRESHOLD_SCHEMA)


def fit_nominal_threshold(
    runs: Sequence[tuple[np.ndarray, np.ndarray]],
    confidence: float,
    *,
    window_s: float = 1.0,
    aggregation: str = ONLINE_AGGREGATION,
    where: str = "",
) -> GammaThreshold:
    """Calibrate on nominal runs without an evaluation: the Gamma fit on the pooled window
    aggregates of each run (``(t_ns, scores)`` arrays, NaN = not scored), as evaluation does.

    Raises:
        CalibrationError: the fit is impossible (all-zero or constant nominal scores, ...).
    """
    aggregates = [
        window_aggregates(t_ns, scores, window_s=window_s, aggregation=aggregation).value
        for t_ns, scores in runs
    ]
    return fit_gamma_threshold(np.concatenate(aggregates), confidence, where=where)


# --------------------------------------------------------------------------------------------
# thresholds out of a results table


def threshold_for(
    table: pl.DataFrame,
    scorer: str,
    benchmark: str,
    confidence: float,
    *,
    model: str | None = None,
    protocol: str | None = None,
    method: str = "gamma",
) -> float:
    """Pick one threshold out of a ``thresholds`` table (see ``docs/evaluation.md``).

    Args:
        table: a ``thresholds`` table (``workbench.io.tables.load_thresholds``).
        scorer: scorer label.
        benchmark: benchmark name.
        confidence: confidence level, matched to 1e-12.
        model: restrict to this model (tables written by ``replicate``).
        protocol: restrict to this protocol (a name or an alias) when the table holds several.
        method: ``gamma`` (the ``threshold`` column) or ``conformal`` (``conformal_threshold``).

    Raises:
        CalibrationError: no row, several rows (say which column to restrict), an unknown
            method or a table without its column.
    """
    column = _method_column(table, method)
    rows = table.filter(
        (pl.col("scorer") == scorer)
        & (pl.col("benchmark") == benchmark)
        & ((pl.col("confidence") - confidence).abs() < 1e-12)
    )
    if model is not None and "model" in rows.columns:
        rows = rows.filter(pl.col("model") == model)
    if protocol is not None:
        rows = canonical_protocols(rows).filter(pl.col("protocol") == canonical_name(protocol))
    if rows.height == 0:
        # with a protocol asked for, each available threshold says its protocol: a row of
        # another protocol is not the one asked for, though scorer, benchmark and level match
        by_protocol = protocol is not None and "protocol" in table.columns
        keys = ["scorer", "benchmark", "confidence", *(["protocol"] if by_protocol else [])]
        have = canonical_protocols(table).select(keys).unique().sort(pl.all())
        listed = ", ".join(
            f"{r[0]}/{r[1]}@{r[2]}" + (f" ({r[3]})" if by_protocol else "")
            for r in have.iter_rows()
        )
        under = f", protocol {canonical_name(protocol)}" if by_protocol else ""
        raise CalibrationError(
            f"no threshold for scorer '{scorer}', benchmark '{benchmark}', confidence {confidence}"
            f"{under} (available: {listed or 'none'})"
        )
    if rows.height > 1:
        extra = [
            c
            for c in ("model", "protocol", "aggregation")
            if c in rows.columns and rows[c].n_unique() > 1
        ]
        raise CalibrationError(
            f"{rows.height} thresholds match scorer '{scorer}', benchmark '{benchmark}',"
            f" confidence {confidence}; restrict by {', '.join(extra) or 'model/protocol'}"
        )
    return float(rows[column][0])


def _method_column(table: pl.DataFrame, method: str) -> str:
    if method not in METHODS:
        raise CalibrationError(
            f"calibration method must be one of {', '.join(METHODS)}, got '{method}'"
        )
    column = METHODS[method]
    if column not in table.columns:
        raise CalibrationError(
            f"the thresholds table has no '{column}' column (written before the {method} "
            "method existed, or by `replicate`): rerun `workbench evaluate` on its logs"
        )
    return column


@dataclass(frozen=True)
class CalibratedThreshold:
    """The threshold a viewer or a monitor uses, and what it was chosen by.

    Attributes:
        value: the threshold (an alarm is a score at or above it).
        benchmark: the benchmark it calibrates.
        protocol: the protocol it was chosen by: the one asked for, or the default one when
            the table holds several; None when the table needed no choice.
    """

    value: float
    benchmark: str
    protocol: str | None


def _preferred(table: pl.DataFrame, column: str, value: str) -> pl.DataFrame:
    if column in table.columns and (table[column] == value).any():
        return table.filter(pl.col(column) == value)
    return table


def _only_benchmark(table: pl.DataFrame, scorer: str, where: str) -> str:
    rows = table.filter(pl.col("scorer") == scorer)
    benchmarks = sorted(rows["benchmark"].unique().to_list())
    if not benchmarks:
        scorers = sorted(table["scorer"].unique().to_list())
        raise CalibrationError(
            f"{where}: no thresholds of scorer '{scorer}'; the folder calibrates the scorer(s) "
            f"{', '.join(scorers) or 'none'} (evaluate logs scored with '{scorer}', or monitor "
            "with one of those)"
        )
    if len(benchmarks) != 1:
        raise CalibrationError(
            f"{where}: scorer '{scorer}' is calibrated for benchmarks {benchmarks or 'none'}; "
            "choose one with --calibration-benchmark"
        )
    return benchmarks[0]


def calibrated_threshold(
    table: pl.DataFrame,
    scorer: str,
    confidence: float,
    *,
    benchmark: str | None = None,
    protocol: str | None = None,
    where: str = "thresholds",
    method: str = "gamma",
) -> CalibratedThreshold:
    """The threshold of ``scorer`` at ``confidence`` in a ``thresholds`` table, as the viewer
    and the online monitor take it.

    Rows of ``protocol`` when given (a name or an alias), else of the default protocol when the
    table holds it; of the ``max`` aggregation when there are any (what an online alarm
    computes); without ``benchmark``, the table must calibrate exactly one for this scorer.

    Args:
        table: a ``thresholds`` table (``workbench.io.tables.load_thresholds``); older protocol
            names in it are read as today's.
        scorer: scorer label.
        confidence: confidence level, matched to 1e-12.
        benchmark: the benchmark to calibrate for.
        protocol: the protocol whose thresholds to take.
        where: the table's origin, for error messages.
        method: ``gamma`` or ``conformal`` (:data:`METHODS`).

    Raises:
        CalibrationError: no such threshold, an ambiguous benchmark, or several rows left.
    """
    table = canonical_protocols(table)
    chosen = canonical_name(protocol) if protocol is not None else None
    if chosen is None and "protocol" in table.columns:
        if table["protocol"].n_unique() > 1 and (table["protocol"] == DEFAULT_PROTOCOL).any():
            chosen = DEFAULT_PROTOCOL
        table = _preferred(table, "protocol", DEFAULT_PROTOCOL)
    table = _preferred(table, "aggregation", ONLINE_AGGREGATION)
    benchmark = benchmark if benchmark is not None else _only_benchmark(table, scorer, where)
    value = threshold_for(table, scorer, benchmark, confidence, protocol=chosen, method=method)
    return CalibratedThreshold(value, benchmark, chosen)


# --------------------------------------------------------------------------------------------
# thresholds without an evaluation (the viewer's): fitted on nominal frame tables


@dataclass(frozen=True)
class NominalFit:
    """A scorer's threshold fitted on nominal runs without an evaluation."""

    threshold: float  # the Gamma threshold at the confidence asked for
    runs: int  # nominal runs that carry the scorer (pooled)
    windows: int  # window aggregates fitted


def fit_nominal_thresholds(
    nominal: Sequence[tuple[str, pl.DataFrame]],
    labels: Sequence[str],
    confidence: float,
    *,
    benchmark: str,
) -> dict[str, NominalFit]:
    """Every scorer's threshold fitted on the nominal runs of one benchmark, as calibration does.

    ``nominal`` holds ``(simulation name, frames)`` pairs, frames with ``t_ns`` and
    ``score:<label>`` columns (a missing score is NaN). The window maxima over one second of
    each run are pooled and Gamma-fitted (:func:`fit_nominal_threshold`, whose errors it
    raises); a scorer that none of the runs carries gets none."""
    from workbench.evaluation.frames import SCORE_PREFIX

    result = {}
    for label in labels:
        column = SCORE_PREFIX + label
        carrying = [(name, df) for name, df in nominal if column in df.columns]
        if not carrying:
            continue
        runs = [
            (df["t_ns"].to_numpy(), df[column].cast(pl.Float64).fill_null(np.nan).to_numpy())
            for _name, df in carrying
        ]
        names = ", ".join(name for name, _df in carrying)
        fit = fit_nominal_threshold(
            runs,
            confidence,
            where=f"scorer '{label}', benchmark '{benchmark}', nominal logs {names}",
        )
        result[label] = NominalFit(fit.threshold, len(carrying), fit.n)
    return result
