from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.errors import ConfigError
from workbench.sim.track import PRESETS, Track, make_track


@pytest.fixture(scope="module")
def oval() -> Track:
    # straights of 60 m at y = -25 (heading +x) and y = +25 (heading -x), half circles of 25 m
    return Track.oval(straight=60.0, radius=25.0)


def test_cte_on_straight_is_signed_lateral_offset(oval: Track) -> None:
    # on the bottom straight the car heads +x, so its right is -y
    assert oval.project(0.0, -26.0).cte == pytest.approx(1.0, abs=1e-9)
    assert oval.project(0.0, -24.5).cte == pytest.approx(-0.5, abs=1e-9)
    assert oval.project(0.0, -25.0).cte == pytest.approx(0.0, abs=1e-9)
    # on the top straight it heads -x: right is +y
    assert oval.project(5.0, 27.0).cte == pytest.approx(2.0, abs=1e-9)


def test_cte_in_curve_is_radial_distance(oval: Track) -> None:
    # the right half circle is centred at (30, 0); the track turns left, so outside = right
    for angle in (-1.0, 0.0, 0.7):
        for radius, expected in ((26.5, 1.5), (23.0, -2.0)):
            x, y = 30 + radius * math.cos(angle), radius * math.sin(angle)
            assert oval.project(x, y).cte == pytest.approx(expected, abs=2e-3)


def test_progress_along_straight_and_lap_length(oval: Track) -> None:
    assert oval.length == pytest.approx(120 + 2 * math.pi * 25, rel=1e-4)
    start = oval.project(-30.0, -25.0).s
    assert oval.project(-20.0, -25.3).s - start == pytest.approx(10.0, abs=1e-9)


def test_reverse_flips_the_sign_of_cte(oval: Track) -> None:
    back = oval.reversed()
    assert back.project(0.0, -26.0).cte == pytest.approx(-1.0, abs=1e-9)
    assert back.length == pytest.approx(oval.length)


def test_pose_at_matches_projection(oval: Track) -> None:
    for s in (3.0, 70.0, 150.0, oval.length - 1.0):
        x, y, heading = oval.pose_at(s)
        proj = oval.project(x, y)
        assert proj.s == pytest.approx(s, abs=1e-6)
        assert abs(proj.cte) < 1e-9
        assert proj.heading == pytest.approx(heading, abs=1e-9)


@pytest.mark.parametrize("name", PRESETS)
def test_presets_are_drivable_loops(name: str) -> None:
    track = make_track(name)
    assert 250 < track.length < 500
    assert np.max(np.abs(track.curvature_smooth())) < 1 / 15
    assert track.clearance() > 2 * (track.half_width + track.shoulder)


@settings(max_examples=5, deadline=None)
@given(st.integers(min_value=0, max_value=10_000))
def test_generated_tracks_respect_the_curvature_bound(seed: int) -> None:
    track = make_track(f"seed:{seed}")
    assert np.max(np.abs(track.curvature_smooth())) <= 1 / 22.0 + 1e-9
    assert track.clearance() > 2 * (track.half_width + track.shoulder) + 4.0
    # the same seed is the same track
    assert np.array_equal(Track.generate(seed).points, track.points)


def test_unknown_track_lists_the_options() -> None:
    with pytest.raises(ConfigError, match="lake, twisty, oval"):
        make_track("monza")
    with pytest.raises(ConfigError):
        make_track("seed:x")


def _brute_force_distance(track: Track, x: float, y: float) -> float:
    a = track.points
    b = np.roll(a, -1, axis=0)
    ab = b - a
    t = np.clip(((np.array([x, y]) - a) * ab).sum(axis=1) / (ab**2).sum(axis=1), 0, 1)
    foot = a + ab * t[:, None]
    return float(np.hypot(*(np.array([x, y]) - foot).T).min())


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(["lake", "twisty"]),
    st.floats(min_value=0.0, max_value=1.0),
    st.floats(min_value=-8.0, max_value=8.0),
)
def test_projection_is_the_exact_distance_to_the_centreline(
    name: str, fraction: float, offset: float
) -> None:
    track = make_track(name)
    x, y, heading = track.pose_at(fraction * track.length)
    # a point `offset` metres to the right of the road at that spot
    px, py = x + offset * math.sin(heading), y - offset * math.cos(heading)
    proj = track.project(px, py)
    assert abs(proj.cte) == pytest.approx(_brute_force_distance(track, px, py), abs=1e-9)
    assert proj.cte == pytest.approx(offset, abs=0.02)  # bends of >= 15 m radius: tiny foot shift


def test_lake_is_gentle_and_twisty_bends_both_ways() -> None:
    lake = make_track("lake").curvature_smooth()
    twisty = make_track("twisty").curvature_smooth()
    assert np.abs(lake).max() < 1 / 30 and lake.min() > -1 / 200  # left bends only, wide
    assert twisty.max() > 1 / 20 and twisty.min() < -1 / 20  # tight bends to the left and right
