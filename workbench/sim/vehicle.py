"""Vehicle dynamics: a dynamic bicycle with saturating tyres, its actuators, the cruise controller.

The car is a single-track ("bicycle") model with lateral tyre forces (Rajamani, *Vehicle
Dynamics and Control*, 2nd ed., sec. 2.3): states forward speed ``v_x``, lateral speed ``v_y`` and
yaw rate ``r`` in the body frame, plus the pose. Each axle's lateral force follows the brush
(Fiala) tyre model: linear in the slip angle with the cornering stiffness for small slip, and
smoothly saturating at the friction limit ``mu * F_z``, with ``F_z`` the static axle load
(``m g l_r / L`` front, ``m g l_f / L`` rear). When the road asks for more lateral force than
the grip gives, the tyres slide and the car runs wide (understeer) or its rear steps out.
Longitudinal acceleration is limited by the grip too, and uses up part of it (friction circle).

The model integrates at a fixed internal step (``physics_step``, 5 ms) whatever the camera
rate; commands are held between control steps. Below ``dynamic_above`` m/s the lateral states
are blended into those of the kinematic bicycle (fully kinematic at ``kinematic_below``), as
most simulators do: the slip angles are singular at standstill and the tyre model stiff at
walking pace. Nothing here is random, so a run is deterministic for its seed.

The steering actuator is a first-order lag (time constant ``steering_lag``) with a rate limit
on the road-wheel angle; the simulator applies each command ``latency_periods`` control
periods after the frame it was computed from.

Internally the yaw and lateral quantities are counter-clockwise / left positive (the world
frame's convention); the steering command and the logged lateral speed are positive to the
right, as the Udacity simulator's steering and the cross-track error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.errors import ConfigError

GRAVITY = 9.81  # m/s^2


@dataclass(frozen=True)
class VehicleParams:
    """Vehicle constants (a compact car; sources in ``docs/sim.md``).

    Attributes:
        mass: kg.
        yaw_inertia: moment of inertia about the vertical axis, kg m^2.
        cg_to_front: metres from the centre of gravity to the front axle (``l_f``).
        cg_to_rear: metres from the centre of gravity to the rear axle (``l_r``).
        cornering_stiffness_front: lateral force per radian of slip of the front axle, N/rad.
        cornering_stiffness_rear: the same for the rear axle, N/rad.
        dry_friction: peak tyre-road friction coefficient on dry asphalt; a condition scales it
            (:func:`workbench.sim.weather.road_grip`).
        rear_grip: the rear axle's friction limit relative to the front's: above 1 the front
            saturates first and the car understeers at the limit (runs wide, keeps its yaw
            rate near ``mu g / v``) instead of spinning, as road cars are set up to (lateral
            load transfer, mostly at the front, costs the front tyres more grip).
        max_wheel_angle: road-wheel angle at steering +-1, radians (25 degrees).
        steering_rate: fastest change of the road-wheel angle, rad/s.
        steering_lag: time constant of the steering actuator's first-order lag, seconds.
        latency_periods: control periods between the frame a command is computed from and the
            step it is applied in (0: applied at once).
        max_accel: acceleration at throttle +1, m/s^2.
        max_brake: deceleration at throttle -1, m/s^2 (less on a slippery road, see
            ``longitudinal_grip``).
        longitudinal_grip: share of the grip ``mu g`` that braking and acceleration may use
            (ABS and traction control); what they use is not available for cornering
            (friction circle: the lateral limit shrinks by ``sqrt(1 - (a_x / mu g)^2)``).
        drag: speed-proportional deceleration, 1/s (so that coasting slows down).
        speed_gain: throttle per m/s of speed error of the cruise controller.
        physics_step: the fixed internal integration step, seconds.
        kinematic_below: speed under which the lateral motion is the kinematic bicycle's, m/s.
        dynamic_above: speed over which it is the dynamic model's alone, m/s.
    """

    mass: float = 1500.0
    yaw_inertia: float = 2500.0
    cg_to_front: float = 1.2
    cg_to_rear: float = 1.4
    cornering_stiffness_front: float = 60_000.0
    cornering_stiffness_rear: float = 80_000.0
    dry_friction: float = 1.0
    rear_grip: float = 1.1
    max_wheel_angle: float = math.radians(25.0)
    steering_rate: float = 0.8
    steering_lag: float = 0.1
    latency_periods: int = 1
    max_accel: float = 3.0
    max_brake: float = 8.0
    longitudinal_grip: float = 0.8
    drag: float = 0.05
    speed_gain: float = 0.8
    physics_step: float = 0.005
    kinematic_below: float = 1.5
    dynamic_above: float = 3.0

    def __post_init__(self) -> None:
        positive = (
            "mass", "yaw_inertia", "cg_to_front", "cg_to_rear", "cornering_stiffness_front",
            "cornering_stiffness_rear", "dry_friction", "rear_grip", "max_wheel_angle",
            "steering_rate", "max_accel", "max_brake", "speed_gain", "physics_step",
        )  # fmt: skip
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"VehicleParams.{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.longitudinal_grip < 1:
            raise ConfigError(
                f"VehicleParams.longitudinal_grip must be in (0, 1), got {self.longitudinal_grip}"
            )
        if self.steering_lag < 0 or self.drag < 0:
            raise ConfigError(
                "VehicleParams.steering_lag and drag must be >= 0, got "
                f"{self.steering_lag}, {self.drag}"
            )
        if not isinstance(self.latency_periods, int) or self.latency_periods < 0:
            raise ConfigError(
                f"VehicleParams.latency_periods must be an integer >= 0, got {self.latency_periods}"
            )
        if not 0 <= self.kinematic_below < self.dynamic_above:
            raise ConfigError(
                "VehicleParams: expected 0 <= kinematic_below < dynamic_above, got "
                f"{self.kinematic_below}, {self.dynamic_above}"
            )

    @property
    def wheelbase(self) -> float:
        """Metres between the axles (``l_f + l_r``)."""
        return self.cg_to_front + self.cg_to_rear

    @property
    def understeer_gradient(self) -> float:
        """Extra road-wheel angle per m/s^2 of lateral acceleration in steady cornering, rad
        (``m / L (l_r / C_f - l_f / C_r)``; positive: the car understeers)."""
        lf, lr = self.cg_to_front, self.cg_to_rear
        return (
            self.mass
            / self.wheelbase
            * (lr / self.cornering_stiffness_front - lf / self.cornering_stiffness_rear)
        )

    @property
    def rear_slip_gradient(self) -> float:
        """Slip angle of the rear tyres per m/s^2 of lateral acceleration in steady cornering,
        rad (``m l_f / (L C_r)``): how far the rear axle's velocity points outward of the
        heading in a bend."""
        return self.mass * self.cg_to_front / (self.wheelbase * self.cornering_stiffness_rear)


@dataclass
class VehicleState:
    """The car's state.

    Attributes:
        x, y: position of the reference point, the centre of the rear axle (where the camera
            sits and the cross-track error is measured), metres.
        yaw: heading, radians, counter-clockwise from +x.
        speed: forward speed ``v_x``, m/s (never negative: the car does not reverse).
        lateral_speed: lateral speed of the centre of gravity ``v_y``, m/s, positive to the left.
        yaw_rate: ``r``, rad/s, counter-clockwise.
        wheel_angle: road-wheel angle of the front axle, radians, positive to the left.
    """

    x: float
    y: float
    yaw: float
    speed: float
    lateral_speed: float = 0.0
    yaw_rate: float = 0.0
    wheel_angle: float = 0.0

    def reference_lateral_speed(self, params: VehicleParams) -> float:
        """Sideways speed of the reference point (rear axle), m/s, positive to the left: zero
        while the rear tyres roll without slip, large in a slide."""
        return self.lateral_speed - params.cg_to_rear * self.yaw_rate

    def roll_without_slip(self, params: VehicleParams) -> None:
        """Set the lateral states to those of the kinematic bicycle at the current wheel angle
        (after the car is placed somewhere by hand: no leftover slide)."""
        self.yaw_rate = self.speed * math.tan(self.wheel_angle) / params.wheelbase
        self.lateral_speed = params.cg_to_rear * self.yaw_rate


def brush_force(slip: float, stiffness: float, limit: float) -> float:
    """Lateral force of a tyre at slip angle ``slip`` (radians): the brush (Fiala) model.

    ``F = C z - C^2 z |z| / (3 Fmax) + C^3 z^3 / (27 Fmax^2)`` with ``z = tan(slip)`` up to the
    sliding slip ``|z| = 3 Fmax / C``, and ``Fmax`` beyond (Pacejka, *Tire and Vehicle
    Dynamics*, sec. 3.2). It is odd, has slope ``C`` at zero, grows monotonically and reaches
    the friction limit with zero slope, so the integrator sees no kink. Positive slip gives
    positive force.
    """
    if limit <= 0.0:
        return 0.0
    z = math.tan(slip)
    a = abs(z)
    slide = 3.0 * limit / stiffness
    if a >= slide:
        return math.copysign(limit, z)
    u = stiffness * a / limit  # in [0, 3)
    return math.copysign(limit * (u - u * u / 3.0 + u * u * u / 27.0), z)


def step_vehicle(
    state: VehicleState,
    steering: float,
    throttle: float,
    ticks: int,
    params: VehicleParams,
    friction: float = 1.0,
) -> VehicleState:
    """Advance the car by ``ticks`` internal steps of ``params.physics_step`` seconds.

    Args:
        state: the state to advance (not modified).
        steering: command in [-1, 1], positive = turn right (as in the Udacity simulator).
        throttle: command in [-1, 1], negative = brake.
        ticks: number of internal steps (the control period divided by the step).
        params: the vehicle.
        friction: the road's grip as a fraction of ``params.dry_friction`` (1 = dry asphalt).

    Semi-implicit Euler: the velocities are updated from the forces, then the pose from the
    new velocities.
    """
    steering = min(1.0, max(-1.0, steering))
    throttle = min(1.0, max(-1.0, throttle))
    p = params
    h = p.physics_step
    lf, lr, length = p.cg_to_front, p.cg_to_rear, p.wheelbase
    mu_g = max(p.dry_friction * friction, 1e-6) * GRAVITY
    grip_front = mu_g * p.mass * lr / length  # mu * F_z of each axle (static loads)
    grip_rear = mu_g * p.mass * lf / length * p.rear_grip
    target = -steering * p.max_wheel_angle
    drive = throttle * (p.max_accel if throttle >= 0 else p.max_brake)
    # the tyres transmit at most mu g; ABS and traction control keep the longitudinal use to a
    # share of it, and the friction circle leaves the rest for cornering
    longitudinal = p.longitudinal_grip * mu_g
    drive = min(longitudinal, max(-longitudinal, drive))
    lateral_share = math.sqrt(max(0.0, 1.0 - (drive / mu_g) ** 2))
    grip_front *= lateral_share
    grip_rear *= lateral_share
    span = p.dynamic_above - p.kinematic_below
    x, y, yaw = state.x, state.y, state.yaw
    vx, vy, r, delta = state.speed, state.lateral_speed, state.yaw_rate, state.wheel_angle
    for _ in range(ticks):
        # steering actuator: first-order lag towards the command, rate-limited
        rate = (target - delta) / p.steering_lag if p.steering_lag > 0 else (target - delta) / h
        rate = min(p.steering_rate, max(-p.steering_rate, rate))
        delta += rate * h
        accel = drive - p.drag * vx
        dynamic = min(1.0, max(0.0, (vx - p.kinematic_below) / span))
        if dynamic > 0.0:
            alpha_f = delta - math.atan2(vy + lf * r, vx)
            alpha_r = -math.atan2(vy - lr * r, vx)
            force_f = brush_force(alpha_f, p.cornering_stiffness_front, grip_front)
            force_r = brush_force(alpha_r, p.cornering_stiffness_rear, grip_rear)
            cos_d = math.cos(delta)
            vy_dot = (force_f * cos_d + force_r) / p.mass - vx * r
            r_dot = (lf * force_f * cos_d - lr * force_r) / p.yaw_inertia
            accel += dynamic * (vy * r - force_f * math.sin(delta) / p.mass)
            vy += vy_dot * h
            r += r_dot * h
        vx = max(0.0, vx + accel * h)
        if dynamic < 1.0:  # relax into the kinematic bicycle (all the way below kinematic_below)
            r_kinematic = vx * math.tan(delta) / length
            r += (1.0 - dynamic) * (r_kinematic - r)
            vy += (1.0 - dynamic) * (lr * r_kinematic - vy)
        # the reference point is the rear axle: its sideways speed is v_y - l_r r
        side = vy - lr * r
        cos_y, sin_y = math.cos(yaw), math.sin(yaw)
        x += (vx * cos_y - side * sin_y) * h
        y += (vx * sin_y + side * cos_y) * h
        yaw += r * h
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    return VehicleState(x, y, yaw, vx, vy, r, delta)


def cruise_throttle(speed: float, target_speed: float, params: VehicleParams) -> float:
    """Throttle in [-1, 1] of the cruise controller: proportional on the speed error, with a
    feed-forward term that cancels the drag at the target. A target of 0 brakes fully (a
    proportional brake would only approach the halt geometrically). Every driver's speed is
    held by it: drivers only steer."""
    if target_speed <= 0.0:
        return -1.0 if speed > 0.0 else 0.0
    feed_forward = params.drag * target_speed / params.max_accel
    return min(1.0, max(-1.0, feed_forward + params.speed_gain * (target_speed - speed)))
