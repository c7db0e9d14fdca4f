"""The camera, lens, road, mounting and timing faults: each changes what it should, the way it
would in the world, seeded and deterministic, from the CLI to the log."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from tests.sim.sim_factories import START, frame, oval_scene
from workbench.io import LogReader, channels, read_frame_table
from workbench.sim import EpisodeSpec, ExpertDriver, build_simulator, run_episode
from workbench.sim.camera import M_MARKING
from workbench.sim.conditions import parse_condition
from workbench.sim.drivers import ConstantDriver
from workbench.sim.simulator import LaneKeepingSimulator
from workbench.sim.track import make_track
from workbench.sim.weather import EFFECTS, apply_weather

runner = CliRunner()
WEATHER = ("fog", "rain", "snow", "night")
FAULTS = [name for name in EFFECTS if name not in WEATHER]
TIMING = ("frame_drop", "latency")
PICTURE_FAULTS = [name for name in FAULTS if name not in TIMING]


def test_there_are_sixteen_faults() -> None:
    assert sorted(FAULTS) == sorted(
        ["noise", "overexposure", "underexposure", "jpeg", "pixelate"]  # sensor
        + ["motion_blur", "defocus", "glare", "lens_dirt"]  # optics
        + ["camera_shift", "camera_tilt"]  # mounting
        + ["faded_markings", "low_contrast", "shadow"]  # road
        + ["frame_drop", "latency"]  # timing
    )


def _luma(image: np.ndarray) -> np.ndarray:
    return image @ np.array([0.299, 0.587, 0.114])


@pytest.fixture(scope="module")
def scene() -> dict[str, np.ndarray]:
    """The oval's nominal scene, with only clear-cut road pixels within 25 m."""
    scene = oval_scene()
    near = scene["ground"] & (scene["distance"] < 25)
    scene["asphalt"] = scene["asphalt"] & near
    scene["marking"] = near & (scene["code"] > M_MARKING - 20)
    return scene


