"""A trained DeepTraffic net as a policy, and its file (the original's "Save Code/Net to File").

An :class:`Agent` is a value network with the settings it was trained with and its training
record. Calling it on learning inputs (n, num_states) returns n actions, so ``evaluate``,
``save_gif`` and ``coursekit deeptraffic evaluate`` accept it like any policy.

With ``temporal_window`` T > 0 the net also sees each car's last T states and actions, so the
agent remembers them per row of its input: row i is one car, called once per decision in the
same order (``evaluate`` does this: one row per road). The memory starts empty (zeros, action
0) and starts over when the number of rows changes or on ``reset()``. With other agents on the
road, ``evaluate`` asks the policy for the ego and each extra red car in turn (frames
G mod 30 = 0, 3, 6, ...), so the agent keeps one memory per red car and cycles through them;
it counts the red cars of the game it was trained for (``config.other_agents``), so a net with
a temporal window drives its own game: evaluated with another number of other agents, the
cars' memories would mix (a net without one, T = 0, drives any of them).

The file
--------
``agent.save(path)`` writes one file (torch's zip format) holding only data: the config as a
dict of numbers and strings, the weights as tensors, the training record as lists of numbers.
:func:`load_agent` reads it with ``torch.load(weights_only=True)``, which refuses anything that
is not plain data, so loading a file never runs code from it; it then checks that the weights
fit the config's layers, and, if you pass a config, that its network settings (the learning
input, temporal_window, layer_defs) are the config's.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import torch

from coursekit import checking, netfiles
from coursekit.deeptraffic.brain import TrainingConfig, build_network, net_input
from coursekit.threads import torch_threads

__all__ = ["FORMAT", "MAX_FILE_BYTES", "MAX_NET_INPUTS", "MAX_NET_WEIGHTS", "Agent",
           "NetFileError", "agent_from_data", "check_net_size", "load_agent"]

FORMAT = "coursekit-deeptraffic-net"
VERSION = 1
MAX_FILE_BYTES = 64 * 2**20  # a DeepTraffic net is kilobytes; refuse absurd files early
#: Caps on a net read from a file or an answer, checked from its config before anything is
#: built: an honest net of 1024-512 hidden units has 1.6 million weights and a few hundred inputs.
MAX_NET_WEIGHTS = 5_000_000
MAX_NET_INPUTS = 16_384
# Settings that change what the network computes; the others only change how it was trained.
NET_SETTINGS = ("lanes_side", "patches_ahead", "patches_behind", "temporal_window", "layer_defs")


class NetFileError(ValueError):
    """A net file that cannot be used: not ours, corrupt, or not matching its config."""


class Agent:
    """A trained value network that drives: greedy (or epsilon_test_time) on its Q-values."""

    def __init__(self, config: TrainingConfig, net: torch.nn.Module, record: dict | None = None,
                 seed: int = 0):
        self.config, self.net, self.record = config, net, dict(record or {})
        self.S, self.T = config.num_states, config.temporal_window
        self.seed = seed
        self.reset()

    def reset(self, rows: int = 0) -> None:
        """Forget the past states and actions; restart the test-time random stream."""
        slots = self.config.other_agents + 1
        self._rows = rows
        self._past_states = np.zeros((slots, rows, self.T, self.S), dtype=np.float32)
        self._past_actions = np.zeros((slots, rows, self.T), dtype=np.int64)
        self._calls = 0
        self.rng = np.random.default_rng(self.seed)

    def values(self, net_inputs) -> np.ndarray:
        """Q-values (n, 5) of net inputs (n, network_size)."""
        x = torch.as_tensor(np.asarray(net_inputs, dtype=np.float32))
        if x.ndim != 2 or x.shape[1] != self.config.network_size:
            raise ValueError(f"net inputs must have shape (n, {self.config.network_size}), "
                             f"got {tuple(x.shape)}")
        with torch.no_grad(), torch_threads(1):  # small nets: one thread is fastest
            return self.net(x).numpy()

    def __call__(self, inputs) -> np.ndarray:
        states = np.asarray(inputs, dtype=np.float32)
        if states.ndim != 2 or states.shape[1] != self.S:
            raise ValueError(f"this net takes learning inputs of shape (n, {self.S}) (lanes_side "
                             f"{self.config.lanes_side}, patches_ahead "
                             f"{self.config.patches_ahead}, patches_behind "
                             f"{self.config.patches_behind}), got {states.shape}")
        if len(states) != self._rows:
            self.reset(len(states))
        slot = self._calls % (self.config.other_agents + 1)
        self._calls += 1
        past_s, past_a = self._past_states[slot], self._past_actions[slot]
        q = self.values(net_input(states, past_s, past_a))
        actions = np.argmax(q, axis=1)
        eps = self.config.epsilon_test_time
        if eps > 0:
            explore = self.rng.random(len(q)) < eps
            actions = np.where(explore, self.rng.choice(5, len(q),
                                                        p=self.config.random_action_distribution),
                               actions)
        if self.T:
            past_s[:] = np.concatenate([states[:, None], past_s[:, :-1]], axis=1)
            past_a[:] = np.concatenate([actions[:, None], past_a[:, :-1]], axis=1)
        return actions

    def __repr__(self) -> str:
        layers = ", ".join(f"{d['type']}({d.get('num_neurons', '')}"
                           f"{', ' + d['activation'] if d.get('activation') else ''})"
                           for d in self.config.layer_defs)
        return f"Agent({self.config.network_size} inputs -> {layers})"

    # -- the file ---------------------------------------------------------------------------

    def to_data(self) -> dict:
        """The config and the weights as plain data (dicts, lists, numpy arrays)."""
        return {"config": _plain(self.config.to_dict()),
                "state_dict": {k: v.detach().numpy().copy()
                               for k, v in self.net.state_dict().items()}}

    def save(self, path) -> Path:
        """Write config, weights and training record to ``path`` (atomically)."""
        data = {"format": FORMAT, "version": VERSION, "config": _plain(self.config.to_dict()),
                "state_dict": {k: v.detach().clone() for k, v in self.net.state_dict().items()},
                "record": _plain(self.record)}
        return netfiles.save_data(data, path)


def _plain(obj):
    """The training record as plain data (lists, numbers, strings)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"the training record holds a {type(obj).__name__}; only plain data is saved")


