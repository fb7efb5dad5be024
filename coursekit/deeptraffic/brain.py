"""The DeepTraffic learner: ConvNetJS's ``deepqlearn.Brain`` in torch, batched over many agents.

A student's settings on the course page are a few numbers and a list of layers; here they are
one dataclass, :class:`TrainingConfig`, with the same names (``temporal_window``,
``experience_size``, ...; the game's camelCase ``lanesSide`` becomes ``lanes_side``).
:func:`default_config` is the course's default network. The course page's JavaScript and its
translation, line by line::

    lanesSide = 1; patchesAhead = 10;          TrainingConfig(lanes_side=1, patches_ahead=10,
    patchesBehind = 0; trainIterations = 30000;    patches_behind=0, train_iterations=30000,
    otherAgents = 0;                               other_agents=0,
    var temporal_window = 0;                       temporal_window=0,
    layer_defs.push({type: 'input', ...});         (implied: the input size follows from the rest)
    layer_defs.push({type: 'fc', num_neurons: 10,  layer_defs=[{"type": "fc", "num_neurons": 10,
                     activation: 'relu'});                      "activation": "relu"},
    layer_defs.push({type: 'regression',                      {"type": "regression",
                     num_neurons: num_actions});               "num_neurons": 5}],
    tdtrainer_options = {learning_rate: 0.001,     learning_rate=0.001, momentum=0.0,
        momentum: 0.0, batch_size: 64,             batch_size=64, l2_decay=0.01,
        l2_decay: 0.01};
    opt.experience_size = 3000;                    experience_size=3000,
    opt.start_learn_threshold = 500;               start_learn_threshold=500,
    opt.gamma = 0.5;                               gamma=0.5,
    opt.learning_steps_total = 10000;              learning_steps_total=10000,
    opt.learning_steps_burnin = 1000;              learning_steps_burnin=1000,
    opt.epsilon_min = 0.0;                         epsilon_min=0.0,
    opt.epsilon_test_time = 0.0;                   epsilon_test_time=0.0)

How the original learns (Mnih et al. 2015's DQN without its target network)
------------------------------------------------------------------------
Every decision, ``learn(state, last_reward)`` calls ``backward(last_reward)`` then
``forward(state)``:

* ``forward`` builds the net input from the state and the ``temporal_window`` states and
  actions before it (:func:`net_input`), then acts epsilon-greedily (:func:`epsilon_greedy`)
  with the original's schedule (:func:`epsilon_schedule`).
* ``backward`` counts the decision (``age``), stores the experience (s, a, r, s') that is now
  complete, overwriting a uniformly random slot once the memory is full
  (:class:`ReplayMemory`), and once the memory holds more than ``start_learn_threshold``
  experiences makes exactly one SGD step on ``batch_size`` experiences drawn with replacement:
  target ``r + gamma * max_a' Q(s', a')`` from the same network (:func:`td_target`, no terminal
  states: the road never ends), loss ``0.5 * (Q(s, a) - target)^2`` on the taken action only
  (:func:`td_loss`), gradient summed over the batch plus ``l2_decay * w``, divided by the
  batch size (biases not decayed), classic momentum (:class:`ConvNetJSSGD`).

Batched: one :class:`Brain` drives ``n`` agents at once (many roads, and the extra red cars on
each road). Each agent keeps its own windows of past states, actions and rewards; they share
the network and the memory, and ``backward`` does one SGD step per agent's decision, as one
original brain taking n turns would (``faithful=True``). With ``faithful=False`` the opt-in
modern options apply (``optimizer="adam"``, ``target_update``, ``double_dqn``,
``loss="huber"``, ``updates_per_step``, ``n_step``).

``n_step`` = n > 1 learns from n-step returns (Sutton & Barto eq. 7.1; Rainbow, Hessel et al.
2018): each agent keeps its last n + 1 net inputs, actions and rewards, and the memory stores
``(s_t, a_t, r_t + gamma r_{t+1} + ... + gamma^(n-1) r_{t+n-1}, s_{t+n})``, whose target
bootstraps with ``gamma^n``. A change of speed shows in the reward over several decisions
(0.02 of gas per decision), so n steps carry it back n times faster than one.

Conventions: states are learning inputs (n, num_states) laid out as the game's
(:meth:`Simulation.learning_inputs`); actions 0..4; a reward is the game's
``(sum of c*a over the last 30 frames - 60) / 20``, received with the next decision.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np
import torch
from torch import nn

from coursekit import tabular
from coursekit.deeptraffic.config import N_ACTIONS, DeepTrafficConfig
from coursekit.tabular import epsilon_greedy

__all__ = [
    "ACTIVATIONS",
    "Brain",
    "ConvNetJSSGD",
    "ReplayMemory",
    "TrainingConfig",
    "build_network",
    "default_config",
    "epsilon_greedy",
    "epsilon_schedule",
    "instructor_config",
    "net_input",
    "net_input_size",
    "td_loss",
    "td_target",
]

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "sigmoid": nn.Sigmoid}
OPTIMIZERS = ("sgd", "adam")
LOSSES = ("l2", "huber")


def _default_layers():
    return [{"type": "fc", "num_neurons": 10, "activation": "relu"},
            {"type": "regression", "num_neurons": N_ACTIONS}]


@dataclass
class TrainingConfig:
    """Everything a student sets on the course page (defaults: the course's default network).

    Game: ``lanes_side``, ``patches_ahead``, ``patches_behind``, ``other_agents`` (the
    original's lanesSide, ...) and ``train_iterations`` (decisions of experience, the
    original's trainIterations). Brain (the original's ``opt``): see the module docstring.
    Trainer (``tdtrainer_options``): ``learning_rate``, ``momentum``, ``batch_size``,
    ``l2_decay``.

    Modern options, used only when training with ``faithful=False``: ``optimizer`` ("sgd" or
    "adam"), ``target_update`` (copy the network into a target network every this many SGD
    steps; 0: no target network), ``double_dqn``, ``loss`` ("l2" or "huber"),
    ``updates_per_step`` (SGD steps per batched decision of all agents; 0: one per agent, as
    the original), ``n_step`` (learn from n-step returns; 1: the original's one-step target),
    ``final_learning_rate`` (the learning rate falls in a straight line from
    ``learning_rate`` to this over the ``train_iterations`` decisions; None: constant) and
    ``n_roads`` (roads driving and learning at once). Adam ignores
    ``momentum`` and ``l2_decay`` (it has its own moments and no weight decay here).
    """

    lanes_side: int = 1
    patches_ahead: int = 10
    patches_behind: int = 0
    other_agents: int = 0
    train_iterations: int = 30000

    temporal_window: int = 0
    experience_size: int = 3000
    start_learn_threshold: int = 500
    gamma: float = 0.5
    learning_steps_total: int = 10000
    learning_steps_burnin: int = 1000
    epsilon_min: float = 0.0
    epsilon_test_time: float = 0.0
    random_action_distribution: list | None = None
    layer_defs: list = field(default_factory=_default_layers)

    learning_rate: float = 0.001
    momentum: float = 0.0
    batch_size: int = 64
    l2_decay: float = 0.01

    optimizer: str = "sgd"
    target_update: int = 0
    double_dqn: bool = False
    loss: str = "l2"
    updates_per_step: int = 0
    n_step: int = 1
    final_learning_rate: float | None = None
    n_roads: int = 32

    def __post_init__(self):
        _ = self.game  # checks the game parameters
        for name in ("train_iterations", "experience_size", "learning_steps_total",
                     "batch_size", "n_roads", "n_step"):
            _check_int(self, name, 1)
        for name in ("temporal_window", "start_learn_threshold", "learning_steps_burnin",
                     "target_update", "updates_per_step"):
            _check_int(self, name, 0)
        if self.learning_steps_burnin >= self.learning_steps_total:
            raise ValueError(f"learning_steps_burnin ({self.learning_steps_burnin}) must be "
                             f"smaller than learning_steps_total ({self.learning_steps_total})")
        _check_real(self, "gamma", 0.0, 1.0)
        for name in ("epsilon_min", "epsilon_test_time"):
            _check_real(self, name, 0.0, 1.0)
        for name in ("learning_rate", "momentum", "l2_decay"):
            _check_real(self, name, 0.0, math.inf)
        if self.final_learning_rate is not None:
            _check_real(self, "final_learning_rate", 0.0, math.inf)
        if self.momentum >= 1:
            raise ValueError(f"momentum must be in [0, 1), got {self.momentum!r}")
        if self.start_learn_threshold >= self.experience_size:
            raise ValueError(f"start_learn_threshold ({self.start_learn_threshold}) must be "
                             f"smaller than experience_size ({self.experience_size}), or the "
                             "net never learns")
        if not isinstance(self.double_dqn, bool):
            raise TypeError(f"double_dqn must be True or False, got {self.double_dqn!r}")
        if self.random_action_distribution is not None:
            p = np.asarray(self.random_action_distribution, dtype=float)
            if p.shape != (N_ACTIONS,) or np.any(p < 0) or abs(p.sum() - 1) > 1e-6:
                raise ValueError(f"random_action_distribution must be {N_ACTIONS} probabilities "
                                 f"summing to 1, got {self.random_action_distribution!r}")
            self.random_action_distribution = (p / p.sum()).tolist()  # exactly 1 for numpy
        # numpy numbers (from a config file) become plain ones, so a saved net stays plain data
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (np.integer, np.floating)):
                setattr(self, f.name, value.item())
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        with torch.random.fork_rng():  # checking the layers must not move torch's random state
            build_network(self)

    @property
    def game(self) -> DeepTrafficConfig:
        """The game's parameters (raises a clear error if one is out of range)."""
        return DeepTrafficConfig(self.lanes_side, self.patches_ahead, self.patches_behind,
                                 self.other_agents)

    @property
    def num_states(self) -> int:
        return self.game.n_inputs

    @property
    def network_size(self) -> int:
        """The net input's length, the original's ``network_size``."""
        return net_input_size(self.num_states, self.temporal_window)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainingConfig:
        if not isinstance(data, dict):
            raise TypeError(f"a training config is a dict of settings, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown setting(s) {unknown}; the settings are {sorted(known)}")
        return cls(**data)


def _check_int(cfg, name, low):
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, Integral) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _check_real(cfg, name, low, high):
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, Real) or not low <= value <= high:
        raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")


