"""Closed tracks: a dense centreline polyline with exact signed cross-track error and progress.

The road *is* the polyline (the texture is drawn from the same points), so the cross-track error
of a point is its exact signed distance to the polyline, and progress is the arc length of its
projection. Tracks are generated from a seed (a smooth star-shaped loop whose curvature is bounded
so that a car at cruising speed can follow it) or are presets: ``lake`` (gentle loop), ``twisty``
(tight bends both ways), ``oval`` (two straights and two half circles: hand-checkable geometry)
and ``seed:<n>`` for any seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from workbench.errors import ConfigError

DEFAULT_SPACING = 0.25  # metres between centreline vertices: sagitta error < 1 mm at R = 10 m


@dataclass(frozen=True)
class Projection:
    """A point projected on the centreline.

    Attributes:
        s: arc length of the foot point, metres, in [0, length).
        cte: signed distance to the centreline, metres, positive = right of it.
        heading: road heading at the foot point, radians.
        segment: index of the polyline segment holding the foot point.
    """

    s: float
    cte: float
    heading: float
    segment: int


@dataclass(frozen=True, eq=False)
class Track:
    """A closed road around a centreline.

    Attributes:
        name: preset or ``seed:<n>`` name.
        points: ``(N, 2)`` centreline vertices, metres, in driving order; the loop closes from the
            last vertex back to the first.
        half_width: road half-width, metres; the car is off track when ``|cte|`` exceeds it.
        shoulder: width of the dirt shoulder beyond each road edge, metres.
    """

    name: str
    points: np.ndarray
    half_width: float = 3.0
    shoulder: float = 1.2

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 8:
            raise ConfigError(
                f"track '{self.name}': expected (N>=8, 2) centreline points, got {pts.shape}"
            )
        if not (self.half_width > 0):
            raise ConfigError(f"track '{self.name}': half_width must be > 0, got {self.half_width}")
        seg = np.roll(pts, -1, axis=0) - pts
        if np.any(np.hypot(seg[:, 0], seg[:, 1]) < 1e-9):
            raise ConfigError(f"track '{self.name}': centreline has repeated points")
        object.__setattr__(self, "points", pts)

    # -- geometry tables --------------------------------------------------------------------

    @cached_property
    def _segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        seg = np.roll(self.points, -1, axis=0) - self.points
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        tangents = seg / lengths[:, None]
        return seg, lengths, tangents

    @cached_property
    def s(self) -> np.ndarray:
        """``(N,)`` arc length at each vertex, metres (``s[0] = 0``)."""
        _seg, lengths, _t = self._segments
        return np.concatenate([[0.0], np.cumsum(lengths)[:-1]])

    @cached_property
    def length(self) -> float:
        """Lap length, metres."""
        return float(self._segments[1].sum())

    @cached_property
    def headings(self) -> np.ndarray:
        """``(N,)`` heading of each segment, radians."""
        t = self._segments[2]
        return np.arctan2(t[:, 1], t[:, 0])

    @cached_property
    def curvature(self) -> np.ndarray:
        """``(N,)`` signed curvature at each vertex, 1/m (positive = left turn)."""
        h = self.headings
        turn = np.angle(np.exp(1j * (h - np.roll(h, 1))))
        _seg, lengths, _t = self._segments
        return turn / (0.5 * (lengths + np.roll(lengths, 1)))

    @cached_property
    def _tree(self):
        from scipy.spatial import cKDTree

        return cKDTree(self.points)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the centreline, metres."""
        lo = self.points.min(axis=0)
        hi = self.points.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    # -- queries ----------------------------------------------------------------------------

    def project(self, x: float, y: float) -> Projection:
        """Exact projection of the point ``(x, y)`` on the closed centreline polyline.

        The nearest vertex is found with a KD-tree; the foot point lies on one of the segments
        that meet there, unless the point is farther from the road than the local radius of
        curvature, so a few vertices on each side are searched too.
        """
        n = len(self.points)
        _d, nearest = self._tree.query((x, y), k=4)
        candidates = np.unique(
            (np.asarray(nearest)[:, None] + np.arange(-2, 2)[None, :]).ravel() % n
        )
        seg, lengths, tangents = self._segments
        start = self.points[candidates]
        rel = np.array([x, y]) - start
        along = np.clip((rel * tangents[candidates]).sum(axis=1), 0.0, lengths[candidates])
        foot = start + tangents[candidates] * along[:, None]
        dist2 = ((np.array([x, y]) - foot) ** 2).sum(axis=1)
        best = int(np.argmin(dist2))
        i = int(candidates[best])
        t = tangents[i]
        offset = np.array([x, y]) - foot[best]
        # the magnitude is the distance to the foot point (at a vertex on the outside of a bend
        # the foot is the vertex itself, not a perpendicular foot); the sign says which side:
        # right of the direction of travel is the tangent turned clockwise, (t_y, -t_x)
        side = float(offset[0] * t[1] - offset[1] * t[0])
        cte = math.copysign(math.sqrt(float(dist2[best])), side)
        s = float((self.s[i] + along[best]) % self.length)
        return Projection(s=s, cte=cte, heading=float(self.headings[i]), segment=i)

    def pose_at(self, s: float) -> tuple[float, float, float]:
        """(x, y, heading) of the centreline at arc length ``s`` (taken modulo the lap)."""
        s = float(s) % self.length
        i = int(np.searchsorted(self.s, s, side="right") - 1)
        _seg, _lengths, tangents = self._segments
        p = self.points[i] + tangents[i] * (s - self.s[i])
        return float(p[0]), float(p[1]), float(self.headings[i])

    def offset_polyline(self, offset: float) -> np.ndarray:
        """``(N, 2)`` points at a signed lateral ``offset`` from the centreline (positive = right),
        using vertex normals (averaged segment normals)."""
        t = self._segments[2]
        tv = t + np.roll(t, 1, axis=0)
        tv /= np.linalg.norm(tv, axis=1, keepdims=True)
        right = np.stack([tv[:, 1], -tv[:, 0]], axis=1)
        return self.points + right * offset

    def reversed(self) -> Track:
        """The same road driven the other way round (the CTE sign follows the new direction)."""
        return Track(f"{self.name}", self.points[::-1].copy(), self.half_width, self.shoulder)

    # -- constructors -----------------------------------------------------------------------

    @staticmethod
    def from_closed_curve(
        name: str, curve: np.ndarray, spacing: float = DEFAULT_SPACING, **kw: float
    ) -> Track:
        """Resample a densely sampled closed curve ``(M, 2)`` at uniform arc-length ``spacing``."""
        curve = np.asarray(curve, dtype=np.float64)
        closed = np.vstack([curve, curve[:1]])
        step = np.hypot(*np.diff(closed, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(step)])
        n = max(8, int(round(s[-1] / spacing)))
        grid = np.linspace(0.0, s[-1], n, endpoint=False)
        pts = np.stack([np.interp(grid, s, closed[:, 0]), np.interp(grid, s, closed[:, 1])], axis=1)
        return Track(name, pts, **kw)

    @staticmethod
    def oval(
        straight: float = 60.0,
        radius: float = 25.0,
        spacing: float = DEFAULT_SPACING,
        name: str = "oval",
        **kw: float,
    ) -> Track:
        """Two straights of length ``straight`` joined by half circles of ``radius``,
        counter-clockwise, starting at ``(-straight/2, -radius)`` heading +x."""
        pieces = []
        n_straight = max(2, int(round(straight / spacing)))
        n_arc = max(8, int(round(math.pi * radius / spacing)))
        xs = np.linspace(-straight / 2, straight / 2, n_straight, endpoint=False)
        pieces.append(np.stack([xs, np.full_like(xs, -radius)], axis=1))
        a = np.linspace(-math.pi / 2, math.pi / 2, n_arc, endpoint=False)
        pieces.append(np.stack([straight / 2 + radius * np.cos(a), radius * np.sin(a)], axis=1))
        pieces.append(np.stack([-xs, np.full_like(xs, radius)], axis=1))
        pieces.append(np.stack([-straight / 2 - radius * np.cos(a), -radius * np.sin(a)], axis=1))
        return Track(name, np.vstack(pieces), **kw)

    @staticmethod
    def generate(
        seed: int,
        *,
        mean_radius: float = 55.0,
        harmonics: int = 4,
        roughness: float = 0.18,
        min_radius: float = 22.0,
        name: str | None = None,
        half_width: float = 3.0,
        shoulder: float = 1.2,
    ) -> Track:
        """A smooth star-shaped loop from ``seed``:
        ``r(theta) = R (1 + sum_k a_k cos(k theta + phi_k))``.

        The amplitudes are shrunk until the tightest bend has a radius of at least ``min_radius``
        and the road never comes within a road width of itself elsewhere, so every generated
        track can be driven at cruising speed.
        """
        rng = np.random.default_rng([int(seed), 7919])
        k = np.arange(2, 2 + harmonics)
        amp = rng.uniform(0.4, 1.0, size=harmonics) * roughness / np.sqrt(k - 1)
        phase = rng.uniform(0, 2 * math.pi, size=harmonics)
        theta = np.linspace(0, 2 * math.pi, 4096, endpoint=False)
        for _ in range(60):
            r = mean_radius * (
                1 + (amp[:, None] * np.cos(k[:, None] * theta + phase[:, None])).sum(axis=0)
            )
            curve = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
            track = Track.from_closed_curve(
                name or f"seed:{seed}", curve, half_width=half_width, shoulder=shoulder
            )
            if (
                np.max(np.abs(track.curvature_smooth())) <= 1.0 / min_radius
                and track.clearance() > 2 * (half_width + shoulder) + 4.0
            ):
                return track
            amp *= 0.85
        raise ConfigError(
            f"could not generate a drivable track from seed {seed}"
        )  # pragma: no cover

    # -- checks -----------------------------------------------------------------------------

    def curvature_smooth(self, window_m: float = 2.0) -> np.ndarray:
        """Curvature averaged over ``window_m`` of arc (removes resampling jitter), 1/m."""
        w = max(1, int(round(window_m / (self.length / len(self.points)))))
        kernel = np.ones(w) / w
        padded = np.concatenate([self.curvature[-w:], self.curvature, self.curvature[:w]])
        return np.convolve(padded, kernel, mode="same")[w:-w]

    @cached_property
    def _curvature_4m(self) -> np.ndarray:
        return self.curvature_smooth(4.0)

    def curvature_at(self, s: float) -> float:
        """Signed curvature (1/m, positive = left turn) of the road at arc length ``s``
        (wrapped to the lap), averaged over 4 m."""
        curvature = self._curvature_4m
        index = int(np.searchsorted(self.s, s % self.length, side="right")) - 1
        return float(curvature[index % len(curvature)])

    def clearance(self) -> float:
        """Smallest distance between two centreline points more than 3 road widths apart along
        the lap (how close the road comes to itself), metres."""
        sub = self.points[:: max(1, len(self.points) // 1500)]
        s = self.s[:: max(1, len(self.points) // 1500)]
        d = np.hypot(sub[:, None, 0] - sub[None, :, 0], sub[:, None, 1] - sub[None, :, 1])
        ds = np.abs(s[:, None] - s[None, :])
        ds = np.minimum(ds, self.length - ds)
        d[ds < 6 * self.half_width + 2 * self.shoulder + 10.0] = np.inf
        return float(d.min())


PRESETS = ("lake", "twisty", "oval")


def make_track(name: str) -> Track:
    """A track by name (see :func:`_make_track`); cached, as generating one takes ~0.1 s."""
    return _make_track(name.strip().lower())


@lru_cache(maxsize=16)
def _make_track(name: str) -> Track:
    """A track by name: a preset (``lake``, ``twisty``, ``oval``) or ``seed:<n>``.

    Raises:
        ConfigError: for an unknown name, listing the valid ones.
    """
    key = name.strip().lower()
    if key == "lake":
        # a gentle loop about 360 m long, bends no tighter than 35 m
        return Track.generate(
            3, mean_radius=58.0, harmonics=3, roughness=0.16, min_radius=35.0, name="lake"
        )
    if key == "twisty":
        # lobes with tight bends both ways (about 135 degrees of right turns per lap), down to
        # 15 m radius; seed chosen among a dozen for the most right-hand turning
        return Track.generate(
            1, mean_radius=70.0, harmonics=5, roughness=0.7, min_radius=15.0, name="twisty"
        )
    if key == "oval":
        return Track.oval()
    if key.startswith("seed:"):
        try:
            seed = int(key[5:])
        except ValueError:
            seed = None
        if seed is not None and seed >= 0:
            return Track.generate(seed, name=f"seed:{seed}")
    raise ConfigError(
        f"unknown track '{name}'. Available tracks: {', '.join(PRESETS)}, or seed:<n> for a "
        "generated one (n >= 0)"
    )
