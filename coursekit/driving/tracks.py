"""Tracks: closed roads given by their centre line, procedurally generated or hand-made.

Conventions
-----------
* Units: metres and radians. World axes: x to the east, y to the north; a heading is measured
  counter-clockwise from +x.
* A track is its **centre line**, a closed polyline resampled at equal arc-length steps of
  ``spacing`` metres (default 0.5 m): ``points[i]`` lies at arc length ``s[i] = i * spacing``
  and the last point joins the first. The car drives in the order of the points. The road is
  ``width`` metres wide (half on each side of the centre line); everything else is grass.
* ``tangent[i]`` is the unit driving direction, ``normal[i]`` the unit vector to the *left*
  of it; ``curvature[i]`` is d(heading)/ds in 1/m, positive for a left turn. A signed
  *lateral offset* is positive to the left of the centre line.

Validation (``Track.__init__``): the centre line must be finite and not cross itself, no turn
may be tighter than half the road width (the inner edge would fold over), and two parts of the
road that are far apart along the track must be more than a road width apart (else the road
overlaps itself). Each failure raises a ValueError that says where.

Track sets
----------
``make_track(seed)`` draws a smooth random loop: a polar curve r(theta) = R (1 + sum_k a_k
cos(k theta + phi_k)), k = 2..5, with random radius, amplitudes, phases, rotation and
mirroring (so tracks turn left and right equally often), redrawn until it is valid and no
turn is tighter than ``min_radius``. The same seed always gives the same track.
``training_tracks(n)`` are seeds 0..n-1; ``heldout_tracks(n)`` are seeds 1_000_000.., never
used for training. ``named_track(name)``: "oval" (a stadium, two straights and two half
circles), "figure8" (a figure-eight-like peanut: two lobes with tight ends and a pinched waist
where the road bends the other way) and "hairpins" (a loop with four tight bends).
``get_track(spec)`` accepts a Track, a name, a seed (int) or a string "random-SEED".
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = [
    "HELDOUT_SEED_OFFSET",
    "NAMED_TRACKS",
    "Track",
    "get_track",
    "heldout_tracks",
    "make_track",
    "named_track",
    "training_tracks",
]

DEFAULT_WIDTH = 7.0  # m: two lanes of 3.5 m
HELDOUT_SEED_OFFSET = 1_000_000
NAMED_TRACKS = ("oval", "figure8", "hairpins")


def _wrap(angle):
    """Angle(s) wrapped into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


