"""Conditions rendered into the camera frame, using the world geometry of every pixel.

Each effect takes the RGB view as float32 in [0, 255], the material code of each pixel (lane
marking, asphalt, other ground) and the camera's per-pixel geometry (distance along the ray,
bearing, sky and hood masks), so it acts where it would in the world:

- ``snow``: snow cover whitens the ground (more off the road than on it, so the markings lose
  contrast against the asphalt), white haze with distance, falling flakes.
- ``rain``: darker, grey sky, wet asphalt that reflects the sky more with distance, haze,
  falling streaks, and blur (water on the lens).
- ``night``: ambient light falls to a few percent; headlights light a cone ahead that fades with
  distance; retro-reflective lane markings stay visible farther than the asphalt around them.
- ``fog``: attenuation with per-pixel distance, ``exp(-beta * d)``, towards the fog colour
  (lit by the ambient light, so night fog is dark).

Effects compose in a fixed order (ground cover, light, atmosphere, particles, lens), so
``night+fog`` is a dark fog, ``snow+night`` shows flakes in the headlights.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from workbench.sim.camera import GroundLookup

SNOW = np.array([236, 240, 246], np.float32)
FOG = np.array([200, 204, 210], np.float32)
NIGHT_SKY = np.array([8, 10, 24], np.float32)
RAIN_SKY = np.array([118, 124, 132], np.float32)
SNOW_SKY = np.array([200, 204, 212], np.float32)


@dataclass(frozen=True, eq=False)
class WeatherMaps:
    """Per-pixel maps that do not change from frame to frame, ``(H, W)`` float32."""

    distance: np.ndarray
    sky: np.ndarray  # float 0/1
    hood: np.ndarray  # float 0/1
    headlight: np.ndarray  # illumination of the asphalt by the headlights
    retro: np.ndarray  # extra light sent back by retro-reflective markings
    sheen: np.ndarray  # wet-road reflectance (grows with distance: grazing angles)


def weather_maps(lookup: GroundLookup) -> WeatherMaps:
    """Precompute the maps of one camera (once per renderer)."""
    d = lookup.distance.astype(np.float32)
    ground = (~lookup.sky & ~lookup.hood).astype(np.float32)
    cone = np.exp(-((lookup.bearing / 0.42) ** 2)).astype(np.float32)
    wide = np.exp(-((lookup.bearing / 0.75) ** 2)).astype(np.float32)
    headlight = ground * cone * 1.25 / (1.0 + (d / 11.0) ** 2)
    retro = ground * wide * 2.2 / (1.0 + (d / 28.0) ** 2)
    sheen = ground * (d / (d + 9.0))
    return WeatherMaps(
        distance=d,
        sky=lookup.sky.astype(np.float32),
        hood=lookup.hood.astype(np.float32),
        headlight=headlight.astype(np.float32),
        retro=retro.astype(np.float32),
        sheen=sheen.astype(np.float32),
    )


def apply_weather(
    view: np.ndarray,
    maps: WeatherMaps,
    intensities: dict[str, float],
    rng: np.random.Generator,
) -> np.ndarray:
    """Compose the condition into a frame.

    Args:
        view: ``(H, W, 4)`` uint8 from :class:`~workbench.sim.camera.GroundRenderer` (RGB and
            the material code).
        maps: the camera's :class:`WeatherMaps`.
        intensities: effect name -> intensity in [0, 1]; effects at 0 are skipped.
        rng: source of the frame's particles (seed it per frame for reproducible runs).

    Returns:
        ``(H, W, 3)`` RGB uint8.
    """
    snow = intensities.get("snow", 0.0)
    rain = intensities.get("rain", 0.0)
    night = intensities.get("night", 0.0)
    fog = intensities.get("fog", 0.0)
    if snow <= 0 and rain <= 0 and night <= 0 and fog <= 0:
        return cv2.cvtColor(view, cv2.COLOR_RGBA2RGB)
    # planar (3, H, W) float32: per-pixel weights broadcast over whole contiguous planes,
    # several times faster than over the last axis of an interleaved image
    r, g, b, code_u8 = cv2.split(view)
    rgb = np.stack([r, g, b]).astype(np.float32)
    code = code_u8.astype(np.float32)
    marking = np.clip((code - 128.0) * (1.0 / 127.0), 0.0, 1.0)
    road = np.clip(code * (1.0 / 128.0), 0.0, 1.0)
    ground = (1.0 - maps.sky) * (1.0 - maps.hood)
    sky = maps.sky

    def blend(colour: np.ndarray, weight: np.ndarray | float) -> None:
        nonlocal rgb
        rgb += (colour[:, None, None] - rgb) * weight

    # 1. ground cover
    if snow > 0:
        blend(SNOW, snow * ground * (0.85 - 0.35 * road))
        blend(SNOW_SKY, 0.6 * snow * sky)
    if rain > 0:
        rgb *= 1.0 - 0.35 * rain
        blend(RAIN_SKY * (1.0 - 0.35 * rain), 0.8 * rain * sky)
        # wet asphalt mirrors the (grey) sky, more at grazing angles far ahead
        blend(RAIN_SKY, 0.55 * rain * maps.sheen * road * (1.0 - marking))

    # 2. light
    ambient = 1.0 - 0.93 * night
    if night > 0:
        rgb *= ambient + night * (maps.headlight + marking * maps.retro)
        blend(NIGHT_SKY, night * sky)

    # 3. atmosphere: fog, plus the haze of falling snow or rain
    beta = 0.14 * fog + 0.035 * snow + 0.03 * rain
    if beta > 0:
        transmission = np.exp(-beta * maps.distance)
        haze = (fog * FOG + snow * SNOW + rain * RAIN_SKY) / max(fog + snow + rain, 1e-6)
        blend(haze * (ambient + 0.12 * night), 1.0 - transmission)

    # 4. particles
    _, h, w = rgb.shape
    particle_light = max(ambient, 0.45 * night)
    if rain > 0:
        layer = np.zeros((h, w), np.uint8)
        n = int(260 * rain)
        x0 = rng.uniform(0, w, n)
        y0 = rng.uniform(-20, h, n)
        length = rng.uniform(6, 16, n)
        tilt = rng.normal(0.25, 0.05, n)
        starts = np.stack([x0, y0], axis=1)
        ends = np.stack([x0 + tilt * length, y0 + length], axis=1)
        lines = np.round(np.stack([starts, ends], axis=1)).astype(np.int32)
        cv2.polylines(layer, list(lines), False, 255, 1, cv2.LINE_AA)
        rgb += (np.float32(210.0 * particle_light) - rgb) * (layer * np.float32(0.45 / 255.0))
    if snow > 0:
        n = int(900 * snow)
        xs = rng.integers(0, w, n)
        ys = rng.integers(0, h, n)
        big = rng.random(n) < 0.3
        xs = np.concatenate([xs, np.minimum(xs[big] + 1, w - 1), xs[big], np.minimum(xs[big] + 1, w - 1)])
        ys = np.concatenate([ys, ys[big], np.minimum(ys[big] + 1, h - 1), np.minimum(ys[big] + 1, h - 1)])
        flake = (SNOW * particle_light)[:, None]
        rgb[:, ys, xs] += (flake - rgb[:, ys, xs]) * 0.85

    # 5. lens: water on the glass blurs the whole frame
    out = np.clip(rgb + 0.5, 0, 255).astype(np.uint8)
    image = cv2.merge([out[0], out[1], out[2]])
    if rain > 0:
        image = cv2.GaussianBlur(image, (0, 0), 0.5 + 1.3 * rain)
    return image
