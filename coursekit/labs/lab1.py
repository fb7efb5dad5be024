"""Lab 1, MDPs and value iteration: reference answers and public checks.

Students import ``check`` from here (``check("q1", q_from_values)``). The grader uses the same
questions plus the hidden cases of the solution notebook.
"""

from __future__ import annotations

import numpy as np

from coursekit import mdp
from coursekit.checking import Case, Lab, compare, time_limit
from coursekit.gridworld import (
    bridge_grid,
    discount_grid,
    follow_policy,
    frozen_lake,
    random_gridworld,
    robot_in_a_room,
)

lab = Lab("lab1_mdp")
check = lab.check

PLANNING = ["coursekit.mdp.q_values", "coursekit.mdp.bellman_backup",
            "coursekit.mdp.value_iteration", "coursekit.mdp.policy_evaluation",
            "coursekit.mdp.policy_iteration", "coursekit.mdp.greedy_policy"]


def _state_words(world):
    def where(index):
        s = int(index[0])
        row, col = world.cell(s)
        text = f"state {s} (row {row}, col {col})"
        return text + (f", action {world.action_names[index[1]]}" if len(index) > 1 else "")
    return where


def _world_of(case):
    return _state_words(case.args[0]) if case.args and hasattr(case.args[0], "cell") else None


# -- q1: one Bellman backup ----------------------------------------------------------------------
@lab.question("q1", name="q_from_values", points=2, forbid=PLANNING, where=_world_of,
              title="Q-values from state values (one Bellman backup)")
def q1(world, V, gamma):
    return mdp.q_values(world, V, gamma)


@q1.public_cases
def _():
    room = robot_in_a_room()
    V = np.linspace(-1, 1, room.n_states)
    return [
        Case(room, np.zeros(room.n_states), 1.0, description="4x3 world, V = 0, gamma = 1"),
        Case(room, V, 0.9, description="4x3 world, V from -1 to 1, gamma = 0.9"),
        Case(discount_grid(), np.ones(discount_grid().n_states), 0.5,
             description="discount grid, V = 1, gamma = 0.5"),
    ]


# -- q2: value iteration ---------------------------------------------------------------------------
VI_ATOL = 1e-4  # value iteration's values against the reference's (tol 1e-12)
VI_TIME_LIMIT = 10.0  # s per case in check(): a correct value_iteration needs ~0.03 s on each


def run_value_iteration(answer, world, gamma, **kwargs):
    """q2's harness: ``answer(world, gamma, **kwargs)``; on a case with a ``history`` the
    answer gets a :class:`SweepLimit` as its history list (one that stops a run that does not
    converge) and the harness returns ``(V, the list it filled)``."""
    if "history" not in kwargs:
        return answer(world, gamma, **kwargs)
    history = SweepLimit(gamma)
    V = answer(world, gamma, **{**kwargs, "history": history})
    return V, list(history)


def _history_message(world, gamma, V, history):
    """``None`` if ``history`` holds V_0 = 0 and the values after every sweep, the last of
    them the ``V`` returned (the text: "history[k] = V_k"); else a sentence saying what is
    wrong."""
    ask = "append V_0 and the values after every sweep to it (history[k] = V_k)"
    if not isinstance(history, list) or not history:
        return f"value_iteration was given a list as history and left it empty: {ask}"
    S = world.n_states
    for k, item in enumerate(history):
        item = np.asarray(item)
        if item.shape != (S,) or item.dtype.kind not in "iuf" or not np.isfinite(item).all():
            return (f"history[{k}] is not {S} finite numbers (shape {item.shape}, dtype "
                    f"{item.dtype}): history[k] is V_k, the values after k sweeps")
    H = np.array(history, dtype=np.float64)  # (K, S): row k is V_k
    if len(H) > 1 and np.all(H == H[-1]) and np.any(H[-1] != 0):
        return ("every entry of history is the same array, the final values: append the new "
                "values of each sweep (V_new), not one array that is then updated in place")
    if np.any(H[0] != 0):
        return f"history[0] is not V_0, all zeros: {ask}"
    if len(H) == 1:
        return f"history holds only V_0: {ask}"
    # every V_{k+1} is one Bellman backup of V_k: max_a R(s, a) + gamma sum_s2 P(s2|s, a) V_k(s2)
    backups = (world.R[None] + gamma * np.einsum("ast,kt->ksa", world.P, H[:-1])).max(axis=2)
    wrong = np.abs(H[1:] - backups) > 1e-8 * np.maximum(1.0, np.abs(backups))
    if wrong.any():
        k, s = (int(i) for i in np.argwhere(wrong)[0])
        return (f"history[{k + 1}] is not one sweep from history[{k}] (at "
                f"{_state_words(world)((s,))}: one backup gives {backups[k, s]:.6g}, "
                f"history[{k + 1}] holds {H[k + 1, s]:.6g}): {ask}, once per sweep")
    if compare(np.asarray(V, dtype=np.float64), H[-1], atol=1e-9) is not None:
        return "the last entry of history is not the V value_iteration returned: append the " \
               "values of the last sweep too"
    return None


