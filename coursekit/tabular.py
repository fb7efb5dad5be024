"""Tabular temporal-difference control: Q-learning, SARSA and Expected SARSA.

Sutton & Barto, *Reinforcement Learning: An Introduction* (2nd ed.), chapter 6; Berkeley CS188
Project 3 ("Q-learning"). The agent keeps a table ``Q`` of shape (S, A) -- one row per state,
one column per action -- and after every step moves ``Q[s, a]`` towards a TD target::

    Q[s, a] <- Q[s, a] + alpha * (target - Q[s, a])

    Q-learning      target = r + gamma * max_a' Q[s', a']                  (S&B eq. 6.8)
    SARSA           target = r + gamma * Q[s', a'],  a' the next action    (S&B eq. 6.7)
    Expected SARSA  target = r + gamma * sum_a' pi(a'|s') Q[s', a']        (S&B eq. 6.9)

and the target is just ``r`` when the step ended the episode (``terminated``): nothing follows.
A step that was cut off by a step limit (``truncated``) is not the end of the task, so its target
still bootstraps from ``s'`` (Pardo et al., "Time limits in reinforcement learning", 2018).

Environments
------------
Any environment with ``Discrete`` observations and actions: a :class:`~coursekit.mdp.TabularMDP`
or :class:`~coursekit.gridworld.GridWorld` (wrapped in a
:class:`~coursekit.gridworld.GridWorldEnv`), a ``GridWorldEnv``, or a Gymnasium toy-text env such
as ``gymnasium.make("CliffWalking-v1")`` or ``gymnasium.make("FrozenLake-v1")``.

Conventions
-----------
* Actions are chosen epsilon-greedily (:func:`epsilon_greedy`): with probability epsilon an
  action uniformly at random among all A actions, otherwise a greedy action, ties between equal
  best values broken uniformly at random.
* ``epsilon`` and ``alpha`` are numbers or schedules (:mod:`coursekit.schedules`) indexed by the
  episode number 0, 1, ...; ``alpha=VisitCount()`` is the step size 1/n(s, a).
* ``returns[i]`` is the undiscounted sum of rewards of episode i, collected while learning with
  the exploring policy (as in S&B Figure 6.4), ``lengths[i]`` its number of steps.
* ``policy`` is the greedy policy of the final Q (first best action, as
  :func:`coursekit.mdp.greedy_policy`). Q starts at ``initial_q`` (default 0).

Random numbers, and why one run equals a batch of runs
-------------------------------------------------------
Every run owns one stream of uniforms in [0, 1), ``np.random.default_rng(seed)``, drawn in blocks
of 256 steps x 4 numbers. Environment step ``t`` of a run (counted over all its episodes) uses
exactly the four numbers ``u_t = (explore, random action, tie-break, transition)``, used or not:

* the action taken at step t is ``epsilon_greedy(Q[s_t], epsilon, u_t[:3])``;
* the next state is drawn from the MDP by inverse-transform sampling with ``u_t[3]``
  (:class:`MDPSimulator`; a Gymnasium env that is not one of our MDPs samples its own next
  state, seeded from the run's seed, and ``u_t[3]`` goes unused);
* SARSA chooses its next action a' (which is the action of step t + 1) with ``u_{t+1}[:3]``.
  When a step limit cuts the episode at step t, a' is still needed for the target; it is chosen
  with ``u_{t+1}[:3]`` and the first action of the next episode uses ``u_{t+1}`` as well.

:func:`run_many` steps N runs in lock-step with numpy (batched states, actions and Q tables of
shape (N, S, A), no Python loop over runs per step; only refilling the (N, 256, 4) buffer loops
over the N generators, once per 256 steps). Every active run takes exactly one step per
iteration, so all runs use the same block index t, and the batched arithmetic is the same
sequence of float operations as the single run's. Hence run r of ``run_many(..., seed=seeds)``
equals ``q_learning(..., seed=seeds[r])`` (and likewise for SARSA and Expected SARSA) bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from numbers import Integral, Real
from typing import Sequence

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from coursekit.gridworld import GridWorldEnv
from coursekit.mdp import TabularMDP, from_gymnasium, greedy_policy
from coursekit.schedules import Schedule, schedule_values

__all__ = [
    "epsilon_greedy", "epsilon_greedy_probs",
    "td_target", "q_learning_update", "sarsa_update", "expected_sarsa_update",
    "q_learning", "sarsa", "expected_sarsa", "run_many",
    "TDResult", "ManyRunsResult", "MDPSimulator",
]

#: Steps of random numbers drawn at once per run (4 uniforms per step).
BLOCK_STEPS = 256
#: Uniforms used per environment step: explore?, random action, tie-break, transition.
UNIFORMS_PER_STEP = 4
#: Default cap on the steps of one episode (an episode that reaches it is truncated).
DEFAULT_MAX_STEPS = 10_000


# ----------------------------------------------------------------------------------------------
# Checking arguments
# ----------------------------------------------------------------------------------------------
def _check_in_range(name: str, value, low: float, high: float, low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(value):
        raise TypeError(f"{name} must be a finite number, got {value!r}")
    if value > high or value < low or (low_open and value == low):
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(f"{name} must be in {interval}, got {value}")
    return float(value)


def _check_positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_seed(seed) -> int:
    if seed is None:
        return int(np.random.SeedSequence().entropy)  # fresh entropy, recorded in the result
    if isinstance(seed, bool) or not isinstance(seed, Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer (or None for a fresh one), "
                         f"got {seed!r}")
    return int(seed)


def _episode_values(name: str, schedule, episodes: int, low: float, low_open: bool):
    """The value of ``schedule`` at every episode, shape (episodes,), each checked to lie in
    [low, 1] (or (low, 1] if ``low_open``)."""
    if isinstance(schedule, bool) or not (isinstance(schedule, Real) or callable(schedule)):
        raise TypeError(f"{name} must be a number or a schedule (see coursekit.schedules), "
                        f"got {schedule!r}")
    if isinstance(schedule, Real):
        _check_in_range(name, schedule, low, 1.0, low_open)
    values = schedule_values(schedule, episodes)
    bad = ~np.isfinite(values) | (values > 1.0) | (values < low) | (low_open & (values == low))
    if bad.any():
        i = int(np.argmax(bad))
        interval = f"{'(' if low_open else '['}{low:g}, 1]"
        raise ValueError(f"{name} must be in {interval} at every episode, but {schedule!r} "
                         f"gives {values[i]} at episode {i}")
    return values


def _as_probability(epsilon):
    epsilon = np.asarray(epsilon, dtype=np.float64)
    if np.any(~(epsilon >= 0.0) | ~(epsilon <= 1.0)):
        raise ValueError(f"epsilon must be a probability in [0, 1], got {epsilon}")
    return epsilon


# ----------------------------------------------------------------------------------------------
# Action selection
# ----------------------------------------------------------------------------------------------
def epsilon_greedy(q_values, epsilon, rng, *, ties="random", distribution=None):
    """Choose an action epsilon-greedily from the action values of one state (S&B section 2.2).

    The one epsilon-greedy of the package: the tabular learners, the grid-world DQN, DeepTraffic's
    brain and the driving DQN all call it.

    Parameters
    ----------
    q_values:
        ``Q[state]``, shape (A,) -- or a batch of rows (N, A), one action per row.
    epsilon:
        Probability of exploring, in [0, 1] (a number, or shape (N,) for a batch).
    rng:
        A ``np.random.Generator``, or the three uniforms ``(explore, random action, tie-break)``
        in [0, 1) themselves, shape (3,) or (N, 3).
    ties:
        ``"random"`` (the default): a greedy action is the ``floor(u[2] * n)``-th (in index order)
        of the n actions whose value equals the maximum, so ties are broken uniformly at random
        and an all-zero initial Q gives a random walk, not "always action 0". ``"first"``: the
        first of them, as ``argmax`` (ConvNetJS and the deep Q-learning codes); ``u[2]`` is
        not used.
    distribution:
        With ``ties="first"`` and a Generator: the probabilities of the random action (default
        uniform), as DeepTraffic's ``random_action_distribution``.

    With probability epsilon (``u[0] < epsilon``) the action is uniform over all A actions,
    ``floor(u[1] * A)``; otherwise it is a greedy action. With ``ties="random"`` the greedy
    actions get probability ``(1 - epsilon) / n + epsilon / A`` each (see
    :func:`epsilon_greedy_probs`).

    What a Generator draws: with ``ties="random"`` three uniforms per row; with ``ties="first"``
    one uniform per row, then the N random actions at once (``rng.choice(A, N, p=distribution)``),
    as the deep Q-learning trainers always have (their results depend on this order).

    Returns an ``int`` for one row, an int array of shape (N,) for a batch.
    """
    q = np.asarray(q_values, dtype=np.float64)
    if q.ndim not in (1, 2) or q.shape[-1] == 0:
        raise ValueError(f"q_values must be Q[state] of shape (A,) or a batch (N, A), "
                         f"got shape {q.shape}")
    if ties not in ("random", "first"):
        raise ValueError(f"ties must be 'random' or 'first', got {ties!r}")
    epsilon = _as_probability(epsilon)
    if isinstance(rng, np.random.Generator) and ties == "first":
        explore = rng.random(q.shape[:-1]) < epsilon
        random_action = rng.choice(q.shape[-1], size=q.shape[:-1], p=distribution)
        action = np.where(explore, random_action, q.argmax(axis=-1))
        return int(action) if q.ndim == 1 else action
    if distribution is not None:
        raise ValueError("distribution needs ties='first' and a numpy Generator")
    if isinstance(rng, np.random.Generator):
        u = rng.random(q.shape[:-1] + (3,))
    else:
        u = np.asarray(rng, dtype=np.float64)
        if u.shape != q.shape[:-1] + (3,):
            raise ValueError(f"rng must be a numpy Generator or uniforms of shape "
                             f"{q.shape[:-1] + (3,)} (explore, random action, tie-break), "
                             f"got shape {u.shape}")
        if ties == "first":
            u = u.copy()
            u[..., 2] = 0.0  # the first of the ties
    if q.ndim == 1:
        return int(_choose(q, epsilon, u))
    return _choose(q.T, epsilon, u.T)


def _choose(q, epsilon, u):
    """The arithmetic of :func:`epsilon_greedy`, without checks, shared by both runners.

    Actions on the *first* axis: ``q`` is (A,) or (A, N), ``u`` is (3,) or (3, N). (Reducing
    over the first axis of a small (A, N) array is much faster in numpy than over the last.)
    """
    n_actions = q.shape[0]
    best = q == q.max(axis=0)  # (A, ...): the greedy actions
    n_best = best.sum(axis=0)
    k = np.minimum((u[2] * n_best).astype(np.int64), n_best - 1)  # which of the ties
    greedy = np.argmax(np.cumsum(best, axis=0) > k, axis=0)
    random_action = np.minimum((u[1] * n_actions).astype(np.int64), n_actions - 1)
    return np.where(u[0] < epsilon, random_action, greedy)


def epsilon_greedy_probs(q_values, epsilon) -> np.ndarray:
    """The probabilities pi(a | s) of :func:`epsilon_greedy`, same shape as ``q_values``:
    ``epsilon / A`` for every action plus ``(1 - epsilon) / n`` for each of the n best."""
    q = np.asarray(q_values, dtype=np.float64)
    epsilon = _as_probability(epsilon)[..., None]
    best = q == q.max(axis=-1, keepdims=True)
    return epsilon / q.shape[-1] + (1.0 - epsilon) * best / best.sum(axis=-1, keepdims=True)


def _epsilon_greedy_expectation(q, epsilon):
    """``sum_a pi(a|s) q[a]`` for the epsilon-greedy pi; actions on the first axis of ``q``.

    All best actions share the value ``max q``, so this is ``epsilon * mean(q) + (1 - epsilon) *
    max(q)``. The sum is taken left to right over the actions so that one row and a batch of
    rows round identically (numpy's ``sum`` may associate differently for different shapes).
    """
    total = q[0]
    for a in range(1, q.shape[0]):
        total = total + q[a]
    return epsilon * (total / q.shape[0]) + (1.0 - epsilon) * q.max(axis=0)


# ----------------------------------------------------------------------------------------------
# The updates
# ----------------------------------------------------------------------------------------------
def td_target(reward, next_value, gamma, terminated=False):
    """The one-step TD target ``reward + gamma * next_value``, or just ``reward`` when the step
    ended the episode (S&B eq. 6.2; ``next_value`` is the estimate of the next state's value).

    The one TD target of the package: the tabular updates, the grid-world DQN, DeepTraffic's
    brain and the driving DQN and DDPG all call it. Works elementwise on numpy arrays (returns
    a float for scalar arguments) and on torch tensors, for which ``terminated`` is 0/1 floats
    (or False) and the target is ``reward + gamma * (1 - terminated) * next_value``.
    """
    if hasattr(reward, "detach"):  # a torch tensor: stay in torch, same dtype, no copy to numpy
        return reward + gamma * (1 - terminated) * next_value
    target = np.where(terminated, reward, reward + gamma * np.asarray(next_value))
    return target if target.ndim else float(target)


def _check_update_args(Q, alpha, gamma):
    Q = np.array(Q, dtype=np.float64)  # a copy: the caller's table is left untouched
    if Q.ndim != 2:
        raise ValueError(f"Q must be a table of shape (S, A), got shape {Q.shape}")
    _check_in_range("alpha", alpha, 0.0, 1.0, low_open=True)
    _check_in_range("gamma", gamma, 0.0, 1.0)
    return Q


def q_learning_update(Q, state, action, reward, next_state, alpha, gamma, terminated=False):
    """One Q-learning update (Watkins 1989; S&B eq. 6.8), returning a new table (S, A)::

        Q[s, a] <- Q[s, a] + alpha * (r + gamma * max_a' Q[s', a'] - Q[s, a])

    Off-policy: the target uses the greedy action in s', whatever the agent does next.
    """
    Q = _check_update_args(Q, alpha, gamma)
    target = td_target(reward, Q[next_state].max(), gamma, terminated)
    Q[state, action] += alpha * (target - Q[state, action])
    return Q


def sarsa_update(Q, state, action, reward, next_state, next_action, alpha, gamma,
                 terminated=False):
    """One SARSA update (Rummery & Niranjan 1994; S&B eq. 6.7), returning a new table (S, A)::

        Q[s, a] <- Q[s, a] + alpha * (r + gamma * Q[s', a'] - Q[s, a])

    On-policy: ``next_action`` a' is the action the agent will actually take in s'.
    """
    Q = _check_update_args(Q, alpha, gamma)
    target = td_target(reward, Q[next_state, next_action], gamma, terminated)
    Q[state, action] += alpha * (target - Q[state, action])
    return Q


def expected_sarsa_update(Q, state, action, reward, next_state, alpha, gamma, epsilon,
                          terminated=False):
    """One Expected SARSA update (S&B eq. 6.9), returning a new table (S, A)::

        Q[s, a] <- Q[s, a] + alpha * (r + gamma * sum_a' pi(a'|s') Q[s', a'] - Q[s, a])

    with pi the epsilon-greedy policy of Q (:func:`epsilon_greedy_probs`). With epsilon = 0 the
    expectation is ``max_a' Q[s', a']`` and this is exactly Q-learning.
    """
    Q = _check_update_args(Q, alpha, gamma)
    _check_in_range("epsilon", epsilon, 0.0, 1.0)
    expected = _epsilon_greedy_expectation(Q[next_state], epsilon)
    target = td_target(reward, expected, gamma, terminated)
    Q[state, action] += alpha * (target - Q[state, action])
    return Q


# ----------------------------------------------------------------------------------------------
# Simulating a TabularMDP from uniforms
# ----------------------------------------------------------------------------------------------
class MDPSimulator:
    """Steps a :class:`~coursekit.mdp.TabularMDP` from given uniforms (inverse-transform sampling).

    ``step(state, action, u)`` works on scalars or on arrays of runs and returns
    ``(next_state, reward, terminated)`` with the dynamics of
    :meth:`coursekit.gridworld.GridWorldEnv.step`: outcome k of (s, a) is chosen when
    ``cdf[k-1] <= u < cdf[k]`` (cumulative outcome probabilities); acting in a terminal state
    (exit convention) pays ``R[s, a]`` and ends the episode, the state staying put; with
    ``exit_action=False`` entering a terminal ends the episode.
    """

    def __init__(self, mdp: TabularMDP):
        self.mdp = mdp
        self.n_states, self.n_actions = mdp.n_states, mdp.n_actions
        self.start = mdp.start
        probs = mdp.transitions.probs
        cdf = np.cumsum(probs, axis=-1)
        total = cdf[..., -1:]
        # Normalised so the last live entry is exactly 1 (u < 1 can never pass it). A row with
        # no outcomes (a terminal in Gymnasium's convention) always picks entry 0, "episode ends".
        with np.errstate(invalid="ignore", divide="ignore"):
            self.cdf = np.where(total > 0, cdf / total, 1.0)  # (A, S, K)
        self.K = cdf.shape[-1]
        next_states = np.array(mdp.transitions.next_states)
        rewards = np.array(mdp.outcome_rewards)
        empty = total[..., 0] == 0  # (A, S): its entry 0 must mean "episode ends, pay R[s, a]"
        next_states[empty, 0] = self.n_states
        rewards[empty, 0] = mdp.R.T[empty]
        # Flat (A * S * K) copies: one gather per lookup, for one run or a batch alike.
        self.cdf_flat = np.ascontiguousarray(self.cdf).reshape(-1)
        self.next_states_flat = next_states.reshape(-1)
        self.rewards_flat = rewards.reshape(-1)
        self.terminal = np.append(mdp.terminal, False)  # index S (episode ended) is no state
        self.enter_ends = not mdp.exit_action
        self._outcomes = np.arange(self.K)[:, None]  # (K, 1)

    def step(self, state, action, u):
        """Sample ``(next_state, reward, terminated)`` of ``action`` in ``state`` with uniform u."""
        row = (np.asarray(action) * self.n_states + state) * self.K  # where (a, s, 0) is
        outcomes = self._outcomes if np.ndim(row) else self._outcomes[:, 0]
        cdf = self.cdf_flat[row + outcomes]  # (K,) or (K, N)
        k = (cdf <= u).sum(axis=0)  # the outcome drawn
        next_state = self.next_states_flat[row + k]
        reward = self.rewards_flat[row + k]
        ended = next_state == self.n_states  # acted in a terminal: the episode is over
        next_state = np.where(ended, state, next_state)
        terminated = ended | (self.enter_ends & self.terminal[next_state])
        return next_state, reward, terminated


# ----------------------------------------------------------------------------------------------
# Random numbers
# ----------------------------------------------------------------------------------------------
class _Uniforms:
    """The uniforms of N runs: ``at(t)`` is the (N, 4) block of environment step t.

    Run r draws from ``np.random.default_rng(seeds[r])`` in blocks of ``BLOCK_STEPS`` steps.
    Steps must be asked for in non-decreasing order (t and t + 1 are both available at step t).
    """

    def __init__(self, seeds: Sequence[int]):
        self.generators = [np.random.default_rng(int(seed)) for seed in seeds]
        self.base = 0
        self.buffer = self._draw()

    def _draw(self):
        return np.stack([g.random((BLOCK_STEPS, UNIFORMS_PER_STEP)) for g in self.generators])

    def at(self, t: int) -> np.ndarray:
        if t < self.base:
            raise RuntimeError("uniforms must be consumed in order")  # pragma: no cover
        while t >= self.base + BLOCK_STEPS:
            self.buffer = self._draw()
            self.base += BLOCK_STEPS
        return self.buffer[:, t - self.base]


# ----------------------------------------------------------------------------------------------
# Environments
# ----------------------------------------------------------------------------------------------
def _env_name(env) -> str:
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None else type(getattr(env, "unwrapped", env)).__name__


def _discrete_size(space, what: str, env, method: str) -> int:
    if not isinstance(space, gym.spaces.Discrete):
        raise TypeError(
            f"{method} is a tabular method: it needs a Discrete {what} space (one row or column "
            f"of Q each), but {_env_name(env)} has {what} space {space}. Use a tabular env such "
            "as a GridWorldEnv, CliffWalking-v1 or FrozenLake-v1, or discretise the "
            "observations, or use function approximation (deep RL) for continuous states."
        )
    return int(space.n)


def _merge_limits(*limits):
    limits = [int(m) for m in limits if m is not None]
    return min(limits) if limits else None


class _ModelEnv:
    """A TabularMDP stepped by :class:`MDPSimulator` with the run's own transition uniforms."""

    def __init__(self, simulator: MDPSimulator):
        self.simulator, self.state = simulator, simulator.start

    def reset(self) -> int:
        self.state = self.simulator.start
        return self.state

    def step(self, action: int, u: float):
        s2, r, terminated = self.simulator.step(self.state, action, u)
        self.state = int(s2)
        return self.state, float(r), bool(terminated), False


class _GymEnv:
    """Any Gymnasium env with Discrete spaces, stepped by its own ``step`` (own sampling)."""

    def __init__(self, env, seed: int):
        self.env = env
        self.obs_offset = int(env.observation_space.start)
        self.action_offset = int(env.action_space.start)
        # The env's randomness gets its own stream, independent of the agent's uniforms.
        self.seed = int(np.random.SeedSequence(seed).spawn(1)[0].generate_state(1)[0])

    def reset(self) -> int:
        obs, _ = self.env.reset(seed=self.seed)
        self.seed = None  # seed only the first episode, as Gymnasium recommends
        return int(obs) - self.obs_offset

    def step(self, action: int, u: float):
        obs, reward, terminated, truncated, _ = self.env.step(action + self.action_offset)
        return int(obs) - self.obs_offset, float(reward), bool(terminated), bool(truncated)


def _as_env(env_or_mdp, seed: int, method: str):
    """``(env, S, A, step limit of the env)`` for the one-run loop: a :class:`_ModelEnv` for
    MDP-backed envs, a :class:`_GymEnv` otherwise (whose wrappers truncate by themselves)."""
    if isinstance(env_or_mdp, TabularMDP):
        env_or_mdp = GridWorldEnv(env_or_mdp)
    if isinstance(env_or_mdp, GridWorldEnv):
        simulator = MDPSimulator(env_or_mdp.world)
        return (_ModelEnv(simulator), simulator.n_states, simulator.n_actions,
                env_or_mdp.max_steps)
    if not isinstance(env_or_mdp, gym.Env):
        raise TypeError(f"{method} needs a Gymnasium env with Discrete spaces or a TabularMDP, "
                        f"got {type(env_or_mdp).__name__}")
    S = _discrete_size(env_or_mdp.observation_space, "observation", env_or_mdp, method)
    A = _discrete_size(env_or_mdp.action_space, "action", env_or_mdp, method)
    return _GymEnv(env_or_mdp, seed), S, A, None


def _as_mdp(env_or_mdp, method: str):
    """(TabularMDP, env step limit) for the batched runner."""
    if isinstance(env_or_mdp, TabularMDP):
        return env_or_mdp, None
    if isinstance(env_or_mdp, GridWorldEnv):
        return env_or_mdp.world, env_or_mdp.max_steps
    if isinstance(env_or_mdp, gym.Env):
        _discrete_size(env_or_mdp.observation_space, "observation", env_or_mdp, method)
        _discrete_size(env_or_mdp.action_space, "action", env_or_mdp, method)
        base = env_or_mdp.unwrapped
        spec = getattr(env_or_mdp, "spec", None)
        limit = getattr(spec, "max_episode_steps", None)
        if isinstance(base, GridWorldEnv):
            return base.world, _merge_limits(limit, base.max_steps)
        if hasattr(base, "P"):
            mdp = from_gymnasium(env_or_mdp)
        else:
            raise TypeError(f"run_many simulates the MDP itself and needs its transition "
                            f"arrays: {_env_name(env_or_mdp)} is neither a TabularMDP, a "
                            "GridWorldEnv, nor a toy-text env with a P dict")
        return mdp, limit
    raise TypeError(f"run_many needs a TabularMDP, a GridWorldEnv or a toy-text Gymnasium env, "
                    f"got {type(env_or_mdp).__name__}")


# ----------------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------------
@dataclass
class TDResult:
    """What one run of a TD control method returns.

    ``Q`` (S, A) final action values, ``policy`` (S,) greedy actions of Q, ``returns`` (episodes,)
    undiscounted return of every episode while learning, ``lengths`` (episodes,) its steps,
    ``visits`` (S, A) number of updates of every pair, ``seed`` the seed used.
    """

    algorithm: str
    Q: np.ndarray
    policy: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    visits: np.ndarray = field(repr=False)
    seed: int = 0


@dataclass
class ManyRunsResult:
    """N independent runs of one method: the fields of :class:`TDResult` with a leading run axis.

    ``returns`` and ``lengths`` (runs, episodes), ``Q`` and ``visits`` (runs, S, A), ``policy``
    (runs, S), ``seeds`` (runs,): run r is reproduced by ``algorithm(..., seed=seeds[r])``.
    """

    algorithm: str
    Q: np.ndarray
    policy: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    visits: np.ndarray = field(repr=False)
    seeds: list = field(default_factory=list)

    def run(self, r: int) -> TDResult:
        """Run r as a :class:`TDResult`."""
        return TDResult(self.algorithm, self.Q[r], self.policy[r], self.returns[r],
                        self.lengths[r], self.visits[r], self.seeds[r])


# ----------------------------------------------------------------------------------------------
# One run: the textbook loop
# ----------------------------------------------------------------------------------------------
_ALGORITHMS = ("q_learning", "sarsa", "expected_sarsa")


def _check_common(episodes, alpha, epsilon, gamma, max_steps):
    """Checked arguments; epsilon (and alpha unless per visit) tabulated per episode."""
    episodes = _check_positive_int("episodes", episodes)
    if isinstance(epsilon, Schedule) and epsilon.per_visit:
        raise ValueError(f"epsilon is indexed by episode; {epsilon!r} is a step size per "
                         "visit of (s, a), for alpha")
    epsilons = _episode_values("epsilon", epsilon, episodes, 0.0, low_open=False)
    per_visit = isinstance(alpha, Schedule) and alpha.per_visit
    alphas = None if per_visit else _episode_values("alpha", alpha, episodes, 0.0, low_open=True)
    gamma = _check_in_range("gamma", gamma, 0.0, 1.0)
    if max_steps is not None:
        max_steps = _check_positive_int("max_steps", max_steps)
    return episodes, epsilons, alpha, alphas, gamma, max_steps


def _initial_q(initial_q, S, A) -> np.ndarray:
    """A fresh (S, A) table filled from ``initial_q`` (a number or an (S, A) array)."""
    values = np.asarray(initial_q, dtype=np.float64)
    if values.shape not in ((), (S, A)) or not np.isfinite(values).all():
        raise ValueError(f"initial_q must be a finite number or a finite array of shape "
                         f"({S}, {A}), got shape {values.shape}")
    Q = np.empty((S, A))
    Q[:] = values
    return Q


def _td_control(method, env, episodes, alpha, epsilon, gamma, seed, max_steps, initial_q,
                progress) -> TDResult:
    """The one-run loop shared by :func:`q_learning`, :func:`sarsa` and :func:`expected_sarsa`
    (S&B sections 6.4-6.6; one loop so that the three differ only where the books differ)."""
    episodes, epsilons, alpha, alphas, gamma, max_steps = _check_common(
        episodes, alpha, epsilon, gamma, max_steps)
    seed = _check_seed(seed)
    env, S, A, env_limit = _as_env(env, seed, method)
    max_steps = _merge_limits(max_steps, env_limit)
    Q = _initial_q(initial_q, S, A)
    visits = np.zeros((S, A), dtype=np.int64)
    returns, lengths = np.zeros(episodes), np.zeros(episodes, dtype=np.int64)
    uniforms = _Uniforms([seed])
    t = 0  # environment steps so far, over all episodes: indexes the uniforms

    for episode in tqdm(range(episodes), desc=method, disable=not progress):
        eps = epsilons[episode]
        s = env.reset()
        G, n = 0.0, 0
        if method == "sarsa":  # SARSA picks its first action before the loop (S&B 6.4)
            a = epsilon_greedy(Q[s], eps, uniforms.at(t)[0, :3])
        while True:
            u = uniforms.at(t)[0]
            if method != "sarsa":
                a = epsilon_greedy(Q[s], eps, u[:3])
            s2, r, terminated, truncated = env.step(a, u[3])
            G, n = G + r, n + 1
            truncated = not terminated and (truncated or (max_steps is not None
                                                          and n >= max_steps))
            visits[s, a] += 1
            step_size = alphas[episode] if alphas is not None else alpha(visits[s, a])
            if method == "q_learning":
                Q = q_learning_update(Q, s, a, r, s2, step_size, gamma, terminated)
            elif method == "expected_sarsa":
                Q = expected_sarsa_update(Q, s, a, r, s2, step_size, gamma, eps, terminated)
            else:  # SARSA: choose a' first, with the Q that chose a, then update
                a2 = 0 if terminated else epsilon_greedy(Q[s2], eps, uniforms.at(t + 1)[0, :3])
                Q = sarsa_update(Q, s, a, r, s2, a2, step_size, gamma, terminated)
                a = a2
            s, t = s2, t + 1
            if terminated or truncated:
                break
        returns[episode], lengths[episode] = G, n
    return TDResult(method, Q, greedy_policy(Q), returns, lengths, visits, seed)


_COMMON_DOC = """
    Parameters
    ----------
    env:
        A Gymnasium env with Discrete observations and actions, a ``GridWorldEnv``, or a
        ``TabularMDP`` (wrapped in a ``GridWorldEnv``). MDP-backed envs are simulated from the
        run's own uniforms (:class:`MDPSimulator`), which makes :func:`run_many` reproduce
        this function exactly; other envs are stepped with ``env.step``.
    episodes:
        Number of episodes, a positive integer.
    alpha:
        Step size in (0, 1]: a number, a schedule over episodes
        (:mod:`coursekit.schedules`), or ``VisitCount()`` for 1/n(s, a).
    epsilon:
        Exploration rate in [0, 1]: a number or a schedule over episodes.
    gamma:
        Discount factor in [0, 1].
    seed:
        Seed of the run's random numbers (same seed, same result); None draws a fresh one,
        recorded in ``result.seed``.
    max_steps:
        Cap on the steps of an episode, which is then truncated (None: no cap; a
        ``GridWorldEnv``'s own ``max_steps`` also applies).
    initial_q:
        Initial action values: a number or an (S, A) array.
    progress:
        Show a progress bar over episodes (tqdm, notebook-aware).

    Returns
    -------
    TDResult with ``Q`` (S, A), ``policy`` (S,), ``returns`` and ``lengths`` (episodes,).
"""


def q_learning(env, episodes: int, alpha=0.1, epsilon=0.1, gamma: float = 1.0,
               seed: int | None = 0, max_steps: int | None = DEFAULT_MAX_STEPS,
               initial_q=0.0, progress: bool = False) -> TDResult:
    """Q-learning, off-policy TD control (Sutton & Barto section 6.5, eq. 6.8).

    Acts epsilon-greedily; after each step ``Q[s, a] += alpha (r + gamma max_a' Q[s', a'] -
    Q[s, a])`` (:func:`q_learning_update`). Learns Q* whatever the exploration, as long as every
    pair keeps being tried and the step sizes satisfy the Robbins-Monro conditions.
    """
    return _td_control("q_learning", env, episodes, alpha, epsilon, gamma, seed, max_steps,
                       initial_q, progress)


def sarsa(env, episodes: int, alpha=0.1, epsilon=0.1, gamma: float = 1.0,
          seed: int | None = 0, max_steps: int | None = DEFAULT_MAX_STEPS,
          initial_q=0.0, progress: bool = False) -> TDResult:
    """SARSA, on-policy TD control (Sutton & Barto section 6.4, eq. 6.7).

    Chooses a' in s' epsilon-greedily, then ``Q[s, a] += alpha (r + gamma Q[s', a'] - Q[s, a])``
    (:func:`sarsa_update`), then takes a'. Learns the values of the exploring policy itself,
    hence the safe path of the cliff (S&B Example 6.6).
    """
    return _td_control("sarsa", env, episodes, alpha, epsilon, gamma, seed, max_steps,
                       initial_q, progress)


def expected_sarsa(env, episodes: int, alpha=0.1, epsilon=0.1, gamma: float = 1.0,
                   seed: int | None = 0, max_steps: int | None = DEFAULT_MAX_STEPS,
                   initial_q=0.0, progress: bool = False) -> TDResult:
    """Expected SARSA (Sutton & Barto section 6.6, eq. 6.9), on-policy with the epsilon-greedy
    target policy: the target averages ``Q[s', .]`` over the policy's action probabilities
    instead of sampling a' (:func:`expected_sarsa_update`)."""
    return _td_control("expected_sarsa", env, episodes, alpha, epsilon, gamma, seed, max_steps,
                       initial_q, progress)


for _f in (q_learning, sarsa, expected_sarsa):
    _f.__doc__ += _COMMON_DOC
del _f


# ----------------------------------------------------------------------------------------------
# Many runs in lock-step
# ----------------------------------------------------------------------------------------------
def _method_name(algorithm) -> str:
    by_function = {q_learning: "q_learning", sarsa: "sarsa", expected_sarsa: "expected_sarsa"}
    if algorithm in by_function:
        return by_function[algorithm]
    if isinstance(algorithm, str) and algorithm in _ALGORITHMS:
        return algorithm
    raise ValueError(f"algorithm must be q_learning, sarsa or expected_sarsa (the function or "
                     f"its name), got {algorithm!r}")


def _run_seeds(seed, runs: int) -> list[int]:
    if isinstance(seed, (Sequence, np.ndarray)) and not isinstance(seed, str):
        seeds = [_check_seed(s) for s in seed]
        if len(seeds) != runs:
            raise ValueError(f"got {len(seeds)} seeds for {runs} runs; give one seed per run "
                             "or a single integer")
        return seeds
    root = _check_seed(seed)
    return [int(s) for s in np.random.SeedSequence(root).generate_state(runs, dtype=np.uint64)]


def run_many(algorithm, env_or_mdp, runs: int, episodes: int, alpha=0.1, epsilon=0.1,
             gamma: float = 1.0, seed: int | Sequence[int] | None = 0,
             max_steps: int | None = DEFAULT_MAX_STEPS, initial_q=0.0,
             progress: bool = False) -> ManyRunsResult:
    """``runs`` independent runs of ``algorithm`` at once, vectorised over runs with numpy.

    ``algorithm`` is :func:`q_learning`, :func:`sarsa` or :func:`expected_sarsa` (or its name);
    the other arguments are theirs. ``env_or_mdp`` is a ``TabularMDP``, a ``GridWorldEnv`` or a
    toy-text Gymnasium env (converted with :func:`coursekit.mdp.from_gymnasium`; its
    ``max_episode_steps`` applies, other wrappers do not), simulated by :class:`MDPSimulator`.
    ``seed`` is one integer (the run seeds are derived from it, see ``result.seeds``) or one
    seed per run.

    The N runs advance in lock-step: each iteration every unfinished run takes one step, with
    states, actions and Q tables batched over runs (see the module docstring for the random
    numbers). Run r gives bit for bit the result of ``algorithm(env, ..., seed=seeds[r])``.

    Returns a :class:`ManyRunsResult`: ``returns``/``lengths`` (runs, episodes), ``Q`` (runs, S, A).
    """
    method = _method_name(algorithm)
    runs = _check_positive_int("runs", runs)
    episodes, epsilons, alpha, alphas, gamma, max_steps = _check_common(
        episodes, alpha, epsilon, gamma, max_steps)
    seeds = _run_seeds(seed, runs)
    mdp, env_limit = _as_mdp(env_or_mdp, method)
    max_steps = _merge_limits(max_steps, env_limit)
    sim = MDPSimulator(mdp)
    N, S, A = runs, sim.n_states, sim.n_actions
    Q = np.empty((N, S, A))  # C-contiguous, so that Q.reshape(-1) is a view
    Q[:] = _initial_q(initial_q, S, A)
    visits = np.zeros((N, S, A), dtype=np.int64)
    returns, lengths = np.zeros((N, episodes)), np.zeros((N, episodes), dtype=np.int64)
    # Flat views: Q[run, s, a] is Q_flat[(run * S + s) * A + a], one gather per lookup.
    Q_flat, visits_flat = Q.reshape(-1), visits.reshape(-1)
    assert np.shares_memory(Q_flat, Q) and np.shares_memory(visits_flat, visits)
    all_actions = np.arange(A)[:, None]  # rows gathered as (A, n): see _choose

    # The state of the unfinished runs only, in the order of ``live`` (their run numbers).
    live = np.arange(N)
    s = np.full(N, sim.start)  # current state
    ep = np.zeros(N, dtype=np.int64)  # current episode
    n = np.zeros(N, dtype=np.int64)  # steps so far in this episode
    G = np.zeros(N)  # return so far in this episode
    a_next = np.zeros(N, dtype=np.int64)  # SARSA: the action already chosen for this step
    uniforms = _Uniforms(seeds)
    bar = tqdm(total=N * episodes, desc=f"{method} x {N}", disable=not progress)
    t = 0
    while live.size:
        u = uniforms.at(t)
        u = (u if live.size == N else u[live]).T  # (4, n)
        eps = epsilons[ep]
        row = (live * S + s) * A  # Q[run, s, :] is Q_flat[row + all_actions]
        a = _choose(Q_flat[row + all_actions], eps, u[:3])
        if method == "sarsa":  # the first step of an episode chooses; later ones took a'
            a = np.where(n == 0, a, a_next)
        s2, r, terminated = sim.step(s, a, u[3])
        G += r
        n += 1
        truncated = ~terminated & (n >= max_steps) if max_steps is not None \
            else np.zeros_like(terminated)
        sa = row + a
        visits_flat[sa] += 1
        step_size = alphas[ep] if alphas is not None else alpha(visits_flat[sa])
        q_next = Q_flat[(live * S + s2) * A + all_actions]  # Q[run, s', :] as (A, n)
        if method == "q_learning":
            next_value = q_next.max(axis=0)
        elif method == "expected_sarsa":
            next_value = _epsilon_greedy_expectation(q_next, eps)
        else:
            u_next = uniforms.at(t + 1)
            u_next = (u_next if live.size == N else u_next[live]).T
            a_next = _choose(q_next, eps, u_next[:3])
            next_value = q_next[a_next, np.arange(live.size)]
        target = td_target(r, next_value, gamma, terminated)
        q_sa = Q_flat[sa]
        Q_flat[sa] = q_sa + step_size * (target - q_sa)
        s = s2
        t += 1

        done = terminated | truncated
        if done.any():
            returns[live[done], ep[done]] = G[done]
            lengths[live[done], ep[done]] = n[done]
            G[done], n[done], s[done] = 0.0, 0, sim.start
            ep[done] += 1
            bar.update(int(done.sum()))
            unfinished = ep < episodes
            if not unfinished.all():
                live, s, ep, n, G, a_next = (x[unfinished] for x in (live, s, ep, n, G, a_next))
    bar.close()
    policy = greedy_policy(Q.reshape(N * S, A)).reshape(N, S)
    return ManyRunsResult(method, Q, policy, returns, lengths, visits, seeds)
