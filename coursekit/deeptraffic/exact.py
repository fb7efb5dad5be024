"""The game on one road in plain Python: the rules of DeepTraffic, and exact mode's engine.

This module is the specification of the game: ``ExactRoad.frame`` runs the original's frame
(MIT 6.S094 DeepTraffic, 2018 site code; the reference ``deeptraffic.md``, "One frame") step by
step, car by car, in Python floats. ``sim.Simulation`` runs the same rules on many roads at once
(with numpy, its speed layer ``kernels.py``, or compiled by numba, ``compiled.py``); the
constants all of them use are in ``config.py``. Exact mode runs on this module when numba is
not installed (``evaluate.py``).

Why two implementations
-----------------------
The exact evaluation is a chain of 500 runs on a single road (see ``evaluate.py``), 20 cars a
frame. On 20 numbers a numpy call costs about a microsecond of overhead whatever it computes,
and a frame of ``Simulation`` makes about a hundred of them; the same frame written as loops
over Python floats does the arithmetic directly and is several times faster. Python floats are
IEEE double precision like numpy's float64 (and the original's JavaScript numbers), and every
formula here is written as in ``sim.py``, operation for operation, so both give the same
numbers bit for bit. ``tests/test_deeptraffic_exact.py`` runs this module and ``Simulation``
(each of its engines) side by side and compares every car's position, gas, safety factor and
lane after every frame.

What differs from ``Simulation`` is only representation:

* The map is a flat list of the *values* the original stores (100 empty, a car's speed, NaN
  off the road), column by column: cell (col, row) is ``_map[(col + pc) * H + row + pr]``, so
  a car's cells in one column are consecutive and one slice assignment stamps them.
* It keeps only what the evaluation needs: no reward sums ``N`` (the evaluation's policy gets
  no reward) and no count of passed cars.

Shortcuts (for speed; each one gives the same numbers as the plain rule, for the reason given)
--------------------------------------------------------------------------------------------
* Stamps: a car on its lane whose y/10 is not within ``config.ROW_MARGIN`` of a whole number
  covers exactly the 4 rows from floor(y/10) in its lane's column (4 stores, no formulas).
* Clearing the map restores only the span of road cells: nothing else is ever written.
* Safety system: with 4 stamped rows (3 or more at the road's ends) a car in the 4 cells ahead
  covers the nearest or the farthest, so when both are empty road all four are (c = 2).
* Random lane changes: all white cars' draws after all safety factors (a lane change reads the
  map, never a safety factor), drawn from a ``rng.DrawTable`` computed ahead; only a state
  above ``config.LANE_CHANGE_STATE`` can pass, so the draws below it are skipped at once.
* Placement: the free-cell list stays sorted, so a binary search finds an entry (the original
  scans for it).
"""

from __future__ import annotations

import math
from bisect import bisect_left

import numpy as np

from coursekit.deeptraffic import rng
from coursekit.deeptraffic.config import (
    EGO_BLOCK_PATCH,
    EGO_GAS,
    EGO_Y,
    FRAMES_PER_DECISION,
    INITIAL_SAFETY,
    LANE_CHANGE_STATE,
    LANES,
    LATERAL_STEP,
    N_ACTIONS,
    N_CARS,
    NAN_POSITION_ERROR,
    PATCHES,
    RED_GAS,
    ROW_MARGIN,
    SPAWN_BLOCK,
    SPAWN_BOTTOM,
    SPAWN_TOP,
    DeepTrafficConfig,
    check_actions,
)

__all__ = ["ExactRoad"]

_NAN = float("nan")


def _divide(v: float, a: float) -> float:
    """``v / a`` as IEEE arithmetic does it, also for a = 0 (inf with v's sign, NaN for 0/0),
    where Python would raise ZeroDivisionError."""
    if a != 0.0:
        return v / a
    if math.isnan(v) or v == 0.0:
        return _NAN
    return math.copysign(math.inf, v) * math.copysign(1.0, a)


