"""Lab 4, end-to-end driving: reference answers, checks and judges.

Students import ``check`` from here (``check("q3", cloning_step)``). The questions:

* q1, q2: PilotNet's data tricks (flips, side cameras), exact numpy functions;
* q3 to q6b: the learners' cores, the functions the trainers of ``coursekit.driving.agents``
  call: the behavioural-cloning step, the DQN update, the REINFORCE loss and the DDPG critic
  and actor updates. Their references are the package's own (``cloning_step``,
  ``dqn_update``, ``reinforce_loss``, ``ddpg_critic_update``, ``ddpg_actor_update``). A case
  is plain data: small networks (config and weights), a batch, gamma, a learning rate. A
  *harness* (run where the answer runs, the student's kernel) builds the networks, gives
  them stale gradients (as after an earlier step), an SGD optimiser, calls the answer and
  returns what it did: the loss it returned and every network's parameters afterwards (for
  the REINFORCE loss: its value and its gradient with respect to the log-probabilities). The
  grader compares that with the same harness run on the reference in its own process.
* q7, q8: the trained policies come back from the student's kernel as data (network config
  and weights, never code, ``coursekit.checking``'s ``"__driving_policy__"``) and the grader
  drives them itself on the 8 held-out tracks (seeds 1_000_000..1_000_007), one lap from the
  start line.

Failure messages name the mistake when the answer matches a typical wrong variant (the
cameras interleaved, no target network, a squared error instead of Huber, a missing tanh,
...), without showing a case's inputs.
"""

from __future__ import annotations

import numpy as np

from coursekit.checking import AnswerTypeError, Case, Lab, cached_by_data, compare

lab = Lab("lab4_driving")
check = lab.check

#: What the answers must not call: coursekit's own versions of the same pieces.
FORBID = [f"coursekit.driving.agents.{module}.{name}" for module, names in {
    "cloning": ("make_dataset", "cloning_loss", "cloning_step"),
    "dqn": ("dqn_loss", "dqn_update"),
    "reinforce": ("rewards_to_go", "reinforce_loss"),
    "ddpg": ("critic_loss", "actor_loss", "ddpg_critic_update", "ddpg_actor_update"),
}.items() for name in names]
# ... and the same functions where the package re-exports them
FORBID += [f"coursekit.driving.agents.{dotted.rsplit('.', 1)[1]}" for dotted in FORBID]

HELDOUT = 8  # tracks the grader drives on
PASS_LAPS = 6  # full laps needed out of HELDOUT
LR = 0.1  # the harness's SGD learning rate
STALE_GRAD = 0.5  # every parameter's gradient before the answer runs, as after an earlier step


# -- q1, q2: PilotNet's data tricks ---------------------------------------------------------------
@lab.question("q1", name="flip_batch", points=1, forbid=FORBID, atol=1e-9,
              title="Horizontal flips")
def q1(images, steering):
    return np.asarray(images)[:, :, ::-1], -np.asarray(steering)


def _images(rng, m, cams=None):
    shape = (m, 4, 6) if cams is None else (m, cams, 4, 6)
    return rng.integers(0, 256, size=shape).astype(np.uint8)


@q1.public_cases
def _():
    rng = np.random.default_rng(1)
    return [
        Case(np.array([[[0, 1, 2]]], np.uint8), np.array([0.5]),
             description="one 1 x 3 image: [0 1 2] becomes [2 1 0], 0.5 becomes -0.5"),
        Case(_images(rng, 5), rng.uniform(-1, 1, 5), description="5 random 4 x 6 images"),
    ]


def _interleaved(images, steering, correction):
    images, steering = np.asarray(images), np.asarray(steering)
    m, _, h, w = images.shape
    labels = np.stack([steering - correction, steering, steering + correction], axis=1)
    return images.reshape(3 * m, h, w), np.clip(labels.reshape(-1), -1, 1)


def _unclipped(images, steering, correction):
    x, _ = q2.reference(images, steering, correction)
    s = np.asarray(steering)
    return x, np.concatenate([s - correction, s, s + correction])


