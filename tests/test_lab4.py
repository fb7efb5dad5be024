"""Lab 4's checks: independent answers pass, wrong ones fail, a policy travels as data and is
judged by driving, and the solution and the blank lab grade as they should."""

from pathlib import Path

import nbformat
import numpy as np
import pytest

from coursekit.checking import decode, encode
from coursekit.driving.agents import MLP, Policy
from coursekit.grading import GradeOptions, grade, load_lab
from coursekit.labs.lab4 import lab, policy_laps
from coursekit.notebooks import make_student_notebook, read_lab

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab4_driving.ipynb"


@pytest.fixture(scope="module")
def all_cases():
    _, graded_lab = load_lab(str(SOLUTION))
    rng = np.random.default_rng(2025)
    return {qid: q.cases(rng) for qid, q in graded_lab.questions.items()}


# Student-style answers, written with loops rather than as the references are.
def flip_batch(images, steering):
    return np.array([img[:, ::-1] for img in images]), np.array([-s for s in steering])


def side_cameras(images, steering, correction):
    xs, ys = [], []
    for cam, shift in ((0, -correction), (1, 0.0), (2, correction)):
        for img, s in zip(images, steering):
            xs.append(img[cam])
            ys.append(min(1.0, max(-1.0, s + shift)))
    return np.array(xs), np.array(ys)


def aggregate(images, steering, new_images, new_steering):
    return np.vstack([images, new_images]), np.hstack([steering, new_steering])


def steering_of(q_values):
    values = [-0.7, -0.3, 0.0, 0.3, 0.7]
    return np.array([values[int(np.argmax(row))] for row in q_values])


def reinforce_loss(log_probs, rewards, gamma):
    T = len(rewards)
    g = [sum(gamma ** (k - t) * rewards[k] for k in range(t, T)) for t in range(T)]
    b = sum(g) / T
    return -sum(lp * (gt - b) for lp, gt in zip(log_probs, g)) / T


def ddpg_actor_loss(states, actor_outputs, critic):
    total = 0.0
    for s, out in zip(states, actor_outputs):
        x = np.append(s, np.tanh(out))
        total += np.dot(critic["w2"], np.tanh(critic["W1"] @ x + critic["b1"])) + critic["b2"]
    return -total / len(states)


ANSWERS = {"q1": flip_batch, "q2": side_cameras, "q3": aggregate, "q4": steering_of,
           "q5": reinforce_loss, "q6": ddpg_actor_loss}

WRONG = {
    "q1": lambda x, s: (x[:, ::-1], -s),                                  # flips upside down
    "q2": lambda x, s, c: side_cameras(x, s, -c),                         # corrects the wrong way
    "q3": lambda x, s, xn, sn: (np.concatenate([xn, x]), np.concatenate([sn, s])),  # new first
    "q4": lambda q: np.argmax(q, axis=1).astype(float),                   # the index, not steering
    "q5": lambda lp, r, g: float(-np.mean(lp * (r - r.mean()))),           # no reward-to-go
    "q6": lambda s, out, c: ddpg_actor_loss(s, out, c) * -1,              # maximises the loss
}


def _run(question, case, answer):
    got = decode(encode(answer(*case.args, **case.kwargs)))
    return question.judge_answer(case, got)


@pytest.mark.parametrize("qid", sorted(ANSWERS))
def test_independent_answers_pass_public_and_hidden_cases(all_cases, qid):
    assert len(all_cases[qid]) > len(lab[qid].cases())  # hidden cases came from the notebook
    for case in all_cases[qid]:
        outcome = _run(lab[qid], case, ANSWERS[qid])
        assert outcome.passed, (qid, case.description, outcome.message)


@pytest.mark.parametrize("qid", sorted(WRONG))
def test_wrong_answers_are_rejected(all_cases, qid):
    failed = [not _run(lab[qid], case, WRONG[qid]).passed for case in all_cases[qid]]
    assert any(failed), qid


def test_a_policy_travels_as_data_and_is_judged_by_driving():
    policy = Policy(MLP(6, 5), "q", {"mode": "state"}, (-0.7, -0.3, 0.0, 0.3, 0.7))
    data = encode(policy)
    assert "__driving_policy__" in data
    back = decode(data)
    obs = np.random.default_rng(0).normal(size=(7, 6)).astype(np.float32)
    assert np.array_equal(back(obs), policy(obs))
    assert policy_laps(back).sum() < 6  # an untrained net does not drive
    outcome = lab["q8"].judge_answer(lab["q8"].cases()[0], back)
    assert not outcome.passed and "held-out tracks" in outcome.message
    camera = lab["q7"].judge_answer(lab["q7"].cases()[0], back)
    assert "must drive from the camera" in camera.message
    assert "expected my_policy" in lab["q7"].judge_answer(lab["q7"].cases()[0], 3).message


def test_a_forged_policy_is_refused_not_run():
    data = encode(Policy(MLP(6, 1), "tanh", {"mode": "state"}))
    data["__driving_policy__"]["__dict__"]["network"]["__dict__"]["kind"] = "os.system"
    with pytest.raises(ValueError):
        decode(data)
    data = encode(Policy(MLP(6, 1), "tanh", {"mode": "state"}))
    data["__driving_policy__"]["__dict__"]["network"]["__dict__"]["hidden"] = [10**9]
    with pytest.raises(ValueError):
        decode(data)


def test_solution_gets_its_marks_and_blank_lab_zero(tmp_path):
    submissions = tmp_path / "submissions"
    submissions.mkdir()
    (submissions / "solution.ipynb").write_bytes(SOLUTION.read_bytes())
    nbformat.write(make_student_notebook(read_lab(SOLUTION)), submissions / "blank.ipynb")
    records = grade(str(SOLUTION), submissions, tmp_path / "out", workers=2,
                    options=GradeOptions(timeout=900, cell_timeout=400), progress=False)
    by_name = {Path(r["file"]).stem: r for r in records}
    solution, blank = by_name["solution"], by_name["blank"]
    assert solution["status"] == "graded", solution["notes"]
    questions = solution["questions"]
    for qid in ANSWERS:
        assert questions[qid]["points"] == questions[qid]["max"], (qid, questions[qid])
        assert questions[qid]["hidden_passed"] == questions[qid]["hidden_total"] > 0
    assert questions["q7"]["points"] == 4, questions["q7"]  # the DAgger policy drives
    assert questions["q8"]["points"] == 2, questions["q8"]  # and so does DDPG
    assert blank["status"] == "graded" and blank["total"] == 0
    for qid in ANSWERS:
        assert blank["questions"][qid]["note"] == "not implemented yet", qid
