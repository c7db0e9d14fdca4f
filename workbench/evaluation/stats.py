"""Statistical comparison of methods over per-simulation F3.

Two tests, each with Cohen's d (pooled SD) beside it, one row per (protocol, benchmark, pair of
methods, ...) with a ``test`` column:

- ``mann_whitney``: two-sided Mann-Whitney U over per-simulation F3 averaged over the TTFs, at
  each confidence level, both methods at the same level (the paper's text);
- ``wilcoxon``: two-sided paired Wilcoxon signed-rank test over (simulation, TTF) rows, each
  method at its own best confidence level (highest F3 over every benchmark, micro, mean over
  TTF): what the package's ``statistical_significance.ipynb`` ran (``scipy.stats.wilcoxon``
  with its defaults on the F3 column of each method's best table).

Simulations where F3 is undefined (no detectable failure, PROTOCOL.md "Aggregation") are left
out of both.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np
import polars as pl

from workbench.evaluation.protocols import by_protocol

ALPHA = 0.05

MANN_WHITNEY = "mann_whitney"
WILCOXON = "wilcoxon"

COMPARISON_SCHEMA: dict[str, pl.DataType] = {
    "protocol": pl.String(),
    "benchmark": pl.String(),
    "test": pl.String(),
    "confidence": pl.Float64(),
    "confidence_a": pl.Float64(),
    "confidence_b": pl.Float64(),
    "method_a": pl.String(),
    "method_b": pl.String(),
    "n_a": pl.Int64(),
    "n_b": pl.Int64(),
    "mean_f3_a": pl.Float64(),
    "mean_f3_b": pl.Float64(),
    "statistic": pl.Float64(),
    "p_value": pl.Float64(),
    "significant": pl.Boolean(),
    "cohens_d": pl.Float64(),
    "effect_size": pl.String(),
}


def cohens_d(a: np.ndarray, b: np.ndarray) -> float:
    """Cohen's d of ``a`` against ``b`` with the pooled standard deviation (ddof 1).

    Returns 0 when both samples are constant and equal, +-inf when constant and different,
    NaN when a sample has fewer than two values.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 2 or b.size < 2:
        return float("nan")
    pooled = math.sqrt(
        ((a.size - 1) * a.var(ddof=1) + (b.size - 1) * b.var(ddof=1)) / (a.size + b.size - 2)
    )
    diff = float(a.mean() - b.mean())
    if pooled == 0:
        return 0.0 if diff == 0 else math.copysign(math.inf, diff)
    return diff / pooled


def effect_size_label(d: float) -> str:
    """Cohen's conventional labels: negligible < 0.2 <= small < 0.5 <= medium < 0.8 <= large."""
    if math.isnan(d):
        return "n/a"
    d = abs(d)
    return "negligible" if d < 0.2 else "small" if d < 0.5 else "medium" if d < 0.8 else "large"


