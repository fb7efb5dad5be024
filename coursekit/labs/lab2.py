"""Lab 2, Q-learning: learning from experience: reference answers, public checks and judges.

Students import ``check`` from here (``check("q2", q_learning_update)``). The grader uses the same
questions plus the hidden cases of the solution notebook: random Q tables and random experience
sequences drawn at grading time, so the expected table is exact (as Berkeley CS188's autograder
replays fixed experience). The training loop (q5) cannot match a reference bit for bit, since
every student draws random numbers their own way; it is judged by outcome, against the Q* of
value iteration. The analysis answers (q6-q9) are judged by running the experiment they are
about.
"""

from __future__ import annotations

import functools

import numpy as np

from coursekit import mdp, tabular
from coursekit.checking import Case, Lab, compare
from coursekit.gridworld import RIGHT, GridWorld, cliff_walking, follow_policy, robot_in_a_room

lab = Lab("lab2_q_learning")
check = lab.check

#: What the answers must not call: coursekit's own TD methods and its planning.
FORBID = [f"coursekit.tabular.{name}" for name in (
    "epsilon_greedy", "epsilon_greedy_probs", "td_target", "q_learning_update", "sarsa_update",
    "expected_sarsa_update", "q_learning", "sarsa", "expected_sarsa", "run_many")] + [
    f"coursekit.mdp.{name}" for name in (
        "q_values", "bellman_backup", "value_iteration", "policy_evaluation", "policy_iteration",
        "greedy_policy")]


def _pair_words(case):
    return lambda index: f"Q[{int(index[0])}, {int(index[1])}]" if len(index) == 2 else \
        f"index {tuple(int(i) for i in index)}"


# -- q1: epsilon-greedy ----------------------------------------------------------------------------
def _action_judge(case, expected, got):
    q_row, epsilon, u_explore, u_action, u_tie = case.args
    if isinstance(got, np.integer):
        return (f"returned a numpy integer (numpy.{type(got).__name__} {int(got)}); the text asks "
                f"for a Python int: return int(...) of it")
    if isinstance(got, bool) or not isinstance(got, int):
        return f"expected an action number (an int), got {type(got).__name__} {got!r}"
    if got == expected:
        return None
    best = np.flatnonzero(np.asarray(q_row) == np.max(q_row))
    if u_explore < epsilon:
        why = (f"u_explore = {u_explore:.3g} < epsilon = {epsilon:g}: this step explores, "
               f"with a uniformly random action taken from u_action = {u_action:.3g}")
    else:
        why = (f"u_explore = {u_explore:.3g} >= epsilon = {epsilon:g}: this step is greedy; the "
               f"best actions are {best.tolist()}" +
               (f" (a tie, broken by u_tie = {u_tie:.3g})" if len(best) > 1 else ""))
    return f"expected action {expected}, got {got}: {why}"


@lab.question("q1", name="epsilon_greedy", points=2, forbid=FORBID, judge=_action_judge,
              title="Epsilon-greedy action selection")
def q1(q_row, epsilon, u_explore, u_action, u_tie):
    return tabular.epsilon_greedy(q_row, epsilon, [u_explore, u_action, u_tie])


@q1.public_cases
def _():
    row = np.array([0.0, 2.0, -1.0, 0.5])
    ties = np.array([1.0, 3.0, 3.0, 0.0, 3.0])
    return [
        Case(row, 0.1, 0.5, 0.1, 0.7, description="one best action, u_explore >= epsilon: greedy"),
        Case(row, 0.1, 0.05, 0.6, 0.7, description="u_explore < epsilon: explore, action 2"),
        Case(row, 0.1, 0.05, 0.99, 0.0, description="u_explore < epsilon: explore, action 3"),
        Case(ties, 0.2, 0.9, 0.0, 0.1, description="three tied best actions, u_tie = 0.1: the first"),
        Case(ties, 0.2, 0.9, 0.0, 0.5, description="three tied best actions, u_tie = 0.5: the second"),
        Case(ties, 0.2, 0.9, 0.0, 0.95, description="three tied best actions, u_tie = 0.95: the third"),
        Case(np.zeros(4), 0.0, 0.0, 0.9, 0.6, description="epsilon = 0 never explores, Q = 0: a tie"),
        Case(row, 1.0, 0.999, 0.3, 0.0, description="epsilon = 1 always explores"),
    ]


