"""Conditions rendered into the camera frame, using the world geometry of every pixel.

Each condition is one :class:`WeatherEffect` object, registered by name in :data:`EFFECTS`
(the names that ``fog:0.4`` and ``night+rain`` may use). An effect acts on the RGB view as
float32 in [0, 255], knowing the material code of each pixel (lane marking, asphalt, other
ground) and the camera's per-pixel geometry (distance along the ray, bearing, sky and hood
masks), so it acts where it would in the world:

- ``fog``: attenuation with per-pixel distance, ``exp(-beta * d)``, towards the fog colour
  (lit by the ambient light, so night fog is dark).
- ``snow``: snow cover whitens the ground (more off the road than on it, so the markings lose
  contrast against the asphalt), white haze with distance, falling flakes.
- ``rain``: darker, grey sky, wet asphalt that reflects the sky more with distance, haze,
  falling streaks, and blur (water on the lens).
- ``night``: ambient light falls to a few percent; headlights light a cone ahead that fades with
  distance; retro-reflective lane markings stay visible farther than the asphalt around them.

Effects compose in a fixed order of stages (road surface, ground cover, light, atmosphere,
translucent particles, opaque particles, lens, sensor), and within a stage in registration
order, so ``night+fog`` is a dark fog and ``snow+night`` shows flakes in the headlights. A new
condition is one subclass that overrides the stages it acts in, plus one
:func:`register_effect` call; anything else a condition changes belongs on its class too: the
grip of the road (:attr:`WeatherEffect.grip_at_full`, read by the vehicle model through
:func:`road_grip`) falls with rain (to 0.6 of dry at intensity 1: a wet road in heavy rain)
and snow (to 0.3: packed snow); fog and night leave it alone (sources in ``docs/sim.md``). The
camera's mounting, the delay of the commands and dropped frames are class attributes the same
way (:func:`camera_mount`, :func:`extra_latency_s`, :func:`frame_drop_share`), used by the
sixteen camera, lens, road, mounting and timing faults of :mod:`workbench.sim.image_faults`
and :mod:`workbench.sim.world_faults`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import cv2
import numpy as np

if TYPE_CHECKING:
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
    # image motion of each ground pixel, (2, H, W) px (column, row): per metre the car drives
    # forward and per radian it turns left (0 on sky and bonnet, which do not move)
    flow_forward: np.ndarray | None = None
    flow_yaw: np.ndarray | None = None


def _ground_flow(lookup: GroundLookup, ground: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel motion of the ground under a small forward move and turn of the car, from the
    lookup's own Jacobian (ground metres per pixel): ``J^-1 @ (dforward, dleft)``."""
    d_fwd_row, d_fwd_col = np.gradient(lookup.forward)
    d_left_row, d_left_col = np.gradient(lookup.left)
    det = d_fwd_col * d_left_row - d_fwd_row * d_left_col
    ok = ground.astype(bool) & (np.abs(det) > 1e-9)
    safe = np.where(ok, det, 1.0)

    def pixels(d_fwd: np.ndarray, d_left: np.ndarray) -> np.ndarray:
        d_col = (d_left_row * d_fwd - d_fwd_row * d_left) / safe
        d_row = (d_fwd_col * d_left - d_left_col * d_fwd) / safe
        return np.where(ok, np.stack([d_col, d_row]), 0.0).astype(np.float32)

    # a ground point seen from a car that drives 1 m forward comes 1 m closer; one that turns
    # by a small angle psi to the left sees the point rotated by -psi about the camera
    forward = pixels(-np.ones_like(lookup.forward), np.zeros_like(lookup.left))
    yaw = pixels(lookup.left, -lookup.forward)
    return np.clip(forward, -60, 60), np.clip(yaw, -400, 400)


