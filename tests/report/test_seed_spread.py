"""scripts/seed_spread.py: each method's spread over its training seeds, read from the intervals
and margins ``evaluate`` wrote."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import polars as pl
import pytest

from tests.report.study_factories import write_study
from workbench.io.tables import read_table

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location(
        "seed_spread", ROOT / "scripts" / "seed_spread.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["seed_spread"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def tables(tmp_path_factory, script):
    results = write_study(tmp_path_factory.mktemp("seeds") / "results")
    return {name: read_table(results, name) for name in script.TABLES}


def test_labels_group_by_stripping_the_seed_suffix(script):
    assert script.method_and_seed("de5_seed2") == ("de5", 2)
    assert script.method_and_seed("mcd_s8_seed10") == ("mcd_s8", 10)
    assert script.method_and_seed("mcd_s32_r0.1") == ("mcd_s32_r0.1", 0)
    assert script.method_and_seed("de5") == ("de5", 0)
    assert script.has_seeds(["de5", "laplace_seed1"]) and not script.has_seeds(["de5", "seed"])


def test_each_seed_row_carries_the_tables_figures_and_intervals(script, tables):
    rows, aucs = script.seed_rows(tables, confidence=0.999)
    assert rows.select("method", "seed").rows() == [("de5", 0), ("de5", 1), ("mcd_s32", 0)]
    seed1 = rows.filter(pl.col("label") == "de5_seed1").row(0, named=True)
    summary = tables["summary"].filter(
        (pl.col("scorer") == "de5_seed1") & (pl.col("protocol") == "corrected")
        & (pl.col("level") == "all") & (pl.col("averaging") == "micro")
        & pl.col("ttf").is_null() & (pl.col("confidence") == 0.999)
    ).row(0, named=True)  # fmt: skip
    assert (seed1["f3"], seed1["f3_ci_low"], seed1["f3_ci_high"]) == (
        summary["f3"], summary["f3_ci_low"], summary["f3_ci_high"]
    )  # fmt: skip
    assert seed1["f3_ci_low"] < seed1["f3_ci_high"] and seed1["predictor"]
    assert seed1["f3_margin"] == pytest.approx(seed1["f3"] - 0.625)  # always_anomalous: 62.5 %
    assert sorted(aucs.filter(pl.col("label") == "de5")["ttf"].to_list()) == [1.0, 2.0, 3.0]


def test_the_tables_print_per_seed_and_min_max(script, tables):
    rows, aucs = script.seed_rows(tables, confidence=0.999)
    lines = script.seed_spread_lines(tables, confidence=0.999)
    f3 = sorted(rows.filter(pl.col("method") == "de5")["f3"].to_list())
    de5 = next(line for line in lines if line.startswith("| de5 | 2 | "))
    assert de5.split(" | ")[2] == f"{f3[0] * 100:.1f}–{f3[1] * 100:.1f}"
    assert de5.endswith("| 2 of 2 |")
    assert next(line for line in lines if line.startswith("| mcd_s32 | 1 | ")).endswith("0 of 1 |")
    seed_row = next(line for line in lines if line.startswith("| de5 | 1 | `de5_seed1` | "))
    assert seed_row.count("[") == 5 and seed_row.endswith("| yes |")
    assert lines[-1] == "always_anomalous at 0.999: F3 62.5 [62.5, 62.5] %."


def test_several_benchmarks_without_a_pooled_row_give_no_auc(script, tables):
    auc = tables["auc"]
    two = pl.concat([auc, auc.with_columns(pl.lit("other").alias("benchmark"))])
    _, aucs = script.seed_rows({**tables, "auc": two}, confidence=0.999)
    assert aucs.height == 0
    pooled = pl.concat([two, auc.with_columns(pl.lit("all").alias("benchmark"))])
    _, aucs = script.seed_rows({**tables, "auc": pooled}, confidence=0.999)
    assert aucs.height == 3 * 3  # labels x TTFs, the pooled rows


def test_study_tables_add_the_seed_section_only_for_seeded_labels(tmp_path, script, capsys):
    from tests.report.study_factories import study_frames

    spec = importlib.util.spec_from_file_location(
        "study_tables", ROOT / "scripts" / "study_tables.py"
    )
    tables_script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables_script)
    seeded = write_study(tmp_path / "seeded", bootstrap=20)
    assert tables_script.main([str(seeded)]) == 0
    printed = capsys.readouterr().out
    assert "## Spread over training seeds at confidence 0.999" in printed
    assert "| de5 | 1 | `de5_seed1` | " in printed
    # v2-shaped results (no seed suffix): the section is not there
    frames = study_frames().drop("score:de5_seed1")
    assert tables_script.main([str(write_study(tmp_path / "v2", frames, bootstrap=0))]) == 0
    assert "training seeds" not in capsys.readouterr().out


def test_a_level_the_results_lack_is_an_error(script, tables, tmp_path, capsys):
    from workbench.errors import ConfigError

    with pytest.raises(ConfigError, match=r"confidence 0.9 \(the results have 0.95, 0.999\)"):
        script.seed_rows(tables, confidence=0.9)
    results = write_study(tmp_path / "r", bootstrap=0)
    assert script.main([str(results), "--confidence", "0.9"]) == 1
    assert "no corrected summary row at confidence 0.9" in capsys.readouterr().err
