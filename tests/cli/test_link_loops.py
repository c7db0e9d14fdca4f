"""N25 (issue #33): a symbolic link that leads back to itself is named as such, not as a missing
file (``Path.exists`` is False for both) nor as the bare ``RuntimeError`` of ``Path.resolve``."""

from __future__ import annotations

import os

import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.evaluation.test_evaluate_cli import _logs

runner = CliRunner()


@pytest.fixture
def loops(tmp_path):
    """``a.mcap -> b.mcap -> a.mcap`` and a folder ``self -> self``."""
    os.symlink("b.mcap", tmp_path / "a.mcap")
    os.symlink("a.mcap", tmp_path / "b.mcap")
    os.symlink("self", tmp_path / "self")
    return tmp_path


def said(result) -> str:
    return " ".join(result.output.split())


@pytest.mark.parametrize(
    "args",
    [
        ["info", "{d}/a.mcap"],
        ["evaluate", "{d}/a.mcap", "--out", "{d}/r"],
        ["view", "{d}/a.mcap", "--save", "{d}/v.rrd"],
        ["ingest", "udacity", "{d}/self", "--out", "{d}/i.mcap"],
        ["replicate", "icst2024", "{d}/self", "--out", "{d}/r"],
        ["simulate", "campaign", "{d}/a.mcap", "--out", "{d}/c"],
        ["report", "{d}/self"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_an_input_through_a_link_loop_is_named_a_symbolic_link_loop(loops, args):
    result = runner.invoke(app, [a.format(d=loops) for a in args] + ["-q"] * (args[0] != "info"))
    assert result.exit_code in (1, 2), result.output
    assert "symbolic link loop" in said(result) and "fix or remove the link" in said(result)
    assert "no such" not in said(result) and "RuntimeError" not in said(result)


def test_an_output_through_a_link_loop_names_the_link(loops):
    result = runner.invoke(
        app, ["simulate", "--out", str(loops / "self" / "x.mcap"), "--laps", "0.05", "-q"]
    )
    assert result.exit_code == 1, result.output
    assert f"symbolic link loop at {loops / 'self'}" in said(result)
    assert "File exists" not in said(result)
    replaced = runner.invoke(app, ["simulate", "--out", str(loops / "a.mcap"), "--laps", "0.05"])
    assert replaced.exit_code == 1 and "symbolic link loop" in said(replaced)
    assert (loops / "a.mcap").is_symlink()  # the link is left for its owner to fix


def test_a_driver_through_a_link_loop_is_named(loops, monkeypatch):
    monkeypatch.chdir(loops)
    looped = runner.invoke(app, ["simulate", "--driver", "a.mcap", "--out", "s.mcap", "-q"])
    assert looped.exit_code == 2 and "symbolic link loop" in said(looped), looped.output


def test_a_missing_driver_names_each_folder_looked_at_once(tmp_path, monkeypatch):
    """N32: simulate's campaign folder is the working folder: it was listed twice."""
    monkeypatch.chdir(tmp_path)
    missing = runner.invoke(app, ["simulate", "--driver", "gone", "--out", "s.mcap", "-q"])
    assert missing.exit_code == 2, missing.output
    assert f"(looked at {tmp_path / 'gone'})" in said(missing)


def test_a_results_folder_through_a_link_loop(loops):
    logs = _logs(loops / "logs")
    out = loops / "self" / "r"
    result = runner.invoke(app, ["evaluate", *map(str, logs), "--out", str(out), "-q"])
    assert result.exit_code == 1, result.output
    assert f"symbolic link loop at {loops / 'self'}" in said(result)
