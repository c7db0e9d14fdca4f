"""The report's answer of several evaluations side by side (issue 35's closing note: v3 and v2).

    .venv/bin/python scripts/answer_side_by_side.py out/v3/independent/results \
        out/v3/self/results --names "independent driver" "self-monitoring"

Per method and evaluation, in adjacent rows: the headline level (as the report's answer chooses
it), F3 with its 95 % interval, the F3 margin over ``always_anomalous`` with its paired
interval, the window AUC-ROC against anomalous negatives per TTF with its interval, the cost
per frame (``bench_scorers.parquet`` in the results folder, when there) and the claims rule's
verdict at that level (:func:`workbench.report.claims.predictor_verdicts`: the margin's interval
above 0 and every AUC lower bound above 0.5). Every figure is the one the evaluation wrote and
the report prints (:func:`workbench.report.answer.answer_rows`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import polars as pl

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.io.tables import read_table
from workbench.report import answer
from workbench.report.claims import predictor_verdicts

TABLES = ("summary", "margins", "auc", "alarms", "operating_points")
COLUMNS = (
    "F3 % [95 % CI]",
    "ΔF3 vs always_anomalous, pp [95 % CI]",
    "AUC vs anomalous negatives [95 % CI]",
    "ms/frame (batch 1)",
)


def read_results(folder: Path) -> tuple[dict[str, pl.DataFrame], pl.DataFrame | None]:
    """The tables the answer reads (those present) and ``bench_scorers`` when there."""
    tables = {n: read_table(folder, n) for n in TABLES if (folder / f"{n}.parquet").is_file()}
    if "summary" not in tables:
        read_table(folder, "summary")  # raises, naming the folder and the tables it has
    bench = folder / "bench_scorers.parquet"
    return tables, pl.read_parquet(bench) if bench.is_file() else None


def answer_cells(tables: dict[str, pl.DataFrame], bench: pl.DataFrame | None) -> pl.DataFrame:
    """One row per method and reference: the answer's cells and the claims verdict."""
    _, rows = answer.answer_rows(tables, bench)
    shown = answer.answer_table(rows)
    verdicts = predictor_verdicts(tables) if "margins" in tables and "auc" in tables else None
    verdict = {}
    if verdicts is not None:
        verdict = dict(zip(verdicts["method"], verdicts["predictor"], strict=True))
    return shown.with_columns(
        pl.col("method")
        .replace_strict({m: "yes" if v else "no" for m, v in verdict.items()}, default="-")
        .alias("predictor")
    )


def side_by_side(evaluations: list[tuple[str, pl.DataFrame]]) -> list[str]:
    """Markdown: for each method (in the first evaluation's order, then the others' new ones),
    one row per evaluation that has it."""
    header = ["method", "evaluation", "kind", "level", *COLUMNS, "predictor (claims rule)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    methods = list(dict.fromkeys(m for _, cells in evaluations for m in cells["method"]))
    for method in methods:
        for name, cells in evaluations:
            hit = cells.filter(pl.col("method") == method)
            if hit.height == 0:
                continue
            r = hit.row(0, named=True)
            row = [f"`{method}`", name, r["kind"], f"{r['level']:g}", *(r[c] for c in COLUMNS)]
            lines.append("| " + " | ".join(map(str, [*row, r["predictor"]])) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, nargs="+")
    parser.add_argument("--names", nargs="+", help="one per results folder (default: its path)")
    args = parser.parse_args(argv)
    names = args.names or [str(p) for p in args.results]
    if len(names) != len(args.results):
        parser.error(f"--names: {len(names)} names for {len(args.results)} results folders")
    evaluations = [
        (name, answer_cells(*read_results(folder)))
        for name, folder in zip(names, args.results, strict=True)
    ]
    print("\n".join(side_by_side(evaluations)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
