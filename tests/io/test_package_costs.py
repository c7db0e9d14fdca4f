"""The package's timing files (performance testing/*.dat) and `replicate --bench`."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.evaluation.test_icst2024 import write_layout
from workbench.errors import LogFormatError
from workbench.io.package_costs import COSTS_DIR, read_package_costs, read_profile
from workbench.pipeline.replicate import package_costs_beside

SCRIPT = "CMDLINE c:\\python.exe mcd_de_profiling.py"


def write_dat(folder: Path, name: str, samples: list[tuple[float, float]]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = [SCRIPT, *(f"MEM {mib:.6f} {t:.4f}" for mib, t in samples)]
    path = folder / f"{name}.dat"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_profile_gives_its_wall_time_and_peak_memory(tmp_path):
    path = write_dat(tmp_path, "DE5", [(1.5, 100.0), (900.0, 100.1), (750.0, 127.6)])
    assert read_profile(path) == {
        "script": "mcd_de_profiling.py",
        "seconds": pytest.approx(27.6),
        "peak_mib": 900.0,
        "samples": 3,
    }
    path.write_text(SCRIPT + "\nMEM 1.0 100.0\nFUNC x 1 2\n")
    with pytest.raises(LogFormatError, match=r"DE5\.dat: line 3: expected 'MEM"):
        read_profile(path)
    path.write_text(SCRIPT + "\nMEM 1.0 100.0\n")
    with pytest.raises(LogFormatError, match="at least two MEM samples, found 1"):
        read_profile(path)


def test_runs_are_named_by_method_size_and_variant(tmp_path):
    folder = tmp_path / COSTS_DIR
    for name in ("DE0", "DE50", "MCD_S128_m", "SelfOracle_cached", "ThirdEye", "notes"):
        write_dat(folder, name, [(1.0, 0.0), (2.0, 1.0)])
    costs = read_package_costs(tmp_path).sort("run")
    assert costs.select("run", "method", "size", "variant").rows() == [
        ("DE0", "deep_ensemble", 0, ""),
        ("DE50", "deep_ensemble", 50, ""),
        ("MCD_S128_m", "mc_dropout", 128, "m"),
        ("SelfOracle_cached", "selforacle", None, "cached"),
        ("ThirdEye", "thirdeye", None, ""),
    ]
    assert read_package_costs(tmp_path / "absent").height == 0


def test_bench_figures_sit_beside_the_run_of_the_same_scorer_and_size():
    costs = pl.DataFrame(
        {
            "run": ["DE5", "MCD_S32_m", "DE120"],
            "method": ["deep_ensemble", "mc_dropout", "deep_ensemble"],
            "size": [5, 32, 120],
        }
    )
    bench = pl.DataFrame(
        {
            "case": ["de5", "de5", "mcd_s32", "mcd_s32", "de5_fused"],
            "batch": [1, 64, 1, 64, 1],
            "ms_per_frame": [3.0, 2.0, 30.0, 20.0, 1.0],
            "peak_rss_mb": [400.0, 400.0, 500.0, 500.0, 300.0],
        }
    )
    out = package_costs_beside(costs, bench)
    assert out.select(
        "case", "bench_ms_batch1", "bench_ms_batch64", "bench_peak_rss_mb"
    ).rows() == [
        ("de5", 3.0, 2.0, 400.0),
        ("mcd_s32", 30.0, 20.0, 500.0),
        ("de120", None, None, None),
    ]


def test_replicate_writes_the_package_costs_beside_the_bench(tmp_path):
    root = write_layout(tmp_path / "pkg")
    write_dat(root / COSTS_DIR, "DE5", [(1.0, 0.0), (800.0, 12.5)])
    bench_dir = tmp_path / "bench"
    bench_dir.mkdir()
    pl.DataFrame(
        {"case": ["de5"], "batch": [1], "ms_per_frame": [4.2], "peak_rss_mb": [512.0]}
    ).write_parquet(bench_dir / "bench_scorers.parquet")
    out = tmp_path / "out"
    args = ["replicate", "icst2024", str(root), "--out", str(out), "--confidence", "0.95"]
    result = CliRunner().invoke(app, [*args, "--no-report", "--bench", str(bench_dir)])
    assert result.exit_code == 0, result.output
    assert "timing files" in result.output
    table = pl.read_parquet(out / "package_costs.parquet")
    assert table.select("run", "seconds", "peak_mib", "bench_ms_batch1").rows() == [
        ("DE5", 12.5, 800.0, 4.2)
    ]
    missing = CliRunner().invoke(app, [*args, "--no-report", "--bench", str(tmp_path)])
    assert missing.exit_code == 2 and "no bench_scorers.parquet" in missing.output
