"""Driving: a fast 2-D car-on-a-track simulator with a front camera, for end-to-end learning.

From the pixels of a front camera to a steering command, as NVIDIA's PilotNet, the Udacity
simulator's student projects and MIT 6.S191's VISTA lab do, but in plain numpy on a laptop CPU:
thousands of steps a second for one car, far more for a batch, so that imitation and
reinforcement learning train in minutes.

Modules (read in this order)
----------------------------
``tracks``  closed tracks: random loops from a seed, training / held-out sets, named tracks
``car``     the kinematic bicycle model at a constant speed (``CarParams``)
``ground``  each track painted once onto a grid; many tracks in one atlas (``TrackSet``)
``sim``     N cars stepped together (``DrivingSim``): reward, termination, localisation
``camera``  observations: ``camera``, ``topdown``, ``rays``, ``state``
``expert``  pure pursuit (``expert_steering``, ``ExpertDriver`` with noise and swerves)
``metrics`` distance, laps, mean |lateral offset|, steering smoothness
``evaluate`` a driver on a set of tracks, one car each: its metrics
``env``     Gymnasium envs (``DrivingEnv``, ``VectorDrivingEnv``; id "coursekit/Driving-v0")
``render``  matplotlib views, animation, notebook player, GIF
``manual``  driving by hand in a notebook to record a demonstration

Quick start::

    from coursekit.driving import DrivingEnv, expert_steering
    env = DrivingEnv("camera", seed=0)
    obs, info = env.reset()                  # obs: uint8 (32, 64)
    obs, reward, terminated, truncated, info = env.step(expert_steering(env))
"""

from coursekit.driving.camera import OBSERVATIONS, Camera, Rays, StateObs, TopDown, make_observation
from coursekit.driving.car import CarParams
from coursekit.driving.env import ENV_ID, DrivingEnv, VectorDrivingEnv
from coursekit.driving.evaluate import evaluate
from coursekit.driving.expert import ExpertDriver, expert_steering
from coursekit.driving.metrics import DrivingMetrics
from coursekit.driving.sim import DrivingSim
from coursekit.driving.tracks import (
    NAMED_TRACKS,
    Track,
    get_track,
    heldout_tracks,
    make_track,
    named_track,
    training_tracks,
)

__all__ = [
    "ENV_ID",
    "NAMED_TRACKS",
    "OBSERVATIONS",
    "Camera",
    "CarParams",
    "DrivingEnv",
    "DrivingMetrics",
    "DrivingSim",
    "ExpertDriver",
    "Rays",
    "StateObs",
    "TopDown",
    "Track",
    "VectorDrivingEnv",
    "evaluate",
    "expert_steering",
    "get_track",
    "heldout_tracks",
    "make_observation",
    "make_track",
    "named_track",
    "training_tracks",
]
