"""The ``Simulator`` protocol and the built-in lane-keeping simulator.

A simulator owns the world: ``reset(seed)`` puts the car at the start and returns the first
observation, ``step(steering, throttle)`` advances one frame period and returns the next. The
closed loop (:func:`workbench.sim.episode.run_episode`) needs nothing else, so another backend
(a gymnasium environment, a bridge to a Unity simulator) is one class with these two methods
that fills in an :class:`~workbench.sim.observation.Observation`.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Protocol, runtime_checkable

import numpy as np

from workbench.errors import ConfigError
from workbench.sim.camera import CameraParams, GroundRenderer
from workbench.sim.conditions import Condition
from workbench.sim.observation import Observation
from workbench.sim.track import Track
from workbench.sim.vehicle import VehicleParams, VehicleState, cruise_throttle, step_vehicle
from workbench.sim.weather import apply_weather, road_grip, weather_maps


@runtime_checkable
class Simulator(Protocol):
    """A closed-loop driving simulator with a fixed frame period ``1 / fps``."""

    fps: float

    def reset(self, seed: int) -> Observation:
        """Start a run; everything random in it (weather particles) follows from ``seed``."""
        ...

    def step(self, steering: float, throttle: float) -> Observation:
        """Apply the commands (each in [-1, 1]) for one frame period; the next observation."""
        ...


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


class LaneKeepingSimulator:
    """A car on a closed road, seen by a front camera, with Udacity-style failures.

    The car is off track when ``|cte|`` exceeds the road half-width. The off-track flag then
    stays up for ``hold_s`` seconds (at least one frame), after which the car is put back on the
    centreline ``respawn_ahead`` metres beyond where it left the road, with the heading of the
    road, and the run goes on: one run holds several failures, each with its own onset.

    The car is the dynamic bicycle of :mod:`workbench.sim.vehicle`, integrated at its fixed
    internal step whatever ``fps`` is; the road's grip follows the condition in force
    (:func:`workbench.sim.weather.road_grip`), and each command reaches the actuators
    ``vehicle.latency_periods`` frames after the frame it was computed from.

    Args:
        track: the road (reverse it with :meth:`Track.reversed` to drive the other way).
        condition: weather and light, with its intensity schedule.
        fps: frames per second (fixed step ``1 / fps``).
        speed: initial speed, m/s (the loop's cruise controller holds its own target; the
            commands in flight at the start hold this speed straight ahead).
        render: draw camera frames; ``False`` runs the physics only (``obs.image`` is None).
        ramp_laps: a ramped condition goes from its start to its end intensity over this many
            laps of progress; when None, over ``ramp_frames`` frames.
        ramp_frames: see ``ramp_laps``.
        start_s: arc length of the start line, metres.
    """

    def __init__(
        self,
        track: Track,
        condition: Condition | None = None,
        *,
        fps: float = 20.0,
        speed: float = 8.0,
        render: bool = True,
        camera: CameraParams | None = None,
        vehicle: VehicleParams | None = None,
        hold_s: float = 1.0,
        respawn_ahead: float = 6.0,
        ramp_laps: float | None = None,
        ramp_frames: int | None = None,
        start_s: float = 0.0,
    ) -> None:
        if not fps > 0:
            raise ConfigError(f"simulator: fps must be > 0, got {fps}")
        if hold_s < 0 or respawn_ahead < 0 or speed < 0:
            raise ConfigError(
                "simulator: hold_s, respawn_ahead and speed must be >= 0, "
                f"got {hold_s}, {respawn_ahead}, {speed}"
            )
        self.track = track
        self.condition = condition or Condition()
        self.fps = float(fps)
        self.dt = 1.0 / self.fps
        self.initial_speed = float(speed)
        self.vehicle = vehicle or VehicleParams()
        self.hold_frames = max(1, int(math.ceil(hold_s * self.fps - 1e-9)))
        self.respawn_ahead = float(respawn_ahead)
        self.ramp_laps = ramp_laps
        self.ramp_frames = ramp_frames
        self.start_s = float(start_s)
        self.renderer = GroundRenderer(track, camera) if render else None
        self._maps = weather_maps(self.renderer.lookup) if self.renderer else None
        self._seed = 0
        self.reset(0)

    # -- state ------------------------------------------------------------------------------

    def reset(self, seed: int) -> Observation:
        self._seed = int(seed)
        x, y, heading = self.track.pose_at(self.start_s)
        self.state = VehicleState(x, y, heading, self.initial_speed)
        self.frame = 0
        self._ticks = 0
        # the commands already on their way to the actuators: straight ahead at this speed
        hold = cruise_throttle(self.initial_speed, self.initial_speed, self.vehicle)
        self._in_flight: deque[tuple[float, float]] = deque(
            [(0.0, hold)] * self.vehicle.latency_periods
        )
        self._last_s = self.track.project(x, y).s
        self._progress_m = 0.0
        self._off = False
        self._off_frames = 0
        self._fail_progress = 0.0
        self._steering = 0.0
        self._throttle = 0.0
        return self._observe(respawned=False)

    def step(self, steering: float, throttle: float) -> Observation:
        if not (math.isfinite(steering) and math.isfinite(throttle)):
            raise ConfigError(
                f"simulator frame {self.frame}: steering {steering} and throttle {throttle} "
                "must be finite"
            )
        self._in_flight.append(
            (min(1.0, max(-1.0, float(steering))), min(1.0, max(-1.0, float(throttle))))
        )
        self._steering, self._throttle = self._in_flight.popleft()
        # the physics clock runs at its own fixed step: the ticks up to the next frame's time
        ticks = int(math.floor((self.frame + 1) * self.dt / self.vehicle.physics_step + 1e-6))
        grip = road_grip(self.condition.intensities(self.ramp_fraction()))
        self.state = step_vehicle(
            self.state, self._steering, self._throttle, ticks - self._ticks, self.vehicle, grip
        )
        self._ticks = ticks
        self.frame += 1
        self._advance_progress()
        respawned = False
        if self._off:
            self._off_frames += 1
            if self._off_frames >= self.hold_frames:
                self._respawn(self._fail_progress + self.respawn_ahead)
                respawned = True
        elif abs(self._projection.cte) > self.track.half_width:
            self._off = True
            self._off_frames = 0
            self._fail_progress = self._progress_m
        return self._observe(respawned=respawned)

    def displace(self, lateral: float, heading_error: float) -> Observation:
        """Move the car sideways off the centreline (``lateral`` metres, positive = right) with a
        heading error (radians, positive = to the left of the road direction), for recovery
        training data. The returned observation replaces the current one (same frame)."""
        proj = self.track.project(self.state.x, self.state.y)
        x, y, heading = self.track.pose_at(proj.s)
        self.state = VehicleState(
            x + lateral * math.sin(heading),
            y - lateral * math.cos(heading),
            _wrap(heading + heading_error),
            self.state.speed,
            wheel_angle=self.state.wheel_angle,
        )
        self.state.roll_without_slip(self.vehicle)
        self._advance_progress()
        return self._observe(respawned=False)

    def _respawn(self, progress_m: float) -> None:
        x, y, heading = self.track.pose_at(self.start_s + progress_m)
        self.state = VehicleState(
            x, y, heading, self.state.speed, wheel_angle=self.state.wheel_angle
        )
        self.state.roll_without_slip(self.vehicle)
        self._off = False
        self._off_frames = 0
        self._advance_progress()

    def _advance_progress(self) -> None:
        self._projection = self.track.project(self.state.x, self.state.y)
        ds = self._projection.s - self._last_s
        length = self.track.length
        ds -= length * round(ds / length)  # the shorter way round the loop
        self._progress_m += ds
        self._last_s = self._projection.s

    def ramp_fraction(self) -> float:
        """How far a ramped condition has gone, in [0, 1]."""
        if self.ramp_laps:
            return min(1.0, max(0.0, self._progress_m / self.track.length / self.ramp_laps))
        if self.ramp_frames and self.ramp_frames > 1:
            return min(1.0, self.frame / (self.ramp_frames - 1))
        return 0.0

    def _observe(self, respawned: bool) -> Observation:
        if self.frame == 0:
            self._projection = self.track.project(self.state.x, self.state.y)
        proj = self._projection
        fraction = self.ramp_fraction()
        intensities = self.condition.intensities(fraction)
        image = None
        if self.renderer is not None and self._maps is not None:
            view = self.renderer.render(self.state.x, self.state.y, self.state.yaw)
            rng = np.random.default_rng([self._seed, self.frame, 77])
            image = apply_weather(view, self._maps, intensities, rng)
        return Observation(
            frame=self.frame,
            t_ns=int(round(self.frame * 1e9 / self.fps)),
            image=image,
            x=self.state.x,
            y=self.state.y,
            yaw=self.state.yaw,
            speed=self.state.speed,
            lateral_speed=-self.state.reference_lateral_speed(self.vehicle),
            steering=self._steering,
            throttle=self._throttle,
            cte=proj.cte,
            heading_error=_wrap(self.state.yaw - proj.heading),
            off_track=self._off,
            progress=self._progress_m / self.track.length,
            track_s=proj.s,
            respawned=respawned,
            condition=self.condition.name,
            intensity=self.condition.intensity(fraction),
            intensities=tuple(intensities.items()),
        )
