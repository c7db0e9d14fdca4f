"""Markdown tables of the benchmark study per set of runs, per ramped run and per scorer
configuration, from an evaluation's Parquet tables (docs/results/tables.md).

    .venv/bin/python scripts/study_tables.py out/study/results [--confidence 0.999]

A run's set is its name up to the first ``-`` (``campaigns/benchmark.toml`` names its runs
``ramp-...``, ``fixed-...``, ``grip-...``, ``mutant-...``; ``campaigns/benchmark-v3.toml`` adds
``sensor-...``). Every table lists the sets and scorers the results hold, so v2 results print as
before. Tables:

- per set: each method at its best confidence level, counts pooled over the set's runs (micro),
  mean over TTF, both protocols;
- at one confidence level (``--confidence``, the paper's 0.999 by default): precision, recall
  and F3 of every scorer pooled over every anomalous run, for each TTF and their mean, both
  protocols (RQ1, RQ2 and RQ3 read from it);
- per ramped run: the condition's intensity at the first failure and at each method's first
  alarm (corrected protocol, best confidence);
- when some label carries a training seed (``de5_seed1``: study v3), each method's spread over
  its seeds at ``--confidence`` (``scripts/seed_spread.py``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import polars as pl

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from quoted_figures import study_rows
from seed_spread import TABLES as SEED_TABLES
from seed_spread import has_seeds, seed_spread_lines

from workbench.io.tables import read_table
from workbench.report import sections
from workbench.report import tables as rt


def run_set(simulation: str) -> str:
    """The set of a run: its name up to the first ``-``."""
    return simulation.split("-", 1)[0]


def markdown(df: pl.DataFrame) -> str:
    """A polars table as a Markdown table (empty cells for nulls)."""

    def cell(value: object) -> str:
        if value is None:
            return ""
        if isinstance(value, float):
            return f"{value:g}"
        return str(value)

    lines = ["| " + " | ".join(df.columns) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.iter_rows()]
    return "\n".join(lines)


def per_set(summary: pl.DataFrame, best: pl.DataFrame) -> pl.DataFrame:
    sims = summary.filter(pl.col("level") == "simulation").select("simulation").unique()
    groups = sims.with_columns(
        pl.col("simulation").map_elements(run_set, return_dtype=pl.String).alias("set")
    )
    return sections.grouped_table(summary, groups, best, "set")


def pooled_header(summary: pl.DataFrame) -> list[str]:
    """The header of quoted_figures' pooled rows: protocol, method, each TTF, mean."""
    ttfs = [f"TTF {t:g} s" for t in sorted(summary["ttf"].drop_nulls().unique().to_list())]
    columns = ["protocol", "method", *ttfs, "mean"]
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def per_ramped_run(tables: dict[str, pl.DataFrame], best: pl.DataFrame) -> pl.DataFrame:
    rows = sections.intensity_rows(tables["frames"], tables["windows"], tables["thresholds"], best)
    if rows.height == 0:
        return rows
    failure = rows.group_by("simulation", "condition").agg(
        pl.col("failure_intensity").first().round(2).alias("first failure")
    )
    alarms = rows.with_columns(pl.col("alarm_intensity").round(2)).pivot(
        on="method", index="simulation", values="alarm_intensity"
    )
    return failure.join(alarms, on="simulation").sort("simulation")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("--confidence", type=float, default=0.999)
    args = parser.parse_args(argv)
    names = ("summary", "frames", "windows", "thresholds")
    tables = {name: read_table(args.results, name) for name in names}
    summary = tables["summary"]
    best = rt.best_confidence(summary)
    out = [
        "# Benchmark study: tables",
        "",
        f"Written by `scripts/study_tables.py {args.results}` from the evaluation's tables.",
        "",
        "## Per set of runs",
        "",
        "Each method at its best confidence level (highest F3 over all runs, mean over TTF);"
        " the set's counts pooled (micro), mean over TTF; failures: onsets in the set's runs.",
        "",
        markdown(per_set(summary, best)),
        "",
        f"## Every anomalous run pooled at confidence {args.confidence:g}",
        "",
        "Precision / recall / F3 in percent (micro), for each TTF and their mean; - : undefined.",
        "",
        *pooled_header(summary),
        *study_rows(summary, args.confidence),
        "",
        "## Intensity at the first failure and at each method's first alarm (ramped runs)",
        "",
        "Corrected protocol, each method at its best confidence level; empty: no failure or no"
        " alarm in the run.",
        "",
        markdown(per_ramped_run(tables, best)),
        "",
    ]
    if has_seeds(summary["scorer"].unique().to_list()):
        seeds = {name: read_table(args.results, name) for name in SEED_TABLES}
        out += [
            f"## Spread over training seeds at confidence {args.confidence:g}",
            "",
            "Corrected protocol; labels grouped by method by stripping `_seed<K>`; intervals:"
            " the evaluation's 95 % cluster bootstrap; predictor: the claims rule at this level.",
            "",
            *seed_spread_lines(seeds, args.confidence),
            "",
        ]
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
