"""A results folder is replaced as a set: an interrupted write leaves the previous run whole,
and `report` refuses a folder whose tables come from different runs."""

from __future__ import annotations

import shutil

import polars as pl
import pytest
from typer.testing import CliRunner

from workbench.cli.main import app
from workbench.errors import LogFormatError
from workbench.io.tables import read_run, read_table, write_results

runner = CliRunner()


def _tables(value: int) -> dict[str, pl.DataFrame]:
    return {name: pl.DataFrame({"x": [value]}) for name in ("frames", "summary", "thresholds")}


def test_an_interrupted_write_leaves_the_previous_run_whole(tmp_path, monkeypatch):
    out = tmp_path / "results"
    write_results(out, _tables(1), {"command": "evaluate", "n": 1})
    calls = {"n": 0}
    original = pl.DataFrame.write_parquet

    def killed_after_the_first_table(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt  # what a Ctrl-C or a kill between two tables does
        return original(self, *args, **kwargs)

    monkeypatch.setattr(pl.DataFrame, "write_parquet", killed_after_the_first_table)
    with pytest.raises(KeyboardInterrupt):
        write_results(out, _tables(2), {"command": "evaluate", "n": 2})
    monkeypatch.undo()
    assert read_run(out)["n"] == 1
    assert {name: read_table(out, name)["x"][0] for name in _tables(0)} == {
        "frames": 1,
        "summary": 1,
        "thresholds": 1,
    }
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # no staging folder left


def test_tables_of_an_earlier_run_are_not_kept_beside_a_new_one(tmp_path):
    out = tmp_path / "results"
    write_results(out, {**_tables(1), "conformance": pl.DataFrame({"x": [1]})}, {"n": 1})
    write_results(out, _tables(2), {"n": 2})
    assert not (out / "conformance.parquet").exists()
    assert sorted(read_run(out)["tables"]) == ["frames", "summary", "thresholds"]


def test_a_table_of_another_run_is_refused(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    write_results(first, _tables(1), {"n": 1})
    write_results(second, _tables(2), {"n": 2})
    shutil.copy(second / "summary.parquet", first / "summary.parquet")
    with pytest.raises(LogFormatError, match="summary.parquet .*another run"):
        read_table(first, "summary")
    assert read_table(first, "frames")["x"][0] == 1


def test_report_refuses_a_folder_of_two_runs(tmp_path, results_folder_of_two_runs):
    result = runner.invoke(app, ["report", str(results_folder_of_two_runs), "-q"])
    assert result.exit_code == 1, result.output
    assert "another run" in result.output and "evaluate again" in result.output
    assert not (results_folder_of_two_runs / "report.html").exists()


def test_report_refuses_a_folder_without_its_commit_mark(tmp_path):
    out = tmp_path / "results"
    write_results(out, _tables(1), {"n": 1})
    (out / "run.json").unlink()  # what a kill between the renames leaves
    with pytest.raises(LogFormatError, match="no run.json"):
        read_table(out, "summary")


@pytest.fixture
def results_folder_of_two_runs(tmp_path):
    """Two real evaluations into two folders, one table of the second copied into the first."""
    from tests.evaluation.test_evaluate_cli import _logs

    logs = _logs(tmp_path)
    for name, confidence in (("r1", "0.95,0.99"), ("r2", "0.9,0.95")):
        args = ["evaluate", *map(str, logs), "--out", str(tmp_path / name), "-q"]
        done = runner.invoke(app, [*args, "--confidence", confidence])
        assert done.exit_code == 0, done.output
    shutil.copy(tmp_path / "r2" / "summary.parquet", tmp_path / "r1" / "summary.parquet")
    return tmp_path / "r1"