def _value_iteration_judge(case, expected, got):
    """The values compared with the reference's; on a case with a history list, the history
    too (the harness returns ``(V, history)`` there)."""
    where = _world_of(case)
    if "history" not in case.kwargs:
        return compare(expected, got, VI_ATOL, where)
    if not (isinstance(got, tuple) and len(got) == 2):
        return "the answer could not be read back with its history"
    V, history = got
    return compare(expected[0], V, VI_ATOL, where) or \
        _history_message(case.args[0], case.args[1], V, history)


@lab.question("q2", name="value_iteration", points=3, forbid=PLANNING,
              judge=_value_iteration_judge, harness=run_value_iteration, uses=["q1"],
              time_limit=VI_TIME_LIMIT, slow_hint=(
                  "a correct one takes well under a second: it probably never stops. With gamma < 1 every sweep shrinks the largest "
                  "change by a factor gamma, so a correct one stops after a few hundred "
                  "sweeps. Values that keep growing become inf and then NaN, and "
                  "np.abs(nan) < tol is never true: check each sweep (the max over actions) "
                  "and the stopping test"),
              title="Value iteration")
def q2(world, gamma, tol=1e-8, history=None):
    result = mdp.value_iteration(world, gamma, tol=1e-12, keep_history=history is not None)
    if history is not None:
        history.extend(result.history)
    return result.V


@q2.public_cases
def _():
    return [
        Case(robot_in_a_room(), 1.0, description="4x3 world, gamma = 1 (AIMA Figure 17.3)"),
        Case(robot_in_a_room(step_reward=-0.1), 0.9, description="4x3 world, r = -0.1, gamma = 0.9"),
        Case(frozen_lake("4x4"), 0.99, description="FrozenLake 4x4, gamma = 0.99"),
        Case(robot_in_a_room(), 0.9, history=[],
             description="4x3 world, gamma = 0.9, with a history list to fill"),
    ]


# -- q3: greedy policy -----------------------------------------------------------------------------
def _first_best_judge(case, expected, got):
    """The comparison, and on a tie answered with another of the best actions, a sentence
    saying so."""
    message = compare(expected, got, atol=0)
    got = np.asarray(got)
    if message is None or got.shape != expected.shape or got.dtype.kind not in "iuf":
        return message
    Q = np.asarray(case.args[0], dtype=np.float64)
    for s in np.flatnonzero(got != expected):
        best = np.flatnonzero(Q[s] >= Q[s].max() - 1e-9)
        if len(best) > 1 and got[s] in best:
            return (f"state {s}: actions {best.tolist()} tie for the best value {Q[s].max():g}; "
                    f"the first of them is {best[0]}, you returned {got[s]:g} (on a tie, "
                    f"return the lowest action number)")
    return message


@lab.question("q3", name="greedy_policy", points=1, forbid=PLANNING, judge=_first_best_judge,
              title="The greedy policy of Q")
def q3(Q):
    return mdp.greedy_policy(Q)


@q3.public_cases
def _():
    rng = np.random.default_rng(1)
    return [Case(np.array([[0.0, 1.0, 0.5, -1.0], [2.0, 0.0, 0.0, 0.0]]),
                 description="a 2-state Q table"),
            Case(np.array([[1.0, 3.0, 3.0, 0.0], [2.0, 2.0, 2.0, 2.0], [0.0, -1.0, 0.0, 5.0]]),
                 description="ties: the first of the best actions"),
            Case(rng.normal(size=(11, 4)), description="a random 11x4 Q table")]


# -- q4: policy evaluation -------------------------------------------------------------------------
@lab.question("q4", name="policy_evaluation", points=2, forbid=PLANNING, where=_world_of,
              title="Exact policy evaluation")
def q4(world, policy, gamma):
    return mdp.policy_evaluation(world, policy, gamma)


