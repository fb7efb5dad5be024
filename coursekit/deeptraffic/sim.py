"""The DeepTraffic game, frame by frame, on many roads at once (numpy, float64).

This is a port of the MIT 6.S094 DeepTraffic game (2018 "v2.0" site code). It follows the
original's order of operations exactly, so that with the same random streams it produces the
same positions, bit for bit, and the same per-run scores. ``Simulation`` advances ``n_roads``
independent roads together: every array has a leading road axis, and one call of ``frame``
advances all of them (the only Python loops are over the at most 20 cars, a handful of map
rows, or the few cars that re-spawn in a frame, never over all roads).

(``evaluate``'s exact mode, one road at a time, uses the plain-Python twin of this class in
``exact.py``: on a single road numpy's per-call overhead costs more than the arithmetic.)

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

Where cars overlap, the later car's stamp wins (the original stamps in car order), so a cell
holds the *largest* index of the cars covering it. The codes are ordered for that:
``EMPTY`` (-1) < cars 0..19 < ``EGO_AGAIN`` < ``OFF_MAP``.

Stamping fast (``_stamp_fast``)
-------------------------------
A car's 7 stamp samples ``y + 0, 5, ..., 30`` are half a row apart, so the car covers the rows
``floor(y/10)`` to ``floor((y + 30)/10)``: 4 rows, unless y/10 is within rounding error of a
whole number (then the floors of the shifted samples may round either way, and the car may
cover 3 or 5). When no car on any road is that close (``_ROW_MARGIN``), every car covers
exactly the 4 rows from its top row r0, and the 4 safety rows are exactly r0 - 1, ..., r0 - 4:
one division gives all of a car's rows. Then each car writes its code only into its top cell
(in one or, while changing lanes, two columns), and the map is the maximum of that "top cells"
map over each cell and the 3 cells above it: two whole-array ``maximum`` calls instead of
writing 8-10 cells per car. Otherwise (almost never: the first frame of a hand-made road at
whole-patch positions, say) ``_stamp_general`` does every sample by the original's formulas.
``tests/test_deeptraffic_sim.py`` checks that both give the same maps and trajectories.

Quirks of the original kept here because they change scores (see ``reset`` and ``frame``):
the spawn-list removal that deletes the last entry when an entry is missing, spawn rows
``floor(patch/70*700)`` (one pixel high for 7 patches), ``v`` seeded with the run counter, the
constructor's draws from the previous run's ``v`` stream (done by the caller, see
``evaluate.py``), fractional rows in lane-change checks, the ego's action applied only on its
decision frames, and repeated ``a += 0.02`` in float64 (which can end slightly above 2 or below 0).
"""

from __future__ import annotations

import math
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

