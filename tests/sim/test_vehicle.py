"""The dynamic bicycle and its actuators, against hand computations: the kinematic circle at
walking pace, the steady-state understeer gradient, the friction limit, braking on a slippery
road, the steering lag and rate limit, the latency and the fixed physics step."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.errors import ConfigError
from workbench.sim.simulator import LaneKeepingSimulator
from workbench.sim.track import Track
from workbench.sim.vehicle import (
    GRAVITY,
    VehicleParams,
    VehicleState,
    brush_force,
    cruise_throttle,
    step_vehicle,
)

PARAMS = VehicleParams()


def _hold(wheel_angle: float, params: VehicleParams = PARAMS) -> float:
    """The steering command whose target is ``wheel_angle`` (left positive)."""
    return -wheel_angle / params.max_wheel_angle


def _corner(
    state: VehicleState, wheel_angle: float, speed: float, seconds: float, friction: float
) -> VehicleState:
    """Hold a wheel angle and a speed (the cruise controller at 20 Hz) for ``seconds``."""
    for _ in range(int(round(seconds * 20))):
        throttle = cruise_throttle(state.speed, speed, PARAMS)
        state = step_vehicle(state, _hold(wheel_angle), throttle, 10, PARAMS, friction)
    return state


def test_at_walking_pace_full_lock_drives_the_kinematic_circle() -> None:
    # 1 m/s is below kinematic_below: the rear axle follows the circle of radius L / tan(delta)
    radius = PARAMS.wheelbase / math.tan(PARAMS.max_wheel_angle)
    state = VehicleState(0.0, 0.0, 0.0, 1.0, wheel_angle=-PARAMS.max_wheel_angle)
    state.roll_without_slip(PARAMS)
    ticks = int(round(math.pi / 2 * radius / 1.0 / PARAMS.physics_step))  # a quarter circle
    state = step_vehicle(state, 1.0, cruise_throttle(1.0, 1.0, PARAMS), ticks, PARAMS)
    # turning right from heading +x: a quarter circle ends at (R, -R) heading -y
    assert state.x == pytest.approx(radius, rel=2e-3)
    assert state.y == pytest.approx(-radius, rel=2e-3)
    assert state.yaw == pytest.approx(-math.pi / 2, abs=2e-3)
    assert state.speed == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("speed", [10.0, 15.0, 20.0])
def test_steady_cornering_follows_the_understeer_gradient(speed: float) -> None:
    # with grip to spare the tyres are linear: the steady yaw rate of the linear single-track
    # model is r = v delta / (L + K v^2), K the understeer gradient
    delta = 0.02
    state = _corner(VehicleState(0, 0, 0, speed, wheel_angle=delta), delta, speed, 10.0, 100.0)
    gradient = PARAMS.mass / PARAMS.wheelbase * (1.4 / 60_000 - 1.2 / 80_000)
    assert PARAMS.understeer_gradient == pytest.approx(gradient)
    expected = state.speed * delta / (PARAMS.wheelbase + gradient * state.speed**2)
    assert state.yaw_rate == pytest.approx(expected, rel=2e-3)
    # the understeer is not small at these speeds: a kinematic car would turn much harder
    assert state.yaw_rate < 0.9 * state.speed * delta / PARAMS.wheelbase


def test_asking_for_more_grip_than_the_road_has_runs_wide_without_spinning() -> None:
    # the lake's tightest bend (36 m) at 14 m/s asks for 5.4 m/s^2; packed snow gives 2.9
    speed, radius, snow = 14.0, 36.0, 0.3
    delta = PARAMS.wheelbase / radius + PARAMS.understeer_gradient * speed**2 / radius
    state = _corner(VehicleState(0, 0, 0, speed, wheel_angle=delta), delta, speed, 8.0, snow)
    limit = snow * GRAVITY / state.speed  # the yaw rate of a path at mu g
    assert state.yaw_rate <= limit * 1.001
    assert state.yaw_rate > 0.9 * limit  # still turning at the limit (understeer, not a spin)
    assert abs(state.lateral_speed) < 0.1 * state.speed  # no spin: small body slip
    # on dry asphalt the same bend is driven: the path's radius is the bend's
    dry = _corner(VehicleState(0, 0, 0, speed, wheel_angle=delta), delta, speed, 8.0, 1.0)
    assert dry.speed / dry.yaw_rate == pytest.approx(radius, rel=0.15)


@settings(max_examples=40, deadline=None)
@given(
    friction=st.floats(0.1, 1.0),
    speed=st.floats(3.5, 25.0),
    commands=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=30),
)
def test_the_tyres_never_give_more_lateral_force_than_the_axle_limits(
    friction: float, speed: float, commands: list[float]
) -> None:
    # one tick at a time: v_y' + v_x r is the lateral force over the mass (above dynamic_above);
    # the axles give at most mu F_z each, the rear rear_grip times more
    p = PARAMS
    mu_g = friction * p.dry_friction * GRAVITY
    bound = mu_g * (p.cg_to_rear + p.rear_grip * p.cg_to_front) / p.wheelbase
    state = VehicleState(0.0, 0.0, 0.0, speed)
    hold = cruise_throttle(speed, speed, PARAMS)
    for command in commands:
        for _ in range(10):
            new = step_vehicle(state, command, hold, 1, PARAMS, friction)
            if state.speed < PARAMS.dynamic_above:
                return
            lateral = (new.lateral_speed - state.lateral_speed) / PARAMS.physics_step + (
                state.speed * state.yaw_rate
            )
            assert abs(lateral) <= bound * (1 + 1e-9)
            state = new


@settings(max_examples=60, deadline=None)
@given(slip=st.floats(-1.2, 1.2), limit=st.floats(1.0, 1e4))
def test_brush_tyre_is_odd_monotone_and_saturates_at_the_limit(slip: float, limit: float) -> None:
    stiffness = 60_000.0
    force = brush_force(slip, stiffness, limit)
    assert abs(force) <= limit
    assert brush_force(-slip, stiffness, limit) == pytest.approx(-force)
    assert abs(brush_force(slip * 1.1, stiffness, limit)) >= abs(force) - 1e-9
    # slope C at zero slip
    small = 1e-4 * limit / stiffness
    assert brush_force(small, stiffness, limit) == pytest.approx(stiffness * small, rel=1e-3)


@pytest.mark.parametrize("friction", [1.0, 0.3])
def test_braking_is_limited_by_the_grip(friction: float) -> None:
    state = step_vehicle(VehicleState(0, 0, 0, 10.0), 0.0, -1.0, 20, PARAMS, friction)
    # ABS uses at most longitudinal_grip of mu g (8 m/s^2 of brakes are more than that), and
    # the drag adds its share
    expected = PARAMS.longitudinal_grip * friction * GRAVITY + PARAMS.drag * 10.0
    assert (10.0 - state.speed) / 0.1 == pytest.approx(expected, rel=0.01)


def test_the_steering_actuator_is_rate_limited_then_lags() -> None:
    target = -PARAMS.max_wheel_angle  # full right
    state = step_vehicle(VehicleState(0, 0, 0, 8.0), 1.0, 0.0, 20, PARAMS)  # 0.1 s
    # far from the target the lag asks for more than the rate limit allows
    assert state.wheel_angle == pytest.approx(-PARAMS.steering_rate * 0.1)
    # with a fast steering rack the discrete first-order lag is exact: 1 - (1 - h / tau)^n
    fast = replace(PARAMS, steering_rate=100.0)
    ticks = int(round(fast.steering_lag / fast.physics_step))
    state = step_vehicle(VehicleState(0, 0, 0, 8.0), 1.0, 0.0, ticks, fast)
    share = 1.0 - (1.0 - fast.physics_step / fast.steering_lag) ** ticks
    assert state.wheel_angle == pytest.approx(target * share)
    assert share == pytest.approx(1.0 - math.exp(-1.0), abs=0.01)  # about 63 % after tau


def _drive(fps: float, latency: int, frames: int, steering: float) -> LaneKeepingSimulator:
    vehicle = replace(PARAMS, latency_periods=latency)
    sim = LaneKeepingSimulator(Track.oval(), fps=fps, render=False, vehicle=vehicle)
    sim.reset(0)
    for _ in range(frames):
        sim.step(steering, cruise_throttle(sim.state.speed, 8.0, vehicle))
    return sim


def test_commands_reach_the_car_one_control_period_late() -> None:
    late = _drive(20.0, 1, 1, 1.0)
    assert late.state.wheel_angle == 0.0  # the first period still ran the command in flight
    assert _drive(20.0, 1, 2, 1.0).state.wheel_angle < 0.0
    assert _drive(20.0, 0, 1, 1.0).state.wheel_angle < 0.0
    obs = late.step(0.0, 0.0)
    assert obs.steering == 1.0  # what the car did in that period: the command of a frame ago


def test_the_physics_step_does_not_depend_on_the_camera_rate() -> None:
    # the same commands held for 2 s: at 20 Hz and at 10 Hz the car ends in the same state
    # (the cruise throttle is recomputed per frame, so hold it constant here)
    def run(fps: float) -> VehicleState:
        sim = LaneKeepingSimulator(
            Track.oval(), fps=fps, render=False, vehicle=replace(PARAMS, latency_periods=0)
        )
        sim.reset(0)
        for _ in range(int(2 * fps)):
            sim.step(0.3, 0.1)
        return sim.state

    assert run(20.0) == run(10.0)


def test_bad_vehicle_parameters_are_refused() -> None:
    with pytest.raises(ConfigError, match="latency_periods"):
        VehicleParams(latency_periods=-1)
    with pytest.raises(ConfigError, match="kinematic_below"):
        VehicleParams(kinematic_below=5.0, dynamic_above=3.0)
    with pytest.raises(ConfigError, match="mass"):
        VehicleParams(mass=0.0)
