"""Tabular TD control (coursekit.tabular) and schedules (coursekit.schedules).

Hand-computed updates, epsilon-greedy selection, the bit-for-bit equivalence of run_many with
the one-run loop, the textbook results (Q* on the 4x3 world, S&B Example 6.6 on the cliff,
exploration matters), bad input, reproducibility and the benchmark's --quick mode.
"""

import runpy
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from coursekit.gridworld import (
    RIGHT, GridWorld, GridWorldEnv, cliff_walking, frozen_lake, robot_in_a_room,
)
from coursekit.mdp import TabularMDP, greedy_policy, policy_evaluation, value_iteration
from coursekit.schedules import Constant, Exponential, Linear, VisitCount, schedule_values
from coursekit.tabular import (
    MDPSimulator, epsilon_greedy, epsilon_greedy_probs, expected_sarsa, expected_sarsa_update,
    q_learning, q_learning_update, run_many, sarsa, sarsa_update, td_target,
)

ALGORITHMS = [q_learning, sarsa, expected_sarsa]
BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_tabular.py"


# ----------------------------------------------------------------------------------------------
# Updates, by hand
# ----------------------------------------------------------------------------------------------
# Two states, two actions. From (s=0, a=0) with reward 1 to s'=1, alpha 0.5, gamma 0.9.
Q_HAND = np.array([[0.0, 1.0], [2.0, 4.0]])


def test_td_target():
    assert td_target(1.0, 4.0, 0.9) == pytest.approx(4.6)
    assert td_target(1.0, 4.0, 0.9, terminated=True) == 1.0  # nothing follows the end
    np.testing.assert_allclose(td_target(np.array([1.0, 1.0]), np.array([4.0, 4.0]), 0.5,
                                         np.array([False, True])), [3.0, 1.0])


def test_q_learning_update_by_hand():
    Q = q_learning_update(Q_HAND, 0, 0, 1.0, 1, alpha=0.5, gamma=0.9)
    # target = 1 + 0.9 * max(2, 4) = 4.6; Q[0, 0] = 0 + 0.5 * (4.6 - 0) = 2.3
    assert Q[0, 0] == pytest.approx(2.3)
    np.testing.assert_array_equal(np.delete(Q.ravel(), 0), np.delete(Q_HAND.ravel(), 0))
    assert Q_HAND[0, 0] == 0.0  # pure: the input table is not modified
    Q = q_learning_update(Q_HAND, 0, 1, -1.0, 1, alpha=0.5, gamma=0.9, terminated=True)
    assert Q[0, 1] == pytest.approx(1.0 + 0.5 * (-1.0 - 1.0))  # target is just r


def test_sarsa_update_by_hand():
    # target = 1 + 0.9 * Q[1, a'=0] = 2.8 (not the max 4): Q[0, 0] = 0.5 * 2.8
    assert sarsa_update(Q_HAND, 0, 0, 1.0, 1, 0, alpha=0.5, gamma=0.9)[0, 0] == pytest.approx(1.4)
    assert sarsa_update(Q_HAND, 0, 0, 1.0, 1, 1, alpha=0.5, gamma=0.9)[0, 0] == pytest.approx(2.3)
    Q = sarsa_update(Q_HAND, 0, 0, 1.0, 1, 1, alpha=1.0, gamma=0.9, terminated=True)
    assert Q[0, 0] == 1.0
    assert Q_HAND[0, 0] == 0.0


