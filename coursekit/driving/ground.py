"""The ground: each track painted once onto a grid of texels, and many tracks in one buffer.

Every observation (camera, top view, rays) and the car's position on the track are *lookups*
into these grids, so a step costs a few vectorised numpy gathers and no drawing.

One texel is ``RESOLUTION`` = 0.25 m square. Texel (row, col) of a track's grid covers
x in [x0 + col*res, x0 + (col+1)*res), y in [y0 + row*res, ...): row 0 is the *south* edge
(like a matplotlib image with ``origin="lower"``). The grid extends ``MARGIN`` metres of grass
beyond the road on every side, more than the camera sees, so a car on or near the road never
looks off the grid. Each grid holds

* ``gray``: uint8 grey levels: grass about 60 (seeded noise), asphalt 105, white edge lines
  230 (0.25 m wide, 0.15 m inside the edge), a dashed centre line 200 (0.4 m wide, 2 m dash,
  2 m gap) and a start line 240 across the road at s = 0.
* ``road``: bool, True on the road (|lateral offset| <= width/2).
* ``nearest``: int32, the index of the nearest centre-line sample for texels within 1 m of the
  road, else -1. It turns "where is the car along the track" into one lookup (then one dot
  product with the sample's tangent and normal refines it).

The grids are computed by *splatting*: every centre-line sample claims the texels within
width/2 + 1 m of it, and each texel keeps its nearest claimant (``np.minimum.at``).

``TrackSet(tracks)`` stacks the grids of many tracks into one atlas, and concatenates their
centre lines, so cars on different tracks are handled by the same gathers: a car's texel is
``(row0[track] + row) * n_cols + col``.
"""

from __future__ import annotations

import numpy as np

from coursekit.driving.tracks import Track

__all__ = ["GROUND", "MARGIN", "RESOLUTION", "Ground", "TrackSet", "paint"]

RESOLUTION = 0.25  # m per texel
MARGIN = 35.0  # m of grass around the road
GROUND = {"grass": 60, "road": 105, "edge": 230, "centre": 200, "start": 240, "sky": 190}
_NEAR = 1.0  # m beyond the road edge where ``nearest`` is still filled in


class Ground:
    """The painted grids of one track (see the module docstring)."""

    def __init__(self, track: Track, gray, road, nearest, x0: float, y0: float):
        self.track, self.gray, self.road, self.nearest = track, gray, road, nearest
        self.x0, self.y0 = x0, y0

    @property
    def shape(self):
        return self.gray.shape

    @property
    def extent(self):
        """(left, right, bottom, top) in metres, for ``imshow(..., origin="lower")``."""
        rows, cols = self.gray.shape
        return (self.x0, self.x0 + cols * RESOLUTION, self.y0, self.y0 + rows * RESOLUTION)


