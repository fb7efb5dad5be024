"""REINFORCE with a Gaussian steering policy (Williams 1992; Sutton & Barto 2018, ch. 13).

The policy is a network with two heads, the mean mu(s) and the log standard deviation
log sigma(s) of a Gaussian over a pre-steering value z; the car steers tanh(z) (so commands
stay in [-1, 1]), and drives tanh(mu(s)) once trained (the "gaussian" head of
:class:`~.common.Policy`). As in MIT 6.S191's driving lab, one update is:

1. ``n_cars`` cars drive ``horizon`` steps (or until they leave the road), sampling
   z ~ N(mu, sigma);
2. the **reward-to-go** of each step, G_t = sum_k gamma^k r_{t+k} (Sutton & Barto
   eq. 13.8: an action only answers for the rewards after it);
3. a **baseline** b_t, the mean reward-to-go over the cars still driving at step t,
   subtracted (S&B sec. 13.4: unbiased, less variance), and the advantages divided by their
   root mean square, or by ``MIN_ADVANTAGE_SCALE`` when that is larger (see below);
4. the loss ``-mean(log pi(z_t | s_t) * (G_t - b_t))`` (:func:`reinforce_loss`), one Adam
   step with the gradient norm **clipped** to ``max_grad_norm``.

Observations: ``{"mode": "state"}`` by default (see :mod:`.dqn`). Reward: progress in m.

Why the floor of step 3: dividing by the advantages' root mean square makes every update the
same size, however much the cars differ. Once every car drives the whole horizon (about
100 m) the advantages' RMS is about a metre or less, mostly which track each car drew, and
that noise, scaled up to full-size Adam steps, makes the policy drift: from the camera,
seed 2 drove the whole horizon on the training tracks from update 40 on, fell off the road
at update 125 and never came back, with sigma at its floor (0 of 8 held-out tracks at the
end). With the floor, small differences between the cars give small updates. Why 5: the RMS
is 3-10 while the cars are still learning to stay on the road, so 5 leaves those updates
about as they were; a floor of 2 was not enough on seed 0 (7 of 8 held-out tracks;
``benchmarks/results_driving_agents.md``).
"""

from __future__ import annotations

import numpy as np
import torch
from tqdm.auto import tqdm

from coursekit.driving.agents.common import (
    LOG_STD_RANGE,
    Observer,
    Policy,
    TrainingLog,
    check_positive,
    finish_training,
    torch_threads,
)
from coursekit.driving.agents.networks import make_net
from coursekit.driving.sim import DrivingSim
from coursekit.driving.tracks import training_tracks

__all__ = ["MIN_ADVANTAGE_SCALE", "gaussian_log_prob", "reinforce_loss", "rewards_to_go",
           "train_reinforce"]

#: The advantages are divided by their root mean square, or by this (m of reward-to-go) when
#: that is larger: the module docstring says why.
MIN_ADVANTAGE_SCALE = 5.0


