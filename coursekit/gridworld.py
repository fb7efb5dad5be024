"""Grid worlds: MDPs drawn as ASCII maps, the textbook presets, and a Gymnasium env.

Layout characters
-----------------
``.`` free cell, ``#`` wall, ``S`` start (a free cell), ``C`` cliff (Sutton & Barto Example 6.6:
stepping onto it pays ``cliff_reward`` and sends the agent back to ``S``), and one character per
terminal kind, mapped to its reward by ``terminals`` (default ``{"+": 1.0, "-": -1.0}``).

Conventions
-----------
* States are the non-wall cells, numbered row by row from the top-left: row 0 is the top row.
* Actions are ``0 = up, 1 = right, 2 = down, 3 = left`` (clockwise from north), see ``ACTIONS``.
* ``noise`` is the probability of slipping, split equally between the two directions
  perpendicular to the intended one: noise 0.2 means 80 % intended, 10 % to each side. A move
  into a wall or off the grid leaves the agent where it is.
* ``step_reward`` is paid for every move from a non-terminal cell.
* Terminals, by default in the AIMA / Berkeley CS188 convention (``exit_action=True``): in a
  terminal cell every action is the "exit" that pays the terminal's reward and ends the episode.
  So a terminal cell's value is exactly its reward and the other values are AIMA's utilities,
  for any discount. With ``exit_action=False`` (Gymnasium's toy-text convention, used by
  ``frozen_lake`` and ``cliff_walking``) the terminal's reward is paid on entering it and the
  episode ends there, so a terminal's value is 0.
"""

from __future__ import annotations

import textwrap
from numbers import Real
from typing import Mapping, Sequence

import gymnasium as gym
import numpy as np

from coursekit import checking
from coursekit.mdp import SuccessorTransitions, TabularMDP

__all__ = [
    "ACTIONS", "ARROWS", "UP", "RIGHT", "DOWN", "LEFT",
    "GridWorld", "GridWorldEnv", "follow_policy",
    "random_gridworld", "robot_in_a_room", "bridge_grid", "discount_grid", "cliff_grid", "cliff_walking", "frozen_lake",
    "dyna_maze",
]

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
ACTIONS = ("up", "right", "down", "left")
ARROWS = ("↑", "→", "↓", "←")
_DELTAS = np.array([(-1, 0), (0, 1), (1, 0), (0, -1)])  # (d_row, d_col) per action
_RESERVED = {".", "#", "S", "C"}


class FactoredTransitions(SuccessorTransitions):
    """Grid dynamics in factored form: ``P[a, s, moves[s, d]] += weights[a, d]``.

    A grid world has only four possible successors per cell, one per direction ``d``, and the
    chance of moving in direction ``d`` depends only on the action (``weights``, shape (A, 4)),
    so ``P @ V`` is four gathers and one small matrix product: O(S) time and memory.
    """

    def __init__(self, moves: np.ndarray, weights: np.ndarray):
        self.moves = np.asarray(moves, dtype=np.int64)  # (S, D), S means "episode ends"
        self.weights = np.asarray(weights, dtype=np.float64)  # (A, D)
        A, (S, D) = self.weights.shape[0], self.moves.shape
        super().__init__(np.broadcast_to(self.moves, (A, S, D)),
                         np.broadcast_to(self.weights[:, None, :], (A, S, D)))
        self._moves_T = np.ascontiguousarray(self.moves.T)  # (D, S): contiguous gathers

    def __matmul__(self, V):
        V_end = np.append(np.asarray(V, dtype=np.float64), 0.0)
        return self.weights @ V_end[self._moves_T]  # (A, D) @ (D, S) -> (A, S)


