"""Adding a scorer is its module plus one registry entry: the benchmark, the `score --scorer`
help, the shared tests and `workbench score` pick up a scorer registered in a test."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest
import typer
from typer.testing import CliRunner

from tests.factories import REPO
from tests.scoring.scoring_factories import random_weight_scorer
from tests.scoring.test_scoring_shared import check_module_shape, check_shared_behaviour, frames_of
from workbench.benchmarking import BenchScorersConfig
from workbench.io import read_frame_table
from workbench.pipeline.bench import bench_scorers
from workbench.pipeline.score import ScoreOptions, score_logs
from workbench.scoring import (
    REGISTRY,
    ScorerEntry,
    parse_scorer_spec,
    registered_bench_cases,
    scorer_help,
    scorer_names,
)

DUMMY = ScorerEntry("brightness", "mean brightness, a test scorer", "tests.scoring.dummy_scorer")


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(REGISTRY, DUMMY.name, DUMMY)
    return DUMMY


def test_a_registered_scorer_has_bench_cases_and_runs_in_the_bench(registered, tmp_path):
    assert "brightness" in [c.name for c in registered_bench_cases(quick=True)]
    assert "brightness" in [c.name for c in registered_bench_cases(quick=False)]
    config = BenchScorersConfig.quick_config()
    assert [c.name for c in config.selected_cases()][-1] == "brightness"  # registry order
    case = registered.bench_cases[0]
    table = bench_scorers(
        BenchScorersConfig(
            batch_sizes=(1,), min_calls=1, min_seconds=0.0, threads=1, isolate=False, cases=(case,)
        ),
        tmp_path,
    )
    row = table.row(0, named=True)
    assert (row["case"], row["scorer"], row["flop_per_frame"], row["model_mb"]) == (
        "brightness",
        "brightness",
        160 * 320 * 3,
        0.0,
    )


def test_a_registered_scorer_is_listed_in_the_score_help(registered):
    import workbench.cli.score

    assert "brightness (mean brightness, a test scorer)" in scorer_help()
    try:
        reloaded = importlib.reload(
            workbench.cli.score
        )  # the help is read from the registry at import
        app = typer.Typer()
        app.callback()(lambda: None)
        reloaded.register(app)
        result = CliRunner().invoke(app, ["score", "--help"], terminal_width=200)
    finally:
        REGISTRY.pop(DUMMY.name)
        importlib.reload(workbench.cli.score)
        REGISTRY[DUMMY.name] = DUMMY
    assert result.exit_code == 0, result.output
    assert "brightness" in result.output and "mean brightness" in result.output


def test_the_score_help_lists_every_registered_scorer():
    import workbench.cli.score

    assert scorer_help() == workbench.cli.score.SCORER_HELP
    for name in scorer_names():
        assert f"{name} (" in scorer_help()


def test_a_registered_scorer_runs_through_the_shared_tests_and_workbench_score(
    registered, tiny_log, tmp_path
):
    assert "brightness" in scorer_names()
    check_module_shape("brightness")
    check_shared_behaviour(lambda: random_weight_scorer("brightness"), frames_of(tiny_log))
    spec = parse_scorer_spec("brightness:scale=2")
    [result] = score_logs([tiny_log], [spec], ScoreOptions(out_dir=tmp_path / "out"))
    assert result.computed == ["brightness"]
    table = read_frame_table(result.output)
    assert table.scorers["brightness"]["config"] == {"scale": 2.0}
    assert table.df["score:brightness"].min() >= 0 and table.df["score:brightness"].max() <= 2


def test_listing_the_scorers_does_not_import_torch():
    code = "import sys, workbench.cli.score, workbench.scoring; print('torch' in sys.modules)"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO
    )
    assert done.stdout.strip() == "False"


def test_a_bench_case_of_another_config_class_is_refused(registered, monkeypatch):
    from workbench.errors import ConfigError
    from workbench.scoring.base import BenchCase
    from workbench.scoring.mc_dropout import MCDropoutConfig

    module = registered.implementation
    monkeypatch.setattr(module, "BENCH_CASES", (BenchCase("wrong", MCDropoutConfig()),))
    with pytest.raises(
        ConfigError, match="bench case wrong has a MCDropoutConfig, expected a BrightnessConfig"
    ):
        _ = registered.bench_cases


def test_two_bench_cases_of_one_row_name_are_refused(registered, monkeypatch):
    from workbench.errors import ConfigError
    from workbench.scoring.base import BenchCase

    module = registered.implementation
    monkeypatch.setattr(module, "BENCH_CASES", (BenchCase("de5", module.BrightnessConfig()),))
    with pytest.raises(ConfigError, match="bench cases with the same row name: de5"):
        registered_bench_cases(quick=False)
