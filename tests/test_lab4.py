"""Lab 4's checks: independent answers pass, wrong ones fail, a policy travels as data and is
judged by driving, and the solution and the blank lab grade as they should."""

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
    judge,
    lab_cases,
)

from coursekit.checking import decode, encode
from coursekit.driving.agents import MLP, Policy
from coursekit.labs.lab4 import check, lab, policy_laps

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab4_driving.ipynb"


@pytest.fixture(scope="module")
def all_cases():
    return lab_cases(SOLUTION, 2025)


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


def cloning_step(net, optimiser, images, commands):
    optimiser.zero_grad(set_to_none=False)
    predicted = net(images).squeeze(1)
    loss = torch.nn.functional.mse_loss(predicted, commands)
    loss.backward()
    optimiser.step()
    return float(loss.detach())


def huber(x):
    return torch.where(x.abs() <= 1, 0.5 * x ** 2, x.abs() - 0.5)


def dqn_update(q_net, target_net, optimiser, batch, gamma):
    s, a, r, s2, terminal = batch
    next_values = target_net(s2).detach().amax(dim=1)
    y = r + gamma * next_values * (terminal == 0).float()
    q = torch.stack([row[i] for row, i in zip(q_net(s), a)])
    loss = huber(q - y).mean()
    for p in q_net.parameters():
        p.grad = None
    loss.backward()
    optimiser.step()
    return loss.item()


def reinforce_loss(log_prob, rewards, mask, gamma, scale=lambda rms: max(5.0, rms)):
    T, N = rewards.shape
    m = mask.double()
    g = [[0.0] * N for _ in range(T)]
    for n in range(N):
        running = 0.0
        for t in reversed(range(T)):
            running = float(rewards[t, n] * m[t, n]) + gamma * running
            g[t][n] = running
    g = torch.tensor(g, dtype=torch.float64)
    b = torch.stack([(g[t] * m[t]).sum() / max(1.0, float(m[t].sum())) for t in range(T)])
    adv = (g - b[:, None]) * m
    n = max(1.0, float(m.sum()))
    adv = adv / scale(float(torch.sqrt((adv * adv).sum() / n)))
    return -(log_prob.double() * adv.float().double() * m).sum() / n


def ddpg_critic_update(critic, target_critic, target_actor, optimiser, batch, gamma):
    s, a, r, s2, terminal = batch
    with torch.no_grad():
        q_next = target_critic(torch.hstack([s2, target_actor(s2).tanh()])).flatten()
        y = r + (1 - terminal) * gamma * q_next
    loss = ((critic(torch.hstack([s, a])).flatten() - y) ** 2).mean()
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return loss.item()


def ddpg_actor_update(actor, critic, optimiser, states):
    values = critic(torch.hstack([states, torch.tanh(actor(states))]))
    loss = -values.sum() / len(states)
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return loss.item()


ANSWERS = {"q1": flip_batch, "q2": side_cameras, "q3": cloning_step, "q4": dqn_update,
           "q5": reinforce_loss, "q6a": ddpg_critic_update, "q6b": ddpg_actor_update}


def _without_tanh(actor, critic, optimiser, states):
    loss = -critic(torch.hstack([states, actor(states)])).mean()
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return loss.item()


def _interleaving(images, steering, correction):
    m, _, h, w = images.shape
    labels = np.stack([steering - correction, steering, steering + correction], axis=1)
    return images.reshape(3 * m, h, w), np.clip(labels.reshape(-1), -1, 1)


def _mse_dqn(q_net, target_net, optimiser, batch, gamma):
    s, a, r, s2, terminal = batch
    y = r + gamma * (1 - terminal) * target_net(s2).detach().max(dim=1).values
    loss = ((q_net(s).gather(1, a[:, None])[:, 0] - y) ** 2).mean()
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return loss.item()


def _no_target_network(q_net, target_net, optimiser, batch, gamma):
    return dqn_update(q_net, q_net, optimiser, batch, gamma)


