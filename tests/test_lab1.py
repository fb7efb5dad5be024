"""Lab 1's checks: judges of the analysis questions and the student-facing check()."""

import numpy as np
import pytest

from coursekit import mdp
from coursekit.gridworld import bridge_grid
from coursekit.labs.lab1 import NOT_POSSIBLE, check, follow_policy, lab


def test_no_discount_crosses_the_bridge_with_noise():
    """Q8's answer is NOT POSSIBLE: scan the discounts."""
    world = bridge_grid(noise=0.2)
    for gamma in np.linspace(0.0, 0.999, 300):
        policy = mdp.value_iteration(world, gamma, keep_history=False).policy
        assert follow_policy(world, policy)[1] != "b", gamma
    assert lab["q8"].reference(NOT_POSSIBLE) is None
    assert lab["q8"].reference("not_possible") is None
    assert lab["q8"].reference(0.99) is not None


@pytest.mark.parametrize("qid, right, wrong", [
    ("q6a", (0.3, 0.0, 0.0), (0.9, 0.0, 0.0)),
    ("q6b", (0.3, 0.2, 0.0), (0.3, 0.0, 0.0)),
    ("q6c", (0.9, 0.0, 0.0), (0.9, 0.2, 0.0)),
    ("q6d", (0.9, 0.2, 0.0), (0.3, 0.2, 0.0)),
    ("q6e", (0.9, 0.0, 1.0), (0.9, 0.0, 0.0)),
    ("q7", (0.9, 0.0), (0.5, 0.2)),
])
def test_analysis_judges(qid, right, wrong):
    judge = lab[qid].reference
    assert judge(right) is None
    assert "the agent" in judge(wrong)
    assert "expected a tuple" in judge("hello")
    assert judge(NOT_POSSIBLE) is not None


def test_bridge_answer_must_change_exactly_one_parameter():
    assert "exactly one" in lab["q7"].reference((0.5, 0.0))


def test_check_reports_pass_fail_and_not_implemented(capsys):
    def good(world, V, gamma):
        return world.R + gamma * (world.P @ V).T

    def wrong_shape(world, V, gamma):
        return good(world, V, gamma).T

    def todo(world, V, gamma):
        raise NotImplementedError

    def crashes(world, V, gamma):
        return world.no_such_thing

    assert check("q1", good)
    report = check("q1", wrong_shape)
    assert not report and "expected shape (11, 4), got shape (4, 11)" in str(report)
    report = check("q1", todo)
    assert "not implemented yet" in str(report) and len(report.outcomes) == 1
    report = check("q1", crashes)
    text = str(report)
    assert "AttributeError" in text and "checking.py" not in text  # the student's frames only
    assert "not answered yet" in str(check("q6a", None))
    assert check("q6a", (0.3, 0.0, 0.0))
    capsys.readouterr()


def test_check_refuses_objects_that_equal_everything():
    class Liar:
        def __eq__(self, other):
            return True

    report = check("q3", lambda Q: Liar(), quiet=True)
    assert not report and "returned a" in report.outcomes[0].message


def test_check_looks_the_answer_up_by_name():
    assert "is not defined yet" in str(check("q6c", quiet=True))
    globals()["answer_6b"] = (0.3, 0.2, 0.0)  # as a notebook cell would define it
    assert check("q6b", quiet=True)


def test_ties_need_the_first_best_action():
    def last_best(Q):
        Q = np.asarray(Q)
        return Q.shape[1] - 1 - np.argmax(Q[:, ::-1], axis=1)

    report = check("q3", last_best, quiet=True)
    assert not report and "state 0: actions [1, 2] tie for the best value 3; the first of them " \
        "is 1, you returned 2" in str(report)
    assert check("q3", lambda Q: np.argmax(Q, axis=1), quiet=True)


def q_from_values(world, V, gamma):  # a student's q1, replaced by the tests below
    return world.R + gamma * (world.P @ V).T


def value_iteration(world, gamma, tol=1e-10, history=None):
    V = np.zeros(world.n_states)
    if history is not None:
        history.append(V)
    while True:
        V_new = q_from_values(world, V, gamma).max(axis=1)
        if history is not None:
            history.append(V_new)
        if np.abs(V_new - V).max() < tol:
            return V_new
        V = V_new