def default_config(**changes) -> TrainingConfig:
    """The course's default student network and learner settings (edit it like the page)."""
    return TrainingConfig(**changes)


def instructor_config(**changes) -> TrainingConfig:
    """The instructor's net: a wide view, two layers of 128, gamma 0.98, modern options.

    Trained with ``train(instructor_config(), seed=s, faithful=False, keep_best=100000)``
    (``benchmarks/train_instructor_net.py``): 800,000 decisions on 64 roads, 17 to 20 minutes
    of a 2-core laptop CPU shared with other jobs. Seeds 0, 1, 2 score 72.11, 72.10, 72.14 mph in
    fast mode; in exact mode seed 0 scores 71.32 and seed 1 72.05 (the leaderboard's best was
    76.6). The net of seed 1 is ``benchmarks/instructor_net.pt``. Compare the default network's
    65-66 mph.
    """
    settings = {
        "lanes_side": 3, "patches_ahead": 40, "patches_behind": 10,
        "train_iterations": 800_000,
        "layer_defs": [{"type": "fc", "num_neurons": 128, "activation": "relu"},
                       {"type": "fc", "num_neurons": 128, "activation": "relu"},
                       {"type": "regression", "num_neurons": N_ACTIONS}],
        "gamma": 0.98, "experience_size": 100_000, "start_learn_threshold": 2000,
        "learning_steps_total": 300_000, "learning_steps_burnin": 5000, "epsilon_min": 0.05,
        "learning_rate": 0.0003, "batch_size": 128,
        "optimizer": "adam", "target_update": 1000, "double_dqn": True, "loss": "huber",
        "updates_per_step": 8, "n_roads": 64,
    }
    settings.update(changes)
    return TrainingConfig(**settings)


