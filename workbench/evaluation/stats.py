"""Statistical comparison of methods over independent units (PROTOCOL.md, "Uncertainty and
tests").

The unit is a simulation: its F3 averaged over the TTFs (per-simulation rows of the summary,
``ttf`` null), at each confidence level, both methods at the same level. Simulations where F3
is undefined (no detectable failure, PROTOCOL.md "Aggregation") are left out. One row per
(protocol, benchmark, test, confidence, pair of methods), ``benchmark == "all"`` pooling every
simulation:

- ``wilcoxon``: two-sided paired Wilcoxon signed-rank test over the simulations (when both
  methods are defined on the same simulations; n = those simulations);
- ``sign_flip``: a sign-flip permutation test of the mean paired difference over condition
  families (each family's mean difference is one unit; n = families), for the same samples;
- ``mann_whitney``: two-sided Mann-Whitney U, only where the two samples are not paired (the
  methods are defined on different simulations).

``p_holm``: Holm's step-down adjustment within each (protocol, test, benchmark) family;
``significant``: ``p_holm < 0.05``. Effect size: Vargha-Delaney ``a12`` of method_a over
method_b with its magnitude (``a12_magnitude``, also in ``effect_size``); ``cohens_d`` is kept
beside it (bounded, zero-inflated F3 makes d a poor guide, so it labels nothing).
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np
import polars as pl

from workbench.evaluation.inference import a12, a12_magnitude, holm, sign_flip_test
from workbench.evaluation.protocols import by_protocol

ALPHA = 0.05

MANN_WHITNEY = "mann_whitney"
WILCOXON = "wilcoxon"
SIGN_FLIP = "sign_flip"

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
    "unit": pl.String(),
    "p_holm": pl.Float64(),
    "a12": pl.Float64(),
    "a12_magnitude": pl.String(),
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
    """Two-sided Wilcoxon signed-rank test of the pairs ``(a_i, b_i)``, zero differences
    dropped; (statistic, p-value). p = 1 when every difference is zero, NaN without pairs.

    scipy's defaults, except that with tied or zero differences the normal approximation
    (with its tie correction) is asked for: scipy would run a permutation test there, 0.4 s a
    call, many times per evaluation; the sign-flip test is the permutation test of the table.
    """
    from scipy.stats import wilcoxon

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size == 0:
        return float("nan"), float("nan")
    if np.all(a == b):
        return 0.0, 1.0
    result = wilcoxon(a, b, method=_wilcoxon_method(a, b))
    return float(result.statistic), float(result.pvalue)


def _wilcoxon_method(a: np.ndarray, b: np.ndarray) -> str | None:
    """The scipy method :func:`wilcoxon_signed_rank` asks for, None where it answers itself."""
    if a.size == 0 or np.all(a == b):
        return None
    d = a - b
    nonzero = np.abs(d[d != 0])
    tied = nonzero.size < d.size or np.unique(nonzero).size < nonzero.size
    return "approx" if tied else "auto"


def wilcoxon_many(pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[float, float]]:
    """:func:`wilcoxon_signed_rank` of each pair, the pairs of one size and one scipy method
    tested in one scipy call: its arithmetic is row by row (zero differences are set aside per
    row, ``auto`` is the exact test only where no row has a tie or zero, and such rows are all
    ``auto`` rows), so each row gets the value of its own call (scipy's per-call overhead was
    most of the comparisons' time)."""
    from scipy.stats import wilcoxon

    out: list[tuple[float, float] | None] = [None] * len(pairs)
    batches: dict[tuple[int, str], list[int]] = {}
    arrays = [(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)) for a, b in pairs]
    for i, (a, b) in enumerate(arrays):
        method = _wilcoxon_method(a, b)
        if method is None:
            out[i] = wilcoxon_signed_rank(a, b)
        else:
            batches.setdefault((a.size, method), []).append(i)
    for (_, method), rows in batches.items():
        x = np.stack([arrays[i][0] for i in rows])
        y = np.stack([arrays[i][1] for i in rows])
        result = wilcoxon(x, y, method=method, axis=1)
        for i, w, p in zip(rows, result.statistic, result.pvalue, strict=True):
            out[i] = (float(w), float(p))
    return out  # type: ignore[return-value]


