"""The speed layer under ``Simulation``: the map of many roads and the rules that read it.

``sim.py`` states the game's frame in the order the original runs it; this module holds the
numpy kernels that make one step of that frame cheap on hundreds of roads at once. Each kernel
says which rule it implements; the rule itself, in plain Python on one road, is in
``exact.py`` (the specification), and ``tests/test_deeptraffic_exact.py`` checks both
against each other frame by frame and against the original game run for run.

The map (``RoadMaps``)
----------------------
The original's map holds 100 in an empty cell and a car's speed ``c*a`` in the cells it covers.
Here the map holds, per cell, *which* value is there, as an int8 code: a car index 0..19 (the
value is the speed that car had when it was stamped, kept in ``values``), ``EMPTY`` (100),
``OFF_MAP`` (a padding of cells around the road, value NaN) and ``EGO_AGAIN`` (the ego's second
stamp, step 6). A byte per cell keeps clearing the map of 500 roads cheap. NaN off the road
makes the three readers right without bounds checks: the safety system brakes only for values
``< 100`` (NaN is not), a lane change needs every cell ``>= 100`` (NaN is not, so off-road
blocks, as the original's default 0 does), and the learning input maps NaN to 0.

Where cars overlap, the later car's stamp wins (the original stamps in car order), so a cell
holds the *largest* index of the cars covering it. The codes are ordered for that:
``OFF_MAP`` (-2) < ``EMPTY`` (-1) < cars 0..19 < ``EGO_AGAIN``. ``OFF_MAP`` is the lowest so
that a maximum never hides a car behind padding: ``_stamp_tops`` and its presence test for the
safety system take maxima that reach the rows above and below the road, which ``stamp`` then
resets to ``OFF_MAP``.

Three ways to stamp (rule: "stamp: write c*a into the covered cells", step 2)
-----------------------------------------------------------------------------
A car's 7 stamp samples ``y + 0, 5, ..., 30`` are half a row apart, so the car covers the rows
``floor(y/10)`` to ``floor((y + 30)/10)``: 4 rows, unless y/10 is within rounding error of a
whole number (``config.ROW_MARGIN``). When no car on any road is that close, every car covers
exactly the 4 rows from its top row r0, and the 4 safety rows are exactly r0 - 1, ..., r0 - 4:

* on many roads (``FEW_ROADS`` or more) each car writes its code only into its top cell (in one
  or, while changing lanes, two columns), and the map is the maximum of that "top cells" map
  over each cell and the 3 cells above it: two whole-array ``maximum`` calls instead of writing
  8-10 cells per car (``_stamp_tops``);
* on a few roads, where each numpy call costs more than its arithmetic, every car writes its 8
  cells in one fancy assignment (``_stamp_rows``);
* otherwise (almost never: the first frame of a hand-made road at whole-patch positions, say)
  ``_stamp_samples`` does every sample by the original's formulas.

``tests/test_deeptraffic_sim.py`` checks that they give the same maps and trajectories.
"""

from __future__ import annotations

import math

import numpy as np

from coursekit.deeptraffic import rng
from coursekit.deeptraffic.config import (
    LANE_CHANGE_STATE,
    LANES,
    N_CARS,
    PATCHES,
    ROW_MARGIN,
    SAFETY_CAP,
    SAFETY_DY,
    SAMPLE_DX,
    SAMPLE_DY,
    DeepTrafficConfig,
)

__all__ = ["EGO_AGAIN", "EMPTY", "FEW_ROADS", "OFF_MAP", "LaneChangeDraws", "RoadMaps"]

# Codes stored in the map (0..19 are car indices), ordered so that a later car's stamp is the
# larger code (module docstring). ``RoadMaps.values`` keeps code k's value in slot k + _SLOT.
OFF_MAP, EMPTY, EGO_AGAIN = -2, -1, 20
_SLOT = -OFF_MAP  # the offset of code k's slot (OFF_MAP's is slot 0)
_SLOTS = EGO_AGAIN + _SLOT + 1  # 23 slots per road: OFF_MAP, EMPTY, the 20 cars, EGO_AGAIN
# Below this many roads each numpy call costs more than its arithmetic, so the stamps and the
# safety system take the way with fewer calls; from it on the way with less arithmetic.
FEW_ROADS = 16