# -- q2, q3: the updates ---------------------------------------------------------------------------
def _moved(Q, s, a, target, alpha):
    """Q with Q[s, a] moved a step alpha towards target (S&B eq. 2.4), for the judges."""
    Q = np.array(Q, dtype=np.float64)
    Q[s, a] += alpha * (target - Q[s, a])
    return Q


def _update_judge(mistakes):
    """A judge comparing with the reference and, on a mismatch, naming the mistake whose result
    the answer equals. ``mistakes(case)`` lists (wrong table, sentence)."""
    def judge(case, expected, got):
        message = compare(expected, got, 1e-9, _pair_words(case))
        if message is None:
            return None
        got = np.asarray(got, dtype=np.float64) if np.asarray(got).dtype.kind in "biuf" else None
        for wrong, why in mistakes(case):
            if got is not None and got.shape == wrong.shape and np.allclose(got, wrong, atol=1e-9):
                return why
        return message
    return judge


def _q_learning_mistakes(case):
    Q, s, a, r, s2, terminated, alpha, gamma = case.args
    Q = np.asarray(Q, dtype=np.float64)
    out = []
    if Q[s2, a] != Q[s2].max() and not terminated:
        out.append((_moved(Q, s, a, r + gamma * Q[s2, a], alpha),
                    f"the target used Q[s2, a] = Q[{s2}, {a}] = {Q[s2, a]:.4g}, the value of the "
                    f"same action in s2; Q-learning's target takes the best action there: "
                    f"r + gamma * max_a Q[s2, a], with max_a Q[{s2}, a] = {Q[s2].max():.4g}"))
    if terminated:
        out.append((_moved(Q, s, a, r + gamma * Q[s2].max(), alpha),
                    "this step ended the episode (terminated=True): the target is r alone, "
                    "without gamma * max_a Q[s2, a]"))
    return out


@lab.question("q2", name="q_learning_update", points=2, forbid=FORBID, atol=1e-9,
              judge=_update_judge(_q_learning_mistakes), untouched=True,
              title="The Q-learning update (S&B eq. 6.8)")
def q2(Q, s, a, r, s2, terminated, alpha, gamma):
    return tabular.q_learning_update(Q, s, a, r, s2, alpha, gamma, terminated)


def _small_table():
    return np.array([[0.0, 0.0], [1.0, 2.0], [0.5, -0.5]])


@q2.public_cases
def _():
    rng = np.random.default_rng(2)
    return [
        Case(_small_table(), 0, 1, -1.0, 1, False, 0.5, 0.9,
             description="Q[0, 1] from 0 towards -1 + 0.9 * max(1, 2) = 0.8: 0.4"),
        Case(_small_table(), 0, 1, -1.0, 1, True, 0.5, 0.9,
             description="the same step, but it ends the episode: target -1"),
        Case(_small_table(), 0, 0, 0.5, 1, False, 0.5, 0.9,
             description="action 0, not the best action in s2 = 1: target 0.5 + 0.9 * max(1, 2) "
                         "= 2.3, so Q[0, 0] becomes 1.15"),
        Case(_small_table(), 2, 0, 0.0, 2, False, 0.1, 1.0,
             description="bumping into a wall: s2 = s"),
        Case(rng.normal(size=(11, 4)), 3, 2, 0.7, 6, False, 0.3, 0.95,
             description="a random 11x4 table"),
    ]


def _sarsa_mistakes(case):
    Q, s, a, r, s2, a2, terminated, alpha, gamma = case.args
    Q = np.asarray(Q, dtype=np.float64)
    out = []
    if Q[s2, a2] != Q[s2].max() and not terminated:
        out.append((_moved(Q, s, a, r + gamma * Q[s2].max(), alpha),
                    f"the target used max_a Q[s2, a] (Q-learning's); SARSA's target uses the "
                    f"action taken next, a2 = {a2}: r + gamma * Q[s2, a2]"))
    if terminated:
        out.append((_moved(Q, s, a, r + gamma * Q[s2, a2], alpha),
                    "this step ended the episode (terminated=True): the target is r alone, "
                    "without gamma * Q[s2, a2]"))
    return out


@lab.question("q3", name="sarsa_update", points=1, forbid=FORBID, atol=1e-9,
              judge=_update_judge(_sarsa_mistakes), untouched=True,
              title="The SARSA update (S&B eq. 6.7)")
def q3(Q, s, a, r, s2, a2, terminated, alpha, gamma):
    return tabular.sarsa_update(Q, s, a, r, s2, a2, alpha, gamma, terminated)


