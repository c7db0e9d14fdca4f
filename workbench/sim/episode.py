"""The closed loop: simulator, driver, step monitors, cruise controller and the recorder.

One call of :func:`run_episode` is one simulation. Each frame: the driver steers from the
observation, every monitor sees the observation and the driver's steering (and may ask for a
lower target speed or steer instead of the driver: the fail-safe hooks), the cruise controller
turns the target speed into a throttle, the frame and the commands applied are reported to the
run's recorder (:class:`EpisodeRecorder`; the pipeline's writes
MCAP), and the simulator steps.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from workbench.contract import onset_frames
from workbench.errors import ConfigError, ModelError
from workbench.sim.conditions import Condition, parse_condition
from workbench.sim.drivers import Driver
from workbench.sim.observation import Command, Observation
from workbench.sim.simulator import LaneKeepingSimulator, Simulator
from workbench.sim.track import make_track
from workbench.sim.vehicle import VehicleParams, cruise_throttle

SIMULATOR_NAME = "workbench-lanekeeping"
# Bump when the rendering or the physics change what a spec records, so that resumed
# campaigns re-record instead of keeping logs of an older simulator.
SIMULATOR_VERSION = "5"
DIRECTIONS = ("normal", "reverse")


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that determines a simulation's content (the driver aside).

    Attributes:
        track: preset name or ``seed:<n>`` (see :func:`workbench.sim.track.make_track`).
        condition: condition string (``nominal``, ``fog:0.4``, ``night+rain:ramp(0,1)``).
        seed: seeds the driver's noise and the weather particles.
        fps: frames per second.
        laps: run length in laps of progress (used when ``duration_s`` is None).
        duration_s: run length in seconds, instead of laps.
        direction: ``normal`` or ``reverse`` (the same road driven the other way).
        speed: cruising speed, m/s.
        recovery_every_s: when > 0, every so many seconds the car is displaced off the
            centreline (up to ``recovery_offset`` metres, with a heading error) and the driver
            has to steer back: recovery segments for training data.
        recovery_offset: largest lateral displacement of a recovery segment, metres.
        start_s: arc length of the start line, metres.
        jpeg_quality: quality of the logged camera JPEGs (fixed so that logs are reproducible).
    """

    track: str = "lake"
    condition: str = "nominal"
    seed: int = 0
    fps: float = 20.0
    laps: float = 1.0
    duration_s: float | None = None
    direction: str = "normal"
    speed: float = 8.0
    recovery_every_s: float = 0.0
    recovery_offset: float = 1.8
    start_s: float = 0.0
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        self._check_types()
        if not 1 <= self.fps < float("inf"):
            # the physics steps a fixed time per frame period: 1e-9 fps is 10^12 steps a frame
            raise ConfigError(f"episode: fps must be a finite number >= 1, got {self.fps:g}")
        if self.duration_s is None and not self.laps > 0:
            raise ConfigError(f"episode: laps must be > 0, got {self.laps}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"episode: duration_s must be > 0, got {self.duration_s}")
        if self.direction not in DIRECTIONS:
            raise ConfigError(
                f"episode: direction must be one of {', '.join(DIRECTIONS)}, got '{self.direction}'"
            )
        if not self.speed > 0:
            raise ConfigError(f"episode: speed must be > 0 m/s, got {self.speed}")
        top = VehicleParams().max_accel / VehicleParams().drag  # full throttle against drag
        if self.speed > top:
            raise ConfigError(
                f"episode: speed must be at most {top:g} m/s (the car's top speed: full "
                f"throttle against drag), got {self.speed:g}"
            )
        if self.recovery_every_s < 0 or self.recovery_offset < 0:
            raise ConfigError("episode: recovery_every_s and recovery_offset must be >= 0")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(
                f"episode: jpeg_quality must be an integer in [1, 100], got {self.jpeg_quality}"
            )
        make_track(self.track)  # validates the name (cheap for presets after the first call)
        object.__setattr__(self, "condition", parse_condition(self.condition).spec())

    def _check_types(self) -> None:
        """Numbers must be numbers (a campaign's ``laps = true`` is not one lap), the seed and
        the JPEG quality integers, the seed not negative (numpy's generators refuse one)."""
        real = ("fps", "laps", "speed", "recovery_every_s", "recovery_offset", "start_s")
        for name in (*real, *(("duration_s",) if self.duration_s is not None else ())):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ConfigError(f"episode: {name} must be a number, got {value!r}")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, numbers.Integral)
            or self.seed < 0
        ):
            raise ConfigError(f"episode: seed must be an integer >= 0, got {self.seed!r}")
        quality = self.jpeg_quality
        if isinstance(quality, bool) or not isinstance(quality, numbers.Integral):
            raise ConfigError(
                f"episode: jpeg_quality must be an integer in [1, 100], got {quality!r}"
            )

    @property
    def parsed_condition(self) -> Condition:
        return parse_condition(self.condition)

    def n_frames(self) -> int | None:
        """Number of frames of a duration-based run (None for a lap-based one)."""
        return None if self.duration_s is None else max(1, int(round(self.duration_s * self.fps)))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def digest(self, driver_name: str = "", driver_sha256: str = "") -> str:
        """sha256 of the spec, the driver and the simulator version: two runs with the same
        digest record the same bytes."""
        payload = {
            "spec": self.to_dict(),
            "driver": driver_name,
            "driver_sha256": driver_sha256,
            "simulator": SIMULATOR_VERSION,
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class EpisodeResult:
    """Summary of a finished run.

    Attributes:
        frames: number of frames recorded.
        duration_s: simulated time, seconds.
        laps: progress at the end, laps.
        failures: number of off-track onsets (false-to-true edges of the off-track flag, so a
            run that starts off the road has no failure at its first frame).
        failure_frames: frame index of each onset.
        mean_abs_cte: mean |cte| over the frames, metres.
        max_abs_cte: largest |cte|, metres.
        truncated: the run hit its frame cap before covering its laps.
        ended_by_monitor: a step monitor ended the run (``Command.end_run``).
    """

    frames: int
    duration_s: float
    laps: float
    failures: int
    failure_frames: tuple[int, ...] = ()
    mean_abs_cte: float = 0.0
    max_abs_cte: float = 0.0
    truncated: bool = False
    ended_by_monitor: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@runtime_checkable
class EpisodeRecorder(Protocol):
    """Where a run goes as it is driven; the episode reports to it and never writes files.

    ``frame`` gets every observation with the steering and throttle applied from it (negative
    throttle brakes); ``condition`` the condition in force, at the first frame, whenever it
    changes, and at every frame of a ramped condition; ``finish`` the run's summary, after the
    last frame and after the monitors have finished. The pipeline records into MCAP with
    :class:`workbench.io.episode_log.McapRecorder`.
    """

    def frame(self, obs: Observation, steering: float, throttle: float) -> None: ...

    def condition(self, t_ns: int, name: str, intensity: float) -> None: ...

    def finish(self, result: EpisodeResult) -> None: ...


@runtime_checkable
class StepMonitor(Protocol):
    """Plugged into the loop, called every frame (online scoring, alarms, fail-safe).

    ``start`` gets the spec and the run's recorder (or None when the run is not recorded)
    before the first frame; a monitor that logs channels of its own needs a recorder that takes
    them (the MCAP one takes ``score``, ``flag`` and ``metadata``) and should use ``obs.t_ns`` as
    the timestamp. ``on_step`` gets each observation and the steering the driver chose for it
    and may return a :class:`Command` (a lower target speed, a steering override) for the coming
    step; ``finish`` is called after the last frame.
    """

    def start(self, spec: EpisodeSpec, recorder: EpisodeRecorder | None) -> None: ...

    def on_step(self, obs: Observation, steering: float) -> Command | None: ...

    def finish(self) -> None: ...


def build_simulator(
    spec: EpisodeSpec, *, render: bool = True, vehicle: VehicleParams | None = None
) -> LaneKeepingSimulator:
    """The built-in simulator configured as ``spec`` says."""
    track = make_track(spec.track)
    if spec.direction == "reverse":
        track = track.reversed()
    return LaneKeepingSimulator(
        track,
        spec.parsed_condition,
        fps=spec.fps,
        speed=spec.speed,
        render=render,
        vehicle=vehicle,
        ramp_laps=None if spec.duration_s is not None else spec.laps,
        ramp_frames=spec.n_frames(),
        start_s=spec.start_s,
    )


@dataclass(frozen=True)
class _Length:
    """When a run ends: after ``laps`` of progress (None: after ``frames`` frames) or, for a
    lap-based run, at the frame cap ``frames``."""

    laps: float | None
    frames: int

    @classmethod
    def of(cls, spec: EpisodeSpec, sim: Simulator, max_frames: int | None) -> _Length:
        fixed = spec.n_frames()
        if fixed is not None:
            return cls(None, fixed)
        lap_length = getattr(getattr(sim, "track", None), "length", None)
        expected = spec.laps * (lap_length or 400.0) / spec.speed * spec.fps
        return cls(spec.laps, max_frames or int(math.ceil(3 * expected)) + 10)

    def done(self, obs: Observation) -> bool:
        return self.laps is not None and obs.progress >= self.laps

    def capped(self, frames: int) -> bool:
        return frames >= self.frames

    def fraction(self, obs: Observation, frames: int) -> float:
        done = obs.progress / self.laps if self.laps is not None else frames / self.frames
        return min(1.0, max(0.0, done))


class _Recovery:
    """Recovery segments: every ``recovery_every_s`` the car is displaced off the centreline
    (seeded from the spec, so a run is reproducible) for the driver to steer back."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.every = (
            int(round(spec.recovery_every_s * spec.fps)) if spec.recovery_every_s > 0 else 0
        )
        self.offset = spec.recovery_offset
        self.rng = np.random.default_rng([int(spec.seed), 31337])

    def apply(self, sim: Simulator, obs: Observation, frames: int) -> Observation:
        due = self.every and frames > 0 and frames % self.every == 0
        if not due or obs.off_track or not hasattr(sim, "displace"):
            return obs
        rng = self.rng
        lateral = float(rng.uniform(0.4, 1.0) * self.offset * rng.choice([-1.0, 1.0]))
        # the heading error points back towards the centre or along the road, never out
        heading = float(math.copysign(rng.uniform(0.0, math.radians(8.0)), lateral))
        return sim.displace(lateral, heading)


class _Tally:
    """What the result says about the frames: off-track flags (failures are their onsets, the
    one rule of :func:`workbench.contract.onset_frames`) and |cte|."""

    def __init__(self) -> None:
        self.frame_ids: list[int] = []
        self.off_track: list[bool] = []
        self.abs_cte_sum = 0.0
        self.abs_cte_max = 0.0

    @property
    def frames(self) -> int:
        return len(self.frame_ids)

    def add(self, obs: Observation) -> None:
        self.frame_ids.append(obs.frame)
        self.off_track.append(bool(obs.off_track))
        abs_cte = abs(obs.cte)
        self.abs_cte_sum += abs_cte
        self.abs_cte_max = max(self.abs_cte_max, abs_cte)

    def result(
        self, spec: EpisodeSpec, last: Observation, truncated: bool, ended: bool = False
    ) -> EpisodeResult:
        onsets = onset_frames(np.array(self.off_track, dtype=bool))
        failure_frames = tuple(self.frame_ids[i] for i in onsets)
        return EpisodeResult(
            frames=self.frames,
            duration_s=self.frames / spec.fps,
            laps=float(last.progress),
            failures=len(failure_frames),
            failure_frames=failure_frames,
            mean_abs_cte=self.abs_cte_sum / max(self.frames, 1),
            max_abs_cte=self.abs_cte_max,
            truncated=truncated,
            ended_by_monitor=ended,
        )


class _Report:
    """Sends each frame to the recorder (when there is one), and the condition at the first
    frame, whenever it changes, and at every frame of a ramped condition."""

    def __init__(self, recorder: EpisodeRecorder | None, ramped: bool) -> None:
        self.recorder = recorder
        self.ramped = ramped
        self.last_condition: tuple[str, float] | None = None

    def frame(self, obs: Observation, steering: float, throttle: float) -> None:
        if self.recorder is None:
            return
        self.recorder.frame(obs, steering, throttle)
        condition = (obs.condition, round(obs.intensity, 6))
        if self.ramped or condition != self.last_condition:
            self.recorder.condition(obs.t_ns, obs.condition, obs.intensity)
            self.last_condition = condition

    def finish(self, result: EpisodeResult) -> None:
        if self.recorder is not None:
            self.recorder.finish(result)


def _steer(driver: Driver, obs: Observation) -> float:
    steering = driver.act(obs)
    if not (isinstance(steering, (int, float, np.floating)) and math.isfinite(steering)):
        raise ModelError(
            f"driver '{driver.name}' returned steering {steering!r} at frame {obs.frame}; "
            "expected a finite number in [-1, 1]"
        )
    return min(1.0, max(-1.0, float(steering)))


def _commands(
    cruise: float, monitors: Sequence[StepMonitor], obs: Observation, steering: float
) -> tuple[float, float, bool]:
    """The speed to hold and the steering to apply in the coming step: the cruise speed or the
    lowest a monitor asks, and the driver's steering or the first override a monitor gives; and
    whether a monitor ends the run after this frame."""
    target, override, end = cruise, None, False
    for monitor in monitors:
        command = monitor.on_step(obs, steering)
        if command is None:
            continue
        if command.target_speed is not None:
            target = min(target, command.target_speed)
        if override is None and command.steering is not None:
            override = command.steering
        end = end or command.end_run
    return target, steering if override is None else override, end


def run_episode(
    spec: EpisodeSpec,
    driver: Driver,
    *,
    recorder: EpisodeRecorder | None = None,
    monitors: Sequence[StepMonitor] = (),
    simulator: Simulator | None = None,
    render: bool = True,
    max_frames: int | None = None,
    on_progress: Callable[[float], None] | None = None,
) -> EpisodeResult:
    """Drive one run in closed loop and (optionally) report it to a recorder.

    Args:
        spec: what to simulate.
        driver: steers from each observation.
        recorder: gets every frame with its commands, the condition and the result (see
            :class:`EpisodeRecorder`); None: the run is not recorded.
        monitors: step monitors called every frame, in order.
        simulator: a simulator to use instead of the built-in one built from ``spec``.
        render: draw camera frames (drivers that do not look, such as the expert, can run
            without: ten times faster).
        max_frames: frame cap of a lap-based run (default: three times the frames the laps
            take at cruising speed), so a stopped or lost car cannot loop forever.
        on_progress: called with the run's completed fraction after each frame.

    Returns:
        The run's :class:`EpisodeResult`.
    """
    sim = simulator or build_simulator(spec, render=render)
    vehicle = getattr(sim, "vehicle", None) or VehicleParams()
    length = _Length.of(spec, sim, max_frames)
    recovery = _Recovery(spec)
    report = _Report(recorder, spec.parsed_condition.ramped)
    tally = _Tally()
    truncated = ended = False

    driver.reset(spec.seed)
    for monitor in monitors:
        monitor.start(spec, recorder)
    obs = sim.reset(spec.seed)
    try:
        while not length.done(obs):
            if length.capped(tally.frames):
                truncated = length.laps is not None
                break
            obs = recovery.apply(sim, obs, tally.frames)
            target, steering, ended = _commands(spec.speed, monitors, obs, _steer(driver, obs))
            throttle = cruise_throttle(obs.speed, target, vehicle)
            report.frame(obs, steering, throttle)
            tally.add(obs)
            if on_progress is not None:
                on_progress(length.fraction(obs, tally.frames))
            if ended:
                break
            obs = sim.step(steering, throttle)
    finally:
        for monitor in monitors:
            monitor.finish()
    result = tally.result(spec, obs, truncated, ended)
    report.finish(result)
    return result
