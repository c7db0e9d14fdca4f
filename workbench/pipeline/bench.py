"""`workbench bench scorers`: the cost of every scorer (the paper's RQ4), measured in one run and
written as ``OUT/bench_scorers.parquet``; the harness is :mod:`workbench.benchmarking`."""

from __future__ import annotations

import platform
from dataclasses import asdict
from pathlib import Path
from typing import Any

import polars as pl

from workbench import __version__
from workbench.benchmarking import BenchScorersConfig, measure_case, measure_isolated
from workbench.io.atomic import atomic_path


def bench_scorers(
    config: BenchScorersConfig, out_dir: str | Path, *, quiet: bool = True
) -> pl.DataFrame:
    """Run the benchmark and write ``OUT/bench_scorers.parquet``; returns the table."""
    import torch

    from workbench.progress import progress_bar

    cases = config.selected_cases()
    rows: list[dict[str, Any]] = []
    with progress_bar(len(cases), "bench scorers", quiet=quiet) as advance:
        for case in cases:
            rows.extend(
                measure_isolated(case, config) if config.isolate else measure_case(case, config)
            )
            advance(1)
    table = pl.DataFrame(rows).with_columns(
        pl.lit(config.threads).alias("threads"),
        pl.lit(torch.__version__).alias("torch"),
        pl.lit(platform.processor() or platform.machine()).alias("machine"),
        pl.lit(__version__).alias("workbench_version"),
        pl.lit(str(asdict(config)["quick"])).alias("quick"),
    )
    out = Path(out_dir) / "bench_scorers.parquet"
    with atomic_path(out) as tmp:
        table.write_parquet(tmp)
    return table