def test_expected_sarsa_update_by_hand():
    # epsilon 0.2 in s' = 1: pi = (0.2/2, 0.2/2 + 0.8) = (0.1, 0.9), E = 0.1*2 + 0.9*4 = 3.8,
    # target = 1 + 0.9 * 3.8 = 4.42, Q[0, 0] = 0.5 * 4.42 = 2.21
    Q = expected_sarsa_update(Q_HAND, 0, 0, 1.0, 1, alpha=0.5, gamma=0.9, epsilon=0.2)
    assert Q[0, 0] == pytest.approx(2.21)
    np.testing.assert_allclose(epsilon_greedy_probs(Q_HAND[1], 0.2), [0.1, 0.9])
    # epsilon = 0: the expectation is the max, exactly Q-learning
    np.testing.assert_array_equal(
        expected_sarsa_update(Q_HAND, 0, 0, 1.0, 1, alpha=0.5, gamma=0.9, epsilon=0.0),
        q_learning_update(Q_HAND, 0, 0, 1.0, 1, alpha=0.5, gamma=0.9))


def test_expected_sarsa_matches_explicit_expectation_with_ties():
    rng = np.random.default_rng(0)
    Q = rng.integers(-2, 3, size=(5, 4)).astype(float)  # integer values: many ties
    for s2 in range(5):
        pi = epsilon_greedy_probs(Q[s2], 0.3)
        assert pi.sum() == pytest.approx(1.0)
        expected = 0.5 + 0.9 * pi @ Q[s2]
        new = expected_sarsa_update(Q, 1, 2, 0.5, s2, alpha=1.0, gamma=0.9, epsilon=0.3)
        assert new[1, 2] == pytest.approx(expected)


# ----------------------------------------------------------------------------------------------
# Epsilon-greedy
# ----------------------------------------------------------------------------------------------
def test_epsilon_greedy_with_given_uniforms():
    q = np.array([1.0, 3.0, 3.0, 0.0])  # actions 1 and 2 tie for best
    assert epsilon_greedy(q, 0.1, [0.5, 0.0, 0.0]) == 1  # greedy, first of the ties
    assert epsilon_greedy(q, 0.1, [0.5, 0.0, 0.6]) == 2  # greedy, second of the ties
    assert epsilon_greedy(q, 0.1, [0.05, 0.8, 0.0]) == 3  # explores: floor(0.8 * 4)
    assert epsilon_greedy(q, 0.1, [0.05, np.nextafter(1.0, 0.0), 0.0]) == 3  # never A
    assert epsilon_greedy(q, 0.0, [0.0, 0.0, 0.0]) == 1  # epsilon 0 never explores
    assert epsilon_greedy(q, 1.0, [np.nextafter(1.0, 0.0), 0.0, 0.0]) == 0  # 1 always does
    batch = epsilon_greedy(np.stack([q, q[::-1]]), np.array([0.0, 0.0]),
                           np.array([[0.5, 0.0, 0.99], [0.5, 0.0, 0.0]]))
    np.testing.assert_array_equal(batch, [2, 1])


def test_epsilon_greedy_frequencies_match_its_probabilities():
    q = np.array([0.0, 2.0, 2.0, 1.0, 2.0])
    rng = np.random.default_rng(1)
    n = 40_000
    actions = epsilon_greedy(np.tile(q, (n, 1)), 0.3, rng)
    freq = np.bincount(actions, minlength=5) / n
    best = 0.3 / 5 + 0.7 / 3  # epsilon / A + (1 - epsilon) / (number of ties)
    np.testing.assert_allclose(epsilon_greedy_probs(q, 0.3), [0.06, best, best, 0.06, best])
    np.testing.assert_allclose(freq, epsilon_greedy_probs(q, 0.3), atol=0.01)
    # a Generator gives reproducible choices
    assert epsilon_greedy(q, 0.3, np.random.default_rng(5)) == \
        epsilon_greedy(q, 0.3, np.random.default_rng(5))


