"""Each condition changes the camera frame in the direction it would in the world."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.sim.sim_factories import frame, oval_scene
from workbench.sim.camera import M_ASPHALT
from workbench.sim.conditions import parse_condition
from workbench.sim.track import make_track


@pytest.fixture(scope="module")
def scene() -> dict[str, np.ndarray]:
    return oval_scene()


def _luma(image: np.ndarray) -> np.ndarray:
    return image @ np.array([0.299, 0.587, 0.114])


def test_nominal_frame_has_sky_road_markings_and_grass(scene: dict) -> None:
    image = scene["nominal"]
    assert image.shape == (160, 320, 3)
    sky = image[scene["sky"]]
    assert (sky[:, 2] > sky[:, 0] + 30).all()  # blue sky above the horizon
    grass = image[scene["grass"]]
    assert grass[:, 1].mean() > grass[:, 0].mean() + 30  # green
    luma = _luma(image)
    assert luma[scene["marking"]].mean() > luma[scene["asphalt"]].mean() + 80  # clear markings
    # the view looks along the road: asphalt straight ahead at the bottom centre
    assert (scene["code"][120, 100:220] >= M_ASPHALT).all()


def test_fog_lowers_contrast_with_distance(scene: dict) -> None:
    nominal = _luma(scene["nominal"])
    distance, ground = scene["distance"], scene["ground"]
    # narrow distance bands, so that the fog's own gradient with distance is not counted
    near = ground & (distance > 4) & (distance < 6)
    far = ground & (distance > 18) & (distance < 24)

    def contrast(image: np.ndarray, region: np.ndarray) -> float:
        return float(image[region].std())

    ratios = {}
    for intensity in (0.3, 0.8):
        fog = _luma(frame(f"fog:{intensity}"))
        ratios[intensity] = (
            contrast(fog, near) / contrast(nominal, near),
            contrast(fog, far) / contrast(nominal, far),
        )
        near_ratio, far_ratio = ratios[intensity]
        assert far_ratio < near_ratio < 1.0  # far away loses more contrast than near
    assert ratios[0.8][1] < ratios[0.3][1]  # denser fog, less contrast


def test_night_is_dark_with_lit_markings(scene: dict) -> None:
    nominal = _luma(scene["nominal"])
    night = _luma(frame("night"))
    assert night.mean() < 0.5 * nominal.mean()
    mid = (scene["distance"] > 12) & (scene["distance"] < 30)
    day_ratio = nominal[scene["marking"] & mid].mean() / nominal[scene["asphalt"] & mid].mean()
    night_ratio = night[scene["marking"] & mid].mean() / night[scene["asphalt"] & mid].mean()
    assert night_ratio > day_ratio  # retro-reflective markings stand out more than by day
    # the headlights light the road ahead more than the grass off to the side
    assert (
        night[scene["asphalt"] & (scene["distance"] < 8)].mean() > 3 * night[scene["grass"]].mean()
    )


def test_rain_darkens_and_blurs(scene: dict) -> None:
    nominal = scene["nominal"]
    rain = frame("rain:0.8")
    assert _luma(rain).mean() < _luma(nominal).mean()

    def sharpness(image: np.ndarray) -> float:
        return float(
            cv2.Laplacian(_luma(image).astype(np.float32), cv2.CV_32F)[scene["ground"]].var()
        )

    assert sharpness(rain) < 0.5 * sharpness(nominal)


def test_snow_whitens_the_ground_and_hides_the_markings(scene: dict) -> None:
    nominal = _luma(scene["nominal"])
    snow = _luma(frame("snow:0.8"))
    assert snow[scene["grass"]].mean() > nominal[scene["grass"]].mean() + 60
    gap_day = nominal[scene["marking"]].mean() - nominal[scene["asphalt"]].mean()
    gap_snow = snow[scene["marking"]].mean() - snow[scene["asphalt"]].mean()
    assert gap_snow < 0.6 * gap_day


def test_combination_applies_both_effects(scene: dict) -> None:
    fog = _luma(frame("fog:0.5"))
    night_fog = _luma(frame("night+fog:0.5"))
    assert night_fog.mean() < 0.5 * fog.mean()


def test_particles_follow_the_seed() -> None:
    assert np.array_equal(frame("snow:0.5", seed=3), frame("snow:0.5", seed=3))
    assert not np.array_equal(frame("snow:0.5", seed=3), frame("snow:0.5", seed=4))


def test_a_road_and_its_reverse_share_one_texture() -> None:
    from workbench.sim.camera import _build_texture

    track = make_track("oval")
    forward, origin = _build_texture(track, 0.1, 5.0)
    backward, origin_back = _build_texture(track.reversed(), 0.1, 5.0)
    assert origin == origin_back and np.array_equal(forward[0], backward[0])


def test_a_new_condition_is_one_class_and_its_registration(scene: dict) -> None:
    from workbench.errors import ConfigError
    from workbench.sim.weather import EFFECTS, WeatherEffect, WeatherFrame, register_effect

    class Dust(WeatherEffect):
        """A brown haze: the atmosphere stage only (an extinction and a colour)."""

        name = "dust"
        extinction = 0.2
        haze = np.array([150, 110, 60], np.float32)

    class Sepia(WeatherEffect):
        name = "sepia"

        def cover(self, frame: WeatherFrame, intensity: float) -> None:
            frame.blend(np.array([112, 66, 20], np.float32), 0.5 * intensity)

    with pytest.raises(ConfigError, match="unknown effect 'dust'"):
        parse_condition("dust:0.5")
    register_effect(Dust())
    register_effect(Sepia())
    try:
        with pytest.raises(ValueError, match="already registered"):
            register_effect(Dust())
        assert parse_condition("dust:ramp(0,1)+night").spec() == "dust:ramp(0,1)+night:1"
        dust, sepia = frame("dust:1"), frame("sepia:1")
        far = scene["ground"] & (scene["distance"] > 30)
        # far ground turns to the dust colour; the red-blue balance of the whole frame shifts
        assert np.abs(dust[far] - Dust.haze).mean() < 20
        assert (sepia[..., 0] - sepia[..., 2]).mean() > (
            scene["nominal"][..., 0] - scene["nominal"][..., 2]
        ).mean() + 40
        assert np.array_equal(frame("fog:0.5"), frame("fog:0.5+dust:0"))  # at 0: no effect
    finally:
        del EFFECTS["dust"], EFFECTS["sepia"]
