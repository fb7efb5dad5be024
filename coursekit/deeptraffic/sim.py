"""The DeepTraffic game, frame by frame, on many roads at once (float64).

This is a port of the MIT 6.S094 DeepTraffic game (2018 "v2.0" site code). The rules are those
of ``exact.py``, the game on one road in plain Python (the specification); ``Simulation`` runs
them on ``n_roads`` independent roads together: every array has a leading road axis, and one
call of ``frame`` advances all of them (in numpy's engine the only Python loops are over the
at most 20 cars, a handful of map rows, or the few cars that re-spawn in a frame, never over
all roads). With the
same random streams both give the same positions, bit for bit, and the same per-run scores.
The numpy kernels that make the map and the safety system cheap on many roads are in
``kernels.py``; this module keeps the frame in the order the original runs it.

Two engines compute steps 1-4 (``ENGINES``; ``Simulation(engine=...)``, by default
``default_engine()``): "numpy", the kernels' whole-array calls, and "compiled", the same rules
as one loop per road compiled by numba (``compiled.py``, ``pip install 'coursekit[fast]'``),
which also runs the frames nobody decides in (``run``) and the placement without Python in
between. Both give the same numbers bit for bit; the compiled one is the faster, several
times on a few roads, where numpy's cost per call dominates. (The same numbers, not the same
warnings: numpy's floating-point warnings and ``numpy.errstate`` concern numpy's engine only.
Give a simulation C-contiguous state arrays: the compiled engine replaces any other by a
contiguous copy, so a view assigned to ``sim.y`` stops following it.)

How one frame goes (the original's order)
-----------------------------------------
``drive`` does steps 1-7, ``ego_decision_inputs`` 6 and 8, ``apply_actions`` 9, ``end_frame``
10; ``frame`` calls them in that order, and ``decisions.DecisionSim`` does the same with one
action per red car.

1. Clear the occupancy map: every cell "empty" (the original stores 100).
2. Move every car: ``y -= c*a - scroll`` (the original's E; it keeps the ego near y = 525),
   slide 20/30 px toward the target lane, re-spawn cars that left the map (a new lane, and for
   white cars a new gas, drawn from the ``v`` stream), then stamp every car into the map.
3. ``scroll = 1.5 - (y_ego - 525)``.
4. Safety system for every car (``c`` from the 4 cells ahead), then, for white cars, a random
   lane change (a draw from ``v``; 1 % a frame when stopped, 0.2 % when free).
5. Extra red car i decides on frames with G mod 30 == 3*i (G, the original's frame counter,
   is ``frames_done``).
6. The ego is stamped again with its new speed. 7. ``speed_sums += c*a`` (the original's N).
8. On frames with G mod 30 == 0 the ego decides. 9. Its action is applied.
10. ``G += 1``; the run's score accumulates ``max(0, c*a)`` of the red cars.

Quirks of the original kept here because they change scores (see ``reset`` and ``frame``):
the spawn-list removal that deletes the last entry when an entry is missing, spawn rows
``floor(patch/70*700)`` (one pixel high for 7 patches), ``v`` seeded with the run counter, the
constructor's draws from the previous run's ``v`` stream (done by the caller, see
``evaluate.py``), fractional rows in lane-change checks, the ego's action applied only on its
decision frames, and repeated ``a += 0.02`` in float64 (which can end slightly above 2 or below 0).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np

from coursekit.deeptraffic import compiled, rng
from coursekit.deeptraffic.config import (
    EGO_BLOCK_PATCH,
    EGO_GAS,
    EGO_X,
    EGO_Y,
    FRAMES_PER_DECISION,
    INITIAL_SAFETY,
    LATERAL_STEP,
    N_CARS,
    NAN_POSITION_ERROR,
    PATCHES,
    RED_GAS,
    SPAWN_BLOCK,
    SPAWN_BOTTOM,
    SPAWN_TOP,
    DeepTrafficConfig,
    check_actions,
)
from coursekit.deeptraffic.kernels import (
    EGO_AGAIN,
    EMPTY,
    FEW_ROADS,
    OFF_MAP,
    LaneChangeDraws,
    RoadMaps,
)

__all__ = [
    "EGO_AGAIN",
    "EGO_X",
    "EGO_Y",
    "EMPTY",
    "ENGINES",
    "OFF_MAP",
    "Simulation",
    "check_actions",
    "default_engine",
]

# "numpy": steps 1-4 of a frame as whole-array numpy calls (kernels.py); "compiled": the same
# rules as one compiled loop per road (compiled.py, needs numba: coursekit[fast]).
ENGINES = ("numpy", "compiled")


# The state arrays the compiled engine reads and writes, and their dtypes (compiled._signatures):
# another dtype or layout is replaced by a C-contiguous copy of this dtype.
_COMPILED_STATE = tuple((name, np.int64 if name in ("lane", "v", "passed") else np.float64)
                        for name in ("x", "y", "lane", "tx", "a", "c", "speed", "v", "scroll",
                                     "passed"))

# Up to this many lane-change requests are checked car by car in Python, more in numpy.
FEW_REQUESTS = 48


def default_engine() -> str:
    """The engine a new ``Simulation`` uses: "compiled" when numba is installed and imports,
    else "numpy" (both give the same numbers bit for bit); the environment variable
    ``COURSEKIT_DEEPTRAFFIC_ENGINE`` (numpy or compiled) chooses one."""
    chosen = os.environ.get("COURSEKIT_DEEPTRAFFIC_ENGINE", "")
    if chosen:
        return _check_engine(chosen, "COURSEKIT_DEEPTRAFFIC_ENGINE")
    return "numpy" if compiled.unavailable() else "compiled"


def _check_engine(engine, what="engine") -> str:
    if engine not in ENGINES:
        raise ValueError(f"{what} must be one of {', '.join(ENGINES)}, got {engine!r}")
    if engine == "compiled" and compiled.unavailable():
        raise ValueError(f"{what} 'compiled' needs numba ({compiled.unavailable()}): "
                         "pip install 'coursekit[fast]'")
    return engine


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
    (target lane), ``tx`` (the x it steers to: always ``20*lane + 4``; the map's kernels rely
    on it, so set the two together), ``a`` (gas), ``c`` (safety factor), ``speed``
    (``c*a``). ``u`` and ``v`` are the roads' two Park-Miller streams (int64 states),
    ``scroll`` (n_roads, 1) the original's E, ``speed_sums`` (n_roads, n_red) its N (the
    reward's sum of speeds since the last decision), ``score_sum`` (n_roads,) its O,
    ``frames_done`` its G. ``map`` is the roads' occupancy map (``kernels.RoadMaps``);
    ``occupancy_map()`` its values. Call ``reset`` before the first frame.

    ``track_passed`` counts the cars the ego passed (display only, costs a little per frame).
    ``engine`` (one of ``ENGINES``; default ``default_engine()``) says how steps 1-4 of a frame
    are computed; every engine gives the same numbers.
    """

    def __init__(self, n_roads: int = 1, config: DeepTrafficConfig | None = None,
                 track_passed: bool = False, engine: str | None = None):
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
        self.engine = default_engine() if engine is None else engine
        self.map = RoadMaps(R, config)
        self._map_base = self.map.base.astype(np.int64)  # (for the compiled engine)
        self._lane_change_draws = LaneChangeDraws(R, len(self.white_cars))
        # Scratch arrays, reused every frame (allocating them costs as much as filling them).
        self._scratch = np.empty((R, N_CARS))
        # Learning-input offsets: row offsets h = -A..B-1, lane offsets g = -L..L.
        L, A, B = config.lanes_side, config.patches_ahead, config.patches_behind
        self._in_rows = np.arange(-A, B, dtype=np.float64)
        self._in_cols = np.arange(-L, L + 1, dtype=np.float64)
        self.frames_done = 0
        self._ready = False

    @property
    def engine(self) -> str:
        """How steps 1-4 of a frame are computed: one of ``ENGINES`` (settable)."""
        return self._engine

    @engine.setter
    def engine(self, engine: str) -> None:
        self._engine = _check_engine(engine)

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
        self.scroll = np.full((R, 1), 1.5)
        self.speed_sums = np.zeros((R, self.n_red))
        self.score_sum = np.zeros(R)  # the run score's accumulator O
        self.passed = np.zeros(R, dtype=np.int64)
        self.frames_done = 0
        self._changing = False
        self._ready = True
        self._map_ready = False  # the map is stamped by the first frame

    def _place(self) -> None:
        """The original's placement: cars 1..19 start at random free cells (stream ``u``).

        The legal spawn cells are a list of the 490 indices k = 7*patch + lane in order. Placing a
        car removes its block, the entries 7*(p+g) + lane for g = -4..11 around its patch p,
        one at a time: "find it, then delete the element at that position". Quirk: when an entry
        is not in the list (already removed, or off the road) the original's search returns -1
        and it deletes the *last* element instead. Removal keeps the list sorted, so the list is
        the sorted set of cells still present; ``present`` holds that set per road.
        """
        self.y[:, 0], self.x[:, 0], self.lane[:, 0] = EGO_Y, EGO_X, 3
        uniforms = rng.to_uniform(rng.next_states(self.u, N_CARS - 1))
        self.u = rng.advance(self.u, N_CARS - 1)
        if self.engine == "compiled":  # (on a few roads this costs less than numpy's calls)
            compiled.place(uniforms, self.lane, self.y)
            return
        R, roads = self.n_roads, self._roads
        n_cells = 7 * PATCHES
        present = np.ones((R, n_cells), dtype=bool)
        last = np.full(R, n_cells - 1)  # the last entry still present, per road

        def remove_block(patch, lane):
            for g in SPAWN_BLOCK:
                p = patch + g
                k = 7 * p + lane
                inside = (p >= 0) & (p < PATCHES)
                found = inside & present[roads, np.where(inside, k, 0)]
                present[roads, np.where(found, k, last)] = False
                # If the last entry went, the new last is the next present one below it (a
                # few steps down; a search over the whole list would cost more).
                gone = ~present[roads, last]
                while gone.any():
                    last[gone] -= 1
                    gone = ~present[roads, last]

        remove_block(np.full(R, EGO_BLOCK_PATCH), np.full(R, 3))
        for car in range(1, N_CARS):
            # (counted as int32 bytes: a cumsum of bools, cast to int64 item by item, costs
            # about 15 times more)
            rank = np.cumsum(present.view(np.uint8), axis=1, dtype=np.int32)
            n_free = rank[:, -1]
            j = np.floor(n_free * uniforms[:, car - 1]).astype(np.int64)
            k = np.argmax(rank > j[:, None], axis=1)  # the j-th entry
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
        self.drive(policy)
        if self.decision_due:
            inputs, _ = self.ego_decision_inputs()
            self.apply_actions(0, check_actions(policy(inputs), self.n_roads))
        self.end_frame()

    def run(self, policy: Callable[[np.ndarray], np.ndarray], frames: int) -> None:
        """Advance ``frames`` frames: the same as calling ``frame(policy)`` that many times. On
        the compiled engine the frames in which nobody decides (29 of every 30 without other
        agents) run in one compiled call each stretch, without Python between frames."""
        left = int(frames)
        while left > 0:
            plain = min(left, self._frames_to_decision()) if self.engine == "compiled" else 0
            if plain:
                self._plain_frames_compiled(plain)
                left -= plain
            if left:
                self.frame(policy)
                left -= 1

    def _frames_to_decision(self) -> int:
        """How many frames from now on are ones in which nobody decides."""
        n = 0
        while n < FRAMES_PER_DECISION and self._decider(self.frames_done + n) is None:
            n += 1
        return n

    def _decider(self, frame: int) -> int | None:
        """The red car that decides in frame G (``frame``'s steps 5 and 8: the ego on G mod 30
        == 0, extra red car i on G mod 30 == 3*i), or None."""
        phase = frame % FRAMES_PER_DECISION
        car = phase // 3
        return car if phase % 3 == 0 and car < self.n_red else None

    @property
    def decision_due(self) -> bool:
        """Whether this frame is one of the ego's decision frames (G mod 30 == 0)."""
        return self.frames_done % FRAMES_PER_DECISION == 0

    def drive(self, policy=None) -> None:
        """Steps 1-7 of a frame: every car moves and is stamped, the safety systems, the random
        lane changes, the extra red cars' decisions and the reward's speed sums.

        With ``policy=None`` the extra red cars do not decide here (``DecisionSim`` has them
        act on the ego's decision frames)."""
        if not self._ready:
            raise RuntimeError("call reset() before the first frame")
        if self.engine == "compiled":
            self._drive_compiled()
        else:
            self._drive_numpy()
        # 5. Extra red car i decides on frames with G mod 30 == 3*i.
        car = self._decider(self.frames_done)
        if policy is not None and car:  # (car 0, the ego, decides after step 7: in frame)
            inputs = self.learning_inputs(car)
            self.apply_actions(car, check_actions(policy(inputs), self.n_roads))
        # 7. The reward's speed sums (step 6, the ego's second stamp, is done where the map is
        # read afterwards: in ego_decision_inputs).
        self.speed_sums += self.speed[:, :self.n_red]

    def _compiled_state(self) -> tuple:
        """The arguments of the compiled loops (``compiled._drive_loop``): the state arrays,
        each made C-contiguous first (someone may have replaced one with a view)."""
        for name, dtype in _COMPILED_STATE:
            array = getattr(self, name)
            if not array.flags.c_contiguous or array.dtype != dtype:
                setattr(self, name, np.ascontiguousarray(array, dtype=dtype))
        return (self.x, self.y, self.lane, self.tx, self.a, self.c, self.speed, self.v,
                self.scroll, self.passed, self.map.codes.reshape(-1), self.map.values,
                self._map_base, self.map.width, self.map.road_template, self.n_red,
                bool(self._changing), bool(self.track_passed))

    def _drive_compiled(self) -> None:
        """Steps 1-4 and ``speed = c*a`` in one compiled loop per road (``compiled.drive``)."""
        status = compiled.drive(*self._compiled_state())
        if status == compiled.NAN_POSITION:
            raise FloatingPointError(NAN_POSITION_ERROR)
        self._changing = bool(status)
        self._map_ready = True

    def _plain_frames_compiled(self, frames: int) -> None:
        """``frames`` frames in which nobody decides, in one compiled call
        (``compiled.plain_frames``: ``drive``'s steps, the speed sums and ``end_frame``)."""
        if not self._ready:
            raise RuntimeError("call reset() before the first frame")
        for name in ("speed_sums", "score_sum"):
            array = getattr(self, name)
            if not array.flags.c_contiguous or array.dtype != np.float64:
                setattr(self, name, np.ascontiguousarray(array, dtype=np.float64))
        done, status = compiled.plain_frames(frames, *self._compiled_state(), self.speed_sums,
                                             self.score_sum)
        self.frames_done += done
        if status == compiled.NAN_POSITION:
            raise FloatingPointError(NAN_POSITION_ERROR)
        self._changing = status == 1
        self._map_ready = True

    def _drive_numpy(self) -> None:
        """Steps 1-4 and ``speed = c*a`` as whole-array numpy calls (``kernels.py``)."""
        # 2. Move: y -= c*a - scroll. ``speed`` is c*a as it stands (kept from the previous
        # frame), and it is also the value each car's stamp holds this frame.
        self._move()
        if self._changing:  # someone is between lanes: slide 20/30 px toward the target
            self._slide()
        y = self.y
        # y + 68 < 0 or y - 68 > 700 (the same as these comparisons in float64); written so
        # that a NaN (which min and max return when there is one) also lands in _respawn,
        # which explains it.
        lowest, highest = y.min(), y.max()
        if not (lowest >= -68.0 and highest <= 768.0):
            self._respawn(lowest, highest)
        # 1.-2. Clear the map and stamp every car; keep where the safety system reads.
        safety_cells = self.map.stamp(self.x, y, self.speed, self.lane, self.tx)
        self._map_ready = True
        # 3. Scroll.
        self.scroll = 1.5 - (y[:, :1] - EGO_Y)
        # 4. Safety system, then the white cars' random lane changes (in car order each).
        if not self.c.flags.c_contiguous:  # (someone replaced it with a view)
            self.c = np.ascontiguousarray(self.c)
        self.map.safety_factors(safety_cells, self.a, self.c)
        self._random_lane_changes()
        np.multiply(self.c, self.a, out=self.speed)

    def _move(self) -> None:
        """Step 2's move, ``y -= c*a - scroll``, and the count of cars passed (display)."""
        y = self.y
        if self.track_passed:
            behind_before = y[:, 1:] >= EGO_Y
        step = np.subtract(self.speed, self.scroll, out=self._scratch)
        y -= step
        if self.track_passed:
            behind_now = y[:, 1:] >= EGO_Y
            self.passed += ((~behind_before & behind_now).sum(1)
                            - (behind_before & ~behind_now).sum(1))

    def _slide(self) -> None:
        """Lateral move: x goes 20/30 px toward its target ``tx``, or snaps onto it when closer.

        On many roads only the cars with x != tx are moved (a few hundred of 10,000 on 500
        roads; the rule leaves the others where they are); on a few roads, where each numpy
        call costs more than its arithmetic, every car is, in fewer calls."""
        if self.n_roads < FEW_ROADS:
            x, tx = self.x, self.tx
        else:
            if not (self.x.flags.c_contiguous and self.tx.flags.c_contiguous):  # (views)
                self.x, self.tx = np.ascontiguousarray(self.x), np.ascontiguousarray(self.tx)
            x_all = self.x.reshape(-1)  # a view
            cars = np.flatnonzero(x_all != self.tx.reshape(-1))
            x, tx = x_all.take(cars), self.tx.reshape(-1).take(cars)
        d = tx - x
        snap = np.abs(d) < LATERAL_STEP
        x += np.copysign(LATERAL_STEP, d)
        np.copyto(x, tx, where=snap)
        if self.n_roads >= FEW_ROADS:
            x_all[cars] = x
        self._changing = not snap.all()

    def ego_decision_inputs(self):
        """Steps 6 and 8 on an ego decision frame: stamp the ego again, read its input.

        Returns the ego's learning inputs (n_roads, n_inputs) and the game's reward
        ``(N - 60) / 20`` per road; resets the ego's ``N`` (``speed_sums[:, 0]``).
        """
        self.map.stamp_ego_again(self.x[:, 0], self.y[:, 0], self.c[:, 0] * self.a[:, 0])
        inputs = self.learning_inputs(0)
        reward = (self.speed_sums[:, 0] - 60) / 20
        self.speed_sums[:, 0] = 0.0
        return inputs, reward

    def decision_rewards(self) -> np.ndarray:
        """Every red car's reward ``(N - 60) / 20``, shape (n_roads, n_red); restarts the sums
        (``DecisionSim``: every red car decides on the ego's decision frames)."""
        reward = (self.speed_sums - 60) / 20
        self.speed_sums[:] = 0.0
        return reward

    def end_frame(self) -> None:
        """Step 10 and the score: ``O += max(0, c_i*a_i) / n_red`` for each red car in order."""
        self.frames_done += 1
        if self.n_red == 1:
            self.score_sum += np.maximum(0.0, self.speed[:, 0])
        else:
            terms = np.maximum(0.0, self.speed[:, :self.n_red]) / self.n_red
            # cumsum adds left to right, as the original's loop does (np.sum would pair them).
            self.score_sum = np.cumsum(np.concatenate([self.score_sum[:, None], terms], 1),
                                       axis=1)[:, -1]

    def occupancy_map(self, road: int | None = None) -> np.ndarray:
        """The map as the original stores it: 100 in an empty cell, else the speed the car
        covering it was stamped with; shape (n_roads, 70 patches, 7 lanes), or (70, 7) for one
        ``road``. Row 0 is the top of the road (the far front)."""
        if not self._map_ready:  # before the first frame: the start positions, stamped
            self.map.stamp(self.x, self.y, self.speed)
            self._map_ready = True
        values = self.map.road_values()
        return values if road is None else values[road]

    # ------------------------------------------------------------------------------------------
    # Re-spawning and lane changes
    # ------------------------------------------------------------------------------------------
    def _respawn(self, lowest: float, highest: float) -> None:
        """Cars that left the map come back at the other end, in a new lane.

        A car with y + 68 < 0 (far ahead) re-spawns at y = 734, one with y - 68 > 700 (far
        behind) at y = -34. In car order each draws a lane ``floor(7*U)`` and, if white, a gas
        ``1 + 0.7*(0.5*U)`` from ``v``, as the constructor does. Only a few cars a frame leave
        the map, so the draws are a plain loop over them with Python integers (the same
        numbers as the int64 arithmetic: see ``rng``). ``lowest`` and ``highest`` are the
        least and the largest y (NaN if a y is NaN).
        """
        y = self.y
        if math.isnan(lowest) or math.isnan(highest):
            raise FloatingPointError(NAN_POSITION_ERROR)
        # Road-major: in car order on each road (one comparison when one end was crossed).
        if highest <= 768.0:
            gone = np.flatnonzero(y < -68.0)
        elif lowest >= -68.0:
            gone = np.flatnonzero(y > 768.0)
        else:
            gone = np.flatnonzero((y < -68.0) | (y > 768.0))
        # A few cars a frame: each is updated one element at a time (for so few, that costs
        # less than the numpy calls of fancy and masked assignments).
        x, tx, lane_of, a, v = self.x, self.tx, self.lane, self.a, self.v
        for road, car in (divmod(k, N_CARS) for k in gone.tolist()):
            state = rng.step(int(v[road]))
            lane = math.floor(7 * rng.uniform(state))
            lane_of[road, car] = lane
            tx[road, car] = x[road, car] = 20.0 * lane + 4
            if car >= self.n_red:  # a white car also draws a new gas
                state = rng.step(state)
                a[road, car] = 1 + 0.7 * (0.5 * rng.uniform(state))
            v[road] = state
            # (A re-spawned car is entirely off the map, so its stamp this frame writes nothing.)
            y[road, car] = SPAWN_BOTTOM if y[road, car] < -68.0 else SPAWN_TOP

    def _random_lane_changes(self) -> None:
        """Step 4's random lane changes of the white cars (draws: ``kernels.LaneChangeDraws``)."""
        if not len(self.white_cars):
            return
        self.v, roads, j, direction = self._lane_change_draws(self.v, self.c[:, self.n_red:])
        if roads.size:
            self.try_lane_change(roads, self.white_cars[j], direction)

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
        if not np.all(np.abs(s) == 1):
            # (another step would read a column of the next or previous row of the map)
            raise ValueError(f"direction must be -1 (left) or +1 (right), got {np.unique(s)}")
        flat = roads * N_CARS + cars
        x, y, a, lane = self.x.take(flat), self.y.take(flat), self.a.take(flat), self.lane.take(flat)
        if len(roads) <= FEW_REQUESTS:  # car by car in Python (see RoadMaps.column_free)
            free = self.map.column_free
            # All requests are checked before any starts (a start changes no map cell); the
            # new lanes are the old plus s, assigned in order, as the numpy path's are.
            started = [(r, c, li + int(si)) for r, c, xi, yi, ai, si, li in
                       zip(roads.tolist(), cars.tolist(), x.tolist(), y.tolist(), a.tolist(),
                           s.tolist(), lane.tolist())
                       if abs(xi - (20 * li + 4)) < 0.5 and free(r, xi, yi, ai, si)]
            for r, c, new_lane in started:
                self.lane[r, c] = new_lane
                self.tx[r, c] = 20.0 * new_lane + 4
            if started:
                self._changing = True
            return
        ok = np.abs(x - (20 * lane + 4)) < 0.5
        col = np.floor((x + 7.5) / 20 + s) + self.map.base[roads]
        # f = -3a, then +1 at a time: cumsum adds one at a time, exactly like the original's
        # loop (a <= 2.02, so 12 values cover every f < 4; the rows of all 12 are inside the
        # padded map, rows -13..88).
        f = np.ones((len(roads), 12))
        f[:, 0] = -3 * a
        np.cumsum(f, axis=1, out=f)
        cells = np.floor(y[:, None] / 10 + f)
        cells *= self.map.width
        cells += col[:, None]
        free = self.map.read_cells(roads[:, None], cells) >= 100
        ok &= np.all(free | (f >= 4), axis=1)
        roads, cars = roads[ok], cars[ok]
        self.lane[roads, cars] += s[ok].astype(np.int64)
        self.tx[roads, cars] = 20.0 * self.lane[roads, cars] + 4
        if roads.size:
            self._changing = True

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
        cols = self.lane[:, car, None] + self._in_cols + self.map.base[:, None]  # (R, 2L+1)
        flat = (rows[:, :, None] * self.map.width + cols[:, None, :]).astype(np.intp)
        values = self.map.read(flat) / 100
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
