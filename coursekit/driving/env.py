"""Gymnasium environments: one car (``DrivingEnv``), or many cars in lock-step
(``VectorDrivingEnv``); the class docstrings say what they observe, reward and end.

Registered (``coursekit.envs``): ``gymnasium.make("coursekit/Driving-v0", observation="rays")``,
``gymnasium.make_vec("coursekit/Driving-v0", num_envs=8)``, and ``coursekit/DrivingImage-v0``,
the camera as a (64, 128, 1) image for CNN libraries such as Stable-Baselines3.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from coursekit.driving.camera import Camera, make_observation
from coursekit.driving.car import CarParams
from coursekit.driving.ground import TrackSet
from coursekit.driving.sim import DrivingSim
from coursekit.driving.tracks import get_track, heldout_tracks, training_tracks
from coursekit.envs import check_autoreset_mode, final_obs_info, register_envs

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


class _Image:
    """The camera as image libraries take it: uint8 (H, W, C), channel last (Gymnasium's and
    SB3's convention for images), C = 1, or one channel per camera with ``offsets``."""

    def __init__(self, camera: Camera):
        self.camera = camera
        self.space = spaces.Box(0, 255, (camera.height, camera.width, camera.n_cameras),
                                dtype=np.uint8)

    def observe(self, sim) -> np.ndarray:
        images = self.camera.observe(sim)  # (N, H, W) or (N, n_cameras, H, W)
        return images[..., None] if self.camera.offsets is None else np.moveaxis(images, 1, -1)


def _observer(observation, speed_control, options):
    if isinstance(observation, str):
        if observation == "image":
            return _Image(make_observation("camera", **options))
        return make_observation(observation, speed=speed_control, **options)
    if options:
        raise ValueError("observation options are for a mode name, not an observation object")
    if not hasattr(observation, "observe") or not hasattr(observation, "space"):
        raise ValueError(f"observation must be 'camera', 'image', 'topdown', 'rays', 'state' "
                         f"or an observation object, got {observation!r}")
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
    """One car on a track, seen through the chosen observation.

    ## Description
    A kinematic bicycle-model car (``car.py``) at a constant 10 m/s by default, on one of a
    set of closed tracks painted on the ground (``tracks.py``, ``ground.py``), stepped every
    dt = 0.05 s. The task of end-to-end driving (PilotNet): steer from what the car sees.
    ``gymnasium.make("coursekit/Driving-v0")``; ``coursekit/DrivingImage-v0`` is the same env
    with ``observation="image", height=64, width=128``.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: the steering command (positive turns left, see ``car.py``);
    with ``speed_control=True`` ``Box(-1, 1, (2,), float32)``: [steering, throttle]. Commands
    outside [-1, 1] are clipped; an action of the wrong shape or with NaN raises a ValueError.

    ## Observation Space
    ``observation`` (see ``camera.py``):

    * ``"camera"``: ``Box(0, 255, (32, 64), uint8)``, a grayscale front camera, row 0 at the
      top; ``height``, ``width``, ``fov``, ``pitch``, ``offsets=(1, 0, -1)`` (three cameras:
      (3, H, W)) as keyword options;
    * ``"image"``: the camera as image libraries take it, ``Box(0, 255, (H, W, C), uint8)``,
      channel last (C = 1, or the cameras with ``offsets``);
    * ``"topdown"``: ``Box(0, 255, (32, 32), uint8)``, an ego-centred view from above;
    * ``"rays"``: ``Box(0, 30, (11,), float32)``, distances to the road's edge in m;
    * ``"state"``: ``float32`` [lateral offset, heading error, curvature at 0, 5, 10, 20 m
      ahead] (+ speed with speed control);
    * or an observation object (``Camera(...)``, anything with ``.space`` and ``.observe``).

    ## Rewards
    The progress along the centre line this step, in metres (0.5 m a step when driving well
    at 10 m/s; negative when driving backwards).

    ## Starting State
    ``start="random"`` (default): a random track of the set, a random point on it, slightly
    off the centre line and off its heading; ``"line"``: on the start line.

    ## Episode End
    Terminated when the car leaves the road. Truncated after ``max_steps`` steps (default
    1000, 50 s), or ``max_laps`` laps when set. ``info``: ``distance`` (m along the track this
    episode), ``lateral`` (m), ``laps``; at the end also ``metrics``
    (``DrivingMetrics.summary()``).

    ## Arguments
    ``observation``, its options as keyword arguments (above); ``tracks``: "train" (default,
    ``training_tracks(n_tracks)``, 16 tracks), "heldout", or a list of tracks / names / seeds,
    one picked at random every episode; ``track``: always that one; ``seed``: used by the first
    ``reset()`` without a seed (``reset(seed=s)`` seeds the episode's track and start: same
    seed, same episode); ``max_steps``, ``max_laps``; ``speed_control``; ``start``;
    ``params``: ``CarParams``; ``render_mode``: None or ``"rgb_array"`` (the track from above
    with the car and its trail, next to the camera image). ``env.sim`` is the one-car
    ``DrivingSim`` (the expert's input: ``expert_steering(env)``)::

        gymnasium.make("coursekit/Driving-v0", observation="rays", tracks="heldout")

    ## Version History
    * v0: the first version; ``coursekit/DrivingImage-v0`` added with the "image" observation.
    """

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
    """``num_envs`` cars in one ``DrivingSim``, each on its own random track of the set: one
    step is a few numpy calls for all cars.

    Spaces, rewards, starts and episode ends are ``DrivingEnv``'s, batched; the arguments are
    ``DrivingEnv``'s (no render mode) and ``autoreset_mode``. Actions: (num_envs, 1) or
    (num_envs,) steering commands, (num_envs, 2) with speed control. ``autoreset_mode``:

    * ``AutoresetMode.NEXT_STEP`` (default, Gymnasium's): the step after a car's episode ended
      resets that car, ignoring its action, and returns its first observation with reward 0
      and terminated = truncated = False. Until then ``env.sim.metrics()`` still holds the
      finished episode's metrics.
    * ``AutoresetMode.SAME_STEP``: the step that ends a car's episode already returns its new
      first observation, the last one in ``info["final_obs"]`` (what Stable-Baselines3
      expects, see ``coursekit.sb3``).
    """

    metadata: ClassVar[dict] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, observation="camera", track=None, tracks="train",
                 n_tracks: int = 16, seed: int | None = None, max_steps: int = 1000,
                 max_laps: float | None = None, speed_control: bool = False,
                 start: str = "random", params: CarParams | None = None,
                 autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP,
                 **observation_options):
        self.metadata = {**self.metadata, "autoreset_mode": check_autoreset_mode(autoreset_mode)}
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
        done = terminated | truncated
        obs, info = self.observer.observe(sim), {}
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            if done.any():
                info = final_obs_info(obs, done)
                self._restart(np.flatnonzero(done))
                obs = self.observer.observe(sim)
        else:
            self._autoreset = done
        return obs, reward, terminated, truncated, info


def register() -> None:
    """Register the coursekit envs with Gymnasium (done by ``import coursekit``; idempotent)."""
    register_envs()