def _row(
    keys: dict[str, object],
    a: np.ndarray,
    b: np.ndarray,
    result: tuple[float, float],
    units: tuple[str, int],
) -> dict[str, object]:
    """One test row: ``result`` (statistic, p) over ``units`` (name, count); the effect sizes
    and means over the per-simulation samples ``a`` and ``b``."""
    effect = a12(a, b)
    unit, n = units
    return {
        **keys,
        "n_a": n if unit != "simulation" else int(a.size),
        "n_b": n if unit != "simulation" else int(b.size),
        "mean_f3_a": float(a.mean()),
        "mean_f3_b": float(b.mean()),
        "statistic": result[0],
        "p_value": result[1],
        "cohens_d": cohens_d(a, b),
        "effect_size": a12_magnitude(effect),
        "unit": unit,
        "a12": effect,
        "a12_magnitude": a12_magnitude(effect),
    }


def _with_all(rows: pl.DataFrame) -> pl.DataFrame:
    """``rows`` and a copy of them with ``benchmark == "all"`` (every simulation pooled)."""
    return pl.concat([rows, rows.with_columns(pl.lit("all").alias("benchmark"))])


def _per_simulation(summary: pl.DataFrame, key: str) -> pl.DataFrame:
    """Per-simulation F3 averaged over the TTFs, where defined."""
    keep = ["protocol", key, "benchmark", "confidence", "simulation", "f3"]
    rows = summary.filter(
        (pl.col("level") == "simulation") & pl.col("ttf").is_null() & pl.col("f3").is_not_null()
    )
    return rows.select([c for c in keep if c in rows.columns])


def _family_differences(
    sims: np.ndarray, x: np.ndarray, y: np.ndarray, clusters: pl.DataFrame
) -> np.ndarray:
    """The mean paired difference of each family (sorted by family; a simulation outside
    ``clusters`` is its own family). Without clusters that is ``x - y`` itself."""
    if clusters.height == 0:
        return x - y  # one simulation a family, in simulation order: the mean of one value
    return (
        pl.DataFrame({"simulation": sims, "f3": x, "f3_b": y})
        .join(clusters, on="simulation", how="left")
        .with_columns(pl.coalesce("cluster", "simulation").alias("cluster"))
        .group_by("cluster")
        .agg((pl.col("f3") - pl.col("f3_b")).mean().alias("d"))
        .sort("cluster")["d"]
        .to_numpy()
    )


def _paired_rows(
    keys: dict[str, object],
    sample: tuple[np.ndarray, np.ndarray, np.ndarray],
    wilcoxon: tuple[float, float],
    clusters: pl.DataFrame,
    unit: str,
) -> list[dict[str, object]]:
    """The paired tests (Wilcoxon, sign flip) of one pair on the same ``sample`` (simulations
    sorted, F3 of either method)."""
    sims, x, y = sample
    per_family = _family_differences(sims, x, y, clusters)
    flips = sign_flip_test(per_family)
    return [
        _row({**keys, "test": WILCOXON}, x, y, wilcoxon, ("simulation", 0)),
        _row({**keys, "test": SIGN_FLIP}, x, y, flips, (unit, per_family.size)),
    ]


def _pairs(per_sim: pl.DataFrame, key: str) -> list[tuple[dict[str, object], tuple, tuple]]:
    """Every (keys, (simulations, F3) of method a, the same of method b) to compare, each
    method's sample sorted by simulation."""
    out = []
    for (protocol, benchmark, confidence), group in _with_all(per_sim).group_by(
        ["protocol", "benchmark", "confidence"], maintain_order=True
    ):
        # each method's sample split once per group
        samples = {
            part[key][0]: (part["simulation"].to_numpy(), part["f3"].to_numpy())
            for part in group.sort("simulation").partition_by(key, maintain_order=True)
        }
        for a, b in combinations(sorted(samples), 2):
            keys = {
                "protocol": protocol,
                "benchmark": benchmark,
                "confidence": confidence,
                "confidence_a": confidence,
                "confidence_b": confidence,
                "method_a": a,
                "method_b": b,
            }
            out.append((keys, samples[a], samples[b]))
    return out


