"""Kinematic bicycle model and the throttle controller that holds the cruising speed."""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.errors import ConfigError


@dataclass(frozen=True)
class VehicleParams:
    """Vehicle constants.

    Attributes:
        wheelbase: metres between the axles.
        max_wheel_angle: wheel angle at steering +-1, radians (25 degrees by default).
        max_accel: acceleration at throttle +1, m/s^2.
        max_brake: deceleration at throttle -1, m/s^2.
        drag: speed-proportional deceleration, 1/s (so that coasting slows down).
        speed_gain: throttle per m/s of speed error of the cruise controller.
    """

    wheelbase: float = 2.6
    max_wheel_angle: float = math.radians(25.0)
    max_accel: float = 3.0
    max_brake: float = 8.0
    drag: float = 0.05
    speed_gain: float = 0.8

    def __post_init__(self) -> None:
        for name in ("wheelbase", "max_wheel_angle", "max_accel", "max_brake", "speed_gain"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"VehicleParams.{name} must be > 0, got {getattr(self, name)}")


@dataclass
class VehicleState:
    """Pose (reference point: the centre of the rear axle, where the camera sits) and speed."""

    x: float
    y: float
    yaw: float
    speed: float


def step_bicycle(
    state: VehicleState, steering: float, throttle: float, dt: float, params: VehicleParams
) -> VehicleState:
    """Advance the kinematic bicycle by ``dt`` seconds.

    Args:
        steering: in [-1, 1], positive = turn right (clockwise), as in the Udacity simulator.
        throttle: in [-1, 1], negative = brake.

    The pose is integrated exactly along the circular arc the car follows during the step, so
    the path does not depend on the frame rate beyond the zero-order hold of the commands.
    """
    steering = min(1.0, max(-1.0, steering))
    throttle = min(1.0, max(-1.0, throttle))
    accel = (
        throttle * (params.max_accel if throttle >= 0 else params.max_brake)
        - params.drag * state.speed
    )
    v0 = state.speed
    v1 = max(0.0, v0 + accel * dt)
    distance = 0.5 * (v0 + v1) * dt
    curvature = math.tan(-steering * params.max_wheel_angle) / params.wheelbase
    turn = distance * curvature
    if abs(turn) < 1e-9:
        x = state.x + distance * math.cos(state.yaw)
        y = state.y + distance * math.sin(state.yaw)
    else:
        radius = 1.0 / curvature
        x = state.x + radius * (math.sin(state.yaw + turn) - math.sin(state.yaw))
        y = state.y - radius * (math.cos(state.yaw + turn) - math.cos(state.yaw))
    yaw = math.atan2(math.sin(state.yaw + turn), math.cos(state.yaw + turn))
    return VehicleState(x, y, yaw, v1)


def cruise_throttle(speed: float, target_speed: float, params: VehicleParams) -> float:
    """Throttle in [-1, 1] of a proportional controller holding ``target_speed`` (m/s),
    with a feed-forward term that cancels the drag at the target. A target of 0 brakes fully
    (a proportional brake would only approach the halt geometrically)."""
    if target_speed <= 0.0:
        return -1.0 if speed > 0.0 else 0.0
    feed_forward = params.drag * target_speed / params.max_accel
    return min(1.0, max(-1.0, feed_forward + params.speed_gain * (target_speed - speed)))
