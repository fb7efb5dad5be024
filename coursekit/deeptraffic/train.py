"""Training a DeepTraffic net: the course page's "Run Training", on many roads at once.

``train(config, seed=...)`` drives ``config.n_roads`` roads together with one :class:`Brain`
(every red car of every road is one of its agents) until ``config.train_iterations`` decisions
of experience have been collected, the original's meaning of trainIterations. It returns an
:class:`Agent` that ``evaluate`` accepts.

``faithful=True`` (default) learns as the original: one SGD step per decision of experience,
plain ConvNetJS SGD, no target network. The roads only make the collection of experience
batched: n roads' decisions are taken with the same network, then n SGD steps follow, as n
original brains taking turns on one network would. ``faithful=False`` turns on the config's
modern options (Adam, target network, Double DQN, Huber loss, ``updates_per_step``).

Runs: the original's training splits ``30 * trainIterations`` frames into
``trainIterations * 30 / 100000 + 1`` runs with randomly seeded streams; each road here runs
episodes of that length (or shorter, when its share of the work is shorter), seeded from
``seed``. As in the original the brain's memory of past states carries over from one run to
the next.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from coursekit.deeptraffic.agent import Agent
from coursekit.deeptraffic.brain import Brain, TrainingConfig, default_config
from coursekit.deeptraffic.config import FRAMES_PER_DECISION

# plot_record: the students' Lab 3 notebooks import it from here (it lives in curves)
from coursekit.deeptraffic.curves import LearningCurve, plot_record  # noqa: F401
from coursekit.deeptraffic.decisions import DecisionSim
from coursekit.threads import torch_threads

__all__ = ["train", "training_run_frames", "validate"]

RECORD_KEYS = ("decisions", "reward", "mph", "epsilon", "loss", "seconds")


def training_run_frames(train_iterations: int) -> int:
    """Frames of one training run in the original: 30*iterations split over
    ``floor(iterations * 30 / 100000) + 1`` runs."""
    runs = train_iterations * FRAMES_PER_DECISION // 100000 + 1
    return math.ceil(FRAMES_PER_DECISION * train_iterations / runs)


VALIDATION_SEED = 10**6  # validation roads are seeded 10**6 + k: never the evaluation's 1..500


def validate(agent, runs: int = 50, frames: int = 2000) -> float:
    """The evaluation's score (median run, mph) on ``runs`` roads of its own, seeded
    ``VALIDATION_SEED + 1 ..``: a check during training that never sees the evaluation roads."""
    from coursekit.deeptraffic.evaluate import LOAD_DRAWS, score_of_runs
    from coursekit.deeptraffic.sim import Simulation

    sim = Simulation(runs, agent.config.game)
    sim.reset(VALIDATION_SEED + np.arange(1, runs + 1),
              np.random.default_rng(VALIDATION_SEED).random((runs, LOAD_DRAWS)))
    agent.reset()
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(frames):
            sim.frame(agent)
    return score_of_runs(sim.run_scores())


def train(config: TrainingConfig | None = None, seed: int = 0, faithful: bool = True, *,
          n_roads: int | None = None, progress: bool = True, live: bool = False,
          log_every: int | None = None, checkpoint=None, checkpoint_every: int | None = None,
          callback=None, keep_best: int = 0, validation_runs: int = 50) -> Agent:
    """Train a DeepTraffic net; returns the trained :class:`Agent`.

    config: the course page's settings (default: the course's default network). seed: the
    network's initial weights, the exploration, the replay sampling and the roads. n_roads:
    roads at once (default ``config.n_roads``). progress: a tqdm bar. live: a learning curve
    redrawn in the notebook. log_every: decisions per point of the training record (default:
    100 points). checkpoint / checkpoint_every: save the agent to this file every so many
    decisions, and at the end. callback(agent, record) is called at each record point.

    keep_best: every this many decisions (0: never), score the greedy net on
    ``validation_runs`` validation roads (:func:`validate`) and return the best net seen, as
    DQN's authors report their best evaluated network (Mnih et al. 2015); the validation
    roads are not the evaluation's, so the choice does not flatter the evaluation score.

    Stopping it (Ctrl-C, or the notebook's stop button) returns the agent as it is, marked
    ``record["interrupted"] = True`` (and saved to the checkpoint): a trained net is not lost.
    """
    config = config or default_config()
    roads = config.n_roads if n_roads is None else n_roads
    if isinstance(roads, bool) or not isinstance(roads, int) or roads < 1:
        raise ValueError(f"n_roads must be a positive integer, got {roads!r}")
    for name, value in (("keep_best", keep_best), ("checkpoint_every", checkpoint_every),
                        ("log_every", log_every), ("validation_runs", validation_runs)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                  or value < (0 if name == "keep_best" else 1)):
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if checkpoint is not None and not Path(checkpoint).resolve().parent.is_dir():
        raise FileNotFoundError(f"the checkpoint's folder does not exist: "
                                f"{Path(checkpoint).parent}")
    game = config.game
    n_agents = game.n_agents
    steps = math.ceil(config.train_iterations / roads)
    episode = min(training_run_frames(config.train_iterations), FRAMES_PER_DECISION * steps)
    log_every = log_every or max(1, config.train_iterations // 100)
    road_seeds = np.random.default_rng([seed, 1])

    sim = DecisionSim(roads, game, frames=episode)
    brain = Brain(config, n_agents=roads * n_agents, seed=seed, faithful=faithful)
    agent = Agent(config, brain.net)
    record = {k: [] for k in RECORD_KEYS}
    record.update(seed=seed, faithful=faithful, n_roads=roads, run_scores=[],
                  interrupted=False, train_iterations=config.train_iterations,
                  validation=[])
    agent.record = record
    curve = LearningCurve() if live else None
    bar = tqdm(total=steps * roads, desc="training", unit="decision", disable=not progress,
               mininterval=0.5)

    def new_episode():
        seeds = road_seeds.integers(1, 2**31 - 2, roads)
        return sim.reset(seeds, draw_seed=int(road_seeds.integers(2**63)))

    start = time.perf_counter()
    window, best = _Window(roads, n_agents), _Best()
    log_due, check_due = _Every(log_every), _Every(keep_best)
    save_due = _Every(checkpoint_every if checkpoint is not None else None)
    with torch_threads(1):  # small nets train fastest on one thread
        try:
            obs = new_episode()
            actions = brain.forward(obs.reshape(roads * n_agents, -1))
            for step in range(steps):
                # ALGO LOGIC: every road's agents drive 30 frames with their actions
                obs, reward, speeds, done = sim.step(actions.reshape(roads, n_agents))
                window.add(reward, speeds)
                if done:
                    record["run_scores"].extend(sim.scores().tolist())
                    obs = new_episode()
                # ALGO LOGIC: store (s, a, r, s'), one SGD step per decision, act again
                actions = brain.learn(obs.reshape(roads * n_agents, -1), reward.reshape(-1))
                bar.update(roads)
                decisions, last = (step + 1) * roads, step == steps - 1
                if log_due(decisions, last):
                    window.log_into(record, decisions, brain, start)
                    bar.set_postfix(mph=f"{record['mph'][-1]:.1f}",
                                    eps=f"{brain.epsilon:.2f}", refresh=False)
                    if curve is not None:
                        curve.update(record)
                    if callback is not None:
                        callback(agent, record)
                if check_due(decisions, last):  # greedy: epsilon_test_time
                    best.consider(decisions, validate(agent, validation_runs), brain, record)
                if save_due(decisions):
                    agent.save(checkpoint)
        except KeyboardInterrupt:
            record["interrupted"] = True
        finally:
            bar.close()
    if best.state is not None:
        brain.net.load_state_dict(best.state)
        record["best_validation"] = best.score
    record["seconds_total"] = time.perf_counter() - start
    record["sgd_steps"] = brain.sgd_steps
    if checkpoint is not None:
        agent.save(checkpoint)
    return agent


class _Every:
    """Due once ``decisions`` reach the next multiple of ``n`` (and, with ``final``, at the
    end); never for an ``n`` of 0 or None."""

    def __init__(self, n):
        self.n, self.next = n, n or math.inf

    def __call__(self, decisions: int, final: bool = False) -> bool:
        if not self.n or not (decisions >= self.next or final):
            return False
        self.next = (decisions // self.n + 1) * self.n
        return True


class _Window:
    """The rewards and the ego speed since the last record point, and the record's row."""

    def __init__(self, roads: int, n_agents: int):
        self.roads, self.n_agents = roads, n_agents
        self.reward, self.mph, self.n = 0.0, 0.0, 0

    def add(self, reward, speeds) -> None:
        self.reward += float(reward.sum())
        self.mph += float(speeds[:, 0].mean()) * self.roads
        self.n += self.roads

    def log_into(self, record, decisions, brain, start) -> None:
        record["decisions"].append(decisions)
        record["reward"].append(self.reward / (self.n * self.n_agents))
        record["mph"].append(self.mph / self.n)
        record["epsilon"].append(brain.epsilon)
        record["loss"].append(brain.last_loss)
        record["seconds"].append(time.perf_counter() - start)
        self.reward, self.mph, self.n = 0.0, 0.0, 0


class _Best:
    """Keep-best: the weights of the best validation score so far (Mnih et al. 2015 report
    their best evaluated network)."""

    def __init__(self):
        self.score, self.state = -math.inf, None

    def consider(self, decisions, score, brain, record) -> None:
        record["validation"].append([decisions, score])
        if score > self.score:
            self.score = score
            self.state = {k: v.clone() for k, v in brain.net.state_dict().items()}
