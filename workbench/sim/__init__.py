"""Built-in lane-keeping simulator: tracks, camera renderer, vehicle model, weather, drivers and
the closed loop. numpy and OpenCV only."""

from __future__ import annotations

from workbench.sim.conditions import Condition, parse_condition
from workbench.sim.drivers import ConstantDriver, Driver, ExpertDriver
from workbench.sim.episode import (
    SIMULATOR_NAME,
    SIMULATOR_VERSION,
    EpisodeRecorder,
    EpisodeResult,
    EpisodeSpec,
    StepMonitor,
    build_simulator,
    run_episode,
)
from workbench.sim.observation import Command, Observation
from workbench.sim.simulator import LaneKeepingSimulator, Simulator
from workbench.sim.track import PRESETS, Track, make_track

__all__ = [
    "PRESETS",
    "SIMULATOR_NAME",
    "SIMULATOR_VERSION",
    "Command",
    "Condition",
    "ConstantDriver",
    "Driver",
    "EpisodeRecorder",
    "EpisodeResult",
    "EpisodeSpec",
    "ExpertDriver",
    "LaneKeepingSimulator",
    "Observation",
    "Simulator",
    "StepMonitor",
    "Track",
    "build_simulator",
    "make_track",
    "parse_condition",
    "run_episode",
]
