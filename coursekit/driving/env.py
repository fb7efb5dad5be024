"""Gymnasium environments: one car (``DrivingEnv``), or many cars in lock-step
(``VectorDrivingEnv``).

``DrivingEnv(observation="camera", seed=0)``

* action: ``Box(-1, 1, (1,), float32)``, the steering command (positive turns left, see
  ``car.py``); with ``speed_control=True``, ``Box(-1, 1, (2,))``: [steering, throttle].
  Commands outside [-1, 1] are clipped; an action of the wrong shape or with NaN raises a
  ValueError.
* observation: ``"camera"`` (uint8 (32, 64) by default), ``"topdown"``, ``"rays"`` or
  ``"state"`` (see ``camera.py``; options such as ``height=64, width=128`` or
  ``offsets=(1, 0, -1)`` go to the observation), or an observation object (``Camera(...)``).
* reward: progress along the centre line this step, in metres (0.5 m a step when driving
  well at the default 10 m/s and dt = 0.05 s).
* terminated: the car left the road. truncated: ``max_steps`` steps (default 1000, 50 s), or
  ``max_laps`` laps when set.
* tracks: every episode picks one of ``tracks`` at random: "train" (default:
  ``training_tracks(n_tracks)``, 16 of them), "heldout", a list of tracks / names / seeds, or
  ``track=...`` for always the same one. ``start="random"`` starts at a random point of the
  track slightly off the centre line, ``"line"`` on the start line.
* seeding: ``reset(seed=s)`` seeds the episode (track, start); the constructor's ``seed`` is
  used by the first ``reset()`` without a seed. Same seed, same episode.
* info: ``distance`` (m driven along the track in this episode), ``lateral`` (m), ``laps``;
  at the end of an episode also ``metrics`` (``DrivingMetrics.summary()``).
* ``render_mode="rgb_array"``: the track from above with the car and its trail next to the
  camera image (``render.frame_image``), an RGB uint8 array.
* ``env.sim`` is the underlying one-car ``DrivingSim`` (its state is the expert's input:
  ``expert_steering(env)``).

``VectorDrivingEnv(num_envs, observation="camera", seed=0)`` is a Gymnasium ``VectorEnv`` of
``num_envs`` cars in one ``DrivingSim`` (each on its own random track of the set): one step is
a few numpy calls for all cars. Actions: (num_envs, 1) or (num_envs,) steering commands (or
(num_envs, 2) with speed control). It **autoresets in "next step" mode** (Gymnasium 1.x's
default, ``AutoresetMode.NEXT_STEP``): the step after a car's episode ended resets that car,
ignoring its action, and returns its first observation with reward 0 and terminated =
truncated = False. Until then ``env.sim.metrics()`` still holds the finished episode's metrics.

Both are registered: ``gymnasium.make("coursekit/Driving-v0", observation="rays")`` and
``gymnasium.make_vec("coursekit/Driving-v0", num_envs=8)``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from coursekit.driving.camera import make_observation
from coursekit.driving.car import CarParams
from coursekit.driving.ground import TrackSet
from coursekit.driving.sim import DrivingSim
from coursekit.driving.tracks import get_track, heldout_tracks, training_tracks

__all__ = ["ENV_ID", "DrivingEnv", "VectorDrivingEnv", "register"]

ENV_ID = "coursekit/Driving-v0"


def _track_set(tracks, track, n_tracks) -> TrackSet:
    if track is not None:
        if not (isinstance(tracks, str) and tracks == "train"):
            raise ValueError("give either track= (one track) or tracks= (a set), not both")
        return TrackSet([get_track(track)])
    if isinstance(tracks, str):
        if tracks == "train":
            return TrackSet(training_tracks(n_tracks))
        if tracks == "heldout":
            return TrackSet(heldout_tracks(n_tracks))
        raise ValueError(f"tracks must be 'train', 'heldout' or a list of tracks, got "
                         f"{tracks!r} (for one track use track={tracks!r})")
    if isinstance(tracks, TrackSet):
        return tracks
    return TrackSet([get_track(t) for t in tracks])


def _observer(observation, speed_control, options):
    if isinstance(observation, str):
        return make_observation(observation, speed=speed_control, **options)
    if options:
        raise ValueError("observation options are for a mode name, not an observation object")
    if not hasattr(observation, "observe") or not hasattr(observation, "space"):
        raise ValueError(f"observation must be 'camera', 'topdown', 'rays', 'state' or an "
                         f"observation object, got {observation!r}")
    return observation


def _action_space(speed_control):
    return spaces.Box(-1.0, 1.0, shape=(2 if speed_control else 1,), dtype=np.float32)


def _split_actions(sim, actions, n_cars):
    """Steering (and throttle) arrays of length n_cars from an action batch (n_cars, k)."""
    k = 2 if sim.speed_control else 1
    a = np.asarray(actions, dtype=np.float64)
    if n_cars == 1 and a.shape == (k,):  # one env's action
        a = a.reshape(1, k)
    if a.shape == (n_cars, k):
        return (a[:, 0], a[:, 1]) if k == 2 else (a[:, 0], None)
    if k == 1 and a.shape == (n_cars,):
        return a, None
    if k == 1 and n_cars == 1 and a.ndim == 0:
        return a.reshape(1), None
    what = "[steering, throttle]" if k == 2 else "a steering command"
    raise ValueError(f"action must have shape {(k,) if n_cars == 1 else (n_cars, k)} "
                     f"({what} in [-1, 1]{'' if n_cars == 1 else ' per car'}), got shape "
                     f"{a.shape}")


class DrivingEnv(gym.Env):
    """One car on a track, seen through the chosen observation (see the module docstring)."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, observation="camera", track=None, tracks="train", n_tracks: int = 16,
                 seed: int | None = None, max_steps: int = 1000, max_laps: float | None = None,
                 speed_control: bool = False, start: str = "random",
                 params: CarParams | None = None, render_mode: str | None = None,
                 **observation_options):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if start not in ("random", "line"):
            raise ValueError(f"start must be 'random' or 'line', got {start!r}")
        self.sim = DrivingSim(_track_set(tracks, track, n_tracks), n_cars=1, params=params,
                              max_steps=max_steps, max_laps=max_laps,
                              speed_control=speed_control)
        self.observer = _observer(observation, speed_control, observation_options)
        self.observation_space = self.observer.space
        self.action_space = _action_space(speed_control)
        self.render_mode = render_mode
        self.start = start
        self._first_seed = seed
        self._trail: list[tuple[float, float]] = []

    def reset(self, *, seed=None, options=None):
        if seed is None and self._first_seed is not None:
            seed, self._first_seed = self._first_seed, None
        super().reset(seed=seed)
        sim = self.sim
        track = self.np_random.integers(len(sim.world))
        sim.reset(self.np_random, track=[track], start=self.start)
        self._trail = [(float(sim.x[0]), float(sim.y[0]))]
        return self.observer.observe(sim)[0], self._info(False)

    def step(self, action):
        sim = self.sim
        if sim.done[0]:
            raise RuntimeError("the episode is over: call reset() before step()")
        steering, throttle = _split_actions(sim, action, 1)
        reward, terminated, truncated = sim.step(steering, throttle)
        if self.render_mode is not None:
            self._trail.append((float(sim.x[0]), float(sim.y[0])))
        done = bool(terminated[0] or truncated[0])
        return (self.observer.observe(sim)[0], float(reward[0]), bool(terminated[0]),
                bool(truncated[0]), self._info(done))

    def _info(self, done: bool) -> dict:
        sim = self.sim
        distance = float(sim.distance[0])
        info = {"distance": distance, "lateral": float(sim.lateral[0]),
                "laps": max(int(distance // sim._length[0]), 0)}
        if done:
            info["metrics"] = sim.metrics().summary()
        return info

    @property
    def trail(self) -> np.ndarray:
        """(T, 2) positions of the car in this episode (recorded when render_mode is set)."""
        return np.array(self._trail).reshape(-1, 2)

    def render(self):
        """With ``render_mode="rgb_array"``: an RGB uint8 image of the track from above with
        the car and its trail, next to the camera image."""
        if self.render_mode != "rgb_array":
            return None
        from coursekit.driving.render import frame_image

        return frame_image(self.sim, trail=self.trail)


class VectorDrivingEnv(VectorEnv):
    """``num_envs`` cars stepped together (see the module docstring)."""

    metadata: ClassVar[dict] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, observation="camera", track=None, tracks="train",
                 n_tracks: int = 16, seed: int | None = None, max_steps: int = 1000,
                 max_laps: float | None = None, speed_control: bool = False,
                 start: str = "random", params: CarParams | None = None,
                 **observation_options):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if start not in ("random", "line"):
            raise ValueError(f"start must be 'random' or 'line', got {start!r}")
        self.num_envs = int(num_envs)
        self.sim = DrivingSim(_track_set(tracks, track, n_tracks), n_cars=self.num_envs,
                              params=params, max_steps=max_steps, max_laps=max_laps,
                              speed_control=speed_control)
        self.observer = _observer(observation, speed_control, observation_options)
        self.single_observation_space = self.observer.space
        self.single_action_space = _action_space(speed_control)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.start = start
        self._first_seed = seed
        self._np_random = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        if seed is None and self._first_seed is not None:
            seed, self._first_seed = self._first_seed, None
        if seed is not None or self._np_random is None:
            self._np_random, _ = gym.utils.seeding.np_random(seed)
        self._restart(np.arange(self.num_envs))
        self._autoreset[:] = False
        return self.observer.observe(self.sim), {}

    def _restart(self, cars):
        tracks = self._np_random.integers(len(self.sim.world), size=len(cars))
        self.sim.reset(self._np_random, cars=cars, track=tracks, start=self.start)

    def step(self, actions):
        sim = self.sim
        if self._np_random is None:
            raise RuntimeError("call reset() before step()")
        steering, throttle = _split_actions(sim, actions, self.num_envs)
        # Cars whose episode ended last step are done in the sim: they do not move now.
        reward, terminated, truncated = sim.step(steering, throttle)
        if self._autoreset.any():
            self._restart(np.flatnonzero(self._autoreset))
        self._autoreset = terminated | truncated
        return self.observer.observe(sim), reward, terminated, truncated, {}


def register() -> None:
    """Register ``coursekit/Driving-v0`` with Gymnasium (done on import; idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point="coursekit.driving.env:DrivingEnv",
                     vector_entry_point="coursekit.driving.env:VectorDrivingEnv")


register()
