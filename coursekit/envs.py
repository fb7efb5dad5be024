"""Every coursekit environment, registered with Gymnasium when ``coursekit`` is imported.

==============================  ==========================================  =================
id                              what                                        episode end
==============================  ==========================================  =================
``coursekit/GridWorld-v0``      a grid world MDP (default: AIMA's 4x3       terminal, or 100
                                robot in a room), ``Discrete`` states       steps
``coursekit/DeepTraffic-v0``    one DeepTraffic road, the ego car's         2000 frames
                                learning input (vector: many roads)         (67 decisions)
``coursekit/Driving-v0``        a car on a track, uint8 (32, 64) camera     off the road, or
                                by default (vector: many cars)              1000 steps
``coursekit/DrivingImage-v0``   the same with a camera image for CNN        as Driving-v0
                                libraries: uint8 (64, 128, 1), channel
                                last (SB3's ``CnnPolicy`` takes it as is)
==============================  ==========================================  =================

``gymnasium.make(id, **kwargs)`` makes one env, ``gymnasium.make_vec(id, num_envs=64)`` the
fast vector env where there is one (every road or car in one numpy simulation); the class
docstrings say what every argument does. ``coursekit.sb3.SB3VecEnv`` hands a vector env to
Stable-Baselines3.
"""

from __future__ import annotations

import numpy as np
from gymnasium.envs.registration import register, registry
from gymnasium.vector import AutoresetMode

__all__ = ["ENV_IDS", "check_autoreset_mode", "final_obs_info", "register_envs"]

# id -> registration; the entry points are strings, so registering imports no simulator.
_ENVS = {
    "coursekit/GridWorld-v0": {
        "entry_point": "coursekit.gridworld:GridWorldEnv", "max_episode_steps": 100},
    "coursekit/DeepTraffic-v0": {
        "entry_point": "coursekit.deeptraffic.env:DeepTrafficEnv",
        "vector_entry_point": "coursekit.deeptraffic.env:DeepTrafficVectorEnv"},
    "coursekit/Driving-v0": {
        "entry_point": "coursekit.driving.env:DrivingEnv",
        "vector_entry_point": "coursekit.driving.env:VectorDrivingEnv"},
    "coursekit/DrivingImage-v0": {
        "entry_point": "coursekit.driving.env:DrivingEnv",
        "vector_entry_point": "coursekit.driving.env:VectorDrivingEnv",
        "kwargs": {"observation": "image", "height": 64, "width": 128}},
}
ENV_IDS = tuple(_ENVS)


def register_envs() -> None:
    """Register every coursekit env with Gymnasium (idempotent; run by ``import coursekit``).

    Also the ``gymnasium.envs`` entry point of the package, for Gymnasium versions that load
    plugins."""
    for env_id, spec in _ENVS.items():
        if env_id not in registry:
            register(id=env_id, **spec)


# The vector envs' two autoreset modes, shared by DeepTrafficVectorEnv and VectorDrivingEnv.
def check_autoreset_mode(mode) -> AutoresetMode:
    """``mode`` as an ``AutoresetMode``: NEXT_STEP or SAME_STEP (else a ValueError)."""
    if mode in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, "NextStep", "SameStep"):
        return AutoresetMode(mode)
    raise ValueError(f"autoreset_mode must be AutoresetMode.NEXT_STEP or "
                     f"AutoresetMode.SAME_STEP, got {mode!r}")


def final_obs_info(obs: np.ndarray, done: np.ndarray) -> dict:
    """The info entries of a same-step autoreset (Gymnasium's layout): ``final_obs``, an
    object array holding the last observation of every sub-env whose episode ended (None for
    the others), and its mask ``_final_obs``."""
    final = np.full(len(done), None, dtype=object)
    for i in np.flatnonzero(done):
        final[i] = obs[i].copy()
    return {"final_obs": final, "_final_obs": np.asarray(done, dtype=bool).copy()}
