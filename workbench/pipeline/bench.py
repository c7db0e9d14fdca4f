"""`workbench bench scorers`: the cost of every scorer (the paper's RQ4), measured in one run and
written as ``OUT/bench_scorers.parquet``; the harness is :mod:`workbench.benchmarking`."""

from __future__ import annotations

import platform
from dataclasses import asdict
from pathlib import Path

import polars as pl

from workbench import __version__
from workbench.benchmarking import BenchScorersConfig, _rss_mb, measure_isolated
from workbench.errors import ConfigError
from workbench.io.atomic import atomic_path


def bench_scorers(
    config: BenchScorersConfig, out_dir: str | Path, *, quiet: bool = True, repeat: int = 1
) -> pl.DataFrame:
    """Run the benchmark ``repeat`` times; returns every run's rows (column ``run``, from 1).

    Writes ``OUT/bench_scorers.parquet`` (the last run) and, with ``repeat`` > 1,
    ``OUT/bench_scorers_runs.parquet`` (all runs). Peak memory is measured once per case, in a
    fresh interpreter when ``config.isolate``."""
    import torch

    from workbench.benchmark_rounds import interleaved_rounds
    from workbench.progress import progress_bar

    if repeat < 1:
        raise ConfigError(f"bench: --repeat must be >= 1, got {repeat}")
    cases = config.selected_cases()
    memory: dict[str, dict[str, float]] = {}
    tables = []
    total = len(cases) + repeat * config.rounds
    with progress_bar(total, "bench scorers", quiet=quiet) as advance:
        for case in cases:
            memory[case.name] = measure_isolated(case, config) if config.isolate else {}
            advance(1)
        for run in range(1, repeat + 1):
            rows = interleaved_rounds(cases, config, advance)
            for row in rows:
                row.update(memory[row["case"]] or {"peak_rss_mb": _rss_mb(), "rss_before_mb": 0.0})
                row["run"] = run
            tables.append(pl.DataFrame(rows))
    table = pl.concat(tables).with_columns(
        pl.lit(config.threads).alias("threads"),
        pl.lit(config.clock).alias("clock"),
        pl.lit(torch.__version__).alias("torch"),
        pl.lit(platform.processor() or platform.machine()).alias("machine"),
        pl.lit(__version__).alias("workbench_version"),
        pl.lit(str(asdict(config)["quick"])).alias("quick"),
    )
    out = Path(out_dir)
    with atomic_path(out / "bench_scorers.parquet") as tmp:
        table.filter(pl.col("run") == repeat).write_parquet(tmp)
    if repeat > 1:
        with atomic_path(out / "bench_scorers_runs.parquet") as tmp:
            table.write_parquet(tmp)
    return table
