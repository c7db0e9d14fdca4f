"""`workbench bench scorers [--quick] [--out DIR]`: the cost of every scorer (RQ4)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from ._common import QUIET_OPTION, console, guarded, print_wide

bench_app = typer.Typer(
    help="Benchmarks whose figures the README and the issues quote.", no_args_is_help=True
)


@bench_app.command("scorers")
@guarded
def scorers(
    out: Path = typer.Option(
        Path("bench_out"), "--out", "-o", help="Folder of bench_scorers.parquet."
    ),
    quick: bool = typer.Option(
        False, "--quick", help="Small configurations, batch 1 and 8, few repeats, in-process (CI)."
    ),
    threads: int | None = typer.Option(
        None, "--threads", help="torch CPU threads (default 2, quick 1)."
    ),
    min_calls: int | None = typer.Option(
        None, "--min-calls", help="Timed calls per case and batch size, at least."
    ),
    case: list[str] | None = typer.Option(
        None, "--case", help="Only this case (repeatable: de5, de5_loop, mcd_s32, ...)."
    ),
    rounds: int | None = typer.Option(
        None, "--rounds", help="Interleaved rounds per run (default 5, quick 2)."
    ),
    repeat: int = typer.Option(
        1, "--repeat", help="Runs one after the other; prints each run's ratios against the last."
    ),
    compare: Path | None = typer.Option(
        None,
        "--compare",
        help="The bench_scorers.parquet of an earlier run: compare each ratio with it.",
    ),
    tolerance: float = typer.Option(
        0.15, "--tolerance", help="Largest relative change of a ratio that counts as the same."
    ),
    clock: str = typer.Option("cpu", "--clock", help="cpu (process CPU time) or wall."),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Median ms/frame at batch 1 and 64, peak memory, model size, and the roofline bound (FLOPs at the matmul rate or bytes at the copy bandwidth, the larger) measured in the same run."""  # noqa: E501 - command help; typer keeps line breaks
    from dataclasses import replace

    import polars as pl

    from workbench.benchmark_rounds import compare_runs
    from workbench.benchmarking import BenchScorersConfig, fused_speedups
    from workbench.io.tables import read_table
    from workbench.pipeline.bench import bench_scorers

    config = BenchScorersConfig.quick_config() if quick else BenchScorersConfig()
    if threads is not None:
        config = replace(config, threads=threads)
    if min_calls is not None:
        config = replace(config, min_calls=min_calls)
    if case:
        config = replace(config, cases=config.only_cases(case))
    config = replace(config, clock=clock, rounds=rounds or config.rounds)
    before = (
        read_table(compare.parent, compare.stem) if compare else None
    )  # fail before the long run
    runs = bench_scorers(config, out, quiet=quiet, repeat=repeat)
    result = runs.filter(pl.col("run") == repeat)
    _print_cost_table(result, config)
    for case, batch, speedup in fused_speedups(result, config.selected_cases()):
        console.print(f"{case} at batch {batch}: {speedup:.2f}x the speed of the loop over members")
    for run in range(2, repeat + 1):
        previous, this = (runs.filter(pl.col("run") == k) for k in (run - 1, run))
        _print_comparison(compare_runs(previous, this, tolerance), f"run {run} against {run - 1}")
    if before is not None:
        _print_comparison(compare_runs(before, result, tolerance), f"this run against {compare}")
    console.print(f"wrote {Path(out) / 'bench_scorers.parquet'}")


def _print_cost_table(result: Any, config: Any) -> None:
    """The table of one run: cost, bounds, the ratio with its spread, memory."""
    from rich.table import Table

    from workbench.benchmarking import unit_ratios

    ratios = unit_ratios(result)  # cost over one DAVE-2 pass (same run, batch, machine speed)
    title = f"scorer cost ({config.threads} threads, {config.clock} time, {config.rounds} rounds"
    table = Table(title=f"{title}, torch {result['torch'][0]})")
    table.add_column("case", no_wrap=True, min_width=10)
    columns = {
        "batch": lambda r: str(r["batch"]),
        "ms/frame": lambda r: f"{r['ms_per_frame']:.2f}",
        "x dave2": lambda r: (
            f"{ratios[r['case'], r['batch']]:.2f}" if (r["case"], r["batch"]) in ratios else "-"
        ),
        "FLOP bound ms": lambda r: f"{r['flop_bound_ms_per_frame']:.2f}",
        "memory bound ms": lambda r: f"{r['memory_bound_ms_per_frame']:.2f}",
        "binds": lambda r: r["binding"],
        "ratio": lambda r: f"{r['ratio_to_bound']:.2f}",
        "IQR": lambda r: f"{r['ratio_q25']:.2f}-{r['ratio_q75']:.2f}",
        "min-max": lambda r: f"{r['ratio_min']:.2f}-{r['ratio_max']:.2f}",
        "GFLOP/frame": lambda r: f"{r['flop_per_frame'] / 1e9:.3f}",
        "MB/frame": lambda r: f"{r['bytes_per_frame'] / 1e6:.2f}",
        "GFLOP/s": lambda r: f"{r['matmul_peak_gflops']:.0f}",
        "GB/s": lambda r: f"{r['memory_bandwidth_gbs']:.1f}",
        "peak RSS MB": lambda r: f"{r['peak_rss_mb']:.0f}",
        "model MB": lambda r: f"{r['model_mb']:.1f}",
    }
    for column in columns:
        table.add_column(column, justify="right")
    for row in result.iter_rows(named=True):
        table.add_row(row["case"], *(cell(row) for cell in columns.values()))
    print_wide(table)


@bench_app.command("compare")
@guarded
def compare_tables(
    before: Path = typer.Argument(..., help="bench_scorers.parquet of the earlier run."),
    after: Path = typer.Argument(..., help="bench_scorers.parquet of the later run."),
    tolerance: float = typer.Option(
        0.15, "--tolerance", help="Largest relative change of a ratio that counts as the same."
    ),
) -> None:
    """Each case's median ratio to the bound in two bench scorers runs, the change, and whether it is within the tolerance; exit 1 when one is not."""  # noqa: E501 - command help; typer keeps line breaks
    from workbench.benchmark_rounds import compare_runs
    from workbench.io.tables import read_table

    tables = [read_table(path.parent, path.stem) for path in (before, after)]
    comparison = compare_runs(*tables, tolerance)
    _print_comparison(comparison, f"{after} against {before}")
    if not comparison["within"].all():
        raise typer.Exit(1)


def _print_comparison(comparison: Any, title: str) -> None:
    """Each case's ratio in two runs, the change, and whether it is within the tolerance."""
    from rich.table import Table

    table = Table(title=title)
    for column in ("case", "batch", "ratio before", "ratio after", "change", "within"):
        table.add_column(column, justify="left" if column == "case" else "right")
    for r in comparison.iter_rows(named=True):
        cells = (r["case"], str(r["batch"]), f"{r['ratio_before']:.2f}", f"{r['ratio_after']:.2f}")
        table.add_row(*cells, f"{r['change']:+.1%}", "yes" if r["within"] else "NO")
    print_wide(table)
    outside = comparison.height - int(comparison["within"].sum())
    console.print(f"{title}: {comparison.height - outside} of {comparison.height} within tolerance")


def register(app: typer.Typer) -> None:
    """Add the `bench` group to the app."""
    app.add_typer(bench_app, name="bench")
