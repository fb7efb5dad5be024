"""Shared pieces of the driving agents: observing, policies, evaluation, replay, records.

Conventions
-----------
* An **observation spec** is a plain dict: ``{"mode": "camera"}`` (or "state", "rays",
  "topdown") plus the observation's options (``height``, ``n_rays``, ...) and optionally
  ``"frames": k`` to stack the last k observations (oldest first; a new episode starts with
  k copies of its first observation). :class:`Observer` turns it into arrays for all cars of a
  ``DrivingSim`` at once: (N, H, W) uint8 images, (N, k, H, W) with frames, or (N, d) float32.
* A **policy** is any callable ``policy(obs) -> steering``: a batch of observations (N, ...)
  in, N commands in [-1, 1] out (numpy, shape (N,)). :class:`Policy` is the one every
  learner here returns: a network, how to read its outputs (``head``) and the observation
  spec it was trained on. Its heads:

  ``"linear"``    the output is the command (behavioural cloning; clipped to [-1, 1])
  ``"tanh"``      tanh of the output (DDPG's actor)
  ``"gaussian"``  outputs (mean, log std) of a Gaussian; the command is tanh(mean) (REINFORCE)
  ``"q"``         one Q-value per discrete action; the command is ``actions[argmax]`` (DQN)

* ``evaluate_policy(policy, tracks)`` drives one car per track from the start line for one lap
  (at most ``max_steps``) with the policy's observations and returns the
  ``DrivingMetrics`` (distance, laps, mean |lateral offset|, steering smoothness) of
  :func:`coursekit.driving.evaluate.evaluate`.
* Every trainer returns a :class:`Policy` whose ``record`` holds its learning curve (lists of
  numbers under names such as ``"step"``, ``"loss"``, ``"distance"``) and its training time;
  :func:`plot_record` draws it. ``policy.save(path)`` / :func:`load_policy` are the
  checkpoints (config + weights, plain data).
"""

from __future__ import annotations

import pickle
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from coursekit import checking, netfiles
from coursekit.driving.agents.networks import build_network, network_config
from coursekit.driving.camera import make_observation
from coursekit.driving.evaluate import evaluate
from coursekit.driving.sim import DrivingSim
from coursekit.driving.tracks import training_tracks
from coursekit.threads import torch_threads

__all__ = ["HEADS", "Fleet", "Observer", "Policy", "ReplayBuffer", "TrainingLog",
           "evaluate_policy", "finish_training", "gradient_step", "load_policy", "plot_record",
           "policy_from_data", "torch_threads"]

HEADS = ("linear", "tanh", "gaussian", "q")
MAX_POLICY_WEIGHTS = 5_000_000  # PilotNet here has 80 thousand; refuse absurd nets unbuilt
MAX_POLICY_FILE_BYTES = 64 * 2**20
LOG_STD_RANGE = (-3.0, 0.5)  # the Gaussian head's log standard deviation is clamped to this


# --- observing -------------------------------------------------------------------------------
class Observer:
    """Observations of every car of a simulation from an observation spec (module docstring)."""

    def __init__(self, spec: dict):
        if isinstance(spec, str):
            spec = {"mode": spec}
        if not isinstance(spec, dict) or "mode" not in spec:
            raise ValueError(f"an observation spec is a dict with a 'mode' (camera, state, "
                             f"rays, topdown), got {spec!r}")
        self.spec = dict(spec)
        options = {k: v for k, v in spec.items() if k not in ("mode", "frames")}
        self.frames = int(spec.get("frames", 1))
        if self.frames < 1:
            raise ValueError(f"frames must be a positive integer, got {spec['frames']!r}")
        self.sensor = make_observation(spec["mode"], **options)
        self.shape = tuple(self.sensor.space.shape)  # of one frame of one car
        #: of one car's observation: (frames, *shape) when frames are stacked, else ``shape``
        self.stacked_shape = (self.frames,) * (self.frames > 1) + self.shape
        self._stack = None

    def observe(self, sim) -> np.ndarray:
        """The observations of all cars after a step (a new frame onto each car's stack)."""
        obs = self.sensor.observe(sim)
        if self.frames == 1:
            return obs
        if self._stack is None or self._stack.shape[0] != sim.n_cars:
            self._stack = np.repeat(obs[:, None], self.frames, axis=1)
        new = sim.steps == 0  # a car whose episode just started: forget its past frames
        self._stack[:, :-1] = self._stack[:, 1:]
        self._stack[:, -1] = obs
        self._stack[new] = obs[new][:, None]
        return self._stack.copy()

    def restart(self, sim, obs: np.ndarray, cars) -> np.ndarray:
        """``obs`` with the rows of ``cars`` (just reset) replaced by their first observation."""
        obs = obs.copy()
        first = self.sensor.observe(sim)[cars]
        if self.frames == 1:
            obs[cars] = first
        else:
            self._stack[cars] = first[:, None]
            obs[cars] = self._stack[cars]
        return obs