@q3.public_cases
def _():
    rng = np.random.default_rng(3)
    return [
        Case(_small_table(), 0, 1, -1.0, 1, 0, False, 0.5, 0.9,
             description="a2 = 0: target -1 + 0.9 * Q[1, 0] = -0.1"),
        Case(_small_table(), 0, 1, -1.0, 1, 1, False, 0.5, 0.9,
             description="a2 = 1, the greedy action: the same as Q-learning here"),
        Case(_small_table(), 0, 1, -1.0, 1, 0, True, 0.5, 0.9,
             description="the step ends the episode: target -1"),
        Case(rng.normal(size=(11, 4)), 3, 2, 0.7, 6, 1, False, 0.3, 0.95,
             description="a random 11x4 table"),
    ]


# -- q4: replaying experience ----------------------------------------------------------------------
#: The example of the notebook, replayed by hand there: Q = [[0, 0.45], [0.75, 0]].
HAND_EXAMPLE = [(0, 1, 0.0, 1, False), (1, 0, 1.0, 1, True)] * 2 + [(0, 1, 0.0, 1, False)]


@lab.question("q4", name="replay_q_learning", points=2, forbid=FORBID, atol=1e-9,
              where=_pair_words, uses=["q2"], title="Replaying a sequence of transitions")
def q4(n_states, n_actions, experience, alpha, gamma):
    Q = np.zeros((n_states, n_actions))
    for s, a, r, s2, terminated in experience:
        Q = tabular.q_learning_update(Q, s, a, r, s2, alpha, gamma, terminated)
    return Q


def random_experience(world, episodes: int, seed: int, max_steps: int = 1000):
    """Episodes of uniformly random behaviour in ``world``: a list of ``episodes`` lists of
    transitions ``(s, a, r, s2, terminated)``.

    Actions are ``rng.integers(A)`` and next states are sampled from the MDP with ``rng.random()``
    (:class:`coursekit.tabular.MDPSimulator`), ``rng = np.random.default_rng(seed)``; an episode
    longer than ``max_steps`` is cut off (its last transition is then not terminal).
    """
    rng = np.random.default_rng(seed)
    sim = tabular.MDPSimulator(world)
    out = []
    for _ in range(episodes):
        s, episode = world.start, []
        for _ in range(max_steps):
            a = int(rng.integers(world.n_actions))
            s2, r, terminated = sim.step(s, a, rng.random())
            episode.append((int(s), a, float(r), int(s2), bool(terminated)))
            s = int(s2)
            if terminated:
                break
        out.append(episode)
    return out


@q4.public_cases
def _():
    world = robot_in_a_room(noise=0.0)
    walk = [t for episode in random_experience(world, 10, seed=4) for t in episode]
    return [
        Case(2, 2, list(HAND_EXAMPLE), 0.5, 0.9,
             description="the example worked by hand: Q = [[0, 0.45], [0.75, 0]]"),
        Case(3, 2, [], 0.5, 0.9, description="no experience at all: Q stays 0"),
        Case(world.n_states, world.n_actions, walk, 0.2, 0.9,
             description=f"ten random episodes on the 4x3 world ({len(walk)} transitions)"),
    ]


# -- q5: the training loop, judged by outcome ----------------------------------------------------
STRICT_VALUE_TOL = 0.01  # deterministic worlds: Q-learning's values converge exactly
NOISY_TOL = 0.15  # noisy worlds: a constant step size leaves the values fluctuating


