"""The DeepTraffic game, frame by frame, on many roads at once (numpy, float64).

This is a port of the MIT 6.S094 DeepTraffic game (2018 "v2.0" site code). It follows the
original's order of operations exactly, so that with the same random streams it produces the
same positions, bit for bit, and the same per-run scores. ``Simulation`` advances ``n_roads``
independent roads together: every array has a leading road axis, and one call of ``frame``
advances all of them (the only Python loops are over the at most 20 cars or a handful of map
rows, never over roads).

How one frame goes (the original's order; ``_head`` does 1-7, ``_tail`` 9-10)
--------------------------------------------------------------------------------
1. Clear the occupancy map: every cell "empty" (the original stores 100).
2. Move every car: ``y -= c*a - E`` (``E`` scrolls the road so the ego stays near y = 525),
   slide 20/30 px toward the target lane, re-spawn cars that left the map (a new lane, and for
   white cars a new gas, drawn from the ``v`` stream), then stamp every car into the map.
3. ``E = 1.5 - (y_ego - 525)``.
4. Safety system for every car (``c`` from the 4 cells ahead), then, for white cars, a random
   lane change (a draw from ``v``; 1 % a frame when stopped, 0.2 % when free).
5. Extra red car i decides on frames with G mod 30 == 3*i.
6. The ego is stamped again with its new speed. 7. ``N += c_ego * a_ego``.
8. On frames with G mod 30 == 0 the ego decides. 9. Its action is applied.
10. ``G += 1``; the run's score accumulates ``max(0, c*a)`` of the red cars.

The map
-------
The original's map holds 100 in an empty cell and a car's speed ``c*a`` in the cells it covers.
Here the map holds, per cell, *which* value is there, as an int8 code: a car index 0..19 (the
value is the speed that car had when it was stamped, kept in ``_table``), ``EMPTY`` (100),
``OFF_MAP`` (a padding of cells around the road, value NaN) and ``EGO_AGAIN`` (the ego's second
stamp, step 6). A byte per cell keeps clearing the map of 500 roads cheap. NaN off the road
makes the three readers right without bounds checks: the safety system brakes only for values
``< 100`` (NaN is not), a lane change needs every cell ``>= 100`` (NaN is not, so off-road
blocks, as the original's default 0 does), and the learning input maps NaN to 0.

Quirks of the original kept here because they change scores (see ``reset`` and ``frame``):
the spawn-list removal that deletes the last entry when an entry is missing, spawn rows
``floor(patch/70*700)`` (one pixel high for 7 patches), ``v`` seeded with the run counter, the
constructor's draws from the previous run's ``v`` stream (done by the caller, see
``evaluate.py``), fractional rows in lane-change checks, the ego's action applied only on its
decision frames, and repeated ``a += 0.02`` in float64 (which can end slightly above 2 or below 0).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from coursekit.deeptraffic import rng
from coursekit.deeptraffic.config import (
    FRAMES_PER_DECISION,
    LANES,
    N_ACTIONS,
    N_CARS,
    PATCHES,
    DeepTrafficConfig,
)

__all__ = ["EGO_AGAIN", "EGO_X", "EGO_Y", "EMPTY", "OFF_MAP", "Simulation", "check_actions"]

# Codes stored in the occupancy map (0..19 are car indices).
EMPTY, OFF_MAP, EGO_AGAIN = 20, 21, 22

EGO_Y = 525.0  # the ego's starting top edge; the scroll keeps it near there
EGO_X = 64.0  # 20*3 + 4: lane 3
LATERAL_STEP = 20 / 30  # px per frame while changing lanes: a lane change takes 30 frames
RED_GAS = 1.7  # extra red cars start at 68 mph
EGO_GAS = 2.0  # the ego starts at 80 mph
INITIAL_SAFETY = 1.0  # a new car's c (the constructor sets 1; the safety system sets 2 when free)
SPAWN_TOP, SPAWN_BOTTOM = -34.0, 734.0  # where a car that left the map comes back
# A car covers the cells hit by these sample points (px from its top-left corner).
SAMPLE_DX = np.array([0.0, 10.0])
SAMPLE_DY = np.array([0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0])
SAFETY_DY = np.array([10.0, 20.0, 30.0, 40.0])  # the safety system looks 1..4 patches ahead
SAFETY_CAP = np.array([0.0, 0.5, 1.0, 1.5])  # 0.5*(d-1): stop with a car 1 patch ahead
# The sample coordinates of a frame, computed together in one array (car, sample, road):
# 6 rows floor((y + dy) / 10), for the first and last stamp rows (dy = 0, 30) and the 4 safety
# rows (dy = -10, ..., -40), then 3 columns floor((x + dx) / 20), for the 2 stamp columns
# (dx = 0, 10) and the safety column (dx = 7.5).
#
# Why only the first and last of the 7 stamp rows: the 7 samples y + 0, 5, ..., 30 are 0.5 row
# apart, so their floored rows r0 <= ... <= r6 never skip a row: the car covers exactly the
# rows r0..r6, 3 to 5 of them (usually 4). Rows r0, r0 + 1, r0 + 2, r6 - 1, r6 are always
# among them and together are all of them, so stamping those 5 rows (a row twice does no harm,
# it is the same car) marks exactly the cells the original's 7 samples mark, with 2 row floors
# instead of 7.
_N_ROW_SAMPLES, _N_COL_SAMPLES = 6, 3
_ROW_OFFSET_T = np.array([0.0, 30.0, *-SAFETY_DY])[None, :, None]
_COL_OFFSET_T = np.array([*SAMPLE_DX, 7.5])[None, :, None]
_DIVISOR_T = np.array([10.0] * _N_ROW_SAMPLES + [20.0] * _N_COL_SAMPLES)[None, :, None]
_SAFETY_CAP_T = SAFETY_CAP[None, :, None]  # for arrays laid out (car, d, road)
# Below this Park-Miller state a draw U = (state - 1)/(2**31 - 2) is < 0.985 < 0.99, so it
# cannot trigger a random lane change (see _random_lane_changes).
_LANE_CHANGE_STATE = int(0.985 * (rng.MODULUS - 1))
SPAWN_BLOCK = np.arange(-4, 12)  # patches around a placed car where no other car may start
EGO_BLOCK_PATCH = int(np.floor(EGO_Y / 10 + 4))  # 56


def check_actions(actions, n: int, what: str = "policy") -> np.ndarray:
    """``actions`` as an int64 array of shape (n,), or a ValueError saying what was wrong."""
    arr = np.asarray(actions)
    if arr.shape != (n,):
        raise ValueError(f"{what} must return one action per input row, shape ({n},), "
                         f"got shape {arr.shape}")
    whole = arr.dtype.kind in "iub" or (arr.dtype.kind == "f" and np.all(np.isfinite(arr))
                                         and np.all(arr == np.round(arr)))
    if not whole:
        raise ValueError(f"{what} must return integer actions 0..4, got {arr.dtype} "
                         f"values such as {arr.ravel()[:3]}")
    arr = arr.astype(np.int64)
    if n and (arr.min() < 0 or arr.max() >= N_ACTIONS):
        bad = arr[(arr < 0) | (arr >= N_ACTIONS)][0]
        raise ValueError(f"{what} returned action {bad}; actions must be 0..4 (0 no action, "
                         "1 accelerate, 2 decelerate, 3 left, 4 right)")
    return arr


def _seed_states(seeds) -> np.ndarray:
    """Vectorised ``rng.seed_state`` (JavaScript remainder, then <= 0 -> += 2**31 - 2)."""
    seeds = np.asarray(seeds)
    if seeds.dtype.kind not in "iu":
        raise TypeError(f"seeds must be integers, got dtype {seeds.dtype}")
    s = seeds.astype(np.int64)
    g = np.sign(s) * (np.abs(s) % rng.MODULUS)
    return np.where(g <= 0, g + rng.MODULUS - 1, g)


class Simulation:
    """``n_roads`` independent DeepTraffic roads advancing together, one frame per call.

    Per-car state arrays have shape (n_roads, 20): ``x``, ``y`` (top-left corner, px), ``lane``
    (target lane), ``a`` (gas), ``c`` (safety factor). ``u`` and ``v`` are the roads' two
    Park-Miller streams (int64 states). Call ``reset`` before the first frame.

    ``track_passed`` counts the cars the ego passed (display only, costs a little per frame).
    """

    def __init__(self, n_roads: int = 1, config: DeepTrafficConfig | None = None,
                 track_passed: bool = False):
        if isinstance(n_roads, bool) or not isinstance(n_roads, (int, np.integer)) or n_roads < 1:
            raise ValueError(f"n_roads must be a positive integer, got {n_roads!r}")
        self.config = config = config if config is not None else DeepTrafficConfig()
        if not isinstance(config, DeepTrafficConfig):
            raise TypeError(f"config must be a DeepTrafficConfig, got {type(config).__name__}")
        R = self.n_roads = int(n_roads)
        self.track_passed = track_passed
        self.n_red = config.n_agents  # the ego and the other agents
        self.red = np.arange(N_CARS) < self.n_red
        self.white_cars = np.arange(self.n_red, N_CARS)
        self._powers_white = rng.POWERS[1:len(self.white_cars) + 1]
        self._roads = np.arange(R)

        # Map with padding: PC columns and PR rows of OFF_MAP on each side, so that every read
        # and stamp lands inside the array (cars live in y in [-68, 768]: rows -7..79; checks
        # look up to 14 rows beyond a car, the learning input patches_ahead/behind).
        L, A, B = config.lanes_side, config.patches_ahead, config.patches_behind
        self._pc = max(1, L)
        self._pr = max(16, A + 10, B + 12)
        H, W = PATCHES + 2 * self._pr, LANES + 2 * self._pc
        self._W = W
        self._template = np.full((H, W), OFF_MAP, dtype=np.int8)
        self._template[self._pr:self._pr + PATCHES, self._pc:self._pc + LANES] = EMPTY
        self._occ = np.empty((R, H, W), dtype=np.int8)
        self._occ_flat = self._occ.reshape(-1)
        # Flat index of cell (col 0, row 0) of each road, as float64 so that index arithmetic
        # on floored float coordinates needs one conversion at the end.
        self._base = (self._roads * H * W + self._pr * W + self._pc).astype(np.float64)
        # Values of the map codes: speeds at stamp time, then EMPTY, OFF_MAP, EGO_AGAIN.
        self._table = np.zeros((R, EGO_AGAIN + 1))
        self._table[:, EMPTY] = 100.0
        self._table[:, OFF_MAP] = np.nan
        self._table_flat = self._table.reshape(-1)
        self._table_base = (self._roads * (EGO_AGAIN + 1))
        self._stamp_codes = np.broadcast_to(
            np.arange(N_CARS, dtype=np.int8)[:, None, None, None], (N_CARS, 5, 2, R)).copy()
        self._stamp_index = np.empty((N_CARS, 5, 2, R), dtype=np.intp)
        self._stamp_rows = np.empty((N_CARS, 5, R), dtype=np.intp)
        # Row r (scaled by W) to the stamp rows r0 + 0, 1, 2 and r6 - 1, r6.
        self._first_rows_t = np.array([0, 1, 2])[None, :, None] * W
        self._last_rows_t = np.array([-1, 0])[None, :, None] * W
        self._samples = np.empty((N_CARS, _N_ROW_SAMPLES + _N_COL_SAMPLES, R))
        # After flooring: rows times W, columns plus the road's base index (one multiply-add).
        self._scale_t = np.array([W] * _N_ROW_SAMPLES + [1] * _N_COL_SAMPLES,
                                 dtype=np.float64)[None, :, None]
        self._shift = np.zeros((1, _N_ROW_SAMPLES + _N_COL_SAMPLES, R))
        self._shift[:, _N_ROW_SAMPLES:] = self._base
        self._safety_index = np.empty((N_CARS, 4, R), dtype=np.intp)
        # Learning-input offsets: row offsets h = -A..B-1, lane offsets g = -L..L.
        self._in_rows = np.arange(-A, B, dtype=np.float64)
        self._in_cols = np.arange(-L, L + 1, dtype=np.float64)
        self.G = 0
        self._ready = False

    # ------------------------------------------------------------------------------------------
    # Reset
    # ------------------------------------------------------------------------------------------
    def reset(self, seeds, constructor_draws) -> None:
        """Start a run on every road: the original's reset, vectorised across roads.

        seeds: the run number r per road; both streams ``u`` and ``v`` are seeded with it
        (quirk: ``v`` is seeded with r too, not with a counter of its own).
        constructor_draws: shape (n_roads, 40), the uniforms the 20 car constructors draw, in
        order (lane, gas) per car. The original constructs the cars *before* re-seeding, from
        the ``v`` stream the previous run left; the lanes are overwritten by the placement, so
        only the white cars' gas ``a = 1 + 0.7*(0.5*U)`` survives. (Quirk: the original meant
        lane-dependent speeds through a ``switch`` whose cases never match, so every white car
        gets this default.)
        """
        R = self.n_roads
        seeds = np.broadcast_to(np.asarray(seeds), (R,))
        draws = np.asarray(constructor_draws, dtype=np.float64)
        if draws.shape != (R, 2 * N_CARS):
            raise ValueError(f"constructor_draws must have shape ({R}, {2 * N_CARS}), "
                             f"got {draws.shape}")
        if not np.all((draws >= 0) & (draws < 1)):
            raise ValueError("constructor_draws must be uniforms in [0, 1)")
        self.u = _seed_states(seeds)
        self.v = _seed_states(seeds)
        self.a = 1 + 0.7 * (0.5 * draws[:, 1::2])
        self.c = np.full((R, N_CARS), INITIAL_SAFETY)
        self.x = np.empty((R, N_CARS))
        self.y = np.empty((R, N_CARS))
        self.lane = np.empty((R, N_CARS), dtype=np.int64)
        self._place()
        self.tx = 20.0 * self.lane + 4  # the x a car steers to: its target lane's
        self.x[:] = self.tx
        self.a[:, 1:self.n_red] = RED_GAS
        self.a[:, 0] = EGO_GAS
        self.speed = self.c * self.a
        self.G = 0
        self.E = np.full((R, 1), 1.5)
        self.N = np.zeros((R, self.n_red))  # speed sums for the reward, per red car
        self.score_sum = np.zeros(R)  # the run score's accumulator O
        self.passed = np.zeros(R, dtype=np.int64)
        self.frames_done = 0
        self._changing = False
        self._ready = True

    def _place(self) -> None:
        """The original's placement: cars 1..19 start at random free cells (stream ``u``).

        The legal spawn cells are a list of the 490 indices k = 7*patch + lane in order. Placing a
        car removes its block, the entries 7*(p+g) + lane for g = -4..11 around its patch p,
        one at a time: "find it, then delete the element at that position". Quirk: when an entry
        is not in the list (already removed, or off the road) the original's search returns -1
        and it deletes the *last* element instead. Removal keeps the list sorted, so the list is
        the sorted set of cells still present; ``present`` holds that set per road.
        """
        R, roads = self.n_roads, self._roads
        present = np.ones((R, 7 * PATCHES), dtype=bool)
        last_first = present[:, ::-1]  # a view: argmax finds the last present entry

        def remove_block(patch, lane):
            for g in SPAWN_BLOCK:
                p = patch + g
                k = 7 * p + lane
                inside = (p >= 0) & (p < PATCHES)
                found = inside & present[roads, np.where(inside, k, 0)]
                last = 7 * PATCHES - 1 - np.argmax(last_first, axis=1)
                present[roads, np.where(found, k, last)] = False

        self.y[:, 0], self.x[:, 0], self.lane[:, 0] = EGO_Y, EGO_X, 3
        remove_block(np.full(R, EGO_BLOCK_PATCH), np.full(R, 3))
        uniforms = rng.to_uniform(rng.next_states(self.u, N_CARS - 1))
        self.u = rng.advance(self.u, N_CARS - 1)
        for car in range(1, N_CARS):
            n_free = present.sum(axis=1)
            j = np.floor(n_free * uniforms[:, car - 1]).astype(np.int64)
            k = np.argmax(np.cumsum(present, axis=1) > j[:, None], axis=1)  # the j-th entry
            patch, lane = k // 7, k % 7
            remove_block(patch, lane)  # around the patch itself (the ego's p is y/10 + 4)
            self.lane[:, car] = lane
            self.y[:, car] = np.floor(patch / 70 * 700)  # quirk: 10*patch - 1 for 7 patches

    # ------------------------------------------------------------------------------------------
    # One frame
    # ------------------------------------------------------------------------------------------
    def frame(self, policy: Callable[[np.ndarray], np.ndarray]) -> None:
        """Advance every road by one frame; ``policy(inputs) -> actions`` on decision frames.

        ``policy`` gets the learning inputs of one red car on every road, shape
        (n_roads, n_inputs), and returns one action 0..4 per road.
        """
        self._head(policy)
        if self.G % FRAMES_PER_DECISION == 0:
            inputs, _ = self.ego_decision_inputs()
            self.apply_actions(0, check_actions(policy(inputs), self.n_roads))
        self._tail()

    def _head(self, policy) -> None:
        """Steps 1-7 of a frame (through the extra red cars' decisions and ``N``).

        With ``policy=None`` the extra red cars do not decide here (``DecisionSim`` has them
        act on the ego's decision frames)."""
        if not self._ready:
            raise RuntimeError("call reset() before the first frame")
        x, y = self.x, self.y
        # 2. Move: y -= c*a - E. ``speed`` is c*a as it stands (kept from the previous frame).
        speed = self.speed
        self._table[:, :N_CARS] = speed  # the value each car's stamp holds this frame
        if self.track_passed:
            behind_before = y[:, 1:] >= EGO_Y
        y -= speed - self.E
        if self.track_passed:
            behind_now = y[:, 1:] >= EGO_Y
            self.passed += ((~behind_before & behind_now).sum(1)
                            - (behind_before & ~behind_now).sum(1))
        if self._changing:  # someone is between lanes: slide 20/30 px toward the target
            d = self.tx - x
            snap = np.abs(d) < LATERAL_STEP
            x += np.copysign(LATERAL_STEP, d)
            np.copyto(x, self.tx, where=snap)
            self._changing = np.count_nonzero(snap) < snap.size
        # y + 68 < 0 or y - 68 > 700 (the same as these comparisons in float64); written so
        # that a NaN also lands in _respawn, which explains it.
        if not (y.min() >= -68.0 and y.max() <= 768.0):
            self._respawn()
        # 1.-2. Clear the map and stamp every car. Floored sample coordinates (see _ROW_OFFSET_T):
        # rows (y + 0, 30)/10 of the stamps then (y - 10*d)/10 of the safety system, scaled by
        # the map width W; columns (x + 0, 10)/20 of the stamps then (x + 7.5)/20 of the safety
        # system, shifted to the road's cells. A flat cell index is a row plus a column.
        # Arrays here are laid out (car, sample, road): the road axis innermost keeps numpy's
        # loops long for many roads, and within a road the cars stay in order. Rows and columns
        # share one array so that each step is one numpy call (what a frame of one road costs
        # is mostly the number of calls, not their size).
        nr = _N_ROW_SAMPLES
        samples = self._samples
        np.add(y.T[:, None, :], _ROW_OFFSET_T, out=samples[:, :nr])
        np.add(x.T[:, None, :], _COL_OFFSET_T, out=samples[:, nr:])
        samples /= _DIVISOR_T
        np.floor(samples, out=samples)
        samples *= self._scale_t  # exact: small whole numbers
        samples += self._shift
        index = samples.astype(np.intp)
        rows, cols = index[:, :nr], index[:, nr:]
        stamp_rows = self._stamp_rows
        np.add(rows[:, :1], self._first_rows_t, out=stamp_rows[:, :3])
        np.add(rows[:, 1:2], self._last_rows_t, out=stamp_rows[:, 3:])
        np.add(stamp_rows[:, :, None, :], cols[:, None, :2, :], out=self._stamp_index)
        np.copyto(self._occ, self._template)
        # Later cars overwrite earlier ones, as in the original (numpy assigns in index order).
        self._occ_flat[self._stamp_index] = self._stamp_codes
        pr = self._pr  # undo stamps of cars above or below the road (rows -7..-1, 70..79)
        self._occ[:, pr - 8:pr] = OFF_MAP
        self._occ[:, pr + PATCHES:pr + PATCHES + 11] = OFF_MAP
        # 3. Scroll.
        self.E = 1.5 - (y[:, :1] - EGO_Y)
        # 4. Safety system: c = min(2, 0.5*(d-1), v/a) over the occupied cells d = 1..4 ahead.
        np.add(rows[:, 2:], cols[:, 2:], out=self._safety_index)
        codes = self._occ_flat[self._safety_index]  # (car, d, road)
        v = self._table_flat[codes + self._table_base]
        bound = v / self.a.T[:, None, :]
        np.minimum(bound, _SAFETY_CAP_T, out=bound)
        bound = np.where(v < 100, bound, 2.0)  # empty (100) and off the road (NaN): no limit
        # The minimum over d (min is exact, and a NaN from 0/0 spreads as Math.min's does).
        self.c = np.ascontiguousarray(bound.min(axis=1).T)
        # 4. Random lane changes of the white cars (each draws from v, in car order).
        self._random_lane_changes()
        # 5. Extra red car i decides on frames with G mod 30 == 3*i.
        self.speed = self.c * self.a
        phase = self.G % FRAMES_PER_DECISION
        if policy is not None and phase and phase % 3 == 0 and phase // 3 < self.n_red:
            car = phase // 3
            inputs = self.learning_inputs(car)
            self.apply_actions(car, check_actions(policy(inputs), self.n_roads))
        # 7. The reward's speed sum (step 6, the ego's second stamp, is done where the map is
        # read afterwards: in ego_decision_inputs).
        self.N += self.speed[:, :self.n_red]

    def _tail(self) -> None:
        """Step 10 and the score: ``O += max(0, c_i*a_i) / n_red`` for each red car in order."""
        self.G += 1
        self.frames_done += 1
        if self.n_red == 1:
            self.score_sum += np.maximum(0.0, self.speed[:, 0])
        else:
            terms = np.maximum(0.0, self.speed[:, :self.n_red]) / self.n_red
            # cumsum adds left to right, as the original's loop does (np.sum would pair them).
            self.score_sum = np.cumsum(np.concatenate([self.score_sum[:, None], terms], 1),
                                       axis=1)[:, -1]

    def ego_decision_inputs(self):
        """Steps 6 and 8 on an ego decision frame: stamp the ego again, read its input.

        Returns the ego's learning inputs (n_roads, n_inputs) and the game's reward
        ``(N - 60) / 20`` per road; resets the ego's ``N``.
        """
        self._stamp_ego()
        inputs = self.learning_inputs(0)
        reward = (self.N[:, 0] - 60) / 20
        self.N[:, 0] = 0.0
        return inputs, reward

    def _stamp_ego(self) -> None:
        self._table[:, EGO_AGAIN] = self.c[:, 0] * self.a[:, 0]
        rows = np.floor((self.y[:, 0, None] + SAMPLE_DY) / 10) * self._W
        cols = np.floor((self.x[:, 0, None] + SAMPLE_DX) / 20) + self._base[:, None]
        flat = (rows[:, :, None] + cols[:, None, :]).astype(np.intp)
        inside = (rows >= 0) & (rows < PATCHES * self._W)  # never stamp the padding
        self._occ_flat[flat[inside]] = EGO_AGAIN

    def _read(self, flat: np.ndarray) -> np.ndarray:
        """Map values (100 empty, a speed, NaN off the road) at flat cell indices (road-major)."""
        codes = self._occ_flat[flat]
        shape = (-1,) + (1,) * (flat.ndim - 1)
        return self._table_flat[codes + self._table_base.reshape(shape)]

    # ------------------------------------------------------------------------------------------
    # Re-spawning and lane changes
    # ------------------------------------------------------------------------------------------
    def _respawn(self) -> None:
        """Cars that left the map come back at the other end, in a new lane.

        A car with y + 68 < 0 (far ahead) re-spawns at y = 734, one with y - 68 > 700 (far
        behind) at y = -34. In car order each draws a lane ``floor(7*U)`` and, if white, a gas
        ``1 + 0.7*(0.5*U)`` from ``v``, as the constructor does.
        """
        y = self.y
        if np.isnan(y).any():
            raise FloatingPointError(
                "a car's position became NaN: its gas reached exactly 0 behind a stopped car, "
                "and the safety factor 0/0 is NaN (the original game breaks down there too)")
        ahead, behind = y < -68.0, y > 768.0
        gone = ahead | behind
        roads = np.nonzero(gone.any(axis=1))[0]  # only these roads draw
        n_draws = gone[roads] * np.where(self.red, 1, 2)
        first = np.cumsum(n_draws, axis=1) - n_draws  # position of each car's first draw
        uniforms = rng.to_uniform(rng.next_states(self.v[roads], 2 * N_CARS))
        sub, cars = np.nonzero(gone[roads])
        lane = np.floor(7 * uniforms[sub, first[sub, cars]]).astype(np.int64)
        r = roads[sub]
        self.lane[r, cars] = lane
        self.tx[r, cars] = 20.0 * lane + 4
        self.x[r, cars] = self.tx[r, cars]
        white = ~self.red[cars]
        gas_u = uniforms[sub[white], first[sub[white], cars[white]] + 1]
        self.a[r[white], cars[white]] = 1 + 0.7 * (0.5 * gas_u)
        y[ahead], y[behind] = SPAWN_BOTTOM, SPAWN_TOP
        # (A re-spawned car is entirely off the map, so its stamp this frame writes nothing.)
        self.v[roads] = rng.advance(self.v[roads], n_draws.sum(axis=1))

    def _random_lane_changes(self) -> None:
        """Each white car draws U from ``v``; if U > 0.99 + 0.004*c it draws U' and tries to
        change lanes, left (-1) if U' > 0.5 else right (+1).

        The draws are sequential in car order and a triggered car draws twice, so car j's draw
        is at position j + (number of triggered cars before j). Usually nobody triggers and the
        draws are one block; otherwise the positions are found by iterating "positions from
        triggers, triggers from positions", which reaches the sequential answer (each round
        fixes at least one more car, from the front) in a round or two.
        """
        nw = len(self.white_cars)
        if nw == 0:
            return
        states = self.v[:, None] * self._powers_white % rng.MODULUS
        v_next = states[:, -1]
        # Shortcut: a white car's threshold 0.99 + 0.004*c is at least 0.99 (its gas is
        # positive, so c >= 0 up to a rounding error), so no car triggers while every draw is
        # at most LANE_CHANGE_STATE (U about 0.985). That is most frames of a road, and then
        # the thresholds need not be computed at all.
        if states.max() <= _LANE_CHANGE_STATE:
            self.v = v_next
            return
        threshold = 0.99 + 0.004 * self.c[:, self.n_red:]
        trig = (states - 1) / (rng.MODULUS - 1) > threshold
        if not np.count_nonzero(trig):
            self.v = v_next
            return
        roads = np.nonzero(trig.any(axis=1))[0]  # only these roads draw more
        trig, threshold = trig[roads], threshold[roads]
        states = rng.next_states(self.v[roads], 2 * nw)  # room for a second draw per car
        uniforms = rng.to_uniform(states)
        row = np.arange(len(roads))[:, None] * (2 * nw)
        first = np.arange(nw) + row
        for _ in range(nw + 1):
            pos = first + np.cumsum(trig, axis=1) - trig
            new = uniforms.ravel()[pos] > threshold
            if not np.count_nonzero(new != trig):
                break
            trig = new
        else:  # pragma: no cover - the iteration provably ends within nw + 1 rounds
            raise RuntimeError("lane-change draws did not settle")
        v_next[roads] = states.ravel()[row[:, 0] + nw + trig.sum(axis=1) - 1]
        self.v = v_next
        sub, j = np.nonzero(trig)
        left = uniforms.ravel()[pos[sub, j] + 1] > 0.5
        self.try_lane_change(roads[sub], self.white_cars[j], np.where(left, -1, 1))

    def try_lane_change(self, roads, cars, direction) -> None:
        """Try to start lane changes (direction -1 left, +1 right) of the given cars.

        Allowed only when the car is not between lanes (|x - (20*lane + 4)| < 0.5) and every
        cell of the column ``(x + 7.5)/20 + s`` at rows ``y/10 + f``, for f = -3a, -3a + 1, ...
        while f < 4, is free (>= 100; off the road counts as blocked). Quirk: f is fractional
        when a is, so which rows are checked depends on the gas. A blocked request is dropped.
        """
        roads, cars = np.asarray(roads), np.asarray(cars)
        s = np.asarray(direction, dtype=np.float64)
        if s.shape != roads.shape:  # (broadcast_to costs more than the rest of a small call)
            s = np.broadcast_to(s, roads.shape)
        x, y, a = self.x[roads, cars], self.y[roads, cars], self.a[roads, cars]
        lane = self.lane[roads, cars]
        ok = np.abs(x - (20 * lane + 4)) < 0.5
        col = np.floor((x + 7.5) / 20 + s) + self._base[roads]
        # f = -3a, then +1 at a time: cumsum adds one at a time, exactly like the original's
        # loop (a <= 2.02, so 12 values cover every f < 4).
        f = np.ones((len(roads), 12))
        f[:, 0] = -3 * a
        np.cumsum(f, axis=1, out=f)
        rows = np.floor(y[:, None] / 10 + f)
        # Rows past f >= 4 are unused: keep them inside the map (two ufuncs cost less than clip).
        np.maximum(rows, -self._pr, out=rows)
        np.minimum(rows, PATCHES + self._pr - 1, out=rows)
        free = self._read_cells(roads[:, None], col[:, None] + rows * self._W) >= 100
        ok &= np.all(free | (f >= 4), axis=1)
        roads, cars = roads[ok], cars[ok]
        self.lane[roads, cars] += s[ok].astype(np.int64)
        self.tx[roads, cars] = 20.0 * self.lane[roads, cars] + 4
        if ok.any():
            self._changing = True

    def _read_cells(self, roads, flat) -> np.ndarray:
        codes = self._occ_flat[flat.astype(np.intp)]
        return self._table_flat[codes + self._table_base[roads]]

    # ------------------------------------------------------------------------------------------
    # Inputs and actions
    # ------------------------------------------------------------------------------------------
    def learning_inputs(self, car: int) -> np.ndarray:
        """Car ``car``'s learning input on every road, shape (n_roads, n_inputs).

        The cut-out of the map around the car: lane offsets g = -L..L around its *target* lane,
        rows ``floor(y)/10 + h`` for h = -A..B-1; flattened as index (2L+1)*(h+A) + (g+L) and
        divided by 100: empty 1.0, a car's speed/100 (0 to about 0.04), off the road 0.
        """
        y = self.y[:, car]
        rows = np.floor(np.floor(y)[:, None] / 10 + self._in_rows)  # (R, A+B)
        cols = self.lane[:, car, None] + self._in_cols + self._base[:, None]  # (R, 2L+1)
        flat = (rows[:, :, None] * self._W + cols[:, None, :]).astype(np.intp)
        values = self._read(flat) / 100
        values[np.isnan(values)] = 0.0
        return values.reshape(self.n_roads, -1)

    def apply_actions(self, car: int, actions: np.ndarray) -> None:
        """Apply one action per road to car ``car`` (validated ints 0..4).

        1 accelerate: ``a += 0.02`` if a < 2; 2 decelerate: ``a -= 0.02`` if a > 0;
        3 / 4 try a lane change left / right. One decision changes a by only 0.02.
        """
        a = self.a[:, car]
        up = (actions == 1) & (a < 2)
        down = (actions == 2) & (a > 0)
        self.a[:, car] = np.where(up, a + 0.02, np.where(down, a - 0.02, a))
        self.speed[:, car] = self.c[:, car] * self.a[:, car]
        turn = (actions == 3) | (actions == 4)
        if turn.any():
            roads = np.nonzero(turn)[0]
            self.try_lane_change(roads, np.full(len(roads), car),
                                 np.where(actions[roads] == 3, -1, 1))

    # ------------------------------------------------------------------------------------------
    # Scores
    # ------------------------------------------------------------------------------------------
    def run_scores(self) -> np.ndarray:
        """Each road's run score so far: ``floor(O / F * 2000) / 100`` (average mph, truncated
        to two decimals; O sums ``max(0, c*a)`` over frames, averaged over the red cars)."""
        if self.frames_done == 0:
            raise RuntimeError("no frame has been run yet")
        return np.floor(self.score_sum / self.frames_done * 2000) / 100

    def speeds_mph(self) -> np.ndarray:
        """Every car's current speed in mph, ``20*c*a``, shape (n_roads, 20)."""
        return 20 * self.c * self.a