# --- policies --------------------------------------------------------------------------------
class Policy:
    """A network with a head and an observation spec: ``policy(obs) -> steering (N,)``.

    net: a PilotNet or MLP; head: one of HEADS; observation: the spec; actions: the discrete
    steering commands of the "q" head.
    """

    def __init__(self, net: nn.Module, head: str, observation: dict, actions=None,
                 record: dict | None = None):
        if head not in HEADS:
            raise ValueError(f"head must be one of {', '.join(HEADS)}, got {head!r}")
        outputs = net.config["outputs"]
        if head == "q":
            actions = [float(a) for a in np.asarray(actions, dtype=float).ravel()]
            if len(actions) != outputs or not all(-1 <= a <= 1 for a in actions):
                raise ValueError(f"a q head needs {outputs} actions in [-1, 1], got {actions!r}")
        elif outputs != (2 if head == "gaussian" else 1):
            raise ValueError(f"a {head} head needs {2 if head == 'gaussian' else 1} network "
                             f"outputs, got {outputs}")
        self.net, self.head, self.actions = net, head, actions
        self.observation = dict(observation if isinstance(observation, dict)
                                else {"mode": observation})
        self.record = record if record is not None else {}

    def steering(self, out: torch.Tensor) -> torch.Tensor:
        """The deterministic commands (B,) of network outputs (B, outputs)."""
        if self.head == "linear":
            return out[:, 0].clamp(-1.0, 1.0)
        if self.head in ("tanh", "gaussian"):
            return torch.tanh(out[:, 0])
        return torch.as_tensor(self.actions, dtype=out.dtype)[out.argmax(dim=1)]

    def __call__(self, obs) -> np.ndarray:
        with torch.no_grad():
            out = self.net(torch.as_tensor(np.asarray(obs)))
        if self.head == "q":  # exactly the listed commands
            return np.asarray(self.actions)[out.argmax(dim=1).numpy()]
        return self.steering(out).numpy().astype(np.float64)

    def driver(self):
        """A driver ``driver(sim) -> steering`` that observes the cars as this policy needs."""
        observer = Observer(self.observation)
        return lambda sim: self(observer.observe(sim))

    def __repr__(self):
        return (f"Policy({self.net.config['kind']}, head={self.head!r}, "
                f"observation={self.observation!r})")

    # --- as data, and checkpoints ---
    def to_data(self) -> dict:
        """Plain data: the configs and the weights as numpy arrays (no code)."""
        return {"network": network_config(self.net), "head": self.head,
                "observation": dict(self.observation), "actions": self.actions,
                "state_dict": {k: v.detach().numpy().copy()
                               for k, v in self.net.state_dict().items()}}

    def save(self, path) -> Path:
        """Write the policy as data (configs, weights, record) to ``path``, atomically."""
        data = self.to_data()
        # Tensors, not numpy arrays: torch.load(weights_only=True) refuses numpy's pickles.
        data["state_dict"] = {k: torch.from_numpy(v) for k, v in data["state_dict"].items()}
        return netfiles.save_data({**data, "record": self.record}, path)


def _network_size(config) -> int:
    """The number of weights of a network config, computed before anything is built."""
    if isinstance(config, dict) and config.get("kind") == "mlp":
        hidden = config.get("hidden", [64, 64])
        sizes = [config.get("inputs"), *(hidden if isinstance(hidden, list) else [hidden]),
                 config.get("outputs", 1)]
        if not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in sizes):
            raise ValueError(f"an mlp's inputs, hidden and outputs are positive integers, got "
                             f"{sizes}")
        return sum(a * b + b for a, b in zip(sizes, sizes[1:]))
    try:
        with torch.device("meta"):  # shapes only: no memory is allocated
            return sum(p.numel() for p in build_network(config).parameters())
    except TypeError as exc:
        raise ValueError(f"not a valid driving policy: {exc}") from None


