"""The batched simulation: N cars, each on its own track, stepped together in numpy.

``DrivingSim(tracks, n_cars)`` holds the state of every car as arrays of length N (no Python
loop over cars anywhere in ``reset`` or ``step``):

* pose ``x``, ``y`` (m), ``psi`` (rad, counter-clockwise from +x), speed ``v`` (m/s),
  ``steering`` (the last command, in [-1, 1], positive left; 0, wheels straight, after a
  reset), ``track`` (index into
  ``sim.world.tracks``);
* where the car is on its track: ``sample`` (the nearest centre-line sample, an index into the
  world's concatenated centre lines), ``s`` (arc length, m, in [0, track length)),
  ``lateral`` (signed offset from the centre line, m, positive to the left) and
  ``heading_error`` (rad, car heading minus centre-line heading, wrapped to [-pi, pi), a
  property computed when asked);
* the episode: ``distance`` (progress along the centre line, m, negative when driving
  backwards), ``steps``, ``off_road`` and ``done``, and the sums the metrics need.

``step(steering, throttle=None)`` moves every car one time step ``dt`` with the kinematic
bicycle model (``car.py``) and returns ``(reward, terminated, truncated)``:

* reward: the progress along the centre line this step, in m (about v * dt = 0.5 m when
  driving well at 10 m/s; negative when driving backwards);
* terminated: the car left the road: its centre is more than width/2 from the centre line;
* truncated: ``steps >= max_steps``, or ``distance >= max_laps`` laps (when max_laps is set).

Cars that are done stay where they are (reward 0) until ``reset(cars=...)`` restarts them.

Localisation is one lookup: the texel under the car holds its nearest centre-line sample
(``ground.py``); a dot product with that sample's tangent and normal gives s and the lateral
offset.
"""

from __future__ import annotations

import numpy as np

from coursekit.driving.car import CarParams, bicycle_step
from coursekit.driving.ground import RESOLUTION, TrackSet
from coursekit.driving.tracks import get_track

