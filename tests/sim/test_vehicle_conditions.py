from __future__ import annotations

import pytest

from workbench.errors import ConfigError
from workbench.sim.conditions import parse_condition
from workbench.sim.weather import EFFECTS, road_grip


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


@pytest.mark.parametrize(
    ("intensities", "grip"),
    [
        ({}, 1.0),  # nominal: dry asphalt
        ({"fog": 1.0}, 1.0),  # fog and night change what the camera sees, not the road
        ({"night": 1.0}, 1.0),
        ({"rain": 1.0}, 0.6),  # heavy rain: a wet road
        ({"rain": 0.5}, 0.8),  # linear in the intensity
        ({"snow": 1.0}, 0.3),  # packed snow
        ({"snow": 0.5}, 0.65),
        ({"rain": 1.0, "snow": 0.5}, 0.6),  # one road surface: the most slippery layer decides
        ({"snow": 0.0}, 1.0),
    ],
)
def test_road_grip_by_condition(intensities: dict[str, float], grip: float) -> None:
    assert road_grip(intensities) == pytest.approx(grip)


def test_every_registered_effect_has_a_grip_in_zero_one() -> None:
    for effect in EFFECTS.values():
        assert 0.0 < effect.grip(1.0) <= effect.grip(0.5) <= effect.grip(0.0) == 1.0
