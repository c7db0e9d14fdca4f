"""The interleaved rounds of `workbench bench scorers`: budgets, spreads, the run comparison."""

from __future__ import annotations

import polars as pl
import pytest
from typer.testing import CliRunner

from workbench.benchmark_rounds import compare_runs, interleaved_rounds, timed
from workbench.benchmarking import BenchScorersConfig
from workbench.cli.main import app
from workbench.scoring import registered_bench_cases


def test_a_case_is_timed_until_both_its_calls_and_its_seconds_are_spent():
    now = [0.0]
    calls = []

    def clock():
        return now[0]

    def work():
        calls.append(1)
        now[0] += 0.3

    assert timed(work, clock, seconds=1.0, calls=2) == pytest.approx(0.3)
    assert len(calls) == 4  # 0.9 s after 3 calls is short of the second
    calls.clear()
    assert timed(work, clock, seconds=0.0, calls=5) == pytest.approx(0.3)
    assert len(calls) == 5


def test_every_case_has_one_ratio_per_round_and_its_spread():
    [case] = [c for c in registered_bench_cases(quick=True) if c.name == "de5_loop"]
    config = BenchScorersConfig(
        batch_sizes=(1, 2), min_calls=3, min_seconds=0.0, rounds=3, probe_seconds=0.0,
        threads=1, isolate=False, cases=(case,),
    )  # fmt: skip
    advanced = []
    rows = interleaved_rounds((case,), config, advanced.append)
    assert advanced == [1, 1, 1] and [r["batch"] for r in rows] == [1, 2]
    for row in rows:
        assert (row["rounds"], row["calls"]) == (3, 3)  # min_calls spread over the rounds
        spread = [row[k] for k in ("ratio_min", "ratio_q25", "ratio_to_bound", "ratio_q75")]
        assert spread == sorted(spread) and row["ratio_q75"] <= row["ratio_max"]
        assert row["ratio_min"] > 0 and row["best_ms_per_frame"] <= row["ms_per_frame"]
        assert row["bound_ms_per_frame"] == max(
            row["flop_bound_ms_per_frame"], row["memory_bound_ms_per_frame"]
        )


def test_every_round_builds_its_cases_anew(monkeypatch):
    # a build fixes where a case's tensors live for as long as it is kept: one build for all
    # rounds made the rounds one sample of that, not several
    import workbench.benchmarking as benchmarking

    built = []
    real = benchmarking.build_case
    monkeypatch.setattr(
        benchmarking, "build_case", lambda case, seed: built.append(case.name) or real(case, seed)
    )
    [case] = [c for c in registered_bench_cases(quick=True) if c.name == "de5_loop"]
    config = BenchScorersConfig(
        batch_sizes=(1,), min_calls=1, min_seconds=0.0, rounds=4, probe_seconds=0.0,
        threads=1, isolate=False, cases=(case,),
    )  # fmt: skip
    rows = interleaved_rounds((case,), config, lambda _: None)
    assert built == ["de5_loop"] * 4 and rows[0]["rounds"] == 4


def test_two_runs_are_compared_case_by_case():
    before = pl.DataFrame(
        {"case": ["a", "a", "b"], "batch": [1, 64, 1], "ratio_to_bound": [2.0, 1.0, 4.0]}
    )
    after = pl.DataFrame(
        {"case": ["b", "a", "a"], "batch": [1, 64, 1], "ratio_to_bound": [5.0, 1.1, 2.0]}
    )
    table = compare_runs(before, after, tolerance=0.15)
    assert table["case"].to_list() == ["a", "a", "b"]
    assert table["change"].to_list() == pytest.approx([0.0, 0.1, 0.25])
    assert table["within"].to_list() == [True, True, False]


def test_the_command_repeats_and_compares_with_an_earlier_run(tmp_path):
    first = tmp_path / "first"
    args = ["bench", "scorers", "--quick", "--case", "dave2", "-q"]
    result = CliRunner().invoke(app, [*args, "--repeat", "2", "--out", str(first)])
    assert result.exit_code == 0, result.output
    assert "run 2 against 1" in result.output and "of 2 within tolerance" in result.output
    runs = pl.read_parquet(first / "bench_scorers_runs.parquet")
    assert sorted(runs["run"].to_list()) == [1, 1, 2, 2]
    assert pl.read_parquet(first / "bench_scorers.parquet")["run"].to_list() == [2, 2]
    earlier = first / "bench_scorers.parquet"
    result = CliRunner().invoke(app, [*args, "--compare", str(earlier), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert f"this run against {earlier}" in result.output.replace("\n", "")
    assert not (tmp_path / "bench_scorers_runs.parquet").exists()


def test_a_missing_earlier_run_fails_before_the_bench(tmp_path):
    args = ["bench", "scorers", "--quick", "--case", "dave2", "-q", "--out", str(tmp_path)]
    result = CliRunner().invoke(app, [*args, "--compare", str(tmp_path / "none.parquet")])
    assert result.exit_code != 0 and "none" in result.output
    assert not (tmp_path / "bench_scorers.parquet").exists()


def test_two_written_runs_are_compared_and_a_change_beyond_the_tolerance_fails(tmp_path):
    rows = {"case": ["dave2", "de5"], "batch": [64, 64]}
    pl.DataFrame({**rows, "ratio_to_bound": [2.0, 3.0]}).write_parquet(tmp_path / "a.parquet")
    pl.DataFrame({**rows, "ratio_to_bound": [2.2, 3.0]}).write_parquet(tmp_path / "b.parquet")
    files = [str(tmp_path / "a.parquet"), str(tmp_path / "b.parquet")]
    result = CliRunner().invoke(app, ["bench", "compare", *files], terminal_width=200)
    assert result.exit_code == 0 and "+10.0%" in result.output, result.output
    assert "2 of 2 within tolerance" in result.output
    strict = CliRunner().invoke(app, ["bench", "compare", *files, "--tolerance", "0.05"])
    assert strict.exit_code == 1 and "1 of 2 within tolerance" in strict.output
