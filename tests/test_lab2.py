"""Lab 2's checks: the judges accept the reference answers and reject wrong ones, the replay
check gives the table worked out by hand, and the solution and the blank lab grade as they
should."""

from itertools import pairwise
from pathlib import Path

import nbformat
import numpy as np
import pytest
from labharness import assert_passes_every_case, failing_cases, lab_cases

from coursekit import tabular
from coursekit.checking import decode, encode
from coursekit.grading import GradeOptions, grade
from coursekit.gridworld import GridWorldEnv, robot_in_a_room
from coursekit.labs.lab2 import (
    HAND_EXAMPLE,
    check,
    cliff_path_kind,
    greedy_path,
    lab,
    random_experience,
)
from coursekit.notebooks import make_student_notebook, read_lab

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab2_q_learning.ipynb"


@pytest.fixture(scope="module")
def all_cases():
    """Public and hidden cases of every question (hidden ones from the solution's hidden cell)."""
    return lab_cases(SOLUTION, 2024)


# Student-style answers, written independently of coursekit.tabular.
def epsilon_greedy(q_row, epsilon, u_explore, u_action, u_tie):
    if u_explore < epsilon:
        return int(u_action * len(q_row))
    best = [a for a, q in enumerate(q_row) if q == max(q_row)]
    return best[int(u_tie * len(best))]


def q_learning_update(Q, s, a, r, s2, terminated, alpha, gamma, bootstrap_terminal=False):
    Q = np.array(Q, dtype=float)
    target = r + (0.0 if terminated and not bootstrap_terminal else gamma * np.max(Q[s2]))
    Q[s, a] = (1 - alpha) * Q[s, a] + alpha * target  # the same update, rounded differently
    return Q


def sarsa_update(Q, s, a, r, s2, a2, terminated, alpha, gamma):
    Q = np.array(Q, dtype=float)
    target = r if terminated else r + gamma * Q[s2, a2]
    Q[s, a] += alpha * (target - Q[s, a])
    return Q


def replay(n_states, n_actions, experience, alpha, gamma, update=q_learning_update):
    Q = np.zeros((n_states, n_actions))
    for s, a, r, s2, terminated in experience:
        Q = update(Q, s, a, r, s2, terminated, alpha, gamma)
    return Q


# Wrong answers (the mistakes students make) and the checks' words for them.
def first_best(q_row, epsilon, u_explore, u_action, u_tie):  # ties not broken at random
    return int(u_action * len(q_row)) if u_explore < epsilon else int(np.argmax(q_row))


def explores_when_greedy(q_row, epsilon, u_explore, u_action, u_tie):
    return epsilon_greedy(q_row, 1 - epsilon, u_explore, u_action, u_tie)


def no_terminal(Q, s, a, r, s2, terminated, alpha, gamma):
    return q_learning_update(Q, s, a, r, s2, terminated, alpha, gamma, bootstrap_terminal=True)


def sarsa_as_q_learning(Q, s, a, r, s2, terminated, alpha, gamma):
    return sarsa_update(Q, s, a, r, s2, 0, terminated, alpha, gamma)


def q_learning_as_sarsa(Q, s, a, r, s2, a2, t, alpha, gamma):
    return q_learning_update(Q, s, a, r, s2, t, alpha, gamma)


def replay_no_terminal(*args):
    return replay(*args, update=no_terminal)


TIES = "a row with tied best actions"
RANDOM = "random values, epsilon and uniforms"
ENDS = "a step that ends the episode"
NOT_BEST_A2 = "a next action a2 that is not the best one in s2"
RANDOM_EXPERIENCE = "a random experience sequence"
# a wrong answer -> the cases that catch its mistake, public and hidden (None: every case)
WRONG = [
    ("q1", first_best, ["three tied best actions, u_tie = 0.5: the second",
                        "three tied best actions, u_tie = 0.95: the third",
                        "epsilon = 0 never explores, Q = 0: a tie", TIES, TIES]),
    ("q1", explores_when_greedy, ["one best action, u_explore >= epsilon: greedy",
                                  "epsilon = 0 never explores, Q = 0: a tie"]
     + [TIES] * 4 + [RANDOM] * 3),
    ("q1", lambda *args: 1.0, None),  # a float, not an action number
    ("q2", no_terminal, ["the same step, but it ends the episode: target -1", ENDS]),
    ("q2", sarsa_as_q_learning, [
        "Q[0, 1] from 0 towards -1 + 0.9 * max(1, 2) = 0.8: 0.4",
        "action 0, not the best action in s2 = 1: target 0.5 + 0.9 * max(1, 2) = 2.3, so "
        "Q[0, 0] becomes 1.15",
        "a random 11x4 table"] + ["a transition whose action is not the best one in s2"] * 3),
    ("q3", q_learning_as_sarsa, ["a2 = 0: target -1 + 0.9 * Q[1, 0] = -0.1",
                                 "a random 11x4 table"] + [NOT_BEST_A2] * 4),
    ("q4", replay_no_terminal, ["the example worked by hand: Q = [[0, 0.45], [0.75, 0]]",
                                "ten random episodes on the 4x3 world (374 transitions)"]
     + [RANDOM_EXPERIENCE] * 4),  # all but "no experience at all"
]


