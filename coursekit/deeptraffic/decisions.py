"""The decision-level API for learners: observe, act, 30 frames later observe again.

``DecisionSim`` wraps a ``Simulation`` of many roads. A decision point is the middle of a frame
G with G mod 30 == 0, where the original hands the ego's learning input and reward to the
brain. ``observe`` returns the learning inputs of every red car (the ego and the other agents)
on every road there; ``step(actions)`` applies one action per agent, runs to the next decision
point (30 frames later, or the end of the episode) and returns the game's reward and the
per-frame speeds.

Conventions
-----------
* Shapes: inputs (n_roads, n_agents, n_inputs), actions and rewards (n_roads, n_agents),
  speeds (n_roads, n_agents, frames) in mph. Agent 0 is the ego.
* Reward: the original's ``(sum of c*a over the frames since the last decision - 60) / 20``
  (0.075 * average mph - 3). The other agents get the same formula for their own speed. The
  last step of an episode can be shorter than 30 frames; its reward is the same formula on the
  average speed of its frames, ``0.075 * mph - 3``.
* Difference from the original, documented: here every agent decides on the ego's decision
  frames (the original's extra red car i decides on frames G mod 30 == 3i, which
  ``evaluate`` keeps). The original also leaks one agent's action to the others and keeps its
  cloned brains random; neither is copied. With other_agents = 0 this is exactly the game.
* Episodes: ``frames`` per episode (default 2000, one evaluation run); every road starts and
  ends together. ``reset(seeds)`` seeds road i's streams with seeds[i]; its constructor draws
  come from ``numpy.random.default_rng(draw_seed)``.
"""

from __future__ import annotations

import numpy as np

from coursekit.deeptraffic.config import (
    FRAMES_PER_DECISION,
    LOAD_DRAWS,
    DeepTrafficConfig,
    check_actions,
)
from coursekit.deeptraffic.sim import Simulation

__all__ = ["DecisionSim"]


class DecisionSim:
    """Many roads, every red car an agent, one call per decision (30 frames)."""

    def __init__(self, n_roads: int = 1, config: DeepTrafficConfig | None = None,
                 frames: int = 2000, track_passed: bool = False):
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise ValueError(f"frames must be a positive integer, got {frames!r}")
        self.sim = Simulation(n_roads, config, track_passed=track_passed)
        self.config = self.sim.config
        self.n_roads, self.n_agents = self.sim.n_roads, self.sim.n_red
        self.frames = int(frames)
        self._obs = None
        self.done = True

    def reset(self, seeds, draw_seed=None) -> np.ndarray:
        """Start an episode on every road; returns the first observation."""
        seeds = np.broadcast_to(np.asarray(seeds), (self.n_roads,))
        draws = np.random.default_rng(draw_seed).random((self.n_roads, LOAD_DRAWS))
        with np.errstate(divide="ignore", invalid="ignore"):
            self.sim.reset(seeds, draws)
            self.sim.drive()
            self._obs = self._observe_now()
            self.sim.decision_rewards()  # the first decision point comes with no reward
        self.done = False
        return self._obs

    def observe(self) -> np.ndarray:
        """The current learning inputs, shape (n_roads, n_agents, n_inputs)."""
        if self._obs is None:
            raise RuntimeError("call reset() first")
        return self._obs

    def _observe_now(self) -> np.ndarray:
        """Steps 6 and 8 of a decision frame for every agent."""
        inputs, _ = self.sim.ego_decision_inputs()
        obs = [inputs] + [self.sim.learning_inputs(i) for i in range(1, self.n_agents)]
        return np.stack(obs, axis=1)

    def step(self, actions):
        """Apply one action per agent, run to the next decision point.

        Returns (observation, reward, speeds_mph, done); after ``done`` call ``reset``.
        """
        if self.done:
            raise RuntimeError("the episode is over (or not started): call reset()")
        actions = np.asarray(actions)
        if actions.shape == (self.n_roads,) and self.n_agents == 1:
            actions = actions[:, None]
        if actions.shape != (self.n_roads, self.n_agents):
            raise ValueError(f"actions must have shape (n_roads, n_agents) = "
                             f"({self.n_roads}, {self.n_agents}), got {actions.shape}")
        sim = self.sim
        speeds = []  # the speed each finished frame adds to the score, c*a after the actions
        with np.errstate(divide="ignore", invalid="ignore"):
            for agent in range(self.n_agents):
                sim.apply_actions(agent, check_actions(actions[:, agent], self.n_roads,
                                                       what="actions"))
            while True:
                sim.end_frame()
                speeds.append(sim.speed[:, :self.n_agents].copy())
                if sim.frames_done >= self.frames:
                    break
                sim.drive()  # no policy: the other agents acted with the ego
                if sim.decision_due:
                    break
            window = np.stack(speeds, axis=2)
            if sim.frames_done >= self.frames:  # the episode ends between decision points
                self.done = True
                reward = (window.mean(axis=2) * FRAMES_PER_DECISION - 60) / 20
                obs = self._obs
            else:
                reward = sim.decision_rewards()
                obs = self._observe_now()
        self._obs = obs
        return obs, reward, 20 * window, self.done

    def scores(self) -> np.ndarray:
        """The run score of every road so far (average mph, truncated to two decimals)."""
        return self.sim.run_scores()
