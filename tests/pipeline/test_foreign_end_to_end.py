"""Logs ingested from other tools score and evaluate like any other: two ROS 2 bags (written by
rosbags' Writer) become a nominal and an anomalous log, are scored by the shipped DE5 and
evaluated."""

from __future__ import annotations

import polars as pl
from typer.testing import CliRunner

from cli.main import app
from tests.foreign_factories import CAMERA, OFF_TRACK, STEERING, write_ros2_bag
from workbench.io import read_frame_table

runner = CliRunner()


def _run(*args) -> None:
    result = runner.invoke(app, [*map(str, args), "-q"])
    assert result.exit_code == 0, result.output


def test_ingested_bags_score_and_evaluate(tmp_path):
    logs = []
    for name, onset in (("nominal", 1000), ("fog", 60)):
        bag = write_ros2_bag(tmp_path / name, frames=80, off_track_from=onset)
        log = tmp_path / "logs" / f"{name}.mcap"
        _run("ingest", "ros2", bag, "--out", log, "--camera", CAMERA, "--steering", STEERING,
             "--off-track", OFF_TRACK, "--benchmark", "bags")  # fmt: skip
        logs.append(log)
    _run("score", *logs, "--scorer", "deep_ensemble", "--out", tmp_path / "scored")
    scored = [tmp_path / "scored" / log.name for log in logs]
    table = read_frame_table(scored[1])
    assert table.n_frames == 80 and table.df["score:de5"].min() >= 0
    assert table.simulation.role == "anomalous" and table.simulation.origin == "ros2-bag"
    _run("evaluate", *scored, "--out", tmp_path / "results")
    windows = sorted((tmp_path / "results").glob("*.parquet"))
    assert windows, "evaluate wrote no tables"
    simulations = set()
    for path in windows:
        frame = pl.read_parquet(path)
        if "simulation" in frame.columns:
            simulations |= set(frame["simulation"].to_list())
    assert {"nominal", "fog"} <= simulations
