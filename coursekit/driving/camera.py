"""Observations: what a car senses, for all cars at once, as lookups into the painted ground.

Four modes (``make_observation(mode, **options)``); each object has ``.space`` (the Gymnasium
space of one car's observation) and ``.observe(sim) -> array`` with one row per car.

``camera``  ``Camera``: a grayscale front camera, uint8 (H, W) = (32, 64) by default, row 0
            at the top of the picture, column 0 at the left, like any image (show it with
            ``plt.imshow(img, cmap="gray", vmin=0, vmax=255)``). A pinhole camera ``mount_height``
            = 1.5 m above the ground at the car's centre, pitched ``pitch`` = 10 degrees down,
            horizontal field of view ``fov`` = 90 degrees; the ground is flat, so every pixel
            below the horizon sees one ground point, computed once: its (forward, left)
            position in the car's frame. Each step rotates and translates these points by the
            car's pose and gathers the ground's grey levels (nearest texel): one vectorised
            gather for all cars. Pixels above the horizon or seeing ground further than
            ``max_range`` = 30 m show the sky (grey 190). With ``offsets=(1.0, 0.0, -1.0)``
            several cameras are mounted side by side (lateral offsets in m, positive left, as
            the Udacity simulator's left/centre/right cameras used by PilotNet) and the
            observation is (n_cameras, H, W) in that order.
``topdown`` ``TopDown``: an ego-centred view from above, uint8 (size, size) = (32, 32), 1 m per
            pixel by default; the car at the bottom centre heading up: row 0 is ``ahead`` =
            28 m ahead, column 0 is ``size/2`` m to the left.
``rays``    ``Rays``: float32 (n_rays,) distances in m from the car's centre to the road's
            edge along ``n_rays`` = 11 rays fanned from 90 degrees left to 90 degrees right
            (ray 0 points left), sampled every 0.25 m, capped at ``max_range`` = 30 m.
``state``   ``StateObs``: float32 [lateral offset (m, positive left of the centre line),
            heading error (rad, car heading minus the track's, positive = pointing left),
            curvature of the centre line (1/m, positive left) at ``lookahead`` = (0, 5, 10,
            20) m ahead along the track], plus the speed (m/s) when the car has speed control.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from coursekit.driving.ground import GROUND, RESOLUTION

__all__ = ["OBSERVATIONS", "Camera", "Rays", "StateObs", "TopDown", "make_observation"]

OBSERVATIONS = ("camera", "topdown", "rays", "state")


class _Sampler:
    """Points fixed in the car's frame, (forward, left) in metres, looked up in the ground."""

    def _set_points(self, forward, left):
        self.forward = np.ascontiguousarray(forward, dtype=np.float64).ravel()
        self.left = np.ascontiguousarray(left, dtype=np.float64).ravel()
        # (3, P): forward and left in texels, and a row of ones for the translation
        self._fl1 = np.vstack([self.forward / RESOLUTION, self.left / RESOLUTION,
                               np.ones_like(self.forward)]).astype(np.float32)

    def _texels(self, sim):
        """(N, P) flat atlas indices of the points for every car of ``sim``.

        A point (f, l) of the car frame is at world offset (f cos psi - l sin psi,
        f sin psi + l cos psi) from the car: two small matrix products (BLAS) give the
        texel coordinates of all points of all cars, in float32 (exact to 1/100 texel here).
        """
        n = sim.n_cars
        c, s = np.cos(sim.psi), np.sin(sim.psi)
        mx = np.empty((n, 3), dtype=np.float32)
        my = np.empty((n, 3), dtype=np.float32)
        mx[:, 0], mx[:, 1] = c, -s
        my[:, 0], my[:, 1] = s, c
        mx[:, 2] = sim.x / RESOLUTION - sim._col_offset
        my[:, 2] = sim.y / RESOLUTION - sim._row_offset
        row = (my @ self._fl1).astype(np.int32)
        row *= sim.world.n_cols
        row += (mx @ self._fl1).astype(np.int32)
        return row

