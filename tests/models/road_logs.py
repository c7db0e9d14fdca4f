"""Tiny synthetic driving logs whose camera frames encode the steering (a bright lane line
whose position follows the label), written through the real :class:`LogWriter`."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from workbench.io import LogWriter, SimulationInfo
from workbench.io import channels as ch


def road_frame(steering: float, height: int = 160, width: int = 320) -> np.ndarray:
    """A 160x320 RGB frame: blue sky, grey road, a white line at ``x = W/2 + steering * W/3``."""
    frame = np.full((height, width, 3), (90, 90, 90), dtype=np.uint8)
    frame[: height * 60 // 160] = (120, 170, 230)
    x = int(width / 2 + steering * width / 3)
    frame[height * 60 // 160 :, max(0, x - 6) : x + 6] = 255
    return frame


def write_road_log(path: Path, n_frames: int = 48, seed: int = 0, fps: float = 20.0) -> Path:
    """A nominal log of ``n_frames`` frames with steering drawn uniformly in [-0.6, 0.6]."""
    rng = np.random.default_rng(seed)
    steering = rng.uniform(-0.6, 0.6, n_frames)
    info = SimulationInfo(
        name=path.stem, benchmark="test", role="nominal", origin="test-road", fps=fps, seed=seed
    )
    with LogWriter(path, info) as log:
        log.condition(0, "nominal", 0.0)
        for i, value in enumerate(steering):
            t = int(round(i * 1e9 / fps))
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(road_frame(value), cv2.COLOR_RGB2BGR))
            assert ok
            log.camera(t, jpeg.tobytes())
            log.scalar(ch.STEERING, t, float(value))
            log.flag(ch.OFF_TRACK, t, False)
    return path
