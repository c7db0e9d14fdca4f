"""Fallback controllers of the ``handover`` fail-safe: who steers while the network is not trusted.

- ``expert``: :class:`workbench.sim.drivers.ExpertDriver` without noise, on the true lane
  geometry: the stand-in for a human safety driver (it does not look at the image, so weather
  does not blind it; grip still limits it).
- ``lanekeeper``: :class:`LaneKeeper`, a classical, non-learned controller that finds the lane
  markings in the camera frame with OpenCV and steers to the centre between them. It sees the
  frame the network sees (fog, snow, night and all), which is the honest comparison.

Both are :class:`workbench.sim.drivers.Driver` objects, so either can also drive a whole run
(``workbench.monitoring.fallback.make_fallback`` + ``run_episode``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from workbench.errors import ConfigError, SettingError
from workbench.sim.observation import Observation
from workbench.sim.vehicle import VehicleParams

FALLBACKS = ("expert", "lanekeeper")


class LaneKeeper:
    """Lane keeping from the camera frame alone: marking pixels, their ground points, the lane
    centre as a quadratic in the forward distance, pure pursuit on it.

    Each frame:

    1. *marking pixels*: a white top-hat of the brightest channel (thin bright structures on a
       darker road, whatever the overall brightness, so it works at night and in fog where the
       contrast is lower), thresholded at ``contrast`` grey levels; connected components smaller
       than ``min_blob`` pixels (snow flakes, rain streak fragments) are dropped;
    2. *ground points*: each pixel is put on the ground plane through the calibrated camera
       (:func:`workbench.sim.camera.ground_lookup`: where the camera is and how it is tilted, as
       any lane-keeping system knows), between ``near`` and ``far`` metres ahead;
    3. *association*: relative to the centre line of the previous frame, a point about a
       half-width to the left is on the left edge line, to the right on the right edge line,
       near the centre on the dashed centre line; each gives an estimate of the lane centre;
    4. *fit*: a least-squares quadratic ``left = a + b f + c f^2`` through those estimates
       (blended with the previous fit, so a frame with few markings does not jerk the wheel);
    5. *steering*: pure pursuit to the centre point ``lookahead`` ahead.

    Args:
        half_width: distance of the edge lines from the lane centre, metres (the road's design
            width, 3 m on every track of the built-in simulator).
        vehicle: wheelbase and steering range.
        lookahead_s: pursuit look-ahead as time at the current speed (at least ``min_lookahead``).
    """

    name = "lanekeeper"
    sha256 = ""

    def __init__(
        self,
        *,
        half_width: float = 3.0,
        vehicle: VehicleParams | None = None,
        lookahead_s: float = 1.2,
        min_lookahead: float = 4.5,
        near: float = 2.5,
        far: float = 16.0,
        contrast: float = 18.0,
        min_blob: int = 6,
        smoothing: float = 0.5,
    ) -> None:
        if not (half_width > 0 and lookahead_s > 0 and min_lookahead > 0 and 0 < near < far):
            raise ConfigError("LaneKeeper: half_width, look-ahead and near < far must be > 0")
        if not 0 <= smoothing < 1:
            raise ConfigError(f"LaneKeeper: smoothing must be in [0, 1), got {smoothing}")
        from workbench.sim.camera import CameraParams, ground_lookup

        lookup = ground_lookup(CameraParams(), levels=1)
        self.half_width = half_width
        self.vehicle = vehicle or VehicleParams()
        self.lookahead_s, self.min_lookahead = lookahead_s, min_lookahead
        self.contrast, self.min_blob, self.smoothing = contrast, min_blob, smoothing
        self._forward, self._left = lookup.forward, lookup.left
        self._usable = (~lookup.sky) & (~lookup.hood) & (lookup.forward >= near)
        self._usable &= lookup.forward <= far
        self._fit = np.zeros(3)  # (a, b, c) of the lane centre: left = a + b f + c f^2
        self.found = 0  # centre estimates the last frame gave (0: steered on the previous fit)

    def reset(self, seed: int) -> None:
        self._fit = np.zeros(3)
        self.found = 0

    def marking_mask(self, image: np.ndarray) -> np.ndarray:
        """``(H, W)`` bool: pixels of lane markings (step 1 of the class docstring)."""
        import cv2

        bright = image.max(axis=2)
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (11, 1))  # wider than a line's image
        tophat = cv2.morphologyEx(bright, cv2.MORPH_TOPHAT, kernel)
        mask = ((tophat >= self.contrast) & self._usable).astype(np.uint8)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        keep = stats[:, cv2.CC_STAT_AREA] >= self.min_blob
        keep[0] = False  # the background
        return keep[labels]

    def _centre_estimates(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        forward, left = self._forward[mask], self._left[mask]
        a, b, c = self._fit
        offset = left - (a + b * forward + c * forward**2)
        tolerance = 0.45 * self.half_width
        shift = np.full(offset.shape, np.nan)
        shift[np.abs(offset - self.half_width) < tolerance] = self.half_width  # left edge
        shift[np.abs(offset + self.half_width) < tolerance] = -self.half_width  # right edge
        shift[np.abs(offset) < tolerance] = 0.0  # dashed centre line
        ok = np.isfinite(shift)
        return forward[ok], left[ok] - shift[ok]

    def act(self, obs: Observation) -> float:
        if obs.respawned:
            self._fit = np.zeros(3)  # put back on the centreline: the old fit is stale
        if obs.image is None:
            raise ConfigError("the lanekeeper fallback needs camera frames (rendering on)")
        forward, centre = self._centre_estimates(self.marking_mask(obs.image))
        self.found = len(forward)
        if self.found >= 12 and np.ptp(forward) > 2.0:
            design = np.stack([np.ones_like(forward), forward, forward**2], axis=1)
            fit, *_ = np.linalg.lstsq(design, centre, rcond=None)
            self._fit = self.smoothing * self._fit + (1 - self.smoothing) * fit
        lookahead = max(self.min_lookahead, self.lookahead_s * obs.speed)
        a, b, c = self._fit
        lateral = a + b * lookahead + c * lookahead**2  # left of the car, metres
        curvature = 2.0 * lateral / (lookahead**2 + lateral**2)
        wheel = math.atan(self.vehicle.wheelbase * curvature)
        return float(min(1.0, max(-1.0, -wheel / self.vehicle.max_wheel_angle)))


def make_fallback(name: str, spec: Any, vehicle: VehicleParams | None = None) -> Any:
    """The fallback controller ``name`` (:data:`FALLBACKS`) for a run of ``spec`` (an
    :class:`workbench.sim.episode.EpisodeSpec`: the expert needs its track and direction)."""
    if name == "expert":
        from workbench.sim.drivers import ExpertDriver
        from workbench.sim.track import make_track

        track = make_track(spec.track)
        if spec.direction == "reverse":
            track = track.reversed()
        return ExpertDriver(track, noise=0.0, vehicle=vehicle, fps=spec.fps)
    if name == "lanekeeper":
        return LaneKeeper(vehicle=vehicle)
    raise SettingError(
        "fallback", f"{{fallback}} must be one of {', '.join(FALLBACKS)}, got '{name}'"
    )