__all__ = ["DrivingSim"]


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class DrivingSim:
    """N cars on their tracks (see the module docstring).

    tracks: a TrackSet, or a list of Tracks / track specs (names, seeds); n_cars: default one
    car per track; car i starts on track i % n_tracks. params: CarParams (speed, dt, ...).
    max_steps, max_laps: episode limits (truncation); speed_control: ``step`` takes a throttle.
    """

    def __init__(self, tracks, n_cars: int | None = None, params: CarParams | None = None,
                 max_steps: int = 1000, max_laps: float | None = None,
                 speed_control: bool = False):
        if isinstance(tracks, TrackSet):
            self.world = tracks
        else:
            if isinstance(tracks, (str, int)) or not hasattr(tracks, "__iter__"):
                tracks = [tracks]
            self.world = TrackSet([get_track(t) for t in tracks])
        n_cars = len(self.world) if n_cars is None else n_cars
        if isinstance(n_cars, bool) or not isinstance(n_cars, (int, np.integer)) or n_cars < 1:
            raise ValueError(f"n_cars must be a positive integer, got {n_cars!r}")
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) \
                or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        if max_laps is not None and not (np.isfinite(max_laps) and max_laps > 0):
            raise ValueError(f"max_laps must be None or a positive number, got {max_laps!r}")
        self.params = params if params is not None else CarParams()
        self.n_cars = int(n_cars)
        self._shape = (self.n_cars,)
        self.max_steps, self.max_laps = int(max_steps), max_laps
        self.speed_control = bool(speed_control)
        n = self.n_cars
        self.track = np.arange(n) % len(self.world)
        z = np.zeros(n)
        self.x, self.y, self.psi, self.v = z.copy(), z.copy(), z.copy(), z.copy()
        self.steering, self.s, self.lateral = z.copy(), z.copy(), z.copy()
        self.distance, self.abs_lateral_sum, self.abs_dsteer_sum = z.copy(), z.copy(), z.copy()
        self.sample = self.world.first[self.track].copy()
        self.steps = np.zeros(n, dtype=np.int64)
        self.off_road = np.zeros(n, dtype=bool)
        self.done = np.ones(n, dtype=bool)  # until reset
        self._set_tracks()

    # --- episodes ------------------------------------------------------------------------
    def reset(self, seed=None, cars=None, track=None, start: str = "random",
              noise=(0.5, 0.1)):
        """Start new episodes for ``cars`` (None: all; or indices / a boolean mask).

        seed: an int, None or a numpy Generator (then its draws are used). track: None keeps
        each car's track, else a track index per reset car (or one for all). start: "random"
        (a uniformly random point of the track) or "line" (the start line, s = 0). noise:
        (lateral m, heading rad): the start is off the centre line by U(-a, a) and turned by
        U(-b, b) (zero for "line" start).
        """
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        idx = np.arange(self.n_cars) if cars is None else np.asarray(cars)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        if start not in ("random", "line"):
            raise ValueError(f"start must be 'random' or 'line', got {start!r}")
        if track is not None:
            track = np.broadcast_to(np.asarray(track, dtype=np.int64), idx.shape)
            if np.any((track < 0) | (track >= len(self.world))):
                raise ValueError(f"track indices must be in 0..{len(self.world) - 1}")
            self.track[idx] = track
        self._set_tracks()
        w, t, k = self.world, self.track[idx], len(idx)
        if start == "random":
            local = rng.integers(0, w.n_samples[t])
            lat = rng.uniform(-noise[0], noise[0], size=k)
            turn = rng.uniform(-noise[1], noise[1], size=k)
        else:
            local, lat, turn = np.zeros(k, dtype=np.int64), np.zeros(k), np.zeros(k)
        g = w.first[t] + local
        self.x[idx] = w.points[g, 0] + lat * w.normal[g, 0]
        self.y[idx] = w.points[g, 1] + lat * w.normal[g, 1]
        self.psi[idx] = w.heading[g] + turn
        self.v[idx] = self.params.speed
        self.steering[idx] = 0.0
        self.sample[idx] = g
        self.s[idx] = w.s[g]
        self.lateral[idx] = lat
        for a in (self.distance, self.abs_lateral_sum, self.abs_dsteer_sum):
            a[idx] = 0.0
        self.steps[idx] = 0
        self.off_road[idx] = False
        self.done[idx] = False

    # --- one time step ---------------------------------------------------------------------
    def check_steering(self, steering, name: str = "steering") -> np.ndarray:
        """``steering`` as a float array of shape (n_cars,), or a clear ValueError."""
        a = np.asarray(steering, dtype=np.float64)
        if a.shape != self._shape:
            # also accepted: (n_cars, 1) (a batch of Box((1,)) actions), a scalar for one car
            if a.shape == (self.n_cars, 1) or (a.ndim == 0 and self.n_cars == 1):
                a = a.reshape(self.n_cars)
            else:
                raise ValueError(f"{name} must have shape ({self.n_cars},), one command in "
                                 f"[-1, 1] per car, got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} must be finite numbers in [-1, 1], got NaN or inf "
                             f"(car {int(np.flatnonzero(~np.isfinite(a))[0])})")
        return a

    def step(self, steering, throttle=None):
        """Advance every car by one time step; returns (reward, terminated, truncated)."""
        u = self.check_steering(steering)
        if self.n_cars == 1 and not self.done[0]:
            return self._step_one(float(u[0]), throttle)
        u = np.minimum(np.maximum(u, -1.0), 1.0)  # clip (np.clip is slower on small arrays)
        p, w = self.params, self.world
        all_active = not self.done.any()
        active = None if all_active else ~self.done
        if self.speed_control:
            if throttle is None:
                raise ValueError("this simulation has speed control: step(steering, throttle)")
            a = np.clip(self.check_steering(throttle, "throttle"), -1.0, 1.0)
            v = np.clip(self.v + a * p.max_accel * p.dt, p.min_speed, p.max_speed)
            self.v = v if all_active else np.where(active, v, self.v)
        elif throttle is not None:
            raise ValueError("this simulation drives at a constant speed: give no throttle "
                             "(use speed_control=True for a second action)")
        x, y, psi = bicycle_step(p, self.x, self.y, self.psi, self.v, u)
        if not all_active:  # cars that are done stay put
            x, y, psi = (np.where(active, a, b) for a, b in
                         ((x, self.x), (y, self.y), (psi, self.psi)))
            u = np.where(active, u, self.steering)
        # Where is each car? The texel under it holds its nearest centre-line sample.
        g = w.nearest.take(self.texel_of(x, y), mode="clip")
        lost = g < 0
        if lost.any():
            g = np.where(lost, self.sample, g)
        f = w.frame[g]  # (N, 7): x, y, tangent, normal, s of the sample
        rx, ry = x - f[:, 0], y - f[:, 1]
        lat = rx * f[:, 4] + ry * f[:, 5]
        length = self._length
        s = (f[:, 6] + rx * f[:, 2] + ry * f[:, 3]) % length
        ds = s - self.s
        ds -= length * np.rint(ds / length)  # across the start line
        dsteer = np.abs(u - self.steering)
        abs_lat = np.abs(lat)
        if all_active:
            reward = ds
        else:
            reward = np.where(active, ds, 0.0)
            abs_lat[~active] = 0.0
            dsteer[~active] = 0.0
        self.abs_dsteer_sum += dsteer
        self.x, self.y, self.psi, self.steering = x, y, psi, u
        self.sample, self.s, self.lateral = g, s, lat
        self.distance += reward
        self.abs_lateral_sum += abs_lat
        if all_active:
            self.steps += 1
        else:
            self.steps += active
        off = np.abs(lat) > self._half_width
        off |= lost
        limit = self.steps >= self.max_steps
        if self.max_laps is not None:
            limit |= self.distance >= self.max_laps * length
        if not all_active:
            off &= active
            limit &= active
        truncated = limit & ~off
        self.off_road |= off
        self.done |= off
        self.done |= truncated
        return reward, off, truncated

    def _step_one(self, u: float, throttle):
        """``step`` for one car that is not done, in Python floats.

        The same operations in the same order as the arrays above: Python's float arithmetic
        is IEEE double precision like numpy's, and the trigonometric functions are numpy's own
        (called on scalars), so the results are the same bit for bit; what is saved is
        numpy's cost per call, which on arrays of one element is the whole cost.
        """
        p, w = self.params, self.world
        u = min(max(u, -1.0), 1.0)
        v = float(self.v[0])
        if self.speed_control:
            if throttle is None:
                raise ValueError("this simulation has speed control: step(steering, throttle)")
            a = min(max(float(self.check_steering(throttle, "throttle")[0]), -1.0), 1.0)
            v = min(max(v + a * p.max_accel * p.dt, p.min_speed), p.max_speed)
            self.v = np.array([v])
        elif throttle is not None:
            raise ValueError("this simulation drives at a constant speed: give no throttle "
                             "(use speed_control=True for a second action)")
        # bicycle_step, written out for scalars
        x0, y0, psi0 = float(self.x[0]), float(self.y[0]), float(self.psi[0])
        beta = float(np.arctan(float(np.tan(u * p.max_steer)) * (p.lr / p.wheelbase)))
        course = psi0 + beta
        step = v * p.dt
        x = x0 + step * float(np.cos(course))
        y = y0 + step * float(np.sin(course))
        psi = psi0 + step * float(np.sin(beta)) * (1 / p.lr)
        # texel_of and the localisation, as in step
        inv = 1.0 / RESOLUTION
        texel = int(y * inv - float(self._row_offset[0])) * w.n_cols \
            + int(x * inv - float(self._col_offset[0]))
        nearest = w.nearest
        g = int(nearest[min(max(texel, 0), nearest.size - 1)])  # (take's mode="clip")
        lost = g < 0
        if lost:
            g = int(self.sample[0])
        fx, fy, tx, ty, nx, ny, fs = w.frame[g].tolist()
        rx, ry = x - fx, y - fy
        lat = rx * nx + ry * ny
        length = float(self._length[0])
        s = (fs + rx * tx + ry * ty) % length
        ds = s - float(self.s[0])
        ds -= length * round(ds / length)  # (round: half to even, as np.rint)
        self.abs_dsteer_sum[0] += abs(u - float(self.steering[0]))
        self.x, self.y, self.psi = np.array([x]), np.array([y]), np.array([psi])
        self.steering = np.array([u])
        self.sample = np.array([g], dtype=nearest.dtype)
        self.s, self.lateral = np.array([s]), np.array([lat])
        self.distance[0] += ds
        self.abs_lateral_sum[0] += abs(lat)
        self.steps[0] += 1
        off = abs(lat) > float(self._half_width[0]) or lost
        limit = int(self.steps[0]) >= self.max_steps
        if self.max_laps is not None:
            limit = limit or float(self.distance[0]) >= self.max_laps * length
        truncated = limit and not off
        self.off_road[0] |= off
        self.done[0] = bool(self.done[0]) or off or truncated
        return np.array([ds]), np.array([off]), np.array([truncated])

    @property
    def heading_error(self) -> np.ndarray:
        """Car heading minus the centre line's heading at its nearest sample, in [-pi, pi)."""
        return (self.psi - self.world.heading[self.sample] + np.pi) % (2 * np.pi) - np.pi

    def texel_of(self, x, y):
        """Flat atlas index of the texel under positions x, y (one per car, or (N, P))."""
        inv = 1.0 / RESOLUTION
        col_offset, row_offset = self._col_offset, self._row_offset
        if np.ndim(x) == 2:
            col_offset, row_offset = col_offset[:, None], row_offset[:, None]
        row = (y * inv - row_offset).astype(np.int64)
        row *= self.world.n_cols
        row += (x * inv - col_offset).astype(np.int64)
        return row

    def _set_tracks(self):
        """Per-car copies of the track constants used every step (after ``track`` changes)."""
        w, t = self.world, self.track
        self._length = w.length[t]
        self._half_width = w.width[t] / 2
        # texel column = x / res - col_offset, atlas row = y / res - row_offset
        self._col_offset = w.x0[t] / RESOLUTION
        self._row_offset = w.y0[t] / RESOLUTION - w.row0[t]

    # --- queries ---------------------------------------------------------------------------
    def curvature_ahead(self, distances) -> np.ndarray:
        """(N, K) centre-line curvature (1/m) at the given distances (m) ahead of each car."""
        w, t = self.world, self.track
        k = np.round(np.asarray(distances, dtype=np.float64)[None, :]
                     / w.spacing[t][:, None]).astype(np.int64)
        local = (self.sample - w.first[t])[:, None] + k
        return w.curvature[w.first[t][:, None] + local % w.n_samples[t][:, None]]

    def point_ahead(self, distance) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) of the centre-line point ``distance`` m (scalar or (N,)) ahead of each car's
        nearest sample, interpolated between samples."""
        w, t = self.world, self.track
        f = (self.s + distance) / w.spacing[t]
        i0 = np.floor(f).astype(np.int64)
        frac = f - i0
        n, first = w.n_samples[t], w.first[t]
        a, b = first + i0 % n, first + (i0 + 1) % n
        return ((1 - frac) * w.points[a, 0] + frac * w.points[b, 0],
                (1 - frac) * w.points[a, 1] + frac * w.points[b, 1])

    @property
    def laps(self) -> np.ndarray:
        """Completed laps of each car (distance / track length, rounded down, >= 0)."""
        return np.maximum(np.floor(self.distance / self.world.length[self.track]), 0).astype(
            np.int64)

    def metrics(self):
        """The episode metrics of every car so far (a ``DrivingMetrics``)."""
        from coursekit.driving.metrics import DrivingMetrics

        return DrivingMetrics.of(self)
