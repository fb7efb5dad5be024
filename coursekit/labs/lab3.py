"""Lab 3, DeepTraffic: from Q-learning to deep Q-learning: reference answers, checks, judges.

Students import ``check`` from here (``check("q1", td_target)``). The code questions (q1-q6)
are exact: the random numbers an answer uses are given to it as uniforms, so a reference can
compute the same result. The trained net (q7, q8) is judged by its DeepTraffic score: it comes
back from the student's kernel as data (its config and weights, never code) and the grader
evaluates it itself with the original protocol's 500 runs x 2000 frames in fast mode, seed 0
(the same roads for every student; the exact mode's chained runs score the same net
differently by the noise of a median of 500 runs, typically a few tenths of a mph and now and
then nearly 1 mph, see ``coursekit.deeptraffic.evaluate``).
"""

from __future__ import annotations

import numpy as np

from coursekit import tabular
from coursekit.checking import Case, Lab, cached_by_data
from coursekit.deeptraffic.config import PASS_MARK  # 65 mph, the course's requirement

lab = Lab("lab3_deeptraffic")
check = lab.check

#: What the answers must not call: coursekit's own deep Q-learning pieces.
FORBID = [f"coursekit.deeptraffic.brain.{name}" for name in (
    "td_target", "td_loss", "epsilon_schedule", "epsilon_greedy", "net_input")] + [
    "coursekit.tabular.td_target", "coursekit.tabular.epsilon_greedy"]  # the tabular versions

BONUS_MARKS = (68.0, 71.0)
EVALUATION = {"runs": 500, "frames": 2000, "mode": "fast", "seed": 0}


# -- q1, q2: the TD target and the loss ---------------------------------------------------------
@lab.question("q1", name="td_target", points=2, forbid=FORBID, atol=1e-9,
              title="The Q-learning target for a batch (S&B eq. 6.8)")
def q1(rewards, next_q, gamma):
    return tabular.td_target(np.asarray(rewards), np.max(next_q, axis=1), gamma)


@q1.public_cases
def _():
    rng = np.random.default_rng(1)
    return [
        Case(np.array([1.0, -0.5]), np.array([[0.0, 2.0, 1.0, 0.0, 0.0],
                                              [3.0, -1.0, 0.0, 0.0, 0.0]]), 0.5,
             description="two experiences: 1 + 0.5 * 2 = 2 and -0.5 + 0.5 * 3 = 1"),
        Case(np.array([0.3]), np.array([[-1.0, -2.0, -3.0, -4.0, -5.0]]), 0.9,
             description="all next values negative: the max is -1"),
        Case(np.array([2.0, 2.0]), np.ones((2, 5)), 0.0, description="gamma = 0: the reward"),
        Case(rng.normal(size=64), rng.normal(size=(64, 5)), 0.8,
             description="a random batch of 64"),
    ]


@lab.question("q2", name="td_loss", points=2, forbid=FORBID, atol=1e-9,
              title="The loss on the taken actions only")
def q2(q, actions, targets):
    taken = np.asarray(q)[np.arange(len(actions)), actions]
    return float(0.5 * np.sum((taken - targets) ** 2))


@q2.public_cases
def _():
    rng = np.random.default_rng(2)
    return [
        Case(np.array([[1.0, 0, 0, 0, 0], [0, 0, 0, 4.0, 0]]), np.array([0, 3]),
             np.array([2.0, 1.0]), description="0.5 * ((1 - 2)^2 + (4 - 1)^2) = 5"),
        Case(np.array([[1.0, 9.0, 9.0, 9.0, 9.0]]), np.array([0]), np.array([1.0]),
             description="the other actions' values do not count"),
        Case(rng.normal(size=(64, 5)), rng.integers(0, 5, 64), rng.normal(size=64),
             description="a random batch of 64"),
    ]


# -- q3, q4: exploring ---------------------------------------------------------------------------
@lab.question("q3", name="epsilon_at", points=1, forbid=FORBID, atol=1e-12,
              title="The original's epsilon schedule")
def q3(age, burnin, total, epsilon_min):
    return float(min(1.0, max(epsilon_min, 1.0 - (age - burnin) / (total - burnin))))


@q3.public_cases
def _():
    return [
        Case(0, 1000, 10000, 0.0, description="age 0: during the burn-in, 1"),
        Case(1000, 1000, 10000, 0.0, description="the end of the burn-in, 1"),
        Case(5500, 1000, 10000, 0.0, description="half way down: 0.5"),
        Case(9999, 1000, 10000, 0.05, description="almost done, clamped at epsilon_min 0.05"),
        Case(50000, 1000, 10000, 0.0, description="long after: epsilon_min"),
    ]


