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