def _learns_q_star(case, Q_star, got):
    """``None`` if ``got = (Q, returns)`` shows that Q-learning has worked on ``case``'s world.

    Deterministic world (noise 0): the greedy policy of Q is optimal in every state and
    ``max_a Q(start, a)`` is within 0.01 of V*(start). Noisy world: at the start state, both the
    learned value and the true value of the greedy policy are within 0.15 of V*(start).
    """
    world, episodes, epsilon, gamma = case.args[0], case.args[1], case.args[3], case.args[4]
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        return "expected a pair (Q, returns), as the docstring says"
    Q, returns = (np.asarray(x) for x in got)
    S, A = world.n_states, world.n_actions
    if Q.shape != (S, A) or Q.dtype.kind not in "iuf":
        return f"Q: expected an array of numbers of shape ({S}, {A}), got shape {Q.shape}"
    if returns.shape != (episodes,) or returns.dtype.kind not in "iuf":
        fewer = returns.ndim == 1 and len(returns) < episodes
        return (f"returns: expected one number per episode, shape ({episodes},), got "
                f"{returns.shape}" + (f": {episodes - len(returns)} episode(s) too few?"
                                      if fewer else ""))
    if not (np.isfinite(Q).all() and np.isfinite(returns).all()):
        return "Q or returns contain NaN or infinite values"
    if episodes > 1 and returns[-1] == 0 and np.all(returns[:-1] != 0):
        return (f"the return of the last episode (returns[{episodes - 1}]) is 0, and no other "
                f"is: did the loop run one episode too few (range(episodes - 1))? Run all "
                f"{episodes} episodes")
    Q = Q.astype(np.float64)
    if case.kwargs.get("max_steps") == 1:
        return _truncated_judge(world, epsilon, gamma, Q, returns)
    if epsilon == 0 and world.noise > 0:
        return _seeded_once_judge(returns)
    V_star = Q_star.max(axis=1)
    s0, strict = world.start, world.noise == 0
    tol = STRICT_VALUE_TOL if strict else NOISY_TOL
    learned = Q[s0].max()
    if abs(learned - V_star[s0]) > tol:
        return (f"your Q says the start state is worth max_a Q(start, a) = {learned:.4f}, but "
                f"V*(start) = {V_star[s0]:.4f} (value iteration): further apart than {tol:g}")
    policy = np.argmax(Q >= Q.max(axis=1, keepdims=True) - 1e-12, axis=1)
    V_pi = mdp.policy_evaluation(world, policy, gamma)
    states = np.flatnonzero(~world.terminal) if strict else np.array([s0])
    loss = V_star[states] - V_pi[states]
    worst = int(states[np.argmax(loss)])
    limit = 1e-6 if strict else NOISY_TOL
    if loss.max() > limit:
        row, col = world.cell(worst)
        return (f"the greedy policy of your Q is not good enough: from state {worst} (row {row}, "
                f"col {col}) it is worth {V_pi[worst]:.4f}, an optimal policy "
                f"{V_star[worst]:.4f}")
    return None


def _truncated_judge(world, epsilon, gamma, Q, returns):
    """Episodes of one step from the start (max_steps = 1): every episode is truncated, and
    Q-learning only ever updates Q(start, .), each towards r + gamma max_a Q(s2, a), where
    Q(s2, .) stays 0 unless s2 is the start itself. In a deterministic world Q(start, .)
    converges to the fixed point of that."""
    s0 = world.start
    probs = world.P[:, s0, :]  # (A, S)
    Q0 = np.zeros(world.n_actions)
    for _ in range(2000):
        Q0 = world.R[s0] + gamma * probs[:, s0] * Q0.max()
    others = np.delete(np.arange(world.n_states), s0)
    one_step = np.isclose(returns[:, None], world.R[s0][None, :], atol=1e-9).any(axis=1)
    if not one_step.all():
        return (f"with max_steps = 1 every episode is one step, so every return is one step's "
                f"reward ({', '.join(f'{r:g}' for r in np.unique(world.R[s0]))}), but "
                f"returns[{int(np.argmin(one_step))}] is not: stop each episode after max_steps "
                f"steps")
    if np.any(Q[others] != 0):
        return ("with max_steps = 1 the agent never gets past its first step, so only "
                "Q(start, .) can change, but other entries of your Q did: stop each episode "
                "after max_steps steps")
    bootstrap = probs[:, s0] > 0
    if np.allclose(Q[s0][bootstrap], world.R[s0][bootstrap], atol=1e-3) and \
            not np.allclose(Q0[bootstrap], world.R[s0][bootstrap], atol=1e-3):
        a = int(np.flatnonzero(bootstrap)[0])
        return (f"with max_steps = 1 every episode is cut off after one step (truncated), and "
                f"your updates treated that as the end of the task: Q(start, "
                f"{world.action_names[a]}) = {Q[s0, a]:.4f}, the reward alone. A truncated "
                f"step still bootstraps (target {Q0[a]:.4f} here): pass terminated, not "
                f"terminated or truncated, to the update")
    worst = int(np.argmax(np.abs(Q[s0] - Q0)))
    if abs(Q[s0, worst] - Q0[worst]) > 5e-3:
        return (f"with max_steps = 1, Q(start, {world.action_names[worst]}) should settle at "
                f"{Q0[worst]:.4f}, yours is {Q[s0, worst]:.4f}")
    return None