def mann_whitney(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Two-sided Mann-Whitney U test; (U of ``a``, p-value). p = 1 when all values are equal."""
    from scipy.stats import mannwhitneyu

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size == 0 or b.size == 0:
        return float("nan"), float("nan")
    if np.unique(np.concatenate([a, b])).size == 1:
        return float(a.size * b.size / 2.0), 1.0
    result = mannwhitneyu(a, b, alternative="two-sided")
    return float(result.statistic), float(result.pvalue)


def mann_whitney_many(pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[float, float]]:
    """:func:`mann_whitney` of each pair, the pairs whose samples both hold more than 8 values
    tested in one scipy call per pair of sizes: there scipy's ``auto`` method is the asymptotic
    test whatever the ties, and each row of a batch gets the value of its own call (scipy's
    per-call overhead was most of the 300 comparisons' time)."""
    from scipy.stats import mannwhitneyu

    out: list[tuple[float, float] | None] = [None] * len(pairs)
    batches: dict[tuple[int, int], list[int]] = {}
    arrays = [(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)) for a, b in pairs]
    for i, (a, b) in enumerate(arrays):
        # the all-equal pairs keep mann_whitney's answer (scipy's would be NaN)
        if a.size > 8 and b.size > 8 and np.unique(np.concatenate([a, b])).size > 1:
            batches.setdefault((a.size, b.size), []).append(i)
        else:
            out[i] = mann_whitney(a, b)
    for rows in batches.values():
        x = np.stack([arrays[i][0] for i in rows])
        y = np.stack([arrays[i][1] for i in rows])
        result = mannwhitneyu(x, y, alternative="two-sided", axis=1)
        for i, u, p in zip(rows, result.statistic, result.pvalue, strict=True):
            out[i] = (float(u), float(p))
    return out  # type: ignore[return-value]


def wilcoxon_signed_rank(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Two-sided Wilcoxon signed-rank test of the pairs ``(a_i, b_i)``, scipy's defaults (zero
    differences dropped); (statistic, p-value). p = 1 when every difference is zero, NaN
    without pairs."""
    from scipy.stats import wilcoxon

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size == 0:
        return float("nan"), float("nan")
    if np.all(a == b):
        return 0.0, 1.0
    result = wilcoxon(a, b)
    return float(result.statistic), float(result.pvalue)


def _row(
    keys: dict[str, object], a: np.ndarray, b: np.ndarray, statistic: float, p: float
) -> dict[str, object]:
    d = cohens_d(a, b)
    return {
        **keys,
        "n_a": int(a.size),
        "n_b": int(b.size),
        "mean_f3_a": float(a.mean()),
        "mean_f3_b": float(b.mean()),
        "statistic": statistic,
        "p_value": p,
        "significant": bool(p < ALPHA) if not math.isnan(p) else False,
        "cohens_d": d,
        "effect_size": effect_size_label(d),
    }


def _with_all(rows: pl.DataFrame) -> pl.DataFrame:
    """``rows`` and a copy of them with ``benchmark == "all"`` (every simulation pooled)."""
    return pl.concat([rows, rows.with_columns(pl.lit("all").alias("benchmark"))])


def _per_simulation(summary: pl.DataFrame, key: str) -> pl.DataFrame:
    keep = ["protocol", key, "benchmark", "confidence", "simulation", "ttf", "failures", "f3"]
    rows = summary.filter(pl.col("level") == "simulation")
    return rows.select([c for c in keep if c in rows.columns])


def _mann_whitney_rows(per_sim: pl.DataFrame, key: str) -> list[dict[str, object]]:
    """At each confidence level: per-simulation F3 averaged over TTF (null when undefined)."""
    data = _with_all(per_sim.filter(pl.col("ttf").is_null() & pl.col("f3").is_not_null()))
    tests: list[tuple[dict[str, object], np.ndarray, np.ndarray]] = []
    # one sort and one split of the table, not a filter and a sort per method and group
    data = data.sort("protocol", "benchmark", "confidence", key, "simulation", maintain_order=True)
    values: dict[tuple, dict[str, np.ndarray]] = {}
    for (protocol, benchmark, confidence, method), part in data.partition_by(
        ["protocol", "benchmark", "confidence", key], maintain_order=True, as_dict=True
    ).items():
        values.setdefault((protocol, benchmark, confidence), {})[method] = part["f3"].to_numpy()
    for (protocol, benchmark, confidence), of_method in values.items():
        for a, b in combinations(sorted(of_method), 2):
            keys = {
                "protocol": protocol,
                "benchmark": benchmark,
                "test": MANN_WHITNEY,
                "confidence": confidence,
                "confidence_a": confidence,
                "confidence_b": confidence,
                "method_a": a,
                "method_b": b,
            }
            tests.append((keys, of_method[a], of_method[b]))
    results = mann_whitney_many([(a, b) for _, a, b in tests])
    return [_row(keys, a, b, u, p) for (keys, a, b), (u, p) in zip(tests, results, strict=True)]


def _wilcoxon_rows(per_sim: pl.DataFrame, best: pl.DataFrame, key: str) -> list[dict[str, object]]:
    """Each method at its best confidence: F3 per (simulation, TTF) where a failure is
    detectable, paired on (simulation, TTF)."""
    rows_at_best = per_sim.filter(pl.col("ttf").is_not_null() & (pl.col("failures") > 0)).join(
        best.select("protocol", key, "confidence"), on=["protocol", key, "confidence"]
    )
    data = _with_all(rows_at_best)
    rows: list[dict[str, object]] = []
    for (protocol, benchmark), group in data.group_by(
        ["protocol", "benchmark"], maintain_order=True
    ):
        for a, b in combinations(sorted(group[key].unique().to_list()), 2):
            pairs = (
                group.filter(pl.col(key) == a)
                .join(group.filter(pl.col(key) == b), on=["simulation", "ttf"], suffix="_b")
                .sort("simulation", "ttf")
            )
            if pairs.height == 0:
                continue
            fa, fb = pairs["f3"].to_numpy(), pairs["f3_b"].to_numpy()
            w, p = wilcoxon_signed_rank(fa, fb)
            keys = {
                "protocol": protocol,
                "benchmark": benchmark,
                "test": WILCOXON,
                "confidence": None,
                "confidence_a": pairs["confidence"][0],
                "confidence_b": pairs["confidence_b"][0],
                "method_a": a,
                "method_b": b,
            }
            rows.append(_row(keys, fa, fb, w, p))
    return rows


def compare_methods(summary: pl.DataFrame, key: str = "scorer") -> pl.DataFrame:
    """Pairwise comparison of methods over per-simulation F3 (the module docstring).

    Args:
        summary: a ``summary`` table (its per-simulation rows, and its ``all`` rows for the
            best confidence levels), with a ``key`` column.
        key: the column that names a method (``scorer``, or ``model`` for replicated results).

    Returns:
        One row per (protocol, benchmark, test, confidence, pair of methods); ``benchmark ==
        "all"`` pools every simulation. Columns: :data:`COMPARISON_SCHEMA`.
    """
    from workbench.evaluation.headlines import best_confidence

    per_sim = _per_simulation(summary, key)
    if per_sim.height == 0 or per_sim[key].n_unique() < 2:
        return pl.DataFrame(schema=COMPARISON_SCHEMA)
    best = best_confidence(summary, ["protocol", key])
    rows = _mann_whitney_rows(per_sim, key) + _wilcoxon_rows(per_sim, best, key)
    return pl.DataFrame(rows, schema=COMPARISON_SCHEMA).sort(
        by_protocol("benchmark", "test", "confidence", "method_a", "method_b"), nulls_last=True
    )
