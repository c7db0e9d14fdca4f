from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.sim.drivers import ConstantDriver, ExpertDriver
from workbench.sim.episode import EpisodeSpec, build_simulator, run_episode
from workbench.sim.observation import Observation
from workbench.sim.simulator import LaneKeepingSimulator
from workbench.sim.track import PRESETS, Track


def _physics(track: Track, **kw: float) -> LaneKeepingSimulator:
    return LaneKeepingSimulator(track, render=False, **kw)


def test_off_track_onset_hold_and_respawn() -> None:
    track = Track.oval()
    sim = _physics(track, fps=20.0, hold_s=1.0, respawn_ahead=6.0)
    obs = sim.reset(0)
    history: list[Observation] = [obs]
    while len(history) < 200:
        obs = sim.step(1.0, 0.0)  # full right on the first straight: leaves the road
        history.append(obs)
    flags = np.array([o.off_track for o in history])
    onset = int(np.argmax(flags))
    # onset: the first frame where |cte| exceeds the half-width, not before
    assert abs(history[onset].cte) > track.half_width
    assert all(abs(o.cte) <= track.half_width for o in history[:onset])
    # the flag stays up for exactly one second (20 frames), then the car is back on the road
    assert flags[onset : onset + 20].all() and not flags[onset + 20]
    back = history[onset + 20]
    assert back.respawned and abs(back.cte) < 1e-6
    assert abs(back.heading_error) < 1e-6
    # put back a little further along than where it left the road
    assert back.progress * track.length == pytest.approx(
        history[onset].progress * track.length + 6.0, abs=1e-6
    )
    # and then fails again: several failures per run
    assert flags[onset + 21 :].any()


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("direction", ["normal", "reverse"])
def test_expert_drives_three_laps_without_failure(name: str, direction: str) -> None:
    spec = EpisodeSpec(track=name, laps=3, direction=direction)
    sim = build_simulator(spec, render=False)
    result = run_episode(spec, ExpertDriver(sim.track, vehicle=sim.vehicle), simulator=sim)
    assert result.failures == 0 and not result.truncated
    assert result.laps >= 3.0
    assert result.max_abs_cte < 0.5 * sim.track.half_width


@pytest.mark.parametrize(
    ("speed", "condition", "keeps_the_road"),
    [
        (14.0, "nominal", True),  # the 36 m bends ask for 5.4 m/s^2: dry asphalt gives 9.8
        (14.0, "snow:1", False),  # packed snow gives 2.9: the car runs wide
        (6.0, "snow:1", True),  # at 6 m/s the bends ask for 1.0
    ],
)
def test_speed_and_grip_decide_whether_the_expert_keeps_the_lake_road(
    speed: float, condition: str, keeps_the_road: bool
) -> None:
    spec = EpisodeSpec(track="lake", speed=speed, condition=condition, laps=1.0)
    sim = build_simulator(spec, render=False)
    result = run_episode(spec, ExpertDriver(sim.track, vehicle=sim.vehicle), simulator=sim)
    assert result.laps >= 1.0 and not result.truncated
    if keeps_the_road:
        assert result.failures == 0
    else:
        assert result.failures >= 1


def test_the_three_lake_runs_from_the_cli() -> None:
    from typer.testing import CliRunner

    from workbench.cli.main import app

    runner = CliRunner()
    failures = []
    for speed, condition in (("14", "nominal"), ("14", "snow:1"), ("6", "snow:1")):
        args = ["simulate", "--driver", "expert", "--track", "lake", "--speed", speed]
        result = runner.invoke(app, [*args, "--condition", condition, "--laps", "1", "-q"])
        assert result.exit_code == 0, result.output
        assert "not recorded" in result.output
        failures.append(int(result.output.split(" failures")[0].rsplit(" ", 1)[1]))
    assert failures[0] == 0 and failures[1] >= 1 and failures[2] == 0


def test_constant_hard_steer_fails_repeatedly() -> None:
    spec = EpisodeSpec(track="lake", duration_s=30.0)
    for steering in (1.0, -1.0):
        result = run_episode(spec, ConstantDriver(steering), render=False)
        assert result.failures >= 5
        assert result.max_abs_cte > 3.0


def test_recovery_segments_displace_the_car_and_the_expert_steers_back() -> None:
    spec = EpisodeSpec(track="twisty", duration_s=40.0, recovery_every_s=4.0, recovery_offset=1.8)
    sim = build_simulator(spec, render=False)
    ctes: list[float] = []

    class Recorder:
        def start(self, spec, log) -> None:
            pass

        def on_step(self, obs: Observation, steering: float) -> None:
            ctes.append(obs.cte)

        def finish(self) -> None:
            pass

    result = run_episode(spec, ExpertDriver(sim.track), simulator=sim, monitors=[Recorder()])
    assert result.failures == 0
    cte = np.abs(np.array(ctes))
    jumps = np.flatnonzero(np.abs(np.diff(ctes)) > 0.3) + 1
    assert len(jumps) >= 8  # one displacement every 4 s
    for j in jumps[:-1]:
        assert cte[j] > 0.7  # displaced by 0.4-1.0 x 1.8 m
        assert cte[j + 60] < 0.4  # back near the centre within 3 s


def test_stop_command_from_a_monitor_brings_the_car_to_a_halt() -> None:
    from workbench.sim.observation import Command

    class Stop:
        def start(self, spec, log) -> None:
            pass

        def on_step(self, obs: Observation, steering: float) -> Command | None:
            return Command(target_speed=0.0) if obs.frame >= 20 else None

        def finish(self) -> None:
            pass

    spec = EpisodeSpec(track="oval", duration_s=6.0)
    speeds: list[float] = []

    class Speeds(Stop):
        def on_step(self, obs: Observation, steering: float) -> None:
            speeds.append(obs.speed)

    sim = build_simulator(spec, render=False)
    run_episode(spec, ExpertDriver(sim.track), simulator=sim, monitors=[Stop(), Speeds()])
    assert speeds[19] == pytest.approx(8.0, abs=0.1)
    assert speeds[-1] == 0.0
    assert math.isfinite(sum(speeds))


def test_a_monitor_can_steer_instead_of_the_driver() -> None:
    """The handover hook: a monitor's steering override is applied and logged as the steering
    applied, here a fallback expert taking over from a driver that steers off the road."""
    from workbench.sim.observation import Command

    spec = EpisodeSpec(track="oval", duration_s=10.0)
    sim = build_simulator(spec, render=False)
    fallback = ExpertDriver(sim.track, vehicle=sim.vehicle)

    class Handover:
        def start(self, spec, log) -> None:
            fallback.reset(0)

        def on_step(self, obs: Observation, steering: float) -> Command:
            return Command(steering=fallback.act(obs))

        def finish(self) -> None:
            pass

    alone = run_episode(spec, ConstantDriver(1.0), render=False)
    assert alone.failures >= 1
    helped = run_episode(spec, ConstantDriver(1.0), simulator=sim, monitors=[Handover()])
    assert helped.failures == 0 and helped.max_abs_cte < 1.0
