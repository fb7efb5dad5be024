"""Planning: value iteration, policy evaluation and iteration, step-reward regimes."""

import numpy as np
import pytest

from coursekit.gridworld import discount_grid, frozen_lake, random_gridworld, robot_in_a_room
from coursekit.mdp import (
    DENSE_LIMIT, NotConvergingError, TabularMDP, greedy_policy, policy_evaluation, policy_iteration,
    q_values, step_reward_regimes, value_iteration,
)

# AIMA 3rd ed. Figure 17.3: utilities of the 4x3 world, gamma = 1, R(s) = -0.04, noise 0.2.
AIMA_UTILITIES = np.array([
    [0.812, 0.868, 0.918, 1.0],
    [0.762, np.nan, 0.660, -1.0],
    [0.705, 0.655, 0.611, 0.388],
])
# AIMA Figures 17.2(a) and (b), drawn as arrows ('+'/'-' terminals, '#' the wall).
TEXTBOOK_POLICIES = {
    -2.0: "→ → → +\n↑ # → -\n→ → → ↑",    # R < -1.6497: rush to the nearest exit
    -0.1: "→ → → +\n↑ # ↑ -\n↑ → ↑ ←",    # -0.4526 < R < -0.0850
    -0.04: "→ → → +\n↑ # ↑ -\n↑ ← ← ←",   # Figure 17.2(a)
    -0.01: "→ → → +\n↑ # ← -\n↑ ← ← ↓",   # -0.0221 < R < 0: avoid any risk of -1
}


def test_value_iteration_reproduces_aima_figure_17_3():
    world = robot_in_a_room()
    result = value_iteration(world, gamma=1.0)
    np.testing.assert_allclose(world.to_grid(result.V), AIMA_UTILITIES, atol=5e-4)


@pytest.mark.parametrize("reward", sorted(TEXTBOOK_POLICIES))
def test_optimal_policies_are_the_textbook_ones(reward):
    world = robot_in_a_room(step_reward=reward)
    assert world.policy_to_text(value_iteration(world, gamma=1.0).policy) == \
        TEXTBOOK_POLICIES[reward]


def test_value_and_policy_iteration_agree():
    for world, gamma in [(robot_in_a_room(), 1.0), (discount_grid(), 0.9),
                         (frozen_lake("8x8"), 0.99)]:
        vi = value_iteration(world, gamma=gamma, tol=1e-12)
        pi = policy_iteration(world, gamma=gamma)
        np.testing.assert_allclose(vi.V, pi.V, atol=1e-8)
        np.testing.assert_array_equal(vi.policy, pi.policy)


def test_value_iteration_history_and_sweeps():
    world = robot_in_a_room()
    result = value_iteration(world, gamma=1.0)
    assert result.history.shape == (result.iterations + 1, world.n_states)
    np.testing.assert_array_equal(result.history[0], 0.0)
    # after one sweep from zero: terminals hold their reward, the rest the step reward
    np.testing.assert_allclose(result.history[1][~world.terminal], -0.04)
    np.testing.assert_allclose(result.history[1][world.terminal], [1.0, -1.0])
    np.testing.assert_allclose(result.history[-1], result.V)


def test_terminal_value_is_its_reward_for_any_discount():
    world = robot_in_a_room()
    V = value_iteration(world, gamma=0.5).V
    np.testing.assert_allclose(V[world.terminal], [1.0, -1.0])
    # AIMA's U(s) = R(s) + gamma * max_a sum P U: the +1 is discounted once from its neighbour
    s = world.state_index(0, 2)
    assert V[s] == pytest.approx(-0.04 + 0.5 * (0.8 * 1.0 + 0.1 * V[s] + 0.1 * V[world.state_index(1, 2)]))


def test_policy_evaluation_exact_and_iterative():
    world = robot_in_a_room()
    optimal = value_iteration(world, gamma=1.0)
    V = policy_evaluation(world, optimal.policy, gamma=1.0)
    np.testing.assert_allclose(V, optimal.V, atol=1e-8)
    V_it = policy_evaluation(world, optimal.policy, gamma=1.0, method="iterative")
    np.testing.assert_allclose(V_it, V, atol=1e-8)
    # k sweeps from zero give exactly the k-step values
    V1 = policy_evaluation(world, optimal.policy, gamma=1.0, method="iterative", sweeps=1)
    np.testing.assert_allclose(V1, world.R[np.arange(world.n_states), optimal.policy])
    # a uniformly random policy as (S, A) probabilities
    uniform = np.full((world.n_states, 4), 0.25)
    Vu = policy_evaluation(world, uniform, gamma=0.9)
    Q = q_values(world, Vu, 0.9)
    np.testing.assert_allclose(Vu, Q.mean(axis=1), atol=1e-10)


def test_policy_evaluation_of_a_policy_that_never_ends():
    world = robot_in_a_room()
    always_left = np.full(world.n_states, 3)  # bumps into the left wall forever
    with pytest.raises(NotConvergingError, match="never reach a terminal"):
        policy_evaluation(world, always_left, gamma=1.0)
    assert np.isfinite(policy_evaluation(world, always_left, gamma=0.9)).all()