def _safety(v1: float, v2: float, v3: float, v4: float, a: float) -> float:
    """The safety system for one car: ``c = min(2, 0.5*(d-1), v_d/a)`` over the cells
    d = 1..4 ahead that hold a car (v_d < 100)."""
    c = 2.0
    if v1 < 100.0 or v2 < 100.0 or v3 < 100.0 or v4 < 100.0:
        if a > 0.0:  # v/a is finite: the plain minimum is the original's
            if v1 < 100.0:
                c = min(c, 0.0, v1 / a)
            if v2 < 100.0:
                c = min(c, 0.5, v2 / a)
            if v3 < 100.0:
                c = min(c, 1.0, v3 / a)
            if v4 < 100.0:
                c = min(c, 1.5, v4 / a)
        else:
            c = _safety_factor((v1, v2, v3, v4), a)
    return c


def _safety_factor(values, a: float) -> float:
    """The safety system for one car, the general case: ``c = min(c, 0.5*(d-1), v/a)`` for
    each occupied cell d = 1..4 ahead (v < 100), starting from c = 2.

    Used when a <= 0 (a red car that braked to, or a hair below, zero): then v/a can be
    infinite or NaN, and a NaN must spread as it does in the original's ``Math.min`` and in
    numpy's ``minimum`` (Python's ``min`` would drop it)."""
    c = 2.0
    for d, v in enumerate(values):
        if v < 100.0:
            bound = _divide(v, a)
            if math.isnan(bound) or math.isnan(c):
                c = _NAN
            else:
                c = min(c, 0.5 * d, bound)
    return c


