"""The networks: a small PilotNet-style CNN for camera images and a small MLP for vectors.

``PilotNet`` follows NVIDIA's end-to-end network (Bojarski et al., *End to End Learning for
Self-Driving Cars*, 2016, Figure 4), itself a descendant of Pomerleau's ALVINN (1989): a
normalisation layer, convolutions with 5x5 kernels and stride 2, then 3x3 convolutions,
then fully connected layers down to the steering command. Scaled to our 32 x 64 grayscale
camera (PilotNet: 66 x 200 YUV) and thinned to two thirds of its filters (PilotNet: 24, 36,
48, 64) so that it trains in minutes on a CPU; with the default sizes:

====================  ======================================  ==================
layer                 what                                    output (C, H, W)
====================  ======================================  ==================
input                 uint8 grey levels, ``frames`` channels   (frames, 32, 64)
normalise             x / 127.5 - 1                           (frames, 32, 64)
conv 1                16 filters 5x5, stride 2, ELU           (16, 14, 30)
conv 2                24 filters 5x5, stride 2, ELU           (24, 5, 13)
conv 3                32 filters 3x3, stride 1, ELU           (32, 3, 11)
conv 4                48 filters 3x3, stride 1, ELU           (48, 1, 9)
flatten                                                       432
fc                    100, 50, 10 units, ELU                  10
output                ``outputs`` units, linear                outputs
====================  ======================================  ==================

about 80 000 weights (PilotNet: 250 000). ``MLP`` is a plain multilayer perceptron with a
fixed input scaling (``input_scale``, e.g. 1/30 for ray distances) for the ``state`` and
``rays`` observations, which the reinforcement learners use.

Both are built from a plain config dict by :func:`build_network` (``{"kind": "pilotnet",
"height": 32, ...}`` or ``{"kind": "mlp", "inputs": 6, ...}``); that dict plus the weights is
all a trained policy is (it travels to the grader as data, never as code). Inputs are float
or uint8 tensors of shape (B, frames, H, W) (or (B, H, W) for one frame) and (B, inputs);
outputs (B, outputs).
"""

from __future__ import annotations

import math
from itertools import pairwise

import torch
from torch import nn

__all__ = ["MLP", "STATE_SCALE", "PilotNet", "build_network", "make_net", "network_config"]


MAX_UNITS = 1024  # per layer: a network config (e.g. from a submission) cannot ask for more


def _positive_ints(name, values, allow_empty=False):
    values = tuple(values)
    if (not values and not allow_empty) or len(values) > 8 or not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 < v <= MAX_UNITS
            for v in values):
        raise ValueError(f"{name} must be a sequence of at most 8 integers in 1..{MAX_UNITS}, "
                         f"got {values!r}")
    return values


class PilotNet(nn.Module):
    """A PilotNet-style CNN (see the module docstring): images (B, frames, H, W) -> (B, outputs).

    channels: the four convolutions' filters; hidden: the fully connected layers' sizes.
    """

    def __init__(self, height: int = 32, width: int = 64, frames: int = 1, outputs: int = 1,
                 channels=(16, 24, 32, 48), hidden=(100, 50, 10)):
        super().__init__()
        for name, v, top in (("height", height, 512), ("width", width, 512),
                             ("frames", frames, 8), ("outputs", outputs, 16)):
            _check_int(name, v, top)
        channels = _positive_ints("channels", channels)
        if len(channels) != 4:
            raise ValueError(f"channels must give the 4 convolutions' filters, got {channels!r}")
        self.config = {"kind": "pilotnet", "height": int(height), "width": int(width),
                       "frames": int(frames), "outputs": int(outputs),
                       "channels": list(channels),
                       "hidden": list(_positive_ints("hidden", hidden, True))}
        (h_out, w_out) = _conv_out(height, 5, 2), _conv_out(width, 5, 2)
        h_out, w_out = _conv_out(h_out, 5, 2), _conv_out(w_out, 5, 2)
        h_out, w_out = h_out - 4, w_out - 4  # two 3x3 convolutions without padding
        if h_out < 1 or w_out < 1:
            raise ValueError(f"images of {height} x {width} are too small for PilotNet "
                             f"(at least 29 x 29 pixels)")
        c1, c2, c3, c4 = channels
        self.features = nn.Sequential(
            nn.Conv2d(frames, c1, 5, stride=2), nn.ELU(),
            nn.Conv2d(c1, c2, 5, stride=2), nn.ELU(),
            nn.Conv2d(c2, c3, 3), nn.ELU(),
            nn.Conv2d(c3, c4, 3), nn.ELU(),
            nn.Flatten())
        sizes = [c4 * h_out * w_out, *self.config["hidden"]]
        layers = []
        for a, b in pairwise(sizes):
            layers += [nn.Linear(a, b), nn.ELU()]
        layers.append(nn.Linear(sizes[-1], outputs))
        self.head = nn.Sequential(*layers)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images.float()
        if x.ndim == 3:  # (B, H, W): one frame
            x = x[:, None]
        x = x / 127.5 - 1.0  # PilotNet's normalisation layer, fixed
        return self.head(self.features(x))


