"""Behavioural cloning and DAgger: learn to steer from an expert's labelled camera images.

Behavioural cloning (Pomerleau 1989, ALVINN; Bojarski et al. 2016, NVIDIA's PilotNet) is
supervised regression: record (image, steering) pairs while an expert drives, fit a network
``f(image) ~ steering`` by least squares, then let the network drive. PilotNet's tricks are
options of :func:`make_dataset`:

* **side cameras** with a steering correction: cameras mounted ``side_offset`` m to the left
  and right see the road as if the car were off-centre; their images are labelled with the
  expert's command minus (left camera) or plus (right) ``correction``, steering back;
* **horizontal flips**: a mirrored image with the negated command (the tracks turn left and
  right equally often, and now so does the data);
* **down-sampling of straight driving**: keep only a fraction ``straight_keep`` of the
  samples whose |command| < ``straight_threshold``, so that the rare turns weigh more.

Its flaw is *compounding errors* (Ross and Bagnell 2010): the learner only ever saw the
expert's states, so a small mistake takes it where it has no data, where it makes bigger
ones; the error grows quadratically with the horizon. **DAgger** (Ross, Gordon and Bagnell,
*A Reduction of Imitation Learning and Structured Prediction to No-Regret Online Learning*,
AISTATS 2011, Algorithm 3.1) fixes that: let the learner drive, have the expert label the
states *the learner* visits, aggregate them with all earlier data, retrain; repeat.

Shapes: images uint8 (M, H, W) (the centre camera) or (M, C, H, W) with side cameras
(left, centre, right); commands float32 (M,) in [-1, 1], positive left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tqdm.auto import tqdm

from coursekit.driving.agents.common import (
    Observer,
    Policy,
    Stopwatch,
    check_positive,
    finish_training,
    gradient_step,
    torch_threads,
)
from coursekit.driving.agents.networks import PilotNet
from coursekit.driving.expert import ExpertDriver, expert_steering
from coursekit.driving.sim import DrivingSim
from coursekit.driving.tracks import training_tracks

__all__ = ["Demonstrations", "aggregate", "cloning_loss", "cloning_step",
           "collect_demonstrations", "dagger",
           "learner_rollouts", "make_dataset", "train_cloning"]


@dataclass
class Demonstrations:
    """Recorded driving: ``images`` uint8 (M, H, W) or (M, 3, H, W) (left, centre, right
    cameras ``side_offset`` m apart), the expert's ``labels`` float32 (M,), and the camera
    options they were taken with."""

    images: np.ndarray
    labels: np.ndarray
    camera: dict
    side_offset: float | None = None

    def __len__(self):
        return len(self.labels)


def _drive(driver, labeler, tracks, steps, n_cars, observer, seed, progress=False,
           desc="driving"):
    """Drive ``n_cars`` cars for ``steps`` steps (resetting the cars that leave the road or
    finish) and record the observations and the labeler's commands of every visited state.
    Returns (observations (steps * n_cars, ...), labels, distances of the finished episodes).
    """
    rng = np.random.default_rng(seed)
    sim = DrivingSim(tracks, n_cars=n_cars, max_steps=1000)
    sim.reset(seed=rng)
    obs, labels, episodes = [], [], []
    for _ in tqdm(range(steps), desc=desc, disable=not progress):
        obs.append(observer.observe(sim))
        labels.append(np.asarray(labeler(sim), dtype=np.float32))
        sim.step(driver(sim, obs[-1]))
        if sim.done.any():
            episodes.extend(sim.distance[sim.done].tolist())
            sim.reset(seed=rng, cars=sim.done)
    return np.concatenate(obs), np.concatenate(labels), episodes


def collect_demonstrations(tracks=None, steps: int = 500, n_cars: int = 16, noise: float = 0.1,
                           swerve_prob: float = 0.01, side_offset: float | None = 1.0,
                           camera: dict | None = None, seed: int = 0,
                           progress: bool = False) -> Demonstrations:
    """The expert drives ``n_cars`` cars for ``steps`` steps on ``tracks`` (default: the 16
    training tracks), with Gaussian ``noise`` and swerves (``ExpertDriver``), so the data
    shows recoveries; every visited state is labelled with the *clean* expert command.
    ``noise=0, swerve_prob=0`` records the perfect expert only. side_offset: None, or also
    record side cameras this many metres left and right. camera: Camera options."""
    check_positive(steps=steps, n_cars=n_cars)
    tracks = training_tracks(16) if tracks is None else tracks
    camera = dict(camera or {})
    spec = {"mode": "camera", **camera}
    if side_offset is not None:
        spec["offsets"] = (float(side_offset), 0.0, -float(side_offset))
    expert = ExpertDriver(noise=noise, swerve_prob=swerve_prob, seed=seed)
    images, labels, _ = _drive(lambda sim, obs: expert(sim), expert_steering, tracks, steps,
                               n_cars, Observer(spec), seed, progress, "demonstrations")
    return Demonstrations(images, labels, camera, side_offset)


def make_dataset(demos: Demonstrations, side_cameras: bool = True, correction: float = 0.25,
                 flip: bool = True, straight_keep: float = 1.0,
                 straight_threshold: float = 0.05, seed: int = 0):
    """Training pairs (images uint8 (M', H, W), commands float32 (M',)) from demonstrations,
    with PilotNet's tricks (see the module docstring)."""
    if not 0 <= straight_keep <= 1:
        raise ValueError(f"straight_keep must be a fraction in [0, 1], got {straight_keep!r}")
    images, labels = demos.images, demos.labels
    if images.ndim == 4:  # (M, 3, H, W): left, centre, right
        if side_cameras:
            images = np.concatenate([images[:, 0], images[:, 1], images[:, 2]])
            labels = np.concatenate([labels - correction, labels, labels + correction])
        else:
            images = images[:, 1]
    elif side_cameras:
        raise ValueError("these demonstrations have no side cameras (recorded with "
                         "side_offset=None): use side_cameras=False")
    labels = np.clip(labels, -1, 1)
    if straight_keep < 1:
        rng = np.random.default_rng(seed)
        keep = (np.abs(labels) >= straight_threshold) | (rng.random(len(labels)) < straight_keep)
        images, labels = images[keep], labels[keep]
    if flip:
        images = np.concatenate([images, images[:, :, ::-1]])
        labels = np.concatenate([labels, -labels])
    return np.ascontiguousarray(images), labels.astype(np.float32)


