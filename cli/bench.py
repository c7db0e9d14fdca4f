"""`workbench bench scorers [--quick] [--out DIR]`: the cost of every scorer (RQ4)."""

from __future__ import annotations

from pathlib import Path

import typer

from ._common import QUIET_OPTION, console, guarded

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
    quiet: bool = QUIET_OPTION,
) -> None:
    """Median ms/frame at batch 1 and 64, peak memory, model size, and the FLOP lower bound measured in the same run."""  # noqa: E501 - command help; typer keeps line breaks
    from dataclasses import replace

    from rich.table import Table

    from workbench.pipeline.bench import BenchScorersConfig, bench_scorers, online_speedup

    config = BenchScorersConfig.quick_config() if quick else BenchScorersConfig()
    if threads is not None:
        config = replace(config, threads=threads)
    if min_calls is not None:
        config = replace(config, min_calls=min_calls)
    result = bench_scorers(config, out, quiet=quiet)
    table = Table(title=f"scorer cost ({config.threads} threads, torch {result['torch'][0]})")
    table.add_column("case", no_wrap=True, min_width=10)
    for column in (
        "batch",
        "ms/frame",
        "bound ms",
        "ratio",
        "GFLOP/frame",
        "peak GFLOP/s",
        "peak RSS MB",
        "model MB",
    ):
        table.add_column(column, justify="right")
    for row in result.iter_rows(named=True):
        table.add_row(
            row["case"],
            str(row["batch"]),
            f"{row['ms_per_frame']:.2f}",
            f"{row['bound_ms_per_frame']:.2f}",
            f"{row['ratio_to_bound']:.2f}",
            f"{row['flop_per_frame'] / 1e9:.3f}",
            f"{row['matmul_peak_gflops']:.0f}",
            f"{row['peak_rss_mb']:.0f}",
            f"{row['model_mb']:.1f}",
        )
    console.print(table)
    speedup = online_speedup(result)
    if speedup is not None:
        console.print(f"DE5 at batch 1: fused is {speedup:.2f}x the loop over its 5 members")
    console.print(f"wrote {Path(out) / 'bench_scorers.parquet'}")


def register(app: typer.Typer) -> None:
    """Add the `bench` group to the app."""
    app.add_typer(bench_app, name="bench")