def _parse_layout(layout) -> list[str]:
    if isinstance(layout, str):
        rows = [line.strip() for line in textwrap.dedent(layout).splitlines()]
        rows = [row for row in rows if row]
    elif isinstance(layout, Sequence) and all(isinstance(row, str) for row in layout):
        rows = list(layout)
    else:
        raise TypeError(
            "layout must be a multi-line string or a list of row strings, "
            f"got {type(layout).__name__}"
        )
    if not rows or not rows[0]:
        raise ValueError("layout is empty: expected at least one row of cells such as 'S..+'")
    for i, row in enumerate(rows):
        if len(row) != len(rows[0]):
            raise ValueError(
                f"ragged layout: row {i} has {len(row)} cells but row 0 has {len(rows[0])}; "
                "every row must have the same length"
            )
    return rows


def _check_number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(value):
        raise TypeError(f"{name} must be a finite number, got {value!r}")
    return float(value)


class GridWorld(TabularMDP):
    """A grid-world MDP built from an ASCII layout (see the module docstring for the rules).

    >>> world = GridWorld('''
    ...     ...+
    ...     .#.-
    ...     S...''', step_reward=-0.04, noise=0.2)
    >>> world.n_states, world.n_actions, world.P.shape, world.R.shape
    (11, 4, (4, 11, 11), (11, 4))

    Besides the :class:`~coursekit.mdp.TabularMDP` arrays (``P``, ``R``, ``terminal``, ``start``)
    it knows its geometry: ``shape``, ``cells`` (the (row, col) of every state), ``state_index``,
    ``cell`` and ``to_grid``.
    """

    def __init__(
        self,
        layout: str | Sequence[str],
        step_reward: float = 0.0,
        noise: float = 0.0,
        terminals: Mapping[str, float] | None = None,
        exit_action: bool = True,
        cliff_reward: float = -100.0,
    ):
        rows = _parse_layout(layout)
        step_reward = _check_number("step_reward", step_reward)
        cliff_reward = _check_number("cliff_reward", cliff_reward)
        noise = _check_number("noise", noise)
        if not 0.0 <= noise <= 1.0:
            raise ValueError(f"noise must be a probability in [0, 1], got {noise}")
        terminals = {"+": 1.0, "-": -1.0} if terminals is None else dict(terminals)
        for char, reward in terminals.items():
            if not isinstance(char, str) or len(char) != 1 or char in _RESERVED:
                raise ValueError(
                    f"terminal keys must be single characters other than {sorted(_RESERVED)}, "
                    f"got {char!r}"
                )
            if isinstance(reward, bool) or not isinstance(reward, Real) or not np.isfinite(reward):
                raise TypeError(f"the reward of terminal {char!r} must be a finite number, "
                                f"got {reward!r}")
        known = _RESERVED | set(terminals)
        for r, row in enumerate(rows):
            for c, char in enumerate(row):
                if char not in known:
                    raise ValueError(
                        f"unknown character {char!r} at row {r}, column {c}; expected one of "
                        f"{''.join(sorted(known))} ('.' free, '#' wall, 'S' start, 'C' cliff, "
                        "terminals as given)"
                    )
        grid = np.array([list(row) for row in rows])
        starts = np.argwhere(grid == "S")
        if len(starts) != 1:
            raise ValueError(f"layout needs exactly one start cell 'S', found {len(starts)}")

        self.layout, self.shape = rows, grid.shape
        self.noise, self.step_reward, self.cliff_reward = noise, step_reward, cliff_reward
        self.terminal_rewards = {k: float(v) for k, v in terminals.items()}
        self.walls = grid == "#"
        self.cells = np.argwhere(~self.walls)  # (S, 2) row-major, the state numbering
        S = len(self.cells)
        self._index = np.full(self.shape, -1)
        self._index[tuple(self.cells.T)] = np.arange(S)
        chars = grid[tuple(self.cells.T)]
        terminal = np.isin(chars, list(terminals))
        cliff = chars == "C"
        start = int(self._index[tuple(starts[0])])
        term_reward = np.array([terminals.get(ch, 0.0) for ch in chars], dtype=np.float64)

        # moves[s, d]: the state reached by moving in direction d (walls and edges block).
        target = self.cells[:, None, :] + _DELTAS[None, :, :]  # (S, 4, 2)
        inside = ((target >= 0) & (target < self.shape)).all(-1)
        target = np.where(inside[..., None], target, self.cells[:, None, :])
        moves = self._index[target[..., 0], target[..., 1]]
        moves = np.where(moves < 0, np.arange(S)[:, None], moves)  # a wall: stay put
        move_reward = np.full((S, 4), step_reward)
        move_reward[cliff[moves]] = cliff_reward
        moves[cliff[moves]] = start
        if not exit_action:  # reward on entering a terminal
            move_reward += term_reward[moves]
        moves[terminal] = S  # nothing follows a terminal
        move_reward[terminal] = term_reward[terminal, None] if exit_action else 0.0

        weights = np.zeros((4, 4))
        for a in range(4):
            weights[a, a] += 1.0 - noise
            weights[a, (a + 1) % 4] += noise / 2
            weights[a, (a + 3) % 4] += noise / 2
        self.transitions_factored = FactoredTransitions(moves, weights)
        super().__init__(
            self.transitions_factored.next_states,
            self.transitions_factored.probs,
            np.broadcast_to(move_reward, (4, S, 4)),
            terminal,
            start=start,
            exit_action=exit_action,
            action_names=ACTIONS,
        )
        self.transitions = self.transitions_factored  # the fast P @ V

    # -- geometry ------------------------------------------------------------------------------
    def state_index(self, row: int, col: int) -> int:
        """The state number of cell (row, col); row 0 is the top row."""
        if not (0 <= row < self.shape[0] and 0 <= col < self.shape[1]):
            raise IndexError(f"cell ({row}, {col}) is outside the {self.shape} grid")
        s = int(self._index[row, col])
        if s < 0:
            raise IndexError(f"cell ({row}, {col}) is a wall, not a state")
        return s

    def cell(self, state: int) -> tuple[int, int]:
        """The (row, col) of a state."""
        row, col = self.cells[state]
        return int(row), int(col)

    def to_grid(self, values) -> np.ndarray:
        """Per-state values (S,) as a 2-D array in the layout's orientation, NaN on walls."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (self.n_states,):
            raise ValueError(f"expected one value per state, shape ({self.n_states},), "
                             f"got {values.shape}")
        grid = np.full(self.shape, np.nan)
        grid[tuple(self.cells.T)] = values
        return grid

    def char(self, state: int) -> str:
        """The layout character of a state."""
        row, col = self.cell(state)
        return self.layout[row][col]

    def policy_to_text(self, policy) -> str:
        """A policy as arrows in the layout (terminals show their character, walls '#')."""
        policy = np.asarray(policy)
        lines = []
        for r, row in enumerate(self.layout):
            out = []
            for c, ch in enumerate(row):
                if ch in "#C" or ch in self.terminal_rewards:
                    out.append(ch)
                else:
                    out.append(ARROWS[int(policy[self._index[r, c]])])
            lines.append(" ".join(out))
        return "\n".join(lines)

    def __repr__(self):
        return (f"GridWorld({self.shape[0]}x{self.shape[1]}, states={self.n_states}, "
                f"step_reward={self.step_reward}, noise={self.noise})")


# ----------------------------------------------------------------------------------------------
# Presets
# ----------------------------------------------------------------------------------------------
def follow_policy(world: GridWorld, policy, max_steps: int = 100):
    """The cells visited from the start when every move goes where ``policy`` intends (no
    slips: walls block, the cliff sends back to the start), up to ``max_steps`` moves.

    Returns ``(cells, end)``: the (row, col) cells from the start on, and the character of the
    terminal the walk ends in (``"G"``, an exit such as ``"a"``), or ``None`` if it is still
    walking after ``max_steps`` moves.
    """
    moves = world.transitions_factored.moves  # (S, 4): the intended successor of each action
    s, cells = world.start, [world.cell(world.start)]
    for _ in range(max_steps):
        if world.terminal[s]:
            return cells, world.char(s)
        s = int(moves[s, policy[s]])
        cells.append(world.cell(s))
    return cells, (world.char(s) if world.terminal[s] else None)


def _gridworld_data(world: GridWorld) -> dict:
    return {"layout": world.layout, "step_reward": world.step_reward, "noise": world.noise,
            "terminals": world.terminal_rewards, "exit_action": world.exit_action}


# A grid world crosses between a student's kernel and the grader as its layout and settings.
checking.register_codec(GridWorld, "gridworld", _gridworld_data,
                        lambda data: GridWorld(**data))


def robot_in_a_room(step_reward: float = -0.04, noise: float = 0.2) -> GridWorld:
    """The 4x3 world of Russell & Norvig, AIMA 3rd ed., Figure 17.1 (the "robot in a room").

    Start bottom-left, +1 top-right, -1 below it, one wall. With gamma = 1 and the defaults the
    utilities are those of AIMA Figure 17.3 and the policy that of Figure 17.2(a).
    """
    return GridWorld(["...+", ".#.-", "S..."], step_reward=step_reward, noise=noise)


def bridge_grid(step_reward: float = 0.0, noise: float = 0.2) -> GridWorld:
    """Berkeley CS188 Project 3 ``BridgeGrid`` (use gamma 0.9): a narrow bridge between a +1
    exit (left) and a +10 exit (right) with -100 chasms on both sides."""
    return GridWorld(["#xxxxx#", "aS....b", "#xxxxx#"], step_reward=step_reward, noise=noise,
                     terminals={"a": 1.0, "b": 10.0, "x": -100.0})


def discount_grid(step_reward: float = 0.0, noise: float = 0.2) -> GridWorld:
    """Berkeley CS188 Project 3 ``DiscountGrid``: a close +1 exit and a distant +10 exit, with a
    row of -10 cliff exits along the bottom (the "risky path" questions)."""
    return GridWorld([".....", ".#...", ".#a#b", "S....", "xxxxx"], step_reward=step_reward,
                     noise=noise, terminals={"a": 1.0, "b": 10.0, "x": -10.0})


def cliff_grid(step_reward: float = 0.0, noise: float = 0.2) -> GridWorld:
    """Berkeley CS188 Project 3 ``CliffGrid``: exits +8 (left) and +10 (right) above a -100 cliff."""
    return GridWorld([".....", "aS..b", "xxxxx"], step_reward=step_reward, noise=noise,
                     terminals={"a": 8.0, "b": 10.0, "x": -100.0})


def cliff_walking(step_reward: float = -1.0) -> GridWorld:
    """Sutton & Barto (2nd ed.) Example 6.6, the same MDP as Gymnasium's ``CliffWalking-v1``.

    4x12, deterministic; -1 per step, -100 and back to the start for stepping onto the cliff,
    the episode ends on entering the goal ``G`` (reward on entry, ``exit_action=False``). The
    cliff cells are states (unreachable), so state numbers equal Gymnasium's.
    """
    return GridWorld(["............", "............", "............", "SCCCCCCCCCCG"],
                     step_reward=step_reward, noise=0.0, terminals={"G": 0.0},
                     exit_action=False)


_FROZEN_LAKES = {
    "4x4": ["SFFF", "FHFH", "FFFH", "HFFG"],
    "8x8": ["SFFFFFFF", "FFFFFFFF", "FFFHFFFF", "FFFFFHFF",
            "FFFHFFFF", "FHHFFFHF", "FHFFHFHF", "FFFHFFFG"],
}


def frozen_lake(map_name: str = "4x4", slippery: bool = True) -> GridWorld:
    """Gymnasium's ``FrozenLake-v1`` (maps "4x4" and "8x8") as a grid world.

    Holes ``H`` and the goal ``G`` end the episode; reaching the goal pays 1 on entry. Slippery
    ice moves the agent in the intended direction or either perpendicular one with 1/3 each
    (noise 2/3). Note that Gymnasium orders the actions left, down, right, up; ours are up,
    right, down, left, so ``gym_action = 3 - our_action``.
    """
    if map_name not in _FROZEN_LAKES:
        raise ValueError(f"map_name must be one of {sorted(_FROZEN_LAKES)}, got {map_name!r}")
    rows = [row.replace("F", ".") for row in _FROZEN_LAKES[map_name]]
    return GridWorld(rows, step_reward=0.0, noise=2 / 3 if slippery else 0.0,
                     terminals={"H": 0.0, "G": 1.0}, exit_action=False)


def dyna_maze(step_reward: float = 0.0, noise: float = 0.0) -> GridWorld:
    """The maze of Sutton & Barto (2nd ed.) Example 8.1 (Figure 8.2): 6x9 cells, 7 walls, start
    ``S`` on the left, goal ``G`` top right (its exit pays 1); use gamma 0.95. V*(S) = 0.95^14 (14 moves to G, then its exit)."""
    return GridWorld([".......#G", "..#....#.", "S.#....#.", "..#......", ".....#...",
                      "........."], step_reward=step_reward, noise=noise, terminals={"G": 1.0})


def random_gridworld(rng: np.random.Generator | int, shape=(4, 5), wall_fraction: float = 0.15,
                     n_terminals: int = 2, step_reward=None, noise=None) -> GridWorld:
    """A random grid world, for hidden checks and benchmarks (reproducible from ``rng``).

    Walls cover about ``wall_fraction`` of the cells; ``n_terminals`` terminals marked 'a', 'b',
    ... ('a' pays a reward in [0.5, 2], the others one in [-2, -0.5]); step reward and noise
    are drawn at random unless given.
    """
    rng = np.random.default_rng(rng)
    rows, cols = shape
    if rows * cols < n_terminals + 1:
        raise ValueError(f"a {rows}x{cols} grid has no room for {n_terminals} terminals and a start")
    grid = np.where(rng.random(shape) < wall_fraction, "#", ".")
    cells = rng.permutation(rows * cols)[: n_terminals + 1]
    grid.flat[cells[0]] = "S"
    marks = [chr(ord("a") + i) for i in range(n_terminals)]
    rewards = {}
    for mark, cell in zip(marks, cells[1:]):
        grid.flat[cell] = mark
        rewards[mark] = float(np.round(rng.uniform(0.5, 2.0) * (1 if mark == "a" else -1), 3))
    return GridWorld(["".join(row) for row in grid],
                     step_reward=float(np.round(rng.uniform(-0.5, 0.0), 3)) if step_reward is None
                     else step_reward,
                     noise=float(np.round(rng.uniform(0.0, 0.4), 3)) if noise is None else noise,
                     terminals=rewards)


# ----------------------------------------------------------------------------------------------
# Gymnasium env
# ----------------------------------------------------------------------------------------------
_COLOURS = {"free": (235, 235, 235), "wall": (60, 60, 60), "cliff": (140, 90, 60),
            "good": (90, 190, 110), "bad": (210, 80, 80), "zero": (170, 170, 200),
            "start": (200, 220, 250), "agent": (30, 90, 220)}


class GridWorldEnv(gym.Env):
    """A :class:`GridWorld` (or any :class:`~coursekit.mdp.TabularMDP`) as a Gymnasium env.

    ## Description
    The agent walks the grid of ``world`` (default: AIMA's 4x3 robot in a room, Figure 17.1,
    ``robot_in_a_room()``), slipping sideways with the world's ``noise``. Learning from this
    env converges to the values that planning on ``world`` computes: every outcome is drawn
    exactly as the MDP's ``P`` and ``R`` describe.

    ## Action Space
    ``Discrete(A)``: for a grid world ``0 = up, 1 = right, 2 = down, 3 = left`` (``ACTIONS``).

    ## Observation Space
    ``Discrete(S)``: the state index, the non-wall cells numbered row by row from the top-left
    (``world.cell(s)`` is its (row, col)).

    ## Rewards
    The MDP's ``R``: ``step_reward`` for a move, ``cliff_reward`` for stepping on a cliff, a
    terminal's reward on its exit action (AIMA/Berkeley convention, ``exit_action=True``) or on
    entering it (Gymnasium's convention).

    ## Starting State
    The world's start cell ``S`` (``world.start``), always.

    ## Episode End
    Terminated after the exit action in a terminal, or on entering a terminal when the world
    has no exit action. Truncated after ``max_steps`` steps when given;
    ``gymnasium.make("coursekit/GridWorld-v0")`` truncates after 100 steps (argument
    ``max_episode_steps``). ``info["prob"]`` is the probability of the outcome that happened.

    ## Arguments
    ``world``: a ``GridWorld`` or ``TabularMDP`` (default ``robot_in_a_room()``);
    ``render_mode``: None, ``"ansi"`` (the map as text, ``A`` the agent) or ``"rgb_array"``;
    ``max_steps``: truncate after that many steps (default None); ``cell_pixels``: the size of a
    cell in ``rgb_array`` pictures (default 32)::

        gymnasium.make("coursekit/GridWorld-v0", world=cliff_walking(), max_episode_steps=500)

    ## Version History
    * v0: the first version (registered on ``import coursekit``, 100-step limit).
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, world: TabularMDP | None = None, render_mode: str | None = None,
                 max_steps: int | None = None, cell_pixels: int = 32):
        self.world = robot_in_a_room() if world is None else world
        if not isinstance(self.world, TabularMDP):
            raise TypeError(f"world must be a GridWorld or TabularMDP, got {type(world).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        if max_steps is not None and max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer or None, got {max_steps}")
        self.render_mode, self.max_steps, self.cell_pixels = render_mode, max_steps, cell_pixels
        self.observation_space = gym.spaces.Discrete(self.world.n_states)
        self.action_space = gym.spaces.Discrete(self.world.n_actions)
        self.state = self.world.start
        self.steps = 0
        self._done = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.state, self.steps, self._done = self.world.start, 0, False
        return int(self.state), {"prob": 1.0}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..{self.world.n_actions - 1}, "
                             f"got {action!r}")
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        probs, nexts, rewards = self.world.outcomes(self.state, int(action))
        k = int(self.np_random.choice(len(probs), p=probs / probs.sum()))
        s2, reward = int(nexts[k]), float(rewards[k])
        terminated = s2 == self.world.n_states  # acted in a terminal: the episode is over
        if terminated:
            s2 = self.state
        elif not self.world.exit_action and self.world.terminal[s2]:
            terminated = True
        self.state = s2
        self.steps += 1
        truncated = self.max_steps is not None and self.steps >= self.max_steps and not terminated
        self._done = terminated or truncated
        return int(s2), reward, bool(terminated), bool(truncated), {"prob": float(probs[k])}

    def render(self):
        if self.render_mode == "ansi":
            return self._render_text()
        if self.render_mode == "rgb_array":
            return self._render_rgb()
        return None

    def _render_text(self) -> str:
        world = self.world
        if not isinstance(world, GridWorld):
            return f"state {self.state}"
        rows = [list(row) for row in world.layout]
        r, c = world.cell(self.state)
        rows[r][c] = "A"
        return "\n".join("".join(row) for row in rows) + "\n"

    def _render_rgb(self) -> np.ndarray:
        world, px = self.world, self.cell_pixels
        if not isinstance(world, GridWorld):
            raise NotImplementedError("rgb_array rendering needs a GridWorld")
        colour = np.zeros(world.shape + (3,), dtype=np.uint8)
        for r, row in enumerate(world.layout):
            for c, ch in enumerate(row):
                if ch in world.terminal_rewards:
                    v = world.terminal_rewards[ch]
                    key = "good" if v > 0 else "bad" if v < 0 else "zero"
                else:
                    key = {"#": "wall", "C": "cliff", "S": "start"}.get(ch, "free")
                colour[r, c] = _COLOURS[key]
        image = np.repeat(np.repeat(colour, px, axis=0), px, axis=1)
        image[::px, :] = image[:, ::px] = 255  # grid lines
        r, c = world.cell(self.state)
        m = px // 4
        image[r * px + m:(r + 1) * px - m, c * px + m:(c + 1) * px - m] = _COLOURS["agent"]
        return image

