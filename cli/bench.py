"""`workbench bench scorers [--quick] [--out DIR]`: the cost of every scorer (RQ4)."""

from __future__ import annotations

from pathlib import Path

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
    quiet: bool = QUIET_OPTION,
) -> None:
    """Median ms/frame at batch 1 and 64, peak memory, model size, and the roofline bound (FLOPs at the matmul rate or bytes at the copy bandwidth, the larger) measured in the same run."""  # noqa: E501 - command help; typer keeps line breaks
    from dataclasses import replace

    from rich.table import Table

    from workbench.benchmarking import BenchScorersConfig, fused_speedups, unit_ratios
    from workbench.pipeline.bench import bench_scorers

    config = BenchScorersConfig.quick_config() if quick else BenchScorersConfig()
    if threads is not None:
        config = replace(config, threads=threads)
    if min_calls is not None:
        config = replace(config, min_calls=min_calls)
    if case:
        config = replace(config, cases=config.only_cases(case))
    result = bench_scorers(config, out, quiet=quiet)
    ratios = unit_ratios(result)  # cost over one DAVE-2 pass (same run, batch, machine speed)
    table = Table(title=f"scorer cost ({config.threads} threads, torch {result['torch'][0]})")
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
    for case, batch, speedup in fused_speedups(result, config.selected_cases()):
        console.print(f"{case} at batch {batch}: {speedup:.2f}x the speed of the loop over members")
    console.print(f"wrote {Path(out) / 'bench_scorers.parquet'}")


def register(app: typer.Typer) -> None:
    """Add the `bench` group to the app."""
    app.add_typer(bench_app, name="bench")