class Track:
    """A closed road: its centre line resampled every ``spacing`` metres, and its width.

    points: (M, 2) centre-line points in driving order (the loop closes by itself; do not
    repeat the first point); width: road width in m; name: for display.
    """

    def __init__(self, points, width: float = DEFAULT_WIDTH, name: str = "track",
                 spacing: float = 0.5):
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 8:
            raise ValueError(f"points must be an (M, 2) array of centre-line points with M >= 8,"
                             f" got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points must be finite (no NaN or inf)")
        if not (np.isfinite(width) and width > 0):
            raise ValueError(f"width must be a positive number of metres, got {width!r}")
        if not (np.isfinite(spacing) and spacing > 0):
            raise ValueError(f"spacing must be a positive number of metres, got {spacing!r}")
        if np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        seg = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
        if np.any(seg == 0):
            raise ValueError("points must not repeat (two consecutive points are equal)")
        cum = np.r_[0.0, np.cumsum(seg)]
        length = cum[-1]
        n = max(8, round(length / spacing))
        s = np.arange(n) * (length / n)
        closed = np.vstack([pts, pts[:1]])
        self.points = np.column_stack([np.interp(s, cum, closed[:, 0]),
                                       np.interp(s, cum, closed[:, 1])])
        self.width = float(width)
        self.name = str(name)
        self.spacing = length / n
        self.length = float(length)
        self.s = s
        d = np.roll(self.points, -1, axis=0) - np.roll(self.points, 1, axis=0)  # central diff
        self.tangent = d / np.linalg.norm(d, axis=1, keepdims=True)
        self.normal = np.column_stack([-self.tangent[:, 1], self.tangent[:, 0]])
        self.heading = np.arctan2(self.tangent[:, 1], self.tangent[:, 0])
        dh = _wrap(np.roll(self.heading, -1) - np.roll(self.heading, 1))
        self.curvature = dh / (2 * self.spacing)
        self._validate()

    def __repr__(self):
        return (f"Track({self.name!r}, length={self.length:.0f} m, width={self.width:g} m, "
                f"min turn radius={self.min_radius:.1f} m)")

    @property
    def min_radius(self) -> float:
        """Radius of the tightest turn (m), measured on the centre line."""
        return float(1.0 / max(np.abs(self.curvature).max(), 1e-9))

    @property
    def turning(self) -> float:
        """Total turning over one lap in radians: +2 pi counter-clockwise, -2 pi clockwise."""
        return float(np.sum(_wrap(np.roll(self.heading, -1) - self.heading)))

    # --- validation -----------------------------------------------------------------------
    def _validate(self) -> None:
        # Work on a coarser copy (about 1 m between points): enough to find crossings.
        step = max(1, round(1.0 / self.spacing))
        p = self.points[::step]
        s = self.s[::step]
        a, b = p, np.roll(p, -1, axis=0)
        i, j = self._crossing_segments(a, b)
        if i is not None:
            raise ValueError(f"track {self.name!r}: the centre line intersects itself (near "
                             f"s = {s[i]:.0f} m and s = {s[j]:.0f} m); a track must be a "
                             f"simple closed loop")
        if abs(abs(self.turning) - 2 * np.pi) > 0.5:
            raise ValueError(f"track {self.name!r}: the centre line turns "
                             f"{np.degrees(self.turning):.0f} degrees in a lap, expected +-360"
                             f" (a simple closed loop)")
        k = int(np.argmax(np.abs(self.curvature)))
        if self.min_radius <= self.width / 2:
            raise ValueError(f"track {self.name!r}: road width {self.width:g} m is too large "
                             f"for the turn at s = {self.s[k]:.0f} m (radius "
                             f"{self.min_radius:.1f} m): the inner edge would fold over; the "
                             f"width must be less than twice the tightest turn radius")
        # Points further apart along the track than pi*w/2 must be more than w apart: on a
        # valid circle of radius >= w/2 they are (chord 2r sin(pi w / 4r) >= w).
        dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
        sep = np.abs(s[:, None] - s[None, :])
        sep = np.minimum(sep, self.length - sep)
        close = (sep > np.pi * self.width / 2) & (dist < self.width)
        if close.any():
            i, j = np.argwhere(close)[0]
            raise ValueError(f"track {self.name!r}: road width {self.width:g} m is too large: "
                             f"the road would overlap itself (the centre line at s = "
                             f"{s[i]:.0f} m and s = {s[j]:.0f} m is only {dist[i, j]:.1f} m "
                             f"apart, it must be more than the width apart)")

    @staticmethod
    def _crossing_segments(a, b):
        """First pair (i, j) of non-adjacent segments a[i]-b[i], a[j]-b[j] that cross."""
        def orient(p, q, r):  # sign of the cross product (q - p) x (r - p), broadcast
            return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                           - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

        A, B = a[:, None], b[:, None]
        C, D = a[None, :], b[None, :]
        cross = ((orient(A, B, C) * orient(A, B, D) < 0)
                 & (orient(C, D, A) * orient(C, D, B) < 0))
        n = len(a)
        idx = np.arange(n)
        gap = np.abs(idx[:, None] - idx[None, :])
        cross &= np.minimum(gap, n - gap) > 1
        if cross.any():
            i, j = np.argwhere(cross)[0]
            return int(i), int(j)
        return None, None

    # --- queries ----------------------------------------------------------------------------
    def project(self, x, y):
        """Nearest centre-line point of each position (brute force; for resets and tests).

        Returns (index, s, lateral): the nearest sample index, the arc length there (m) and
        the signed lateral offset (m, positive to the left of the driving direction).
        """
        p = np.stack(np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float)), -1)
        d = np.linalg.norm(p[..., None, :] - self.points, axis=-1)
        i = np.argmin(d, axis=-1)
        rel = p - self.points[i]
        lon = np.sum(rel * self.tangent[i], axis=-1)
        lat = np.sum(rel * self.normal[i], axis=-1)
        return i, (self.s[i] + lon) % self.length, lat

    def point_at(self, s):
        """Centre-line position (x, y) and heading at arc length(s) s (m), linear in between."""
        s = np.asarray(s, dtype=np.float64) % self.length
        f = s / self.spacing
        i = np.floor(f).astype(np.int64) % len(self.points)
        j = (i + 1) % len(self.points)
        t = (f - np.floor(f))[..., None]
        xy = (1 - t) * self.points[i] + t * self.points[j]
        return xy[..., 0], xy[..., 1], self.heading[i]