# ----------------------------------------------------------------------------------------------
# Schedules
# ----------------------------------------------------------------------------------------------
def test_schedules():
    assert Constant(0.3)(7) == 0.3
    np.testing.assert_allclose(Linear(1.0, 0.1, 10)([0, 5, 10, 99]), [1.0, 0.55, 0.1, 0.1])
    np.testing.assert_allclose(Exponential(1.0, 0.5, end=0.1)([0, 1, 2]), [1.0, 0.55, 0.325])
    np.testing.assert_allclose(VisitCount()([1, 2, 4]), [1.0, 0.5, 0.25])
    np.testing.assert_allclose(VisitCount(0.5)([1, 4]), [1.0, 0.5])
    assert VisitCount.per_visit and not Linear.per_visit
    np.testing.assert_allclose(schedule_values(lambda t: 1 / (t + 1), 3), [1, 0.5, 1 / 3])
    with pytest.raises(ValueError, match="power must be in"):
        VisitCount(1.5)
    with pytest.raises(ValueError, match="rate must be in"):
        Exponential(1.0, 1.5)
    with pytest.raises(ValueError, match="duration"):
        Linear(1.0, 0.0, 0)
    with pytest.raises(ValueError, match="start at 1"):
        VisitCount()(0)


# ----------------------------------------------------------------------------------------------
# The simulator follows the MDP (and GridWorldEnv's conventions)
# ----------------------------------------------------------------------------------------------
def test_simulator_samples_the_transition_probabilities():
    world = robot_in_a_room(noise=0.2)
    sim = MDPSimulator(world)
    s = world.state_index(2, 1)
    n = 50_000
    for a in range(4):
        s2, r, term = sim.step(np.full(n, s), np.full(n, a), np.random.default_rng(a).random(n))
        freq = np.bincount(s2, minlength=world.n_states) / n
        np.testing.assert_allclose(freq, world.P[a, s], atol=0.01)
        assert not term.any() and np.allclose(r, -0.04)


def test_simulator_ends_the_episode_in_a_terminal_without_successor_entries():
    # A TabularMDP may list zero-probability successors in a terminal row: acting there must
    # still end the episode (as GridWorldEnv.step does), not move to the listed state 0.
    mdp = TabularMDP([[[1, 0], [0, 0]]], [[[1.0, 0.0], [0.0, 0.0]]], [[[5.0, 0.0], [0.0, 0.0]]],
                     terminal=[False, True])
    sim = MDPSimulator(mdp)
    assert [int(x) for x in sim.step(0, 0, 0.3)] == [1, 5, 0]
    assert [int(x) for x in sim.step(1, 0, 0.3)] == [1, 0, 1]
    env = GridWorldEnv(mdp)
    env.reset(seed=0)
    assert env.step(0)[:3] == (1, 5.0, False) and env.step(0)[:3] == (1, 0.0, True)
    np.testing.assert_array_equal(q_learning(mdp, 3, alpha=1.0).lengths, [2, 2, 2])


@pytest.mark.parametrize("world", [robot_in_a_room(noise=0.0), frozen_lake(slippery=False),
                                   cliff_walking()], ids=["exit", "entry", "cliff"])
def test_simulator_agrees_with_gridworld_env_on_deterministic_worlds(world):
    env, sim = GridWorldEnv(world), MDPSimulator(world)
    rng = np.random.default_rng(3)
    for _ in range(20):
        s, _ = env.reset(seed=0)
        for _ in range(60):
            a = int(rng.integers(4))
            s2, r, term, _, _ = env.step(a)
            s2_sim, r_sim, term_sim = sim.step(s, a, rng.random())
            assert (int(s2_sim), float(r_sim), bool(term_sim)) == (s2, r, term)
            s = s2
            if term:
                break


# ----------------------------------------------------------------------------------------------
# run_many is the one-run loop, run by run, bit for bit
# ----------------------------------------------------------------------------------------------
def _assert_same_run(one, many, r):
    np.testing.assert_array_equal(one.returns, many.returns[r])
    np.testing.assert_array_equal(one.lengths, many.lengths[r])
    np.testing.assert_array_equal(one.Q, many.Q[r])  # exact equality, not allclose
    np.testing.assert_array_equal(one.visits, many.visits[r])
    np.testing.assert_array_equal(one.policy, many.policy[r])