@pytest.mark.parametrize("name", FAULTS)
def test_simulate_runs_every_fault_from_the_cli_and_logs_it(tmp_path: Path, name: str) -> None:
    out = tmp_path / f"{name}.mcap"
    args = ["simulate", "--track", "oval", "--duration", "0.3", "--condition", f"{name}:0.8"]
    result = runner.invoke(app, [*args, "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    with LogReader(out) as reader:
        assert list(reader.iter_json(channels.CONDITION)) == [(0, {"name": name, "intensity": 0.8})]
    assert read_frame_table(out).df.height == 6


@pytest.mark.parametrize("name", PICTURE_FAULTS)
def test_each_picture_fault_changes_the_frame_and_follows_its_seed(scene: dict, name: str) -> None:
    faulty = frame(f"{name}:0.8", seed=5)
    assert np.abs(faulty - scene["nominal"]).mean() > 0.5
    assert np.array_equal(faulty, frame(f"{name}:0.8", seed=5))
    assert np.array_equal(frame(f"{name}:0"), scene["nominal"])  # at 0: no effect


@pytest.mark.parametrize("name", ["noise", "lens_dirt"])
def test_random_faults_draw_from_the_run_seed(name: str) -> None:
    assert not np.array_equal(frame(f"{name}:0.8", seed=1), frame(f"{name}:0.8", seed=2))


def test_exposure_brightens_and_darkens_on_the_camera_curve(scene: dict) -> None:
    asphalt = scene["nominal"][scene["asphalt"]].mean()
    # +3 EV on a gamma-2.2 response multiplies grey levels by 8 ** (1 / 2.2) = 2.57
    over = frame("overexposure:1")[scene["asphalt"]].mean()
    assert over == pytest.approx(min(255.0, asphalt * 8 ** (1 / 2.2)), rel=0.03)
    under = frame("underexposure:1")[scene["asphalt"]].mean()
    assert under == pytest.approx(asphalt / 16 ** (1 / 2.2), rel=0.05)
    assert frame("overexposure:1")[scene["sky"]][:, 2].min() == 255  # the blue sky clips


def test_noise_has_the_stated_standard_deviation(scene: dict) -> None:
    mask = scene["asphalt"]
    grey = scene["nominal"][mask].mean()
    residual = frame("noise:1", seed=3)[mask] - scene["nominal"][mask]
    # read noise 12 grey levels, shot noise of variance 1 per grey level of signal
    assert residual.std() == pytest.approx(math.sqrt(12**2 + grey), rel=0.08)
    assert abs(residual.mean()) < 1.0
    half = frame("noise:0.5", seed=3)[mask] - scene["nominal"][mask]
    assert half.std() == pytest.approx(math.sqrt(6**2 + 0.5 * grey), rel=0.08)


def test_pixelate_makes_blocks_of_the_stated_size() -> None:
    image = frame("pixelate:1")  # 8 px blocks: 40 x 20 of them
    blocks = image.reshape(20, 8, 40, 8, 3)
    assert np.ptp(blocks, axis=(1, 3)).max() == 0


def test_jpeg_artefacts_grow_as_the_quality_falls(scene: dict) -> None:
    errors = [np.abs(frame(f"jpeg:{i}") - scene["nominal"]).mean() for i in (0.3, 0.6, 1.0)]
    assert errors[0] < errors[1] < errors[2]


def _sharpness(image: np.ndarray) -> float:
    return float(cv2.Laplacian(_luma(image).astype(np.float32), cv2.CV_32F).var())


def test_defocus_blurs_more_as_the_disc_grows(scene: dict) -> None:
    values = [_sharpness(frame(f"defocus:{i}")) for i in (0.2, 0.6, 1.0)]
    assert _sharpness(scene["nominal"]) > values[0] > values[1] > values[2]


def test_motion_blur_follows_the_car_s_speed() -> None:
    sim = LaneKeepingSimulator(make_track("oval"), start_s=START)
    view = sim.renderer.render(sim.state.x, sim.state.y, sim.state.yaw)
    blur = {"motion_blur": 1.0}

    def at(speed: float) -> np.ndarray:
        rng = np.random.default_rng(0)
        return apply_weather(view, sim._maps, blur, rng, speed=speed).astype(np.float64)

    still = apply_weather(view, sim._maps, {}, np.random.default_rng(0)).astype(np.float64)
    assert np.array_equal(at(0.0), still)  # a parked car does not smear
    rows = slice(120, 140)  # near road: the largest image motion
    sharp = _sharpness(still[rows])
    assert sharp > _sharpness(at(4.0)[rows]) > _sharpness(at(12.0)[rows])
    far = slice(50, 60)  # near the horizon the ground hardly moves
    assert np.abs(at(12.0)[far] - still[far]).mean() < np.abs(at(12.0)[rows] - still[rows]).mean()


def test_glare_veils_the_frame_and_lowers_the_markings_contrast(scene: dict) -> None:
    glare = frame("glare:1")
    marking, asphalt = scene["marking"], scene["asphalt"]

    def contrast(image: np.ndarray) -> float:
        luma = _luma(image)
        return (luma[marking].mean() - luma[asphalt].mean()) / luma[asphalt].mean()

    assert (glare >= scene["nominal"]).all()  # glare only adds light
    assert _luma(glare).mean() > _luma(scene["nominal"]).mean() + 40
    assert contrast(glare) < 0.6 * contrast(scene["nominal"])


def test_lens_dirt_stays_put_over_a_run_and_builds_up_with_intensity() -> None:
    track = make_track("oval")
    sim = LaneKeepingSimulator(track, parse_condition("lens_dirt:1"), start_s=START)
    nominal = LaneKeepingSimulator(track, start_s=START)
    first, plain = sim.reset(4).image, nominal.reset(4).image
    for _ in range(20):
        later, plain_later = sim.step(0.0, 0.0).image, nominal.step(0.0, 0.0).image
    covered_first = np.abs(first.astype(int) - plain).max(axis=2) > 12
    covered_later = np.abs(later.astype(int) - plain_later).max(axis=2) > 12
    # the same blobs one second later, on the glass while the road moves behind them
    overlap = (covered_first & covered_later).sum() / max(covered_first.sum(), 1)
    assert covered_first.mean() > 0.1 and overlap > 0.8
    dirt = EFFECTS["lens_dirt"]
    shares = [(dirt.alpha(4, 160, 320, i)[0] > 0.1).mean() for i in (0.3, 0.6, 1.0)]
    assert 0 < shares[0] < shares[1] < shares[2]


def test_faded_markings_wear_the_stated_share_of_the_paint(scene: dict) -> None:
    marking = scene["marking"]
    nominal = _luma(scene["nominal"])[marking]
    asphalt = _luma(scene["nominal"])[scene["asphalt"]].mean()

    def worn_share(intensity: float) -> float:
        luma = _luma(frame(f"faded_markings:{intensity}"))[marking]
        # a pixel is worn when it has moved more than half-way to the asphalt
        return float(((nominal - luma) > 0.5 * (nominal - asphalt)).mean())

    shares = [worn_share(i) for i in (0.3, 0.6, 1.0)]
    assert shares[0] < shares[1] < shares[2]
    assert shares[2] > 0.7 and abs(shares[1] - 0.54) < 0.25  # 0.9 i of the paint, roughly
    unchanged = frame("faded_markings:1")[scene["asphalt"]]
    # bare asphalt stays as it was (but for the odd pixel that a line's rim reaches)
    assert (np.abs(unchanged - scene["nominal"][scene["asphalt"]]) > 1).mean() < 0.01


def test_faded_markings_are_fixed_to_the_road() -> None:
    """The wear is part of the road, not drawn per run: runs of other seeds see the same
    worn pieces at the same place."""
    a, b = frame("faded_markings:0.6", seed=1), frame("faded_markings:0.6", seed=9)
    assert np.array_equal(a, b)


def test_low_contrast_keeps_a_tenth_of_the_markings_contrast(scene: dict) -> None:
    low = frame("low_contrast:1")
    marking, asphalt = scene["marking"], scene["asphalt"]
    before = scene["nominal"][marking].mean() - scene["nominal"][asphalt].mean()
    after = low[marking].mean() - low[asphalt].mean()
    assert after == pytest.approx(0.1 * before, abs=0.05 * before)
    # the pavement is 40 grey levels paler (sun-bleached)
    assert low[asphalt].mean() == pytest.approx(scene["nominal"][asphalt].mean() + 38.7, abs=3)


def test_shadows_darken_parts_of_the_ground_by_the_stated_depth(scene: dict) -> None:
    ratio = _luma(frame("shadow:1", start_s=60.0)) / np.maximum(
        _luma(frame("nominal", start_s=60.0)), 1.0
    )
    lit = ratio[scene["ground"]]
    assert (lit > 0.95).mean() > 0.2  # sunlit patches
    assert (lit < 0.5).mean() > 0.05  # shadows
    assert lit.min() > 0.25 - 0.03  # a quarter of the light is left in full shadow
    ground = scene["ground"]
    day = frame("shadow:1", start_s=60.0)[ground].sum()
    day /= frame("nominal", start_s=60.0)[ground].sum()
    night = frame("shadow:1+night:1", start_s=60.0)[ground].sum()
    night /= frame("night:1", start_s=60.0)[ground].sum()
    assert day < 0.85 and night > 0.97  # no sun at night, no shadow


def test_camera_shift_renders_from_the_offset_camera() -> None:
    sim = LaneKeepingSimulator(make_track("oval"), parse_condition("camera_shift:1"), start_s=START)
    image = sim.reset(0).image
    state = sim.state
    shifted = sim.renderer.render(
        state.x + math.sin(state.yaw), state.y - math.cos(state.yaw), state.yaw
    )
    assert np.array_equal(image, cv2.cvtColor(shifted, cv2.COLOR_RGBA2RGB))


def test_camera_tilt_lowers_and_slants_the_horizon(scene: dict) -> None:
    def horizon(image: np.ndarray, column: int) -> int:
        # the first row below the blue sky in the column (the bonnet is blue too: from the top)
        blue = image[:, column, 2] > image[:, column, 1] + 25
        return int(np.flatnonzero(~blue)[0])

    nominal, tilted = scene["nominal"], frame("camera_tilt:1")
    # pitched 4 degrees up: the horizon moves down by about focal * tan(4 deg) = 11 px
    middle = horizon(tilted, 160) - horizon(nominal, 160)
    assert 8 <= middle <= 14
    # rolled 6 degrees: across 300 px the horizon drops by about 300 * tan(6 deg) = 32 px
    slant = abs(horizon(tilted, 10) - horizon(tilted, 310))
    assert 24 <= slant <= 40 and abs(horizon(nominal, 10) - horizon(nominal, 310)) <= 2


def test_frame_drop_repeats_the_stated_share_of_frames() -> None:
    def repeats(seed: int) -> list[bool]:
        sim = LaneKeepingSimulator(make_track("oval"), parse_condition("frame_drop:1"))
        previous = sim.reset(seed).image
        out = []
        for _ in range(200):
            image = sim.step(0.0, 0.0).image
            out.append(bool(np.array_equal(image, previous)))
            previous = image
        return out

    first = repeats(1)
    assert 0.65 < np.mean(first) < 0.85  # 75 % of the frames at intensity 1
    assert first == repeats(1) and first != repeats(2)


def _trace(spec: EpisodeSpec, driver, what) -> np.ndarray:  # noqa: ANN001
    """``what(obs)`` at every frame of a physics-only run of ``spec``."""
    sim = build_simulator(spec, render=False)
    seen = []

    class Watch:
        def start(self, spec, recorder) -> None:  # noqa: ANN001
            pass

        def on_step(self, obs, steering: float) -> None:  # noqa: ANN001
            seen.append(what(obs))

        def finish(self) -> None:
            pass

    run_episode(spec, driver, simulator=sim, monitors=[Watch()])
    return np.array(seen)


def _steering_onset(condition: str) -> int:
    """The first frame whose applied steering shows a command given from frame 10 on."""

    class StepAtTen(ConstantDriver):
        def act(self, obs) -> float:  # noqa: ANN001
            return 0.5 if obs.frame >= 10 else 0.0

    spec = EpisodeSpec(track="oval", condition=condition, duration_s=2.0)
    seen = _trace(spec, StepAtTen(0.0), lambda obs: obs.steering)
    return int(np.flatnonzero(seen > 0)[0])


def test_latency_delays_the_actuation_by_the_stated_time() -> None:
    # one frame period of built-in lag: the command of frame 10 acts during the step from
    # frame 11, which frame 12 reports; 300 ms more at intensity 1 is 6 frames at 20 Hz
    assert _steering_onset("nominal") == 12
    assert _steering_onset("latency:0.5") == 15
    assert _steering_onset("latency:1") == 18


def test_latency_changes_the_trajectory_even_below_one_frame() -> None:
    def path(condition: str) -> np.ndarray:
        spec = EpisodeSpec(track="lake", condition=condition, duration_s=10.0)
        return _trace(spec, ExpertDriver(make_track("lake")), lambda obs: (obs.x, obs.y))

    nominal = path("nominal")
    assert np.array_equal(nominal, path("latency:0"))
    assert np.abs(path("latency:0.1") - nominal).max() > 1e-4  # 30 ms: part of a frame
    assert np.array_equal(path("latency:1"), path("latency:1"))


def test_a_ramped_fault_logs_its_rising_intensity_every_frame(tmp_path: Path) -> None:
    out = tmp_path / "ramp.mcap"
    args = ["simulate", "--track", "oval", "--duration", "1", "--condition", "noise:ramp(0,1)"]
    result = runner.invoke(app, [*args, "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    with LogReader(out) as reader:
        messages = list(reader.iter_json(channels.CONDITION))
    assert len(messages) == 20 and {m["name"] for _, m in messages} == {"noise"}
    intensity = np.array([m["intensity"] for _, m in messages])
    assert intensity[0] == 0.0 and intensity[-1] == pytest.approx(1.0)
    assert np.all(np.diff(intensity) > 0)


def test_faults_combine_with_the_weather_and_with_each_other(scene: dict) -> None:
    assert parse_condition("fog+lens_dirt:0.5").spec() == "fog:1+lens_dirt:0.5"
    fog = frame("fog:0.5")
    both = frame("fog:0.5+lens_dirt:1")
    assert not np.array_equal(fog, both) and not np.array_equal(both, frame("lens_dirt:1"))
    ramp = parse_condition("camera_tilt:ramp(0,1)+latency:0.5")
    assert ramp.ramped and ramp.intensities(0.5) == {"camera_tilt": 0.5, "latency": 0.5}


def test_road_detail_effects_need_the_detail() -> None:
    sim = LaneKeepingSimulator(make_track("oval"), start_s=START)
    view = sim.renderer.render(sim.state.x, sim.state.y, sim.state.yaw)
    with pytest.raises(ValueError, match="detail"):
        apply_weather(view, sim._maps, {"shadow": 1.0}, np.random.default_rng(0))