class ExactRoad:
    """One DeepTraffic road, frame by frame, in Python floats (exactly ``Simulation``'s game).

    ``reset(seed, constructor_draws)`` starts a run (as ``Simulation.reset`` for one road),
    ``frame(policy)`` advances it one frame (``policy`` gets one car's learning input, shape
    (1, n_inputs), and returns one action), ``run_score()`` is the run's score so far and
    ``v`` the state of the ``v`` stream (the next run's constructor draws continue it).

    The ``v`` stream is drawn from a ``rng.DrawTable``: draw n of the run is
    ``_v_draws.state(n)``, and ``_v_taken`` counts the draws taken so far.
    """

    def __init__(self, config: DeepTrafficConfig | None = None):
        self.config = config = config if config is not None else DeepTrafficConfig()
        self.n_red = config.n_agents
        L, A, B = config.lanes_side, config.patches_ahead, config.patches_behind
        # Padding as in Simulation: every read and stamp lands inside the list.
        self._pc = pc = max(1, L)
        self._pr = pr = max(20, A + 10, B + 12)
        self._H = H = PATCHES + 2 * pr
        self._template = [_NAN] * ((LANES + 2 * pc) * H)
        for col in range(LANES):
            start = (col + pc) * H + pr
            self._template[start:start + PATCHES] = [100.0] * PATCHES
        self._map = list(self._template)
        # Flat index of the cell (lane, row 0) of each lane: a car on its lane (x = 20*lane + 4)
        # has all its columns there.
        self._lane_top = [(lane + pc) * H + pr for lane in range(LANES)]
        # Only road cells are ever written (cars stay on lanes 0..6, stamps are cut to rows
        # 0..69), so clearing the map restores the span from lane 0's row 0 to lane 6's row 69.
        self._road_span = slice(self._lane_top[0], self._lane_top[-1] + PATCHES)
        self._road_template = self._template[self._road_span]
        self._safety_top = [-1] * N_CARS
        self._in_rows = [float(h) for h in range(-A, B)]
        self._in_col_offsets = [g * H for g in range(-L, L + 1)]
        self._ready = False

    # ------------------------------------------------------------------------------------------
    def reset(self, seed: int, constructor_draws) -> None:
        """Start a run: both streams seeded with ``seed``; ``constructor_draws`` are the 40
        uniforms the car constructors draw (the white cars keep ``1 + 0.7*(0.5*U)`` of their
        second draw as gas)."""
        draws = [float(d) for d in constructor_draws]
        self.u = rng.seed_state(seed)
        self._v_draws = rng.DrawTable(rng.seed_state(seed), LANE_CHANGE_STATE)
        self._v_taken = 0
        self.a = [1 + 0.7 * (0.5 * draws[2 * i + 1]) for i in range(N_CARS)]
        self.c = [INITIAL_SAFETY] * N_CARS
        self.lane = [0] * N_CARS
        self.y = [0.0] * N_CARS
        self._place()
        self.tx = [20.0 * lane + 4 for lane in self.lane]
        self.x = list(self.tx)
        for i in range(1, self.n_red):
            self.a[i] = RED_GAS
        self.a[0] = EGO_GAS
        self.speed = [c * a for c, a in zip(self.c, self.a)]
        self.scroll = 1.5  # the original's E: added to every y, it keeps the ego near y = 525
        self.score_sum = 0.0
        self.frames_done = 0
        self._changing = False
        self._ready = True

    def _place(self) -> None:
        """The original's placement, literally: a list of the free cells k = 7*patch + lane;
        placing a car deletes its block of 16 patches from -4 to +11, and an entry that is not
        in the list deletes the last element instead (quirk). (Deleting keeps the list sorted,
        so a binary search finds an entry where the original scans for it.)"""
        free = list(range(7 * PATCHES))

        def remove_block(patch, lane):
            for g in SPAWN_BLOCK:
                p = patch + g
                k = 7 * p + lane
                at = bisect_left(free, k)
                if 0 <= p < PATCHES and at < len(free) and free[at] == k:
                    del free[at]
                else:
                    free.pop()

        self.y[0], self.lane[0] = EGO_Y, 3
        remove_block(EGO_BLOCK_PATCH, 3)
        u = self.u
        for car in range(1, N_CARS):
            u = rng.step(u)
            k = free[math.floor(len(free) * rng.uniform(u))]
            patch, lane = k // 7, k % 7
            remove_block(patch, lane)
            self.lane[car] = lane
            self.y[car] = float(math.floor(patch / 70 * 700))  # quirk: 10*patch - 1 for 7
        self.u = u

    # ------------------------------------------------------------------------------------------
    def frame(self, policy) -> None:
        """One frame: steps 1-10 of the original's frame (see ``sim.py``)."""
        if not self._ready:
            raise RuntimeError("call reset() before the first frame")
        X, Y, A, C, LANE, SP = self.x, self.y, self.a, self.c, self.lane, self.speed
        n_red, lane_top, floor = self.n_red, self._lane_top, math.floor
        grid = self._map
        grid[self._road_span] = self._road_template  # 1. clear the map
        scroll, n, sliding = self.scroll, self._v_taken, self._changing  # n: v's draws so far
        # 2. Move and stamp each car in order. ``safety_top[i]``: the flat index of the cell
        # in car i's safety column at its top row, or -1 when its rows must be computed by
        # the original's formulas (y/10 within rounding error of a whole number, or re-spawned).
        safety_top = self._safety_top
        changing = False
        low, high, last_top = ROW_MARGIN, 1 - ROW_MARGIN, PATCHES - 4
        for i, sp in enumerate(SP):
            y = Y[i] - (sp - scroll)
            if not -68.0 <= y <= 768.0:  # y + 68 < 0 or y - 68 > 700 (or NaN)
                n = self._respawn(i, y, n)
                safety_top[i] = -1  # entirely off the map: its stamp writes nothing
                continue
            Y[i] = y
            if sliding:  # (x == tx: the original's snap changes nothing)
                x, tx = X[i], self.tx[i]
                if x != tx:
                    d = tx - x
                    if abs(d) < LATERAL_STEP:
                        x = tx
                    else:
                        x += math.copysign(LATERAL_STEP, d)
                        changing = True
                    X[i] = x
                    if x != tx:  # between two lanes: the columns by the original's formulas
                        safety_top[i] = self._stamp(x, y, sp)
                        continue
            # On its lane (x = 20*lane + 4), so every column of the car is its lane's.
            q = y / 10
            row0 = floor(q)
            if not low <= q - row0 <= high:  # see config.ROW_MARGIN
                safety_top[i] = self._stamp(X[i], y, sp)
                continue
            # The car covers rows row0 .. row0 + 3; only cells on the road are written.
            safety_top[i] = k = lane_top[LANE[i]] + row0
            if 0 <= row0 <= last_top:  # (four stores cost less than a slice assignment)
                grid[k] = grid[k + 1] = grid[k + 2] = grid[k + 3] = sp
            elif -4 < row0 < PATCHES:
                lo, hi = max(row0, 0), min(row0 + 3, PATCHES - 1)
                grid[k - row0 + lo:k - row0 + hi + 1] = [sp] * (hi - lo + 1)
        self._changing = changing
        # 3. Scroll.
        self.scroll = 1.5 - (Y[0] - EGO_Y)
        # 4. Safety system, car by car. Every stamp covers 3 or more consecutive rows of a
        # column, so a car in the 4 cells ahead covers the first or the last of them: when
        # both are empty road (100), all four are.
        for i, k, ai in zip(range(N_CARS), safety_top, A):
            if k < 0:
                c = _safety(*self._safety_values(i), ai)
            elif grid[k - 1] != 100.0 or grid[k - 4] != 100.0:  # a car ahead, or off the road
                c = _safety(grid[k - 1], grid[k - 2], grid[k - 3], grid[k - 4], ai)
            else:
                c = 2.0
            C[i] = c
            SP[i] = c * ai
        # Then each white car in order draws U from v; if U > 0.99 + 0.004*c, it draws U' and
        # tries a lane change, left if U' > 0.5. (In the original each car does this right
        # after its safety system; a lane change reads only the map, never a safety factor,
        # so doing them after all of them is the same.) Only a state above LANE_CHANGE_STATE
        # can pass: the cars whose draws are below it are skipped, a run of them at once.
        draws, i = self._v_draws, n_red
        while i < N_CARS:
            candidate = draws.first_above(n)  # the next draw that can pass
            if candidate >= n + N_CARS - i:  # after the last car's draw: nobody else passes
                n += N_CARS - i
                break
            i += candidate - n  # car i draws it
            n = candidate + 1
            if rng.uniform(draws.state(candidate)) > 0.99 + 0.004 * C[i]:
                self.try_lane_change(i, -1 if rng.uniform(draws.state(n)) > 0.5 else 1)
                n += 1
            i += 1
        self._v_taken = n
        # 5. Extra red car i decides on frames with G mod 30 == 3*i.
        phase = self.frames_done % FRAMES_PER_DECISION  # the original's G mod 30
        if phase and phase % 3 == 0 and phase // 3 < n_red:
            self._decide(phase // 3, policy)
        # 6., 8., 9. The ego's second stamp, its decision and action.
        if phase == 0:
            self._stamp_ego()
            self._decide(0, policy)
        # 10. The score: O += max(0, c_i*a_i) / n_red, red car by red car.
        self.frames_done += 1  # the original's G
        if n_red == 1:
            sp = SP[0]
            self.score_sum += sp if not sp <= 0.0 else 0.0  # (numpy's maximum keeps a NaN)
        else:
            for i in range(n_red):
                sp = SP[i]
                self.score_sum += (sp if not sp <= 0.0 else 0.0) / n_red

    def _respawn(self, i: int, y: float, n: int) -> int:
        """Car i left the map: it comes back at the other end in a new lane ``floor(7*U)``
        and, if white, with a new gas ``1 + 0.7*(0.5*U)``, both drawn from ``v`` (draws n,
        n + 1); returns the number of v's draws taken after them."""
        if math.isnan(y):
            raise FloatingPointError(NAN_POSITION_ERROR)
        lane = math.floor(7 * rng.uniform(self._v_draws.state(n)))
        n += 1
        self.lane[i] = lane
        self.x[i] = self.tx[i] = 20.0 * lane + 4
        if i >= self.n_red:
            self.a[i] = 1 + 0.7 * (0.5 * rng.uniform(self._v_draws.state(n)))
            n += 1
        self.y[i] = SPAWN_BOTTOM if y < -68.0 else SPAWN_TOP
        return n

    @property
    def v(self) -> int:
        """The state of the ``v`` stream (after the draws taken so far)."""
        return self._v_draws.after(self._v_taken)

    def _stamp(self, x: float, y: float, value: float) -> int:
        """A car's stamp by the original's formulas: rows floor(y/10) .. floor((y + 30)/10)
        (on the road) in columns x/20 and (x + 10)/20. Returns the flat index of the cell of
        its safety column (x + 7.5)/20 at its top row, or -1 when y/10 is within rounding error
        of a whole number (then ``_safety_values`` reads the safety cells by the formulas)."""
        floor, H = math.floor, self._H
        col0, col1, col_s = floor(x / 20), floor((x + 10) / 20), floor((x + 7.5) / 20)
        q = y / 10
        row0 = floor(q)
        if ROW_MARGIN <= q - row0 <= 1 - ROW_MARGIN:
            row6, top = row0 + 3, self._lane_top[0] + col_s * H + row0
        else:
            row6, top = floor((y + 30) / 10), -1
        lo, hi = max(row0, 0), min(row6, PATCHES - 1)
        if lo <= hi:
            n = hi - lo + 1
            start = self._lane_top[0] + col0 * H + lo
            self._map[start:start + n] = [value] * n
            if col1 != col0:
                start += H
                self._map[start:start + n] = [value] * n
        return top

    def _safety_values(self, i: int):
        """The 4 cells ahead of car i by the original's formulas: column (x + 7.5)/20, rows
        (y - 10*d)/10, floored (reads off the map give NaN: no braking)."""
        col = math.floor((self.x[i] + 7.5) / 20)
        y, base = self.y[i], (col + self._pc) * self._H + self._pr
        return tuple(self._map[base + math.floor((y - 10.0 * d) / 10)] for d in (1, 2, 3, 4))

    def _stamp_ego(self) -> None:
        """Step 6: the ego's cells get its speed after the safety system."""
        x, y, value = self.x[0], self.y[0], self.speed[0]
        rows = [math.floor((y + dy) / 10) for dy in (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)]
        for col in {math.floor(x / 20), math.floor((x + 10) / 20)}:
            base = (col + self._pc) * self._H + self._pr
            for row in rows:
                if 0 <= row < PATCHES:
                    self._map[base + row] = value

    def learning_inputs(self, car: int) -> np.ndarray:
        """Car ``car``'s learning input, shape (1, n_inputs), as ``Simulation.learning_inputs``:
        rows floor(floor(y)/10 + h), lanes lane + g, value/100, off the road 0."""
        floor, grid = math.floor, self._map
        top = floor(self.y[car]) / 10
        lane_start = self._lane_top[0] + self.lane[car] * self._H
        cols = [lane_start + offset for offset in self._in_col_offsets]
        cells = [grid[col + floor(top + h)] for h in self._in_rows for col in cols]
        # (v != v: NaN, off the road, reads as 0; v / 100 is the same division as numpy's)
        return np.array([[0.0 if v != v else v / 100 for v in cells]])  # noqa: PLR0124

    def _decide(self, car: int, policy) -> None:
        actions = policy(self.learning_inputs(car))
        # The common answer, one valid integer action in an array, is accepted as it is;
        # anything else goes through check_actions (which explains what is wrong).
        if type(actions) is np.ndarray and actions.shape == (1,) and actions.dtype.kind in "iu" \
                and 0 <= actions[0] < N_ACTIONS:
            action = int(actions[0])
        else:
            action = int(check_actions(actions, 1)[0])
        self.apply_action(car, action)

    def apply_action(self, car: int, action: int) -> None:
        """1 accelerate (a += 0.02 if a < 2), 2 decelerate (a -= 0.02 if a > 0), 3 / 4 try a
        lane change left / right."""
        a = self.a[car]
        if action == 1 and a < 2:
            self.a[car] = a + 0.02
        elif action == 2 and a > 0:
            self.a[car] = a - 0.02
        self.speed[car] = self.c[car] * self.a[car]
        if action == 3 or action == 4:
            self.try_lane_change(car, -1 if action == 3 else 1)

    def try_lane_change(self, car: int, s: int) -> None:
        """Start a lane change in direction s if the car is on its lane (|x - (20*lane + 4)|
        < 0.5) and the cells of column (x + 7.5)/20 + s at rows y/10 + f, f = -3a, -3a + 1, ...
        while f < 4, are all free (>= 100; off the road, NaN, is not)."""
        x, lane = self.x[car], self.lane[car]
        if not abs(x - (20 * lane + 4)) < 0.5:
            return
        col = math.floor((x + 7.5) / 20 + s)
        base = (col + self._pc) * self._H + self._pr
        y10 = self.y[car] / 10
        f = -3 * self.a[car]
        while f < 4:
            if not self._map[base + math.floor(y10 + f)] >= 100:
                return
            f += 1
        self.lane[car] = lane = lane + s
        self.tx[car] = 20.0 * lane + 4
        self._changing = True

    def run_score(self) -> float:
        """The run's score so far: ``floor(O / F * 2000) / 100``."""
        if self.frames_done == 0:
            raise RuntimeError("no frame has been run yet")
        return math.floor(self.score_sum / self.frames_done * 2000) / 100