def diagnose(q, diagnoses, judge=None):
    """Give question ``q`` a judge: the comparison's message (or ``judge``'s), or, if the
    answer is what one of the typical wrong ``diagnoses`` [(wrong function, message)] gives
    on this case, that message."""
    def differ(case, expected, got):
        return judge(case, expected, got) if judge else compare(expected, got, q.atol)

    def run(case, expected, got):
        message = differ(case, expected, got)
        if message is None:
            return None
        for wrong, hint in diagnoses:
            try:
                if differ(case, q.call(wrong, case), got) is None:
                    return hint
            except Exception:  # noqa: BLE001 - a variant that does not apply to this case
                continue
        return message
    q.judge = run


@lab.question("q2", name="side_cameras", points=2, forbid=FORBID, atol=1e-6,
              title="Side cameras with a steering correction")
def q2(images, steering, correction):
    images, steering = np.asarray(images), np.asarray(steering)
    return (np.concatenate([images[:, 0], images[:, 1], images[:, 2]]),
            np.clip(np.concatenate([steering - correction, steering, steering + correction]),
                    -1, 1))


@q2.public_cases
def _():
    rng = np.random.default_rng(2)
    return [
        Case(_images(rng, 1, 3), np.array([0.1]), 0.25,
             description="one sample: left -0.15, centre 0.1, right 0.35"),
        Case(_images(rng, 3, 3), np.array([0.1, 0.2, 0.3]), 0.25,
             description="3 samples: the 3 left images first (commands -0.15, -0.05, 0.05), "
                         "then the 3 centre ones, then the 3 right ones"),
        Case(_images(rng, 2, 3), np.array([0.9, -0.9]), 0.25,
             description="commands stay in [-1, 1]"),
        Case(_images(rng, 6, 3), rng.uniform(-1, 1, 6), 0.2, description="6 random samples"),
    ]


diagnose(q2, [
    (_interleaved, "the cameras are interleaved (sample 0 left, centre, right, then sample 1, "
                   "...): return all the left images first, then all the centre ones, then "
                   "the right ones"),
    (_unclipped, "the commands are not clipped to [-1, 1]"),
])


# -- the harness of the learners' questions ----------------------------------------------------
def network_data(net) -> dict:
    """A network as plain data: its config and weights (what a case carries)."""
    from coursekit.driving.agents.networks import network_config

    return {"network": network_config(net),
            "state_dict": {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}}


def random_network(rng, kind="mlp", **config) -> dict:
    """The plain data of a network with random weights drawn from ``rng`` (for cases)."""
    import torch

    from coursekit.driving.agents.networks import build_network

    net = build_network({"kind": kind, **config})
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.as_tensor(rng.normal(0, 0.5, size=tuple(p.shape)),
                                    dtype=torch.float32))
    return network_data(net)


def _build(data):
    import torch

    from coursekit.driving.agents.networks import build_network

    net = build_network(data["network"])
    net.load_state_dict({k: torch.as_tensor(np.asarray(v, dtype=np.float32))
                         for k, v in data["state_dict"].items()})
    for p in net.parameters():  # stale gradients: an update must start from zero
        p.grad = torch.full_like(p, STALE_GRAD)
    return net


def _tensors(batch):
    import torch

    return tuple(torch.as_tensor(np.asarray(x)) for x in batch)


def _parameters(net) -> dict:
    return {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}


def _returned(value) -> str:
    """What an answer returned, in words: its type (and a tensor's shape)."""
    import torch

    if isinstance(value, torch.Tensor):
        return f"a tensor of shape {tuple(value.shape)}"
    if value is None:
        return "None"
    kind = type(value)
    name = kind.__name__ if kind.__module__ == "builtins" else f"{kind.__module__}.{kind.__name__}"
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name}"


