"""Policies for DeepTraffic: what drives the red cars.

A policy maps a batch of learning inputs, shape (n, n_inputs) laid out as the original's (see
``Simulation.learning_inputs``), to n actions 0..4. ``as_policy`` accepts:

* an int 0..4: that action always (the reference fixtures use 0, 2 and 3);
* a callable ``f(inputs) -> actions`` (a numpy function, a torch module wrapped by the caller,
  a ``ConvNetJSNet``);
* a path to a ConvNetJS network exported from the course website (``Net.toJSON()``), loaded
  with ``from_convnetjs``.

``from_convnetjs`` rebuilds the network's layers (fc, relu, tanh, sigmoid, regression) in
float64, summing in ConvNetJS's order, and acts greedily: the action is the argmax of the outputs, the first one on ties, as
ConvNetJS's ``deepqlearn.Brain`` does at test time with epsilon_test_time = 0 (the course's
default network sets it to 0; a non-zero epsilon's random actions are not reproduced here).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from numbers import Integral
from pathlib import Path

import numpy as np

from coursekit.deeptraffic.config import N_ACTIONS

__all__ = ["ConstantPolicy", "ConvNetJSNet", "as_policy", "from_convnetjs"]


class ConstantPolicy:
    """Always the same action (0 no action, 1 accelerate, 2 decelerate, 3 left, 4 right)."""

    def __init__(self, action: int):
        if isinstance(action, bool) or not isinstance(action, Integral) or not 0 <= action < 5:
            raise ValueError(f"a constant policy's action must be an integer 0..4, got {action!r}")
        self.action = int(action)

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        return np.full(len(inputs), self.action, dtype=np.int64)

    def __repr__(self) -> str:
        return f"ConstantPolicy({self.action})"


class ConvNetJSNet:
    """A ConvNetJS network (``Net.toJSON()``) evaluated in float64 with numpy.

    ``layers`` is a list of ("fc", W, b) with W of shape (out, in), or ("relu"|"tanh"|
    "sigmoid", None, None). Calling the net on inputs (n, n_inputs) returns the greedy
    actions; ``values(inputs)`` returns the outputs (n, n_outputs), as ConvNetJS computes them.
    """

    def __init__(self, layers, n_inputs: int):
        self.layers = layers
        self.n_inputs = n_inputs

    def values(self, inputs) -> np.ndarray:
        h = np.asarray(inputs, dtype=np.float64)
        if h.ndim != 2 or h.shape[1] != self.n_inputs:
            raise ValueError(f"this network takes inputs of shape (n, {self.n_inputs}), "
                             f"got {h.shape}")
        for kind, W, b in self.layers:
            if kind == "fc":
                # ConvNetJS sums x[d]*w[d] one input at a time, then adds the bias; a matrix
                # product would sum in another order and could flip near-tied argmaxes.
                acc = np.zeros((len(h), W.shape[0]))
                for d in range(W.shape[1]):
                    acc += h[:, d, None] * W[:, d]
                h = acc + b
            elif kind == "relu":
                h = np.where(h < 0, 0.0, h)
            elif kind == "tanh":
                e = np.exp(2 * h)  # ConvNetJS's own tanh formula
                h = (e - 1) / (e + 1)
            elif kind == "sigmoid":
                h = 1.0 / (1.0 + np.exp(-h))
        return h

    def __call__(self, inputs) -> np.ndarray:
        return np.argmax(self.values(inputs), axis=1)


def _vector(obj, n: int, where: str) -> np.ndarray:
    """A ConvNetJS Vol's ``w`` (a dict from index strings, or a list) as a float64 array."""
    if isinstance(obj, dict):
        if len(obj) != n:
            raise ValueError(f"{where}: expected {n} weights, got {len(obj)}")
        return np.array([float(obj[str(i)]) for i in range(n)])
    arr = np.asarray(obj, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{where}: expected {n} weights, got shape {arr.shape}")
    return arr


def from_convnetjs(source) -> ConvNetJSNet:
    """Load a ConvNetJS network exported with ``Net.toJSON()`` (a path, JSON text or a dict)."""
    if isinstance(source, dict):
        data = source
    else:
        text = Path(source).read_text() if not str(source).lstrip().startswith("{") else source
        data = json.loads(text)
    if "layers" not in data or not data["layers"]:
        raise ValueError("not a ConvNetJS network: no 'layers' (expected Net.toJSON() output)")
    first = data["layers"][0]
    if first.get("layer_type") != "input":
        raise ValueError(f"a ConvNetJS network starts with an input layer, got "
                         f"{first.get('layer_type')!r}")
    width = int(first["out_depth"]) * int(first.get("out_sx", 1)) * int(first.get("out_sy", 1))
    n_inputs, layers = width, []
    for i, layer in enumerate(data["layers"][1:], start=1):
        kind = layer.get("layer_type")
        if kind == "fc":
            n_out = int(layer["out_depth"])
            W = np.stack([_vector(f["w"], width, f"layer {i} filter {j}")
                          for j, f in enumerate(layer["filters"])])
            if W.shape[0] != n_out:
                raise ValueError(f"layer {i}: {W.shape[0]} filters for out_depth {n_out}")
            b = _vector(layer["biases"]["w"], n_out, f"layer {i} biases")
            layers.append(("fc", W, b))
            width = n_out
        elif kind in ("relu", "tanh", "sigmoid"):
            layers.append((kind, None, None))
        elif kind == "regression":
            pass  # identity at prediction time
        else:
            raise ValueError(f"layer {i}: layer type {kind!r} is not supported (fc, relu, tanh, "
                             "sigmoid, regression)")
    if width != N_ACTIONS:
        raise ValueError(f"the network must output {N_ACTIONS} action values, it outputs {width}")
    return ConvNetJSNet(layers, n_inputs)


def as_policy(policy) -> Callable[[np.ndarray], np.ndarray]:
    """An int, a callable or a ConvNetJS file as a batch policy ``inputs -> actions``."""
    if isinstance(policy, (str, Path)):
        return from_convnetjs(policy)
    if isinstance(policy, Integral) and not isinstance(policy, bool):
        return ConstantPolicy(policy)
    if callable(policy):
        return policy
    raise TypeError("policy must be an action 0..4, a function from inputs (n, n_inputs) to n "
                    f"actions, or a ConvNetJS .json file; got {type(policy).__name__}")
