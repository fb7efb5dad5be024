"""Deep Q-learning with the steering discretised to five commands (Mnih et al. 2015, DQN).

The HKUST 2018 student project steered with {-0.7, -0.3, 0, 0.3, 0.7} (``STEERING``); so
does this agent. A network ``Q(s; w)`` outputs one value per command; the car takes the
command of the largest value (epsilon-greedy while learning, epsilon from a
:mod:`coursekit.schedules` schedule). DQN's two stabilisers:

* **experience replay** (Lin 1992): transitions of all cars go into a ring buffer and the
  network learns from batches drawn uniformly from it (:class:`~.common.ReplayBuffer`);
* a **target network** ``Q(s; w-)``, a copy of the network refreshed every
  ``target_every`` updates, computes the targets ``y = r + gamma (1 - terminal)
  max_a' Q(s', a'; w-)`` (terminal: the car left the road; a truncated episode still
  bootstraps). The loss is the Huber loss of Q(s, a; w) - y on the taken actions
  (:func:`dqn_loss`).

Observations: ``{"mode": "state"}`` by default (lateral offset, heading error, curvature
ahead), optionally stacked ``frames``; any mode works (a camera spec gets a PilotNet).
Many cars drive at once: one step of the loop is one step of every car and one update.
Reward: the simulator's own, progress along the track in m (0.5 a step at full speed).
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from coursekit.driving.agents.common import (
    Fleet,
    Observer,
    Policy,
    ReplayBuffer,
    TrainingLog,
    check_positive,
    finish_training,
    gradient_step,
    torch_threads,
)
from coursekit.driving.agents.networks import make_net
from coursekit.schedules import Linear, as_schedule
from coursekit.tabular import epsilon_greedy, td_target

__all__ = ["STEERING", "dqn_loss", "dqn_update", "train_dqn"]

STEERING = (-0.7, -0.3, 0.0, 0.3, 0.7)
def dqn_loss(q, actions, rewards, next_q_target, terminal, gamma: float) -> torch.Tensor:
    """Huber loss between Q(s, a) and y = r + gamma (1 - terminal) max_a' Q_target(s', a').

    q, next_q_target: (B, n_actions); actions: (B,) int64; rewards, terminal: (B,) floats.
    """
    with torch.no_grad():
        target = td_target(rewards, next_q_target.max(dim=1).values, gamma, terminal)
    taken = q.gather(1, actions[:, None]).squeeze(1)
    return F.smooth_l1_loss(taken, target)


def dqn_update(q_net, target_net, optimiser, batch, gamma: float) -> float:
    """One DQN update (Mnih et al. 2015, Algorithm 1): on a replayed batch (s, a, r, s',
    terminal) compute Q(s, .; w) with ``q_net``, the targets with ``target_net`` (no gradient
    through them), the Huber loss (:func:`dqn_loss`), its gradient from zero and one
    ``optimiser`` step. Returns the loss before the step, a float.

    batch: observations s, s' (B, ...), actions a (B,) int64, rewards r and terminal (B,)
    float32 (1.0 where the car left the road)."""
    s, a, r, s2, terminal = batch
    with torch.no_grad():
        next_q = target_net(s2)
    return gradient_step(optimiser, dqn_loss(q_net(s), a, r, next_q, terminal, gamma))


def train_dqn(steps: int = 6000, n_cars: int = 16, observation=None, actions=STEERING,
              hidden=(64, 64), gamma: float = 0.98, lr: float = 1e-3, batch_size: int = 128,
              buffer_size: int = 100_000, learn_start: int = 200, target_every: int = 250,
              epsilon=None, episode_steps: int = 1000, tracks=None, seed: int = 0,
              progress: bool = False, log_every: int = 100, checkpoint=None,
              network: dict | None = None, update=dqn_update) -> Policy:
    """Train a DQN driver for ``steps`` loop steps of ``n_cars`` cars (see the module
    docstring); epsilon: a schedule of the step (default Linear(1, 0.05) over the first
    half). network: PilotNet settings for a camera observation (see
    :func:`.networks.make_net`).
    update: ``update(q_net, target_net, optimiser, batch, gamma) -> loss``
    (:func:`dqn_update`, or yours).
    Returns the greedy Policy ("q" head); its record: per ``log_every`` steps the
    loss, epsilon and the mean distance of the episodes that ended."""
    check_positive(steps=steps, n_cars=n_cars, batch_size=batch_size, gamma=gamma, lr=lr)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    observer = Observer(observation or {"mode": "state"})
    net = make_net(observer, len(actions), hidden, network=network)
    target_net = copy.deepcopy(net)
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    epsilon = as_schedule(epsilon) if epsilon is not None else Linear(1.0, 0.05, steps // 2)
    obs_dtype = np.uint8 if observer.spec["mode"] in ("camera", "topdown") else np.float32
    buffer = ReplayBuffer(buffer_size, observer.stacked_shape, obs_dtype)
    fleet = Fleet(observer, buffer, tracks, n_cars, episode_steps, rng)
    log = TrainingLog(log_every, "loss", "epsilon", "distance")
    with torch_threads(1):
        for step in tqdm(range(steps), desc="DQN", disable=not progress):
            # ALGO LOGIC: act epsilon-greedily on Q(s, .; w), every car at once
            with torch.no_grad():
                q = net(torch.as_tensor(fleet.obs)).numpy()
            a = epsilon_greedy(q, epsilon(step), rng, ties="first")
            # one step of every car; (s, a, r, s', terminal) into the replay buffer
            log.add(distance=fleet.step(np.asarray(actions)[a], a))
            # ALGO LOGIC: one update on a replayed batch, the target network refreshed
            if step >= learn_start:
                loss = update(net, target_net, optimiser, buffer.sample(batch_size, rng), gamma)
                log.add(loss=loss)
                if (step - learn_start) % target_every == 0:
                    target_net.load_state_dict(net.state_dict())
            log.end_of_step(step, epsilon=epsilon(step))
    return finish_training(Policy(net, "q", observer.spec, actions, log.finish()), checkpoint)