def _loss(value, name):
    import torch

    if isinstance(value, torch.Tensor):
        if value.numel() != 1:
            raise AnswerTypeError(f"{name} returned {_returned(value)}; expected the loss, one "
                                  "number (a float)")
        return float(value.detach())
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return float(value)
    raise AnswerTypeError(f"{name} returned {_returned(value)}; expected the loss, a float "
                          "(loss.item())")


def run_update(answer, nets: dict, trained: str, batch, *extra):
    """The harness of the update questions: build ``nets`` (name -> network data, in the
    answer's argument order), an SGD optimiser of ``nets[trained]`` after it, call
    ``answer(*nets, optimiser, batch, *extra)`` and return the loss and every network's
    parameters afterwards. A batch that is a single array is passed as one tensor."""
    import torch

    built = {name: _build(data) for name, data in nets.items()}
    if isinstance(batch, (tuple, list)):
        batch = _tensors(batch)
    else:
        batch = torch.as_tensor(np.asarray(batch))
    optimiser = torch.optim.SGD(built[trained].parameters(), lr=LR)
    loss = _loss(answer(*built.values(), optimiser, batch, *extra),
                 getattr(answer, "__name__", "the function"))
    return {"loss": loss, **{name: _parameters(net) for name, net in built.items()}}


def _judge_update(case, expected, got, atol=1e-5):
    """The loss first, then each network's parameters, in words."""
    if not isinstance(got, dict) or "loss" not in got:
        return "expected the loss and the updated networks"
    message = compare(expected["loss"], got["loss"], atol)
    if message:
        return f"the loss it returns: {message} (return the loss before the step, a float)"
    for name in expected:
        if name == "loss":
            continue
        for key, value in expected[name].items():
            message = compare(value, (got.get(name) or {}).get(key), atol)
            if message:
                return f"{name}'s {key} after the update: {message}"
    return None


def _variants(mistake, messages: dict) -> list:
    """``diagnose``'s list for the wrong variants ``mistake(key)``, one per key of
    ``messages`` (what the failure message says about it)."""
    return [(mistake(key), message) for key, message in messages.items()]


def _update_question(qid, name, points, reference, title, diagnoses, harness=None):
    q = lab.question(qid, name=name, points=points, forbid=FORBID, atol=1e-5, title=title,
                     harness=harness or run_update_case)(reference)
    diagnose(q, diagnoses, _judge_update)
    return q


def run_update_case(answer, problem: dict):
    """The harness of q3, q4, q6a, q6b: a case is one ``problem`` dict (nets, trained,
    batch, extra) for :func:`run_update`."""
    return run_update(answer, problem["nets"], problem["trained"], problem["batch"],
                      *problem.get("extra", ()))


def _step(optimiser, loss, zero_grad=True):
    """A wrong variant's gradient step (with or without clearing the old gradients)."""
    if zero_grad:
        optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return loss.item()


# -- q3: behavioural cloning ----------------------------------------------------------------------
# the harness passes the batch as one tuple: cloning_step takes (net, optimiser, images,
# commands), so q3's answers are called through a small adapter of the same harness
def _unpack(step):
    def update(net, optimiser, batch):
        return step(net, optimiser, *batch)
    update.__name__ = getattr(step, "__name__", "cloning_step")
    return update


def run_cloning_case(answer, problem: dict):
    """q3's harness: :func:`run_update` with the batch spread into (images, commands)."""
    return run_update_case(_unpack(answer), problem)


def _cloning_reference(net, optimiser, images, commands):
    from coursekit.driving.agents import cloning_step

    return cloning_step(net, optimiser, images, commands)


def _cloning_no_zero_grad(net, optimiser, images, commands):
    return _step(optimiser, ((net(images)[:, 0] - commands) ** 2).mean(), zero_grad=False)


def _cloning_broadcast(net, optimiser, images, commands):
    # (B, 1) - (B,) broadcasts to (B, B)
    return _step(optimiser, ((net(images) - commands) ** 2).mean())


def _cloning_sum(net, optimiser, images, commands):
    return _step(optimiser, ((net(images)[:, 0] - commands) ** 2).sum())