def load_agent(path, config: TrainingConfig | None = None) -> Agent:
    """Read a net file written by ``Agent.save`` (data only, never code).

    With ``config``, refuse a file whose network settings (lanes_side, patches_ahead,
    patches_behind, temporal_window, layer_defs) differ from it, naming each difference.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such net file: {path}")

    def refused(exc: Exception) -> str:
        if isinstance(exc, pickle.UnpicklingError):
            return (f"{path} is not a coursekit DeepTraffic net file: it is corrupt or holds "
                    "objects other than plain data (refused, never executed); a net file "
                    "holds only its config, weights and record (Agent.save)")
        return (f"{path} is not a coursekit DeepTraffic net file (saved with Agent.save): "
                f"{type(exc).__name__}: {str(exc)[:200]}")

    data = netfiles.load_data(path, MAX_FILE_BYTES, "a DeepTraffic net file", refused,
                              error=NetFileError)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise NetFileError(f"{path} is not a coursekit DeepTraffic net file (no "
                           f"format={FORMAT!r} entry)")
    if data.get("version") != VERSION:
        raise NetFileError(f"{path}: net file version {data.get('version')!r}, this coursekit "
                           f"reads version {VERSION}")
    try:
        return agent_from_data(data, config)
    except NetFileError as exc:
        raise NetFileError(f"{path}: {exc}") from None


def _net_setting(config: TrainingConfig, name: str):
    value = getattr(config, name)
    if name == "layer_defs":  # the input layer is optional: its size follows from the rest
        value = [d for d in value if d.get("type") != "input"]
    return value


def check_net_size(config: dict) -> int:
    """The number of weights of the network a config (as a dict) describes, computed from its
    layer definitions; raises NetFileError if the net is larger than this package accepts.
    Nothing of the size asked for is allocated (a TrainingConfig builds its net to check it,
    so this runs on the plain dict first)."""
    if not isinstance(config, dict):
        raise NetFileError(f"its config is a {type(config).__name__}, expected a dict")
    defs = config.get("layer_defs")
    if not isinstance(defs, list) or not defs:
        raise NetFileError("its config has no list of layer_defs")
    try:  # the width of the net input, from the other settings and a one-layer net
        probe = TrainingConfig.from_dict({**config, "layer_defs": [
            {"type": "regression", "num_neurons": 5}]})
    except (KeyError, TypeError, ValueError) as exc:
        raise NetFileError(f"its config is not valid: {exc}") from None
    width = probe.network_size
    if width > MAX_NET_INPUTS:
        raise NetFileError(f"its net input has {width} values (temporal_window "
                           f"{probe.temporal_window}); at most {MAX_NET_INPUTS} are accepted")
    weights = 0
    for d in defs:
        if not isinstance(d, dict) or d.get("type") == "input":
            continue
        n = d.get("num_neurons")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise NetFileError(f"a layer has num_neurons {n!r}; expected a positive integer")
        weights += width * n + n
        width = n
        if weights > MAX_NET_WEIGHTS:
            raise NetFileError(f"its layers hold more than {MAX_NET_WEIGHTS:,} weights; a "
                               "DeepTraffic net here has at most that many (1024-512 hidden "
                               "units hold 1.6 million)")
    return weights


def agent_from_data(data: dict, config: TrainingConfig | None = None) -> Agent:
    """An Agent from plain data ``{"config": dict, "state_dict": {name: tensor or array}}``
    (what ``Agent.to_data`` and the net file hold), checked against the config's layers."""
    if not isinstance(data, dict):
        raise NetFileError(f"a net is a dict with 'config' and 'state_dict', got "
                           f"{type(data).__name__}")
    check_net_size(data.get("config"))
    try:
        saved = TrainingConfig.from_dict(data["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise NetFileError(f"its config is not valid: {exc}") from None
    if config is not None:
        diffs = [f"{k}: file {_net_setting(saved, k)!r}, config {_net_setting(config, k)!r}"
                 for k in NET_SETTINGS if _net_setting(saved, k) != _net_setting(config, k)]
        if diffs:
            raise NetFileError("it does not match the config: " + "; ".join(diffs))
    net = build_network(saved)
    state = data.get("state_dict")
    if isinstance(state, dict):
        try:
            state = {k: torch.as_tensor(np.asarray(v, dtype=np.float32))
                     if isinstance(v, (np.ndarray, list)) else v for k, v in state.items()}
        except (ValueError, TypeError) as exc:
            raise NetFileError(f"the weights are not arrays of numbers: {exc}") from None
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    if not isinstance(state, dict) or set(state) != set(expected) or any(
            not isinstance(state[k], torch.Tensor) or tuple(state[k].shape) != shape
            for k, shape in expected.items()):
        got = {k: tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__
               for k, v in (state.items() if isinstance(state, dict) else [])}
        raise NetFileError(f"the weights do not fit the config's layers: expected "
                           f"{expected}, got {got}")
    if not all(torch.isfinite(v).all() for v in state.values()):
        raise NetFileError("the weights contain NaN or infinity")
    net.load_state_dict({k: v.float() for k, v in state.items()})
    record = data.get("record") if isinstance(data.get("record"), dict) else {}
    return Agent(saved, net, record)


# A trained net crosses between a student's kernel and the grader as its config and weights.
checking.register_codec(Agent, "deeptraffic_agent", lambda agent: checking.encode(agent.to_data()),
                        lambda data: agent_from_data(checking.decode(data)))
