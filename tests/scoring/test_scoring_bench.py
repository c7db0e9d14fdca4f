"""`workbench bench scorers --quick`: the table has every case, the bound and the ratio."""

from __future__ import annotations

import polars as pl
import pytest
from typer.testing import CliRunner

from cli.main import app
from workbench.scoring import registered_bench_cases
from workbench.scoring.cost import dave2_flops

QUICK_CASES = registered_bench_cases(quick=True)


@pytest.mark.slow
def test_quick_bench_writes_the_table(tmp_path):
    result = CliRunner().invoke(app, ["bench", "scorers", "--quick", "--out", str(tmp_path), "-q"])
    assert result.exit_code == 0, result.output
    table = pl.read_parquet(tmp_path / "bench_scorers.parquet")
    assert table["case"].unique(maintain_order=True).to_list() == [c.name for c in QUICK_CASES]
    assert sorted(table["batch"].unique().to_list()) == [1, 8]
    assert (table["ms_per_frame"] > 0).all() and (table["matmul_peak_gflops"] > 0).all()
    de5 = table.filter(pl.col("case") == "de5").row(0, named=True)
    assert de5["flop_per_frame"] == 5 * dave2_flops()
    assert de5["bound_ms_per_frame"] == pytest.approx(
        de5["flop_per_frame"] / de5["matmul_peak_gflops"] / 1e6
    )
    assert de5["best_ms_per_frame"] <= de5["ms_per_frame"] and de5["ratio_to_bound"] > 0
    assert 7.0 < de5["model_mb"] < 8.5  # 5 x 386,619 fp32 parameters
    assert "fused is" in result.output and "de5_loop" in result.output


def test_flop_counts_of_dave2():
    # 55.7 MFLOP per frame (PERFORMANCE-NOTES), conv2 the largest layer
    assert dave2_flops() == pytest.approx(55.66e6, rel=1e-3)
    assert dave2_flops(skip=("conv1",)) == pytest.approx(55.66e6 - 10.67e6, rel=1e-3)


def test_an_isolated_case_runs_in_a_fresh_interpreter(tmp_path):
    from workbench.pipeline.bench import BenchScorersConfig, bench_scorers

    [case] = [c for c in QUICK_CASES if c.name == "de5_loop"]
    config = BenchScorersConfig(
        batch_sizes=(1,), min_calls=1, min_seconds=0.0, threads=1, isolate=True, cases=(case,)
    )
    row = bench_scorers(config, tmp_path).row(0, named=True)
    assert (row["case"], row["scorer"], row["size"], row["fused"]) == (
        "de5_loop",
        "deep_ensemble",
        5,
        False,
    )
    assert (
        row["flop_per_frame"] == 5 * dave2_flops()
        and row["peak_rss_mb"] >= row["rss_before_mb"] > 0
    )