NO_ZERO_GRAD = ("the gradients of an earlier step were kept: call optimiser.zero_grad() "
                "before loss.backward()")

_update_question("q3", "cloning_step", 2, _cloning_reference,
                 "The behavioural-cloning training step", harness=run_cloning_case,
                 diagnoses=[
                     (_cloning_no_zero_grad, NO_ZERO_GRAD),
                     (_cloning_broadcast, "net(images) has shape (B, 1) and the commands (B,): "
                      "their difference broadcasts to (B, B); use net(images)[:, 0]"),
                     (_cloning_sum, "the loss is a sum over the batch; the mean squared error "
                      "is its mean"),
                 ])


def cloning_problem(rng, batch: int, kind="mlp") -> dict:
    """A q3 case's data: a small network and ``batch`` uint8 images with commands."""
    if kind == "mlp":
        net = random_network(rng, "mlp", inputs=6, outputs=1, hidden=[5],
                             input_scale=1 / 255)
        images = rng.integers(0, 256, size=(batch, 2, 3))
    else:
        net = random_network(rng, "pilotnet", height=29, width=29, channels=[2, 2, 2, 2],
                             hidden=[3])
        images = rng.integers(0, 256, size=(batch, 29, 29))
    return {"nets": {"net": net}, "trained": "net",
            "batch": (images.astype(np.uint8), rng.uniform(-1, 1, batch).astype(np.float32))}


@lab["q3"].public_cases
def _():
    rng = np.random.default_rng(3)
    return [
        Case(cloning_problem(rng, 1), description="one 2 x 3 image, an MLP"),
        Case(cloning_problem(rng, 8), description="8 images, an MLP"),
        Case(cloning_problem(rng, 4, "pilotnet"), description="4 camera images of 29 x 29, "
             "a tiny PilotNet"),
    ]


# -- q4: DQN ------------------------------------------------------------------------------------
def _dqn_reference(q_net, target_net, optimiser, batch, gamma):
    from coursekit.driving.agents import dqn_update

    return dqn_update(q_net, target_net, optimiser, batch, gamma)


def _dqn_mistake(mistake: str):
    """The DQN update with one typical ``mistake`` (never the right answer)."""
    import torch
    import torch.nn.functional as F

    use_target, huber, terminal, zero_grad, best = (
        mistake != m for m in ("q_net target", "mse", "no terminal", "no zero_grad", "taken"))
    assert not all((use_target, huber, terminal, zero_grad, best)), mistake

    def update(q_net, target_net, optimiser, batch, gamma):
        s, a, r, s2, term = batch
        with torch.no_grad():
            nq = (target_net if use_target else q_net)(s2)
            nxt = nq.max(dim=1).values if best else nq.gather(1, a[:, None])[:, 0]
            y = r + gamma * (1 - term if terminal else 1) * nxt
        q = q_net(s).gather(1, a[:, None])[:, 0]
        loss = F.smooth_l1_loss(q, y) if huber else F.mse_loss(q, y)
        return _step(optimiser, loss, zero_grad)
    return update


_update_question("q4", "dqn_update", 3, _dqn_reference,
                 "The DQN update: TD target with a target network, Huber loss",
                 _variants(_dqn_mistake, {
                     "q_net target": "the targets come from q_net: compute max_a' Q(s', a') "
                                     "with target_net",
                     "mse": "a squared error: DQN's loss is the Huber loss (F.smooth_l1_loss), "
                            "linear for errors above 1",
                     "no terminal": "the targets bootstrap after the car left the road: "
                                    "multiply the next value by (1 - terminal)",
                     "taken": "the target uses Q(s', a) of the action taken: it is the max "
                              "over the next actions",
                     "no zero_grad": NO_ZERO_GRAD,
                 }))


