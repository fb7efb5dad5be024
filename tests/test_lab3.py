"""Lab 3's checks: independent answers pass, wrong ones fail, the net travels as data, and the
solution and the blank lab grade as they should."""

import re
from pathlib import Path

import numpy as np
import pytest
import torch
from labharness import (
    assert_blank_scores_zero,
    assert_full_marks,
    assert_passes_every_case,
    check_in_notebook,
    grade_solution_and_blank,
    lab_cases,
    passing_cases,
)

from coursekit.checking import decode, encode
from coursekit.deeptraffic import Agent, default_config
from coursekit.deeptraffic.brain import build_network
from coursekit.labs.lab3 import PASS_MARK, check, lab, net_score

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab3_deeptraffic.ipynb"


@pytest.fixture(scope="module")
def all_cases():
    return lab_cases(SOLUTION, 2025)


# Student-style answers, written with loops rather than as the references are.
def td_target(rewards, next_q, gamma):
    return np.array([r + gamma * max(row) for r, row in zip(rewards, next_q)])


def td_loss(q, actions, targets):
    return sum(0.5 * (q[i][a] - y) ** 2 for i, (a, y) in enumerate(zip(actions, targets)))


def epsilon_at(age, burnin, total, epsilon_min):
    if age <= burnin:
        return 1.0
    return max(epsilon_min, 1.0 - (age - burnin) / (total - burnin))


def epsilon_greedy(q_values, epsilon, u_explore, u_action):
    out = []
    for row, ue, ua in zip(q_values, u_explore, u_action):
        out.append(int(ua * len(row)) if ue < epsilon else int(np.argmax(row)))
    return np.array(out)


def replay_slot(n_stored, capacity, u):
    return n_stored if n_stored < capacity else int(u * capacity)


def sample_batch(states, actions, rewards, next_states, n_stored, u):
    i = [int(x * n_stored) for x in u]
    return states[i], actions[i], rewards[i], next_states[i]


ANSWERS = {"q1": td_target, "q2": td_loss, "q3": epsilon_at, "q4": epsilon_greedy,
           "q5": replay_slot, "q6": sample_batch}

# a wrong answer -> the cases that do not catch its mistake (the others all must)
WRONG = {
    "q1": (lambda r, nq, g: r + g * nq.mean(axis=1),                      # mean, not max
           ["gamma = 0: the reward"]),
    "q2": (lambda q, a, y: float(0.5 * np.sum((q.max(axis=1) - y) ** 2)),  # not the taken action
           ["0.5 * ((1 - 2)^2 + (4 - 1)^2) = 5"]),                          # (it is the max)
    "q3": (lambda age, b, t, m: max(m, 1.0 - age / t),                    # forgets the burn-in
           ["age 0: during the burn-in, 1", "almost done, clamped at epsilon_min 0.05",
            "long after: epsilon_min", "a random schedule and age", "a random schedule and age"]),
    "q4": (lambda q, e, ue, ua: np.where(ue > e, np.floor(ua * 5), q.argmax(axis=1)), []),
    "q5": (lambda n, c, u: n % c,                                         # a ring buffer
           ["an empty memory: slot 0", "one slot left: slot 2999", "full, u = 0: slot 0",
            "a random memory", "a random memory", "a random memory"]),
    "q6": (lambda s, a, r, s2, n, u: (s[:len(u)], a[:len(u)], r[:len(u)], s2[:len(u)]), []),
}


@pytest.mark.parametrize("qid", sorted(ANSWERS))
def test_independent_answers_pass_public_and_hidden_cases(all_cases, qid):
    assert_passes_every_case(lab[qid], all_cases[qid], ANSWERS[qid])


@pytest.mark.parametrize("qid", sorted(WRONG))
def test_wrong_answers_fail_exactly_the_cases_that_catch_them(all_cases, qid):
    wrong, not_caught = WRONG[qid]
    assert sorted(passing_cases(lab[qid], all_cases[qid], wrong)) == sorted(not_caught)


def test_a_net_travels_as_data_and_is_judged_by_its_score():
    config = default_config()
    agent = Agent(config, build_network(config, torch.Generator().manual_seed(0)))
    data = encode(agent)
    assert "__deeptraffic_agent__" in data
    back = decode(data)
    x = np.random.default_rng(0).random((20, 30))
    assert np.array_equal(back(x), agent(x))
    score = net_score(back)
    assert score < PASS_MARK  # an untrained net is slow
    outcome = lab["q7"].judge_answer(lab["q7"].cases()[0], back)
    assert not outcome.passed and f"{score:.2f} mph" in outcome.message
    assert "not a trained net: expected the trained net, the Agent that train() returns: " \
        "assign my_net = agent" in lab["q7"].judge_answer(lab["q7"].cases()[0], 3).message
    report = str(check("q7", default_config(), quiet=True))  # my_net = config
    assert "my_net is a coursekit.deeptraffic.brain.TrainingConfig object: expected the " \
        "trained net" in report and "assign my_net = agent" in report, report
    assert str(check_in_notebook(check, "q7", my_net=default_config())) == report


def test_a_forged_net_is_refused_not_run():
    data = encode(Agent(default_config(), build_network(default_config())))
    data["__deeptraffic_agent__"]["__dict__"]["config"]["__dict__"]["layer_defs"] = \
        {"__dict__": {"type": "os.system"}}
    with pytest.raises(ValueError):
        decode(data)


def test_solution_gets_its_marks_and_blank_lab_zero(tmp_path):
    solution, blank = grade_solution_and_blank(SOLUTION, tmp_path, timeout=1500,
                                               cell_timeout=1200)
    assert_full_marks(solution, ANSWERS)
    questions = solution["questions"]
    # The solution's config (32 updates of 128 per decision of 256 roads, the learning rate
    # falling from 0.0005 to 0.0001, epsilon_min 0.02), trained with seeds 0, 1, 2, 3 on this
    # kind of machine, scored 71.38, 71.14, 71.28 and 71.20 mph, with seeds 4-7 70.31, 71.41,
    # 70.07 and 70.78 (fast evaluation, 500 x 2000; benchmarks/results_deeptraffic_train.md).
    # q8's first mark, 68 mph, holds with a margin of 3.14 mph over the slowest of seeds 0-3
    # (2.07 over the slowest of 0-7), more than the 2.03 mph the same seed has scored apart on
    # two machines (69.2 and 67.17, issue 13). The slowest of seeds 0-3 clears 71 by only 0.14
    # mph and three of seeds 0-7 miss it, so q8's second point is checked for consistency with
    # the score only.
    assert questions["q7"]["points"] == 4, questions["q7"]
    q8 = questions["q8"]
    scores = [float(m) for c in q8["public"] if not c["passed"]
              for m in re.findall(r"your net scores ([0-9.]+) mph", c["message"])]
    assert q8["points"] == 2 or (q8["points"] == 1 and scores and 68 <= scores[0] < 71), q8
    assert_blank_scores_zero(blank, ANSWERS)
