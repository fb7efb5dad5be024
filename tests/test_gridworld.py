"""Grid worlds: layouts, dynamics, presets, Gymnasium interop and bad input."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from coursekit.gridworld import (
    LEFT, RIGHT, UP, GridWorld, GridWorldEnv, bridge_grid, cliff_grid, cliff_walking,
    discount_grid, frozen_lake, robot_in_a_room,
)
from coursekit.mdp import SuccessorTransitions, from_gymnasium

PRESETS = [robot_in_a_room, bridge_grid, discount_grid, cliff_grid, cliff_walking,
           lambda: frozen_lake("4x4"), lambda: frozen_lake("8x8")]


def test_robot_in_a_room_arrays():
    world = robot_in_a_room()
    assert (world.n_states, world.n_actions) == (11, 4)
    assert world.P.shape == (4, 11, 11) and isinstance(world.P, np.ndarray)
    assert world.R.shape == (11, 4)
    assert world.cell(world.start) == (2, 0)
    assert world.terminal.sum() == 2
    # rows of non-terminals are distributions, terminal rows are empty
    sums = world.P.sum(axis=2)
    np.testing.assert_allclose(sums[:, ~world.terminal], 1.0)
    np.testing.assert_allclose(sums[:, world.terminal], 0.0)


def test_noise_splits_between_perpendicular_directions():
    world = robot_in_a_room(noise=0.2)
    s = world.state_index(2, 1)  # bottom row, between start and (2, 2); wall above
    up = world.P[UP, s]
    assert up[s] == pytest.approx(0.8)  # the wall above: stays put
    assert up[world.state_index(2, 0)] == pytest.approx(0.1)
    assert up[world.state_index(2, 2)] == pytest.approx(0.1)
    right = world.P[RIGHT, s]
    assert right[world.state_index(2, 2)] == pytest.approx(0.8)
    assert right[s] == pytest.approx(0.2)  # both perpendicular moves are blocked (wall, edge)


def test_rewards_follow_the_exit_convention():
    world = robot_in_a_room(step_reward=-0.04)
    plus, minus = world.state_index(0, 3), world.state_index(1, 3)
    np.testing.assert_allclose(world.R[plus], 1.0)
    np.testing.assert_allclose(world.R[minus], -1.0)
    np.testing.assert_allclose(world.R[~world.terminal], -0.04)


def test_state_helpers_and_to_grid():
    world = robot_in_a_room()
    for s in range(world.n_states):
        assert world.state_index(*world.cell(s)) == s
    grid = world.to_grid(np.arange(world.n_states, dtype=float))
    assert grid.shape == (3, 4) and np.isnan(grid[1, 1])
    assert grid[0, 0] == 0 and grid[2, 3] == 10
    with pytest.raises(IndexError, match="wall"):
        world.state_index(1, 1)
    with pytest.raises(ValueError, match="one value per state"):
        world.to_grid(np.zeros(3))


def test_large_world_keeps_successor_lists():
    rows = ["S" + "." * 99] + ["." * 100] * 98 + ["." * 99 + "+"]
    world = GridWorld(rows, step_reward=-0.04, noise=0.2)
    assert world.n_states == 10_000
    assert isinstance(world.P, SuccessorTransitions) and world.P.shape == (4, 10_000, 10_000)
    row = world.P[UP, world.start]
    assert row.shape == (10_000,) and row.sum() == pytest.approx(1.0)
    V = np.random.default_rng(0).normal(size=world.n_states)
    small = GridWorld(["S..", "...", "..+"], noise=0.2)
    Vs = V[: small.n_states]
    np.testing.assert_allclose(small.transitions @ Vs, small.P @ Vs)


def test_cliff_walking_matches_gymnasium():
    ours = cliff_walking()
    theirs = from_gymnasium(gymnasium.make("CliffWalking-v1"))
    assert ours.n_states == theirs.n_states == 48  # gym numbers the cliff cells too
    live = ~ours.terminal
    np.testing.assert_array_equal(ours.terminal, theirs.terminal)
    np.testing.assert_allclose(ours.P[:, live], theirs.P[:, live])
    np.testing.assert_allclose(ours.R[live], theirs.R[live])
    assert ours.start == theirs.start == 36


@pytest.mark.parametrize("name", ["4x4", "8x8"])
@pytest.mark.parametrize("slippery", [True, False])
def test_frozen_lake_matches_gymnasium(name, slippery):
    ours = frozen_lake(name, slippery=slippery)
    theirs = from_gymnasium(gymnasium.make("FrozenLake-v1", map_name=name, is_slippery=slippery))
    to_gym = [3, 2, 1, 0]  # our up, right, down, left are gym's 3, 2, 1, 0
    np.testing.assert_array_equal(ours.terminal, theirs.terminal)
    np.testing.assert_allclose(ours.P, theirs.P[to_gym])
    np.testing.assert_allclose(ours.R, theirs.R[:, to_gym])
    assert ours.start == theirs.start == 0


def test_from_gymnasium_adds_duplicate_transitions():
    # In slippery FrozenLake, "left" in the top-left corner lists staying put twice (1/3 each).
    mdp = from_gymnasium(gymnasium.make("FrozenLake-v1"))
    assert mdp.P[0, 0, 0] == pytest.approx(2 / 3)
    assert mdp.P[0, 0, 4] == pytest.approx(1 / 3)


def test_from_gymnasium_rejects_envs_without_a_model():
    with pytest.raises(TypeError, match="no transition dict P"):
        from_gymnasium(gymnasium.make("CartPole-v1"))


@pytest.mark.parametrize("make", PRESETS)
def test_presets_are_valid_mdps(make):
    world = make()
    assert world.P.shape == (4, world.n_states, world.n_states)
    assert world.R.shape == (world.n_states, 4)
    assert not world.terminal[world.start]


def test_env_checker_passes():
    for render_mode in (None, "ansi", "rgb_array"):
        env = gymnasium.make("coursekit/GridWorld-v0", world=robot_in_a_room(),
                             render_mode=render_mode)
        check_env(env.unwrapped, skip_render_check=False)
    check_env(GridWorldEnv(frozen_lake("4x4")))


def test_env_follows_the_mdp():
    env = GridWorldEnv(robot_in_a_room(noise=0.2))
    obs, info = env.reset(seed=3)
    assert obs == env.world.start
    # up from the start: 0.8 up, 0.1 stay (left edge), 0.1 right
    counts = np.zeros(env.world.n_states)
    for _ in range(4000):
        env.reset()
        s2, reward, terminated, truncated, _ = env.step(UP)
        counts[s2] += 1
        assert reward == pytest.approx(-0.04) and not terminated and not truncated
    freq = counts / counts.sum()
    np.testing.assert_allclose(freq, env.world.P[UP, env.world.start], atol=0.03)


def test_env_exit_action_and_entry_conventions():
    env = GridWorldEnv(GridWorld(["S+"], step_reward=-0.1))
    env.reset(seed=0)
    s, r, term, trunc, _ = env.step(RIGHT)
    assert (r, term) == (pytest.approx(-0.1), False)
    s, r, term, trunc, _ = env.step(LEFT)  # the exit action pays the terminal's reward
    assert (r, term) == (1.0, True)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(UP)
    env = GridWorldEnv(GridWorld(["S+"], step_reward=-0.1, exit_action=False))
    env.reset(seed=0)
    s, r, term, trunc, _ = env.step(RIGHT)
    assert (r, term) == (pytest.approx(0.9), True)


def test_env_is_reproducible_and_truncates():
    def rollout(seed):
        env = GridWorldEnv(robot_in_a_room(), max_steps=25)
        env.reset(seed=seed)
        out = []
        for t in range(25):
            s, r, term, trunc, _ = env.step(t % 4)
            out.append(s)
            if term or trunc:
                break
        return out, term, trunc
    assert rollout(7) == rollout(7)
    env = GridWorldEnv(GridWorld(["S.+"]), max_steps=2)
    env.reset(seed=0)
    env.step(LEFT)
    assert env.step(LEFT)[3] is True


def test_env_renders_text_and_rgb():
    env = GridWorldEnv(robot_in_a_room(), render_mode="ansi")
    env.reset(seed=0)
    assert env.render().splitlines()[2].startswith("A")
    env = GridWorldEnv(robot_in_a_room(), render_mode="rgb_array", cell_pixels=16)
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8


def test_env_rejects_bad_actions():
    env = GridWorldEnv(robot_in_a_room())
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be"):
        env.step(4)


@pytest.mark.parametrize("layout, kwargs, error, match", [
    (["S..", ".."], {}, ValueError, "ragged layout: row 1 has 2 cells"),
    (["S.x"], {}, ValueError, "unknown character 'x' at row 0, column 2"),
    (["...", "..+"], {}, ValueError, "exactly one start cell 'S', found 0"),
    (["S.S"], {}, ValueError, "exactly one start cell 'S', found 2"),
    (["S.+"], {"noise": 1.5}, ValueError, r"noise must be a probability in \[0, 1\]"),
    (["S.+"], {"noise": -0.1}, ValueError, r"noise must be a probability in \[0, 1\]"),
    (["S.+"], {"terminals": {"+": "ten"}}, TypeError, "reward of terminal .\\+. must be a finite number"),
    (["S.+"], {"terminals": {"+": float("nan")}}, TypeError, "must be a finite number"),
    (["S.+"], {"terminals": {"#": 1}}, ValueError, "terminal keys must be single characters"),
    (["S.+"], {"step_reward": "a lot"}, TypeError, "step_reward must be a finite number"),
    ([], {}, ValueError, "layout is empty"),
    (42, {}, TypeError, "layout must be a multi-line string or a list"),
])
def test_bad_layouts_raise_clear_errors(layout, kwargs, error, match):
    with pytest.raises(error, match=match):
        GridWorld(layout, **kwargs)


def test_multiline_string_layout_is_dedented():
    world = GridWorld("""
        ...+
        .#.-
        S...
    """, step_reward=-0.04, noise=0.2)
    np.testing.assert_allclose(world.P, robot_in_a_room().P)