def dqn_problem(rng, batch: int, inputs: int = 3, actions: int = 5, terminal: float = 0.3,
                reward_scale: float = 3.0) -> dict:
    """A q4 case's data: a Q-network, a different target network and a replayed batch."""
    net = lambda: random_network(rng, "mlp", inputs=inputs, outputs=actions, hidden=[6])
    return {"nets": {"q_net": net(), "target_net": net()}, "trained": "q_net",
            "batch": (rng.normal(size=(batch, inputs)).astype(np.float32),
                      rng.integers(0, actions, batch).astype(np.int64),
                      (reward_scale * rng.normal(size=batch)).astype(np.float32),
                      rng.normal(size=(batch, inputs)).astype(np.float32),
                      (rng.random(batch) < terminal).astype(np.float32)),
            "extra": (float(rng.uniform(0.8, 0.99)),)}


@lab["q4"].public_cases
def _():
    rng = np.random.default_rng(4)
    one = dqn_problem(rng, 1, terminal=0.0, reward_scale=0.1)
    some = dqn_problem(rng, 6, reward_scale=0.3)
    some["batch"][4][:] = [0, 1, 0, 0, 1, 0]
    ended = dqn_problem(rng, 4, terminal=1.0)
    return [
        Case(one, description="one transition, small errors"),
        Case(some, description="6 transitions, two of them ending off the road"),
        Case(ended, description="4 transitions that all end off the road: the targets are "
                                "the rewards"),
        Case(dqn_problem(rng, 16, reward_scale=5.0), description="16 transitions with errors "
             "above 1 (where Huber and the squared error differ)"),
    ]


# -- q5: REINFORCE ------------------------------------------------------------------------------
def run_reinforce_case(answer, log_prob, rewards, mask, gamma):
    """q5's harness: the loss's value and its gradient with respect to ``log_prob``."""
    import torch

    lp = torch.tensor(np.asarray(log_prob, dtype=np.float32), requires_grad=True)
    loss = answer(lp, torch.as_tensor(np.asarray(rewards, dtype=np.float32)),
                  torch.as_tensor(np.asarray(mask, dtype=bool)), gamma)
    expected = ("expected the loss, a torch scalar computed from log_prob (its gradient is "
                "what trains the policy)")
    if not isinstance(loss, torch.Tensor):
        drops = " (.item() and float() drop the gradient)" if isinstance(
            loss, (int, float, np.integer, np.floating)) and not isinstance(loss, bool) else ""
        raise AnswerTypeError(f"reinforce_loss returned {_returned(loss)}{drops}; {expected}")
    if loss.numel() != 1:
        raise AnswerTypeError(f"reinforce_loss returned {_returned(loss)}; expected the loss, "
                              "one number: the mean over the driving steps")
    if not loss.requires_grad:
        raise AnswerTypeError("reinforce_loss returned a tensor without a gradient (detached, "
                              f"or computed under torch.no_grad()); {expected}")
    loss.backward()
    return float(loss.detach()), lp.grad.numpy().copy()


def _reinforce_mistake(mistake: str):
    """The REINFORCE loss with one typical ``mistake`` (never the right answer)."""
    import torch

    from coursekit.driving.agents.reinforce import MIN_ADVANTAGE_SCALE, rewards_to_go

    baseline, to_go, masked = (mistake != m for m in ("no baseline", "whole return", "unmasked"))
    # How the advantages are scaled: by max(RMS, the floor), the right way, or a wrong one.
    scale = {"not scaled": "none", "no floor": "rms", "floor only": "floor"}.get(mistake,
                                                                                  "max")
    sign = -1.0 if mistake == "reversed sign" else 1.0
    assert not (all((baseline, to_go, masked)) and scale == "max" and sign == 1.0), mistake

    def loss(log_prob, rewards, mask, gamma):
        m = mask.float() if masked else torch.ones_like(log_prob)
        r = rewards * m
        g = rewards_to_go(r, gamma) if to_go else rewards_to_go(r, gamma)[:1].expand_as(r)
        adv = g - ((g * m).sum(1, keepdim=True) / m.sum(1, keepdim=True).clamp(min=1)
                   if baseline else 0)
        adv = adv * m
        n = m.sum().clamp(min=1)
        rms = (adv.pow(2).sum() / n).sqrt()
        adv = adv / {"none": 1.0, "rms": rms + 1e-8, "floor": MIN_ADVANTAGE_SCALE,
                     "max": rms.clamp(min=MIN_ADVANTAGE_SCALE)}[scale]
        return -sign * (log_prob * adv * m).sum() / n
    return loss


