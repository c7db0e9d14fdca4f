"""Render the documentation frames: one nominal frame and one per condition, as PNG files.

``scripts/sim_gallery.py docs/images`` regenerates ``docs/images/sim_*.png``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from workbench.sim.conditions import parse_condition
from workbench.sim.simulator import LaneKeepingSimulator
from workbench.sim.track import make_track

GALLERY = {
    "nominal": "nominal",
    "fog": "fog:0.6",
    "rain": "rain:0.8",
    "snow": "snow:0.8",
    "night": "night:1",
    "night_fog": "night:1+fog:0.5",
}


def render_frame(condition: str, track: str = "lake", s: float = 40.0, seed: int = 0) -> np.ndarray:
    """One ``(160, 320, 3)`` RGB frame at ``s`` metres along ``track`` under ``condition``."""
    sim = LaneKeepingSimulator(make_track(track), parse_condition(condition), start_s=s)
    image = sim.reset(seed).image
    assert image is not None  # the simulator renders
    return image


def write_gallery(folder: Path, track: str = "lake", s: float = 40.0) -> list[Path]:
    """Write ``sim_<name>.png`` for each gallery entry, ``sim_conditions.png`` (all in one
    labelled grid) and ``sim_tracks.png`` (maps of the presets); return the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    frames = []
    for name, condition in GALLERY.items():
        image = render_frame(condition, track, s)
        frames.append((name, condition, image))
        path = folder / f"sim_{name}.png"
        cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        paths.append(path)
    tiles = []
    for _name, condition, image in frames:
        tile = image.copy()
        cv2.putText(
            tile,
            condition,
            (6, 16),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
        tiles.append(tile)
    rows = [np.hstack(tiles[i : i + 2]) for i in range(0, len(tiles), 2)]
    grid = np.vstack(rows)
    path = folder / "sim_conditions.png"
    cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    paths.append(path)
    path = folder / "sim_tracks.png"
    cv2.imwrite(str(path), cv2.cvtColor(track_maps(), cv2.COLOR_RGB2BGR))
    paths.append(path)
    return paths


def track_maps(size: int = 240) -> np.ndarray:
    """Top-down maps of the presets side by side (the road texture, scaled), start marked."""
    from workbench.sim.camera import GroundRenderer
    from workbench.sim.track import PRESETS

    tiles = []
    for name in PRESETS:
        track = make_track(name)
        renderer = GroundRenderer(track)
        level = min(3, len(renderer.pyramid) - 1)
        texture = np.ascontiguousarray(renderer.pyramid[level][..., :3])
        scale = size / max(texture.shape[:2])
        tile = np.full((size, size, 3), 255, np.uint8)
        small = cv2.resize(texture, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        tile[: small.shape[0], : small.shape[1]] = small
        x, y, heading = track.pose_at(0.0)
        texel = renderer.camera.texel * (1 << level) / scale
        px = (int((x - renderer._x0) / texel), int((renderer._y1 - y) / texel))
        tip = (int(px[0] + 18 * np.cos(heading)), int(px[1] - 18 * np.sin(heading)))
        cv2.arrowedLine(tile, px, tip, (220, 30, 30), 2, cv2.LINE_AA, tipLength=0.4)
        cv2.putText(
            tile,
            f"{name} ({track.length:.0f} m)",
            (6, 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
        tiles.append(tile)
    return np.hstack(tiles)