@lab.question("q4", name="epsilon_greedy", points=2, forbid=FORBID,
              title="Epsilon-greedy over a batch of cars")
def q4(q_values, epsilon, u_explore, u_action):
    uniforms = np.stack([u_explore, u_action, np.zeros(len(u_explore))], axis=1)
    return tabular.epsilon_greedy(q_values, epsilon, uniforms, ties="first")


@q4.public_cases
def _():
    rng = np.random.default_rng(4)
    q = np.array([[0.0, 2.0, 1.0, 0.0, 0.0], [5.0, 5.0, 0.0, 0.0, 1.0]])
    return [
        Case(q, 0.1, np.array([0.5, 0.5]), np.array([0.9, 0.9]),
             description="no car explores: argmax, the first on ties"),
        Case(q, 0.1, np.array([0.05, 0.5]), np.array([0.9, 0.9]),
             description="car 0 explores: action floor(0.9 * 5) = 4"),
        Case(q, 1.0, np.array([0.99, 0.0]), np.array([0.0, 0.5]),
             description="epsilon = 1: every car explores"),
        Case(rng.normal(size=(32, 5)), 0.3, rng.random(32), rng.random(32),
             description="32 random cars"),
    ]


# -- q5, q6: experience replay -------------------------------------------------------------------
@lab.question("q5", name="replay_slot", points=1, forbid=FORBID,
              title="Where the next experience goes")
def q5(n_stored, capacity, u):
    return int(n_stored) if n_stored < capacity else int(np.floor(u * capacity))


@q5.public_cases
def _():
    return [
        Case(0, 3000, 0.7, description="an empty memory: slot 0"),
        Case(2999, 3000, 0.7, description="one slot left: slot 2999"),
        Case(3000, 3000, 0.7, description="full: a random slot, floor(0.7 * 3000) = 2100"),
        Case(3000, 3000, 0.0, description="full, u = 0: slot 0"),
    ]


@lab.question("q6", name="sample_batch", points=2, forbid=FORBID, atol=0,
              title="Sampling a batch from the memory")
def q6(states, actions, rewards, next_states, n_stored, u):
    i = np.floor(np.asarray(u) * n_stored).astype(int)
    return states[i], actions[i], rewards[i], next_states[i]


@q6.public_cases
def _():
    rng = np.random.default_rng(6)
    capacity, width = 10, 3
    memory = (rng.normal(size=(capacity, width)), rng.integers(0, 5, capacity),
              rng.normal(size=capacity), rng.normal(size=(capacity, width)))
    return [
        Case(*memory, 10, np.array([0.0, 0.55, 0.999]), description="a full memory of 10"),
        Case(*memory, 4, np.array([0.5, 0.5, 0.9, 0.1]),
             description="4 stored: only slots 0..3 (drawn with replacement)"),
        Case(*memory, 10, rng.random(64), description="a batch of 64 from 10"),
    ]


# -- q7, q8: the trained net ---------------------------------------------------------------------
def net_score(agent) -> float:
    """The score of a trained net, evaluated as the grader does (once per net)."""
    from coursekit.deeptraffic import Agent

    if not isinstance(agent, Agent):
        raise TypeError(f"expected a trained net (the Agent that train() returns), got "
                        f"{type(agent).__name__}")
    return _score(agent)


@cached_by_data
def _score(agent) -> float:
    from coursekit.deeptraffic import evaluate

    return evaluate(agent, config=agent.config.game, **EVALUATION).score


def _net_judge(agent, mark):
    from coursekit.deeptraffic import Agent

    if not isinstance(agent, Agent):
        return f"my_net is of type {type(agent).__name__}, not a trained net: expected {NET_EXPECTED}"
    score = net_score(agent)
    if score >= mark:
        return None
    return (f"your net scores {score:.2f} mph ({EVALUATION['runs']} runs x "
            f"{EVALUATION['frames']} frames): below {mark:g} mph")


NET_EXPECTED = ("the trained net, the Agent that train() returns: assign my_net = agent, where "
                "agent = train(config, ...)")

lab.question("q7", name="my_net", points=4, kind="value", expects=NET_EXPECTED,
             title=f"A net that reaches the course's {PASS_MARK:g} mph")(_net_judge)
lab.question("q8", name="my_net", points=2, kind="value", cell="q7", expects=NET_EXPECTED,
             title="Faster: 68 and 71 mph")(_net_judge)


@lab["q7"].public_cases
def _():
    return [Case(PASS_MARK, description=f"reaches {PASS_MARK:g} mph")]


@lab["q8"].public_cases
def _():
    return [Case(mark, description=f"reaches {mark:g} mph") for mark in BONUS_MARKS]
