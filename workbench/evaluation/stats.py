"""Statistical comparison of scorers over per-simulation F3: Mann-Whitney U and Cohen's d."""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np
import polars as pl

from workbench.evaluation.protocols import by_protocol

ALPHA = 0.05

COMPARISON_SCHEMA: dict[str, pl.DataType] = {
    "protocol": pl.String(),
    "benchmark": pl.String(),
    "confidence": pl.Float64(),
    "method_a": pl.String(),
    "method_b": pl.String(),
    "n_a": pl.Int64(),
    "n_b": pl.Int64(),
    "mean_f3_a": pl.Float64(),
    "mean_f3_b": pl.Float64(),
    "u_statistic": pl.Float64(),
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


def compare_methods(per_simulation: pl.DataFrame, key: str = "scorer") -> pl.DataFrame:
    """Pairwise comparison of methods over per-simulation F3.

    Args:
        per_simulation: one row per (``key``, protocol, benchmark, confidence, simulation) with
            an ``f3`` column (F3 averaged over the times to failure).
        key: the column that names a method (``scorer``, or ``model`` for replicated results).

    Returns:
        One row per (protocol, benchmark, confidence, pair of methods); ``benchmark == "all"``
        pools every simulation. Columns: :data:`COMPARISON_SCHEMA`.
    """
    rows: list[dict[str, object]] = []
    pooled = per_simulation.with_columns(pl.lit("all").alias("benchmark"))
    data = pl.concat([per_simulation.select(pooled.columns), pooled], how="vertical")
    methods = sorted(data[key].unique().to_list())
    if len(methods) < 2:
        return pl.DataFrame(schema=COMPARISON_SCHEMA)
    for (protocol, benchmark, confidence), group in data.group_by(
        ["protocol", "benchmark", "confidence"], maintain_order=True
    ):
        values = {
            m: group.filter(pl.col(key) == m).sort("simulation")["f3"].to_numpy() for m in methods
        }
        for a, b in combinations(methods, 2):
            if values[a].size == 0 or values[b].size == 0:
                continue
            u, p = mann_whitney(values[a], values[b])
            d = cohens_d(values[a], values[b])
            rows.append(
                {
                    "protocol": protocol,
                    "benchmark": benchmark,
                    "confidence": confidence,
                    "method_a": a,
                    "method_b": b,
                    "n_a": int(values[a].size),
                    "n_b": int(values[b].size),
                    "mean_f3_a": float(values[a].mean()),
                    "mean_f3_b": float(values[b].mean()),
                    "u_statistic": u,
                    "p_value": p,
                    "significant": bool(p < ALPHA) if not math.isnan(p) else False,
                    "cohens_d": d,
                    "effect_size": effect_size_label(d),
                }
            )
    return pl.DataFrame(rows, schema=COMPARISON_SCHEMA).sort(
        by_protocol("benchmark", "confidence", "method_a", "method_b")
    )