def _seeded_once_judge(returns):
    """A greedy agent (epsilon = 0) in a noisy world: the slips make episodes differ, unless
    the environment draws the same numbers in every episode (seeded again each time)."""
    last = returns[-100:]
    if len(np.unique(np.round(last, 9))) <= 2:
        return (f"the last {len(last)} episodes all have the same return or two ({last[-1]:g}): "
                f"in this noisy world the slips make episodes differ, unless the environment "
                f"draws the same random numbers in every episode. Seed it once, at the first "
                f"env.reset(seed=...), and call env.reset() without a seed afterwards")
    return None


@lab.question("q5", name="train_q_learning", points=3, forbid=FORBID, judge=_learns_q_star,
              uses=["q1", "q2"], title="A Q-learning agent on a grid world")
def q5(world, episodes, alpha, epsilon, gamma, seed, max_steps=1000):
    """The reference is what the agent should learn: Q* by value iteration."""
    return mdp.value_iteration(world, gamma, tol=1e-12, keep_history=False).Q


@q5.public_cases
def _():
    return [
        Case(robot_in_a_room(noise=0.0), 500, 0.5, 0.5, 0.9, 0,
             description="4x3 world without noise, 500 episodes, alpha 0.5, epsilon 0.5, "
                         "gamma 0.9: optimal greedy policy, V(start) within 0.01"),
        Case(robot_in_a_room(), 1000, 0.05, 0.5, 0.9, 0,
             description="AIMA's 4x3 world (noise 0.2), 1000 episodes, alpha 0.05, epsilon 0.5, "
                         "gamma 0.9: V(start) and the greedy policy's value within 0.15"),
        Case(robot_in_a_room(noise=0.0), 300, 0.5, 0.5, 0.9, 0, max_steps=1,
             description="max_steps = 1: every episode is truncated after one step, and its "
                         "update still bootstraps"),
        Case(robot_in_a_room(), 300, 0.5, 0.0, 0.9, 0,
             description="a greedy agent (epsilon = 0) in the noisy 4x3 world: the environment "
                         "is seeded once, so episodes differ"),
    ]


# -- q6, q7: cliff walking (Sutton & Barto Example 6.6) --------------------------------------------
#: The notebook runs 100 x 500 episodes; the judges a smaller version with the same outcome
#: (checked for several seeds), which costs a second or two.
CLIFF = {"runs": 20, "episodes": 200, "alpha": 0.5, "epsilon": 0.1, "gamma": 1.0, "seed": 0}


@functools.cache
def cliff_results():
    """Q-learning's and SARSA's runs on cliff walking (S&B Example 6.6's settings, ``CLIFF``)."""
    world = cliff_walking()
    settings = dict(CLIFF)
    runs, episodes = settings.pop("runs"), settings.pop("episodes")
    return {method: tabular.run_many(method, world, runs, episodes, **settings)
            for method in ("q_learning", "sarsa")}


def greedy_path(world, policy, max_steps: int = 100):
    """``(cells, ended)``: :func:`coursekit.gridworld.follow_policy`'s walk, and whether it
    reached a terminal (the students' notebooks call it by this name)."""
    cells, end = follow_policy(world, policy, max_steps)
    return cells, end is not None


def cliff_path_kind(world, policy) -> str:
    """'edge' if the greedy path reaches the goal along the cliff (row 2), 'safe' if it reaches
    it keeping away from the cliff, 'lost' if it never reaches the goal."""
    cells, ended = greedy_path(world, policy)
    if not ended:
        return "lost"
    edge = sum(1 for row, col in set(cells) if row == world.shape[0] - 2 and
               1 <= col <= world.shape[1] - 2)
    return "edge" if edge >= world.shape[1] - 4 else "safe"


def _choice(answer, options, what=""):
    """``(key, None)`` with the answer as one of ``options`` (case, spaces and dashes ignored),
    or ``(None, message)``."""
    key = answer.strip().lower().replace("-", "_").replace(" ", "_") \
        if isinstance(answer, str) else None
    if key not in options:
        return None, (f"expected one of {options}" + (f" for {what}" if what else "") +
                      f", got {answer!r}")
    return key, None


