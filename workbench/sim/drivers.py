"""Drivers: whatever turns an observation into a steering command.

A :class:`Driver` is anything with ``name``, ``sha256``, ``reset(seed)`` and ``act(obs)``. The
built-in one is :class:`ExpertDriver` (pure pursuit on the true centreline, with a little
steering noise), used to record training data. Trained networks are wrapped as drivers by
``workbench.models.driving.load_driver``.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from workbench.errors import ConfigError
from workbench.sim.observation import Observation
from workbench.sim.track import Track
from workbench.sim.vehicle import VehicleParams


@runtime_checkable
class Driver(Protocol):
    """A driving system under test (or the expert).

    Attributes:
        name: short name written into the log's ``driving_model`` field.
        sha256: hash of the checkpoint(s) behind the driver, ``""`` for the expert.
    """

    name: str
    sha256: str

    def reset(self, seed: int) -> None:
        """Start a new run; a stochastic driver reseeds itself from ``seed``."""
        ...

    def act(self, obs: Observation) -> float:
        """Steering command for this frame, in [-1, 1] (positive = right)."""
        ...


class ExpertDriver:
    """Pure pursuit on the true centreline of ``track``, with small correlated steering noise.

    It knows its car: the pursuit corrects for the rear tyres' slip and the steering for the
    understeer at the current speed (both their linear, steady-state values), so it tracks the
    centreline closely up to the grip limit. It steers only; the loop's cruise controller holds
    the speed.

    Args:
        track: the track the car drives (the same, possibly reversed, object the simulator uses).
        lookahead_s: pursuit look-ahead as time at the current speed, seconds.
        min_lookahead: shortest look-ahead, metres.
        noise: standard deviation of the steering noise (an Ornstein-Uhlenbeck process with a
            0.5 s time constant), in steering units; 0 makes the expert deterministic.
        vehicle: the vehicle parameters the simulator uses (wheelbase, maximum wheel angle).
        fps: frame rate, for the noise process.
    """

    name = "expert"
    sha256 = ""

    def __init__(
        self,
        track: Track,
        *,
        lookahead_s: float = 0.8,
        min_lookahead: float = 4.0,
        noise: float = 0.02,
        vehicle: VehicleParams | None = None,
        fps: float = 20.0,
    ) -> None:
        if lookahead_s <= 0 or min_lookahead <= 0 or noise < 0 or fps <= 0:
            raise ConfigError(
                f"ExpertDriver: lookahead_s, min_lookahead and fps must be > 0 and noise >= 0, "
                f"got {lookahead_s}, {min_lookahead}, {fps}, {noise}"
            )
        self.track = track
        self.lookahead_s = lookahead_s
        self.min_lookahead = min_lookahead
        self.noise = noise
        self.vehicle = vehicle or VehicleParams()
        self._alpha = math.exp(-1.0 / (0.5 * fps))
        self._rng = np.random.default_rng(0)
        self._state = 0.0

    def reset(self, seed: int) -> None:
        self._rng = np.random.default_rng([int(seed), 4242])
        self._state = 0.0

    def act(self, obs: Observation) -> float:
        vehicle = self.vehicle
        lookahead = max(self.min_lookahead, self.lookahead_s * obs.speed)
        tx, ty, _ = self.track.pose_at(obs.track_s + lookahead)
        dx, dy = tx - obs.x, ty - obs.y
        # pure pursuit steers the velocity of the rear axle, which in a bend points outward of
        # the car's heading by the rear tyres' slip angle: take the steady-state one of the
        # road's curvature here (a feed-forward; the measured slip would close a fast loop
        # through the actuator delay)
        speed2_curvature = obs.speed**2 * self.track.curvature_at(obs.track_s)
        rear_slip = vehicle.rear_slip_gradient * speed2_curvature
        alpha = math.atan2(dy, dx) - (obs.yaw - rear_slip)
        distance = max(math.hypot(dx, dy), 1e-6)
        curvature = 2.0 * math.sin(alpha) / distance  # of the arc through the target point
        # the road-wheel angle that drives that arc in steady cornering: the kinematic angle
        # plus the understeer of the car at this speed (the expert knows its car)
        wheel = math.atan(vehicle.wheelbase * curvature) + (
            vehicle.understeer_gradient * obs.speed**2 * curvature
        )
        steering = -wheel / vehicle.max_wheel_angle
        if self.noise > 0:
            self._state = self._alpha * self._state + math.sqrt(
                1 - self._alpha**2
            ) * self.noise * float(self._rng.normal())
            steering += self._state
        return float(min(1.0, max(-1.0, steering)))


class ConstantDriver:
    """Always the same steering command (a test driver: ``+1`` turns hard right and fails)."""

    sha256 = ""

    def __init__(self, steering: float, name: str = "constant") -> None:
        if not -1.0 <= steering <= 1.0:
            raise ConfigError(f"ConstantDriver: steering must be in [-1, 1], got {steering}")
        self.steering = float(steering)
        self.name = name

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: Observation) -> float:
        return self.steering