def _reinforce_reference(log_prob, rewards, mask, gamma):
    from coursekit.driving.agents import reinforce_loss

    return reinforce_loss(log_prob, rewards, mask, gamma)


# atol 1e-6: with the floor, small rewards give gradients of about 1e-3; the same loss in float32
# and in float64 differed by at most 1.6e-7 over 900 cases of the kinds below.
_q5 = lab.question("q5", name="reinforce_loss", points=2, forbid=FORBID, atol=1e-6,
                   title="The REINFORCE loss with reward-to-go and a baseline",
                   harness=run_reinforce_case)(_reinforce_reference)


def _judge_reinforce(case, expected, got):
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        return "expected the loss and its gradient"
    message = compare(expected[0], got[0], 1e-6)
    if message:
        return f"the loss: {message}"
    message = compare(expected[1], got[1], 1e-6)
    return f"the gradient with respect to log_prob: {message}" if message else None


diagnose(_q5, _variants(_reinforce_mistake, {
    "reversed sign": "the sign is reversed: REINFORCE's loss is minus the return-weighted "
                     "log-probability, -(1/n) sum log pi(a_t|s_t) A_t, so that gradient descent "
                     "on it makes the actions that did better than the baseline more likely",
    "whole return": "every step is weighted by the whole episode's return: use the "
                    "reward-to-go G_t, the rewards from step t on",
    "no baseline": "no baseline: subtract b_t, the mean of G_t over the cars still driving "
                   "at step t",
    "not scaled": "the advantages are not divided by max(root mean square, 5)",
    "no floor": "the advantages are divided by their root mean square even when it is below "
                "5: divide by max(root mean square, 5), so that small differences between the "
                "cars give small updates",
    "floor only": "the advantages are divided by 5 even when their root mean square is "
                  "larger: divide by max(root mean square, 5)",
    "unmasked": "the steps after a car left the road count: use the mask (in the returns, "
                "the baseline, the root mean square and the mean)",
}), _judge_reinforce)


def reinforce_problem(rng, steps: int, cars: int, gamma=None, all_driving=False,
                      max_reward=0.5):
    """A q5 case's arguments: log-probabilities, rewards (uniform up to ``max_reward``), a
    mask of cars that stop driving at random steps (at least one step each; or all driving
    to the end), gamma."""
    ends = np.full(cars, steps) if all_driving else rng.integers(1, steps + 1, cars)
    mask = np.arange(steps)[:, None] < ends[None, :]
    rewards = np.where(mask, rng.uniform(0, max_reward, (steps, cars)), 0.0)
    return (rng.normal(-1, 0.5, (steps, cars)), rewards, mask,
            float(rng.uniform(0.8, 0.99) if gamma is None else gamma))


@_q5.public_cases
def _():
    rng = np.random.default_rng(5)
    return [
        Case(np.array([[-1.0], [-2.0]]), np.array([[1.0], [1.0]]), np.array([[True], [True]]),
             0.5, description="one car, 2 steps: G = [1.5, 1], baseline = G (one car), "
                              "advantages 0, loss 0"),
        Case(*reinforce_problem(rng, 4, 3, gamma=1.0, all_driving=True),
             description="3 cars driving all 4 steps, gamma = 1"),
        Case(*reinforce_problem(rng, 20, 8), description="8 cars, 20 steps, cars leaving the "
             "road at random steps"),
        Case(*reinforce_problem(rng, 20, 8, max_reward=20.0),
             description="8 cars, 20 steps, rewards up to 20: the advantages' root mean square "
                         "is above 5"),
    ]