_SAMPLE_DX, _SAMPLE_DY = np.array(SAMPLE_DX), np.array(SAMPLE_DY)
_SAFETY_CAP_T = np.array(SAFETY_CAP)[:, None]  # for arrays laid out (d, car)
# The stamp's samples, laid out (sample, road, car): y/10, then (x + 0, 10, 7.5)/20.
_COL_DX_T = np.array([*SAMPLE_DX, 7.5])[:, None, None]
_DIVISOR_T = np.array([10.0, 20.0, 20.0, 20.0])[:, None, None]


class RoadMaps:
    """The occupancy maps of ``n_roads`` roads, with a padding of ``OFF_MAP`` cells.

    ``codes`` (n_roads, H, W) int8 holds the map: road rows 0..69 start at array row
    ``pad_rows``; lanes 0..6 are the columns ``pad_cols``..``pad_cols + 6``, the last ones (a
    row has no right padding: a read up to ``pad_cols`` lanes right of lane 6 lands in the next
    row's left padding, ``OFF_MAP``). ``values`` (n_roads, 23) holds the value of each code
    (code k in slot k + 2). Cell (row, lane) of road i is flat index ``base[i] + row*width + lane`` of
    ``codes``; ``base`` is float64 so that index arithmetic on floored float coordinates needs
    one conversion at the end. The padding is wide enough that every read and stamp lands
    inside the array: cars live in y in [-68, 768] (rows -7..79), the lane-change checks read
    rows -13..88, the learning input ``patches_ahead``/``patches_behind`` around a car.
    """

    def __init__(self, n_roads: int, config: DeepTrafficConfig):
        R = self.n_roads = n_roads
        L, A, B = config.lanes_side, config.patches_ahead, config.patches_behind
        self.pad_cols = pc = max(1, L)
        self.pad_rows = pr = max(20, A + 10, B + 12)
        # A row is the pc padding columns left of the road, then its 7 lanes: the padding to
        # the right of a row is the next row's left padding (a read pc lanes right of the road
        # lands there), which makes the map pc/(7 + 2pc) smaller for every whole-map step.
        H, W = PATCHES + 2 * pr, LANES + pc
        self.width = W
        self.general_stamps = False  # True: always stamp by the original's formulas (tests)
        self._maybe_busy = None  # _stamp_tops's cars for the safety system
        road_cols = slice(pc, pc + LANES)
        self._template = np.full((H, W), OFF_MAP, dtype=np.int8)
        self._template[pr:pr + PATCHES, road_cols] = EMPTY
        # The cells from (row 0, lane 0) to (row 69, lane 6), flat: all a stamp ever writes.
        self.road_template = self._template.reshape(-1)[pr * W + pc:(pr + PATCHES - 1) * W + pc + LANES].copy()
        # The top-cells map of _stamp_tops starts EMPTY also in the 3 rows above the road: a
        # car whose top is there still covers the road's first rows.
        self._top_template = np.full((H, W), OFF_MAP, dtype=np.int8)
        self._top_template[pr - 3:pr + PATCHES, road_cols] = EMPTY
        self.codes = np.full((R, H, W), OFF_MAP, dtype=np.int8)
        self._codes_flat = self.codes.reshape(-1)
        self._tops = np.full((R, H, W), OFF_MAP, dtype=np.int8)  # _stamp_tops's work map
        roads = np.arange(R)
        self.base = (roads * H * W + pr * W + pc).astype(np.float64)
        self._base_list = self.base.astype(np.int64).tolist()  # (Python ints, for column_free)
        self._base_col = self.base[:, None]
        self._base_int_col = self.base.astype(np.intp)[:, None]
        # EMPTY 100, the cars' speeds at stamp time, EGO_AGAIN the ego's second stamp, OFF_MAP NaN.
        self.values = np.zeros((R, _SLOTS))
        self.values[:, EMPTY + _SLOT] = 100.0
        self.values[:, OFF_MAP + _SLOT] = np.nan
        self._values_flat = self.values.reshape(-1)
        self._value_base = roads * _SLOTS + _SLOT
        self._car_value_base = np.repeat(self._value_base, N_CARS)  # per flat (road, car)
        # Scratch arrays, reused every frame (allocating them costs as much as filling them).
        self._row_start = np.empty((R, N_CARS))
        self._samples = np.empty((4, R, N_CARS))
        self._floors = np.empty((4, R, N_CARS))
        self._top_row = np.empty((R, N_CARS))
        self._top_cell = np.empty((R, N_CARS), dtype=np.intp)
        self._car_codes = np.broadcast_to(np.arange(N_CARS, dtype=np.int8), (R, N_CARS)).copy()
        self._stamp_rows_t = W * np.arange(4.0)  # the 4 rows from the top (few roads)
        self._stamp_codes = np.broadcast_to(np.arange(N_CARS, dtype=np.int8)[None, :, None, None],
                                            (R, N_CARS, 2, 4)).copy()
        self._safety_cell = np.empty((R, N_CARS), dtype=np.intp)
        self._safety_index = np.empty((4, R, N_CARS), dtype=np.intp)  # (d, road, car)
        self._safety_rows_t = np.array(SAFETY_DY)[:, None, None]
        self._rows_below_t = (W * np.arange(3, -1, -1, dtype=np.intp))[:, None, None]

    # ------------------------------------------------------------------------------------------
    # Step 1-2: clear the map, stamp every car
    # ------------------------------------------------------------------------------------------
    def stamp(self, x: np.ndarray, y: np.ndarray, speed: np.ndarray,
              lane: np.ndarray | None = None, tx: np.ndarray | None = None) -> np.ndarray:
        """Steps 1-2: the map of every road with each car stamped with its ``speed``.

        ``lane`` and ``tx`` (optional; they must satisfy ``tx == 20*lane + 4``, as
        ``Simulation`` keeps them) save work on many roads: a car with x == tx is stamped and
        read in column ``lane`` without the column formulas (``_stamp_tops`` says why that
        changes no cell); without them every car's columns come from the formulas.
        Returns where the safety system reads (the argument of ``safety_factors``).
        """
        self.values[:, _SLOT:N_CARS + _SLOT] = speed
        self._maybe_busy = None  # (set by _stamp_tops)
        if self.n_roads >= FEW_ROADS and not self.general_stamps:
            cells = self._stamp_tops(x, y, lane, tx)
            if cells is not None:
                self._undo_off_road_stamps()
                return cells
        # One array, one numpy call per step (on a few roads the number of calls is what a
        # frame costs): the top row y/10 and the columns, by the original's formulas, of the
        # stamps, (x + 0)/20 and (x + 10)/20, and of the safety system, (x + 7.5)/20.
        samples, floors = self._samples, self._floors
        np.copyto(samples[0], y)
        np.add(x, _COL_DX_T, out=samples[1:])
        samples /= _DIVISOR_T
        np.floor(samples, out=floors)
        frac = np.subtract(samples[0], floors[0], out=samples[0])  # see ROW_MARGIN
        rows_exact = frac.min() >= ROW_MARGIN and frac.max() <= 1 - ROW_MARGIN
        if not rows_exact or self.general_stamps or self.n_roads >= FEW_ROADS:
            cells = self._stamp_samples(x, y)
        else:
            cells = self._stamp_rows(floors)
        self._undo_off_road_stamps()
        return cells

    def _undo_off_road_stamps(self) -> None:
        """Undo the stamps of cars above or below the road (rows -7..-1, 70..79)."""
        pr = self.pad_rows
        self.codes[:, pr - 8:pr] = OFF_MAP
        self.codes[:, pr + PATCHES:pr + PATCHES + 11] = OFF_MAP

    def _top_cells(self, floors) -> np.ndarray:
        """The flat indices of every car's top cell in its three columns (in ``floors``)."""
        row_start = np.multiply(floors[0], self.width, out=self._row_start)
        row_start += self._base_col
        cells = floors[1:]
        cells += row_start
        return cells

    def _safety_top(self, cells) -> np.ndarray:
        """Per car, the flat index of the cell in its safety column 4 rows above its top (the
        safety system reads that row and the 3 below it)."""
        cells[2] -= 4 * self.width
        self._safety_cell[...] = cells[2]
        return self._safety_cell

    def _stamp_rows(self, floors) -> np.ndarray:
        """Every car covers its 4 rows from the top: write all 8 cells in one assignment
        (few roads: fewer numpy calls than ``_stamp_tops``)."""
        cells = self._top_cells(floors)
        stamps = np.add(cells[:2].transpose(1, 2, 0)[..., None], self._stamp_rows_t)
        np.copyto(self.codes, self._template)
        # (road, car, column, row): later cars overwrite earlier ones, as in the original.
        self._codes_flat[stamps.astype(np.intp)] = self._stamp_codes
        return self._safety_top(cells)

    def _stamp_tops(self, x, y, lane, tx) -> np.ndarray | None:
        """Every car covers its 4 rows from the top: write each car's code into its top cells,
        then a cell holds the largest code among the top cells at its own row and the 3 rows
        above, that is, the last car covering it (many roads: less arithmetic). Returns, per
        car, the cell 4 rows above its top in its safety column, (road, car), and marks the
        cars the safety system must read (``_maybe_busy``); returns None (nothing done) when
        some car's rows are not exact (``ROW_MARGIN``).

        The columns: a car at x == tx = 20*lane + 4 (in its lane, not changing: all but a few
        hundred of 10,000 cars on 500 roads) has both stamp columns, floor(x/20) and
        floor((x + 10)/20), and its safety column floor((x + 7.5)/20) equal to ``lane`` (x/20,
        (x + 10)/20 and (x + 7.5)/20 are lane + 0.2, 0.7 and 0.575: far from a whole number, so
        rounding cannot move a floor), so only the other cars' are computed by the formulas,
        and only they can have a second stamp column.
        """
        W = self.width
        rows = np.divide(y, 10.0, out=self._row_start)  # y/10, the original's top row
        top = np.floor(rows, out=self._top_row)
        frac = np.subtract(rows, top, out=rows)  # see ROW_MARGIN
        if not (frac.min() >= ROW_MARGIN and frac.max() <= 1 - ROW_MARGIN):
            return None
        # Flat cell indices in integers (the rows are whole numbers: the conversion is exact).
        top_cells, safety = self._top_cell, self._safety_cell
        np.copyto(top_cells, top, casting="unsafe")
        top_cells *= W
        top_cells += self._base_int_col  # the start of each car's top row
        by_lane = lane is not None and tx is not None
        others = np.flatnonzero(x != tx) if by_lane else np.arange(x.size)
        if others.size:  # the columns x/20, (x + 10)/20, (x + 7.5)/20, flat, by the formulas
            columns = np.floor((x.take(others) + _COL_DX_T[:, 0]) / 20).astype(np.intp)
            columns += top_cells.reshape(-1)[others]
        if by_lane:
            top_cells += lane
            np.subtract(top_cells, 4 * W, out=safety)
        if others.size:
            top_cells.reshape(-1)[others] = columns[0]
            safety.reshape(-1)[others] = columns[2] - 4 * W
        tops, pair_maxima = self._tops, self.codes
        np.copyto(tops, self._top_template)
        tops, pair_maxima = tops.reshape(-1), pair_maxima.reshape(-1)
        # When two cars have the same top cell, numpy assigns in index order (road by road, car
        # by car): the later car's code stays, as its stamp would in the original.
        tops[top_cells] = self._car_codes
        if others.size:
            # The second columns' top cells: the largest code there wins. (Where two of them
            # coincide, the later one, written last, is the larger, and includes the other.)
            second = columns[1]
            tops[second] = np.maximum(tops[second], (others % N_CARS).astype(np.int8))
        # Maximum over each cell and the 3 above it (a row is W flat cells): first over pairs
        # of rows (into the old map's array), then over pairs of those (back into ``tops``,
        # which becomes the map). The first 3 rows of the array are padding and stay OFF_MAP.
        np.maximum(tops[W:], tops[:-W], out=pair_maxima[W:])
        np.maximum(pair_maxima[3 * W:], pair_maxima[W:-2 * W], out=tops[3 * W:])
        self.codes, self._tops = self._tops, self.codes
        self._codes_flat = tops
        # Which cars may have a car in their 4 cells ahead, before stamp resets the rows off the
        # road: there each cell is the maximum of the top cells at its row and the 3 above, so
        # the cells 4 and 1 rows above a car's top hold the largest code of the 7 top cells
        # above it, which covers all 4 cells. That is 2 reads a car instead of 4; a car code
        # (>= 0; OFF_MAP and EMPTY are below) among them makes the car one whose 4 cells the
        # safety system reads: the cars with a car in their 4 cells, and those whose cells reach
        # a car above or below the road (those cells are reset to OFF_MAP; the formula gives
        # them c = 2, as for the others).
        nearest = tops.take(safety)
        np.maximum(nearest, tops[3 * W:].take(safety), out=nearest)
        self._maybe_busy = np.flatnonzero(nearest >= 0)
        return safety

    def _stamp_samples(self, x, y) -> np.ndarray:
        """The stamps and the safety cells sample by sample, by the original's formulas.

        A car stamps the cells at x + (0, 10), y + (0, 5, ..., 30); the safety system reads
        column (x + 7.5)/20 at rows (y - 10*d)/10 for d = 1..4 (all floored).
        """
        W = self.width
        rows = np.floor((y[:, :, None] + _SAMPLE_DY) / 10)  # (road, car, sample)
        cols = np.floor((x[:, :, None] + _SAMPLE_DX) / 20)
        cells = (rows[:, :, :, None] * W + cols[:, :, None, :]
                 + self.base[:, None, None, None]).astype(np.intp)
        np.copyto(self.codes, self._template)
        codes = np.broadcast_to(np.arange(N_CARS, dtype=np.int8)[None, :, None, None],
                                cells.shape)
        # Later cars overwrite earlier ones, as in the original (numpy assigns in index order).
        self._codes_flat[cells] = codes
        safety_rows = np.floor((y[None] - self._safety_rows_t) / 10)  # (d, road, car)
        safety_col = np.floor((x + 7.5) / 20)
        self._safety_index[...] = safety_rows * W + safety_col + self._base_col
        return self._safety_index

    # ------------------------------------------------------------------------------------------
    # Step 4: the safety system
    # ------------------------------------------------------------------------------------------
    def safety_factors(self, cells, a: np.ndarray, c: np.ndarray) -> None:
        """The safety system, into ``c``: ``c = min(2, 0.5*(d-1), v/a)`` over the occupied cells
        d = 1..4 ahead (v < 100).

        ``cells``: what the last call of ``stamp`` returned (the cars ``_stamp_tops`` marked
        belong to it): the flat indices of those cells, (d, road, car), or, when they are the
        4 consecutive rows above each car's top, the index of the farthest one, (road, car).
        ``c`` must be C-contiguous.

        The minimum over d spreads a NaN from 0/0 as the original's Math.min does. On many
        roads most cars see 4 empty cells (c = 2), so the formula is evaluated only for the
        cars with at least one car code among them (after ``_stamp_tops``, only the cars it
        marked, ``_maybe_busy``: see there); on a few
        roads, where each numpy call costs more than its arithmetic, for every car at once.
        """
        if cells.ndim == 2 and self._maybe_busy is not None:  # (many roads: _stamp_tops)
            busy = self._maybe_busy
            # d = 1..4 are 4 - d rows below the farthest cell
            codes = self._codes_flat.take(cells.reshape(-1)[busy] + self._rows_below_t[:, 0])
        else:
            if cells.ndim == 2:  # the cells 4 rows above the tops: d = 1..4 are 4 - d rows below
                cells = np.add(cells, self._rows_below_t, out=self._safety_index)
            codes = self._codes_flat.take(cells)  # (d, road, car)
            if self.n_roads < FEW_ROADS:
                v = self._values_flat.take(codes + self._car_value_base.reshape(c.shape))
                bound = v / a
                np.minimum(bound, _SAFETY_CAP_T[:, :, None], out=bound)
                bound[~(v < 100)] = 2.0  # empty (100) and off the road (NaN): no limit
                np.minimum.reduce(bound, axis=0, out=c)
                return
            # As unsigned bytes EMPTY (-1) and OFF_MAP (-2) are 255 and 254: "a car is there"
            # is "code < 20".
            nearest = np.minimum.reduce(codes.view(np.uint8), axis=0)
            busy = np.flatnonzero(nearest < N_CARS)
            # (take keeps the (d, car) layout C-ordered, so the minimum over d below is fast;
            # fancy indexing codes[:, busy] would return it transposed in memory.)
            codes = codes.reshape(4, -1).take(busy, axis=1)
        c = c.reshape(-1)  # a view, in (road, car) order
        c.fill(2.0)
        if busy.size:
            v = self._values_flat.take(np.add(codes, self._car_value_base[busy], dtype=np.intp))
            bound = v / a.reshape(-1)[busy]
            np.minimum(bound, _SAFETY_CAP_T, out=bound)
            np.copyto(bound, 2.0, where=~(v < 100))  # empty (100), off the road (NaN): no limit
            c[busy] = np.minimum.reduce(bound, axis=0)

    # ------------------------------------------------------------------------------------------
    # Step 6 and the readers
    # ------------------------------------------------------------------------------------------
    def stamp_ego_again(self, x0: np.ndarray, y0: np.ndarray, speed0: np.ndarray) -> None:
        """Step 6: the ego's cells (on the road) get its speed after the safety system."""
        W = self.width
        self.values[:, EGO_AGAIN + _SLOT] = speed0
        rows = np.floor((y0[:, None] + _SAMPLE_DY) / 10) * W
        cols = np.floor((x0[:, None] + _SAMPLE_DX) / 20) + self.base[:, None]
        flat = (rows[:, :, None] + cols[:, None, :]).astype(np.intp)
        inside = (rows >= 0) & (rows < PATCHES * W)  # never stamp the padding
        self._codes_flat[flat[inside]] = EGO_AGAIN

    def read(self, flat: np.ndarray) -> np.ndarray:
        """Map values (100 empty, a speed, NaN off the road) at flat cell indices whose first
        axis is the road."""
        codes = self._codes_flat[flat]
        shape = (-1,) + (1,) * (flat.ndim - 1)
        return self._values_flat[codes + self._value_base.reshape(shape)]

    def read_cells(self, roads: np.ndarray, flat: np.ndarray) -> np.ndarray:
        """Map values at flat cell indices (float) of the given roads (broadcast together)."""
        codes = self._codes_flat.take(flat.astype(np.intp))
        return self._values_flat.take(codes + self._value_base[roads])

    def column_free(self, road: int, x: float, y: float, a: float, s: float) -> bool:
        """The cell check of a lane change (``Simulation.try_lane_change``), for one car:
        whether every cell of column ``(x + 7.5)/20 + s`` at rows ``y/10 + f``, for f = -3a,
        -3a + 1, ... while f < 4, is free.

        In Python floats (the same doubles as numpy's), stopping at the first blocked cell:
        for the 20 or so random requests of a 500-road frame this costs less than a dozen
        numpy calls on (requests, 12) arrays. A cell is free when it holds ``EMPTY``: every
        other code's value is NaN or a speed ``c*a`` (at most 2 * 2.02), never >= 100.
        """
        codes, W = memoryview(self._codes_flat), self.width
        col = self._base_list[road] + math.floor((x + 7.5) / 20 + s)
        z, f = y / 10, -3 * a  # (y/10 is the same double at every step)
        while f < 4:
            if codes[col + W * math.floor(z + f)] != EMPTY:
                return False
            f += 1
        return True

    def road_values(self) -> np.ndarray:
        """Every road's map of values, shape (n_roads, 70 patches, 7 lanes): 100 empty, else
        the speed the car covering the cell was stamped with."""
        pr, pc = self.pad_rows, self.pad_cols
        codes = self.codes[:, pr:pr + PATCHES, pc:pc + LANES].astype(np.intp) + _SLOT
        return np.take_along_axis(self.values, codes.reshape(self.n_roads, -1),
                                  axis=1).reshape(codes.shape)