def net_input_size(num_states: int, temporal_window: int) -> int:
    """``num_states * T + num_actions * T + num_states``, as the original computes it."""
    return num_states * temporal_window + N_ACTIONS * temporal_window + num_states


# ---------------------------------------------------------------------------------------------
# The network


def build_network(config: TrainingConfig, generator: torch.Generator | None = None) -> nn.Module:
    """The value network of ``config.layer_defs``, initialised as ConvNetJS does.

    Layer definitions as on the course page: an optional ``{"type": "input"}`` (its
    ``out_depth``, if given, must be the network size), any number of ``{"type": "fc",
    "num_neurons": n, "activation": "relu" | "tanh" | "sigmoid"}`` (activation optional), and a
    final ``{"type": "regression", "num_neurons": 5}``. Weights are drawn from
    N(0, 1/fan_in); biases are 0, or 0.1 in front of a ReLU (ConvNetJS's ``bias_pref``).
    """
    defs = list(config.layer_defs)
    if not defs or not all(isinstance(d, dict) and "type" in d for d in defs):
        raise ValueError("layer_defs must be a list of layer dicts such as "
                         "{'type': 'fc', 'num_neurons': 10, 'activation': 'relu'}, "
                         f"got {config.layer_defs!r}")
    width = config.network_size
    if defs[0]["type"] == "input":
        depth = defs.pop(0).get("out_depth", width)
        if depth != width:
            raise ValueError(f"the input layer has out_depth {depth}, but the net input has "
                             f"{width} values (num_inputs * temporal_window + num_actions * "
                             "temporal_window + num_inputs)")
    if not defs or defs[-1]["type"] != "regression":
        raise ValueError("the last layer must be {'type': 'regression', 'num_neurons': 5}")
    layers = []
    for i, d in enumerate(defs):
        kind, n = d["type"], d.get("num_neurons")
        if kind not in ("fc", "regression"):
            raise ValueError(f"layer {i}: type {kind!r} is not supported here (input, fc, "
                             "regression)")
        if kind == "regression" and i != len(defs) - 1:
            raise ValueError("a regression layer must be the last layer")
        if isinstance(n, bool) or not isinstance(n, Integral) or n < 1:
            raise ValueError(f"layer {i}: num_neurons must be a positive integer, got {n!r}")
        if kind == "regression" and n != N_ACTIONS:
            raise ValueError(f"the regression layer must have {N_ACTIONS} neurons (one value "
                             f"per action), got {n}")
        activation = d.get("activation")
        if activation is not None and (kind == "regression" or activation not in ACTIVATIONS):
            raise ValueError(f"layer {i}: activation must be one of {sorted(ACTIVATIONS)} on an "
                             f"fc layer, got {activation!r}")
        extra = set(d) - {"type", "num_neurons", "activation"}
        if extra:
            raise ValueError(f"layer {i}: unknown key(s) {sorted(extra)}")
        linear = nn.Linear(width, n)
        with torch.no_grad():
            linear.weight.normal_(0.0, math.sqrt(1.0 / width), generator=generator)
            linear.bias.fill_(0.1 if activation == "relu" else 0.0)
        layers.append(linear)
        if activation is not None:
            layers.append(ACTIVATIONS[activation]())
        width = n
    return nn.Sequential(*layers)