def _online_judge(answer):
    key, message = _choice(answer, ["sarsa", "q_learning"])
    if message:
        return message
    results = cliff_results()
    online = {m: r.returns[:, -100:].mean() for m, r in results.items()}
    best = max(online, key=online.get)
    return None if key == best else (
        "not what the experiment shows: look again at the two learning curves late in training, "
        "and at the averages over the last 100 episodes printed below them")


lab.question("q6", name="answer_online", points=1, kind="value",
             title="Cliff walking: whose online return is higher?")(_online_judge)


def _paths_judge(answer):
    if not isinstance(answer, (tuple, list)) or len(answer) != 2:
        return "expected a pair (Q-learning's path, SARSA's path), each 'edge' or 'safe'"
    world, results = cliff_walking(), cliff_results()
    wrong = []
    for name, method, given in [("Q-learning", "q_learning", answer[0]),
                                ("SARSA", "sarsa", answer[1])]:
        key, message = _choice(given, ["edge", "safe"], f"{name}'s path")
        if message:
            return message
        truth = cliff_path_kind(world, mdp.greedy_policy(results[method].Q.mean(axis=0)))
        if key != truth:
            wrong.append(name)
    return None if not wrong else f"not right for {' and '.join(wrong)}: draw the paths again"


lab.question("q7", name="answer_paths", points=1, kind="value",
             title="Cliff walking: the paths of the greedy policies")(_paths_judge)


# -- q8: exploration on the corridor ---------------------------------------------------------------
def corridor() -> GridWorld:
    """``a S . . b``: a poor exit (+1) next to the start, a good one (+10) three cells away."""
    return GridWorld(["aS..b"], terminals={"a": 1.0, "b": 10.0})


CORRIDOR = {"runs": 100, "episodes": 300, "alpha": 0.5, "gamma": 0.9, "max_steps": 100,
            "seed": 0}


@functools.lru_cache(maxsize=64)
def corridor_experiment(epsilon) -> tuple[float, float]:
    """Q-learning on the corridor with the notebook's settings: (the fraction of runs whose
    greedy action in S is right, the mean online return over the last 100 episodes)."""
    world = corridor()
    settings = dict(CORRIDOR)
    runs, episodes = settings.pop("runs"), settings.pop("episodes")
    result = tabular.run_many("q_learning", world, runs, episodes, epsilon=epsilon, **settings)
    return (float(np.mean(result.policy[:, world.start] == RIGHT)),
            float(result.returns[:, -100:].mean()))


def _greedy_exit_judge(answer):
    key, message = _choice(answer, ["a", "b"], "the exit")
    if message:
        return message
    right, _ = corridor_experiment(0.0)
    truth = "b" if right > 0.5 else "a"
    return None if key == truth else (
        "not what the experiment shows: look again at the ten seeds' greedy actions in S and at "
        "the line for epsilon = 0.0 in the corridor experiment's printout")


lab.question("q8a", name="answer_greedy_exit", points=1, kind="value",
             title="Corridor: where a purely greedy agent ends up")(_greedy_exit_judge)

LEARNT_AT_LEAST, ONLINE_AT_LEAST = 0.9, 6.5


def _epsilon_judge(answer):
    if isinstance(answer, bool) or not isinstance(answer, (int, float, np.integer, np.floating)):
        return f"expected a number epsilon in [0, 1], got {answer!r}"
    if not 0 <= answer <= 1:
        return f"epsilon must be in [0, 1], got {answer}"
    right, online = corridor_experiment(float(answer))
    problems = []
    if right < LEARNT_AT_LEAST:
        problems.append(f"only {100 * right:.0f}% of the runs learn to go right (need "
                        f"{100 * LEARNT_AT_LEAST:.0f}%)")
    if online < ONLINE_AT_LEAST:
        problems.append(f"the online return is {online:.2f} (need {ONLINE_AT_LEAST:g})")
    return None if not problems else f"with epsilon = {answer:g}: " + "; ".join(problems)


lab.question("q8b", name="answer_epsilon", points=1, kind="value",
             title="Corridor: an epsilon that learns and earns")(_epsilon_judge)


# -- q9: step sizes ----------------------------------------------------------------------------------
STEP_SIZES = {"episodes": 300, "seeds": (0, 1, 2, 3, 4), "gamma": 0.9}
RMS_BELOW = 0.075


@functools.lru_cache(maxsize=1)
def step_size_setup():
    """The world, Q* and the random experience of the step-size experiment (one list of
    episodes per seed)."""
    world = robot_in_a_room()
    Q_star = mdp.value_iteration(world, STEP_SIZES["gamma"], tol=1e-12, keep_history=False).Q
    runs = [random_experience(world, STEP_SIZES["episodes"], seed) for seed in STEP_SIZES["seeds"]]
    return world, Q_star, runs


