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
from coursekit.envs import check_autoreset_mode, final_obs_info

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
    """One DeepTraffic road (MIT 6.S094); the agent drives the ego car.

    ## Description
    The original browser game, frame for frame (``coursekit.deeptraffic.sim``): a 7-lane road
    with 19 other cars; the ego decides every 30 frames (one second of the game) and is
    scored by its average speed in mph. ``gymnasium.make("coursekit/DeepTraffic-v0")``.

    ## Action Space
    ``Discrete(5)``: 0 no action, 1 accelerate, 2 decelerate, 3 lane change left, 4 lane
    change right (the game's safety system may refuse or slow a move, as in the original).

    ## Observation Space
    ``Box(-1, 1, (n_inputs,), float64)``, the original's learning input: the cut-out of
    ``2*lanes_side + 1`` lanes x ``patches_ahead + patches_behind`` patches around the ego, lane
    by lane (default 3 x 10 = 30 values); an empty patch is 1.0, a car's patch its speed/100,
    off the road 0 (a car rolling backwards, a quirk kept from the original, gives a tiny
    negative value, hence the low bound -1).

    ## Rewards
    The game's: ``(sum over the step's 30 frames of the ego's speed c*a in px per frame - 60)
    / 20``, so 0 at 40 mph and +1 per 2/3 mph above it (the last step of an episode can be
    shorter; the same formula on its frames). ``info["speeds_mph"]`` holds the ego's speed in
    every frame of the step.

    ## Starting State
    A fresh road as the original builds one: the ego in lane 3 at 80 mph, the other cars at
    random free cells with random speeds, from a run number and constructor draws taken from
    ``np_random`` (same seed, same road).

    ## Episode End
    Never terminated (DeepTraffic has no crashes). Truncated after ``frames`` frames (default
    2000, one evaluation run of the 2018 protocol: 67 decisions); that step's
    ``info["score"]`` is the run's score in mph.

    ## Arguments
    ``config``: a ``DeepTrafficConfig``, or its fields as keyword arguments ``lanes_side=1``,
    ``patches_ahead=10``, ``patches_behind=0``, ``other_agents=0`` (extra red cars, driven by
    ``other_policy``: an action, a batch policy or a trained net; default 0, no action);
    ``frames``: frames per episode (default 2000); ``render_mode``: None or ``"rgb_array"``
    (the road as the game draws it, (640, 192, 3) uint8; ``env.render_overlay``: None,
    "learning input", "safety system" or "full map")::

        gymnasium.make("coursekit/DeepTraffic-v0", lanes_side=2, patches_ahead=20)
        gymnasium.make_vec("coursekit/DeepTraffic-v0", num_envs=64)   # DeepTrafficVectorEnv

    ## Version History
    * v0: the first version.
    """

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
    """``num_envs`` DeepTraffic roads stepped together (one numpy call a frame for all roads);
    the agents drive the egos.

    Spaces, rewards, starting states and episode ends are those of ``DeepTrafficEnv``, batched:
    actions ``MultiDiscrete([5] * num_envs)``, observations (num_envs, n_inputs). All roads
    start and end together. ``autoreset_mode``: ``AutoresetMode.NEXT_STEP`` (default,
    Gymnasium's): the step after the end starts new roads, ignoring its actions, and returns
    their first observations with reward 0; ``AutoresetMode.SAME_STEP``: the last step
    already returns the new roads' first observations, the final ones in
    ``info["final_obs"]`` (what Stable-Baselines3 expects, see ``coursekit.sb3``). The other
    arguments are ``DeepTrafficEnv``'s.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, config: DeepTrafficConfig | None = None,
                 frames: int = 2000, other_policy=0,
                 autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP, **config_kwargs):
        self.metadata = {**self.metadata, "autoreset_mode": check_autoreset_mode(autoreset_mode)}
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
        obs = obs[:, 0].copy()
        if done:
            info["score"] = self._episodes.decisions.scores()
            self._needs_reset = True
            if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
                info.update(final_obs_info(obs, np.ones(n, dtype=bool)))
                obs, _ = self.reset()
        return obs, reward[:, 0].copy(), np.zeros(n, dtype=bool), np.full(n, done), info
