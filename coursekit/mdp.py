"""Finite Markov decision processes as arrays, and planning by dynamic programming.

Conventions used everywhere in coursekit
-----------------------------------------
* States are integers ``0 .. S-1`` and actions integers ``0 .. A-1``.
* ``mdp.P`` has shape ``(A, S, S)``: ``P[a, s, s2]`` is the probability of moving from ``s`` to
  ``s2`` when taking ``a``. ``mdp.R`` has shape ``(S, A)``: the *expected* reward of taking ``a``
  in ``s``.
* Terminal states have an all-zero row in ``P``: acting in a terminal state ends the episode, so
  nothing follows it. ``R[t, a]`` is what that last action pays (the terminal's reward in the
  AIMA/Berkeley "exit" convention, 0 in Gymnasium's "reward on entry" convention).
* With these conventions the Bellman optimality backup is the single line
  ``Q = R + gamma * (P @ V).T`` and a terminal's value is ``max_a R[t, a]``.

``P`` may be a dense numpy array (small worlds, which students index in the labs) or a
:class:`SuccessorTransitions` with the same shape and meaning, stored as successor lists so that a
10,000-state world costs memory and time linear in the number of states. Both support
``P @ V -> (A, S)`` and ``P[a, s]``, so planning code never needs to know which it has.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "TabularMDP",
    "SuccessorTransitions",
    "from_gymnasium",
    "bellman_backup",
    "q_values",
    "greedy_policy",
    "value_iteration",
    "policy_evaluation",
    "policy_iteration",
    "step_reward_regimes",
    "PlanningResult",
    "Regime",
    "NotConvergingError",
]

#: Worlds with at most this many (A * S * S) entries also get a dense ``P``.
DENSE_LIMIT = 4_000_000


class NotConvergingError(RuntimeError):
    """Planning cannot converge: some values are infinite (see the message for why)."""


# ----------------------------------------------------------------------------------------------
# Transitions stored as successor lists
# ----------------------------------------------------------------------------------------------
class SuccessorTransitions:
    """A transition tensor of shape (A, S, S) stored as K successors per (action, state).

    ``P[a, s, next_states[a, s, k]] += probs[a, s, k]`` for k in 0..K-1. A successor index equal
    to ``S`` (one past the last state) means "the episode ends" and carries no value: that is how
    terminal rows become all zero.

    ``P @ V`` costs O(A * S * K) instead of O(A * S * S) for a dense tensor.
    """

    def __init__(self, next_states: np.ndarray, probs: np.ndarray):
        next_states = np.asarray(next_states, dtype=np.int64)
        probs = np.asarray(probs, dtype=np.float64)
        if next_states.shape != probs.shape or next_states.ndim != 3:
            raise ValueError(
                "next_states and probs must both have shape (A, S, K); got "
                f"{next_states.shape} and {probs.shape}"
            )
        A, S, _ = next_states.shape
        if next_states.min(initial=0) < 0 or next_states.max(initial=0) > S:
            raise ValueError(f"successor indices must lie in 0..{S} ({S} = episode ends)")
        self.next_states = next_states
        self.probs = probs
        self.shape = (A, S, S)
        self.ndim = 3

    def __matmul__(self, V: np.ndarray) -> np.ndarray:
        """Expected next value, shape (A, S): ``sum_s2 P[a, s, s2] * V[s2]``."""
        V_end = np.append(np.asarray(V, dtype=np.float64), 0.0)  # the "episode ends" slot is 0
        return np.einsum("ask,ask->as", self.probs, V_end[self.next_states])

    def toarray(self) -> np.ndarray:
        """The dense (A, S, S) tensor (duplicate successors are added)."""
        A, S, _ = self.next_states.shape
        dense = np.zeros((A, S, S + 1))
        a_idx, s_idx, _ = np.indices(self.next_states.shape)
        np.add.at(dense, (a_idx, s_idx, self.next_states), self.probs)
        return dense[:, :, :S]

    def __array__(self, dtype=None, copy=None):
        dense = self.toarray()
        return dense if dtype is None else dense.astype(dtype)

    def __getitem__(self, index):
        """``P[a, s]`` gives the dense row (length S); other indexing densifies first."""
        if isinstance(index, tuple) and len(index) == 2 and all(np.isscalar(i) for i in index):
            a, s = index
            row = np.zeros(self.shape[2] + 1)
            np.add.at(row, self.next_states[a, s], self.probs[a, s])
            return row[:-1]
        A, S, _ = self.shape
        if A * S * S > DENSE_LIMIT:
            raise IndexError(
                f"this P has shape {self.shape}, too large to densify; index it as P[a, s]"
            )
        return self.toarray()[index]

    def __repr__(self):
        return f"SuccessorTransitions(shape={self.shape}, successors per row={self.probs.shape[2]})"


# ----------------------------------------------------------------------------------------------
# The MDP
# ----------------------------------------------------------------------------------------------
class TabularMDP:
    """A finite MDP with outcome-level dynamics, in the spirit of Gymnasium's toy-text ``P`` dict.

    Parameters
    ----------
    next_states, probs, rewards:
        Arrays of shape (A, S, K): taking action ``a`` in state ``s`` leads with probability
        ``probs[a, s, k]`` to ``next_states[a, s, k]`` and pays ``rewards[a, s, k]``. A successor
        equal to ``S`` means the episode ends (used for terminal states).
    terminal:
        Boolean mask of shape (S,). Terminal states must have no successors.
    start:
        The start state index.
    exit_action:
        ``True`` for the AIMA/Berkeley convention: a terminal's reward is collected by acting in
        it (the "exit" action), which ends the episode. ``False`` for Gymnasium's toy-text
        convention: the reward is paid on entering the terminal and the episode ends there.
    action_names:
        One name per action, for printing and plots.
    """

    def __init__(
        self,
        next_states,
        probs,
        rewards,
        terminal,
        start: int = 0,
        exit_action: bool = True,
        action_names: Sequence[str] | None = None,
    ):
        self.transitions = SuccessorTransitions(next_states, probs)
        rewards = np.asarray(rewards, dtype=np.float64)
        if rewards.shape != self.transitions.next_states.shape:
            raise ValueError(
                f"rewards must have shape (A, S, K) = {self.transitions.next_states.shape}, "
                f"got {rewards.shape}"
            )
        self.outcome_rewards = rewards
        A, S, _ = self.transitions.shape
        self.n_actions, self.n_states = A, S
        self.terminal = np.asarray(terminal, dtype=bool)
        if self.terminal.shape != (S,):
            raise ValueError(f"terminal must be a boolean mask of shape ({S},)")
        if not 0 <= int(start) < S:
            raise ValueError(f"start must be a state index in 0..{S - 1}, got {start}")
        self.start = int(start)
        self.exit_action = bool(exit_action)
        self.action_names = list(action_names) if action_names else [str(a) for a in range(A)]
        if len(self.action_names) != A:
            raise ValueError(f"need {A} action names, got {len(self.action_names)}")

        live = self.transitions.next_states < S
        row_sums = np.where(live, self.transitions.probs, 0.0).sum(-1)  # (A, S)
        bad = ~np.isclose(row_sums, np.where(self.terminal, 0.0, 1.0), atol=1e-9)
        if bad.any():
            a, s = map(int, np.argwhere(bad)[0])
            kind = "a terminal state must have no successors" if self.terminal[s] else (
                "probabilities must sum to 1")
            raise ValueError(
                f"bad transition row: action {a} in state {s} sums to {row_sums[a, s]:.6g}; {kind}"
            )
        # Expected reward R[s, a] = sum_k p_k r_k, stored column-major (a transposed (A, S)
        # array) so that the backup R + gamma * (P @ V).T reads both operands in memory order.
        self.R = np.einsum("ask,ask->as", self.transitions.probs, rewards).T
        self._dense_P = None

    @property
    def P(self):
        """Transition tensor of shape (A, S, S): dense numpy for small worlds, else successor lists."""
        A, S, _ = self.transitions.shape
        if A * S * S > DENSE_LIMIT:
            return self.transitions
        if self._dense_P is None:
            self._dense_P = self.transitions.toarray()
            self._dense_P.flags.writeable = False
        return self._dense_P

    def outcomes(self, state: int, action: int):
        """Possible outcomes of ``action`` in ``state`` as arrays ``(probs, next_states, rewards)``.

        A terminal state has a single outcome whose next state is ``S`` (the episode ends).
        Zero-probability outcomes are dropped.
        """
        p = self.transitions.probs[action, state]
        keep = p > 0
        if not keep.any():  # terminal: the only outcome is the end of the episode
            return (np.ones(1), np.array([self.n_states]),
                    np.array([self.R[state, action]]))
        return p[keep], self.transitions.next_states[action, state][keep], \
            self.outcome_rewards[action, state][keep]

    def __repr__(self):
        return (f"{type(self).__name__}(states={self.n_states}, actions={self.n_actions}, "
                f"terminals={int(self.terminal.sum())})")


def from_gymnasium(env) -> TabularMDP:
    """Build a :class:`TabularMDP` from a toy-text Gymnasium env's ``P`` dict.

    ``env.P[s][a]`` is a list of ``(prob, next_state, reward, terminated)``. Duplicate entries
    for the same next state (FrozenLake lists the same cell twice at edges) are *added*.
    A state is terminal when some transition enters it with ``terminated=True``; as in Gymnasium,
    the reward is paid on entry and the episode ends there (``exit_action=False``).
    Actions keep the env's own order and names are taken from ``env.unwrapped`` where known.
    """
    base = getattr(env, "unwrapped", env)
    if not hasattr(base, "P"):
        raise TypeError(
            f"{type(base).__name__} has no transition dict P; expected a toy-text env such as "
            "FrozenLake-v1 or CliffWalking-v1"
        )
    S, A = int(base.observation_space.n), int(base.action_space.n)
    # Merge duplicates: {(s, a): {s2: [prob, prob * reward]}}.
    merged, terminal = {}, np.zeros(S, dtype=bool)
    for s in range(S):
        for a in range(A):
            row = merged.setdefault((s, a), {})
            for prob, s2, reward, done in base.P[s][a]:
                entry = row.setdefault(int(s2), [0.0, 0.0])
                entry[0] += prob
                entry[1] += prob * reward
                if done:
                    terminal[int(s2)] = True
    K = max(len(row) for row in merged.values())
    next_states = np.full((A, S, K), S, dtype=np.int64)
    probs = np.zeros((A, S, K))
    rewards = np.zeros((A, S, K))
    for (s, a), row in merged.items():
        if terminal[s]:
            continue  # the episode is over: no successors
        for k, (s2, (p, pr)) in enumerate(sorted(row.items())):
            next_states[a, s, k], probs[a, s, k] = s2, p
            rewards[a, s, k] = pr / p if p > 0 else 0.0
    isd = getattr(base, "initial_state_distrib", getattr(base, "isd", None))
    start = int(np.argmax(isd)) if isd is not None else 0
    names = {"FrozenLakeEnv": ["left", "down", "right", "up"],
             "CliffWalkingEnv": ["up", "right", "down", "left"]}.get(type(base).__name__)
    return TabularMDP(next_states, probs, rewards, terminal, start=start, exit_action=False,
                      action_names=names)


# ----------------------------------------------------------------------------------------------
# Bellman backups
# ----------------------------------------------------------------------------------------------
def _check_gamma(gamma: float) -> float:
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}")
    return float(gamma)


def q_values(mdp: TabularMDP, V: np.ndarray, gamma: float) -> np.ndarray:
    """Action values from state values, shape (S, A): ``Q = R + gamma * P V`` (S&B eq. 4.6)."""
    return mdp.R + gamma * (mdp.transitions @ V).T


def bellman_backup(mdp: TabularMDP, V: np.ndarray, gamma: float) -> np.ndarray:
    """One Bellman optimality backup, ``V'(s) = max_a Q(s, a)`` (S&B eq. 4.10, AIMA eq. 17.6)."""
    return q_values(mdp, V, gamma).max(axis=1)