# -- q6a, q6b: DDPG ---------------------------------------------------------------------------
def _critic_reference(critic, target_critic, target_actor, optimiser, batch, gamma):
    from coursekit.driving.agents import ddpg_critic_update

    return ddpg_critic_update(critic, target_critic, target_actor, optimiser, batch, gamma)


def _actor_reference(actor, critic, optimiser, states):
    from coursekit.driving.agents import ddpg_actor_update

    return ddpg_actor_update(actor, critic, optimiser, states)


def _critic_mistake(mistake: str):
    """The DDPG critic update with one typical ``mistake`` (never the right answer)."""
    import torch
    import torch.nn.functional as F

    tanh, terminal, use_targets, zero_grad = (
        mistake != m for m in ("no tanh", "no terminal", "no targets", "no zero_grad"))
    assert not all((tanh, terminal, use_targets, zero_grad)), mistake

    def update(critic, target_critic, target_actor, optimiser, batch, gamma):
        s, a, r, s2, term = batch
        with torch.no_grad():
            out = target_actor(s2)
            a2 = torch.tanh(out) if tanh else out
            qc = target_critic if use_targets else critic
            y = r + gamma * (1 - term if terminal else 1) * qc(torch.cat([s2, a2], 1))[:, 0]
        loss = F.mse_loss(critic(torch.cat([s, a], 1))[:, 0], y)
        return _step(optimiser, loss, zero_grad)
    return update


def _actor_mistake(mistake: str):
    """The DDPG actor update with one typical ``mistake`` (never the right answer)."""
    import torch

    tanh, zero_grad = mistake != "no tanh", mistake != "no zero_grad"
    sign = -1.0 if mistake == "descends" else 1.0
    assert not (tanh and zero_grad and sign == 1.0), mistake

    def update(actor, critic, optimiser, states):
        out = actor(states)
        loss = -sign * critic(torch.cat([states, torch.tanh(out) if tanh else out], 1)).mean()
        return _step(optimiser, loss, zero_grad)
    return update


_update_question("q6a", "ddpg_critic_update", 2, _critic_reference, "The DDPG critic update",
                 _variants(_critic_mistake, {
                     "no tanh": "the target actor's raw output was used as the next command: "
                                "the command is tanh(target_actor(s'))",
                     "no targets": "the target comes from the critic being trained: use "
                                   "target_critic (and target_actor)",
                     "no terminal": "the targets bootstrap after the car left the road: "
                                    "multiply by (1 - terminal)",
                     "no zero_grad": NO_ZERO_GRAD,
                 }))
_update_question("q6b", "ddpg_actor_update", 2, _actor_reference, "The DDPG actor update",
                 _variants(_actor_mistake, {
                     "no tanh": "the critic was given the actor's raw output: the command is "
                                "tanh(actor(s))",
                     "descends": "the actor descends the critic: minimise "
                                 "-mean Q(s, tanh(actor(s)))",
                     "no zero_grad": NO_ZERO_GRAD,
                 }))


def ddpg_problem(rng, batch: int, inputs: int = 3, part="critic", terminal: float = 0.3):
    """A q6a (part="critic") or q6b ("actor") case's data: small actor and critic networks
    (the critic reads [s, a]) and a replayed batch."""
    actor = lambda: random_network(rng, "mlp", inputs=inputs, outputs=1, hidden=[5],
                                   input_scale=2.0)  # outputs far from 0: tanh matters
    critic = lambda: random_network(rng, "mlp", inputs=inputs + 1, outputs=1, hidden=[6])
    s = rng.normal(size=(batch, inputs)).astype(np.float32)
    if part == "actor":
        return {"nets": {"actor": actor(), "critic": critic()}, "trained": "actor",
                "batch": s}
    return {"nets": {"critic": critic(), "target_critic": critic(),
                     "target_actor": actor()}, "trained": "critic",
            "batch": (s, rng.uniform(-1, 1, (batch, 1)).astype(np.float32),
                      rng.normal(size=batch).astype(np.float32),
                      rng.normal(size=(batch, inputs)).astype(np.float32),
                      (rng.random(batch) < terminal).astype(np.float32)),
            "extra": (float(rng.uniform(0.8, 0.99)),)}