# a wrong answer -> the words its failure must contain, and the cases that do not catch it
# (every other case, public and hidden, must)
WRONG = {
    "q1": (lambda x, s: (x[:, ::-1], -s), "value at", []),                 # flips upside down
    "q2": (_interleaving, "interleaved",                                  # reshape mixes cameras
           ["one sample: left -0.15, centre 0.1, right 0.35"]),           # (one sample: no mix)
    "q3": (lambda net, opt, x, y: cloning_step(net, opt, x, y) * 2, "the loss it returns", []),
    "q4": (_mse_dqn, "Huber", []),
    "q5": (lambda lp, r, m, g: reinforce_loss(lp, r, m, g) * 2, "the loss",
           ["one car, 2 steps: G = [1.5, 1], baseline = G (one car), advantages 0, loss 0"]),
    "q6a": (lambda c, tc, ta, opt, b, g: ddpg_critic_update(c, c, ta, opt, b, g),
            "target_critic", []),
    "q6b": (_without_tanh, "tanh(actor(s))", []),
}
MORE_WRONG = [("q4", _no_target_network, "target_net",
               ["4 transitions that all end off the road: the targets are the rewards"]),
              ("q3", lambda net, opt, x, y: ((net(x)[:, 0] - y) ** 2).mean().item(),
               "after the update", []),
              # the missing minus sign is named (the one-car case's loss and gradient are 0)
              ("q5", lambda lp, r, m, g: -reinforce_loss(lp, r, m, g),
               "the sign is reversed: REINFORCE's loss is minus the return-weighted "
               "log-probability",
               ["one car, 2 steps: G = [1.5, 1], baseline = G (one car), advantages 0, loss 0"]),
              # the floor missing (caught where the RMS is below 5), or the RMS (caught above)
              ("q5", lambda lp, r, m, g: reinforce_loss(lp, r, m, g, scale=lambda x: x + 1e-8),
               "even when it is below 5",
               ["one car, 2 steps: G = [1.5, 1], baseline = G (one car), advantages 0, loss 0",
                "8 cars, 20 steps, rewards up to 20: the advantages' root mean square is above 5",
                "large rewards, up to 50 a step: the advantages' root mean square above 5"]),
              ("q5", lambda lp, r, m, g: reinforce_loss(lp, r, m, g, scale=lambda x: 5.0),
               "divided by 5 even when",
               ["one car, 2 steps: G = [1.5, 1], baseline = G (one car), advantages 0, loss 0",
                "3 cars driving all 4 steps, gamma = 1",
                "8 cars, 20 steps, cars leaving the road at random steps",
                "cars leaving the road at random steps", "cars leaving the road at random steps",
                "every car driving to the end"])]


@pytest.mark.parametrize("qid", sorted(ANSWERS))
def test_independent_answers_pass_public_and_hidden_cases(all_cases, qid):
    assert_passes_every_case(lab[qid], all_cases[qid], ANSWERS[qid])


@pytest.mark.parametrize("qid, wrong, words, not_caught",
                         [(q, *WRONG[q]) for q in sorted(WRONG)] + MORE_WRONG)
def test_wrong_answers_fail_exactly_the_cases_that_catch_them_saying_why(all_cases, qid, wrong,
                                                                         words, not_caught):
    outcomes = [judge(lab[qid], case, wrong) for case in all_cases[qid]]
    assert sorted(c.description for c, o in zip(all_cases[qid], outcomes) if o.passed) == \
        sorted(not_caught)
    assert all(words in o.message for o in outcomes if not o.passed), \
        [o.message for o in outcomes if not o.passed]


def test_q2_catches_interleaved_cameras_and_q6b_a_missing_tanh_on_several_samples():
    report = lab.check("q2", _interleaving, quiet=True)
    multi = [o for o in report.outcomes if "3 samples" in o.description][0]
    assert not multi.passed and "interleaved" in multi.message
    report = lab.check("q6b", _without_tanh, quiet=True)
    assert not any(o.passed for o in report.outcomes)


@pytest.mark.parametrize("qid, answer, says", [
    ("q5", lambda lp, r, m, g: reinforce_loss(lp, r, m, g).item(),
     "reinforce_loss returned a float (.item() and float() drop the gradient); expected the "
     "loss, a torch scalar computed from log_prob (its gradient is what trains the policy)"),
    ("q5", lambda lp, r, m, g: reinforce_loss(lp, r, m, g).detach(),
     "reinforce_loss returned a tensor without a gradient (detached, or computed under "
     "torch.no_grad()); expected the loss, a torch scalar"),
    ("q5", lambda lp, r, m, g: lp * r,
     "reinforce_loss returned a tensor of shape (2, 1); expected the loss, one number"),
    ("q3", lambda net, optimiser, images, commands: None,
     "<lambda> returned None; expected the loss, a float (loss.item())"),
])
def test_a_wrong_type_returned_is_said_as_such_not_as_an_error_in_the_code(qid, answer, says):
    """The harness's own type check raised a TypeError that was reported as "your code raised
    an error"; it says what came back and what was expected."""
    report = check(qid, answer, quiet=True)
    message = report.outcomes[0].message
    assert not report and message.startswith(says), message
    assert "raised an error" not in message and "TypeError" not in message