def weather_maps(lookup: GroundLookup) -> WeatherMaps:
    """Precompute the maps of one camera (once per renderer)."""
    d = lookup.distance.astype(np.float32)
    ground = (~lookup.sky & ~lookup.hood).astype(np.float32)
    cone = np.exp(-((lookup.bearing / 0.42) ** 2)).astype(np.float32)
    wide = np.exp(-((lookup.bearing / 0.75) ** 2)).astype(np.float32)
    headlight = ground * cone * 1.25 / (1.0 + (d / 11.0) ** 2)
    retro = ground * wide * 2.2 / (1.0 + (d / 28.0) ** 2)
    sheen = ground * (d / (d + 9.0))
    flow_forward, flow_yaw = _ground_flow(lookup, ground)
    return WeatherMaps(
        distance=d,
        sky=lookup.sky.astype(np.float32),
        hood=lookup.hood.astype(np.float32),
        headlight=headlight.astype(np.float32),
        retro=retro.astype(np.float32),
        sheen=sheen.astype(np.float32),
        flow_forward=flow_forward,
        flow_yaw=flow_yaw,
    )


@dataclass(frozen=True)
class FrameContext:
    """What the lens and sensor stages know of a frame besides its pixels.

    Attributes:
        rng: the frame's seeded generator (draw from it, never from a global one).
        seed: the run's seed, for what persists over a run (dirt on the lens).
        speed: forward speed of the car, m/s (motion blur).
        yaw_rate: turn rate of the car, rad/s, counter-clockwise (motion blur).
        maps: the camera's :class:`WeatherMaps`.
    """

    rng: np.random.Generator
    maps: WeatherMaps
    seed: int = 0
    speed: float = 0.0
    yaw_rate: float = 0.0


class WeatherFrame:
    """One frame being composed: planar ``(3, H, W)`` float32 RGB, what each pixel shows, and
    the light level that the later stages (haze, particles) are lit by."""

    def __init__(
        self, view: np.ndarray, maps: WeatherMaps, detail: np.ndarray | None = None
    ) -> None:
        # planar (3, H, W) float32: per-pixel weights broadcast over whole contiguous planes,
        # several times faster than over the last axis of an interleaved image
        r, g, b, code_u8 = cv2.split(view)
        self.rgb = np.stack([r, g, b]).astype(np.float32)
        code = code_u8.astype(np.float32)
        self.maps = maps
        self.marking = np.clip((code - 128.0) * (1.0 / 127.0), 0.0, 1.0)
        self.road = np.clip(code * (1.0 / 128.0), 0.0, 1.0)
        self.ground = (1.0 - maps.sky) * (1.0 - maps.hood)
        self.sky = maps.sky
        self.ambient = 1.0  # light level of the scene (set by a light effect)
        self.haze_light = 1.0  # brightness of the haze colour
        self.particle_light = 1.0  # brightness of falling particles
        # world-fixed road detail, (2, H, W) in [0, 1]: paint wear and shadow cover (from
        # GroundRenderer.render_detail, for effects with needs_detail), else None
        self.detail = None if detail is None else detail.transpose(2, 0, 1) * np.float32(1 / 255)

    @property
    def shape(self) -> tuple[int, int]:
        _, h, w = self.rgb.shape
        return h, w

    def blend(self, colour: np.ndarray, weight: np.ndarray | float) -> None:
        """Move every pixel towards ``colour`` by ``weight`` (per pixel or one number)."""
        self.rgb += (colour[:, None, None] - self.rgb) * weight

    def to_image(self) -> np.ndarray:
        """``(H, W, 3)`` RGB uint8."""
        out = np.clip(self.rgb + 0.5, 0, 255).astype(np.uint8)
        return cv2.merge([out[0], out[1], out[2]])