def policy_from_data(data: dict) -> Policy:
    """A Policy from :meth:`Policy.to_data`'s plain data, checked: the network is rebuilt from
    its config and the weights must fit it exactly (nothing in the data is ever run)."""
    if not isinstance(data, dict) or not {"network", "head", "observation",
                                          "state_dict"} <= set(data):
        raise ValueError("a driving policy is a dict with network, head, observation and "
                         "state_dict")
    size = _network_size(data["network"])
    if size > MAX_POLICY_WEIGHTS:
        raise ValueError(f"the network holds {size:,} weights; a driving policy here has at "
                         f"most {MAX_POLICY_WEIGHTS:,}")
    try:
        net = build_network(data["network"])
        Observer(data["observation"])  # a valid observation spec
    except TypeError as exc:
        raise ValueError(f"not a valid driving policy: {exc}") from None
    state = data["state_dict"]
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    if not isinstance(state, dict) or set(state) != set(expected) or any(
            tuple(np.shape(state[k])) != shape for k, shape in expected.items()):
        raise ValueError(f"the weights do not fit the network: expected {expected}")
    tensors = {k: torch.as_tensor(np.asarray(v, dtype=np.float32)) for k, v in state.items()}
    if not all(torch.isfinite(t).all() for t in tensors.values()):
        raise ValueError("the weights contain NaN or infinity")
    net.load_state_dict(tensors)
    return Policy(net, data["head"], data["observation"], data.get("actions"),
                  record=data.get("record") if isinstance(data.get("record"), dict) else None)


# A trained policy crosses between a student's kernel and the grader as its config and weights.
checking.register_codec(Policy, "driving_policy", lambda policy: checking.encode(policy.to_data()),
                        lambda data: policy_from_data(checking.decode(data)))


def load_policy(path) -> Policy:
    """A policy saved with ``policy.save(path)``: read as data only (``weights_only=True``:
    a file that holds anything else is refused, never run), then checked like any data."""
    path = Path(path)
    if path.is_symlink() or not path.is_file():
        raise ValueError(f"{path}: not a regular file (a symlink?); expected a policy file")

    def refused(exc: Exception) -> str:
        # (torch's own message for a pickled object is many lines of advice to turn the check off)
        why = ("it is corrupt or holds objects other than plain data"
               if isinstance(exc, pickle.UnpicklingError)
               else f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0][:200]}")
        return f"{path} is not a policy file saved with Policy.save (refused, never run): {why}"

    data = netfiles.load_data(path, MAX_POLICY_FILE_BYTES, "a policy file", refused)
    if isinstance(data, dict) and isinstance(data.get("state_dict"), dict):
        data["state_dict"] = {k: v.numpy() if isinstance(v, torch.Tensor) else v
                              for k, v in data["state_dict"].items()}
    return policy_from_data(data)


# --- evaluation ------------------------------------------------------------------------------
def evaluate_policy(policy, tracks, max_laps: float = 1.0, max_steps: int = 3000,
                    seed: int = 0, observation=None):
    """Drive ``policy`` on ``tracks`` (one car each, from the start line) for ``max_laps``
    laps: the ``DrivingMetrics`` (per track; ``.summary()`` for the means).

    policy: a :class:`Policy`, or any callable obs batch -> steering with ``observation``
    (its spec) given.
    """
    if isinstance(policy, Policy):
        driver = policy.driver()
    elif callable(policy) and observation is not None:
        observer = Observer(observation)
        driver = lambda sim: np.asarray(policy(observer.observe(sim)), dtype=np.float64)
    else:
        raise TypeError("policy must be a Policy, or a callable obs -> steering given with "
                        "observation=...")
    with torch_threads(1):
        return evaluate(driver, tracks, max_laps=max_laps, max_steps=max_steps, seed=seed)


