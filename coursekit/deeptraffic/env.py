"""Gymnasium environments for DeepTraffic: one road, or many roads as a vector env.

``DeepTrafficEnv`` drives the ego car of one road: ``Discrete(5)`` actions (0 no action,
1 accelerate, 2 decelerate, 3 left, 4 right), the learning input as a ``Box`` observation
(laid out and scaled as the original's: empty 1.0, a car's speed/100, off the road 0), one step
per decision (30 frames), the game's reward ``(sum of c*a over the 30 frames - 60)/20``.
Episodes are truncated after ``frames`` frames (default 2000, one evaluation run), never
terminated (DeepTraffic has no crashes). ``info["speeds_mph"]`` holds the ego's speed in every
frame of the step; the last step's info has ``info["score"]``, the run's score.
``render_mode="rgb_array"`` renders the road with ``coursekit.deeptraffic.render`` (set
``env.render_overlay`` to "learning input", "safety system" or "full map" for an overlay).

``DeepTrafficVectorEnv`` runs ``num_envs`` roads in one ``DecisionSim`` (all roads step in one
numpy call per frame). All roads start and end together; it autoresets on the step after the
end (Gymnasium's "next step" mode).

Extra red cars (``other_agents``) are driven by ``other_policy`` (a batch policy, default
"no action"): the agent here is the ego.

Seeding: ``reset(seed=s)`` seeds the env's ``np_random``; each episode draws the road's run
number (both Park-Miller streams, as the original seeds them) and its cars' constructor draws
from it, so the same seed gives the same trajectory.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from coursekit.deeptraffic.config import N_ACTIONS, DeepTrafficConfig
from coursekit.deeptraffic.decisions import DecisionSim
from coursekit.deeptraffic.policy import as_policy

__all__ = ["DeepTrafficEnv", "DeepTrafficVectorEnv"]

_MAX_RUN_SEED = 2**31 - 2


def _observation_space(config: DeepTrafficConfig) -> spaces.Box:
    # Values are in [0, 1]; a car driving backwards (gas decelerated just below 0, a quirk of
    # repeated a -= 0.02) would give a tiny negative value, hence the low bound -1.
    return spaces.Box(-1.0, 1.0, shape=(config.n_inputs,), dtype=np.float64)


class _Episodes:
    """What both envs share: a DecisionSim, its other agents' policy and the episode seeds."""

    def __init__(self, n_roads, config, frames, other_policy, config_kwargs):
        if config is None:
            config = DeepTrafficConfig(**config_kwargs)
        elif config_kwargs:
            raise TypeError("give either config or its fields as keyword arguments, not both")
        self.decisions = DecisionSim(n_roads, config, frames=frames, track_passed=True)
        self.other_policy = as_policy(other_policy)

    def begin(self, np_random) -> np.ndarray:
        n = self.decisions.n_roads
        seeds = np_random.integers(1, _MAX_RUN_SEED, size=n)
        draw_seed = int(np_random.integers(0, 2**63 - 1))
        return self.decisions.reset(seeds, draw_seed)

    def advance(self, ego_actions):
        obs = self.decisions.observe()
        actions = np.empty((self.decisions.n_roads, self.decisions.n_agents), dtype=np.int64)
        actions[:, 0] = ego_actions
        for agent in range(1, self.decisions.n_agents):
            actions[:, agent] = self.other_policy(obs[:, agent])
        return self.decisions.step(actions)


class DeepTrafficEnv(gym.Env):
    """One DeepTraffic road; the agent drives the ego car (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, config: DeepTrafficConfig | None = None, frames: int = 2000,
                 other_policy=0, render_mode: str | None = None, **config_kwargs):
        self._episodes = _Episodes(1, config, frames, other_policy, config_kwargs)
        self.config = self._episodes.decisions.config
        self.observation_space = _observation_space(self.config)
        self.action_space = spaces.Discrete(N_ACTIONS)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.render_overlay = None  # None, "learning input", "safety system" or "full map"

    @property
    def simulation(self):
        """The underlying one-road ``Simulation`` (positions, speeds, map)."""
        return self._episodes.decisions.sim

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs = self._episodes.begin(self.np_random)
        return obs[0, 0].copy(), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer 0..4 (0 no action, 1 accelerate, "
                             f"2 decelerate, 3 left, 4 right), got {action!r}")
        obs, reward, speeds, done = self._episodes.advance(np.array([int(action)]))
        info = {"speeds_mph": speeds[0, 0]}
        if done:
            info["score"] = float(self._episodes.decisions.scores()[0])
        return obs[0, 0].copy(), float(reward[0, 0]), False, done, info

    def render(self):
        """With ``render_mode="rgb_array"``: the road as an RGB uint8 array (640, 192, 3), see
        ``coursekit.deeptraffic.render`` (overlay: ``self.render_overlay``, default None)."""
        if self.render_mode != "rgb_array":
            return None
        from coursekit.deeptraffic.render import frame_image

        return frame_image(self.simulation, overlay=self.render_overlay)


class DeepTrafficVectorEnv(VectorEnv):
    """``num_envs`` DeepTraffic roads stepped together; the agents drive the egos."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, config: DeepTrafficConfig | None = None,
                 frames: int = 2000, other_policy=0, **config_kwargs):
        self._episodes = _Episodes(num_envs, config, frames, other_policy, config_kwargs)
        self.config = self._episodes.decisions.config
        self.num_envs = self._episodes.decisions.n_roads
        self.single_observation_space = _observation_space(self.config)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._needs_reset = True
        self._np_random = None

    def reset(self, *, seed=None, options=None):
        if seed is not None or self._np_random is None:
            self._np_random, _ = gym.utils.seeding.np_random(seed)
        obs = self._episodes.begin(self._np_random)
        self._needs_reset = False
        return obs[:, 0].copy(), {}

    def step(self, actions):
        n = self.num_envs
        if self._needs_reset:  # the step after the end: start new episodes, actions ignored
            obs, _ = self.reset()
            zeros = np.zeros(n, dtype=bool)
            return obs, np.zeros(n), zeros, zeros.copy(), {}
        actions = np.asarray(actions)
        if actions.shape != (n,) or not np.all((actions >= 0) & (actions < N_ACTIONS)):
            raise ValueError(f"actions must be {n} integers 0..4, got {actions!r}")
        obs, reward, speeds, done = self._episodes.advance(actions.astype(np.int64))
        info = {"speeds_mph": speeds[:, 0]}
        if done:
            info["score"] = self._episodes.decisions.scores()
            self._needs_reset = True
        return (obs[:, 0].copy(), reward[:, 0].copy(), np.zeros(n, dtype=bool),
                np.full(n, done), info)
