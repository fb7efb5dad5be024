"""Constants of the DeepTraffic road and the student-configurable parameters.

Conventions (the original's, MIT 6.S094 DeepTraffic, 2018 site code)
-------------------------------------------------------------------
* The road is 7 lanes x 70 patches. A lane is 20 px wide, a patch 10 px long: the map is
  140 x 700 px. Cell (lane, patch) covers x in [20*lane, 20*lane + 20), y in
  [10*patch, 10*patch + 10). y grows downward and cars drive "up", toward smaller y.
* 20 cars. Car 0 is the ego car, cars 1..other_agents are extra red cars driven by the same
  policy, the rest are white traffic.
* A car's speed is ``c * a`` px per frame (gas ``a`` in [0, 2] times safety factor ``c`` in
  [0, 2]); in mph it is ``20 * c * a``.
* Actions: 0 no action, 1 accelerate, 2 decelerate, 3 lane change left, 4 lane change right.

``DeepTrafficConfig`` holds the original's ``lanesSide``, ``patchesAhead``, ``patchesBehind``
and ``otherAgents``; the learning input has ``(2*lanes_side + 1) * (patches_ahead +
patches_behind)`` values.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral

import numpy as np

from coursekit.deeptraffic.rng import MODULUS

__all__ = [
    "ACTIONS",
    "EGO_BLOCK_PATCH",
    "EGO_GAS",
    "EGO_X",
    "EGO_Y",
    "FRAMES_PER_DECISION",
    "INITIAL_SAFETY",
    "LANES",
    "LANE_CHANGE_AHEAD_PER_GAS",
    "LANE_CHANGE_BEHIND",
    "LANE_CHANGE_STATE",
    "LANE_WIDTH",
    "LATERAL_STEP",
    "LOAD_DRAWS",
    "MAX_OTHER_AGENTS",
    "NAN_POSITION_ERROR",
    "N_ACTIONS",
    "N_CARS",
    "PASS_MARK",
    "PATCHES",
    "PATCH_LENGTH",
    "RED_GAS",
    "ROW_MARGIN",
    "SAFETY_CAP",
    "SAFETY_DX",
    "SAFETY_DY",
    "SAMPLE_DX",
    "SAMPLE_DY",
    "SPAWN_BLOCK",
    "SPAWN_BOTTOM",
    "SPAWN_TOP",
    "DeepTrafficConfig",
    "check_actions",
]

LANES = 7
PATCHES = 70
N_CARS = 20
LANE_WIDTH = 20  # px
PATCH_LENGTH = 10  # px
FRAMES_PER_DECISION = 30  # the ego decides on frames G with G mod 30 == 0
N_ACTIONS = 5
ACTIONS = ("no action", "accelerate", "decelerate", "lane change left", "lane change right")
MAX_OTHER_AGENTS = 9  # the original allows 0..9 after loading
PASS_MARK = 65.0  # mph: the course's requirement for a trained net

# Each of the 20 car constructors draws two uniforms (a lane, a gas): a run starts from these
# 40 draws (``Simulation.reset``'s constructor_draws; loading the game draws them from v).
LOAD_DRAWS = 2 * N_CARS

# The cars (the rules that use these are in ``exact.py``, the game on one road, and ``sim.py``).
EGO_Y = 525.0  # the ego's starting top edge; the scroll keeps it near there
EGO_X = 64.0  # 20*3 + 4: lane 3
LATERAL_STEP = 20 / 30  # px per frame while changing lanes: a lane change takes 30 frames
RED_GAS = 1.7  # extra red cars start at 68 mph
EGO_GAS = 2.0  # the ego starts at 80 mph
INITIAL_SAFETY = 1.0  # a new car's c (the constructor sets 1; the safety system sets 2 when free)
SPAWN_TOP, SPAWN_BOTTOM = -34.0, 734.0  # where a car that left the map comes back
SPAWN_BLOCK = range(-4, 12)  # patches around a placed car where no other car may start
EGO_BLOCK_PATCH = int(EGO_Y // 10 + 4)  # 56: the ego's block is around this patch
# A car covers the cells hit by these sample points (px from its top-left corner).
SAMPLE_DX = (0.0, 10.0)
SAMPLE_DY = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
SAFETY_DY = (10.0, 20.0, 30.0, 40.0)  # the safety system looks 1..4 patches ahead
SAFETY_CAP = (0.0, 0.5, 1.0, 1.5)  # 0.5*(d-1): stop with a car 1 patch ahead
# The safety system reads the column floor((x + SAFETY_DX) / 20), rows floor((y - dy) / 10)
# for dy in SAFETY_DY. A lane change in direction s (-1 left, +1 right) needs free the cells of
# column floor((x + SAFETY_DX) / 20 + s) at rows floor(y/10 + f), f = -3a, -3a + 1, ... while
# f < 4: from 3a patches ahead of the car's top (more the faster it goes) to its back.
SAFETY_DX = 7.5
LANE_CHANGE_AHEAD_PER_GAS = 3.0
LANE_CHANGE_BEHIND = 4.0

# Shortcuts both engines take, chosen so that they change no number:
# A car's 7 stamp samples y + 0, 5, ..., 30 cover exactly the 4 rows floor(y/10) .. + 3 when
# y/10 is at least this far from a whole number. Rounding moves y + dy (|y + dy| < 810) by at
# most 1e-13 and the division by 10 adds 1e-14, so a margin of 1e-9 leaves every shifted
# sample's floor equal to floor(y/10) + dy/10.
ROW_MARGIN = 1e-9
# Below this Park-Miller state a draw U = (state - 1)/(2**31 - 2) is < 0.985 < 0.99, so it
# cannot trigger a random lane change (whose threshold is 0.99 + 0.004*c, c >= 0).
LANE_CHANGE_STATE = int(0.985 * (MODULUS - 1))
NAN_POSITION_ERROR = ("a car's position became NaN: its gas reached exactly 0 behind a stopped "
                      "car, and the safety factor 0/0 is NaN (the original game breaks down "
                      "there too)")

# Upper limits that keep the learning input on a sensible part of the road. The road has 7 lanes
# (so 6 lanes to a side see all of it) and 70 patches.
MAX_LANES_SIDE = LANES - 1
MAX_PATCHES = PATCHES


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


def _check_int(name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an integer in {low}..{high}, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"{name} must be an integer in {low}..{high}, got {value}")
    return int(value)


@dataclass(frozen=True)
class DeepTrafficConfig:
    """The game parameters a student sets (defaults: the course's default network).

    lanes_side, patches_ahead, patches_behind: the learning input's cut-out of the map, lanes to
    each side of the car and patches ahead of / behind its top edge (original: ``lanesSide``,
    ``patchesAhead``, ``patchesBehind``). other_agents: extra red cars 0..9 (``otherAgents``).
    """

    lanes_side: int = 1
    patches_ahead: int = 10
    patches_behind: int = 0
    other_agents: int = 0

    def __post_init__(self):
        object.__setattr__(self, "lanes_side",
                           _check_int("lanes_side", self.lanes_side, 0, MAX_LANES_SIDE))
        object.__setattr__(self, "patches_ahead",
                           _check_int("patches_ahead", self.patches_ahead, 0, MAX_PATCHES))
        object.__setattr__(self, "patches_behind",
                           _check_int("patches_behind", self.patches_behind, 0, MAX_PATCHES))
        object.__setattr__(self, "other_agents",
                           _check_int("other_agents", self.other_agents, 0, MAX_OTHER_AGENTS))
        if self.patches_ahead + self.patches_behind < 1:
            raise ValueError("patches_ahead + patches_behind must be at least 1 (the learning "
                             "input would be empty), got 0 + 0")

    @property
    def n_inputs(self) -> int:
        """Length of one learning input: (2*lanes_side + 1) * (patches_ahead + patches_behind)."""
        return (2 * self.lanes_side + 1) * (self.patches_ahead + self.patches_behind)

    @property
    def n_agents(self) -> int:
        """Red cars driven by the policy: the ego plus the other agents."""
        return 1 + self.other_agents