def replay_rms_errors(step_size) -> np.ndarray:
    """The RMS error of Q against Q* after every episode of the step-size experiment, averaged
    over the seeds. ``step_size(n)`` is the step size of the n-th update of a pair (n = 1, 2, ...)."""
    _, Q_star, runs = step_size_setup()
    gamma = STEP_SIZES["gamma"]
    curves = []
    for episodes in runs:
        Q, n, errors = np.zeros_like(Q_star), np.zeros(Q_star.shape, dtype=np.int64), []
        for episode in episodes:
            for s, a, r, s2, terminated in episode:
                n[s, a] += 1
                target = r if terminated else r + gamma * Q[s2].max()
                Q[s, a] += step_size(n[s, a]) * (target - Q[s, a])
            errors.append(np.sqrt(np.mean((Q - Q_star) ** 2)))
        curves.append(errors)
    return np.mean(curves, axis=0)


def _alpha_judge(answer):
    if isinstance(answer, bool) or not isinstance(answer, (int, float, np.integer, np.floating)):
        return f"expected a number, the constant step size alpha in (0, 1], got {answer!r}"
    if not 0 < answer <= 1:
        return f"alpha must be in (0, 1], got {answer}"
    error = replay_rms_errors(lambda n: float(answer))[-1]
    if error < RMS_BELOW:
        return None
    return (f"with alpha = {answer:g} the RMS error after {STEP_SIZES['episodes']} episodes is "
            f"{error:.3f} (need below {RMS_BELOW:g})")


lab.question("q9", name="answer_alpha", points=1, kind="value",
             title="A constant step size that gets close to Q*")(_alpha_judge)

__all__ = ["FORBID", "HAND_EXAMPLE", "check", "cliff_path_kind", "corridor", "corridor_experiment",
           "greedy_path", "lab", "random_experience", "replay_rms_errors"]


# ==================================================================================================
# Part 2: from the table to a network (deep Q-learning on the grid world)
# ==================================================================================================
from coursekit import dqn  # part 2's own import, kept with its questions

#: Part 2's answers must not call coursekit's DQN either.
DQN_FORBID = FORBID + ["coursekit.dqn.dqn"]


# -- q10: the TD targets of a minibatch ------------------------------------------------------------
@lab.question("q10", name="dqn_targets", points=2, forbid=DQN_FORBID, atol=1e-9,
              title="The TD targets of a minibatch (Mnih et al. 2015, Algorithm 1)")
def q10(rewards, next_q, terminated, gamma):
    return tabular.td_target(np.asarray(rewards, dtype=np.float64),
                             np.asarray(next_q, dtype=np.float64).max(axis=1), gamma,
                             np.asarray(terminated, dtype=bool))


@q10.public_cases
def _():
    rng = np.random.default_rng(10)
    next_q = np.array([[0.0, 1.0, 0.5, -1.0], [2.0, 0.0, 0.0, 0.0], [0.3, 0.2, 0.1, 0.0]])
    return [
        Case(np.array([-0.04, 1.0, -0.04]), next_q, np.array([False, True, False]), 0.9,
             description="three transitions, the second ends its episode: targets "
                         "[-0.04 + 0.9 * 1, 1, -0.04 + 0.9 * 0.3] = [0.86, 1, 0.23]"),
        Case(np.zeros(2), np.ones((2, 4)), np.array([True, True]), 0.99,
             description="every step ends its episode: the targets are the rewards"),
        Case(np.round(rng.normal(size=32), 2), rng.normal(size=(32, 4)), rng.random(32) < 0.2,
             0.95, description="a random minibatch of 32"),
    ]


# -- q11: a DQN on the grid world, judged by outcome --------------------------------------------------
#: From the start state: max_a Q(start, a) within this of V*(start), and the greedy policy
#: optimal. (The values of cells off the optimal path settle later. Trained as the notebook says
#: for 4000 steps, the solution passed for seeds 0-14 and step rewards 0, -0.04, -0.1; with 3000
#: steps it failed once in 45.)
DQN_VALUE_TOL = 0.1


