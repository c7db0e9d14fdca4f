"""`workbench bench scorers --quick`: the table has every case, the bound and the ratio."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from workbench.cli.main import app
from workbench.scoring import registered_bench_cases
from workbench.scoring.cost import dave2_flops

QUICK_CASES = registered_bench_cases(quick=True)


@pytest.mark.slow
def test_quick_bench_writes_the_table(tmp_path):
    result = CliRunner().invoke(app, ["bench", "scorers", "--quick", "--out", str(tmp_path), "-q"])
    assert result.exit_code == 0, result.output
    table = pl.read_parquet(tmp_path / "bench_scorers.parquet")
    # the unit of cost (one DAVE-2 pass, not a scorer) first, then the registered scorers' cases
    assert table["case"].unique(maintain_order=True).to_list() == [
        "dave2",
        *(c.name for c in QUICK_CASES),
    ]
    assert sorted(table["batch"].unique().to_list()) == [1, 8]
    assert (table["ms_per_frame"] > 0).all() and (table["matmul_peak_gflops"] > 0).all()
    de5 = table.filter(pl.col("case") == "de5").row(0, named=True)
    assert de5["flop_per_frame"] == 5 * dave2_flops()
    assert de5["flop_bound_ms_per_frame"] == pytest.approx(
        de5["flop_per_frame"] / de5["matmul_peak_gflops"] / 1e6
    )
    assert de5["memory_bound_ms_per_frame"] == pytest.approx(
        de5["bytes_per_frame"] / de5["memory_bandwidth_gbs"] / 1e6
    )
    # the roofline: the larger of the two bounds, and the table says which one
    for row in table.iter_rows(named=True):
        flop, memory = row["flop_bound_ms_per_frame"], row["memory_bound_ms_per_frame"]
        assert row["bound_ms_per_frame"] == max(flop, memory)
        assert row["binding"] == ("memory" if memory > flop else "flop")
    assert de5["best_ms_per_frame"] <= de5["ms_per_frame"] and de5["ratio_to_bound"] > 0
    assert 7.0 < de5["model_mb"] < 8.5  # 5 x 386,619 fp32 parameters
    # bytes per frame: the weights once per call, plus the frame and the layer outputs
    de5_b8 = table.filter((pl.col("case") == "de5") & (pl.col("batch") == 8)).row(0, named=True)
    per_call = de5["bytes_per_frame"] - de5_b8["bytes_per_frame"]
    assert per_call == pytest.approx(de5["model_mb"] * 1e6 * (1 - 1 / 8))
    assert de5_b8["bytes_per_frame"] > 160 * 320 * 3  # at least the camera frame
    assert "the speed of the loop" in result.output and "de5_loop" in result.output


def test_layer_output_bytes_counts_every_weighted_layer_once(tmp_path):
    from workbench.benchmarking import layer_output_bytes
    from workbench.scoring.deep_ensemble import DeepEnsembleConfig, DeepEnsembleScorer
    from workbench.scoring.selforacle import SelfOracleScorer, SelfOracleScorerConfig

    frames = np.zeros((1, 160, 320, 3), np.uint8)
    config = DeepEnsembleConfig(members=2, fused=False)
    loop = DeepEnsembleScorer.with_random_weights(config)
    # DAVE-2 layer outputs per frame: 24x38x78, 36x17x37, 48x7x17, 64x5x15, 64x3x13, 100, 50, 10, 1
    per_member = 24 * 38 * 78 + 36 * 17 * 37 + 48 * 7 * 17 + 64 * 5 * 15 + 64 * 3 * 13 + 161
    assert layer_output_bytes(loop, frames) == 2 * 4 * per_member
    vae = SelfOracleScorer.with_random_weights(SelfOracleScorerConfig())
    assert layer_output_bytes(vae, frames) > 4 * 38_400  # at least the reconstruction


def test_flop_counts_of_dave2():
    # 55.7 MFLOP per frame (PERFORMANCE-NOTES), conv2 the largest layer
    assert dave2_flops() == pytest.approx(55.66e6, rel=1e-3)
    assert dave2_flops(skip=("conv1",)) == pytest.approx(55.66e6 - 10.67e6, rel=1e-3)


def test_an_isolated_case_runs_in_a_fresh_interpreter(tmp_path):
    from workbench.benchmarking import BenchScorersConfig
    from workbench.pipeline.bench import bench_scorers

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


def test_the_onnxruntime_case_is_timed_against_the_loop_on_the_same_traffic(tmp_path):
    from workbench.benchmarking import BenchScorersConfig
    from workbench.pipeline.bench import bench_scorers

    full = {case.name: case for case in registered_bench_cases()}
    assert "de5_onnx" not in {case.name for case in QUICK_CASES}  # the export is not for CI
    chosen = (full["de5_loop"], full["de5_onnx"])
    assert chosen[1].baseline == "de5_loop" and chosen[1].config.engine == "onnxruntime"
    config = BenchScorersConfig(
        batch_sizes=(1,), min_calls=1, min_seconds=0.0, rounds=1, probe_seconds=0.0,
        threads=1, isolate=False, cases=chosen,
    )  # fmt: skip
    rows = {row["case"]: row for row in bench_scorers(config, tmp_path).iter_rows(named=True)}
    loop, onnx = rows["de5_loop"], rows["de5_onnx"]
    assert onnx["flop_per_frame"] == loop["flop_per_frame"] == 5 * dave2_flops()
    # the layer outputs are counted on the same members in torch: onnxruntime's are the same
    assert onnx["bytes_per_frame"] == loop["bytes_per_frame"] > 160 * 320 * 3
    assert onnx["fused"] is False and onnx["ms_per_frame"] > 0


def test_cases_can_be_chosen_by_name():
    from workbench.benchmarking import BenchScorersConfig
    from workbench.errors import ConfigError

    config = BenchScorersConfig.quick_config()
    assert [c.name for c in config.only_cases(["de5_loop", "de5"])] == ["de5", "de5_loop"]
    with pytest.raises(ConfigError, match="no case de7"):
        config.only_cases(["de7"])


def test_a_speedup_is_over_the_baseline_the_case_names_whatever_the_names():
    import polars as pl

    from workbench.benchmarking import fused_speedups
    from workbench.scoring.base import BenchCase

    cases = [BenchCase("fast", None, baseline="slow"), BenchCase("slow", None)]
    table = pl.DataFrame(
        {"case": ["fast", "slow", "fast", "other_loop"], "batch": [1, 1, 8, 8],
         "ms_per_frame": [2.0, 6.0, 1.0, 4.0]}
    )  # fmt: skip
    # batch 8 has no 'slow' row; a '_loop' name is nothing without the field
    assert fused_speedups(table, cases) == [("fast", 1, 3.0)]
    assert fused_speedups(table, [BenchCase("fast", None), cases[1]]) == []
