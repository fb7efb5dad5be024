"""Deep Q-learning on the tabular worlds: the grid world of Labs 1-2 solved by a network.

The Q table of :mod:`coursekit.tabular` has one entry per state and action. A deep Q-network
(DQN; Mnih et al. 2015, "Human-level control through deep reinforcement learning", Algorithm 1)
replaces it by a function ``Q(s, .; theta)``, a small torch network fed *features* of the state
(:func:`one_hot_features`: a table in disguise; :func:`row_col_features`: the cell's position,
which lets nearby cells share what they learn), trained towards the TD target of Q-learning
(Sutton & Barto eq. 6.8; :func:`coursekit.tabular.td_target`) with two devices that make the
regression stable:

* a **replay buffer** (Lin 1992; :class:`ReplayBuffer`): each step stores its transition and the
  update uses a minibatch drawn at random from the past, not the transition just seen, so that
  consecutive, correlated transitions do not drag the network one way;
* a **target network** (Mnih et al. 2015): a copy of the network, refreshed every
  ``target_update`` steps, computes the targets, so the target does not move with every step.

:func:`dqn` is the training loop, with ``replay=False`` (update on the transition just seen,
as online Q-learning does) and ``target_network=False`` (targets from the network being
trained) to see what each device does. The loss is :func:`coursekit.deeptraffic.brain.td_loss`,
the one Lab 3's DeepTraffic network learns with, divided by the batch size.

Conventions: states, actions and the exit convention of :class:`~coursekit.gridworld.GridWorld`
(acting in a terminal cell pays its reward and ends the episode); ``net(features[s])`` is the
row ``Q(s, .)``; :func:`q_table` turns a network into an (S, A) array to compare with value
iteration's ``Q*``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from coursekit.deeptraffic.brain import td_loss
from coursekit.schedules import Linear, schedule_values
from coursekit.tabular import MDPSimulator, epsilon_greedy, td_target
from coursekit.threads import torch_threads

__all__ = ["FEATURES", "DQNResult", "ReplayBuffer", "dqn", "one_hot_features", "q_network",
           "q_table", "row_col_features"]


# ----------------------------------------------------------------------------------------------
# Features of a state
# ----------------------------------------------------------------------------------------------
def one_hot_features(world) -> np.ndarray:
    """Row s is the one-hot vector of state s: (S, S). A linear layer on it is a Q table."""
    return np.eye(world.n_states, dtype=np.float32)


def row_col_features(world) -> np.ndarray:
    """Row s is the position ``(row / (H - 1), col / (W - 1))`` of state s's cell, in [0, 1]:
    (S, 2). Cells next to each other get similar inputs, so they share what the network learns."""
    cells = np.array([world.cell(s) for s in range(world.n_states)], dtype=np.float32)
    return cells / np.maximum(np.array(world.shape, dtype=np.float32) - 1, 1)


FEATURES = {"one_hot": one_hot_features, "row_col": row_col_features}


def q_network(n_features: int, n_actions: int, hidden: int = 32, seed: int = 0) -> nn.Module:
    """``features -> hidden ReLU units -> one value per action`` (initialised from ``seed``)."""
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(n_features, hidden), nn.ReLU(), nn.Linear(hidden, n_actions))


@torch.no_grad()
def q_table(net: nn.Module, features: np.ndarray) -> np.ndarray:
    """The network as a table: ``Q[s, a]``, shape (S, A), float64."""
    return net(torch.as_tensor(features)).double().numpy()


# ----------------------------------------------------------------------------------------------
# Replay
# ----------------------------------------------------------------------------------------------
class ReplayBuffer:
    """The last ``capacity`` transitions ``(s, a, r, s2, terminated)`` in a ring (Lin 1992;
    Mnih et al. 2015's replay memory D), states stored as indices.

    Unlike DeepTraffic's :class:`~coursekit.deeptraffic.brain.ReplayMemory` (a road never ends)
    a grid world has terminal steps, so each transition keeps its ``terminated`` flag.
    """

    def __init__(self, capacity: int):
        self.capacity, self.size, self.next = int(capacity), 0, 0
        self.states = np.zeros(self.capacity, dtype=np.int64)
        self.actions = np.zeros(self.capacity, dtype=np.int64)
        self.rewards = np.zeros(self.capacity, dtype=np.float32)
        self.next_states = np.zeros(self.capacity, dtype=np.int64)
        self.terminated = np.zeros(self.capacity, dtype=bool)

    def __len__(self) -> int:
        return self.size

    def add(self, s, a, r, s2, terminated) -> None:
        i = self.next
        self.states[i], self.actions[i], self.rewards[i] = s, a, r
        self.next_states[i], self.terminated[i] = s2, terminated
        self.next, self.size = (i + 1) % self.capacity, min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator):
        """``batch_size`` transitions drawn uniformly with replacement: five arrays."""
        i = rng.integers(0, self.size, batch_size)
        return (self.states[i], self.actions[i], self.rewards[i], self.next_states[i],
                self.terminated[i])

    def latest(self, n: int = 1):
        """The ``n`` transitions added last, oldest first: five arrays."""
        i = (self.next - np.arange(n, 0, -1)) % self.capacity
        return (self.states[i], self.actions[i], self.rewards[i], self.next_states[i],
                self.terminated[i])


# ----------------------------------------------------------------------------------------------
# The training loop
# ----------------------------------------------------------------------------------------------
@dataclass
class DQNResult:
    """``Q``: the trained network as a table (S, A); ``returns``: the (discounted) return of
    every finished episode; ``losses``: the loss of every update; ``net`` the network."""

    Q: np.ndarray
    returns: np.ndarray
    losses: np.ndarray
    net: nn.Module


def dqn(world, steps: int = 4000, gamma: float = 0.9, features="one_hot", replay: bool = True,
        target_network: bool = True, batch_size: int = 32, buffer_size: int = 5000,
        target_update: int = 100, train_every: int = 4, learning_rate: float = 3e-3, epsilon=None,
        hidden: int = 32, learning_starts: int = 100, max_steps: int = 100,
        seed: int = 0) -> DQNResult:
    """Deep Q-learning (Mnih et al. 2015, Algorithm 1) on a grid world, for ``steps`` steps.

    ``features``: ``"one_hot"``, ``"row_col"`` or an (S, n) array. ``epsilon``: a number or a
    schedule of the step count (default: from 1 to 0.1 over the first half). Adam with
    ``learning_rate``; updates start after ``learning_starts`` steps, one every ``train_every``
    steps (Mnih et al.'s "update frequency" 4), on a minibatch of ``batch_size`` transitions
    drawn from the last ``buffer_size``. With ``replay=False`` each update uses the
    ``train_every`` transitions seen since the last one instead (each transition once, in the
    order it happened, as online Q-learning learns); with ``target_network=False``
    the targets come from the network being trained. Episodes are cut after ``max_steps``
    (truncated: the last step still bootstraps). Seeded: same seed, same machine, same result.
    """
    X = FEATURES[features](world) if isinstance(features, str) else \
        np.asarray(features, dtype=np.float32)
    epsilons = schedule_values(Linear(1.0, 0.1, steps // 2) if epsilon is None else epsilon, steps)
    rng = np.random.default_rng(seed)
    sim = MDPSimulator(world)
    net = q_network(X.shape[1], world.n_actions, hidden, seed)
    target_net = copy.deepcopy(net)
    optimizer = torch.optim.Adam(net.parameters(), lr=learning_rate, foreach=True)
    features_t = torch.as_tensor(X)
    buffer = ReplayBuffer(buffer_size)
    returns, losses = [], []
    s, t_episode, episode_return = world.start, 0, 0.0
    Q_now = q_table(net, X)  # the network only changes at an update: act on its table till then
    with torch_threads(1):
        for step in range(steps):
            # ALGO LOGIC: act epsilon-greedily, store (s, a, r, s', terminated)
            a = epsilon_greedy(Q_now[s], epsilons[step], rng.random(3))
            s2, r, terminated = (x.item() for x in sim.step(s, a, rng.random()))
            buffer.add(s, a, r, s2, terminated)
            episode_return += gamma ** t_episode * r
            s, t_episode = s2, t_episode + 1
            if terminated or t_episode == max_steps:
                returns.append(episode_return)
                s, t_episode, episode_return = world.start, 0, 0.0

            if step + 1 < learning_starts or (step + 1) % train_every:
                continue
            # ALGO LOGIC: one gradient step on a minibatch, the target network refreshed
            b_s, b_a, b_r, b_s2, b_done = (buffer.sample(batch_size, rng) if replay
                                           else buffer.latest(train_every))
            with torch.no_grad():  # y = r + gamma max_a' Q(s2, a'; theta^-), r alone at the end
                next_q = (target_net if target_network else net)(features_t[b_s2])
                y = td_target(b_r, next_q.max(dim=1).values.numpy(), gamma, b_done)
            q = net(features_t[b_s])
            loss = td_loss(q, torch.as_tensor(b_a), torch.as_tensor(y, dtype=torch.float32))
            loss = loss / len(b_a)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
            Q_now = q_table(net, X)
            if target_network and (step + 1) % target_update < train_every:
                target_net.load_state_dict(net.state_dict())  # theta^- <- theta
    return DQNResult(q_table(net, X), np.array(returns), np.array(losses), net)