def greedy_policy(Q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The greedy deterministic policy, shape (S,): for each state the first action whose value
    is within ``tol`` of the best, so that float round-off never decides a tie."""
    Q = np.asarray(Q, dtype=np.float64)
    return np.argmax(Q >= Q.max(axis=1, keepdims=True) - tol, axis=1)


@dataclass
class PlanningResult:
    """What a planning algorithm returns.

    ``V`` (S,), ``Q`` (S, A), ``policy`` (S,) greedy actions, ``iterations`` (sweeps for value
    iteration, improvement steps for policy iteration) and ``history``: for value iteration the
    values before each sweep, ``history[k]`` = V after k sweeps (shape (iterations + 1, S));
    for policy iteration the sequence of policies.
    """

    V: np.ndarray
    Q: np.ndarray
    policy: np.ndarray
    iterations: int
    history: np.ndarray | list = field(repr=False, default_factory=list)


def _can_avoid_terminals(mdp: TabularMDP):
    """States from which some policy stays away from terminals forever, and the actions that do.

    The largest set C of non-terminal states such that every state in C has an action all of
    whose outcomes stay in C (a greatest fixed point). Returns ``(C, ok)`` with ``ok[a, s]`` true
    when action a keeps s inside C.
    """
    nxt, p = mdp.transitions.next_states, mdp.transitions.probs
    C = ~mdp.terminal
    while True:
        inside = np.append(C, False)  # ending the episode leaves C
        ok = ((p == 0) | inside[nxt]).all(axis=2) & C  # (A, S)
        C_new = ok.any(axis=0)
        if (C_new == C).all():
            return C, ok
        C = C_new


def _divergence_message(mdp: TabularMDP, V: np.ndarray, V_before: np.ndarray, sweeps: int):
    """Why undiscounted value iteration is not converging, or None if no proof of divergence yet."""
    C, ok = _can_avoid_terminals(mdp)
    paying = ok & (mdp.R.T > 0)
    growing = C & (V - V_before > 1e-9)
    if paying.any() and growing.any():
        s = int(np.argmax(np.where(growing, V, -np.inf)))
        return (
            f"value iteration with gamma = 1 diverges: after {sweeps} sweeps the value of state "
            f"{s} is {V[s]:.4g} and still growing. From that state the agent can avoid every "
            "terminal forever while collecting positive reward (e.g. a positive step reward), so "
            "the undiscounted values are infinite. Use a discount gamma < 1."
        )
    return None


def value_iteration(
    mdp: TabularMDP,
    gamma: float = 1.0,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    V0: np.ndarray | None = None,
    keep_history: bool = True,
) -> PlanningResult:
    """Value iteration, AIMA Figure 17.4 / Sutton & Barto section 4.4.

    AIMA's pseudo-code, with the loop over states done by one vectorised backup::

        repeat
            U <- U';  delta <- 0
            for each state s:  U'[s] <- max_a sum_s' P(s' | s, a) [R(s, a, s') + gamma U[s']]
            delta <- max_s |U'[s] - U[s]|
        until delta < tol

    Two differences from the figure, both on purpose. The stopping rule is ``delta < tol``, an
    absolute bound on the last change, rather than AIMA's ``delta < eps (1 - gamma) / gamma``,
    which is zero (never met) for the undiscounted worlds of the course. And with ``gamma = 1``
    value iteration converges only on *proper* MDPs (every optimal policy reaches a terminal):
    when some states can collect reward forever (say a positive step reward) the values grow
    without bound, so every 1000 sweeps this is checked and raised as
    :class:`NotConvergingError` instead of looping until ``max_iter``.
    """
    gamma = _check_gamma(gamma)
    V = np.zeros(mdp.n_states) if V0 is None else np.array(V0, dtype=np.float64)
    history = [V] if keep_history else []
    V_checkpoint = V
    for sweep in range(1, max_iter + 1):
        V_new = bellman_backup(mdp, V, gamma)
        delta = np.abs(V_new - V).max()
        V = V_new
        if keep_history:
            history.append(V)
        if delta < tol:
            break
        if gamma == 1.0 and sweep % 1000 == 0:
            message = _divergence_message(mdp, V, V_checkpoint, sweep)
            if message:
                raise NotConvergingError(message)
            V_checkpoint = V
    else:
        raise NotConvergingError(
            f"value iteration did not converge in {max_iter} sweeps (last change {delta:.3g} > "
            f"tol {tol:g}); with gamma = 1 some values may be infinite: try gamma < 1"
        )
    Q = q_values(mdp, V, gamma)
    return PlanningResult(V=V, Q=Q, policy=greedy_policy(Q), iterations=sweep,
                          history=np.array(history) if keep_history else history)


def _policy_matrix(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """A policy as action probabilities of shape (S, A); accepts (S,) actions or (S, A) probabilities."""
    policy = np.asarray(policy)
    S, A = mdp.n_states, mdp.n_actions
    if policy.shape == (S,):
        if not np.issubdtype(policy.dtype, np.integer) or policy.min() < 0 or policy.max() >= A:
            raise ValueError(f"a deterministic policy must hold integer actions in 0..{A - 1}")
        pi = np.zeros((S, A))
        pi[np.arange(S), policy] = 1.0
        return pi
    if policy.shape == (S, A):
        if (policy < 0).any() or not np.allclose(policy.sum(axis=1), 1.0):
            raise ValueError("a stochastic policy of shape (S, A) must have rows of probabilities")
        return policy.astype(np.float64)
    raise ValueError(f"policy must have shape ({S},) or ({S}, {A}), got {policy.shape}")


def policy_evaluation(
    mdp: TabularMDP,
    policy: np.ndarray,
    gamma: float = 1.0,
    method: str = "exact",
    sweeps: int | None = None,
    tol: float = 1e-10,
    V0: np.ndarray | None = None,
) -> np.ndarray:
    """State values ``V_pi`` of a policy (S&B section 4.1, AIMA section 17.3).

    ``policy`` is (S,) actions or (S, A) probabilities.

    * ``method="exact"`` solves the linear system ``(I - gamma P_pi) V = R_pi`` (AIMA eq. 17.10
      in matrix form), with ``P_pi`` built sparse from the successor lists: a dense solve for
      small worlds, a sparse LU (SciPy) beyond ``DENSE_LIMIT`` entries, so that a 100x100 grid
      needs megabytes, not the gigabytes of a dense ``P``. With ``gamma = 1`` the policy must
      reach a terminal from every state.
    * ``method="iterative"`` applies ``V <- R_pi + gamma P_pi V`` (S&B eq. 4.5): exactly
      ``sweeps`` times if given, otherwise until the change is below ``tol``.
    """
    gamma = _check_gamma(gamma)
    pi = _policy_matrix(mdp, policy)
    R_pi = (pi * mdp.R).sum(axis=1)
    if method == "iterative":
        V = np.zeros(mdp.n_states) if V0 is None else np.array(V0, dtype=np.float64)
        for _ in range(sweeps if sweeps is not None else 1_000_000):
            V_new = R_pi + gamma * (pi * (mdp.transitions @ V).T).sum(axis=1)
            delta = np.abs(V_new - V).max()
            V = V_new
            if sweeps is None and delta < tol:
                return V
        if sweeps is None:
            raise NotConvergingError("iterative policy evaluation did not converge; use gamma < 1")
        return V
    if method != "exact":
        raise ValueError(f"method must be 'exact' or 'iterative', got {method!r}")
    from scipy import sparse  # imported here: SciPy takes longer to import than the rest
    from scipy.sparse import linalg as sparse_linalg

    S = mdp.n_states
    P_pi = _policy_transitions(mdp, pi)  # (S, S) sparse, never the dense (A, S, S) tensor
    I_minus_gamma_P = sparse.identity(S, format="csc") - gamma * P_pi
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sparse_linalg.MatrixRankWarning)
        if S * S <= DENSE_LIMIT:
            dense = I_minus_gamma_P.toarray()
            try:
                V = np.linalg.solve(dense, R_pi)
            except np.linalg.LinAlgError:
                V = None
            singular = V is None or np.linalg.cond(dense) > 1e12
        else:  # beyond the dense limit a sparse LU keeps the cost near-linear in S
            V = sparse_linalg.spsolve(I_minus_gamma_P.tocsc(), R_pi)
            singular = not np.isfinite(V).all() or not np.allclose(
                I_minus_gamma_P @ V, R_pi, rtol=1e-8, atol=1e-8 * max(1.0, np.abs(R_pi).max()))
    if singular or not np.isfinite(V).all():
        raise NotConvergingError(
            "the policy's values are not finite: with gamma = 1, some states never reach a "
            "terminal state under this policy. Use gamma < 1 or a policy that always terminates."
        )
    return V


def _policy_transitions(mdp: TabularMDP, pi: np.ndarray):
    """``P_pi[s, s2] = sum_a pi(a | s) P[a, s, s2]`` as a sparse (S, S) matrix (SciPy CSC)."""
    nxt, p = mdp.transitions.next_states, mdp.transitions.probs  # (A, S, K)
    from scipy import sparse

    S = mdp.n_states
    weight = pi.T[:, :, None] * p  # (A, S, K)
    rows = np.broadcast_to(np.arange(S)[None, :, None], nxt.shape)
    live = (nxt < S) & (weight != 0)  # successor S means "the episode ends": no value follows
    return sparse.csc_matrix((weight[live], (rows[live], nxt[live])), shape=(S, S))


def _proper_policy(mdp: TabularMDP) -> np.ndarray:
    """A policy that reaches a terminal from every state that can reach one at all.

    Backward breadth-first search from the terminals: each state takes an action that has a
    positive chance of moving one level closer. Policy iteration with gamma = 1 must start from
    such a proper policy (Bertsekas & Tsitsiklis, Neuro-Dynamic Programming, section 2.2).
    """
    S = mdp.n_states
    nxt, p = mdp.transitions.next_states, mdp.transitions.probs
    level = np.where(mdp.terminal, 0, np.iinfo(np.int64).max)
    policy = np.zeros(S, dtype=np.int64)
    for depth in range(1, S + 1):
        known = np.append(level < depth, False)  # the end-of-episode slot is not a state
        hits = ((p > 0) & known[nxt]).any(axis=2)  # (A, S): action a can reach a known state
        new = (level == np.iinfo(np.int64).max) & hits.any(axis=0)
        if not new.any():
            break
        policy[new] = np.argmax(hits[:, new], axis=0)
        level[new] = depth
    return policy


def policy_iteration(
    mdp: TabularMDP,
    gamma: float = 1.0,
    policy0: np.ndarray | None = None,
    max_iter: int = 10_000,
) -> PlanningResult:
    """Policy iteration, AIMA Figure 17.7 / Sutton & Barto section 4.3.

    Alternates exact policy evaluation and greedy improvement until the policy is stable. A state
    changes its action only when another action is better by more than 1e-12, so ties cannot make
    it cycle. With ``gamma = 1`` the default initial policy is a proper one (see
    :func:`_proper_policy`). ``history`` holds the policy of every iteration.
    """
    gamma = _check_gamma(gamma)
    policy = _proper_policy(mdp) if policy0 is None else np.array(policy0, dtype=np.int64)
    history = [policy.copy()]
    for it in range(1, max_iter + 1):
        V = policy_evaluation(mdp, policy, gamma)
        Q = q_values(mdp, V, gamma)
        best = greedy_policy(Q)
        current = Q[np.arange(mdp.n_states), policy]
        improve = Q[np.arange(mdp.n_states), best] > current + 1e-12
        if not improve.any():
            return PlanningResult(V=V, Q=Q, policy=greedy_policy(Q), iterations=it,
                                  history=history)
        policy = np.where(improve, best, policy)
        history.append(policy.copy())
    raise NotConvergingError(f"policy iteration did not stabilise in {max_iter} iterations")


# ----------------------------------------------------------------------------------------------
# Step-reward regimes
# ----------------------------------------------------------------------------------------------
@dataclass
class Regime:
    """An interval of step rewards ``(low, high)`` over which ``policy`` stays optimal."""

    low: float
    high: float
    policy: np.ndarray

    def __repr__(self):
        return f"Regime(low={self.low:.6f}, high={self.high:.6f})"


def _affine_values(mdp0, mdp1, policy, gamma):
    """V(r) = v0 + r v1 and Q(r) = q0 + r q1 for a fixed policy, from the worlds at r = 0 and 1."""
    R1 = mdp1.R - mdp0.R
    pi = _policy_matrix(mdp0, policy)
    P = mdp0.transitions.toarray()
    A_mat = np.eye(mdp0.n_states) - gamma * np.einsum("sa,ast->st", pi, P)
    v0 = np.linalg.solve(A_mat, (pi * mdp0.R).sum(1))
    v1 = np.linalg.solve(A_mat, (pi * R1).sum(1))
    q0 = mdp0.R + gamma * (mdp0.transitions @ v0).T
    q1 = R1 + gamma * (mdp0.transitions @ v1).T
    return q0, q1


def _optimal_interval(mdp0, mdp1, policy, gamma, r):
    """The largest interval around ``r`` on which ``policy`` is optimal (solving linear inequalities)."""
    q0, q1 = _affine_values(mdp0, mdp1, policy, gamma)
    S = np.arange(mdp0.n_states)
    # policy optimal at r'  <=>  d0 + r' d1 >= 0 for all (s, a)
    d0 = q0[S, policy][:, None] - q0
    d1 = q1[S, policy][:, None] - q1
    live = ~mdp0.terminal[:, None] & (np.abs(d1) > 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = -d0 / d1
    lo = cross[live & (d1 > 0)]
    hi = cross[live & (d1 < 0)]
    return (lo.max() if lo.size else -np.inf), (hi.min() if hi.size else np.inf)


def step_reward_regimes(
    make_world: Callable[[float], TabularMDP],
    low: float,
    high: float,
    gamma: float = 1.0,
) -> list[Regime]:
    """Exact intervals of step reward over which the optimal policy stays the same.

    ``make_world(r)`` builds the MDP with step reward ``r``; its rewards must depend on ``r``
    affinely and its transitions not at all (true of every :class:`~coursekit.gridworld.GridWorld`).
    For a fixed policy the values are affine in ``r`` (``V = (I - gamma P_pi)^-1 (R0 + r R1)``), so
    the policy stays optimal on the interval where ``Q(s, pi(s)) >= Q(s, a)`` for all ``(s, a)``:
    a set of linear inequalities whose end points are where two actions' Q-values cross. Walking
    from ``low`` to ``high`` from one breakpoint to the next gives every regime, to round-off
    accuracy (about 1e-12), without scanning a grid of values. On the 4x3 world this gives the
    breakpoints of AIMA 4th ed. Figure 16.2 (-1.6497, -0.7311, -0.4526, -0.0274) and the 3rd
    edition's -0.0850 and -0.0221, plus narrower regimes the books do not draw.

    With ``gamma = 1`` the range must stay at or below 0: a positive step reward makes the
    undiscounted values infinite.
    """
    gamma = _check_gamma(gamma)
    if not low < high:
        raise ValueError(f"need low < high, got low={low}, high={high}")
    if gamma == 1.0 and high > 0:
        raise ValueError(f"with gamma = 1 the step rewards must be <= 0 (a positive step reward "
                         f"gives infinite values); got high={high}. Use gamma < 1.")
    mdp0, mdp1, mdp2 = make_world(0.0), make_world(1.0), make_world(2.0)
    if not np.allclose(mdp0.transitions.toarray(), mdp1.transitions.toarray()):
        raise ValueError("make_world(r) must change only the rewards, not the transitions")
    if not np.allclose(mdp2.R - mdp0.R, 2 * (mdp1.R - mdp0.R)):
        raise ValueError("make_world(r) must make rewards depend affinely on the step reward r")

    regimes: list[Regime] = []
    r = float(low)
    while r < high:
        step = min(1e-6, (high - r) / 2)
        while True:  # find the policy just above r; shrink the probe if it jumped a regime
            probe = r + step
            policy = policy_iteration(make_world(probe), gamma).policy
            lo, hi = _optimal_interval(mdp0, mdp1, policy, gamma, probe)
            if lo <= r + 1e-9 or step < 1e-13:
                break
            step /= 16
        if hi > high - 1e-12 * max(1.0, abs(high)):
            hi = high  # round-off around the end point is not a regime of its own
        if not hi > r:
            raise RuntimeError(f"step_reward_regimes made no progress at r = {r!r}")
        if regimes and np.array_equal(regimes[-1].policy, policy):
            regimes[-1].high = hi
        else:
            regimes.append(Regime(low=r, high=hi, policy=policy))
        r = hi
    return regimes