def paint(track: Track, seed: int = 0) -> Ground:
    """Paint ``track`` onto its grid (grass noise drawn from ``seed``)."""
    res = RESOLUTION
    half = track.width / 2
    lo = track.points.min(axis=0) - half - MARGIN
    hi = track.points.max(axis=0) + half + MARGIN
    cols, rows = (np.ceil((hi - lo) / res)).astype(int)
    x0, y0 = lo
    # Stencil: texel offsets within the claim radius of a sample.
    reach = half + _NEAR + res
    k = int(np.ceil(reach / res))
    dr, dc = np.mgrid[-k:k + 1, -k:k + 1]
    keep = (dr**2 + dc**2) * res**2 <= (reach + res) ** 2
    dr, dc = dr[keep], dc[keep]
    pts = track.points
    c0 = np.floor((pts[:, 0] - x0) / res).astype(np.int64)
    r0 = np.floor((pts[:, 1] - y0) / res).astype(np.int64)
    rr = r0[:, None] + dr  # (M, S): candidate texels of every sample
    cc = c0[:, None] + dc
    px = x0 + (cc + 0.5) * res - pts[:, 0:1]
    py = y0 + (rr + 0.5) * res - pts[:, 1:2]
    d_mm = np.sqrt(px**2 + py**2) * 1000
    near = d_mm <= reach * 1000
    sample = np.broadcast_to(np.arange(len(pts))[:, None], rr.shape)[near]
    texel = (rr * cols + cc)[near]
    key = (d_mm[near].astype(np.int64) << 20) | sample  # nearest first, ties by index
    best = np.full(rows * cols, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(best, texel, key)
    claimed = np.flatnonzero(best != np.iinfo(np.int64).max)
    i = (best[claimed] & ((1 << 20) - 1)).astype(np.int64)
    tx = x0 + (claimed % cols + 0.5) * res - pts[i, 0]
    ty = y0 + (claimed // cols + 0.5) * res - pts[i, 1]
    lat = tx * track.normal[i, 0] + ty * track.normal[i, 1]
    s = (track.s[i] + tx * track.tangent[i, 0] + ty * track.tangent[i, 1]) % track.length

    rng = np.random.default_rng([seed, 7])
    gray = (GROUND["grass"] + rng.integers(-12, 13, size=rows * cols)).astype(np.uint8)
    road = np.zeros(rows * cols, dtype=bool)
    nearest = np.full(rows * cols, -1, dtype=np.int32)
    a = np.abs(lat)
    on = a <= half
    road[claimed[on]] = True
    nearest[claimed[a <= half + _NEAR]] = i[a <= half + _NEAR]
    shade = np.where(on, GROUND["road"], gray[claimed])
    shade = np.where(on & (a >= half - 0.4) & (a <= half - 0.15), GROUND["edge"], shade)
    shade = np.where((a <= 0.2) & (s % 4.0 < 2.0), GROUND["centre"], shade)
    shade = np.where(on & (s < 0.6), GROUND["start"], shade)
    gray[claimed] = shade
    shape = (rows, cols)
    return Ground(track, gray.reshape(shape), road.reshape(shape), nearest.reshape(shape),
                  float(x0), float(y0))


class TrackSet:
    """Many tracks' grids and centre lines, concatenated (see the module docstring).

    The grids are stacked into one atlas of ``n_cols`` columns (each padded with grass on
    the right), flattened: texel (row, col) of track t is ``(row0[t] + row) * n_cols + col``.
    Per track t: ``row0[t]``, ``rows[t]``, ``cols[t]``, ``x0[t]``, ``y0[t]`` (the grid's
    south-west corner, m), ``first[t]`` (its first sample in the concatenated centre lines),
    ``n_samples[t]``, ``length[t]``, ``width[t]``, ``spacing[t]``. Per centre-line sample g:
    ``points[g]``, ``tangent[g]``, ``normal[g]``, ``s[g]``, ``curvature[g]``, ``heading[g]``,
    and ``frame[g]`` = (x, y, tangent x, tangent y, normal x, normal y, s), all seven at once.
    """

    def __init__(self, tracks):
        tracks = list(tracks)
        if not tracks or not all(isinstance(t, Track) for t in tracks):
            raise ValueError("TrackSet needs a non-empty list of Track objects")
        self.tracks = tracks
        grounds = [_painted(t) for t in tracks]
        self.grounds = grounds
        self.rows = np.array([g.shape[0] for g in grounds], dtype=np.int64)
        self.cols = np.array([g.shape[1] for g in grounds], dtype=np.int64)
        self.n_cols = int(self.cols.max())
        self.row0 = np.r_[0, np.cumsum(self.rows)[:-1]].astype(np.int64)
        self.x0 = np.array([g.x0 for g in grounds])
        self.y0 = np.array([g.y0 for g in grounds])
        self.n_samples = np.array([len(t.points) for t in tracks], dtype=np.int64)
        self.first = np.r_[0, np.cumsum(self.n_samples)[:-1]].astype(np.int64)
        self.length = np.array([t.length for t in tracks])
        self.width = np.array([t.width for t in tracks])
        self.spacing = np.array([t.spacing for t in tracks])

        def atlas(name, fill, shift=None):
            out = []
            for k, g in enumerate(grounds):
                a = getattr(g, name)
                if shift is not None:
                    a = np.where(a >= 0, a + shift[k], -1)
                pad = np.full((a.shape[0], self.n_cols - a.shape[1]), fill, dtype=a.dtype)
                out.append(np.hstack([a, pad]))
            return np.vstack(out).ravel()

        self.gray = atlas("gray", GROUND["grass"])
        self.road = atlas("road", False)
        self.nearest = atlas("nearest", -1, shift=self.first).astype(np.int32)
        cat = lambda name: np.concatenate([getattr(t, name) for t in tracks])
        self.points, self.tangent, self.normal = cat("points"), cat("tangent"), cat("normal")
        self.s, self.curvature, self.heading = cat("s"), cat("curvature"), cat("heading")
        self.frame = np.column_stack([self.points, self.tangent, self.normal, self.s])

    def __len__(self):
        return len(self.tracks)

    def texels(self, track, x, y):
        """Flat texel index of world positions x, y (any shape broadcasting with ``track``,
        the track index per position); positions off a grid are clipped to its border."""
        col = np.clip(((x - self.x0[track]) / RESOLUTION).astype(np.int64), 0,
                      self.cols[track] - 1)
        row = np.clip(((y - self.y0[track]) / RESOLUTION).astype(np.int64), 0,
                      self.rows[track] - 1)
        return (self.row0[track] + row) * self.n_cols + col


_PAINT_CACHE: dict[int, Ground] = {}


def _painted(track: Track) -> Ground:
    """Each Track object is painted once (tracks from make_track are cached, so are these)."""
    key = id(track)
    hit = _PAINT_CACHE.get(key)
    if hit is None or hit.track is not track:
        hit = _PAINT_CACHE[key] = paint(track)
        if len(_PAINT_CACHE) > 256:
            _PAINT_CACHE.pop(next(iter(_PAINT_CACHE)))
    return hit