class Camera(_Sampler):
    """A grayscale front camera (see the module docstring)."""

    def __init__(self, height: int = 32, width: int = 64, fov: float = np.radians(90),
                 pitch: float = np.radians(10), mount_height: float = 1.5,
                 max_range: float = 30.0, offsets=None):
        for name, v in (("height", height), ("width", width)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 4 <= v <= 512:
                raise ValueError(f"camera {name} must be an integer 4..512 pixels, got {v!r}")
        if not 0 < fov < np.pi:
            raise ValueError(f"fov must be in (0, pi) radians, got {fov!r}")
        if not 0 < mount_height < 10 or not 0 < max_range <= 34:
            raise ValueError("mount_height must be in (0, 10) m and max_range in (0, 34] m "
                             "(the ground's grass margin)")
        self.height, self.width = int(height), int(width)
        self.fov, self.pitch, self.mount_height = float(fov), float(pitch), float(mount_height)
        self.max_range = float(max_range)
        self.offsets = None if offsets is None else tuple(float(o) for o in offsets)
        if self.offsets is not None and (not self.offsets or max(map(abs, self.offsets)) > 3):
            raise ValueError(f"offsets must be lateral camera offsets within +-3 m, got "
                             f"{offsets!r}")
        focal = (self.width / 2) / np.tan(self.fov / 2)  # pixels
        v = np.arange(self.height) + 0.5 - self.height / 2  # down from the image centre
        u = np.arange(self.width) + 0.5 - self.width / 2  # right of the image centre
        # Ray of pixel (v, u) in the car frame (forward, left, up) for a camera pitched down:
        fwd_dir = focal * np.cos(self.pitch) - v * np.sin(self.pitch)
        up_dir = -focal * np.sin(self.pitch) - v * np.cos(self.pitch)
        with np.errstate(divide="ignore"):
            t = np.where(up_dir < 0, self.mount_height / -up_dir, np.inf)  # ray length factor
        forward = t * fwd_dir  # per row
        ground_rows = np.flatnonzero(np.isfinite(forward) & (forward <= self.max_range))
        self.first_ground_row = int(ground_rows[0]) if len(ground_rows) else self.height
        rows = slice(self.first_ground_row, self.height)
        f = np.repeat(forward[rows, None], self.width, axis=1)
        left = -t[rows, None] * u[None, :]
        cams = (0.0,) if self.offsets is None else self.offsets
        self._set_points(np.concatenate([f.ravel()] * len(cams)),
                         np.concatenate([(left + o).ravel() for o in cams]))
        self.n_cameras = len(cams)
        shape = (self.height, self.width) if self.offsets is None else \
            (self.n_cameras, self.height, self.width)
        self.space = spaces.Box(0, 255, shape=shape, dtype=np.uint8)

    def observe(self, sim) -> np.ndarray:
        """uint8 images, (N, H, W), or (N, n_cameras, H, W) with ``offsets``."""
        n, r0 = sim.n_cars, self.first_ground_row
        ground = sim.world.gray.take(self._texels(sim), mode="clip")
        out = np.empty((n, self.n_cameras, self.height, self.width), dtype=np.uint8)
        out[:, :, :r0] = GROUND["sky"]
        out[:, :, r0:] = ground.reshape(n, self.n_cameras, self.height - r0, self.width)
        return out[:, 0] if self.offsets is None else out


class TopDown(_Sampler):
    """An ego-centred top view (see the module docstring)."""

    def __init__(self, size: int = 32, metres_per_pixel: float = 1.0, ahead: float = 28.0):
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 4:
            raise ValueError(f"size must be an integer >= 4 pixels, got {size!r}")
        if not 0 < metres_per_pixel * size <= 66 or not 0 < ahead <= metres_per_pixel * size:
            raise ValueError("the top view must see at most 66 m across, and ahead must be in "
                             "(0, size * metres_per_pixel]")
        self.size, self.mpp, self.ahead = int(size), float(metres_per_pixel), float(ahead)
        k = (np.arange(self.size) + 0.5) * self.mpp
        forward = self.ahead - k  # row 0 furthest ahead
        left = self.size * self.mpp / 2 - k  # column 0 furthest left
        f, lft = np.meshgrid(forward, left, indexing="ij")
        self._set_points(f, lft)
        self.space = spaces.Box(0, 255, shape=(self.size, self.size), dtype=np.uint8)

    def observe(self, sim) -> np.ndarray:
        flat = self._texels(sim)
        return sim.world.gray.take(flat, mode="clip").reshape(sim.n_cars, self.size, self.size)


class Rays(_Sampler):
    """Distances to the road edge along a fan of rays (see the module docstring)."""

    def __init__(self, n_rays: int = 11, spread: float = np.pi, max_range: float = 30.0,
                 step: float = 0.25):
        if isinstance(n_rays, bool) or not isinstance(n_rays, (int, np.integer)) or n_rays < 1:
            raise ValueError(f"n_rays must be a positive integer, got {n_rays!r}")
        if not 0 < max_range <= 34 or not 0 < step <= max_range:
            raise ValueError("max_range must be in (0, 34] m and step in (0, max_range]")
        self.n_rays, self.max_range = int(n_rays), float(max_range)
        self.angles = (np.linspace(spread / 2, -spread / 2, self.n_rays) if self.n_rays > 1
                       else np.zeros(1))
        self.distances = np.arange(1, round(self.max_range / step) + 1) * step
        self._set_points(np.cos(self.angles)[:, None] * self.distances,
                         np.sin(self.angles)[:, None] * self.distances)
        self.space = spaces.Box(0.0, self.max_range, shape=(self.n_rays,), dtype=np.float32)

    def observe(self, sim) -> np.ndarray:
        flat = self._texels(sim)
        off = ~sim.world.road.take(flat, mode="clip").reshape(sim.n_cars, self.n_rays, -1)
        first = np.argmax(off, axis=2)
        dist = np.where(off.any(axis=2), self.distances[first], self.max_range)
        return dist.astype(np.float32)


class StateObs:
    """Lateral offset, heading error, curvature ahead (see the module docstring)."""

    def __init__(self, lookahead=(0.0, 5.0, 10.0, 20.0), speed: bool = False):
        self.lookahead = np.asarray(lookahead, dtype=np.float64)
        if self.lookahead.ndim != 1 or not np.all(np.isfinite(self.lookahead)):
            raise ValueError(f"lookahead must be a 1-D sequence of distances in m, got "
                             f"{lookahead!r}")
        self.speed = bool(speed)
        # Bounds: |lateral| <= 20 m (a car is off the road long before), |heading error| <= pi,
        # |curvature| <= 1 /m (valid tracks turn far wider), speed <= 20 m/s; values clipped.
        low = [-20.0, -np.pi] + [-1.0] * len(self.lookahead) + [0.0] * self.speed
        high = [20.0, np.pi] + [1.0] * len(self.lookahead) + [20.0] * self.speed
        self.space = spaces.Box(np.array(low, np.float32), np.array(high, np.float32),
                                dtype=np.float32)

    def observe(self, sim) -> np.ndarray:
        cols = [sim.lateral, sim.heading_error,
                *sim.curvature_ahead(self.lookahead).T]
        if self.speed:
            cols.append(sim.v)
        obs = np.stack(cols, axis=1).astype(np.float32)
        return np.clip(obs, self.space.low, self.space.high, out=obs)


def make_observation(mode: str, speed: bool = False, **options):
    """The observation object of ``mode`` ("camera", "topdown", "rays", "state") with its
    options, e.g. ``make_observation("camera", height=64, width=128)``. ``speed``: the car has
    speed control (the state observation then includes the speed)."""
    kinds = {"camera": Camera, "topdown": TopDown, "rays": Rays}
    if mode == "state":
        return StateObs(speed=speed, **options)
    if mode not in kinds:
        raise ValueError(f"unknown observation mode {mode!r}; expected one of "
                         f"{', '.join(OBSERVATIONS)}")
    return kinds[mode](**options)
