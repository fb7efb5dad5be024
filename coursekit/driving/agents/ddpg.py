"""DDPG: deep deterministic policy gradient (Lillicrap et al. 2016), for continuous steering.

An **actor** mu(s) (a network with a tanh output: the steering command) and a **critic**
Q(s, a) (a network of the observation and the command) learn from a replay buffer:

* critic: regress Q(s, a) on y = r + gamma (1 - terminal) Q'(s', mu'(s')) (mean squared
  error), where Q' and mu' are **target networks**;
* actor: follow the critic uphill, minimising ``-mean Q(s, mu(s))`` (:func:`actor_loss`,
  the deterministic policy gradient of Silver et al. 2014);
* targets: **soft updates** w' <- tau w + (1 - tau) w' after every step (:func:`soft_update`);
* exploration: Gaussian **noise** of standard deviation ``noise`` added to the command
  (Lillicrap et al. used Ornstein-Uhlenbeck noise; plain Gaussian noise works as well,
  Fujimoto et al. 2018).

Observations: ``{"mode": "state"}`` by default (see :mod:`.dqn`). Reward: progress in m.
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
from coursekit.tabular import td_target

__all__ = ["actor_loss", "critic_loss", "ddpg_actor_update", "ddpg_critic_update", "soft_update",
           "train_ddpg"]


def critic_loss(critic, target_critic, target_actor, batch, gamma: float) -> torch.Tensor:
    """MSE of Q(s, a) against r + gamma (1 - terminal) Q'(s', tanh(mu'(s')))."""
    s, a, r, s2, terminal = batch
    with torch.no_grad():
        a2 = torch.tanh(target_actor(s2))
        y = td_target(r, target_critic(torch.cat([s2.flatten(1), a2], 1))[:, 0], gamma, terminal)
    return F.mse_loss(critic(torch.cat([s.flatten(1), a], 1))[:, 0], y)


def actor_loss(actor, critic, states) -> torch.Tensor:
    """-mean Q(s, mu(s)): the actor's commands should have high values."""
    a = torch.tanh(actor(states))
    return -critic(torch.cat([states.flatten(1), a], 1)).mean()


def ddpg_critic_update(critic, target_critic, target_actor, optimiser, batch,
                       gamma: float) -> float:
    """One critic update: the loss of :func:`critic_loss` on a replayed batch (s, a, r, s',
    terminal; a (B, 1)), its gradient from zero and one ``optimiser`` (the critic's) step.
    Returns the loss before the step, a float."""
    loss = critic_loss(critic, target_critic, target_actor, batch, gamma)
    return gradient_step(optimiser, loss)


def ddpg_actor_update(actor, critic, optimiser, states) -> float:
    """One actor update: the loss of :func:`actor_loss` on the batch's states, its gradient
    from zero and one ``optimiser`` (the actor's) step; the critic is only read. Returns
    the loss before the step, a float."""
    return gradient_step(optimiser, actor_loss(actor, critic, states))


def soft_update(target, source, tau: float) -> None:
    """target <- tau source + (1 - tau) target, parameter by parameter."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1 - tau).add_(s, alpha=tau)


def train_ddpg(steps: int = 4000, n_cars: int = 16, observation=None, hidden=(64, 64),
               gamma: float = 0.98, actor_lr: float = 1e-3, critic_lr: float = 1e-3,
               tau: float = 0.005, noise: float = 0.3, batch_size: int = 128,
               buffer_size: int = 100_000, learn_start: int = 200, episode_steps: int = 1000,
               tracks=None, seed: int = 0, progress: bool = False, log_every: int = 100,
               checkpoint=None, network: dict | None = None,
               critic_update=ddpg_critic_update, actor_update=ddpg_actor_update) -> Policy:
    """Train a DDPG driver for ``steps`` loop steps of ``n_cars`` cars (one update of critic,
    actor and targets per step). network: PilotNet settings for the actor of a camera
    observation (see :func:`.networks.make_net`; the critic of an image is an MLP of its pixels
    and the command). critic_update, actor_update: :func:`ddpg_critic_update` and
    :func:`ddpg_actor_update` (or yours). Returns the actor as a Policy ("tanh" head); its record:
    per ``log_every`` steps the losses and the mean distance of the episodes that ended."""
    check_positive(steps=steps, n_cars=n_cars, batch_size=batch_size, tau=tau)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    observer = Observer(observation or {"mode": "state"})
    actor = make_net(observer, 1, hidden, network=network)
    critic = make_net(observer, 1, hidden, 1)
    target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=actor_lr)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=critic_lr)
    buffer = ReplayBuffer(buffer_size, observer.stacked_shape, action_shape=(1,),
                          action_dtype=np.float32)
    fleet = Fleet(observer, buffer, tracks, n_cars, episode_steps, rng)
    log = TrainingLog(log_every, "critic_loss", "actor_loss", "distance")
    with torch_threads(1):
        for step in tqdm(range(steps), desc="DDPG", disable=not progress):
            # ALGO LOGIC: act with the actor's command plus Gaussian exploration noise
            with torch.no_grad():
                a = torch.tanh(actor(torch.as_tensor(fleet.obs)))[:, 0].numpy()
            a = np.clip(a + noise * rng.standard_normal(n_cars), -1, 1).astype(np.float32)
            # one step of every car; (s, a, r, s', terminal) into the replay buffer
            log.add(distance=fleet.step(a, a[:, None]))
            # ALGO LOGIC: critic, then actor, on one replayed batch; soft target updates
            if step >= learn_start:
                batch = buffer.sample(batch_size, rng)
                c_loss = critic_update(critic, target_critic, target_actor, critic_opt, batch,
                                       gamma)
                a_loss = actor_update(actor, critic, actor_opt, batch[0])
                soft_update(target_actor, actor, tau)
                soft_update(target_critic, critic, tau)
                log.add(critic_loss=c_loss, actor_loss=a_loss)
            log.end_of_step(step)
    return finish_training(Policy(actor, "tanh", observer.spec, record=log.finish()), checkpoint)