@q4.public_cases
def _():
    room = robot_in_a_room()
    best = mdp.value_iteration(room, 1.0).policy
    return [Case(room, best, 1.0, description="4x3 world, the optimal policy, gamma = 1"),
            Case(room, np.full(room.n_states, 3), 0.9, description="4x3 world, always left, gamma = 0.9")]


# -- q5: policy iteration --------------------------------------------------------------------------
def _policy_is_optimal(case, expected_policy, got):
    world, gamma = case.args[0], case.args[1]
    got = np.asarray(got)
    if got.shape != (world.n_states,) or got.dtype.kind not in "iu":
        return f"expected an integer array of shape ({world.n_states},), got shape {got.shape} " \
               f"and dtype {got.dtype}"
    if got.min() < 0 or got.max() >= world.n_actions:
        return f"actions must lie in 0..{world.n_actions - 1}"
    optimal = mdp.policy_evaluation(world, expected_policy, gamma)
    try:
        value = mdp.policy_evaluation(world, got, gamma)
    except mdp.NotConvergingError:
        return "your policy never reaches a terminal from some state"
    worst = int(np.argmax(optimal - value))
    if optimal[worst] - value[worst] > 1e-6:
        row, col = world.cell(worst)
        return (f"not optimal: at state {worst} (row {row}, col {col}) your policy is worth "
                f"{value[worst]:.4f}, the optimal value is {optimal[worst]:.4f}")
    return None


@lab.question("q5", name="policy_iteration", points=2, forbid=PLANNING, judge=_policy_is_optimal,
              uses=["q1", "q3", "q4"], time_limit=VI_TIME_LIMIT, slow_hint=(
                  "a correct one takes well under a second: it probably never stops. Policy iteration ends when no action changes: "
                  "change an action only where the greedy one is better by more than 1e-12, "
                  "or two equally good actions can swap back and forth forever"),
              title="Policy iteration")
def q5(world, gamma):
    return mdp.policy_iteration(world, gamma).policy


@q5.public_cases
def _():
    return [Case(robot_in_a_room(), 0.99, description="4x3 world, gamma = 0.99"),
            Case(discount_grid(), 0.9, description="discount grid, gamma = 0.9")]


# -- q6, q7: analysis (Berkeley CS188 Project 3 style) ---------------------------------------------
NOT_POSSIBLE = "NOT POSSIBLE"
MAX_SWEEPS = 10_000  # value iteration with gamma < 1 on these worlds needs a few hundred
PLAN_TIME_LIMIT = 10.0  # s; a correct value_iteration plans these worlds in milliseconds
_CONVERGE = ("With gamma < 1 every sweep shrinks the error by a factor gamma, so a correct "
             "value_iteration stops after a few hundred: check that yours passes gamma to "
             "q_from_values and stops once the largest change is below tol")


class SweepLimit(list):
    """A ``history`` list for value_iteration that stops a run that does not converge.

    ``value_iteration(world, gamma, history=SweepLimit(gamma))`` appends every sweep's values
    to it; after ``MAX_SWEEPS`` sweeps it raises :class:`coursekit.mdp.NotConvergingError`
    with a sentence saying so, instead of letting the notebook hang. A value_iteration that
    never appends is not stopped that way, so used as a context manager it also sets a time
    limit (:func:`coursekit.checking.time_limit`) on the block::

        with SweepLimit(gamma) as history:
            V = value_iteration(world, gamma, history=history)
    """

    def __init__(self, gamma, max_sweeps: int = MAX_SWEEPS, seconds: float | None = None):
        super().__init__()
        self.gamma, self.max_sweeps = gamma, max_sweeps
        self.seconds = PLAN_TIME_LIMIT if seconds is None else seconds
        self._limit = None

    def append(self, V):
        if len(self) > self.max_sweeps:
            largest = float(np.max(np.abs(V))) if np.size(V) else 0.0
            raise mdp.NotConvergingError(
                f"value_iteration has not converged after {self.max_sweeps:,} sweeps "
                f"(gamma = {self.gamma:g}; the largest value is now {largest:.3g}). {_CONVERGE}")
        super().append(V)

    def _out_of_time(self) -> mdp.NotConvergingError:
        filled = (f"after {len(self):,} sweeps (the largest value is now "
                  f"{float(np.max(np.abs(self[-1]))):.3g})" if self else
                  "and it has appended nothing to history (the text asks it to append V_0 "
                  "and the values after every sweep)")
        return mdp.NotConvergingError(
            f"value_iteration has not returned within {self.seconds:g} s (gamma = "
            f"{self.gamma:g}) {filled}. {_CONVERGE}")

    def __enter__(self):
        self._limit = time_limit(self.seconds, self._out_of_time)
        self._limit.__enter__()
        return self

    def __exit__(self, *exc):
        limit, self._limit = self._limit, None
        return limit.__exit__(*exc)