# --- procedural and named tracks ------------------------------------------------------------
def _polar(r, theta, name, width, rotate=0.0, mirror=False):
    x, y = r * np.cos(theta + rotate), r * np.sin(theta + rotate)
    if mirror:  # drive clockwise: mirror y and keep the driving order
        y = -y
    return Track(np.column_stack([x, y]), width=width, name=name)


@lru_cache(maxsize=512)
def make_track(seed: int, width: float = DEFAULT_WIDTH, min_radius: float = 12.0) -> Track:
    """A smooth random closed track, the same for the same seed (see the module docstring).

    width: road width (m); min_radius: no turn of the centre line is tighter than this (m).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not (np.isfinite(min_radius) and min_radius > width / 2):
        raise ValueError(f"min_radius must be more than half the width ({width / 2:g} m), "
                         f"got {min_radius!r}")
    rng = np.random.default_rng([int(seed), 20260])
    theta = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    for _ in range(1000):
        radius = rng.uniform(32.0, 55.0)
        r = np.ones_like(theta)
        for k in range(2, 6):
            r = r + rng.uniform(0.0, 0.32 / k) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
        if r.min() < 0.35:
            continue
        try:
            track = _polar(radius * r, theta, f"random-{seed}", width,
                           rotate=rng.uniform(0, 2 * np.pi), mirror=bool(rng.random() < 0.5))
        except ValueError:
            continue
        if track.min_radius >= min_radius:
            return track
    raise RuntimeError(f"no valid track found for seed {seed}")  # pragma: no cover


def training_tracks(n: int = 16, width: float = DEFAULT_WIDTH) -> list[Track]:
    """The first ``n`` training tracks (seeds 0..n-1)."""
    return [make_track(i, width) for i in range(int(n))]


def heldout_tracks(n: int = 8, width: float = DEFAULT_WIDTH) -> list[Track]:
    """``n`` held-out tracks (seeds 1_000_000..), for testing what was learnt elsewhere."""
    return [make_track(HELDOUT_SEED_OFFSET + i, width) for i in range(int(n))]


@lru_cache(maxsize=32)
def named_track(name: str, width: float = DEFAULT_WIDTH) -> Track:
    """A hand-made lecture track: "oval", "figure8" or "hairpins" (see the module docstring)."""
    if name == "oval":  # a stadium: straights of 80 m, half circles of radius 30 m
        straight, radius = 80.0, 30.0
        n1, n2 = 160, 188
        bottom = np.column_stack([np.linspace(-straight / 2, straight / 2, n1, endpoint=False),
                                  np.full(n1, -radius)])
        a = np.linspace(-np.pi / 2, np.pi / 2, n2, endpoint=False)
        right = np.column_stack([straight / 2 + radius * np.cos(a), radius * np.sin(a)])
        top = -bottom
        left = -right
        return Track(np.vstack([bottom, right, top, left]), width=width, name="oval")
    theta = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    if name == "figure8":  # a peanut: tight lobe ends (radius 11 m), a pinched waist
        r = 42.0 * (1 + 0.5 * np.cos(2 * theta))
        x, y = r * np.cos(theta) * 1.25, r * np.sin(theta)
        return Track(np.column_stack([x, y]), width=width, name="figure8")
    if name == "hairpins":  # four lobes: tight bends (radius 11 m) joined by opposite bends
        r = 50.0 * (1 + 0.22 * np.cos(4 * theta))
        return _polar(r, theta, "hairpins", width)
    raise ValueError(f"unknown track {name!r}; named tracks are {', '.join(NAMED_TRACKS)} "
                     f"(or give a seed, an int, for a random track)")


def get_track(spec, width: float = DEFAULT_WIDTH) -> Track:
    """A Track from a Track, a name ("oval", ...), a seed (int) or "random-SEED"."""
    if isinstance(spec, Track):
        return spec
    if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
        return make_track(int(spec), width)
    if isinstance(spec, str):
        text = spec.strip()
        if text.lstrip("-").isdigit():
            return make_track(int(text), width)
        if text.startswith("random-") and text[7:].isdigit():
            return make_track(int(text[7:]), width)
        return named_track(text, width)
    raise ValueError(f"a track is a Track, a name ({', '.join(NAMED_TRACKS)}), a seed (int) "
                     f"or 'random-SEED', got {spec!r}")