# ---------------------------------------------------------------------------------------------
# The pieces of deep Q-learning, one function each


def net_input(state: np.ndarray, past_states: np.ndarray, past_actions: np.ndarray) -> np.ndarray:
    """The net input of the original's ``getNetInput``, for a batch of agents.

    state (n, S); past_states (n, T, S) and past_actions (n, T), most recent first. Returns
    (n, S + T*(S + 5)): the state, then for k = 1..T the state k decisions back and that
    decision's action as a one-hot vector whose hot value is S (the original's scaling, so an
    action weighs as much as a whole state).
    """
    n, T = past_actions.shape
    S = state.shape[1]
    one_hot = np.zeros((n, T, N_ACTIONS), dtype=state.dtype)
    np.put_along_axis(one_hot, past_actions[:, :, None], float(S), axis=2)
    history = np.concatenate([past_states, one_hot], axis=2).reshape(n, T * (S + N_ACTIONS))
    return np.concatenate([state, history], axis=1)


def epsilon_schedule(age, config: TrainingConfig, learning: bool = True) -> float:
    """The original's exploration rate after ``age`` decisions of learning.

    ``min(1, max(epsilon_min, 1 - (age - burnin) / (total - burnin)))``: 1 during the burn-in,
    then linear down to ``epsilon_min`` at ``learning_steps_total``; ``epsilon_test_time`` when
    not learning.
    """
    if not learning:
        return float(config.epsilon_test_time)
    burnin, total = config.learning_steps_burnin, config.learning_steps_total
    return float(min(1.0, max(config.epsilon_min, 1.0 - (age - burnin) / (total - burnin))))