class WeatherEffect:
    """One condition: what it does to the frame at an intensity in (0, 1], stage by stage.

    Subclasses set :attr:`name` and override the stages they act in; every stage is a no-op by
    default. The atmosphere stage is shared: each effect adds its extinction coefficient
    (``extinction * intensity``, per metre) and its haze colour, weighted by intensity.
    """

    name: ClassVar[str]
    extinction: ClassVar[float] = 0.0  # 1/m at intensity 1
    haze: ClassVar[np.ndarray | None] = None  # colour of the haze it adds, if any
    grip_at_full: ClassVar[float] = 1.0  # road grip at intensity 1, as a fraction of dry
    needs_detail: ClassVar[bool] = False  # reads frame.detail (world-fixed wear and shadow)
    # the camera's mounting error at intensity 1: metres to the right, degrees of pitch up and
    # of roll clockwise (the renderer's camera model, linear in intensity)
    mount_at_full: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.0)
    latency_at_full_s: ClassVar[float] = 0.0  # extra frame-to-actuation delay at intensity 1
    drop_at_full: ClassVar[float] = 0.0  # share of frames the camera repeats at intensity 1

    def grip(self, intensity: float) -> float:
        """Road grip at ``intensity`` as a fraction of dry asphalt's: linear from 1 (none of
        the condition) to :attr:`grip_at_full` (the fully developed condition)."""
        return 1.0 + (self.grip_at_full - 1.0) * min(1.0, max(0.0, intensity))

    def surface(self, frame: WeatherFrame, intensity: float) -> None:
        """Stage 0: the road surface itself (its paint and pavement), before anything lies on
        it."""

    def cover(self, frame: WeatherFrame, intensity: float) -> None:
        """Stage 1: what lies on the ground and the colour of the sky."""

    def light(self, frame: WeatherFrame, intensity: float) -> None:
        """Stage 2: the light the scene is lit by (sets ``frame.ambient`` and the lights of
        the later stages)."""

    def translucent_particles(
        self, frame: WeatherFrame, intensity: float, rng: np.random.Generator
    ) -> None:
        """Stage 4a: falling particles seen through (streaks)."""

    def opaque_particles(
        self, frame: WeatherFrame, intensity: float, rng: np.random.Generator
    ) -> None:
        """Stage 4b: falling particles drawn over the translucent ones (flakes)."""

    def lens(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        """Stage 5: the lens, on the finished ``(H, W, 3)`` uint8 image."""
        return image

    def sensor(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        """Stage 6: the sensor and the encoder (exposure, noise, compression), ``(H, W, 3)``
        uint8 in and out."""
        return image


class Fog(WeatherEffect):
    name = "fog"
    extinction = 0.14
    haze = FOG


class Snow(WeatherEffect):
    name = "snow"
    extinction = 0.035
    haze = SNOW
    grip_at_full = 0.3  # packed snow

    def cover(self, frame: WeatherFrame, intensity: float) -> None:
        frame.blend(SNOW, intensity * frame.ground * (0.85 - 0.35 * frame.road))
        frame.blend(SNOW_SKY, 0.6 * intensity * frame.sky)

    def opaque_particles(
        self, frame: WeatherFrame, intensity: float, rng: np.random.Generator
    ) -> None:
        h, w = frame.shape
        n = int(900 * intensity)
        xs = rng.integers(0, w, n)
        ys = rng.integers(0, h, n)
        big = rng.random(n) < 0.3  # 2x2 flakes
        right, below = np.minimum(xs[big] + 1, w - 1), np.minimum(ys[big] + 1, h - 1)
        xs = np.concatenate([xs, right, xs[big], right])
        ys = np.concatenate([ys, ys[big], below, below])
        flake = (SNOW * frame.particle_light)[:, None]
        rgb = frame.rgb
        rgb[:, ys, xs] += (flake - rgb[:, ys, xs]) * 0.85


class Rain(WeatherEffect):
    name = "rain"
    extinction = 0.03
    haze = RAIN_SKY
    grip_at_full = 0.6  # wet asphalt under heavy rain

    def cover(self, frame: WeatherFrame, intensity: float) -> None:
        frame.rgb *= 1.0 - 0.35 * intensity
        frame.blend(RAIN_SKY * (1.0 - 0.35 * intensity), 0.8 * intensity * frame.sky)
        # wet asphalt mirrors the (grey) sky, more at grazing angles far ahead
        wet = 0.55 * intensity * frame.maps.sheen * frame.road * (1.0 - frame.marking)
        frame.blend(RAIN_SKY, wet)

    def translucent_particles(
        self, frame: WeatherFrame, intensity: float, rng: np.random.Generator
    ) -> None:
        h, w = frame.shape
        layer = np.zeros((h, w), np.uint8)
        n = int(260 * intensity)
        x0 = rng.uniform(0, w, n)
        y0 = rng.uniform(-20, h, n)
        length = rng.uniform(6, 16, n)
        tilt = rng.normal(0.25, 0.05, n)
        starts = np.stack([x0, y0], axis=1)
        ends = np.stack([x0 + tilt * length, y0 + length], axis=1)
        lines = np.round(np.stack([starts, ends], axis=1)).astype(np.int32)
        cv2.polylines(layer, list(lines), False, 255, 1, cv2.LINE_AA)
        streak = np.float32(210.0 * frame.particle_light)
        frame.rgb += (streak - frame.rgb) * (layer * np.float32(0.45 / 255.0))

    def lens(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        # water on the glass blurs the whole frame
        return cv2.GaussianBlur(image, (0, 0), 0.5 + 1.3 * intensity)


class Night(WeatherEffect):
    name = "night"

    def light(self, frame: WeatherFrame, intensity: float) -> None:
        maps = frame.maps
        frame.ambient = 1.0 - 0.93 * intensity
        frame.rgb *= frame.ambient + intensity * (maps.headlight + frame.marking * maps.retro)
        frame.blend(NIGHT_SKY, intensity * frame.sky)
        frame.haze_light = frame.ambient + 0.12 * intensity
        frame.particle_light = max(frame.ambient, 0.45 * intensity)


EFFECTS: dict[str, WeatherEffect] = {}
"""The registered effects by name, in composition order."""


def register_effect(effect: WeatherEffect) -> WeatherEffect:
    """Add ``effect`` under its name (after those already registered); returns it."""
    if effect.name in EFFECTS or effect.name == "nominal":
        raise ValueError(f"weather effect '{effect.name}' is already registered")
    EFFECTS[effect.name] = effect
    return effect


# The order is the composition order within each stage: snow cover under the rain's darkening,
# the haze colours summed fog first (the arithmetic of the recorded logs depends on it).
for _effect in (Fog(), Snow(), Rain(), Night()):
    register_effect(_effect)


def road_grip(intensities: dict[str, float]) -> float:
    """Grip of the road under a condition (effect name -> intensity), as a fraction of dry
    asphalt's: the lowest of the effects' (the road has one surface, and the most slippery
    layer on it decides; ``rain+snow`` is as slippery as its snow)."""
    return min((EFFECTS[name].grip(i) for name, i in intensities.items() if i > 0), default=1.0)


def camera_mount(intensities: dict[str, float]) -> tuple[float, float, float]:
    """The camera's mounting error under a condition: (metres to the right, degrees of pitch
    up, degrees of roll clockwise), the sum of the effects' (each linear in its intensity)."""
    total = np.zeros(3)
    for name, i in intensities.items():
        if i > 0:
            total += np.asarray(EFFECTS[name].mount_at_full) * min(1.0, i)
    return float(total[0]), float(total[1]), float(total[2])


def extra_latency_s(intensities: dict[str, float]) -> float:
    """Delay added between a frame and the actuation of its command, seconds."""
    return sum(EFFECTS[name].latency_at_full_s * min(1.0, i) for name, i in intensities.items())


def frame_drop_share(intensities: dict[str, float]) -> float:
    """Share of frames on which the camera repeats its previous frame (independent faults
    combine as independent drops)."""
    kept = 1.0
    for name, i in intensities.items():
        kept *= 1.0 - EFFECTS[name].drop_at_full * min(1.0, max(0.0, i))
    return 1.0 - kept


def _atmosphere(frame: WeatherFrame, active: list[tuple[WeatherEffect, float]]) -> None:
    """Stage 3: one extinction and one haze colour from every effect that adds haze."""
    hazy = [(effect, i) for effect, i in active if effect.haze is not None]
    beta = 0.0
    for effect, i in hazy:
        beta += effect.extinction * i
    if beta <= 0:
        return
    colour = np.zeros(3, np.float32)
    weight = 0.0
    for effect, i in hazy:
        colour = colour + i * effect.haze
        weight += i
    transmission = np.exp(-beta * frame.maps.distance)
    frame.blend(colour / max(weight, 1e-6) * frame.haze_light, 1.0 - transmission)


_WORLD_STAGES = ("surface", "cover", "light", "translucent_particles", "opaque_particles")


def _in_the_world(effect: WeatherEffect) -> bool:
    """Whether ``effect`` acts before the lens (any of stages 0-4)."""
    kind = type(effect)
    overridden = (getattr(kind, s) is not getattr(WeatherEffect, s) for s in _WORLD_STAGES)
    return effect.haze is not None or any(overridden)


def apply_weather(
    view: np.ndarray,
    maps: WeatherMaps,
    intensities: dict[str, float],
    rng: np.random.Generator,
    *,
    seed: int = 0,
    speed: float = 0.0,
    yaw_rate: float = 0.0,
    detail: np.ndarray | None = None,
) -> np.ndarray:
    """Compose the condition into a frame.

    Args:
        view: ``(H, W, 4)`` uint8 from :class:`~workbench.sim.camera.GroundRenderer` (RGB and
            the material code).
        maps: the camera's :class:`WeatherMaps`.
        intensities: effect name -> intensity in [0, 1]; effects at 0 are skipped.
        rng: source of the frame's particles (seed it per frame for reproducible runs).
        seed, speed, yaw_rate: the run's seed and the car's motion (:class:`FrameContext`).
        detail: ``(H, W, 2)`` uint8 from :meth:`GroundRenderer.render_detail`, needed when an
            active effect has ``needs_detail``.

    Returns:
        ``(H, W, 3)`` RGB uint8.
    """
    active = [(e, i) for name, e in EFFECTS.items() if (i := intensities.get(name, 0.0)) > 0]
    context = FrameContext(rng, maps, int(seed), float(speed), float(yaw_rate))
    if not any(_in_the_world(effect) for effect, _ in active):
        # nothing acts before the lens: the rendered view is the frame the lens sees
        image = cv2.cvtColor(view, cv2.COLOR_RGBA2RGB)
        for effect, i in active:
            image = effect.lens(image, i, context)
        for effect, i in active:
            image = effect.sensor(image, i, context)
        return image
    if detail is None and any(effect.needs_detail for effect, _ in active):
        raise ValueError("apply_weather: a road-detail effect is active but detail is None")
    frame = WeatherFrame(view, maps, detail)
    for effect, i in active:
        effect.surface(frame, i)
    for effect, i in active:
        effect.cover(frame, i)
    for effect, i in active:
        effect.light(frame, i)
    _atmosphere(frame, active)
    for effect, i in active:
        effect.translucent_particles(frame, i, rng)
    for effect, i in active:
        effect.opaque_particles(frame, i, rng)
    image = frame.to_image()
    for effect, i in active:
        image = effect.lens(image, i, context)
    for effect, i in active:
        image = effect.sensor(image, i, context)
    return image


# the camera, lens, road and timing faults register after the weather (their own modules, so
# that this one stays the registry and the weather)
from workbench.sim import image_faults, world_faults  # noqa: E402,F401
