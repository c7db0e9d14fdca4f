"""Camera faults of the optics and the sensor: what happens to the light between the scene and
the frame the driver reads.

Each fault is one :class:`~workbench.sim.weather.WeatherEffect` registered by name, with an
intensity in [0, 1] on a stated physical scale (sources in ``docs/sim.md``):

- optics, stage 5 (``lens``): ``motion_blur`` (the scene moving during the exposure, up to 50 ms:
  the whole frame period at 20 Hz), ``defocus`` (a blur disc of up to 5 px radius), ``lens_dirt``
  (mud and water drops on the glass, up to a third of it, the same blobs all run long),
  ``glare`` (a low sun in front: veiling glare and flare ghosts);
- sensor, stage 6 (``sensor``): ``overexposure`` (up to +3 EV), ``underexposure`` (down to
  -4 EV), ``noise`` (read noise of up to 12 grey levels plus shot noise), ``pixelate`` (blocks of
  up to 8 px), ``jpeg`` (compression quality down to 5).

They run on the finished ``(H, W, 3)`` uint8 frame, in that order within each stage.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from workbench.sim.weather import FrameContext, WeatherEffect, WeatherMaps, register_effect

DIRT = np.array([74, 64, 50], np.float32)  # dry mud on the glass
SUN = np.array([255, 238, 205], np.float32) / 255.0  # warm low sun


def _exposure_lut(stops: float) -> np.ndarray:
    """Grey levels after a change of exposure by ``stops`` EV, on a gamma-2.2 camera curve
    (the light is scaled, then clipped at full well)."""
    linear = (np.arange(256) / 255.0) ** 2.2 * (2.0**stops)
    return np.clip(255.0 * np.clip(linear, 0, 1) ** (1 / 2.2) + 0.5, 0, 255).astype(np.uint8)


class MotionBlur(WeatherEffect):
    """The exposure integrates the image while the car moves: each ground pixel smears along
    its own image motion (from the camera's geometry, :class:`WeatherMaps` ``flow_*``), long
    near the car and short far away, longer the faster the car drives and the faster it turns.
    Intensity: exposure time, 50 ms at 1 (the whole frame period at 20 Hz)."""

    name = "motion_blur"
    exposure_at_full_s = 0.05

    def __init__(self) -> None:
        self._grid: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._rows: dict[int, tuple[WeatherMaps, tuple[int, int]]] = {}

    def _moving_rows(self, maps: WeatherMaps) -> tuple[int, int]:
        """The first and one past the last row with ground flow (kept per camera)."""
        cached = self._rows.get(id(maps))
        if cached is None or cached[0] is not maps:
            assert maps.flow_forward is not None
            moving = np.flatnonzero(np.abs(maps.flow_forward).max(axis=(0, 2)) > 0)
            cached = (maps, (int(moving.min()), int(moving.max()) + 1))
            self._rows[id(maps)] = cached
        return cached[1]

    def lens(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        maps = context.maps
        if maps.flow_forward is None or maps.flow_yaw is None:
            return image
        h, w = image.shape[:2]
        if (h, w) not in self._grid:
            cols, rows = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
            self._grid[(h, w)] = (cols, rows)
        # only the rows that move (the ground: sky and bonnet have no flow)
        top, bottom = self._moving_rows(maps)
        exposure = self.exposure_at_full_s * intensity
        flow = maps.flow_forward[:, top:bottom] * np.float32(context.speed * exposure)
        flow += maps.flow_yaw[:, top:bottom] * np.float32(context.yaw_rate * exposure)
        longest = float(np.abs(flow).max())
        if longest < 0.25:
            return image
        cols, rows = (grid[top:bottom] for grid in self._grid[(h, w)])
        # the frame integrates the light of the exposure that ends at its timestamp: each pixel
        # averages what the pixels along its ground point's motion show now (the point came
        # from there). A box blur along that motion, by doubling: each pass averages the image
        # with itself shifted by half the previous shift, so n passes give 2^n taps (one remap
        # a pass), at most about a pixel apart, at most 8
        passes = int(min(3, max(1, math.ceil(math.log2(max(longest, 1.0)) + 0.01))))
        out = image
        shift = 0.5
        for _ in range(passes):
            moved = cv2.remap(
                out,
                cv2.scaleAdd(flow[0], shift, cols),
                cv2.scaleAdd(flow[1], shift, rows),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            out = cv2.addWeighted(out[top:bottom], 0.5, moved, 0.5, 0.0)
            if top > 0 or bottom < h:
                out = np.concatenate([image[:top], out, image[bottom:]])
            shift *= 0.5
        return out


class Defocus(WeatherEffect):
    """The lens out of focus (a knocked focus ring, a fogged-up lens): every point spreads
    into a uniform disc. Intensity: radius of the blur disc, 5 px at 1."""

    name = "defocus"
    radius_at_full_px = 5.0

    def __init__(self) -> None:
        self._kernels: dict[int, np.ndarray] = {}

    def kernel(self, radius: float) -> np.ndarray:
        """The normalised disc (pillbox) of ``radius`` px, anti-aliased at its rim."""
        key = int(round(radius * 20))
        if key not in self._kernels:
            r = key / 20.0
            half = int(math.ceil(r))
            y, x = np.mgrid[-half : half + 1, -half : half + 1]
            disc = np.clip(r + 0.5 - np.hypot(x, y), 0.0, 1.0).astype(np.float32)
            self._kernels[key] = disc / disc.sum()
        return self._kernels[key]

    def lens(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        radius = self.radius_at_full_px * intensity
        if radius < 0.3:
            return image
        if radius <= 2.0:
            return cv2.filter2D(image, -1, self.kernel(radius), borderType=cv2.BORDER_REFLECT)
        # a wide disc leaves nothing finer than its radius: filter at half resolution with
        # half the radius (a sixteenth of the work) and scale back up
        h, w = image.shape[:2]
        half = cv2.resize(image, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        half = cv2.filter2D(half, -1, self.kernel(radius / 2), borderType=cv2.BORDER_REFLECT)
        return cv2.resize(half, (w, h), interpolation=cv2.INTER_LINEAR)


class LensDirt(WeatherEffect):
    """Mud and water drops on the glass, out of focus: mud blots out the scene behind it, a
    drop shows it blurred. The blobs are drawn once per run from its seed and stay where they
    are; a higher intensity uncovers more of them (a ramp: dirt that builds up). Intensity:
    share of the glass covered, about a third at 1."""

    name = "lens_dirt"
    blobs = 30

    def __init__(self) -> None:
        self._layers: dict[tuple[int, int, int], tuple[np.ndarray, ...]] = {}
        self._alpha: dict[tuple[int, int, int, int], tuple[np.ndarray, np.ndarray]] = {}

    def _blobs(self, seed: int, h: int, w: int) -> tuple[np.ndarray, ...]:
        """Per blob: its soft mask, its opacity, the intensity at which it appears, whether it
        is a drop; drawn from the run's seed."""
        key = (seed, h, w)
        if key not in self._layers:
            rng = np.random.default_rng([seed, 2901])
            masks = np.zeros((self.blobs, h, w), np.float32)
            for b in range(self.blobs):
                centre = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
                axes = (int(rng.uniform(4, 26)), int(rng.uniform(3, 18)))
                cv2.ellipse(masks[b], centre, axes, rng.uniform(0, 180), 0, 360, 1.0, -1)
                masks[b] = cv2.GaussianBlur(masks[b], (0, 0), 1.5 + 0.15 * axes[0])
            opacity = rng.uniform(0.55, 0.9, self.blobs).astype(np.float32)
            onset = np.sort(rng.uniform(0.0, 0.95, self.blobs))
            drop = rng.random(self.blobs) < 0.4
            self._layers[key] = (masks, opacity, onset, drop)
        return self._layers[key]

    def alpha(self, seed: int, h: int, w: int, intensity: float) -> tuple[np.ndarray, ...]:
        """``(H, W, 1)`` opacity of the mud and of the drops at ``intensity`` (kept per 0.01),
        and the weights of the frame, its blurred copy and the mud colour that they give."""
        level = int(round(intensity * 100))
        key = (seed, h, w, level)
        if key not in self._alpha:
            if len(self._alpha) > 256:
                self._alpha.clear()
            masks, opacity, onset, drop = self._blobs(seed, h, w)
            # a blob fades in over 0.05 of intensity after its onset
            weight = np.clip((level / 100.0 - onset) / 0.05, 0.0, 1.0) * opacity
            layers = [np.zeros((h, w), np.float32), np.zeros((h, w), np.float32)]
            for kind in (0, 1):
                chosen = (drop == bool(kind)) & (weight > 0)
                if chosen.any():
                    clear = np.prod(1.0 - masks[chosen] * weight[chosen, None, None], axis=0)
                    layers[kind] = (1.0 - clear).astype(np.float32)
            mud, drops = layers[0][..., None], layers[1][..., None]
            # drops show the blurred scene; mud over them blots out both, scattering a
            # quarter of the blurred light around it
            sharp = (1.0 - drops) * (1.0 - mud)
            blurred = drops * (1.0 - mud) + 0.25 * mud
            self._alpha[key] = (mud, drops, sharp, blurred, DIRT * mud)
        return self._alpha[key]

    def lens(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        h, w = image.shape[:2]
        _, _, sharp, soft, mud_light = self.alpha(context.seed, h, w, intensity)
        small = cv2.resize(image, (w // 4, h // 4), interpolation=cv2.INTER_AREA)
        blurred = cv2.resize(
            cv2.GaussianBlur(small, (0, 0), 1.2), (w, h), interpolation=cv2.INTER_LINEAR
        )
        out = image * sharp
        out += blurred * soft
        out += mud_light
        return cv2.convertScaleAbs(out)


class Glare(WeatherEffect):
    """A low sun just above the horizon, ahead and left of the car's axis: veiling glare (light
    scattered in the lens over the whole frame, strongest around the sun) and flare ghosts
    along the line through the image centre. Intensity: the added light, at 1 up to saturation
    near the sun and 50 grey levels over the whole frame."""

    name = "glare"

    def __init__(self) -> None:
        self._maps: dict[int, tuple[WeatherMaps, np.ndarray]] = {}

    def glare_map(self, maps: WeatherMaps) -> np.ndarray:
        """``(H, W, 3)`` float32 light added at intensity 1, in grey levels."""
        cached = self._maps.get(id(maps))
        if cached is not None and cached[0] is maps:
            return cached[1]
        h, w = maps.sky.shape
        column = int(0.35 * w)
        sky_rows = np.flatnonzero(maps.sky[:, column] > 0.5)
        sun = np.array([column, (sky_rows.max() if sky_rows.size else h // 4) - 6.0])
        y, x = np.mgrid[0:h, 0:w].astype(np.float32)
        r = np.hypot(x - sun[0], y - sun[1])
        veil = 1.0 / (1.0 + (r / 6.0) ** 2) + 0.45 / (1.0 + (r / 45.0) ** 2) + 0.2
        centre = np.array([w / 2.0, h / 2.0])
        for t, radius, strength in ((0.7, 9.0, 0.25), (1.35, 16.0, 0.14), (1.75, 6.0, 0.3)):
            gx, gy = sun + t * (centre - sun)
            ghost = np.clip(radius + 1.0 - np.hypot(x - gx, y - gy), 0.0, 1.0)
            veil += strength * ghost
        glare = (np.minimum(veil, 1.5)[..., None] * SUN * 255.0).astype(np.float32)
        self._maps[id(maps)] = (maps, glare)
        return glare

    def lens(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        glare = self.glare_map(context.maps)
        return np.clip(image + glare * np.float32(intensity) + 0.5, 0, 255).astype(np.uint8)


class Overexposure(WeatherEffect):
    """Too much light for the exposure (auto-exposure lagging behind a tunnel exit, a fixed
    exposure in bright sun): brights clip to white, the markings melt into a pale road.
    Intensity: +3 EV (8 times the light) at 1, on a gamma-2.2 response."""

    name = "overexposure"
    stops_at_full = 3.0

    def sensor(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        return cv2.LUT(image, _exposure_lut(self.stops_at_full * intensity))


class Underexposure(WeatherEffect):
    """Too little light for the exposure (dusk with a fixed exposure, a tunnel entry): a dark
    frame with few grey levels left between road and markings. Intensity: -4 EV (a sixteenth
    of the light) at 1, on a gamma-2.2 response."""

    name = "underexposure"
    stops_at_full = -4.0

    def sensor(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        return cv2.LUT(image, _exposure_lut(self.stops_at_full * intensity))


class Noise(WeatherEffect):
    """Sensor noise, independent per pixel and channel: read noise of standard deviation 12
    grey levels plus shot noise of variance 1 grey level per grey level of signal (16 grey
    levels in all at mid-grey), both times the intensity."""

    name = "noise"
    read_at_full = 12.0
    shot_gain_at_full = 1.0

    def __init__(self) -> None:
        self._tables: dict[int, np.ndarray] = {}

    def table(self, intensity: float) -> np.ndarray:
        """``(256 * 256,)`` uint8: the noisy grey level of each (grey level, noise byte), the
        byte standing for the standard normal quantile ``(k + 0.5) / 256`` (tails cut at 2.9
        sigma); kept per 0.001 of intensity."""
        key = int(round(intensity * 1000))
        if key not in self._tables:
            from scipy.stats import norm

            i = key / 1000.0
            levels = np.arange(256, dtype=np.float64)[:, None]
            z = norm.ppf((np.arange(256) + 0.5) / 256.0)[None, :]
            sigma = np.sqrt((self.read_at_full * i) ** 2 + self.shot_gain_at_full * i * levels)
            noisy = np.clip(np.round(levels + z * sigma), 0, 255).astype(np.uint8)
            if len(self._tables) > 64:
                self._tables.clear()
            self._tables[key] = noisy.ravel()
        return self._tables[key]

    def sensor(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        table = self.table(intensity)
        draws = np.frombuffer(context.rng.bytes(image.size), np.uint8).reshape(image.shape)
        index = image.astype(np.uint16) << 8
        index |= draws
        return table[index]


class Pixelate(WeatherEffect):
    """A camera or link that sends a lower resolution, scaled back up without interpolation:
    square blocks of one colour. Intensity: block size 1 + 7 i px (8 px at 1)."""

    name = "pixelate"

    def sensor(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        block = 1.0 + 7.0 * intensity
        h, w = image.shape[:2]
        small = cv2.resize(
            image,
            (max(1, round(w / block)), max(1, round(h / block))),
            interpolation=cv2.INTER_AREA,
        )
        return cv2.resize(small, (w, h), interpolation=cv2.INTER_NEAREST)


class Jpeg(WeatherEffect):
    """Lossy compression on the camera link: 8x8 blocking, ringing along the markings, washed
    out chroma. Intensity: JPEG quality 100 - 95 i (5 at 1)."""

    name = "jpeg"

    def sensor(self, image: np.ndarray, intensity: float, context: FrameContext) -> np.ndarray:
        quality = max(1, round(100 - 95 * intensity))
        ok, data = cv2.imencode(
            ".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
        )
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
            raise RuntimeError("jpeg fault: OpenCV could not encode the frame")
        return cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


# the optics in the order light meets them, then the sensor's chain: exposure, noise, the link
for _fault in (
    MotionBlur(),
    Defocus(),
    LensDirt(),
    Glare(),
    Overexposure(),
    Underexposure(),
    Noise(),
    Pixelate(),
    Jpeg(),
):
    register_effect(_fault)
