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
from dataclasses import replace
from typing import Protocol, runtime_checkable

import numpy as np

from workbench.errors import ConfigError
from workbench.sim.camera import CameraParams, GroundRenderer
from workbench.sim.conditions import Condition
from workbench.sim.observation import Observation
from workbench.sim.track import Track
from workbench.sim.vehicle import VehicleParams, VehicleState, cruise_throttle, step_vehicle
from workbench.sim.weather import (
    EFFECTS,
    WeatherMaps,
    apply_weather,
    camera_mount,
    extra_latency_s,
    frame_drop_share,
    road_grip,
    weather_maps,
)

MOUNT_STEP_DEG = 0.2  # a tilted camera is rebuilt per this much pitch or roll (0.56 px)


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


class _DelayLine:
    """The commands on their way to the actuators when the delay is not a whole number of
    frames or changes over the run (the ``latency`` fault): the command in force at physics
    tick ``j`` is the latest one computed from a frame at least ``delay`` seconds before the
    tick's start; before the first, the hold command the run starts with."""

    def __init__(self, hold: tuple[float, float], dt: float, physics_step: float) -> None:
        self.hold, self.dt, self.physics_step = hold, dt, physics_step
        self.commands: list[tuple[float, float]] = []  # index: the frame computed from

    def push(self, command: tuple[float, float]) -> None:
        self.commands.append(command)

    def segments(self, first: int, end: int, delay: float) -> list[tuple[int, float, float]]:
        """Runs of ticks ``first .. end - 1`` under one command: ``(ticks, steering,
        throttle)``."""
        runs: list[tuple[int, float, float]] = []
        for tick in range(first, end):
            k = int(math.floor((tick * self.physics_step - delay) / self.dt + 1e-6))
            command = self.commands[min(k, len(self.commands) - 1)] if k >= 0 else self.hold
            if runs and (runs[-1][1], runs[-1][2]) == command:
                runs[-1] = (runs[-1][0] + 1, *command)
            else:
                runs.append((1, *command))
        return runs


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
        # cameras of a tilted mount, by pitch and roll in MOUNT_STEP_DEG (the camera_tilt fault)
        self._tilted: dict[tuple[int, int], tuple[GroundRenderer, WeatherMaps]] = {}
        self._delayed = any(EFFECTS[t.name].latency_at_full_s > 0 for t in self.condition.terms)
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
        self._delay_line = _DelayLine((0.0, hold), self.dt, self.vehicle.physics_step)
        self._last_image: np.ndarray | None = None
        return self._observe(respawned=False)

    def step(self, steering: float, throttle: float) -> Observation:
        if not (math.isfinite(steering) and math.isfinite(throttle)):
            raise ConfigError(
                f"simulator frame {self.frame}: steering {steering} and throttle {throttle} "
                "must be finite"
            )
        command = (min(1.0, max(-1.0, float(steering))), min(1.0, max(-1.0, float(throttle))))
        # the physics clock runs at its own fixed step: the ticks up to the next frame's time
        ticks = int(math.floor((self.frame + 1) * self.dt / self.vehicle.physics_step + 1e-6))
        intensities = self.condition.intensities(self.ramp_fraction())
        grip = road_grip(intensities)
        if self._delayed:
            self._delay_line.push(command)
            delay = self.vehicle.latency_periods * self.dt + extra_latency_s(intensities)
            for n, steer, throttle_ in self._delay_line.segments(self._ticks, ticks, delay):
                self.state = step_vehicle(self.state, steer, throttle_, n, self.vehicle, grip)
                self._steering, self._throttle = steer, throttle_
        else:
            self._in_flight.append(command)
            self._steering, self._throttle = self._in_flight.popleft()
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

    def _camera(self, pitch_up: float, roll: float) -> tuple[GroundRenderer, WeatherMaps]:
        """The renderer and weather maps of the camera pitched up and rolled by so many
        degrees (the nominal one when level; tilted ones built once per MOUNT_STEP_DEG)."""
        assert self.renderer is not None and self._maps is not None
        key = (round(pitch_up / MOUNT_STEP_DEG), round(roll / MOUNT_STEP_DEG))
        if key == (0, 0):
            return self.renderer, self._maps
        if key not in self._tilted:
            if len(self._tilted) >= 64:
                self._tilted.pop(next(iter(self._tilted)))
            nominal = self.renderer.camera
            camera = replace(
                nominal,
                pitch_deg=nominal.pitch_deg - key[0] * MOUNT_STEP_DEG,
                roll_deg=nominal.roll_deg + key[1] * MOUNT_STEP_DEG,
            )
            renderer = GroundRenderer(self.track, camera)
            self._tilted[key] = (renderer, weather_maps(renderer.lookup))
        return self._tilted[key]

    def _camera_frame(self, intensities: dict[str, float]) -> np.ndarray:
        """The frame the camera hands the driver: the view through the camera as mounted,
        under the condition; or, on a dropped frame, the previous one again."""
        share = frame_drop_share(intensities)
        dropped = share > 0 and np.random.default_rng([self._seed, self.frame, 79]).random() < share
        if dropped and self._last_image is not None:
            return self._last_image
        lateral, pitch_up, roll = camera_mount(intensities)
        renderer, maps = self._camera(pitch_up, roll)
        state = self.state
        # the camera sits `lateral` metres right of the reference point, facing the car's way
        x = state.x + lateral * math.sin(state.yaw)
        y = state.y - lateral * math.cos(state.yaw)
        view = renderer.render(x, y, state.yaw)
        detailed = any(EFFECTS[n].needs_detail for n, i in intensities.items() if i > 0)
        image = apply_weather(
            view,
            maps,
            intensities,
            np.random.default_rng([self._seed, self.frame, 77]),
            seed=self._seed,
            speed=state.speed,
            yaw_rate=state.yaw_rate,
            detail=renderer.render_detail(x, y, state.yaw) if detailed else None,
        )
        self._last_image = image
        return image

    def _observe(self, respawned: bool) -> Observation:
        if self.frame == 0:
            self._projection = self.track.project(self.state.x, self.state.y)
        proj = self._projection
        fraction = self.ramp_fraction()
        intensities = self.condition.intensities(fraction)
        image = self._camera_frame(intensities) if self.renderer is not None else None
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