def _parameters(answer, names):
    """The answer as a tuple of floats, NOT_POSSIBLE, or a message saying what was expected."""
    if isinstance(answer, str):
        if answer.strip().upper().replace("_", " ") == NOT_POSSIBLE:
            return NOT_POSSIBLE
        return f"expected a tuple ({', '.join(names)}) or NOT_POSSIBLE, got the string {answer!r}"
    if not isinstance(answer, (tuple, list)) or len(answer) != len(names) or not all(
            isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
            for x in answer):
        return f"expected a tuple ({', '.join(names)}) of numbers or the string {NOT_POSSIBLE!r}"
    return tuple(float(x) for x in answer)


def _discount_grid_judge(target_exit, risky, possible=True):
    """Judge an answer (discount, noise, step_reward) for the discount grid."""
    def judge(answer):
        params = _parameters(answer, ["discount", "noise", "step_reward"])
        if isinstance(params, str) and params != NOT_POSSIBLE:
            return params
        if params == NOT_POSSIBLE:
            return None if not possible else "it is possible: find discount, noise and step reward"
        gamma, noise, step = params
        if not (0 <= gamma < 1 and 0 <= noise <= 1):
            return "need 0 <= discount < 1 and 0 <= noise <= 1"
        world = discount_grid(step_reward=step, noise=noise)
        policy = mdp.value_iteration(world, gamma, tol=1e-10, keep_history=False).policy
        path, end = follow_policy(world, policy)
        took_risk = any(row == 3 and col > 0 for row, col in path)
        what = {"a": "the close exit (+1)", "b": "the distant exit (+10)", "x": "the cliff",
                None: "no exit (it keeps walking)"}[end]
        if end != target_exit or (target_exit is not None and took_risk != risky):
            route = "along the cliff" if took_risk else "the safe way round"
            return f"with these settings the agent goes to {what}, " + (
                route if end in ("a", "b") else "") + f" (path {path[:8]}...)"
        return None
    return judge


_ANALYSIS = {
    "q6a": ("answer_6a", "a", True, "prefer the close exit (+1), risking the cliff (-10)"),
    "q6b": ("answer_6b", "a", False, "prefer the close exit (+1), avoiding the cliff"),
    "q6c": ("answer_6c", "b", True, "prefer the distant exit (+10), risking the cliff"),
    "q6d": ("answer_6d", "b", False, "prefer the distant exit (+10), avoiding the cliff"),
    "q6e": ("answer_6e", None, False, "avoid both exits and the cliff (never end)"),
}
for _qid, (_name, _exit, _risky, _title) in _ANALYSIS.items():
    lab.question(_qid, name=_name, points=1, kind="value", title=_title)(
        _discount_grid_judge(_exit, _risky))


def _bridge_judge(answer):
    params = _parameters(answer, ["discount", "noise"])
    if params == NOT_POSSIBLE:
        return "it is possible: one of the two changes makes the agent cross"
    if isinstance(params, str):
        return params
    gamma, noise = params
    if (gamma != 0.9) == (noise != 0.2):
        return "change exactly one of discount (0.9) and noise (0.2)"
    if not (0 <= gamma < 1 and 0 <= noise <= 1):
        return "need 0 <= discount < 1 and 0 <= noise <= 1"
    world = bridge_grid(noise=noise)
    policy = mdp.value_iteration(world, gamma, tol=1e-10, keep_history=False).policy
    path, end = follow_policy(world, policy)
    return None if end == "b" else "with these settings the agent does not cross the bridge"


lab.question("q7", name="answer_bridge", points=1, kind="value",
             title="Bridge grid: cross the bridge by changing one parameter")(_bridge_judge)


def _bridge_discount_only(answer):
    """With noise 0.2 no discount makes the agent cross (tests/test_lab1.py scans them all)."""
    params = _parameters(answer, ["discount"])
    if params == NOT_POSSIBLE:
        return None
    if isinstance(params, str) and not isinstance(answer, (int, float)):
        return params
    return "look again: try several discounts with noise 0.2 and see where the agent goes"


lab.question("q8", name="answer_bridge_discount", points=1, kind="value",
             title="Bridge grid: cross the bridge with noise 0.2 by changing only the discount")(
    _bridge_discount_only)

__all__ = ["check", "follow_policy", "NOT_POSSIBLE", "SweepLimit", "random_gridworld"]