@pytest.mark.parametrize("algorithm", ALGORITHMS, ids=lambda f: f.__name__)
def test_run_many_equals_single_runs_on_the_noisy_4x3_world(algorithm):
    # noise 0.2 exercises the transition sampling; max_steps 12 truncates many episodes (the
    # SARSA bootstrap action of a truncated episode); decaying epsilon and a 1/n**0.8 step size.
    world = robot_in_a_room()
    kwargs = dict(alpha=VisitCount(0.8), epsilon=Linear(0.9, 0.05, 60), gamma=0.95,
                  max_steps=12)
    seeds = [0, 11, 2024]
    many = run_many(algorithm, world, len(seeds), 100, seed=seeds, **kwargs)
    assert (many.lengths == 12).any() and (many.lengths < 12).any()
    assert many.seeds == seeds
    for r, seed in enumerate(seeds):
        _assert_same_run(algorithm(world, 100, seed=seed, **kwargs), many, r)


@pytest.mark.parametrize("algorithm", ALGORITHMS, ids=lambda f: f.__name__)
def test_run_many_equals_single_runs_on_cliff_and_lake(algorithm):
    cliff = cliff_walking()
    many = run_many(algorithm, cliff, 3, 30, alpha=0.5, epsilon=0.1, seed=7)
    for r in range(3):
        _assert_same_run(algorithm(GridWorldEnv(cliff), 30, alpha=0.5, epsilon=0.1,
                                   seed=many.seeds[r]), many, r)
    # Gymnasium's reward-on-entry convention and a slippery lake, with a GridWorldEnv step limit
    lake = GridWorldEnv(frozen_lake("4x4"), max_steps=30)
    many = run_many(algorithm, lake, 2, 150, alpha=0.3, epsilon=0.2, gamma=0.95, seed=[4, 5])
    assert many.lengths.max() <= 30
    for r, seed in enumerate([4, 5]):
        _assert_same_run(algorithm(lake, 150, alpha=0.3, epsilon=0.2, gamma=0.95, seed=seed),
                         many, r)


def test_single_run_on_gymnasium_cliffwalking_equals_run_many():
    # CliffWalking-v1 is deterministic, so stepping the Gymnasium env itself consumes the same
    # random numbers as our simulator: the results agree bit for bit, also through the env.
    env = gymnasium.make("CliffWalking-v1")
    many = run_many(q_learning, env, 2, 40, alpha=0.5, epsilon=0.1, seed=[1, 2])
    many_mdp = run_many(q_learning, cliff_walking(), 2, 40, alpha=0.5, epsilon=0.1, seed=[1, 2])
    np.testing.assert_array_equal(many.Q, many_mdp.Q)
    for r, seed in enumerate([1, 2]):
        _assert_same_run(q_learning(env, 40, alpha=0.5, epsilon=0.1, seed=seed), many, r)


# ----------------------------------------------------------------------------------------------
# Textbook results
# ----------------------------------------------------------------------------------------------
def test_q_learning_converges_to_q_star_on_the_4x3_world():
    # AIMA's 4x3 world (noise 0.2, step reward -0.04), gamma 0.9. Behaviour: uniformly random
    # actions (epsilon = 1; Q-learning is off-policy); step size 1/n(s, a)**0.8. Budget 2000
    # episodes (about 66,000 steps per run): every one of 10 runs is within 0.12 of Q* on every
    # state-action pair (all are visited). With the plain 1/n step size Q-learning is known to
    # converge much more slowly (Even-Dar & Mansour 2003): about 0.2 after 3000 episodes here.
    world, gamma, tol = robot_in_a_room(), 0.9, 0.12
    Q_star = value_iteration(world, gamma).Q
    kwargs = dict(alpha=VisitCount(0.8), epsilon=1.0, gamma=gamma, seed=0)
    early = run_many(q_learning, world, 10, 200, **kwargs)
    final = run_many(q_learning, world, 10, 2000, **kwargs)
    assert (final.visits > 0).all()
    error = np.where(final.visits > 0, np.abs(final.Q - Q_star), 0.0).max(axis=(1, 2))
    early_error = np.abs(early.Q - Q_star).max(axis=(1, 2))
    assert error.max() < tol, error
    assert error.mean() < 0.6 * early_error.mean()  # still shrinking: converging, not stuck
    # terminal exits are learnt exactly (target = the exit reward, first step size 1)
    np.testing.assert_array_equal(final.Q[:, world.terminal], np.broadcast_to(
        Q_star[world.terminal], final.Q[:, world.terminal].shape))