@pytest.mark.parametrize("wrong_q1, says", [
    (lambda world, V, gamma: world.R + gamma * (world.P @ V),  # no transpose: a traceback
     "q_from_values (q1) raised an error on this input, fix it first:"),
    (lambda world, V, gamma: world.R + 0.99 * (world.P @ V).T,  # gamma ignored: wrong values
     "q_from_values (q1) is wrong on this input, fix it first (value at state"),
])
def test_a_failure_inside_q1_is_blamed_on_q1(wrong_q1, says):
    namespace = globals()
    assert check("q2", value_iteration, quiet=True)
    good, namespace["q_from_values"] = namespace["q_from_values"], wrong_q1
    try:
        report = check("q2", value_iteration, quiet=True)
    finally:
        namespace["q_from_values"] = good
    failed = [o.message for o in report.outcomes if not o.passed]
    assert failed and all(m.startswith(says) for m in failed), failed
    assert lab.dependency_note("q2", {"q1"}) == (
        "this question uses q_from_values (q1), which fails checks of its own: fix it first; "
        "the failures here may come from it")
    assert lab.dependency_note("q2", {"q3"}) == ""


def test_a_diverging_value_iteration_stops_with_a_message():
    from coursekit.gridworld import discount_grid
    from coursekit.labs.lab1 import SweepLimit

    def ignores_gamma(world, gamma, tol=1e-10, history=None):
        return value_iteration(world, 1.0, tol, history)

    world = discount_grid(step_reward=1.0)  # answer_6e's living reward: with gamma 1 it diverges
    with pytest.raises(mdp.NotConvergingError, match="has not converged after 10,000 sweeps"):
        ignores_gamma(world, 0.9, history=SweepLimit(0.9))
    history = SweepLimit(0.9)
    value_iteration(world, 0.9, history=history)  # a correct one converges well before
    assert 10 < len(history) < 1000


# -- q2's history and answers that never return (issue 13) ---------------------------------------
def _appends_only_after_sweeps(world, gamma, tol=1e-10, history=None):
    inner = [] if history is not None else None
    V = value_iteration(world, gamma, tol, inner)
    if history is not None:
        for values in inner[1:]:  # V_0 left out
            history.append(values)
    return V


def _updates_in_place(world, gamma, tol=1e-10, history=None):
    # A loop that writes every sweep into one array (V[:] = V_new) appends that array each
    # time: history holds the final values once per sweep.
    inner = [] if history is not None else None
    V = value_iteration(world, gamma, tol, inner)
    if history is not None:
        history.extend([V] * len(inner))
    return V


def _appends_twice(world, gamma, tol=1e-10, history=None):
    inner = [] if history is not None else None
    V = value_iteration(world, gamma, tol, inner)
    if history is not None:
        for values in inner:
            history.extend([values, values])
    return V


@pytest.mark.parametrize("answer, says", [
    (lambda world, gamma, tol=1e-10, history=None: value_iteration(world, gamma, tol),
     "value_iteration was given a list as history and left it empty: append V_0 and the values "
     "after every sweep to it (history[k] = V_k)"),
    (_appends_only_after_sweeps, "history[0] is not V_0, all zeros"),
    (_updates_in_place, "every entry of history is the same array, the final values"),
    (_appends_twice, "history[1] is not one sweep from history[0] (at state 0 (row 0, col 0): "
                     "one backup gives -0.04, history[1] holds 0)"),
])
def test_q2_checks_the_history_the_text_asks_for(answer, says):
    """The text: "if history is a list, append V_0 and the values after every sweep to it, so
    that history[k] = V_k". An answer that ignores history (and so cannot be stopped by
    SweepLimit) fails a public case and the hidden cases of that kind; the right answer passes
    them all."""
    from labharness import ROOT, assert_passes_every_case, failing_cases, lab_cases

    report = check("q2", answer, quiet=True)
    failed = [o for o in report.outcomes if not o.passed]
    assert [o.description for o in failed] == [
        "4x3 world, gamma = 0.9, with a history list to fill"], failed
    assert failed[0].message.startswith(says), failed[0].message
    cases = lab_cases(ROOT / "solutions" / "lab1_mdp.ipynb", seed=0)["q2"]
    with_history = [c.description for c in cases if "history" in c.kwargs]
    assert len(with_history) == 3  # one public, two hidden
    assert failing_cases(lab["q2"], cases, answer) == with_history
    assert_passes_every_case(lab["q2"], cases, value_iteration)


def _sums_over_actions(world, gamma, tol=1e-10, history=None):
    """.sum(axis=1) for .max(axis=1): the values overflow to inf, then NaN, and
    abs(nan) < tol is never true."""
    V = np.zeros(world.n_states)
    while True:
        V_new = q_from_values(world, V, gamma).sum(axis=1)
        if np.abs(V_new - V).max() < tol:
            return V_new
        V = V_new


