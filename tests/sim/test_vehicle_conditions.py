from __future__ import annotations

import math

import pytest

from workbench.errors import ConfigError
from workbench.sim.conditions import parse_condition
from workbench.sim.vehicle import VehicleParams, VehicleState, cruise_throttle, step_bicycle


def test_full_right_steer_drives_a_clockwise_circle_of_the_minimum_radius() -> None:
    params = VehicleParams()
    state = VehicleState(0.0, 0.0, 0.0, 5.0)
    radius = params.wheelbase / math.tan(params.max_wheel_angle)
    quarter = math.pi / 2 * radius / 5.0  # seconds for a quarter circle
    steps = 100
    for _ in range(steps):
        state = step_bicycle(
            state, 1.0, cruise_throttle(state.speed, 5.0, params), quarter / steps, params
        )
    # turning right from heading +x: a quarter circle ends at (R, -R) heading -y
    assert state.x == pytest.approx(radius, rel=1e-3)
    assert state.y == pytest.approx(-radius, rel=1e-3)
    assert state.yaw == pytest.approx(-math.pi / 2, abs=1e-3)


def test_straight_ahead_and_speed_controller() -> None:
    params = VehicleParams()
    state = VehicleState(0.0, 0.0, 0.0, 0.0)
    for _ in range(400):
        state = step_bicycle(state, 0.0, cruise_throttle(state.speed, 8.0, params), 0.05, params)
    assert state.speed == pytest.approx(8.0, abs=0.05)
    assert state.y == 0.0 and state.yaw == 0.0
    assert cruise_throttle(8.0, 0.0, params) == -1.0  # a stop command brakes hard


def test_parse_condition_fixed_ramp_and_combination() -> None:
    assert parse_condition("nominal").name == "nominal"
    assert parse_condition("").intensity(0.5) == 0.0
    fog = parse_condition("fog:0.4")
    assert (fog.name, fog.intensity(0.0), fog.intensity(1.0), fog.ramped) == (
        "fog",
        0.4,
        0.4,
        False,
    )
    ramp = parse_condition("fog:ramp(0,1)")
    assert ramp.ramped and ramp.intensity(0.25) == pytest.approx(0.25)
    combo = parse_condition("Night + fog:ramp(0.2, 0.6)")
    assert combo.name == "night+fog"
    assert combo.intensities(0.5) == {"night": 1.0, "fog": pytest.approx(0.4)}
    assert combo.intensity(0.5) == 1.0  # the logged intensity is the largest term's
    assert parse_condition(combo.spec()) == combo


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("hail", "unknown effect 'hail'"),
        ("fog:1.5", r"\[0, 1\]"),
        ("fog+fog", "twice"),
        ("fog:x", "not a number"),
    ],
)
def test_bad_conditions_say_what_is_wrong(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_condition(text)