def test_exact_policy_evaluation_of_a_large_world_is_sparse():
    """A 100x100 grid: a dense P would be 4 x 10^4 x 10^4 floats (about 3 GB); the sparse solve
    must agree with iterative evaluation and stay far below that in memory."""
    import tracemalloc

    world = random_gridworld(0, (100, 100), wall_fraction=0.1, step_reward=-0.04, noise=0.2)
    assert world.n_actions * world.n_states ** 2 > DENSE_LIMIT
    policy = value_iteration(world, gamma=0.99, tol=1e-10, keep_history=False).policy
    tracemalloc.start()
    V = policy_evaluation(world, policy, gamma=0.99)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 100e6, f"exact policy evaluation used {peak / 1e6:.0f} MB"
    V_it = policy_evaluation(world, policy, gamma=0.99, method="iterative", tol=1e-12)
    np.testing.assert_allclose(V, V_it, atol=1e-8)
    open_grid = random_gridworld(1, (70, 70), n_terminals=1, wall_fraction=0.0, noise=0.0)
    always_left = np.full(open_grid.n_states, 3)  # ends bumping into the left wall forever
    with pytest.raises(NotConvergingError, match="never reach a terminal"):
        policy_evaluation(open_grid, always_left, gamma=1.0)


def test_positive_step_reward_without_discount_raises():
    with pytest.raises(NotConvergingError, match="infinite.*gamma < 1"):
        value_iteration(robot_in_a_room(step_reward=0.01), gamma=1.0)
    assert np.isfinite(value_iteration(robot_in_a_room(step_reward=0.01), gamma=0.99).V).all()


def test_bad_arguments():
    world = robot_in_a_room()
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\]"):
        value_iteration(world, gamma=1.5)
    with pytest.raises(ValueError, match="policy must have shape"):
        policy_evaluation(world, np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match="integer actions"):
        policy_evaluation(world, np.full(world.n_states, 7))
    with pytest.raises(ValueError, match="sums to"):
        TabularMDP(np.zeros((1, 2, 1), int), np.full((1, 2, 1), 0.5), np.zeros((1, 2, 1)),
                   terminal=[False, False])


def test_greedy_policy_breaks_ties_by_action_order():
    Q = np.array([[1.0, 1.0 + 1e-13, 0.0], [0.0, 2.0, 2.0]])
    np.testing.assert_array_equal(greedy_policy(Q), [0, 1])


# AIMA 4th ed. Figure 16.2 (b) breakpoints and the 3rd edition's -0.0850 and -0.0221.
AIMA_BREAKPOINTS = [-1.6497, -0.7311, -0.4526, -0.0850, -0.0274, -0.0221]


def test_step_reward_regimes_are_exact():
    regimes = step_reward_regimes(robot_in_a_room, -3.0, 0.0, gamma=1.0)
    assert regimes[0].low == -3.0 and regimes[-1].high == 0.0
    for a, b in zip(regimes, regimes[1:]):
        assert a.high == b.low and not np.array_equal(a.policy, b.policy)
    breakpoints = [r.high for r in regimes[:-1]]
    for aima in AIMA_BREAKPOINTS:
        assert min(abs(b - aima) for b in breakpoints) < 5e-5, aima
    assert len(breakpoints) == 8
    world = robot_in_a_room()
    for regime in regimes:
        # inside each interval the regime's policy is what planning finds ...
        for t in (0.25, 0.5, 0.75):
            r = regime.low + t * (regime.high - regime.low)
            found = policy_iteration(robot_in_a_room(r), gamma=1.0).policy
            np.testing.assert_array_equal(found[~world.terminal], regime.policy[~world.terminal])
    # ... the policy changes right at each breakpoint ...
    for b in breakpoints:
        below = policy_iteration(robot_in_a_room(b - 1e-7), gamma=1.0).policy
        above = policy_iteration(robot_in_a_room(b + 1e-7), gamma=1.0).policy
        assert not np.array_equal(below, above)
    # ... and exactly there: at a breakpoint both neighbouring policies are optimal, so their
    # values are equal. An error of d in the breakpoint would show as about d in the values.
    for left, right in zip(regimes, regimes[1:]):
        at = robot_in_a_room(left.high)
        V_left = policy_evaluation(at, left.policy, gamma=1.0)
        V_right = policy_evaluation(at, right.policy, gamma=1.0)
        np.testing.assert_allclose(V_left, V_right, atol=1e-10)


def test_regimes_reject_factories_that_change_dynamics():
    with pytest.raises(ValueError, match="only the rewards"):
        step_reward_regimes(lambda r: robot_in_a_room(step_reward=r, noise=0.1 + abs(r) / 10),
                            -1.0, 0.0)
    with pytest.raises(ValueError, match="low < high"):
        step_reward_regimes(robot_in_a_room, 0.0, -1.0)


def test_regimes_refuse_positive_undiscounted_rewards():
    with pytest.raises(ValueError, match="must be <= 0"):
        step_reward_regimes(robot_in_a_room, -1.0, 0.5, gamma=1.0)
    regimes = step_reward_regimes(robot_in_a_room, -0.1, 0.1, gamma=0.9)
    assert regimes[0].low == -0.1 and regimes[-1].high == 0.1