# --- experience replay -----------------------------------------------------------------------
class ReplayBuffer:
    """A ring buffer of transitions (obs, action, reward, next_obs, terminal) (Lin 1992).

    capacity: transitions kept (the oldest are overwritten); obs_shape, obs_dtype: of one
    observation; action_shape: () for discrete actions, (1,) for a steering command.
    ``add`` takes a batch (one transition per car); ``sample(batch, rng)`` draws uniformly
    with replacement and returns torch tensors.
    """

    def __init__(self, capacity: int, obs_shape, obs_dtype=np.float32, action_shape=(),
                 action_dtype=np.int64):
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        self.capacity, self.size, self.next = capacity, 0, 0
        self.obs = np.zeros((capacity, *obs_shape), dtype=obs_dtype)
        self.next_obs = np.zeros_like(self.obs)
        self.action = np.zeros((capacity, *action_shape), dtype=action_dtype)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.terminal = np.zeros(capacity, dtype=np.float32)

    def add(self, obs, action, reward, next_obs, terminal):
        n = len(obs)
        i = (self.next + np.arange(n)) % self.capacity
        self.obs[i], self.action[i], self.reward[i] = obs, action, reward
        self.next_obs[i], self.terminal[i] = next_obs, terminal
        self.next = int((self.next + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator):
        if self.size == 0:
            raise ValueError("the replay buffer is empty")
        i = rng.integers(0, self.size, size=batch)
        return tuple(torch.as_tensor(a[i]) for a in
                     (self.obs, self.action, self.reward, self.next_obs, self.terminal))

    def __len__(self):
        return self.size


# --- training helpers: the plumbing every trainer shares ----------------------------------
class Fleet:
    """``n_cars`` cars of a :class:`~coursekit.driving.sim.DrivingSim` on ``tracks`` gathering
    experience for an off-policy learner (DQN, DDPG).

    ``obs`` holds every car's current observation. :meth:`step` drives all cars one step with
    ``commands``, stores the transitions (obs, ``actions``, reward, next obs, terminal) in
    ``buffer``, restarts the cars whose episode ended (left the road or ran ``episode_steps``)
    and returns those episodes' distances (m). Draws from ``rng``: the starts of the
    episodes.
    """

    def __init__(self, observer: Observer, buffer: ReplayBuffer, tracks, n_cars: int,
                 episode_steps: int, rng: np.random.Generator):
        self.observer, self.buffer, self.rng = observer, buffer, rng
        self.sim = DrivingSim(tracks or training_tracks(16), n_cars=n_cars,
                              max_steps=episode_steps)
        self.sim.reset(seed=rng)
        self.obs = observer.observe(self.sim)

    def step(self, commands, actions) -> list:
        sim = self.sim
        reward, terminated, _ = sim.step(commands)
        next_obs = self.observer.observe(sim)
        self.buffer.add(self.obs, actions, reward, next_obs, terminated)
        finished = []
        if sim.done.any():
            finished = sim.distance[sim.done].tolist()
            cars = np.flatnonzero(sim.done)
            sim.reset(seed=self.rng, cars=cars)
            next_obs = self.observer.restart(sim, next_obs, cars)
        self.obs = next_obs
        return finished


class TrainingLog:
    """A trainer's learning curve: ``record`` holds ``"step"`` and one list per key of
    ``keys``, a row every ``every`` steps, and the training time in ``"seconds"``.

    ``add(key=value)`` collects values between rows (a number, or a list of them); a row holds
    their mean (NaN when there was none). :meth:`end_of_step` writes a row when one is due, with
    the values given to it as they are (e.g. the current epsilon).
    """

    def __init__(self, every: int, *keys: str):
        self.every = every
        self.record = {"step": [], **{k: [] for k in keys}, "seconds": 0.0}
        self._since = {k: [] for k in keys}
        self._clock = Stopwatch()

    def add(self, **values) -> None:
        for key, value in values.items():
            self._since[key].extend(value if isinstance(value, list) else [float(value)])

    def end_of_step(self, step: int, **now) -> None:
        if (step + 1) % self.every:
            return
        self.record["step"].append(step + 1)
        for key, values in self._since.items():
            if key in now:
                self.record[key].append(float(now[key]))
            else:
                self.record[key].append(float(np.mean(values)) if values else float("nan"))
            values.clear()

    def finish(self) -> dict:
        self.record["seconds"] = self._clock()
        return self.record


def finish_training(policy: Policy, checkpoint=None) -> Policy:
    """The trained ``policy``, saved first to ``checkpoint`` (a path) if one is given."""
    if checkpoint is not None:
        policy.save(checkpoint)
    return policy


class Stopwatch:
    """Seconds since it was made (wall time)."""

    def __init__(self):
        self.start = time.perf_counter()

    def __call__(self) -> float:
        return time.perf_counter() - self.start


def gradient_step(optimiser, loss: torch.Tensor) -> float:
    """One step of gradient descent on ``loss``: clear the gradients left by the previous step,
    back-propagate, step. Returns the loss (before the step) as a float."""
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return loss.item()


def check_positive(**values):
    """A ValueError naming the first value that is not a positive number."""
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a positive number, got {v!r}")


def plot_record(record: dict, x: str = "step", keys=None, ax=None):
    """Learning curves: every list in ``record`` (or ``keys``) against ``record[x]``."""
    from coursekit.learning_curves import plot_curves

    keys = keys or [k for k, v in record.items() if isinstance(v, list) and k != x and v]
    return plot_curves(record[x], [(record[key], {"xlabel": x, "title": key}) for key in keys],
                       axes=ax, title_size=9)