def test_learner_checks_see_a_stale_gradient_and_an_untouched_target():
    def keeps_old_gradients(net, optimiser, images, commands):
        loss = ((net(images)[:, 0] - commands) ** 2).mean()
        loss.backward()
        optimiser.step()
        return loss.item()

    def trains_the_target_too(q_net, target_net, optimiser, batch, gamma):
        loss = dqn_update(q_net, target_net, optimiser, batch, gamma)
        with torch.no_grad():
            for p in target_net.parameters():
                p.add_(0.01)
        return loss

    report = lab.check("q3", keeps_old_gradients, quiet=True)
    assert not report.passed and "zero_grad" in report.outcomes[0].message
    report = lab.check("q4", trains_the_target_too, quiet=True)
    assert not report.passed and "target_net's" in report.outcomes[0].message


def test_the_trainers_call_the_functions_they_are_given():
    from coursekit.driving.agents import train_ddpg, train_dqn, train_reinforce

    calls = []

    def counting(fn):
        def wrapped(*args):
            calls.append(fn.__name__)
            return fn(*args)
        return wrapped

    train_dqn(steps=30, n_cars=2, learn_start=20, batch_size=8, update=counting(dqn_update))
    train_reinforce(iterations=1, n_cars=2, horizon=5, loss=counting(reinforce_loss))
    train_ddpg(steps=25, n_cars=2, learn_start=20, batch_size=8,
               critic_update=counting(ddpg_critic_update),
               actor_update=counting(ddpg_actor_update))
    assert calls.count("dqn_update") == 10 and calls.count("reinforce_loss") == 1
    assert calls.count("ddpg_critic_update") == calls.count("ddpg_actor_update") == 5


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
    assert "my_policy is of type int: expected a trained Policy that drives from the camera" in \
        lab["q7"].judge_answer(lab["q7"].cases()[0], 3).message
    report = str(check("q8", torch.nn.Linear(6, 5), quiet=True))  # my_rl_policy = ddpg.net
    assert "my_rl_policy is a torch.nn.modules.linear.Linear object: expected a trained " \
        "Policy" in report and "not its network" in report, report


@pytest.mark.parametrize("qid, says, never", [
    # q7 wants a camera policy: DDPG drives from the state, which q7 refuses
    ("q7", "my_policy is a coursekit.driving.agents.networks.MLP object: expected a trained "
           "Policy that drives from the camera, what train_cloning returns (plain cloning or a "
           "DAgger round), not its network: assign e.g. my_policy = dagger_policy",
     ("my_rl_policy", "ddpg")),
    ("q8", "my_rl_policy is a coursekit.driving.agents.networks.MLP object: expected a trained "
           "Policy, what a reinforcement-learning trainer returns (train_dqn, train_reinforce, "
           "train_ddpg), not its network: assign e.g. my_rl_policy = ddpg, where ddpg = "
           "train_ddpg(...)", ("my_policy", "train_cloning")),
])
def test_a_network_for_a_policy_gets_the_hint_of_its_own_question(qid, says, never):
    """my_policy = ddpg.net (q7) and my_rl_policy = ddpg.net (q8): each hint names its own
    variable and a policy that question accepts."""
    report = check(qid, MLP(6, 1), quiet=True)  # what a policy's .net is
    message = report.outcomes[0].message
    assert not report and message == says, message
    assert check_in_notebook(check, qid, **{lab[qid].name: MLP(6, 1)}).outcomes[0].message == says
    assert not any(word in message for word in never), message
    assert says.split(": expected ")[1] in lab[qid].judge_answer(lab[qid].cases()[0], {}).message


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
    solution, blank = grade_solution_and_blank(SOLUTION, tmp_path, timeout=900, cell_timeout=400)
    assert_full_marks(solution, ANSWERS)
    assert solution["questions"]["q7"]["points"] == 4, solution["questions"]["q7"]  # DAgger drives
    assert solution["questions"]["q8"]["points"] == 2, solution["questions"]["q8"]  # and DDPG
    assert solution["total"] == lab.max_points == 20
    assert_blank_scores_zero(blank, ANSWERS)
