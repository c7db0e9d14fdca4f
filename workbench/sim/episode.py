"""The closed loop: simulator, driver, step monitors, cruise controller and the log.

One call of :func:`run_episode` is one simulation. Each frame: the driver steers from the
observation, every monitor sees the observation (and may log to the run's MCAP and ask for a
lower target speed: the fail-safe hook), the cruise controller turns the target speed into a
throttle, the frame and its signals are logged, and the simulator steps.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import cv2
import numpy as np

from workbench.errors import ConfigError, ModelError
from workbench.sim.conditions import Condition, parse_condition
from workbench.sim.drivers import Driver
from workbench.sim.observation import Command, Observation
from workbench.sim.simulator import LaneKeepingSimulator, Simulator
from workbench.sim.track import make_track
from workbench.sim.vehicle import VehicleParams, cruise_throttle

if TYPE_CHECKING:
    from workbench.io import LogWriter

SIMULATOR_NAME = "workbench-lanekeeping"
# Bump when the rendering or the physics change what a spec records, so that resumed
# campaigns re-record instead of keeping logs of an older simulator.
SIMULATOR_VERSION = "4"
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
        if not self.fps > 0:
            raise ConfigError(f"episode: fps must be > 0, got {self.fps}")
        if self.duration_s is None and not self.laps > 0:
            raise ConfigError(f"episode: laps must be > 0, got {self.laps}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"episode: duration_s must be > 0, got {self.duration_s}")
        if self.direction not in DIRECTIONS:
            raise ConfigError(f"episode: direction must be one of {', '.join(DIRECTIONS)}, got '{self.direction}'")
        if not self.speed > 0:
            raise ConfigError(f"episode: speed must be > 0 m/s, got {self.speed}")
        if self.recovery_every_s < 0 or self.recovery_offset < 0:
            raise ConfigError("episode: recovery_every_s and recovery_offset must be >= 0")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"episode: jpeg_quality must be in [1, 100], got {self.jpeg_quality}")
        make_track(self.track)  # validates the name (cheap for presets after the first call)
        object.__setattr__(self, "condition", parse_condition(self.condition).spec())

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
        payload = {"spec": self.to_dict(), "driver": driver_name, "driver_sha256": driver_sha256, "simulator": SIMULATOR_VERSION}
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


@runtime_checkable
class StepMonitor(Protocol):
    """Plugged into the loop, called every frame (online scoring, alarms, fail-safe).

    ``start`` gets the spec and the run's log (or None when the run is not recorded) before the
    first frame; ``on_step`` gets each observation and the steering the driver chose for it
    and may return a :class:`Command` (e.g. a lower target speed) for the coming step; anything
    it logs should use ``obs.t_ns`` as the timestamp; ``finish`` is called after the last frame.
    """

    def start(self, spec: EpisodeSpec, log: LogWriter | None) -> None: ...

    def on_step(self, obs: Observation, steering: float) -> Command | None: ...

    def finish(self) -> None: ...


@dataclass(frozen=True)
class EpisodeResult:
    """Summary of a finished run.

    Attributes:
        frames: number of frames recorded.
        duration_s: simulated time, seconds.
        laps: progress at the end, laps.
        failures: number of off-track onsets.
        failure_frames: frame index of each onset.
        mean_abs_cte: mean |cte| over the frames, metres.
        max_abs_cte: largest |cte|, metres.
        truncated: the run hit its frame cap before covering its laps.
    """

    frames: int
    duration_s: float
    laps: float
    failures: int
    failure_frames: tuple[int, ...] = ()
    mean_abs_cte: float = 0.0
    max_abs_cte: float = 0.0
    truncated: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class _Recorder:
    log: LogWriter | None
    quality: int
    ramped: bool
    _last_condition: tuple[str, float] | None = field(default=None)

    def frame(self, obs: Observation, steering: float, throttle: float) -> None:
        from workbench.io import channels

        log = self.log
        if log is None:
            return
        t = obs.t_ns
        if obs.image is not None:
            bgr = cv2.cvtColor(obs.image, cv2.COLOR_RGB2BGR)
            ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if not ok:  # pragma: no cover - OpenCV fails only on invalid input
                raise ConfigError(f"frame {obs.frame}: JPEG encoding failed")
            log.camera(t, jpeg.tobytes())
        log.scalar(channels.STEERING, t, steering)
        log.scalar(channels.THROTTLE, t, max(0.0, throttle))
        log.scalar(channels.BRAKE, t, max(0.0, -throttle))
        log.scalar(channels.SPEED, t, obs.speed)
        log.scalar(channels.CTE, t, obs.cte)
        log.flag(channels.OFF_TRACK, t, obs.off_track)
        condition = (obs.condition, round(obs.intensity, 6))
        if self.ramped or condition != self._last_condition:
            log.condition(t, obs.condition, obs.intensity)
            self._last_condition = condition


def build_simulator(spec: EpisodeSpec, *, render: bool = True, vehicle: VehicleParams | None = None) -> LaneKeepingSimulator:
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


def run_episode(
    spec: EpisodeSpec,
    driver: Driver,
    *,
    log: LogWriter | None = None,
    monitors: Sequence[StepMonitor] = (),
    simulator: Simulator | None = None,
    render: bool = True,
    max_frames: int | None = None,
    on_progress: Callable[[float], None] | None = None,
) -> EpisodeResult:
    """Drive one run in closed loop and (optionally) record it.

    Args:
        spec: what to simulate.
        driver: steers from each observation.
        log: an open :class:`~workbench.io.LogWriter`; every frame's camera JPEG, steering,
            throttle, brake, speed, cte, off-track flag and the condition are written to it.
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
    lap_length = getattr(getattr(sim, "track", None), "length", None)
    fixed = spec.n_frames()
    if fixed is None:
        expected = spec.laps * (lap_length or 400.0) / spec.speed * spec.fps
        cap = max_frames or int(math.ceil(3 * expected)) + 10
    else:
        expected = fixed
        cap = fixed
    recorder = _Recorder(log, spec.jpeg_quality, spec.parsed_condition.ramped)
    rng = np.random.default_rng([int(spec.seed), 31337])
    recovery_frames = int(round(spec.recovery_every_s * spec.fps)) if spec.recovery_every_s > 0 else 0

    driver.reset(spec.seed)
    for monitor in monitors:
        monitor.start(spec, log)
    obs = sim.reset(spec.seed)
    frames = 0
    failures: list[int] = []
    abs_cte_sum = 0.0
    abs_cte_max = 0.0
    was_off = False
    truncated = False
    try:
        while True:
            if fixed is None and obs.progress >= spec.laps:
                break
            if frames >= cap:
                truncated = fixed is None
                break
            if recovery_frames and frames > 0 and frames % recovery_frames == 0 and not obs.off_track and hasattr(sim, "displace"):
                lateral = float(rng.uniform(0.4, 1.0) * spec.recovery_offset * rng.choice([-1.0, 1.0]))
                # the heading error points back towards the centre or along the road, never out
                heading = float(math.copysign(rng.uniform(0.0, math.radians(8.0)), lateral))
                obs = sim.displace(lateral, heading)
            steering = driver.act(obs)
            if not (isinstance(steering, (int, float, np.floating)) and math.isfinite(steering)):
                raise ModelError(f"driver '{driver.name}' returned steering {steering!r} at frame {obs.frame}; expected a finite number in [-1, 1]")
            steering = min(1.0, max(-1.0, float(steering)))
            target = spec.speed
            for monitor in monitors:
                command = monitor.on_step(obs, steering)
                if command is not None and command.target_speed is not None:
                    target = min(target, command.target_speed)
            throttle = cruise_throttle(obs.speed, target, vehicle)
            recorder.frame(obs, steering, throttle)
            frames += 1
            if obs.off_track and not was_off:
                failures.append(obs.frame)
            was_off = obs.off_track
            abs_cte = abs(obs.cte)
            abs_cte_sum += abs_cte
            abs_cte_max = max(abs_cte_max, abs_cte)
            if on_progress is not None:
                done = obs.progress / spec.laps if fixed is None else frames / fixed
                on_progress(min(1.0, max(0.0, done)))
            obs = sim.step(steering, throttle)
    finally:
        for monitor in monitors:
            monitor.finish()
    result = EpisodeResult(
        frames=frames,
        duration_s=frames / spec.fps,
        laps=float(obs.progress),
        failures=len(failures),
        failure_frames=tuple(failures),
        mean_abs_cte=abs_cte_sum / max(frames, 1),
        max_abs_cte=abs_cte_max,
        truncated=truncated,
    )
    if log is not None:
        log.metadata("episode", result.to_dict())
    return result