def _check_int(name, value, top):
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= top:
        raise ValueError(f"{name} must be an integer in 1..{top}, got {value!r}")


def _conv_out(size, kernel, stride):
    return (size - kernel) // stride + 1


class MLP(nn.Module):
    """A multilayer perceptron (B, inputs) -> (B, outputs) with tanh hidden units.

    input_scale: a number or one number per input multiplying the inputs first (fixed, not
    learnt), so that all inputs are of order 1.
    """

    def __init__(self, inputs: int, outputs: int = 1, hidden=(64, 64), input_scale=1.0):
        super().__init__()
        _check_int("inputs", inputs, 4096)
        _check_int("outputs", outputs, 16)
        scale = torch.as_tensor(input_scale, dtype=torch.float32).reshape(-1)
        if scale.numel() not in (1, inputs) or not torch.isfinite(scale).all():
            raise ValueError(f"input_scale must be a number or {inputs} finite numbers")
        self.config = {"kind": "mlp", "inputs": int(inputs), "outputs": int(outputs),
                       "hidden": list(_positive_ints("hidden", hidden, True)),
                       "input_scale": [float(v) for v in scale]}
        self.register_buffer("scale", scale.expand(inputs).clone(), persistent=False)
        sizes = [inputs, *self.config["hidden"]]
        layers = []
        for a, b in pairwise(sizes):
            layers += [nn.Linear(a, b), nn.Tanh()]
        layers.append(nn.Linear(sizes[-1], outputs))
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x.float().flatten(1) * self.scale)


def build_network(config: dict) -> nn.Module:
    """A freshly initialised network from its plain config (``network.config``)."""
    if not isinstance(config, dict) or config.get("kind") not in ("pilotnet", "mlp"):
        raise ValueError(f"a network config is a dict with kind 'pilotnet' or 'mlp', got "
                         f"{config!r}")
    options = {k: v for k, v in config.items() if k != "kind"}
    allowed = {"pilotnet": {"height", "width", "frames", "outputs", "channels", "hidden"},
               "mlp": {"inputs", "outputs", "hidden", "input_scale"}}[config["kind"]]
    if not set(options) <= allowed:
        raise ValueError(f"unknown {config['kind']} settings: {sorted(set(options) - allowed)}")
    return (PilotNet if config["kind"] == "pilotnet" else MLP)(**options)


def network_config(net: nn.Module) -> dict:
    """The plain config of a network built here (a copy)."""
    if not isinstance(net, (PilotNet, MLP)):
        raise TypeError(f"expected a PilotNet or an MLP, got {type(net).__name__}")
    return {k: list(v) if isinstance(v, list) else v for k, v in net.config.items()}


#: input scaling of the state observation: lateral offset (m), heading error (rad), curvatures
STATE_SCALE = [0.3, 2.0, 10.0, 10.0, 10.0, 10.0]


def make_net(observer, outputs: int, hidden=(64, 64), extra_inputs: int = 0,
             network: dict | None = None):
    """The network of a learner that sees ``observer``'s observations (an
    :class:`~.common.Observer`, read for its ``spec``, ``shape`` and ``frames``): a PilotNet
    for camera images, else an MLP (state observations scaled by STATE_SCALE, rays by 1/30)
    with ``extra_inputs`` more inputs of scale 1 (a critic's action).
    network: optional PilotNet settings for a camera (``channels``, ``hidden``), e.g.
    ``{"channels": [8, 16, 16, 16], "hidden": [64]}`` for a thinner, faster CNN."""
    spec = observer.spec
    if spec["mode"] == "camera" and extra_inputs == 0:
        h, w = observer.shape
        return PilotNet(height=h, width=w, frames=observer.frames, outputs=outputs,
                        **(network or {}))
    d = math.prod(observer.shape) * observer.frames
    if spec["mode"] == "state" and observer.shape == (6,):
        scale = STATE_SCALE * observer.frames
    elif spec["mode"] == "rays":
        scale = [1 / 30] * d
    else:
        scale = [1 / 255] * d
    return MLP(d + extra_inputs, outputs, hidden, scale + [1.0] * extra_inputs)