def _greedy_path(world, policy, max_steps=100):
    """Return and cells of the greedy path from the start (deterministic world); None if it
    does not reach the goal within ``max_steps``."""
    sim, s, G, cells = MDPSimulator(world), world.start, 0.0, []
    for _ in range(max_steps):
        s2, r, term = sim.step(s, policy[s], 0.5)
        G, s = G + float(r), int(s2)
        cells.append(world.cell(s))
        if term:
            return G, cells
    return None, cells


def test_cliff_walking_sarsa_is_safer_than_q_learning():
    # Sutton & Barto Example 6.6 / Figure 6.4: alpha 0.5, epsilon 0.1, gamma 1, 500 episodes,
    # 100 runs. Measured: SARSA about -27, Q-learning about -50 over the last 100 episodes.
    world = cliff_walking()
    kwargs = dict(alpha=0.5, epsilon=0.1, gamma=1.0)
    q = run_many(q_learning, world, 100, 500, seed=1, **kwargs)
    s = run_many(sarsa, world, 100, 500, seed=2, **kwargs)
    q_online, s_online = q.returns[:, -100:].mean(), s.returns[:, -100:].mean()
    assert -32 < s_online < -20, s_online
    assert -60 < q_online < -40, q_online
    assert s_online > q_online + 15
    # Q-learning's greedy policy: the optimal path along the cliff edge, 13 steps, return -13
    for r in range(100):
        G, cells = _greedy_path(world, q.policy[r])
        assert G == -13 and cells == [(2, col) for col in range(12)] + [(3, 11)], (r, cells)
    # SARSA's: the safe path, longer than the optimal one and not along the edge (at most one
    # of the ten cells above the cliff, e.g. a corner on the way up). With a constant step size
    # of 0.5 the greedy policy of a single run is noisy (some loop), so check most runs and the
    # greedy policy of the average Q.
    paths = [_greedy_path(world, s.policy[r]) for r in range(100)]
    safe = [G is not None and G <= -15
            and sum(row == 2 and 1 <= col <= 10 for row, col in cells) <= 1
            for G, cells in paths]
    assert sum(safe) >= 70, sum(safe)
    assert not any(G == -13 for G, _ in paths)
    G, cells = _greedy_path(world, greedy_policy(s.Q.mean(axis=0)))
    assert G == -17 and [col for row, col in cells if row == 0] == list(range(12))  # top row


def test_exploration_matters():
    # A corridor with a poor exit next to the start and a good one three cells away:
    #     a S . . b     a = +1, b = +10, gamma 0.9: going right is optimal (V* = 10 * 0.9**3).
    # With epsilon = 0 and Q = 0 the greedy agent random-walks (ties) until its first exit;
    # that is usually a, and from then on it always exits at a. Epsilon-greedy keeps exploring.
    world = GridWorld(["aS..b"], terminals={"a": 1.0, "b": 10.0})
    gamma = 0.9
    v_star = value_iteration(world, gamma).V[world.start]
    kwargs = dict(alpha=0.5, gamma=gamma, max_steps=100, seed=0)
    greedy = run_many(q_learning, world, 100, 300, epsilon=0.0, **kwargs)
    exploring = run_many(q_learning, world, 100, 300, epsilon=Linear(1.0, 0.05, 150), **kwargs)

    def start_values(result):
        return np.array([policy_evaluation(world, p, gamma)[world.start] for p in result.policy])

    v_greedy, v_exploring = start_values(greedy), start_values(exploring)
    assert np.isclose(v_greedy, v_star).mean() < 0.2
    assert np.isclose(v_exploring, v_star).mean() > 0.9
    assert v_exploring.mean() > v_greedy.mean() + 4.0
    assert (exploring.policy[:, world.start] == RIGHT).mean() > 0.9