def td_target(rewards: torch.Tensor, next_q: torch.Tensor, gamma: float,
              next_q_online: torch.Tensor | None = None) -> torch.Tensor:
    """Q-learning's target ``r + gamma * max_a' Q(s', a')`` (Sutton & Barto eq. 6.8).

    rewards (B,), next_q (B, 5). DeepTraffic has no terminal states: the road never ends.
    Double DQN (van Hasselt et al. 2016): pass the online network's values ``next_q_online``
    to choose a' with them and value it with ``next_q`` (the target network's).
    """
    if next_q_online is None:
        best = next_q.max(dim=1).values
    else:
        best = next_q.gather(1, next_q_online.argmax(dim=1, keepdim=True)).squeeze(1)
    return tabular.td_target(rewards, best, gamma)


def td_loss(q: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor,
            kind: str = "l2") -> torch.Tensor:
    """Summed loss on the taken actions only: ``0.5 * (Q(s, a) - y)^2`` (ConvNetJS's
    regression loss), or Huber's (quadratic within 1, linear outside) with ``kind="huber"``.

    q (B, 5), actions (B,) int64, targets (B,). The sum, not the mean: the trainer divides by
    the batch size, as ConvNetJS does.
    """
    taken = q.gather(1, actions[:, None]).squeeze(1)
    if kind == "huber":
        return nn.functional.smooth_l1_loss(taken, targets, reduction="sum")
    return 0.5 * ((taken - targets) ** 2).sum()


