"""``workbench view A B --pair``: two runs of one spec in one recording, side by side."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from workbench.errors import ConfigError
from workbench.io import read_frame_table
from workbench.io.frame_table import read_monitor_states
from workbench.viz.pair import pair_layout, pair_sides
from workbench.viz.timeline import odometer_m
from workbench.viz.viewer import rerun_executable

N = 60
SCORES = {"mcd": np.r_[np.full(20, 0.1), np.full(10, 2.0), np.full(30, 0.1)]}
ALARM = np.r_[np.zeros(20), np.ones(10), np.zeros(30)].astype(bool)
ENGAGED = np.r_[np.zeros(20), np.ones(25), np.zeros(15)].astype(bool)


@pytest.fixture
def study_pair(tmp_path: Path, write_log) -> tuple[Path, Path]:
    """A fail-safe study's pair: the same run (same name) watched in ``baseline/`` (8 m/s, a
    failure at frame 40) and acted on in ``failsafe/`` (slowed to 4 m/s from frame 20, no
    failure), both with the threshold their online monitor recorded."""
    baseline = write_log(
        tmp_path / "baseline" / "run.mcap",
        name="run",
        speed=np.full(N, 8.0),
        scores=SCORES,
        monitor={"alarm": ALARM},
        recorded_threshold=1.0,
    )
    failsafe = write_log(
        tmp_path / "failsafe" / "run.mcap", name="run", off_track=[],
        speed=np.r_[np.full(20, 8.0), np.full(40, 4.0)], scores=SCORES,
        monitor={"alarm": ALARM, "failsafe": ENGAGED}, recorded_threshold=1.0,
    )  # fmt: skip
    return baseline, failsafe


def rrd_print(path: Path, *flags: str) -> str:
    import subprocess

    done = subprocess.run(
        [rerun_executable(), "rrd", "print", *flags, str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_odometer_integrates_speed_by_the_trapezoid_rule() -> None:
    t_ns = np.arange(5) * 500_000_000  # 2 Hz
    speed = np.array([2.0, 4.0, np.nan, 4.0, 0.0])  # the gap holds the sample before it
    # 0, (2+4)/2*0.5, +4*0.5, +4*0.5, +(4+0)/2*0.5
    assert odometer_m(t_ns, speed) == pytest.approx([0.0, 1.5, 3.5, 5.5, 6.5])
    with pytest.raises(ConfigError, match="speed"):
        odometer_m(t_ns, np.full(5, np.nan))


def test_sides_are_named_by_simulation_then_folder_then_letter() -> None:
    assert pair_sides(["fog run", "fog-2"], ["x", "x"]) == [
        ("fog_run", "fog run"),
        ("fog-2", "fog-2"),
    ]
    assert pair_sides(["run", "run"], ["baseline", "failsafe"]) == [
        ("baseline", "baseline"), ("failsafe", "failsafe"),
    ]  # fmt: skip
    assert pair_sides(["run", "run"], ["out", "out"]) == [("A", "A"), ("B", "B")]


def test_monitor_states_are_read_per_frame(study_pair: tuple[Path, Path]) -> None:
    _baseline, failsafe = study_pair
    states = read_monitor_states(failsafe, N)
    assert set(states) == {"alarm", "failsafe"}
    assert np.array_equal(states["failsafe"], ENGAGED)
    assert np.array_equal(states["alarm"], ALARM)


def test_pair_lines_runs_up_by_distance_driven(study_pair: tuple[Path, Path]) -> None:
    tables = [read_frame_table(p) for p in study_pair]
    layout = pair_layout(tables, ["baseline", "failsafe"], ["mcd"], "distance")
    assert layout.sides == [("baseline", "baseline"), ("failsafe", "failsafe")]
    baseline, failsafe = (sink(None) for sink in layout.sinks)
    assert baseline.root == "baseline" and failsafe.legend == "failsafe: "
    assert baseline.tint == 0.0 < failsafe.tint  # the second run is drawn lighter
    # 8 m/s for 59 frame periods of 50 ms; 8 m/s to frame 19, (8+4)/2 for one step, then 4 m/s
    assert baseline.distance_m[-1] == pytest.approx(8 * 59 / 20)
    assert failsafe.distance_m[-1] == pytest.approx(8 * 19 / 20 + 6 * 0.05 + 4 * 39 / 20)
    timed = pair_layout(tables, ["baseline", "failsafe"], ["mcd"], "time")
    assert all(sink(None).distance_m is None for sink in timed.sinks)


def test_view_pair_writes_one_recording_with_both_runs(study_pair: tuple[Path, Path]) -> None:
    baseline, failsafe = study_pair
    result = CliRunner().invoke(app, ["view", str(baseline), str(failsafe), "--pair", "--quiet"])
    assert result.exit_code == 0, result.output
    out = baseline.with_suffix(".pair.rrd")
    assert "one recording of the pair" in result.output and out.is_file()
    assert "no thresholds" not in result.output  # the monitor's own threshold is drawn
    summary = rrd_print(out, "-v")
    for side in ("baseline", "failsafe"):
        for entity in (
            "camera/image",
            "scores/mcd/score",
            "scores/mcd/threshold",
            "driving/cte/cte",
        ):
            assert f"- /{side}/{entity} -" in summary, (side, entity)
        assert f"- /{side}/timeline/monitor/alarm -" in summary
    assert "- /failsafe/timeline/monitor/failsafe -" in summary
    assert "- /baseline/timeline/monitor/failsafe -" not in summary  # it never acted
    assert "index_name: distance_cm" in rrd_print(out, "-vvv")
    verified = __import__("subprocess").run(
        [rerun_executable(), "rrd", "verify", str(out)], capture_output=True, text=True, timeout=60
    )
    assert verified.returncode == 0, verified.stderr


def test_view_pair_refuses_what_it_cannot_align(tmp_path: Path, write_log, study_pair) -> None:
    baseline, _failsafe = study_pair
    no_speed = write_log(tmp_path / "other.mcap", name="other")
    runner = CliRunner()
    result = runner.invoke(app, ["view", str(baseline), str(no_speed), "--pair", "--quiet"])
    assert result.exit_code == 2
    assert "other.mcap" in result.output and "--align time" in result.output
    result = runner.invoke(
        app, ["view", str(baseline), str(no_speed), "--pair", "--align", "time", "--quiet"]
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["view", str(baseline), "--pair", "--quiet"])
    assert result.exit_code == 2 and "exactly two logs" in result.output
    result = runner.invoke(app, ["view", str(baseline), str(no_speed), "--pair", "--align", "km"])
    assert result.exit_code == 2 and "--align" in result.output