class LaneChangeDraws:
    """Step 4's random lane changes: the draws from ``v``, for every white car of every road.

    Rule: each white car, in car order, draws U from ``v``; if U > 0.99 + 0.004*c it draws U'
    and tries to change lanes, left (-1) if U' > 0.5 else right (+1).

    The draws are sequential in car order and a triggered car draws twice, so car j's draw is
    at position j + (number of triggered cars before j). Most roads trigger nobody in a frame:
    their draws are one block of one per white car, drawn for all roads at once. On a road
    where one does, the draws up to its first triggered car are that block's; from there on
    they are redone one by one in Python integers, as ``exact.py`` does (a few roads a frame).
    """

    def __init__(self, n_roads: int, n_white: int):
        self.n_white = n_white
        self._draws = np.empty((n_roads, n_white), dtype=np.int64)
        self._scratch = np.empty((n_roads, n_white), dtype=np.int64)

    def __call__(self, v: np.ndarray, c_white: np.ndarray):
        """``v``: the roads' stream states; ``c_white``: the white cars' safety factors,
        (n_roads, n_white). Returns the new states of ``v`` and the lane-change attempts:
        (roads, white car j, direction -1 / +1), in road and car order."""
        nw = self.n_white
        states = rng.next_states(v, nw, out=self._draws, scratch=self._scratch)
        v_next = states[:, -1].copy()
        none = np.empty(0, dtype=np.intp)
        # Only a draw above LANE_CHANGE_STATE (U about 0.985) can pass a threshold
        # 0.99 + 0.004*c >= 0.99 (c >= 0 up to a rounding error: a white car's gas is positive).
        # On a few roads that is rare: then one maximum says there is nothing to do (on many
        # roads some draw is above it in almost every frame: the maximum would be wasted).
        if len(v) < FEW_ROADS and states.max() <= LANE_CHANGE_STATE:
            return v_next, none, none, none
        maybe = np.flatnonzero(states > LANE_CHANGE_STATE)
        roads, j = np.divmod(maybe, nw)
        threshold = 0.99 + 0.004 * c_white[roads, j]
        first = maybe[rng.to_uniform(states.reshape(-1)[maybe]) > threshold]
        if not first.size:
            return v_next, none, none, none
        # The first triggered car of each road (``first`` is in road-major order; for the 20 or
        # so of a 500-road frame, skipping a road's later ones in Python costs less than numpy).
        out_roads, out_cars, out_dirs = [], [], []
        multiplier, modulus, uniform = rng.MULTIPLIER, rng.MODULUS, rng.uniform
        flat_states, last_road = states.reshape(-1), -1
        for k in first.tolist():
            road, j0 = divmod(k, nw)
            if road == last_road:
                continue
            last_road = road
            state = int(flat_states[k])
            c_road = c_white[road]  # (read only for the rare draws above LANE_CHANGE_STATE)
            car = j0
            while True:  # car ``car`` has triggered with the draw ``state``
                state = state * multiplier % modulus
                out_roads.append(road)
                out_cars.append(car)
                out_dirs.append(-1 if uniform(state) > 0.5 else 1)
                car += 1
                while car < nw:
                    state = state * multiplier % modulus
                    if state > LANE_CHANGE_STATE and uniform(state) > 0.99 + 0.004 * c_road[car]:
                        break
                    car += 1
                else:
                    break
            v_next[road] = state
        return (v_next, np.array(out_roads, dtype=np.intp), np.array(out_cars, dtype=np.intp),
                np.array(out_dirs))