# ----------------------------------------------------------------------------------------------
# Reproducibility, environments, progress bar
# ----------------------------------------------------------------------------------------------
def test_same_seed_same_result_and_different_seeds_differ():
    world = robot_in_a_room()
    a, b = q_learning(world, 50, seed=3), q_learning(world, 50, seed=3)
    np.testing.assert_array_equal(a.Q, b.Q)
    np.testing.assert_array_equal(a.returns, b.returns)
    c = q_learning(world, 50, seed=4)
    assert not np.array_equal(a.returns, c.returns)
    m1, m2 = run_many(sarsa, world, 4, 30, seed=9), run_many(sarsa, world, 4, 30, seed=9)
    np.testing.assert_array_equal(m1.Q, m2.Q)
    assert len(set(m1.seeds)) == 4
    assert not np.array_equal(m1.returns[0], m1.returns[1])  # the runs are independent
    fresh = q_learning(world, 5, seed=None)
    np.testing.assert_array_equal(q_learning(world, 5, seed=fresh.seed).Q, fresh.Q)
    # a Gymnasium env that samples itself: reproducible too
    lake = gymnasium.make("FrozenLake-v1")
    x, y = expected_sarsa(lake, 100, seed=1), expected_sarsa(lake, 100, seed=1)
    np.testing.assert_array_equal(x.Q, y.Q)
    assert x.Q.shape == (16, 4) and x.policy.shape == (16,) and x.returns.shape == (100,)
    assert x.lengths.max() <= 100  # FrozenLake-v1's own time limit


def test_run_many_accepts_gymnasium_toy_text_envs():
    lake = gymnasium.make("FrozenLake-v1")
    many = run_many("q_learning", lake, 3, 50, alpha=0.5, epsilon=0.5, seed=0)
    assert many.Q.shape == (3, 16, 4) and many.returns.shape == (3, 50)
    assert many.lengths.max() <= 100  # max_episode_steps of the registered env
    assert set(np.unique(many.returns)) <= {0.0, 1.0}
    run = many.run(1)
    np.testing.assert_array_equal(run.Q, many.Q[1])


def test_progress_bar_is_off_by_default(capsys):
    q_learning(robot_in_a_room(), 3)
    run_many(q_learning, robot_in_a_room(), 2, 3)
    assert capsys.readouterr().err == ""
    q_learning(robot_in_a_room(), 3, progress=True)
    run_many(q_learning, robot_in_a_room(), 2, 3, progress=True)
    err = capsys.readouterr().err
    assert "q_learning" in err and "100%" in err


# ----------------------------------------------------------------------------------------------
# Bad input
# ----------------------------------------------------------------------------------------------
def test_continuous_observations_are_rejected():
    env = gymnasium.make("CartPole-v1")
    for algorithm in ALGORITHMS:
        with pytest.raises(TypeError, match="tabular method.*Discrete observation.*CartPole-v1"):
            algorithm(env, 10)
    with pytest.raises(TypeError, match="Discrete observation"):
        run_many(q_learning, env, 2, 10)
    with pytest.raises(TypeError, match="TabularMDP"):
        q_learning("not an env", 10)


