"""Frames of the oval for the rendering tests: one frame under a condition, and the nominal
scene's per-pixel masks (ground, grass, asphalt, markings, sky) from the material code."""

from __future__ import annotations

import numpy as np

from workbench.sim.camera import M_ASPHALT, M_MARKING
from workbench.sim.conditions import parse_condition
from workbench.sim.simulator import LaneKeepingSimulator
from workbench.sim.track import make_track

START = 8.0  # metres along the oval's first straight


def frame(condition: str, seed: int = 0, start_s: float = START) -> np.ndarray:
    """The first frame of a run on the oval from ``start_s``, float64 RGB."""
    sim = LaneKeepingSimulator(make_track("oval"), parse_condition(condition), start_s=start_s)
    image = sim.reset(seed).image
    assert image is not None  # the simulator renders
    return image.astype(np.float64)


def oval_scene() -> dict[str, np.ndarray]:
    """The nominal frame at :data:`START` and its masks."""
    sim = LaneKeepingSimulator(make_track("oval"), start_s=START)
    view = sim.renderer.render(sim.state.x, sim.state.y, sim.state.yaw)
    lookup = sim.renderer.lookup
    ground = ~lookup.sky & ~lookup.hood
    code = view[..., 3]
    return {
        "nominal": frame("nominal"),
        "distance": lookup.distance,
        "ground": ground,
        # the car sits on the centre of a straight: beyond road and shoulder is grass
        "grass": ground & (code == 0) & (np.abs(lookup.left) > 5.0) & (lookup.distance < 20),
        # material codes blend at edges and in the mipmaps: keep clear-cut pixels
        "asphalt": ground & (np.abs(code.astype(int) - M_ASPHALT) < 10),
        "marking": ground & (code > M_MARKING - 70),
        "sky": lookup.sky,
        "code": code,
    }
