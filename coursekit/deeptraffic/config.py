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

__all__ = [
    "ACTIONS",
    "FRAMES_PER_DECISION",
    "LANES",
    "LANE_WIDTH",
    "MAX_OTHER_AGENTS",
    "N_ACTIONS",
    "N_CARS",
    "PASS_MARK",
    "PATCHES",
    "PATCH_LENGTH",
    "DeepTrafficConfig",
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

# Upper limits that keep the learning input on a sensible part of the road. The road has 7 lanes
# (so 6 lanes to a side see all of it) and 70 patches.
MAX_LANES_SIDE = LANES - 1
MAX_PATCHES = PATCHES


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