def _dqn_learns_q_star(case, Q_star, got):
    """``None`` if the network's Q-values ``got`` (S, A) show that deep Q-learning has worked:
    at the start state the learnt value is within ``DQN_VALUE_TOL`` of V* and the greedy
    policy's true value equals V*."""
    world, gamma = case.args[0], case.args[2]
    Q = np.asarray(got) if isinstance(got, np.ndarray) else None
    S, A = world.n_states, world.n_actions
    if Q is None or Q.shape != (S, A) or Q.dtype.kind not in "iuf":
        return (f"expected the network's Q-values as an array of shape ({S}, {A}) "
                f"(q_table(net, features)), got {type(got).__name__}"
                + (f" of shape {Q.shape}" if Q is not None else ""))
    if not np.isfinite(Q).all():
        return "the Q-values contain NaN or infinite values"
    s0, V_star = world.start, Q_star.max(axis=1)
    learnt = float(Q[s0].max())
    if abs(learnt - V_star[s0]) > DQN_VALUE_TOL:
        return (f"your network says the start state is worth max_a Q(start, a) = {learnt:.3f}, "
                f"value iteration's V*(start) = {V_star[s0]:.3f}: further apart than "
                f"{DQN_VALUE_TOL:g}")
    V_pi = mdp.policy_evaluation(world, np.argmax(Q, axis=1), gamma)
    if V_star[s0] - V_pi[s0] > 1e-6:
        return (f"the greedy policy of your network is not optimal from the start: it is worth "
                f"{V_pi[s0]:.4f} there, an optimal policy {V_star[s0]:.4f}")
    return None


@lab.question("q11", name="train_dqn", points=3, forbid=DQN_FORBID, judge=_dqn_learns_q_star,
              title="A deep Q-network on the grid world")
def q11(world, steps, gamma, seed):
    """The reference is what the network should learn: Q* by value iteration."""
    return mdp.value_iteration(world, gamma, tol=1e-12, keep_history=False).Q


@q11.public_cases
def _():
    return [Case(robot_in_a_room(noise=0.0), 4000, 0.9, 0,
                 description="4x3 world without noise, 4000 steps, gamma 0.9, seed 0: "
                             f"V(start) within {DQN_VALUE_TOL:g} of V*, greedy policy optimal "
                             "from the start")]


# -- q12: what the two devices do ----------------------------------------------------------------
#: The experiment of the notebook's table: coursekit.dqn.dqn on the 4x3 world without noise.
ABLATION = {"steps": 3000, "gamma": 0.9, "seeds": (0, 1, 2, 3, 4)}


#: The judge reruns the table's first two seeds only (about 7 s of CPU instead of 18 for every
#: submission): without replay the error is 3-10 times that without the target network on
#: every seed of the table, so two seeds give the table's answer.
JUDGED_SEEDS = ABLATION["seeds"][:2]


def ablation_errors(replay: bool = True, target_network: bool = True,
                    seeds=ABLATION["seeds"]) -> np.ndarray:
    """max |V_net - V*| over the 4x3 states (no noise) for each of ``seeds``, DQN with or
    without replay and the target network (otherwise the notebook's settings, ``ABLATION``)."""
    return np.array([_ablation_error(replay, target_network, seed) for seed in seeds])


@functools.lru_cache(maxsize=32)
def _ablation_error(replay: bool, target_network: bool, seed: int) -> float:
    world, gamma = robot_in_a_room(noise=0.0), ABLATION["gamma"]
    V_star = mdp.value_iteration(world, gamma, tol=1e-12, keep_history=False).V
    Q = dqn.dqn(world, ABLATION["steps"], gamma, replay=replay, target_network=target_network,
                seed=seed).Q
    return float(np.abs(Q.max(axis=1) - V_star).max())


def _ablation_judge(answer):
    key, message = _choice(answer, ["replay", "target_network"])
    if message:
        return message
    errors = {"replay": ablation_errors(replay=False, seeds=JUDGED_SEEDS).mean(),
              "target_network": ablation_errors(target_network=False, seeds=JUDGED_SEEDS).mean()}
    worst = max(errors, key=errors.get)
    return None if key == worst else (
        "not what the table shows: compare the mean error of the row without replay with that "
        "of the row without the target network")


lab.question("q12", name="answer_most_needed", points=1, kind="value",
             title="Which device does the 4x3 world need most: replay or the target network?")(
    _ablation_judge)

__all__ += ["ABLATION", "DQN_FORBID", "DQN_VALUE_TOL", "JUDGED_SEEDS", "ablation_errors"]