def aggregate(dataset, new):
    """DAgger's aggregation: all earlier pairs plus the new ones, (images, commands)."""
    (x, y), (x_new, y_new) = dataset, new
    if x.shape[1:] != x_new.shape[1:]:
        raise ValueError(f"new images of shape {x_new.shape[1:]} do not match {x.shape[1:]}")
    if len(x) != len(y) or len(x_new) != len(y_new):
        raise ValueError("each part needs as many commands as images")
    return np.concatenate([x, x_new]), np.concatenate([y, y_new]).astype(np.float32)


def cloning_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared error between predicted (B,) and expert (B,) commands."""
    return ((predicted - target) ** 2).mean()


def cloning_step(net, optimiser, images: torch.Tensor, commands: torch.Tensor) -> float:
    """One step of behavioural cloning: the mean squared error between the network's
    commands ``net(images)[:, 0]`` (B,) and the expert's ``commands`` (B,), its gradient
    (from zero: ``optimiser.zero_grad()`` first) and one ``optimiser`` step. Returns the
    loss before the step, a float."""
    return gradient_step(optimiser, cloning_loss(net(images)[:, 0], commands))


def train_cloning(images, labels, policy: Policy | None = None, epochs: int = 5,
                  batch_size: int = 128, lr: float = 1e-3, seed: int = 0,
                  camera: dict | None = None, progress: bool = False,
                  checkpoint=None, step=cloning_step) -> Policy:
    """Fit a PilotNet (new, or ``policy``'s, continued) to (images, commands) by least
    squares with Adam: ``epochs`` passes in random order, one ``step(net, optimiser, images,
    commands)`` (:func:`cloning_step`, or yours) per batch. Returns the Policy ("linear"
    head); its record holds the loss of every epoch."""
    check_positive(epochs=epochs, batch_size=batch_size, lr=lr)
    x, y = torch.as_tensor(images), torch.as_tensor(labels, dtype=torch.float32)
    if x.ndim != 3 or len(x) != len(y) or len(x) == 0:
        raise ValueError(f"expected images (M, H, W) and M commands, got shapes "
                         f"{tuple(x.shape)} and {tuple(y.shape)}")
    torch.manual_seed(seed)
    if policy is None:
        net = PilotNet(height=x.shape[1], width=x.shape[2])
        policy = Policy(net, "linear", {"mode": "camera", **(camera or {})},
                        record={"epoch": [], "loss": [], "seconds": 0.0})
    optimiser = torch.optim.Adam(policy.net.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    clock, record = Stopwatch(), policy.record
    with torch_threads(1):
        for _ in tqdm(range(epochs), desc="cloning", disable=not progress):
            order, total = torch.randperm(len(x), generator=generator), 0.0
            for batch in order.split(batch_size):
                # ALGO LOGIC: one least-squares step on a batch of (image, expert command)
                total += float(step(policy.net, optimiser, x[batch], y[batch])) * len(batch)
            record["epoch"].append(len(record["epoch"]) + 1)
            record["loss"].append(total / len(x))
    record["seconds"] = record.get("seconds", 0.0) + clock()
    return finish_training(policy, checkpoint)


def learner_rollouts(policy: Policy, tracks=None, steps: int = 200, n_cars: int = 16,
                     beta: float = 0.0, seed: int = 0):
    """DAgger's data: the learner drives (each car, each step, the expert instead with
    probability ``beta``) and the expert labels every visited state. Returns (images, expert
    commands, distances of the learner's finished episodes)."""
    if not 0 <= beta <= 1:
        raise ValueError(f"beta must be a probability in [0, 1], got {beta!r}")
    rng = np.random.default_rng([seed, 1])

    def mixed(sim, obs):
        learner = policy(obs)
        return np.where(rng.random(sim.n_cars) < beta, expert_steering(sim), learner)

    tracks = training_tracks(16) if tracks is None else tracks
    with torch_threads(1):
        return _drive(mixed, expert_steering, tracks, steps, n_cars,
                      Observer(policy.observation), seed)


def dagger(dataset, iterations: int = 4, tracks=None, steps: int = 200, n_cars: int = 16,
           beta0: float = 0.5, epochs: int = 3, first_epochs: int = 5, batch_size: int = 128,
           lr: float = 1e-3, seed: int = 0, policy: Policy | None = None,
           progress: bool = False, checkpoint=None, step=cloning_step) -> Policy:
    """DAgger (Ross et al. 2011): train on ``dataset`` (images, commands) (unless ``policy``
    is given, already trained on it), then ``iterations`` times: the learner drives ``n_cars``
    cars ``steps`` steps (expert mixed in with probability beta0 ** i at iteration i = 1, 2,
    ...), the expert labels them, aggregate, retrain ``epochs`` epochs. The record gains per
    iteration the data size and the learner's mean episode distance while collecting.
    step: the cloning step (:func:`cloning_step`, or yours)."""
    check_positive(iterations=iterations)
    data = dataset
    if policy is None:
        policy = train_cloning(*data, epochs=first_epochs, batch_size=batch_size, lr=lr,
                               seed=seed, step=step)
    record = policy.record
    for key in ("iteration", "samples", "learner_distance"):
        record.setdefault(key, [])
    for i in tqdm(range(1, iterations + 1), desc="DAgger", disable=not progress):
        clock = Stopwatch()
        images, labels, episodes = learner_rollouts(policy, tracks, steps, n_cars,
                                                    beta0 ** i, seed=seed + i)
        data = aggregate(data, (images, labels))
        record["seconds"] += clock()
        policy = train_cloning(*data, policy=policy, epochs=epochs, batch_size=batch_size,
                               lr=lr, seed=seed + i, step=step)
        record["iteration"].append(i)
        record["samples"].append(len(data[1]))
        record["learner_distance"].append(float(np.mean(episodes)) if episodes else
                                          float(steps * 0.5))
    return finish_training(policy, checkpoint)
