"""DeepTraffic's frame compiled with numba, when it is installed: ``Simulation``'s fast engine.

``Simulation`` runs the game's frame on many roads at once. In numpy (``kernels.py``) steps
1-4 of a frame are about a hundred whole-array calls whose cost is per element and per call;
here the same rules are one loop per road, car by car, in the order and with the shortcuts of
``exact.py``, compiled by numba (``pip install 'coursekit[fast]'``) to machine code:

* ``drive``: steps 1-4 of a frame (move, slide, re-spawn, stamp, safety system, random lane
  changes) and ``speed = c*a``, on every road;
* ``plain_frames``: several frames in which nobody decides, each ``drive``'s steps, the
  reward's speed sums and the score (``Simulation.run``: 29 frames of every 30);
* ``place``: the start positions (``Simulation._place``).

They give the same numbers bit for bit (``tests/test_deeptraffic_sim.py`` compares both
engines byte for byte after every frame, ``tests/test_deeptraffic_exact.py`` each against
``exact.py``, and ``benchmarks/bench_deeptraffic.py`` all 1,500 runs of the reference
evaluations against the original's): every formula is written as in ``exact.py`` and
``sim.py``, operation for operation, in IEEE double precision; numba's
``error_model="numpy"`` makes a division by zero inf or NaN, as in numpy and the original,
where Python would raise; and no ``fastmath``, so that the compiler neither reorders float
arithmetic nor fuses a multiply and an add.

The map is ``kernels.RoadMaps``'s: int8 codes per cell (a car's index, ``EMPTY``, ``OFF_MAP``)
and each code's value per road; these loops write and read it as the numpy kernels do, so the
steps outside them (the ego's second stamp, the learning inputs, the actions) read the same
map whichever engine drove.

numba is imported and the loops compiled at their first call: 8-14 s of CPU, then cached
by numba next to this file (in ``~/.cache/numba`` when the package folder is read-only), so
that a later process loads them in a fraction of a second, plus half a second to import numba.
They are compiled again after a change to this file or to any constant they use (see
``_rules_key``), and in every process where neither folder is writable.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import math
import signal
import threading

import numpy as np

from coursekit.deeptraffic import rng
from coursekit.deeptraffic.config import (
    EGO_BLOCK_PATCH,
    EGO_Y,
    LANE_CHANGE_STATE,
    LANES,
    LATERAL_STEP,
    N_CARS,
    PATCHES,
    ROW_MARGIN,
    SAFETY_CAP,
    SAFETY_DX,
    SAFETY_DY,
    SAMPLE_DX,
    SAMPLE_DY,
    SPAWN_BLOCK,
    SPAWN_BOTTOM,
    SPAWN_TOP,
)
from coursekit.deeptraffic.kernels import EMPTY, OFF_MAP

__all__ = ["NAN_POSITION", "drive", "place", "plain_frames", "prepare", "unavailable"]

# (numba is imported by ``unavailable`` and the first call of a loop, not here: a program that
# never drives a road, a grader's process say, should not pay its half second.)
NAN_POSITION = -1  # drive's status when a car's y became NaN (nothing after the move is done)

_EMPTY, _SLOT = EMPTY, -OFF_MAP  # RoadMaps.values keeps code k's value in slot k - OFF_MAP
_MULTIPLIER, _MODULUS = rng.MULTIPLIER, rng.MODULUS
_SAMPLE_DY = np.array(SAMPLE_DY)
_SAFETY_DY, _SAFETY_CAP = np.array(SAFETY_DY), np.array(SAFETY_CAP)
_DX0, _DX1 = SAMPLE_DX
_BLOCK_START, _BLOCK_STOP = SPAWN_BLOCK.start, SPAWN_BLOCK.stop


def _step(state: int) -> int:
    """One Park-Miller step, ``16807*state mod (2**31 - 1)``, by folding: for the product
    x < 2**46, x mod (2**31 - 1) is (x mod 2**31) + (x div 2**31), less the modulus once if
    it reaches it (a division would cost about 40 cycles, and the draws of a road are one
    chain)."""
    x = state * _MULTIPLIER
    x = (x & _MODULUS) + (x >> 31)
    return x - _MODULUS if x >= _MODULUS else x


def _minimum(p: float, q: float) -> float:
    """numpy's ``minimum`` of two floats: the NaN if one is (p's if both), else
    ``p if p < q else q`` (on a tie of 0.0 and -0.0 it keeps q, as numpy does)."""
    if p != p:  # noqa: PLR0124 (NaN)
        return p
    if q != q:  # noqa: PLR0124
        return q
    return p if p < q else q  # noqa: FURB136 (spelled out: numpy's tie of 0.0 and -0.0)


def _stamp_by_formulas(codes, b, W, car, x, y):
    """Car ``car``'s stamp by the original's formulas: its code at x + 0, 10 and y + 0, 5, ...,
    30 (floored, on the road only)."""
    col0, col1 = math.floor((x + _DX0) / 20), math.floor((x + _DX1) / 20)
    for k in range(_SAMPLE_DY.size):
        row = math.floor((y + _SAMPLE_DY[k]) / 10)
        if 0 <= row < PATCHES:
            codes[b + row * W + col0] = car
            codes[b + row * W + col1] = car


def _bound(codes, values_r, cell, a, cap):
    """One cell's bound on the safety factor: ``min(v/a, cap)`` if it holds a car (v < 100),
    else 2 (numpy's minimum: a NaN stays)."""
    value = values_r[codes[cell] + _SLOT]
    return _minimum(value / a, cap) if value < 100.0 else 2.0


def _safety(codes, values_r, cell1, cell2, cell3, cell4, a):
    """The safety system for one car: ``c = min(2, 0.5*(d-1), v/a)`` over the cells d = 1..4
    ahead (flat indices ``cell1`` .. ``cell4``) holding a car (v < 100), as numpy's minimum of
    the four bounds (a NaN spreads)."""
    c = _bound(codes, values_r, cell1, a, _SAFETY_CAP[0])
    c = _minimum(c, _bound(codes, values_r, cell2, a, _SAFETY_CAP[1]))
    c = _minimum(c, _bound(codes, values_r, cell3, a, _SAFETY_CAP[2]))
    return _minimum(c, _bound(codes, values_r, cell4, a, _SAFETY_CAP[3]))


def _end_frame_road(r, speed, n_red, speed_sums, score_sum):
    """Steps 7 and 10 on road r: the reward's speed sums ``N += c*a`` of the red cars, and the
    score ``O += max(0, c_i*a_i) / n_red`` red car by red car (``Simulation.end_frame``)."""
    total = score_sum[r]
    for j in range(n_red):
        speed_sums[r, j] += speed[r, j]
        term = speed[r, j] if speed[r, j] > 0.0 or speed[r, j] != speed[r, j] else 0.0
        total += term if n_red == 1 else term / n_red  # (numpy's maximum keeps a NaN)
    score_sum[r] = total


def _drive_loop(x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values, base, width,
                road_template, n_red, sliding, track_passed):
    """Steps 1-4 of a frame and ``speed = c*a`` on every road (``Simulation.drive``'s rules).

    Shapes: x, y, tx, a, c, speed (R, 20) float64; lane (R, 20) int64; v (R,) int64, the
    roads' ``v`` streams; scroll (R, 1); passed (R,) int64; codes the flat int8 map of
    ``RoadMaps``, values (R, 23) float64; base (R,) int64, the flat index of each road's cell
    (row 0, lane 0); width, the map's row length; road_template, the codes of an empty road
    from cell (row 0, lane 0) to (row 69, lane 6); sliding, whether a car may be between lanes
    (else the slide is skipped); track_passed, whether to count the cars the ego passed. All
    arrays C-contiguous, updated in place. Returns 1 if a car is between lanes after the
    frame, 0 if none is, ``NAN_POSITION`` if a y became NaN.

    Shortcuts, each the same numbers as the formulas (the reasons are ``exact.py``'s and
    ``kernels.py``'s): a car at x == tx (on its lane) has all its columns there; a car whose
    y/10 is not within ``ROW_MARGIN`` of a whole number covers the 4 rows from floor(y/10), and
    its safety cells are the 4 rows above; a car in those 4 cells covers the first or the last
    of them; a draw below ``LANE_CHANGE_STATE`` triggers no lane change. (Each saves divisions:
    a frame of 500 roads would make about 170,000 of them by the formulas.)
    """
    W = width
    top_cells = np.empty(N_CARS, dtype=np.int64)
    tops, fracs = np.empty(N_CARS, dtype=np.int64), np.empty(N_CARS)
    # 2. Move (y -= c*a - scroll) and slide toward the target lane, on every road first: a
    # NaN stops the frame after this, as in numpy's engine.
    changing = nan = False
    R = x.shape[0]
    for r in range(R):
        e = scroll[r, 0]
        for i in range(N_CARS):
            before = y[r, i] >= EGO_Y
            y[r, i] -= speed[r, i] - e
            if track_passed and i > 0:
                now = y[r, i] >= EGO_Y
                passed[r] += (now and not before) - (before and not now)
            if sliding and x[r, i] != tx[r, i]:
                d = tx[r, i] - x[r, i]
                if abs(d) < LATERAL_STEP:
                    x[r, i] = tx[r, i]
                else:
                    x[r, i] += math.copysign(LATERAL_STEP, d)
                    changing = True
            nan |= y[r, i] != y[r, i]  # (NaN)
    if nan:
        return NAN_POSITION
    span = road_template.size
    for r in range(R):
        b = base[r]
        state = v[r]
        values_r = values[r]
        # Re-spawn the cars that left the map, in car order (lane, then a white car's gas).
        for i in range(N_CARS):
            if not -68.0 <= y[r, i] <= 768.0:
                state = _step(state)
                new_lane = math.floor(7 * ((state - 1) / (_MODULUS - 1)))
                lane[r, i] = new_lane
                tx[r, i] = 20.0 * new_lane + 4
                x[r, i] = tx[r, i]
                if i >= n_red:
                    state = _step(state)
                    a[r, i] = 1 + 0.7 * (0.5 * ((state - 1) / (_MODULUS - 1)))
                y[r, i] = SPAWN_BOTTOM if y[r, i] < -68.0 else SPAWN_TOP
        # 1.-2. Clear the road and stamp every car in order (a later car's code overwrites an
        # earlier one's), on the road only. top_cells[i]: car i's top cell in its safety
        # column, or -1 when its safety cells must come from the formulas.
        road = codes[b:b + span]
        for k in range(span):
            road[k] = road_template[k]
        xr, yr, lr, txr, ar, cr, spr = x[r], y[r], lane[r], tx[r], a[r], c[r], speed[r]
        # (first the divisions of all 20 cars, in a loop without branches that the processor
        # runs several at a time)
        for i in range(N_CARS):
            values_r[i + _SLOT] = spr[i]
            q = yr[i] / 10
            top = math.floor(q)
            tops[i] = top
            fracs[i] = q - top
        for i in range(N_CARS):
            xi, yi = xr[i], yr[i]
            row0, frac = tops[i], fracs[i]
            if not (xi == txr[i] and ROW_MARGIN <= frac <= 1 - ROW_MARGIN):
                _stamp_by_formulas(codes, b, W, i, xi, yi)
                top_cells[i] = -1
                continue
            k = b + row0 * W + lr[i]
            top_cells[i] = k
            if 0 <= row0 <= PATCHES - 4:
                codes[k] = codes[k + W] = codes[k + 2 * W] = codes[k + 3 * W] = i
            else:
                for row in range(max(row0, 0), min(row0 + 4, PATCHES)):
                    codes[k + (row - row0) * W] = i
        # 3. Scroll.
        scroll[r, 0] = 1.5 - (yr[0] - EGO_Y)
        # 4. Safety system.
        for i in range(N_CARS):
            k = top_cells[i]
            if k < 0:  # column (x + 7.5)/20, rows (y - 10*d)/10, floored
                col = b + math.floor((xr[i] + SAFETY_DX) / 20)
                ci = _safety(codes, values_r, col + W * math.floor((yr[i] - _SAFETY_DY[0]) / 10),
                             col + W * math.floor((yr[i] - _SAFETY_DY[1]) / 10),
                             col + W * math.floor((yr[i] - _SAFETY_DY[2]) / 10),
                             col + W * math.floor((yr[i] - _SAFETY_DY[3]) / 10), ar[i])
            elif codes[k - W] == _EMPTY and codes[k - 4 * W] == _EMPTY:
                ci = 2.0
            else:  # the 4 rows above the top, in its lane
                ci = _safety(codes, values_r, k - W, k - 2 * W, k - 3 * W, k - 4 * W, ar[i])
            cr[i] = ci
            spr[i] = ci * ar[i]  # (the lane changes below change neither c nor a)
        # Then each white car in order draws U from v; if U > 0.99 + 0.004*c it draws U' and
        # tries a lane change, left if U' > 0.5: allowed when it is on its lane and every cell
        # of column (x + 7.5)/20 + s at rows y/10 + f, f = -3a, -3a + 1, ... while f < 4, is
        # empty (a lane change reads only the map, so checking it at once is the same).
        for i in range(n_red, N_CARS):
            state = _step(state)
            if state > LANE_CHANGE_STATE and (state - 1) / (_MODULUS - 1) > 0.99 + 0.004 * cr[i]:
                state = _step(state)
                s = -1 if (state - 1) / (_MODULUS - 1) > 0.5 else 1
                if abs(xr[i] - (20 * lr[i] + 4)) < 0.5:
                    col = b + math.floor((xr[i] + SAFETY_DX) / 20 + s)
                    z, f = yr[i] / 10, -3 * ar[i]
                    free = True
                    while f < 4:
                        if codes[col + W * math.floor(z + f)] != _EMPTY:
                            free = False
                            break
                        f += 1
                    if free:
                        lr[i] += s
                        txr[i] = 20.0 * lr[i] + 4
                        changing = True
        v[r] = state
    return 1 if changing else 0


def _frames_loop(frames, x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values, base,
                 width, road_template, n_red, sliding, track_passed, speed_sums, score_sum):
    """``frames`` frames in which nobody decides: each ``_drive_loop`` (the same arguments),
    then the speed sums (``speed_sums`` (R, n_red)) and the score (``score_sum`` (R,)).
    Returns the number of frames done and the last status (it stops at ``NAN_POSITION``,
    before that frame's sums)."""
    status = 1 if sliding else 0
    for f in range(frames):
        status = _drive_loop(x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values, base,
                             width, road_template, n_red, status == 1, track_passed)
        if status == NAN_POSITION:
            return f, status
        for r in range(x.shape[0]):
            _end_frame_road(r, speed, n_red, speed_sums, score_sum)
    return frames, status


def _place_loop(uniforms, lane, y):
    """``Simulation._place`` for cars 1..19 of every road (its docstring states the rule):
    the free-cell list as a mask of the 490 cells k = 7*patch + lane, with a pointer to its
    last entry; ``uniforms`` (R, 19) are the draws from ``u``. Writes ``lane`` and ``y``."""
    n_cells = LANES * PATCHES
    present = np.empty(n_cells, dtype=np.bool_)
    for r in range(uniforms.shape[0]):
        present[:] = True
        last, n_free = n_cells - 1, n_cells
        patch, car_lane = EGO_BLOCK_PATCH, 3
        for car in range(N_CARS):
            if car > 0:  # the j-th entry of the list
                j = math.floor(n_free * uniforms[r, car - 1])
                k = -1
                for k in range(n_cells):
                    if present[k]:
                        if j == 0:
                            break
                        j -= 1
                patch, car_lane = k // LANES, k % LANES
                lane[r, car] = car_lane
                y[r, car] = math.floor(patch / 70 * 700)  # (quirk: 10*patch - 1 for 7 patches)
            for g in range(_BLOCK_START, _BLOCK_STOP):  # remove the car's block
                p = patch + g
                k = LANES * p + car_lane
                if 0 <= p < PATCHES and present[k]:
                    present[k] = False
                else:  # (quirk: an entry that is not there deletes the last one)
                    present[last] = False
                n_free -= 1
                while not present[last]:
                    last -= 1


# The functions called per car or per road are inlined into their callers (numba compiles
# every function apart, and a call costs about as much as a car's work); the rest are compiled
# once and called.
_INLINED = ("_step", "_minimum", "_bound", "_safety", "_stamp_by_formulas", "_end_frame_road")
_CALLED = ("_drive_loop", "_frames_loop", "_place_loop")


def _rules_key() -> int:
    """A number that changes with the value of any constant the loops use: this module's
    numbers, tuples and arrays (its own and those imported from ``config.py``, ``rng.py`` and
    ``kernels.py``). numba compiles a global into the machine code as a constant, and checks
    its cache only against this file; the compiled entry points are closures over this number,
    which numba's cache key includes, so a constant changed in ``config.py`` compiles them anew
    instead of loading machine code made with the old value."""
    rules = sorted((name, repr(value.tolist() if isinstance(value, np.ndarray) else value))
                   for name, value in globals().items()
                   if isinstance(value, (int, float, tuple, range, np.ndarray))
                   and not name.startswith("__"))
    return int(hashlib.sha256(repr(rules).encode()).hexdigest()[:15], 16)


def _signatures(numba):
    """The argument types of the three entry points (``Simulation`` passes these; compiling for
    them up front means no compile happens later, in the middle of a run)."""
    t = numba.types
    f2, i2, f1, i1, b1 = t.float64[:, ::1], t.int64[:, ::1], t.float64[::1], t.int64[::1], t.int8[::1]
    drive = (f2, f2, i2, f2, f2, f2, f2, i1, f2, i1, b1, f2, i1, t.int64, b1, t.int64, t.boolean,
             t.boolean)
    return drive, (t.int64, *drive, f2, f1), (f2, i2, f2)


def _compile():
    """numba's machine code for ``_drive_loop``, ``_frames_loop`` and ``_place_loop``: the
    functions are made numba's first and take the place of their Python versions in this
    module (where their callers find them), then one cached entry point for each loop,
    compiled now for ``_signatures``."""
    import numba

    g = globals()
    for name in _INLINED + _CALLED:
        if not isinstance(g[name], numba.core.dispatcher.Dispatcher):  # (not yet compiled)
            options = {"inline": "always"} if name in _INLINED else {"nogil": True}
            g[name] = numba.njit(error_model="numpy", **options)(g[name])
    key = _rules_key()

    def drive_entry(x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values, base, width,
                    road_template, n_red, sliding, track_passed):
        key  # noqa: B018 (in the closure, so in numba's cache key: see _rules_key)
        return _drive_loop(x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values, base,
                           width, road_template, n_red, sliding, track_passed)

    def frames_entry(frames, x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values,
                     base, width, road_template, n_red, sliding, track_passed, speed_sums,
                     score_sum):
        key  # noqa: B018
        return _frames_loop(frames, x, y, lane, tx, a, c, speed, v, scroll, passed, codes,
                            values, base, width, road_template, n_red, sliding, track_passed,
                            speed_sums, score_sum)

    def place_entry(uniforms, lane, y):
        key  # noqa: B018
        return _place_loop(uniforms, lane, y)

    entries = tuple(zip((drive_entry, frames_entry, place_entry), _signatures(numba)))
    try:
        return tuple(numba.njit([sig], error_model="numpy", nogil=True, cache=True)(f)
                     for f, sig in entries)
    except RuntimeError:  # nowhere to cache (the package folder and ~/.cache read-only)
        return tuple(numba.njit([sig], error_model="numpy", nogil=True)(f) for f, sig in entries)


def drive(x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values, base, width,
          road_template, n_red, sliding, track_passed):
    """Steps 1-4 and ``speed = c*a`` on every road: ``_drive_loop``, compiled at the first
    call of this module's loops."""
    return _loops()[0](x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values, base,
                       width, road_template, n_red, sliding, track_passed)


def plain_frames(frames, x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values, base,
                 width, road_template, n_red, sliding, track_passed, speed_sums, score_sum):
    """Frames in which nobody decides: ``_frames_loop``, compiled at the first call of this
    module's loops."""
    return _loops()[1](frames, x, y, lane, tx, a, c, speed, v, scroll, passed, codes, values,
                       base, width, road_template, n_red, sliding, track_passed, speed_sums,
                       score_sum)


def place(uniforms, lane, y):
    """The start positions of cars 1..19: ``_place_loop``, compiled at the first call of this
    module's loops."""
    return _loops()[2](uniforms, lane, y)


def prepare() -> None:
    """Compile the loops now (or load them from numba's cache), not at the first frame: a
    program about to start processes that all drive roads (a test suite's workers, say) pays
    for one compile instead of one each."""
    _loops()


_compiled = None  # (drive, plain_frames, place) entry points, once compiled
_compiling = threading.Lock()  # (two threads starting at once compile once)


# Signals held back while numba compiles: a KeyboardInterrupt or a timer's exception raised in
# the middle of it can leave LLVM's state half made, and a later compile then crashes the
# process ("double free or corruption"); held back, they arrive when it is done.
_HELD_SIGNALS = {getattr(signal, name) for name in ("SIGINT", "SIGALRM", "SIGPROF", "SIGVTALRM")
                 if hasattr(signal, name)}


def _loops():
    global _compiled
    if _compiled is None:
        with _compiling:
            if _compiled is None:
                hold = hasattr(signal, "pthread_sigmask")  # (not on Windows)
                held = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD_SIGNALS) if hold else None
                try:
                    _compiled = _compile()
                finally:
                    if hold:
                        signal.pthread_sigmask(signal.SIG_SETMASK, held)
    return _compiled


@functools.cache
def unavailable() -> str | None:
    """Why the compiled engine cannot be used here (numba is not installed, or does not
    import: say, a numpy newer than it supports), or None if it can. Imports numba (about half
    a second) the first time."""
    if importlib.util.find_spec("numba") is None:
        return "numba is not installed"
    try:
        import numba  # noqa: F401
    except Exception as exc:  # noqa: BLE001 (numba raises ImportError, or others, on import)
        return f"numba does not import: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
    return None