def rewards_to_go(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """G_t = r_t + gamma G_{t+1} along the first axis: rewards (T, N) -> (T, N)."""
    out = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(len(rewards) - 1, -1, -1):
        running = rewards[t] + gamma * running
        out[t] = running
    return out


def gaussian_log_prob(z, mean, log_std) -> torch.Tensor:
    """log N(z; mean, exp(log_std)^2), elementwise."""
    return -0.5 * ((z - mean) / log_std.exp()) ** 2 - log_std - 0.5 * np.log(2 * np.pi)


def reinforce_loss(log_prob, rewards, mask, gamma: float) -> torch.Tensor:
    """The policy-gradient loss of one batch of episodes (steps 2-4 of the module docstring).

    log_prob: log pi(z_t | s_t) (T, N), with its gradient; rewards (T, N); mask (T, N) bool,
    True where car n was still driving at step t (its rewards and log-probabilities after
    that do not count). The reward-to-go G of the masked rewards; the baseline b_t, the mean
    of G_t over the cars driving at step t; the advantages A = (G - b) on the driving steps,
    divided by max(sqrt(sum A^2 / number of driving steps), MIN_ADVANTAGE_SCALE); the loss
    -sum(log_prob * A) / number of driving steps (A carries no gradient)."""
    mask = mask.float()
    returns = rewards_to_go(rewards * mask, gamma)
    count = mask.sum(dim=1, keepdim=True).clamp(min=1)
    baseline = (returns * mask).sum(dim=1, keepdim=True) / count
    advantage = (returns - baseline) * mask
    steps = mask.sum().clamp(min=1)
    rms = (advantage.pow(2).sum() / steps).sqrt()
    advantage = advantage / rms.clamp(min=MIN_ADVANTAGE_SCALE)
    return -(log_prob * advantage.detach() * mask).sum() / steps


def train_reinforce(iterations: int = 150, n_cars: int = 32, horizon: int = 200,
                    observation=None, hidden=(64, 64), gamma: float = 0.99, lr: float = 3e-3,
                    max_grad_norm: float = 1.0, tracks=None, seed: int = 0,
                    progress: bool = False, checkpoint=None, network: dict | None = None,
                    loss=reinforce_loss) -> Policy:
    """Train a Gaussian policy with REINFORCE (see the module docstring) for ``iterations``
    updates of ``n_cars`` x ``horizon`` steps. network: PilotNet settings for a camera
    observation (see :func:`.networks.make_net`). loss: ``loss(log_prob, rewards, mask, gamma)``
    (:func:`reinforce_loss`, or yours). Returns the Policy ("gaussian" head; it drives the
    mean); its record: per iteration the loss, the mean distance and the mean sigma."""
    check_positive(iterations=iterations, n_cars=n_cars, horizon=horizon, lr=lr)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    observer = Observer(observation or {"mode": "state"})
    net = make_net(observer, 2, hidden, network=network)
    with torch.no_grad():
        net_out = [m for m in net.modules() if isinstance(m, torch.nn.Linear)][-1]
        net_out.bias[1] = -1.0  # start with sigma = exp(-1), about 0.37
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    sim = DrivingSim(tracks or training_tracks(16), n_cars=n_cars, max_steps=horizon)
    log = TrainingLog(1, "loss", "distance", "sigma")
    with torch_threads(1):
        for it in tqdm(range(iterations), desc="REINFORCE", disable=not progress):
            # ALGO LOGIC 1. drive: every car samples z ~ N(mu, sigma) and steers tanh(z)
            sim.reset(seed=rng)
            obs, zs, rewards, mask = [], [], [], []
            while not sim.done.all():
                o = observer.observe(sim)
                with torch.no_grad():
                    out = net(torch.as_tensor(o))
                mean, log_std = out[:, 0], out[:, 1].clamp(*LOG_STD_RANGE)
                z = mean + log_std.exp() * torch.randn(len(o))
                mask.append(torch.as_tensor(~sim.done))
                reward, _, _ = sim.step(torch.tanh(z).numpy())
                obs.append(o)
                zs.append(z)
                rewards.append(torch.as_tensor(reward, dtype=torch.float32))
            rewards, mask = torch.stack(rewards), torch.stack(mask)
            # ALGO LOGIC 2.-4. log pi(z_t | s_t), now with gradients; rewards-to-go, baseline, loss
            out = net(torch.as_tensor(np.stack(obs)).flatten(0, 1)).view(len(obs), n_cars, 2)
            log_prob = gaussian_log_prob(torch.stack(zs), out[..., 0],
                                         out[..., 1].clamp(*LOG_STD_RANGE))
            objective = loss(log_prob, rewards, mask, gamma)
            # ALGO LOGIC 4. one Adam step, the gradient's norm clipped
            optimiser.zero_grad()
            objective.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), max_grad_norm)
            optimiser.step()
            sigma = out[..., 1].detach().clamp(*LOG_STD_RANGE).exp()[mask].mean()
            log.end_of_step(it, loss=objective.item(), distance=sim.distance.mean(), sigma=sigma)
    policy = Policy(net, "gaussian", observer.spec, record=log.finish())
    return finish_training(policy, checkpoint)