def _test_rows(
    per_sim: pl.DataFrame, key: str, clusters: pl.DataFrame, unit: str
) -> list[dict[str, object]]:
    """The rows of every pair, in pair order: paired tests on the same simulations, else
    Mann-Whitney; each test's scipy calls batched over the pairs."""
    pairs = _pairs(per_sim, key)
    same = [a[0].size == b[0].size and np.array_equal(a[0], b[0]) for _, a, b in pairs]
    tested = [(a[1], b[1]) for (_, a, b), s in zip(pairs, same, strict=True) if s]
    untested = [(a[1], b[1]) for (_, a, b), s in zip(pairs, same, strict=True) if not s]
    paired, unpaired = iter(wilcoxon_many(tested)), iter(mann_whitney_many(untested))
    rows: list[dict[str, object]] = []
    for (keys, (sims, x), (_, y)), s in zip(pairs, same, strict=True):
        if s:
            rows += _paired_rows(keys, (sims, x, y), next(paired), clusters, unit)
        else:
            test = {**keys, "test": MANN_WHITNEY}
            rows.append(_row(test, x, y, next(unpaired), ("simulation", 0)))
    return rows


def with_holm(table: pl.DataFrame, family: list[str]) -> pl.DataFrame:
    """``p_holm`` (Holm within each ``family`` of rows) and ``significant`` (``p_holm <
    ALPHA``) of a table with ``p_value``."""
    indexed = table.with_row_index("_row")
    adjusted = [
        pl.DataFrame(
            {"_row": part["_row"], "p_holm": holm(part["p_value"].fill_null(np.nan).to_numpy())}
        )
        for part in indexed.partition_by(family, maintain_order=True)
    ]
    if not adjusted:
        return table.with_columns(pl.lit(None, dtype=pl.Float64).alias("p_holm"))
    joined = indexed.drop("p_holm", strict=False).join(pl.concat(adjusted), on="_row")
    p_holm = pl.col("p_holm").fill_nan(None)
    return (
        joined.sort("_row")
        .drop("_row")
        .with_columns(p_holm, (p_holm < ALPHA).fill_null(False).alias("significant"))
    )


def compare_methods(
    summary: pl.DataFrame,
    key: str = "scorer",
    *,
    clusters: pl.DataFrame | None = None,
    unit: str = "family",
) -> pl.DataFrame:
    """Pairwise comparison of methods over per-simulation F3 (the module docstring).

    Args:
        summary: a ``summary`` table (its per-simulation rows), with a ``key`` column.
        key: the column that names a method (``scorer``, or ``model`` for replicated results).
        clusters: ``simulation``, ``cluster``: the units of the sign-flip test
            (:func:`workbench.evaluation.uncertainty.simulation_clusters`); each simulation its
            own unit when absent.
        unit: what a cluster is (``family``, ``simulation``), written in the ``unit`` column.

    Returns:
        One row per (protocol, benchmark, test, confidence, pair of methods); ``benchmark ==
        "all"`` pools every simulation. Columns: :data:`COMPARISON_SCHEMA`.
    """
    per_sim = _per_simulation(summary, key)
    if per_sim.height == 0 or per_sim[key].n_unique() < 2:
        return pl.DataFrame(schema=COMPARISON_SCHEMA)
    if clusters is None:
        clusters = pl.DataFrame(schema={"simulation": pl.String, "cluster": pl.String})
        unit = "simulation"
    # the sign-flip tests are hundreds of small matrix-vector products: OpenBLAS's threads
    # cost 5x the CPU of one thread there and give the same values (each output is one row's
    # dot product, computed by the same kernel whichever thread runs it)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api="blas"):
        rows = _test_rows(per_sim, key, clusters.select("simulation", "cluster"), unit)
    table = pl.DataFrame(rows, schema={k: v for k, v in COMPARISON_SCHEMA.items() if k in rows[0]})
    return (
        with_holm(table, ["protocol", "test", "benchmark"])
        .select(list(COMPARISON_SCHEMA))
        .cast(COMPARISON_SCHEMA)
        .sort(by_protocol("benchmark", "test", "confidence", "method_a", "method_b"))
    )
