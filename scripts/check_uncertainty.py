"""Check a results folder's intervals and tests against their own tables (issue 26).

Usage: .venv/bin/python scripts/check_uncertainty.py RESULTS_DIR [--scorer de5]

Prints: how many of the scorer's pooled F3 values lie in their interval and how many intervals
have a positive width; whether Holm's adjustment holds on the comparisons' own p-values
(recomputed within each (protocol, test, benchmark)); whether every ``a12`` matches a
recomputation from the summary's per-simulation rows; the largest ``n_a``/``n_b`` against the
number of anomalous simulations.
"""

from __future__ import annotations

import argparse

import numpy as np
import polars as pl

from workbench.evaluation.inference import a12, holm
from workbench.io.tables import read_table


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("results")
    parser.add_argument("--scorer", default="de5")
    args = parser.parse_args()
    summary = read_table(args.results, "summary")
    comparisons = read_table(args.results, "comparisons")
    pooled = summary.filter(
        (pl.col("scorer") == args.scorer)
        & (pl.col("level") != "simulation")
        & pl.col("f3").is_not_null()
    )
    inside = (pooled["f3_ci_low"] <= pooled["f3"] + 1e-12) & (
        pooled["f3"] <= pooled["f3_ci_high"] + 1e-12
    )
    wide = (pooled["f3_ci_high"] - pooled["f3_ci_low"]) > 0
    print(f"{args.scorer}: {int(inside.sum())} of {pooled.height} pooled F3 in their interval,")
    print(f"  {int(wide.sum())} intervals of positive width")
    worst = 0.0
    for part in comparisons.partition_by(["protocol", "test", "benchmark"]):
        expected = holm(part["p_value"].fill_null(np.nan).to_numpy())
        worst = max(worst, float(np.nanmax(np.abs(expected - part["p_holm"].to_numpy()))))
    print(f"Holm: largest difference from a recomputation {worst:.1e} ({comparisons.height} rows)")
    per_sim = summary.filter(
        (pl.col("level") == "simulation") & pl.col("ttf").is_null() & pl.col("f3").is_not_null()
    )
    off = 0
    for r in comparisons.iter_rows(named=True):
        rows = per_sim.filter(
            (pl.col("protocol") == r["protocol"]) & (pl.col("confidence") == r["confidence"])
        )
        if r["benchmark"] != "all":
            rows = rows.filter(pl.col("benchmark") == r["benchmark"])
        a = rows.filter(pl.col("scorer") == r["method_a"])["f3"].to_numpy()
        b = rows.filter(pl.col("scorer") == r["method_b"])["f3"].to_numpy()
        off += not np.isclose(a12(a, b), r["a12"])
    print(f"A12: {comparisons.height - off} of {comparisons.height} rows match the summary")
    n_sims = summary.filter(pl.col("level") == "simulation")["simulation"].n_unique()
    largest = max(comparisons["n_a"].max() or 0, comparisons["n_b"].max() or 0)
    print(f"n_a/n_b: largest {largest}, anomalous simulations {n_sims}")


if __name__ == "__main__":
    main()