@pytest.mark.parametrize("qid, answer", [
    ("q1", epsilon_greedy), ("q2", q_learning_update), ("q3", sarsa_update), ("q4", replay)])
def test_independent_answers_pass_public_and_hidden_cases_exactly(all_cases, qid, answer):
    assert_passes_every_case(lab[qid], all_cases[qid], answer)
    assert check(qid, answer, quiet=True)


@pytest.mark.parametrize("qid, wrong, caught", WRONG)
def test_wrong_answers_fail_exactly_the_cases_that_catch_them(all_cases, qid, wrong, caught):
    every = [case.description for case in all_cases[qid]]
    assert sorted(failing_cases(lab[qid], all_cases[qid], wrong)) == sorted(caught or every)


def test_every_draw_of_hidden_cases_catches_each_wrong_answer():
    """Hidden cases are drawn anew at grading: every draw (100 seeds) must hold a hidden case
    that each wrong answer above fails, or a student with that mistake could be lucky."""
    from labharness import load_lab

    _, graded_lab = load_lab(str(SOLUTION))
    for seed in range(100):
        rng = np.random.default_rng(seed)
        hidden = {qid: q.cases(rng)[len(q.cases()):] for qid, q in graded_lab.questions.items()
                  if qid in {qid for qid, _, _ in WRONG}}
        for qid, wrong, _ in WRONG:
            assert failing_cases(lab[qid], hidden[qid], wrong), (seed, qid, wrong.__name__)


def test_wrong_answers_are_told_what_is_wrong():
    report = check("q1", first_best, quiet=True)
    assert not report and "a tie, broken by u_tie" in str(report)
    assert "an action number (an int)" in str(check("q1", lambda *args: 1.0, quiet=True))
    report = check("q2", no_terminal, quiet=True)
    assert not report and "this step ended the episode (terminated=True): the target is r " \
        "alone" in str(report)