@lab["q6a"].public_cases
def _():
    rng = np.random.default_rng(61)
    some = ddpg_problem(rng, 6)
    some["batch"][4][:] = [0, 0, 1, 0, 0, 1]
    return [
        Case(ddpg_problem(rng, 1, terminal=0.0), description="one transition"),
        Case(some, description="6 transitions, two of them ending off the road"),
        Case(ddpg_problem(rng, 12, inputs=5), description="12 transitions of 5-number states"),
    ]


@lab["q6b"].public_cases
def _():
    rng = np.random.default_rng(62)
    return [
        Case(ddpg_problem(rng, 1, part="actor"), description="one state (the actor's output "
             "is not 0, so tanh matters)"),
        Case(ddpg_problem(rng, 10, inputs=4, part="actor"), description="10 states"),
    ]


# -- q7, q8: the trained policies ------------------------------------------------------------
def policy_laps(policy) -> np.ndarray:
    """Laps (0 or 1) on the held-out tracks, driven as the grader does (once per policy)."""
    from coursekit.driving.agents import Policy

    if not isinstance(policy, Policy):
        raise TypeError(f"expected a driving Policy, got {type(policy).__name__}")
    return _laps(policy)


@cached_by_data
def _laps(policy) -> np.ndarray:
    from coursekit.driving import heldout_tracks
    from coursekit.driving.agents import evaluate_policy

    return evaluate_policy(policy, heldout_tracks(HELDOUT), max_laps=1, max_steps=3000).laps


#: What q7 and q8 expect, in words, for the message when the answer is something else (a
#: network, a trainer, a config): each names its own variable and a policy it accepts.
CAMERA_POLICY_EXPECTED = ("a trained Policy that drives from the camera, what train_cloning "
                          "returns (plain cloning or a DAgger round), not its network: assign "
                          "e.g. my_policy = dagger_policy")
RL_POLICY_EXPECTED = ("a trained Policy, what a reinforcement-learning trainer returns "
                      "(train_dqn, train_reinforce, train_ddpg), not its network: assign e.g. "
                      "my_rl_policy = ddpg, where ddpg = train_ddpg(...)")


def _policy_judge(name, camera, expects):
    def judge(policy, needed=PASS_LAPS):
        from coursekit.driving.agents import Policy

        if not isinstance(policy, Policy):
            return f"{name} is of type {type(policy).__name__}: expected {expects}"
        if camera and policy.observation.get("mode") != "camera":
            return f"{name} must drive from the camera, not {policy.observation.get('mode')!r}"
        if not camera and policy.head not in ("q", "gaussian", "tanh"):
            return f"{name} must be a DQN, REINFORCE or DDPG policy, not a {policy.head!r} head"
        laps = policy_laps(policy)
        full = int((laps >= 1).sum())
        if full >= needed:
            return None
        return f"{name} drives a full lap on {full} of {HELDOUT} held-out tracks: below {needed}"
    return judge


lab.question("q7", name="my_policy", points=4, kind="value", expects=CAMERA_POLICY_EXPECTED,
             title="A camera policy that drives held-out tracks")(
    _policy_judge("my_policy", camera=True, expects=CAMERA_POLICY_EXPECTED))
lab.question("q8", name="my_rl_policy", points=2, kind="value", cell="q7",
             expects=RL_POLICY_EXPECTED,
             title="A reinforcement-learning policy that drives held-out tracks")(
    _policy_judge("my_rl_policy", camera=False, expects=RL_POLICY_EXPECTED))


@lab["q7"].public_cases
def _():
    return [Case(PASS_LAPS, description=f"a full lap on {PASS_LAPS} of {HELDOUT} held-out "
                                        "tracks")]


@lab["q8"].public_cases
def _():
    return [Case(PASS_LAPS, description=f"a full lap on {PASS_LAPS} of {HELDOUT} held-out "
                                        "tracks")]