@pytest.mark.parametrize("kwargs, message", [
    (dict(epsilon=1.5), r"epsilon must be in \[0, 1\], got 1.5"),
    (dict(epsilon=-0.1), r"epsilon must be in \[0, 1\]"),
    (dict(epsilon=Linear(1.0, -0.5, 10)), r"epsilon must be in \[0, 1\] at every episode.*"
                                          r"at episode 7"),
    (dict(alpha=0.0), r"alpha must be in \(0, 1\], got 0"),
    (dict(alpha=1.5), r"alpha must be in \(0, 1\]"),
    (dict(alpha=Linear(0.5, 0.0, 5)), r"alpha must be in \(0, 1\] at every episode"),
    (dict(alpha="0.5"), r"alpha must be a number or a schedule"),
    (dict(gamma=1.1), r"gamma must be in \[0, 1\], got 1.1"),
    (dict(gamma=-0.5), r"gamma must be in \[0, 1\]"),
    (dict(episodes=0), r"episodes must be a positive integer, got 0"),
    (dict(episodes=-3), r"episodes must be a positive integer"),
    (dict(episodes=2.5), r"episodes must be a positive integer"),
    (dict(max_steps=0), r"max_steps must be a positive integer"),
    (dict(seed=-1), r"seed must be a non-negative integer"),
    (dict(initial_q=np.zeros((3, 3))), r"initial_q must be .* shape \(11, 4\)"),
])
def test_bad_arguments_are_rejected(kwargs, message):
    args = dict(episodes=10)
    args.update(kwargs)
    exc = TypeError if "number or a schedule" in message else ValueError
    for algorithm in ALGORITHMS:
        with pytest.raises(exc, match=message):
            algorithm(robot_in_a_room(), **args)
    with pytest.raises(exc, match=message):
        run_many(q_learning, robot_in_a_room(), 2, **args)


def test_bad_run_many_and_update_arguments():
    world = robot_in_a_room()
    with pytest.raises(ValueError, match="runs must be a positive integer"):
        run_many(q_learning, world, 0, 10)
    with pytest.raises(ValueError, match="got 2 seeds for 3 runs"):
        run_many(q_learning, world, 3, 10, seed=[1, 2])
    with pytest.raises(ValueError, match="epsilon is indexed by episode"):
        run_many(q_learning, world, 3, 10, epsilon=VisitCount())
    with pytest.raises(ValueError, match="algorithm must be q_learning, sarsa or expected_sarsa"):
        run_many("td_lambda", world, 3, 10)
    with pytest.raises(ValueError, match=r"alpha must be in \(0, 1\]"):
        q_learning_update(Q_HAND, 0, 0, 1.0, 1, alpha=0.0, gamma=0.9)
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\]"):
        sarsa_update(Q_HAND, 0, 0, 1.0, 1, 0, alpha=0.5, gamma=2.0)
    with pytest.raises(ValueError, match=r"Q must be a table of shape \(S, A\)"):
        q_learning_update(np.zeros(4), 0, 0, 1.0, 1, alpha=0.5, gamma=0.9)
    with pytest.raises(ValueError, match=r"epsilon must be in \[0, 1\]"):
        expected_sarsa_update(Q_HAND, 0, 0, 1.0, 1, alpha=0.5, gamma=0.9, epsilon=2.0)
    with pytest.raises(ValueError, match="epsilon must be a probability"):
        epsilon_greedy(Q_HAND[0], 1.2, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"uniforms of shape \(3,\)"):
        epsilon_greedy(Q_HAND[0], 0.1, [0.5, 0.5])
    with pytest.raises(ValueError, match=r"q_values must be Q\[state\]"):
        epsilon_greedy(np.zeros((2, 2, 2)), 0.1, np.random.default_rng(0))


# ----------------------------------------------------------------------------------------------
# The benchmark
# ----------------------------------------------------------------------------------------------
def test_benchmark_quick_mode(capsys):
    bench = runpy.run_path(str(BENCH), run_name="bench_tabular")
    assert bench["main"](["--quick"]) == 0
    out = capsys.readouterr().out
    assert "episodes/s" in out and "vectorised run_many, 10 runs" in out
    assert "timed on the first 2 of the 10 runs" in out and "extrapolated" in out
    assert "bit for bit): yes  [PASS]" in out
    assert "speed-up of the vectorised runner:" in out
