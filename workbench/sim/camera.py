"""The front camera: a pinhole camera over a textured ground plane.

The road is painted once into a top-down texture (asphalt, edge lines, dashed centre line, dirt
shoulders, grass) with a mipmap pyramid. The camera's ground lookup (where each pixel's ray meets
the ground, in the car's frame) is computed once; a frame is then one rigid transform of those
points by the car's pose and one ``cv2.remap`` gather per mipmap level, each pixel reading the
level whose texel matches its footprint (so distant markings do not alias). The fourth texture
channel is a material code (0 grass and shoulder, 128 asphalt, 255 lane marking) that the
weather effects use (lit markings at night, wet asphalt in rain, snow cover).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from workbench.errors import ConfigError
from workbench.sim.observation import IMAGE_HEIGHT, IMAGE_WIDTH
from workbench.sim.track import Track

GRASS = (62, 112, 48)
SHOULDER = (150, 128, 92)
ASPHALT = (88, 88, 94)
EDGE_LINE = (236, 236, 236)
CENTRE_LINE = (228, 196, 52)
SKY_TOP = (78, 128, 200)
SKY_HORIZON = (170, 198, 228)
HOOD = (38, 52, 84)
M_GROUND, M_ASPHALT, M_MARKING = 0, 128, 255


@dataclass(frozen=True)
class CameraParams:
    """Pinhole camera fixed to the car.

    Attributes:
        width, height: image size in pixels (320 x 160 as the Udacity simulator).
        focal: focal length in pixels (160: 90 degrees horizontal field of view).
        height_m: height of the camera above the ground, metres.
        pitch_deg: downward tilt, degrees (puts the horizon near row 45, inside the sky crop).
        roll_deg: rotation about the optical axis, degrees, clockwise as the camera sees (0:
            level; the ``camera_tilt`` fault sets it).
        max_distance: ground farther than this is not drawn (sky), metres.
        hood_rows: rows at the bottom covered by the car's bonnet (inside DAVE-2's bottom crop).
        texel: texture resolution, metres per texel.
    """

    width: int = IMAGE_WIDTH
    height: int = IMAGE_HEIGHT
    focal: float = 160.0
    height_m: float = 1.5
    pitch_deg: float = 12.0
    roll_deg: float = 0.0
    max_distance: float = 150.0
    hood_rows: int = 18
    texel: float = 0.05

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or not self.focal > 0 or not self.texel > 0:
            raise ConfigError(f"CameraParams: sizes must be positive, got {self}")


@dataclass(frozen=True, eq=False)
class GroundLookup:
    """Per-pixel geometry of the camera, fixed to the car.

    Arrays are ``(H, W)``: ``forward``/``left`` ground point in the car frame (metres; 0 for sky),
    ``distance`` from the camera along the ray (metres; ``max_distance`` for sky), ``sky`` and
    ``hood`` masks, ``bearing`` (angle of the ground point off the car's axis, radians) and
    ``level`` (mipmap level that matches the pixel's ground footprint).
    """

    forward: np.ndarray
    left: np.ndarray
    distance: np.ndarray
    sky: np.ndarray
    hood: np.ndarray
    bearing: np.ndarray
    level: np.ndarray
    horizon_row: float


def ground_lookup(camera: CameraParams, levels: int) -> GroundLookup:
    """Intersect every pixel's ray with the ground plane (done once per camera)."""
    h, w, f = camera.height, camera.width, camera.focal
    u = (np.arange(w) + 0.5 - w / 2) / f
    v = (np.arange(h) + 0.5 - h / 2) / f
    du, dv = np.meshgrid(u, v)
    if camera.roll_deg:
        # a camera rolled clockwise sees the world turned anticlockwise: rotate each pixel's
        # image-plane direction by the roll before the pitch
        c, s = math.cos(math.radians(camera.roll_deg)), math.sin(math.radians(camera.roll_deg))
        du, dv = du * c - dv * s, du * s + dv * c
    pitch = math.radians(camera.pitch_deg)
    # ray = forward_axis + dv * down_axis + du * right_axis, with the camera pitched down
    down = math.sin(pitch) + dv * math.cos(pitch)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(down > 1e-6, camera.height_m / down, np.inf)
    forward = t * (math.cos(pitch) - dv * math.sin(pitch))
    left = -t * du
    distance = t * np.sqrt(1.0 + du**2 + dv**2)
    sky = ~np.isfinite(t) | (distance > camera.max_distance)
    forward = np.where(sky, 0.0, forward)
    left = np.where(sky, 0.0, left)
    distance = np.where(sky, camera.max_distance, distance)
    # hood: a shallow arc over the bottom rows, where the bonnet hides the road
    rows = np.arange(h)[:, None]
    arc = (
        h
        - camera.hood_rows
        + (camera.hood_rows * 0.45) * (2 * (np.arange(w)[None, :] + 0.5) / w - 1) ** 2
    )
    hood = rows >= arc
    # the shorter side of the pixel's ground footprint picks the level: far away the footprint
    # is long in depth and thin across, and lane lines run in depth, so sizing the level by the
    # long side (or the area) would blur them away sideways
    fr, fc = np.gradient(forward), np.gradient(left)
    foot = np.minimum(np.hypot(fr[0], fc[0]), np.hypot(fr[1], fc[1])) / camera.texel
    with np.errstate(divide="ignore"):
        level = np.clip(np.round(np.log2(np.maximum(foot, 1.0))), 0, levels - 1).astype(np.int8)
    level[sky] = levels - 1
    bearing = np.arctan2(left, np.maximum(forward, 1e-6))
    horizon_row = h / 2 - f * math.tan(pitch)
    return GroundLookup(forward, left, distance, sky, hood, bearing, level, horizon_row)


_TEXTURES: dict[tuple, tuple[list[np.ndarray], tuple[float, float]]] = {}


def _texture(
    track: Track, texel: float, margin: float
) -> tuple[list[np.ndarray], tuple[float, float]]:
    """The texture of ``track``'s road, built once per road (a few seconds) and kept for the
    last few roads; both directions of a road share it."""
    key = (
        track.name,
        len(track.points),
        round(float(track.points.sum()), 6),
        track.half_width,
        track.shoulder,
        texel,
        margin,
    )
    if key not in _TEXTURES:
        if len(_TEXTURES) >= 4:
            _TEXTURES.pop(next(iter(_TEXTURES)))
        _TEXTURES[key] = _build_texture(track, texel, margin)
    return _TEXTURES[key]


def _canonical(track: Track) -> Track:
    """The road counter-clockwise, so that a road and its reverse paint the same texture."""
    x, y = track.points[:, 0], track.points[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return track if area >= 0 else track.reversed()


def _build_texture(
    track: Track, texel: float, margin: float
) -> tuple[list[np.ndarray], tuple[float, float]]:
    """Paint the road into a top-down RGBA texture (A = material code) and its mipmaps.

    Returns the pyramid (level 0 first) and the world coordinates (x0, y1) of texel (0, 0)'s
    corner: ``col = (x - x0) / texel``, ``row = (y1 - y) / texel``.
    """
    track = _canonical(track)
    xmin, ymin, xmax, ymax = track.bounds
    x0, y1 = xmin - margin, ymax + margin
    cols = int(math.ceil((xmax - xmin + 2 * margin) / texel))
    rows = int(math.ceil((ymax - ymin + 2 * margin) / texel))
    shift = 3
    scale = (1 << shift) / texel

    def px(points: np.ndarray) -> np.ndarray:
        return np.round(
            np.stack([(points[:, 0] - x0) * scale, (y1 - points[:, 1]) * scale], axis=1)
        ).astype(np.int32)

    def thick(metres: float) -> int:
        return max(1, int(round(metres / texel)))

    rgb = np.empty((rows, cols, 3), np.uint8)
    rgb[:] = GRASS
    mat = np.zeros((rows, cols), np.uint8)
    centre = px(track.points)

    def stroke(
        points: np.ndarray,
        width_m: float,
        colour: tuple[int, int, int],
        code: int,
        closed: bool = True,
    ) -> None:
        cv2.polylines(rgb, [points], closed, colour, thick(width_m), cv2.LINE_AA, shift)
        cv2.polylines(mat, [points], closed, code, thick(width_m), cv2.LINE_AA, shift)

    stroke(centre, 2 * (track.half_width + track.shoulder), SHOULDER, M_GROUND)
    stroke(centre, 2 * track.half_width, ASPHALT, M_ASPHALT)
    for side in (-1.0, 1.0):
        stroke(
            px(track.offset_polyline(side * (track.half_width - 0.3))), 0.16, EDGE_LINE, M_MARKING
        )
    # dashed centre line: 3 m painted every 9 m
    spacing = track.length / len(track.points)
    on, period = int(round(3.0 / spacing)), int(round(9.0 / spacing))
    n = len(track.points)
    dashes = [centre[np.arange(start, start + on + 1) % n] for start in range(0, n - on, period)]
    cv2.polylines(rgb, dashes, False, CENTRE_LINE, thick(0.14), cv2.LINE_AA, shift)
    cv2.polylines(mat, dashes, False, M_MARKING, thick(0.14), cv2.LINE_AA, shift)

    # texture: grass patches at a few metres, fine grain on every surface (gives motion cues)
    rng = np.random.default_rng(12345)
    coarse = cv2.resize(
        rng.normal(0, 1, (max(2, rows // 60), max(2, cols // 60))).astype(np.float32),
        (cols, rows),
        interpolation=cv2.INTER_CUBIC,
    )
    fine = rng.normal(0, 1, (rows, cols)).astype(np.float32)
    grass_weight = (mat == M_GROUND).astype(np.float32)
    gain = 1.0 + 0.10 * coarse * grass_weight + 0.05 * fine
    tex = np.clip(rgb.astype(np.float32) * gain[..., None], 0, 255).astype(np.uint8)
    rgba = np.dstack([tex, mat])
    pyramid = [rgba]
    while min(pyramid[-1].shape[:2]) > 64 and len(pyramid) < 8:
        pyramid.append(cv2.pyrDown(pyramid[-1]))
    return pyramid, (x0, y1)


_DETAILS: dict[tuple, list[np.ndarray]] = {}


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Gaussian noise of unit standard deviation, smooth over ``cell`` texels."""
    rows, cols = shape
    grid = rng.normal(0, 1, (max(2, int(rows / cell) + 2), max(2, int(cols / cell) + 2)))
    field = cv2.resize(grid.astype(np.float32), (cols, rows), interpolation=cv2.INTER_CUBIC)
    return (field - field.mean()) / max(float(field.std()), 1e-6)


def _uniform(z: np.ndarray) -> np.ndarray:
    """Standard normal values to their probabilities (tanh approximation of the normal CDF,
    within 2e-4), so a threshold at ``p`` selects a share ``p`` of the texels."""
    return 0.5 * (1.0 + np.tanh(0.7978845608 * (z + 0.044715 * z**3)))


def detail_texture(track: Track, texel: float, margin: float) -> list[np.ndarray]:
    """The world-fixed detail of the road faults, a 2-channel uint8 pyramid over the extent of
    the road texture at twice its texel (level ``d`` matches the road pyramid's level
    ``d + 1``); kept for the last few roads.

    Channel 0, the paint's wear: uniform in [0, 255] over the texels, smooth over about 1.5 m
    (pieces of line worn away) with 10 cm grain (flaking paint), so that thresholding it at
    ``p * 255`` wears away a share ``p`` of the paint. Channel 1, shadow cover: 255 under the
    canopy of roadside trees (blobs of 3-5 m with ragged edges, a third of the ground), soft
    15 cm penumbrae.
    """
    xmin, ymin, xmax, ymax = track.bounds
    key = (round(xmin, 6), round(ymin, 6), round(xmax, 6), round(ymax, 6), texel, margin)
    if key in _DETAILS:
        return _DETAILS[key]
    if len(_DETAILS) >= 4:
        _DETAILS.pop(next(iter(_DETAILS)))
    big = 2.0 * texel
    cols = int(math.ceil(math.ceil((xmax - xmin + 2 * margin) / texel) / 2))
    rows = int(math.ceil(math.ceil((ymax - ymin + 2 * margin) / texel) / 2))
    rng = np.random.default_rng(2929)
    wear = (
        0.85 * _smooth_noise(rng, (rows, cols), 1.5 / big)
        + 0.5
        * cv2.GaussianBlur(rng.normal(0, 1, (rows, cols)).astype(np.float32), (0, 0), 0.7)
        / 0.4
    )
    wear = _uniform(wear / max(float(wear.std()), 1e-6))
    canopy = _smooth_noise(rng, (rows, cols), 4.0 / big) + 0.35 * _smooth_noise(
        rng, (rows, cols), 1.0 / big
    )
    canopy /= max(float(canopy.std()), 1e-6)
    shadow = cv2.GaussianBlur(np.clip((canopy - 0.45) / 0.25, 0.0, 1.0), (0, 0), 1.5)
    base = np.dstack([wear, shadow]) * 255.0 + 0.5
    pyramid = [np.clip(base, 0, 255).astype(np.uint8)]
    while min(pyramid[-1].shape[:2]) > 64 and len(pyramid) < 7:
        pyramid.append(cv2.pyrDown(pyramid[-1]))
    _DETAILS[key] = pyramid
    return pyramid


class GroundRenderer:
    """Renders the RGBA view (A = material) of a track from a car pose.

    Args:
        track: the road to draw.
        camera: camera parameters.
    """

    def __init__(
        self, track: Track, camera: CameraParams | None = None, margin: float = 25.0
    ) -> None:
        self.track = track
        self.camera = camera or CameraParams()
        self.pyramid, (self._x0, self._y1) = _texture(track, self.camera.texel, margin)
        self._margin = margin
        self._detail: list[np.ndarray] | None = None  # built on first use (road faults)
        self.lookup = ground_lookup(self.camera, len(self.pyramid))
        lk = self.lookup
        h, w = self.camera.height, self.camera.width
        # the frame starts as a copy of the fixed part (sky, bonnet); the ground pixels are
        # gathered per mipmap level, each level's points pre-scaled to its texel size
        drawn = (~lk.sky & ~lk.hood).ravel()
        flat_level = lk.level.ravel()
        idx = np.flatnonzero(drawn)
        self._order = idx[np.argsort(flat_level[idx], kind="stable")]
        levels = flat_level[self._order]
        fwd = lk.forward.ravel()[self._order] / self.camera.texel
        left = lk.left.ravel()[self._order] / self.camera.texel
        self._bands = []
        for level in np.unique(levels):
            a, b = np.searchsorted(levels, [level, level + 1])
            k = float(1 << int(level))
            self._bands.append(
                (
                    int(level),
                    k,
                    (fwd[a:b] / k).astype(np.float32)[None],
                    (left[a:b] / k).astype(np.float32)[None],
                )
            )
        rows = np.arange(h, dtype=np.float32)[:, None]
        frac = np.clip(rows / max(lk.horizon_row, 1.0), 0, 1)
        sky = (1 - frac)[..., None] * np.array(SKY_TOP, np.float32) + frac[..., None] * np.array(
            SKY_HORIZON, np.float32
        )
        base = np.zeros((h, w, 4), np.uint8)
        base[..., :3] = np.broadcast_to(np.round(sky).astype(np.uint8), (h, w, 3))
        base[lk.hood, :3] = HOOD
        base[..., 3] = M_GROUND
        self._base = base.reshape(-1).view(np.uint32)
        self._border = (*GRASS, M_GROUND)

    def _band_maps(self, x: float, y: float, yaw: float):  # noqa: ANN202
        """Per mipmap band: its level and the texture coordinates of its pixels at the pose."""
        c, s = np.float32(math.cos(yaw)), np.float32(math.sin(yaw))
        col0 = (x - self._x0) / self.camera.texel
        row0 = (self._y1 - y) / self.camera.texel
        for level, k, fwd, left in self._bands:
            # world = pose + R(yaw) @ (fwd, left); texture row axis points south
            mx = (fwd * c - left * s) + np.float32((col0 + 0.5) / k - 0.5)
            my = np.float32((row0 + 0.5) / k - 0.5) - (fwd * s + left * c)
            yield level, mx, my

    def render(self, x: float, y: float, yaw: float) -> np.ndarray:
        """``(H, W, 4)`` uint8: RGB of the view from pose ``(x, y, yaw)`` and the material code."""
        gathered = [
            cv2.remap(
                self.pyramid[level],
                mx,
                my,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=self._border,
            )[0]
            for level, mx, my in self._band_maps(x, y, yaw)
        ]
        out = self._base.copy()
        out[self._order] = np.concatenate(gathered).view(np.uint32).ravel()
        return out.view(np.uint8).reshape(self.camera.height, self.camera.width, 4)

    def render_detail(self, x: float, y: float, yaw: float) -> np.ndarray:
        """``(H, W, 2)`` uint8: the world-fixed road detail seen from the pose (channel 0 the
        paint's wear, 1 the shadow cover; 0 on sky and bonnet), for the road faults."""
        if self._detail is None:
            self._detail = detail_texture(self.track, self.camera.texel, self._margin)
        pyramid = self._detail
        gathered = []
        half = np.float32(0.5)
        for level, mx, my in self._band_maps(x, y, yaw):
            # detail level d has texels of 2 ** (d + 1) base texels: rescale the coordinates
            d = min(max(level - 1, 0), len(pyramid) - 1)
            if d != level - 1:
                ratio = np.float32(2.0 ** (level - d - 1))
                mx, my = (mx + half) * ratio - half, (my + half) * ratio - half
            gathered.append(
                cv2.remap(
                    pyramid[d],
                    mx,
                    my,
                    cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=(0, 0, 0, 0),
                )[0]
            )
        h, w = self.camera.height, self.camera.width
        out = np.zeros(h * w, np.uint16)  # the two channels of a pixel as one 16-bit word
        out[self._order] = np.concatenate(gathered).view(np.uint16).ravel()
        return out.view(np.uint8).reshape(h, w, 2)