def test_replay_gives_the_table_worked_out_by_hand():
    expected = np.array([[0.0, 0.45], [0.75, 0.0]])
    np.testing.assert_allclose(lab["q4"].reference(2, 2, HAND_EXAMPLE, 0.5, 0.9), expected,
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(replay(2, 2, HAND_EXAMPLE, 0.5, 0.9), expected, rtol=0, atol=1e-15)
    # Two steps by hand on the 4x3 world: the exit of the +1 pays 1 (target r, episode over),
    # then the step into it bootstraps: -0.04 + 0.9 * 0.5 = 0.41, times alpha 0.5.
    world = robot_in_a_room(noise=0.0)
    plus, before = world.state_index(0, 3), world.state_index(0, 2)
    Q = lab["q4"].reference(world.n_states, 4, [(plus, 0, 1.0, plus, True),
                                                (before, 1, -0.04, plus, False)], 0.5, 0.9)
    assert Q[plus, 0] == 0.5 and np.isclose(Q[before, 1], 0.205, rtol=0, atol=1e-15)
    assert np.count_nonzero(Q) == 2


def test_random_experience_is_reproducible():
    world = robot_in_a_room()
    episodes = random_experience(world, 5, seed=3)
    assert episodes == random_experience(world, 5, seed=3) != random_experience(world, 5, seed=4)
    for episode in episodes:
        assert episode[-1][4] and not any(t[4] for t in episode[:-1])
        assert all(t[3] == u[0] for t, u in pairwise(episode))  # a connected walk


def test_training_judge_accepts_q_learning_and_rejects_others(all_cases):
    cases = all_cases["q5"]
    assert len(cases) == 8
    for case in cases:  # coursekit's own Q-learning: another random stream, the same outcome
        world, episodes, alpha, epsilon, gamma, seed = case.args
        run = tabular.q_learning(world, episodes, alpha, epsilon, gamma, seed=seed,
                                 max_steps=case.kwargs.get("max_steps", 1000))
        assert lab["q5"].judge_answer(case, (run.Q, run.returns)).passed, case.description
    still, noisy = cases[0], cases[1]
    world, episodes, alpha, epsilon, gamma, seed = still.args
    run = tabular.sarsa(world, episodes, alpha, epsilon, gamma, seed=seed)  # learns Q of pi_eps
    message = lab["q5"].judge_answer(still, (run.Q, run.returns)).message
    assert "further apart than 0.01" in message
    Q_star = lab["q5"].reference(*still.args)
    assert lab["q5"].judge_answer(still, (Q_star, np.zeros(episodes))).passed
    assert "returns: expected one number per episode" in \
        lab["q5"].judge_answer(still, (Q_star, np.zeros(3))).message
    assert "expected a pair" in lab["q5"].judge_answer(still, Q_star).message
    wrong_policy = Q_star.copy()
    s = world.state_index(0, 2)  # next to the +1: make "left" look best by a hair
    wrong_policy[s, 3] = wrong_policy[s].max() + 1e-3
    assert "from state 2 (row 0, col 2)" in \
        lab["q5"].judge_answer(still, (wrong_policy, np.zeros(episodes))).message
    world, episodes, alpha, epsilon, gamma, seed = noisy.args
    assert "further apart than 0.15" in lab["q5"].judge_answer(
        noisy, (np.zeros((world.n_states, 4)), np.zeros(episodes))).message


def test_cliff_paths():
    from coursekit.gridworld import cliff_walking

    world = cliff_walking()
    right_along_the_edge = np.full(world.n_states, 1)
    right_along_the_edge[world.start] = 0  # up, then right all the way, then down into G
    right_along_the_edge[world.state_index(2, 11)] = 2
    cells, ended = greedy_path(world, right_along_the_edge)
    assert ended and len(cells) == 14 and cliff_path_kind(world, right_along_the_edge) == "edge"
    assert cliff_path_kind(world, np.zeros(world.n_states, dtype=int)) == "lost"


@pytest.mark.parametrize("qid, right, wrong, says", [
    ("q6", ["sarsa", "SARSA"], ["q_learning", "Q-learning"], "not what the experiment shows"),
    ("q7", [("edge", "safe"), ["Edge", "SAFE"]], [("safe", "safe"), ("edge", "edge")],
     "not right for"),
    ("q8a", ["a", "A"], ["b"], "not what the experiment shows"),
    ("q8b", [0.6, 0.65], [0.0, 0.1, 1.0], "with epsilon ="),
    ("q9", [0.15, 0.12], [0.02, 1], "the RMS error after 300 episodes"),
])
def test_analysis_judges(qid, right, wrong, says):
    judge = lab[qid].reference
    for answer in right:
        assert judge(answer) is None, answer
    for answer in wrong:
        assert says in judge(answer), answer
    assert judge("hello") is not None and judge(None) is not None
    for answer in right + wrong if qid in ("q6", "q8a") else []:  # never stating the answer
        message = judge(answer) or ""
        assert "%" not in message and "collects" not in message, message


def test_the_text_before_q8a_asks_and_does_not_tell():
    """Q8a asks at which exit the greedy agent (epsilon = 0) ends up: the text above it may say
    what to look at, not the conclusion (it said "usually a, the nearest ... the greedy agent
    goes left every time, and it never finds out about b" and "With epsilon = 0 it hardly
    learns at all")."""
    import re

    student = make_student_notebook(read_lab(SOLUTION))
    ids = [c.metadata.get("coursekit", {}).get("id") for c in student.cells]
    text = "\n".join(c.source for c in student.cells[:ids.index("q8a")]
                     if c.cell_type == "markdown")
    section = text[text.index("Exploration matters"):]
    for telling in [r"usually a\b", r"goes left every time", r"never finds out about b",
                    r"epsilon = 0\$,? it (hardly|never|does not) learn", r"ends? up (at|in) a\b",
                    r"greedy agent (always )?(goes|takes) (left|a\b)"]:
        assert not re.search(telling, section), telling
    assert "look at the greedy action in S" in section  # it still says what to look at


def train_q_learning(world, episodes, alpha, epsilon, gamma, seed, max_steps=1000,
                     mistake=None):
    """A student's Q-learning agent, with one of the mistakes the text warns about."""
    rng = np.random.default_rng(seed)
    env = GridWorldEnv(world)
    Q = np.zeros((world.n_states, world.n_actions))
    returns = np.zeros(episodes)
    for episode in range(episodes - 1 if mistake == "one episode too few" else episodes):
        if mistake == "re-seeded every episode":
            s, _ = env.reset(seed=seed)
        else:
            s, _ = env.reset(seed=int(rng.integers(2**31)) if episode == 0 else None)
        for t in range(max_steps):
            a = epsilon_greedy(Q[s], epsilon, *rng.random(3))
            s2, r, terminated, truncated, _ = env.step(a)
            truncated = truncated or t == max_steps - 1
            ends = terminated or truncated if mistake == "truncation as termination" else terminated
            Q = q_learning_update(Q, s, a, r, s2, ends, alpha, gamma)
            returns[episode] += r
            s = s2
            if terminated or truncated:
                break
    return Q, returns


def _hidden_failures(qid, answer, cases):
    """The kinds (descriptions) and messages of the hidden cases an answer fails."""
    public = len(lab[qid].cases())
    out = []
    for case in cases[public:]:
        outcome = lab[qid].judge_answer(case, decode(encode(answer(*case.args, **case.kwargs))))
        if not outcome.passed:
            out.append((case.description, outcome.message))
    return out


@pytest.mark.parametrize("mistake, says", [
    ("one episode too few", "one episode too few"),
    ("re-seeded every episode", "Seed it once"),
    ("truncation as termination", "A truncated step still bootstraps"),
])
def test_training_mistakes_fail_public_and_hidden_checks(all_cases, mistake, says):
    def answer(*args, **kwargs):
        return train_q_learning(*args, **kwargs, mistake=mistake)

    report = check("q5", answer, quiet=True)
    assert not report and says in str(report), str(report)
    assert check("q5", train_q_learning, quiet=True)
    failed = _hidden_failures("q5", answer, all_cases["q5"])
    assert failed and all(says in message for _, message in failed), failed


def test_mistakes_in_the_updates_fail_with_what_went_wrong(all_cases):
    def same_action(Q, s, a, r, s2, terminated, alpha, gamma):  # Q[s2, a], not max_a Q[s2, a]
        Q = Q.copy()
        Q[s, a] += alpha * ((r if terminated else r + gamma * Q[s2, a]) - Q[s, a])
        return Q

    def in_place(Q, s, a, r, s2, terminated, alpha, gamma):
        Q[s, a] += alpha * ((r if terminated else r + gamma * Q[s2].max()) - Q[s, a])
        return Q

    def sarsa_in_place(Q, s, a, r, s2, a2, terminated, alpha, gamma):
        Q[s, a] += alpha * ((r if terminated else r + gamma * Q[s2, a2]) - Q[s, a])
        return Q

    report = str(check("q2", same_action, quiet=True))
    assert "the target used Q[s2, a] = Q[1, 0] = 1" in report, report
    failed = _hidden_failures("q2", same_action, all_cases["q2"])
    assert failed and {kind for kind, _ in failed} == \
        {"a transition whose action is not the best one in s2"}, failed
    for qid, answer in [("q2", in_place), ("q3", sarsa_in_place)]:
        report = str(check(qid, answer, quiet=True))
        assert "changed the array passed to it (Q), the caller's own: work on a copy " \
               "(Q = Q.copy())" in report, report

    def numpy_int(*args):
        return np.int64(epsilon_greedy(*args))

    report = str(check("q1", numpy_int, quiet=True))
    assert "returned a numpy integer (numpy.int64" in report and "Python int" in report
    assert _hidden_failures("q1", numpy_int, all_cases["q1"])


def test_a_failure_caused_by_q2_is_blamed_on_q2():
    def same_action(Q, s, a, r, s2, terminated, alpha, gamma):
        Q = Q.copy()
        Q[s, a] += alpha * ((r if terminated else r + gamma * Q[s2, a]) - Q[s, a])
        return Q

    def replay_q_learning(n_states, n_actions, experience, alpha, gamma):
        Q = np.zeros((n_states, n_actions))
        for s, a, r, s2, terminated in experience:  # the q2 the notebook defines, by name
            Q = q_learning_update(Q, s, a, r, s2, terminated, alpha, gamma)
        return Q

    namespace = globals()
    good = namespace["q_learning_update"]
    assert check("q4", replay_q_learning, quiet=True)
    namespace["q_learning_update"] = same_action  # the notebook's q2 cell, written wrong
    try:
        for qid, answer in [("q4", replay_q_learning), ("q5", train_q_learning)]:
            report = check(qid, answer, quiet=True)
            failed = [o.message for o in report.outcomes if not o.passed]
            assert failed and all(m.startswith("q_learning_update (q2) is wrong on this input, "
                                               "fix it first") for m in failed), (qid, failed)
    finally:
        namespace["q_learning_update"] = good
    assert lab.dependency_note("q5", {"q2"}).startswith(
        "this question uses q_learning_update (q2), which fails checks of its own: fix it first")


def test_solution_gets_full_marks_and_blank_lab_zero(tmp_path):
    submissions = tmp_path / "submissions"
    submissions.mkdir()
    # The solution as a student hands it in without re-running part 2's two long experiments
    # (the maze DQNs and the ablation table, about 2 minutes; no answer uses them, and nbval
    # runs the whole notebook): the answers are all there, so are the other experiments.
    answers = nbformat.read(SOLUTION, as_version=4)
    answers.cells = [c for c in answers.cells if c.metadata.get("coursekit", {}).get("kind")
                     or not any(long in c.source for long in ("dqn.dqn(maze", "print_ablation("))]
    assert len(answers.cells) == len(nbformat.read(SOLUTION, as_version=4).cells) - 3
    nbformat.write(answers, submissions / "solution.ipynb")
    nbformat.write(make_student_notebook(read_lab(SOLUTION)), submissions / "blank.ipynb")
    mistakes = nbformat.read(SOLUTION, as_version=4)
    for cell in mistakes.cells:  # the mistakes of the issue, as a student's notebook has them
        cid = cell.metadata.get("coursekit", {}).get("id")
        if cid == "q1":
            cell.source = cell.source.replace("return int(best[int(u_tie * len(best))])",
                                              "return best[int(u_tie * len(best))]")
        elif cid == "q2":
            cell.source = cell.source.replace("r + gamma * Q[s2].max()", "r + gamma * Q[s2, a]")
        elif cid == "q3":
            cell.source = cell.source.replace("Q = Q.copy()", "pass")
    # Only q1-q5 are looked at below: the rest of the notebook (its long experiments) is left
    # out, as a student who stopped after q5 would.
    ids = [cell.metadata.get("coursekit", {}).get("id") for cell in mistakes.cells]
    mistakes.cells = mistakes.cells[:ids.index("check-q5") + 1]
    nbformat.write(mistakes, submissions / "mistakes.ipynb")
    records = grade(str(SOLUTION), submissions, tmp_path / "out", workers=2,
                    options=GradeOptions(timeout=900, cell_timeout=300), progress=False)
    by_name = {Path(r["file"]).stem: r for r in records}
    solution, blank = by_name["solution"], by_name["blank"]
    wrong = by_name["mistakes"]["questions"]
    assert all("returned a numpy integer" in c["message"] for c in wrong["q1"]["public"]
               if not c["passed"]) and wrong["q1"]["points"] < 2
    assert "a transition whose action is not the best one in s2" in wrong["q2"]["hidden_failed"]
    assert any("the target used Q[s2, a]" in c["message"] for c in wrong["q2"]["public"])
    assert any("changed the array passed to it (Q)" in c["message"] for c in wrong["q3"]["public"])
    for qid in ("q4", "q5"):
        assert wrong[qid]["note"].startswith("this question uses "), wrong[qid]
        assert "q_learning_update (q2)" in wrong[qid]["note"]
    feedback = (tmp_path / "out" / "feedback" / "mistakes.md").read_text()
    assert "failed: a transition whose action is not the best one in s2" in feedback
    assert solution["status"] == "graded", solution["notes"]
    assert solution["total"] == solution["max"] == lab.max_points == 15 + 6  # part 2 (deep Q-learning): 6
    for qid, q in solution["questions"].items():
        assert q["points"] == q["max"], (qid, q)
        assert q["hidden_passed"] == q["hidden_total"]
    assert blank["status"] == "graded" and blank["total"] == 0
    for qid, q in blank["questions"].items():
        if lab[qid].kind == "function":
            assert q["note"].lower().rstrip(".") == "not implemented yet", (qid, q)
        else:
            assert all("not answered yet" in c["message"] for c in q["public"]), (qid, q)
    feedback = (tmp_path / "out" / "feedback" / "blank.md").read_text()
    assert "not implemented yet" in feedback.lower()


# -- Part 2: deep Q-learning on the grid world ----------------------------------------------------
def dqn_targets(rewards, next_q, terminated, gamma):  # a student's, written independently
    return np.array([r if t else r + gamma * max(row) for r, row, t in
                     zip(rewards, next_q, terminated)])


def test_dqn_targets_pass_public_and_hidden_cases(all_cases):
    assert_passes_every_case(lab["q10"], all_cases["q10"], dqn_targets)
    assert lab["q10"].reference(*lab["q10"].cases()[0].args).tolist() == \
        pytest.approx([0.86, 1.0, 0.23], abs=1e-12)
    bootstraps_at_the_end = lambda r, q, t, g: dqn_targets(r, q, np.zeros_like(t), g)
    assert not check("q10", bootstraps_at_the_end, quiet=True)


def test_dqn_judge_accepts_q_star_and_rejects_a_wrong_network(all_cases):
    from coursekit import mdp
    from coursekit.labs.lab2 import DQN_VALUE_TOL

    case = lab["q11"].cases()[0]
    world, _, gamma, _ = case.args
    Q_star = mdp.value_iteration(world, gamma).Q
    assert lab["q11"].judge_answer(case, Q_star + DQN_VALUE_TOL / 2).passed
    assert "further apart than 0.1" in lab["q11"].judge_answer(case, Q_star + 0.2).message
    wrong = Q_star.copy()
    wrong[world.start] = wrong[world.start][::-1]  # same value, the wrong way from the start
    assert "not optimal from the start" in lab["q11"].judge_answer(case, wrong).message
    assert "shape (11, 4)" in lab["q11"].judge_answer(case, Q_star[:5]).message
    assert len(all_cases["q11"]) == 2


def test_coursekit_dqn_learns_the_4x3_world_and_the_ablations_hurt():
    """The notebook's table, seeds 0-4 (measured: with both devices max |V_net - V*| 0.004-0.07,
    without replay 0.45-1.3; see the notebook). Margins, not the exact numbers: torch's results
    differ a little between CPUs."""
    from coursekit.labs.lab2 import ablation_errors

    both, no_replay = ablation_errors(), ablation_errors(replay=False)
    no_target = ablation_errors(target_network=False)
    assert both.max() < 0.15 and both.mean() < 0.06, both
    assert no_replay.min() > 0.3 and no_replay.mean() > 3 * no_target.mean(), no_replay
    assert no_target.mean() > both.mean(), (no_target, both)
    # The judge reruns two seeds only: that is the table's answer because it is every seed's
    # (measured 3.2-11x).
    assert (no_replay > 2 * no_target).all(), (no_replay, no_target)
    assert lab["q12"].reference("replay") is None
    wrong = lab["q12"].reference("target_network")
    assert "without replay" in wrong and not any(ch.isdigit() for ch in wrong), wrong
    assert "expected one of" in lab["q12"].reference("both")


def test_dqn_reuses_the_replay_buffer_and_features():
    from coursekit.dqn import ReplayBuffer, one_hot_features, row_col_features

    buffer = ReplayBuffer(3)
    for i in range(5):
        buffer.add(i, i % 4, float(i), i + 1, i == 4)
    assert len(buffer) == 3 and sorted(buffer.states.tolist()) == [2, 3, 4]
    assert buffer.latest(2)[0].tolist() == [3, 4] and buffer.latest(1)[4].tolist() == [True]
    world = robot_in_a_room()
    assert one_hot_features(world).shape == (11, 11)
    rc = row_col_features(world)
    assert rc.shape == (11, 2) and rc.min() == 0 and rc.max() == 1
    assert rc[world.start].tolist() == [1.0, 0.0]