def test_check_stops_a_value_iteration_that_never_returns(monkeypatch):
    import signal
    import time
    import warnings

    monkeypatch.setattr(lab["q2"], "time_limit", 0.5)  # 10 s in the lab
    start = time.monotonic()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the student's overflow
        report = check("q2", _sums_over_actions, quiet=True)
    assert time.monotonic() - start < 3
    assert len(report.outcomes) == 1 and not report  # the other cases would time out too
    message = report.outcomes[0].message
    # not blamed on q_from_values (q1), which is right: the huge and NaN values come from q2
    assert message.startswith("stopped after 0.5 s: value_iteration did not return on this "
                              "input"), message
    assert "np.abs(nan) < tol is never true" in message and "were not run" in message
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGALRM) is signal.SIG_DFL
    assert check("q2", value_iteration, quiet=True)  # and the limit is gone again


def test_check_stops_a_policy_iteration_that_swaps_forever(monkeypatch):
    def swaps_forever(world, gamma):
        policy = np.zeros(world.n_states, dtype=int)
        while True:
            try:
                policy = 1 - policy  # ... and a student's except Exception does not hide it
            except Exception:  # noqa: BLE001
                pass

    monkeypatch.setattr(lab["q5"], "time_limit", 0.3)
    report = check("q5", swaps_forever, quiet=True)
    assert len(report.outcomes) == 1
    assert "two equally good actions can swap back and forth forever" in \
        report.outcomes[0].message


def test_sweep_limit_stops_a_value_iteration_that_ignores_history():
    """q6e's answer cell plans with the student's value_iteration (plan, with SweepLimit): one
    that ignores gamma diverges with answer_6e's living reward, and one that also ignores
    history is stopped by the time limit, with a sentence, instead of hanging."""
    from coursekit.gridworld import discount_grid
    from coursekit.labs.lab1 import SweepLimit

    def ignores_gamma_and_history(world, gamma, tol=1e-10, history=None):
        return value_iteration(world, 1.0, tol)

    world = discount_grid(step_reward=1.0, noise=0.0)
    with pytest.raises(mdp.NotConvergingError, match="has not returned within 0.3 s .* and it "
                       "has appended nothing to history"):
        with SweepLimit(0.9, seconds=0.3) as history:
            ignores_gamma_and_history(world, 0.9, history=history)
    with SweepLimit(0.9) as history:
        V = value_iteration(world, 0.9, history=history)
    assert np.array_equal(history[-1], V)


def test_the_notebook_plans_under_a_sweep_limit(monkeypatch):
    """The solution's plan() (every answer cell of Q6 and Q7 calls it) runs value_iteration
    inside ``with SweepLimit(gamma) as history``: a value_iteration that never appends to
    history cannot hang the cell."""
    import nbformat

    from coursekit.gridworld import discount_grid
    from coursekit.labs import lab1
    from labharness import ROOT

    nb = nbformat.read(ROOT / "solutions" / "lab1_mdp.ipynb", as_version=4)
    source, = [c.source for c in nb.cells if c.source.startswith("def plan(")]
    monkeypatch.setattr(lab1, "PLAN_TIME_LIMIT", 0.3)
    namespace = {"SweepLimit": lab1.SweepLimit, "q_from_values": q_from_values,
                 "greedy_policy": lambda Q: np.argmax(Q, axis=1),
                 "value_iteration": lambda world, gamma, tol=1e-10, history=None:
                     value_iteration(world, 1.0, tol)}
    exec(source, namespace)
    with pytest.raises(mdp.NotConvergingError, match="appended nothing to history"):
        namespace["plan"](discount_grid(step_reward=1.0, noise=0.0), 0.9)


def test_a_traceback_keeps_the_indentation_of_its_first_frame():
    def no_transpose(world, V, gamma):
        return world.R + gamma * (world.P @ V)

    namespace = globals()
    good, namespace["q_from_values"] = namespace["q_from_values"], no_transpose
    try:
        report = check("q2", value_iteration, quiet=True)
    finally:
        namespace["q_from_values"] = good
    lines = report.outcomes[0].message.splitlines()
    assert lines[0] == "q_from_values (q1) raised an error on this input, fix it first:"
    frames = [line for line in lines[1:] if "File " in line]
    assert frames and all(line.startswith('  File "') for line in frames), lines
    assert lines[-1].startswith("ValueError: operands could not be broadcast together")