# Codes stored in the occupancy map (0..19 are car indices), ordered so that a later car's
# stamp is the larger code (see "The map" above). ``_table`` keeps code k's value in slot k + 1.
EMPTY, EGO_AGAIN, OFF_MAP = -1, 20, 21
_SLOTS = OFF_MAP + 2  # table slots per road: EMPTY, the 20 cars, EGO_AGAIN, OFF_MAP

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
_SAFETY_CAP_T = SAFETY_CAP[:, None]  # for arrays laid out (d, car)
# _stamp's samples, laid out (sample, road, car): y/10, then (x + 0, 10, 7.5)/20.
_COL_DX_T = np.array([*SAMPLE_DX, 7.5])[:, None, None]
_DIVISOR_T = np.array([10.0, 20.0, 20.0, 20.0])[:, None, None]
# The fast stamping needs every car's y/10 at least this far from a whole number. Rounding
# moves y + dy (|y + dy| < 810) by at most 1e-13 and the division by 10 adds 1e-14, so a
# margin of 1e-9 leaves every shifted sample's floor equal to floor(y/10) + dy/10.
_ROW_MARGIN = 1e-9
# Below this many roads each numpy call costs more than its arithmetic, so some steps take
# the way with fewer calls: _stamp_fast writes all 8 cells of each car, and the safety system
# evaluates its formula for every car. From it on they take the way with less arithmetic.
_FEW_ROADS = 16
# Below this Park-Miller state a draw U = (state - 1)/(2**31 - 2) is < 0.985 < 0.99, so it
# cannot trigger a random lane change (see _random_lane_changes).
_LANE_CHANGE_STATE = int(0.985 * (rng.MODULUS - 1))
SPAWN_BLOCK = np.arange(-4, 12)  # patches around a placed car where no other car may start
EGO_BLOCK_PATCH = int(np.floor(EGO_Y / 10 + 4))  # 56
_NAN_POSITION = ("a car's position became NaN: its gas reached exactly 0 behind a stopped car, "
                 "and the safety factor 0/0 is NaN (the original game breaks down there too)")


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
        self._roads = np.arange(R)
        self._general_stamps = False  # True: always stamp by the original's formulas (tests)

        # Map with padding: PC columns and PR rows of OFF_MAP on each side, so that every read
        # and stamp lands inside the array (cars live in y in [-68, 768]: rows -7..79; the
        # lane-change checks read rows -13..88, the learning input patches_ahead/behind).
        L, A, B = config.lanes_side, config.patches_ahead, config.patches_behind
        self._pc = max(1, L)
        self._pr = pr = max(20, A + 10, B + 12)
        H, W = PATCHES + 2 * pr, LANES + 2 * self._pc
        self._W = W
        road_cols = slice(self._pc, self._pc + LANES)
        self._template = np.full((H, W), OFF_MAP, dtype=np.int8)
        self._template[pr:pr + PATCHES, road_cols] = EMPTY
        # The top-cells map of _stamp_fast starts EMPTY also in the 3 rows above the road: a car
        # whose top is there still covers the road's first rows.
        self._top_template = np.full((H, W), OFF_MAP, dtype=np.int8)
        self._top_template[pr - 3:pr + PATCHES, road_cols] = EMPTY
        self._occ = np.full((R, H, W), OFF_MAP, dtype=np.int8)
        self._occ_flat = self._occ.reshape(-1)
        self._tops = np.full((R, H, W), OFF_MAP, dtype=np.int8)  # _stamp_fast's work map
        # Flat index of cell (col 0, row 0) of each road, as float64 so that index arithmetic
        # on floored float coordinates needs one conversion at the end.
        self._base = (self._roads * H * W + pr * W + self._pc).astype(np.float64)
        self._base_col = self._base[:, None]
        # Values of the map codes (slot = code + 1): EMPTY 100, the cars' speeds at stamp time,
        # EGO_AGAIN the ego's speed at its second stamp, OFF_MAP NaN.
        self._table = np.zeros((R, _SLOTS))
        self._table[:, EMPTY + 1] = 100.0
        self._table[:, OFF_MAP + 1] = np.nan
        self._table_flat = self._table.reshape(-1)
        self._table_base = self._roads * _SLOTS + 1
        self._car_table_base = np.repeat(self._table_base, N_CARS)  # per flat (road, car)
        # Scratch arrays, reused every frame (allocating them costs as much as filling them).
        self._scratch = [np.empty((R, N_CARS)) for _ in range(2)]
        self._snap = np.empty((R, N_CARS), dtype=bool)
        self._samples = np.empty((4, R, N_CARS))
        self._floors = np.empty((4, R, N_CARS))
        self._top_pairs = np.empty((R, N_CARS, 2), dtype=np.intp)  # (road, car, column)
        self._top_codes = np.broadcast_to(np.arange(N_CARS, dtype=np.int8)[None, :, None],
                                          (R, N_CARS, 2)).copy()
        self._stamp_rows_t = W * np.arange(4.0)  # the 4 rows from the top (few roads)
        self._stamp_codes = np.broadcast_to(np.arange(N_CARS, dtype=np.int8)[None, :, None, None],
                                            (R, N_CARS, 2, 4)).copy()
        self._safety_cell = np.empty((R, N_CARS), dtype=np.intp)
        self._safety_index = np.empty((4, R, N_CARS), dtype=np.intp)  # (d, road, car)
        self._safety_rows_t = SAFETY_DY[:, None, None]
        self._rows_below_t = (W * np.arange(3, -1, -1, dtype=np.intp))[:, None, None]
        nw = len(self.white_cars)
        self._powers_white = rng.POWERS[1:nw + 1]
        self._draws = np.empty((R, nw), dtype=np.int64)
        self._draws_tmp = np.empty((R, nw), dtype=np.int64)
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
        y = self.y
        # 2. Move: y -= c*a - E. ``speed`` is c*a as it stands (kept from the previous frame),
        # and it is also the value each car's stamp holds this frame.
        speed = self.speed
        self._table[:, 1:N_CARS + 1] = speed
        if self.track_passed:
            behind_before = y[:, 1:] >= EGO_Y
        step = self._scratch[0]
        np.subtract(speed, self.E, out=step)
        y -= step
        if self.track_passed:
            behind_now = y[:, 1:] >= EGO_Y
            self.passed += ((~behind_before & behind_now).sum(1)
                            - (behind_before & ~behind_now).sum(1))
        if self._changing:  # someone is between lanes: slide 20/30 px toward the target
            self._slide()
        # y + 68 < 0 or y - 68 > 700 (the same as these comparisons in float64); written so
        # that a NaN also lands in _respawn, which explains it.
        if not (y.min() >= -68.0 and y.max() <= 768.0):
            self._respawn()
        # 1.-2. Clear the map and stamp every car; keep where the safety system reads.
        safety_cells = self._stamp()
        # 3. Scroll.
        self.E = 1.5 - (y[:, :1] - EGO_Y)
        # 4. Safety system, then the white cars' random lane changes (in car order each).
        self._safety(safety_cells)
        self._random_lane_changes()
        # 5. Extra red car i decides on frames with G mod 30 == 3*i.
        np.multiply(self.c, self.a, out=self.speed)
        phase = self.G % FRAMES_PER_DECISION
        if policy is not None and phase and phase % 3 == 0 and phase // 3 < self.n_red:
            car = phase // 3
            inputs = self.learning_inputs(car)
            self.apply_actions(car, check_actions(policy(inputs), self.n_roads))
        # 7. The reward's speed sum (step 6, the ego's second stamp, is done where the map is
        # read afterwards: in ego_decision_inputs).
        self.N += self.speed[:, :self.n_red]

    def _slide(self) -> None:
        """Lateral move: x goes 20/30 px toward its target ``tx``, or snaps onto it when closer."""
        x = self.x
        d, dist = self._scratch[0], self._scratch[1]
        np.subtract(self.tx, x, out=d)
        np.less(np.abs(d, out=dist), LATERAL_STEP, out=self._snap)
        x += np.copysign(LATERAL_STEP, d, out=d)
        np.copyto(x, self.tx, where=self._snap)
        self._changing = not self._snap.all()

    def _stamp(self) -> np.ndarray:
        """Build this frame's map; returns where the safety system reads (see ``_safety``)."""
        # One array, one numpy call per step (on a few roads the number of calls is what a
        # frame costs): the top row y/10 and the columns, by the original's formulas, of the
        # stamps, (x + 0)/20 and (x + 10)/20, and of the safety system, (x + 7.5)/20.
        samples, floors = self._samples, self._floors
        np.copyto(samples[0], self.y)
        np.add(self.x, _COL_DX_T, out=samples[1:])
        samples /= _DIVISOR_T
        np.floor(samples, out=floors)
        frac = np.subtract(samples[0], floors[0], out=samples[0])  # see _ROW_MARGIN
        rows_exact = frac.min() >= _ROW_MARGIN and frac.max() <= 1 - _ROW_MARGIN
        if rows_exact and not self._general_stamps:
            cells = self._stamp_fast(floors)
        else:
            cells = self._stamp_general()
        pr = self._pr  # undo stamps of cars above or below the road (rows -7..-1, 70..79)
        self._occ[:, pr - 8:pr] = OFF_MAP
        self._occ[:, pr + PATCHES:pr + PATCHES + 11] = OFF_MAP
        return cells

    def _stamp_fast(self, floors) -> np.ndarray:
        """Stamps when every car covers exactly 4 rows from its top row (module docstring).

        ``floors`` holds, per car, the top row and the columns of the two stamps and of the
        safety system. Each car writes its code into its top cell in both stamp columns (the
        same cell twice when they are equal); a cell of the map then holds the largest code
        among the top cells at its own row and the 3 rows above, that is, the last car
        covering it. Returns, per car, the flat index of the cell in its safety column 4 rows
        above its top (the safety system reads that row and the 3 below it).
        """
        W = self._W
        row_start = np.multiply(floors[0], W, out=self._scratch[0])  # flat index of column 0
        row_start += self._base_col
        cells = floors[1:]  # becomes the flat indices of the top cells in the three columns
        cells += row_start
        if self.n_roads < _FEW_ROADS:  # few roads: fewer numpy calls to write all 8 cells
            stamps = np.add(cells[:2].transpose(1, 2, 0)[..., None], self._stamp_rows_t)
            np.copyto(self._occ, self._template)
            # (road, car, column, row): later cars overwrite earlier ones, as in the original.
            self._occ_flat[stamps.astype(np.intp)] = self._stamp_codes
            cells[2] -= 4 * W
            self._safety_cell[...] = cells[2]
            return self._safety_cell
        pairs = self._top_pairs  # laid out (road, car, column): car order within each road
        pairs[:, :, 0] = cells[0]  # (whole numbers: the float -> int conversion is exact)
        pairs[:, :, 1] = cells[1]
        tops, two = self._tops, self._occ
        np.copyto(tops, self._top_template)
        tops, two = tops.reshape(-1), two.reshape(-1)
        # When two cars have the same top cell, numpy assigns in index order: the later car's
        # code stays, as its stamp would in the original.
        tops[pairs] = self._top_codes
        # Maximum over each cell and the 3 above it (a row is W flat cells): first of pairs
        # of rows (into the old map's array), then of pairs of those (back into ``tops``, which
        # becomes the map). The first 3 rows of the array are padding and stay OFF_MAP.
        np.maximum(tops[W:], tops[:-W], out=two[W:])
        np.maximum(two[3 * W:], two[W:-2 * W], out=tops[3 * W:])
        self._occ, self._tops = self._tops, self._occ
        self._occ_flat = tops
        cells[2] -= 4 * W
        self._safety_cell[...] = cells[2]
        return self._safety_cell

    def _stamp_general(self) -> np.ndarray:
        """The stamps and the safety cells sample by sample, by the original's formulas.

        A car stamps the cells at x + (0, 10), y + (0, 5, ..., 30); the safety system reads
        column (x + 7.5)/20 at rows (y - 10*d)/10 for d = 1..4 (all floored).
        """
        x, y, W = self.x, self.y, self._W
        rows = np.floor((y[:, :, None] + SAMPLE_DY) / 10)  # (road, car, sample)
        cols = np.floor((x[:, :, None] + SAMPLE_DX) / 20)
        cells = (rows[:, :, :, None] * W + cols[:, :, None, :]
                 + self._base[:, None, None, None]).astype(np.intp)
        np.copyto(self._occ, self._template)
        codes = np.broadcast_to(np.arange(N_CARS, dtype=np.int8)[None, :, None, None],
                                cells.shape)
        # Later cars overwrite earlier ones, as in the original (numpy assigns in index order).
        self._occ_flat[cells] = codes
        safety_rows = np.floor((y[None] - self._safety_rows_t) / 10)  # (d, road, car)
        safety_col = np.floor((x + 7.5) / 20)
        self._safety_index[...] = safety_rows * W + safety_col + self._base_col
        return self._safety_index

    def _safety(self, cells) -> None:
        """c = min(2, 0.5*(d-1), v/a) over the occupied cells d = 1..4 ahead (v < 100).

        ``cells``: the flat indices of those cells, (d, road, car), or, when they are the 4
        consecutive rows above each car's top, the index of the farthest one, (road, car).

        The minimum over d spreads a NaN from 0/0 as the original's Math.min does. On many
        roads most cars see 4 empty cells (c = 2), so the formula is evaluated only for the
        cars with at least one car code among them; on a few roads, where each numpy call
        costs more than its arithmetic, for every car at once.
        """
        if cells.ndim == 2:  # the cells 4 rows above the tops: d = 1..4 are 4 - d rows below
            cells = np.add(cells, self._rows_below_t, out=self._safety_index)
        codes = self._occ_flat.take(cells)  # (d, road, car)
        if not self.c.flags.c_contiguous:  # (someone replaced it with a view)
            self.c = np.ascontiguousarray(self.c)
        if self.n_roads < _FEW_ROADS:
            v = self._table_flat.take(codes + self._car_table_base.reshape(self.c.shape))
            bound = v / self.a
            np.minimum(bound, _SAFETY_CAP_T[:, :, None], out=bound)
            bound[~(v < 100)] = 2.0  # empty (100) and off the road (NaN): no limit
            np.minimum.reduce(bound, axis=0, out=self.c)
            return
        # As unsigned bytes EMPTY (-1) is 255, so "a car is there" is "code < 20".
        nearest = np.minimum.reduce(codes.view(np.uint8), axis=0)
        busy = np.flatnonzero(nearest < N_CARS)
        c = self.c.reshape(-1)  # a view, in (road, car) order
        c.fill(2.0)
        if busy.size:
            # (take keeps the (d, car) layout C-ordered, so the minimum over d below is fast;
            # fancy indexing codes[:, busy] would return it transposed in memory.)
            codes = codes.reshape(4, -1).take(busy, axis=1)
            v = self._table_flat.take(codes + self._car_table_base[busy])
            bound = v / self.a.reshape(-1)[busy]
            np.minimum(bound, _SAFETY_CAP_T, out=bound)
            bound[~(v < 100)] = 2.0  # empty (100) and off the road (NaN): no limit
            c[busy] = bound.min(axis=0)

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
        self._table[:, EGO_AGAIN + 1] = self.c[:, 0] * self.a[:, 0]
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
        ``1 + 0.7*(0.5*U)`` from ``v``, as the constructor does. Only a few cars a frame leave
        the map, so the draws are a plain loop over them with Python integers (the same
        numbers as the int64 arithmetic: see ``rng``).
        """
        y = self.y
        if np.isnan(y).any():
            raise FloatingPointError(_NAN_POSITION)
        ahead, behind = y < -68.0, y > 768.0
        gone = np.flatnonzero(ahead | behind)  # road-major, so in car order on each road
        roads, cars = np.divmod(gone, N_CARS)
        states = {}  # road -> its v state, as the draws advance it
        lanes, white, gas = [], [], []
        for road, car in zip(roads.tolist(), cars.tolist()):
            state = rng.step(states.get(road) or int(self.v[road]))
            lanes.append(math.floor(7 * rng.uniform(state)))
            white.append(car >= self.n_red)
            if white[-1]:
                state = rng.step(state)
                gas.append(1 + 0.7 * (0.5 * rng.uniform(state)))
            states[road] = state
        self.lane[roads, cars] = lanes
        self.tx[roads, cars] = self.x[roads, cars] = 20.0 * np.array(lanes) + 4
        self.a[roads[white], cars[white]] = gas
        self.v[list(states)] = list(states.values())
        # (A re-spawned car is entirely off the map, so its stamp this frame writes nothing.)
        y[ahead], y[behind] = SPAWN_BOTTOM, SPAWN_TOP

    def _random_lane_changes(self) -> None:
        """Each white car draws U from ``v``; if U > 0.99 + 0.004*c it draws U' and tries to
        change lanes, left (-1) if U' > 0.5 else right (+1).

        The draws are sequential in car order and a triggered car draws twice, so car j's draw
        is at position j + (number of triggered cars before j). Most roads trigger nobody in a
        frame: their draws are one block of one per white car. The few roads where a car
        triggers are redone with the positions found by iterating "positions from triggers,
        triggers from positions", which reaches the sequential answer (each round fixes at
        least one more car, from the front) in a round or two.
        """
        nw = len(self.white_cars)
        if nw == 0:
            return
        states = rng.next_states(self.v, nw, out=self._draws, scratch=self._draws_tmp)
        v_next = states[:, -1].copy()
        # Only a draw above _LANE_CHANGE_STATE (U about 0.985) can pass a threshold
        # 0.99 + 0.004*c >= 0.99 (c >= 0 up to a rounding error: a white car's gas is positive).
        # On a few roads that is rare: then one maximum says there is nothing to do.
        if states.max() <= _LANE_CHANGE_STATE:
            self.v = v_next
            return
        maybe = np.flatnonzero(states > _LANE_CHANGE_STATE)
        if maybe.size:
            roads, j = np.divmod(maybe, nw)
            threshold = 0.99 + 0.004 * self.c[roads, self.n_red + j]
            maybe = maybe[rng.to_uniform(states.reshape(-1)[maybe]) > threshold]
        if not maybe.size:
            self.v = v_next
            return
        roads = np.unique(maybe // nw)  # only these roads draw more
        threshold = 0.99 + 0.004 * self.c[roads, self.n_red:]
        trig = rng.to_uniform(states[roads]) > threshold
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
        flat = roads * N_CARS + cars
        x, y, a, lane = self.x.take(flat), self.y.take(flat), self.a.take(flat), self.lane.take(flat)
        ok = np.abs(x - (20 * lane + 4)) < 0.5
        col = np.floor((x + 7.5) / 20 + s) + self._base[roads]
        # f = -3a, then +1 at a time: cumsum adds one at a time, exactly like the original's
        # loop (a <= 2.02, so 12 values cover every f < 4; the rows of all 12 are inside the
        # padded map, rows -13..88).
        f = np.ones((len(roads), 12))
        f[:, 0] = -3 * a
        np.cumsum(f, axis=1, out=f)
        cells = np.floor(y[:, None] / 10 + f)
        cells *= self._W
        cells += col[:, None]
        free = self._read_cells(roads[:, None], cells) >= 100
        ok &= np.all(free | (f >= 4), axis=1)
        roads, cars = roads[ok], cars[ok]
        self.lane[roads, cars] += s[ok].astype(np.int64)
        self.tx[roads, cars] = 20.0 * self.lane[roads, cars] + 4
        if ok.any():
            self._changing = True

    def _read_cells(self, roads, flat) -> np.ndarray:
        codes = self._occ_flat.take(flat.astype(np.intp))
        return self._table_flat.take(codes + self._table_base[roads])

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