class ReplayMemory:
    """Experiences (s, a, r, s') in fixed arrays (Lin 1992; as ``deepqlearn``'s list).

    Until it is full an experience goes to the next free slot; after that it overwrites a
    uniformly random slot (the original's replacement, not a ring buffer).
    """

    def __init__(self, capacity: int, width: int, rng: np.random.Generator):
        self.capacity, self.size, self.rng = int(capacity), 0, rng
        self.states = np.zeros((capacity, width), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.next_states = np.zeros((capacity, width), dtype=np.float32)

    def __len__(self) -> int:
        return self.size

    def slots(self, n: int) -> np.ndarray:
        """Where the next n experiences go, in order."""
        free = min(n, self.capacity - self.size)
        fill = np.arange(self.size, self.size + free)
        self.size += free
        return np.concatenate([fill, self.rng.integers(0, self.capacity, n - free)])

    def add(self, states, actions, rewards, next_states) -> None:
        i = self.slots(len(actions))
        # With repeated slots numpy keeps the last write: the later experience wins, as in turn.
        self.states[i], self.actions[i] = states, actions
        self.rewards[i], self.next_states[i] = rewards, next_states

    def sample(self, batch_size: int, batches: int = 1):
        """``batches`` batches drawn uniformly with replacement, as torch tensors
        (batches, batch_size, ...)."""
        i = self.rng.integers(0, self.size, (batches, batch_size))
        return (torch.from_numpy(self.states[i]), torch.from_numpy(self.actions[i]),
                torch.from_numpy(self.rewards[i]), torch.from_numpy(self.next_states[i]))


class ConvNetJSSGD:
    """ConvNetJS's SGD trainer: ``w += momentum * dw - lr * (grad + l2_decay * w) / batch``.

    ``grad`` is the gradient of the summed loss; biases get no decay. Written out rather than
    torch.optim.SGD, whose weight decay is not divided by the batch size.
    """

    def __init__(self, net: nn.Module, learning_rate: float, momentum: float, l2_decay: float,
                 batch_size: int):
        self.params = list(net.parameters())
        self.weights = [p for p in self.params if p.ndim > 1]  # biases are not decayed
        self.lr, self.momentum, self.batch = learning_rate, momentum, batch_size
        self.l2_decay = l2_decay
        self.velocity = [torch.zeros_like(p) for p in self.params]

    @torch.no_grad()
    def step(self, grads) -> None:
        # One call per operation for all parameters at once (torch._foreach_*): a small net's
        # update costs the call overhead, not the arithmetic.
        lr, b = self.lr, self.batch
        if self.momentum > 0:
            decay = [self.l2_decay * p if p.ndim > 1 else torch.zeros_like(p)
                     for p in self.params]
            steps = torch._foreach_div(torch._foreach_add(list(grads), decay), b)
            torch._foreach_mul_(self.velocity, self.momentum)
            torch._foreach_add_(self.velocity, steps, alpha=-lr)
            torch._foreach_add_(self.params, self.velocity)
        else:  # w -= lr * (g + l2 * w) / b, i.e. w *= 1 - lr * l2 / b, then w -= lr / b * g
            if self.l2_decay:
                torch._foreach_mul_(self.weights, 1.0 - lr * self.l2_decay / b)
            torch._foreach_add_(self.params, list(grads), alpha=-lr / b)


class Brain:
    """``deepqlearn.Brain`` for ``n_agents`` agents sharing one network and one memory.

    ``learn(states, last_rewards)`` is the course page's ``learn``: ``backward`` then
    ``forward``; it returns one action per agent. ``faithful=False`` enables the modern options
    of the config. ``learning = False`` freezes it (epsilon_test_time, no memory, no updates).
    """

    def __init__(self, config: TrainingConfig, n_agents: int = 1, seed: int = 0,
                 faithful: bool = True):
        self.config, self.n, self.faithful = config, int(n_agents), bool(faithful)
        self.rng = np.random.default_rng(seed)
        self.net = build_network(config, torch.Generator().manual_seed(seed))
        self.S, self.T = config.num_states, config.temporal_window
        self.memory = ReplayMemory(config.experience_size, config.network_size, self.rng)
        self.learning = True
        self.age = 0  # decisions learned from, over all agents (the original's age)
        self.forward_passes = 0
        self.sgd_steps = 0
        self.last_loss = float("nan")
        self.epsilon = 1.0
        n, S, T = self.n, self.S, self.T
        self.past_states = np.zeros((n, T, S), dtype=np.float32)
        self.past_actions = np.zeros((n, T), dtype=np.int64)
        # The two latest net inputs, actions and rewards of each agent (the original's windows).
        modern = not self.faithful
        # The latest n + 1 net inputs, actions and rewards of each agent (the original's
        # windows; n = 1 there), oldest first: experience t is complete n decisions later.
        self.n_step = config.n_step if modern else 1
        window = self.n_step + 1
        self.net_window = np.zeros((window, n, config.network_size), dtype=np.float32)
        self.action_window = np.zeros((window, n), dtype=np.int64)
        self.reward_window = np.zeros((window, n), dtype=np.float32)
        self.discounts = (config.gamma ** np.arange(self.n_step)).astype(np.float32)
        self.bootstrap_gamma = config.gamma ** self.n_step
        self.loss_kind = config.loss if modern else "l2"
        self.double = modern and config.double_dqn
        self.target_update = config.target_update if modern else 0
        self.target = build_network(config) if self.target_update else None
        if self.target is not None:
            self.target.load_state_dict(self.net.state_dict())
        if modern and config.optimizer == "adam":
            # foreach: one call per operation for all parameters (a small net's step costs
            # the calls, not the arithmetic)
            self.optimizer = torch.optim.Adam(self.net.parameters(), lr=config.learning_rate,
                                              foreach=True)
        else:
            self.optimizer = ConvNetJSSGD(self.net, config.learning_rate, config.momentum,
                                          config.l2_decay, config.batch_size)
        self.params = list(self.net.parameters())
        self.lr_schedule = modern and config.final_learning_rate is not None

    # -- acting ------------------------------------------------------------------------------

    def values(self, net_inputs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.net(torch.from_numpy(np.ascontiguousarray(net_inputs,
                                                                  dtype=np.float32))).numpy()

    def forward(self, states) -> np.ndarray:
        """One action per agent for ``states`` (n_agents, num_states)."""
        states = np.asarray(states, dtype=np.float32)
        if states.shape != (self.n, self.S):
            raise ValueError(f"states must have shape (n_agents, num_states) = ({self.n}, "
                             f"{self.S}), got {states.shape}")
        self.forward_passes += 1
        if self.forward_passes > self.T:
            x = net_input(states, self.past_states, self.past_actions)
            self.epsilon = epsilon_schedule(self.age, self.config, self.learning)
            actions = epsilon_greedy(self.values(x), self.epsilon, self.rng, ties="first",
                                     distribution=self.config.random_action_distribution)
        else:  # the window is not full yet: the original's "random" action here is always 0
            x = np.zeros((self.n, self.config.network_size), dtype=np.float32)
            actions = np.zeros(self.n, dtype=np.int64)
        self.net_window = np.concatenate([self.net_window[1:], x[None]])
        self.action_window = np.concatenate([self.action_window[1:], actions[None]])
        if self.T:
            self.past_states = np.concatenate([states[:, None], self.past_states[:, :-1]], 1)
            self.past_actions = np.concatenate([actions[:, None], self.past_actions[:, :-1]], 1)
        return actions

    # -- learning ----------------------------------------------------------------------------

    def backward(self, rewards) -> None:
        """Take the reward of every agent's last action; store and learn."""
        rewards = np.broadcast_to(np.asarray(rewards, dtype=np.float32), (self.n,))
        self.reward_window = np.concatenate([self.reward_window[1:], rewards[None]])
        if not self.learning:
            return
        self.age += self.n
        if self.forward_passes > self.T + self.n_step:  # an experience (s, a, r, s') is complete
            returns = self.discounts @ self.reward_window[:-1]  # the n rewards after s
            self.memory.add(self.net_window[0], self.action_window[0], returns,
                            self.net_window[-1])
        if len(self.memory) > self.config.start_learn_threshold:
            steps = self.config.updates_per_step if not self.faithful else 0
            self.update(steps or self.n)

    def learn(self, states, last_rewards) -> np.ndarray:
        """The course page's ``learn(state, lastReward)``: backward, then forward."""
        self.backward(last_rewards)
        return self.forward(states)

    def update(self, steps: int) -> None:
        """``steps`` SGD steps, each on its own batch drawn from the memory."""
        cfg = self.config
        if self.lr_schedule:  # linear from learning_rate to final_learning_rate
            done = min(1.0, self.age / cfg.train_iterations)
            self.set_learning_rate(cfg.learning_rate
                                   + done * (cfg.final_learning_rate - cfg.learning_rate))
        states, actions, rewards, next_states = self.memory.sample(cfg.batch_size, steps)
        for k in range(steps):
            with torch.no_grad():
                next_q = (self.net if self.target is None else self.target)(next_states[k])
                online = self.net(next_states[k]) if self.double else None
                y = td_target(rewards[k], next_q, self.bootstrap_gamma, online)
            loss = td_loss(self.net(states[k]), actions[k], y, self.loss_kind)
            if isinstance(self.optimizer, ConvNetJSSGD):
                self.optimizer.step(torch.autograd.grad(loss, self.params))
            else:
                self.optimizer.zero_grad()
                (loss / cfg.batch_size).backward()
                self.optimizer.step()
            self.sgd_steps += 1
            if self.target_update and self.sgd_steps % self.target_update == 0:
                self.target.load_state_dict(self.net.state_dict())
        self.last_loss = float(loss.detach()) / cfg.batch_size

    def set_learning_rate(self, lr: float) -> None:
        if isinstance(self.optimizer, ConvNetJSSGD):
            self.optimizer.lr = lr
        else:
            for group in self.optimizer.param_groups:
                group["lr"] = lr
