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

import dataclasses
import difflib
import io
import math
import re
import time
import types
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from coursekit.deeptraffic.agent import Agent
from coursekit.deeptraffic.brain import Brain, TrainingConfig, default_config
from coursekit.deeptraffic.config import FRAMES_PER_DECISION
from coursekit.deeptraffic.decisions import DecisionSim
from coursekit.threads import torch_threads

__all__ = ["LearningCurve", "config_from_file", "plot_record", "train", "training_run_frames",
           "validate"]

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
    window_reward, window_mph, window_n, next_log = 0.0, 0.0, 0, log_every
    next_save = checkpoint_every or math.inf
    next_check, best = keep_best or math.inf, (-math.inf, None)
    with torch_threads(1):  # small nets train fastest on one thread
        try:
            obs = new_episode()
            actions = brain.forward(obs.reshape(roads * n_agents, -1))
            for step in range(steps):
                obs, reward, speeds, done = sim.step(actions.reshape(roads, n_agents))
                window_reward += float(reward.sum())
                window_mph += float(speeds[:, 0].mean()) * roads
                window_n += roads
                if done:
                    record["run_scores"].extend(sim.scores().tolist())
                    obs = new_episode()
                actions = brain.learn(obs.reshape(roads * n_agents, -1), reward.reshape(-1))
                bar.update(roads)
                decisions = (step + 1) * roads
                if decisions >= next_log or step == steps - 1:
                    _log(record, decisions, window_reward / (window_n * n_agents),
                         window_mph / window_n, brain, start)
                    window_reward, window_mph, window_n = 0.0, 0.0, 0
                    next_log = (decisions // log_every + 1) * log_every
                    bar.set_postfix(mph=f"{record['mph'][-1]:.1f}",
                                    eps=f"{brain.epsilon:.2f}", refresh=False)
                    if curve is not None:
                        curve.update(record)
                    if callback is not None:
                        callback(agent, record)
                if decisions >= next_check or (keep_best and step == steps - 1):
                    score = validate(agent, validation_runs)  # greedy: epsilon_test_time
                    record["validation"].append([decisions, score])
                    if score > best[0]:
                        best = (score, {k: v.clone() for k, v in brain.net.state_dict().items()})
                    next_check = (decisions // keep_best + 1) * keep_best
                if checkpoint is not None and decisions >= next_save:
                    agent.save(checkpoint)
                    next_save = (decisions // checkpoint_every + 1) * checkpoint_every
        except KeyboardInterrupt:
            record["interrupted"] = True
        finally:
            bar.close()
    if best[1] is not None:
        brain.net.load_state_dict(best[1])
        record["best_validation"] = best[0]
    record["seconds_total"] = time.perf_counter() - start
    record["sgd_steps"] = brain.sgd_steps
    if checkpoint is not None:
        agent.save(checkpoint)
    return agent


def _log(record, decisions, reward, mph, brain, start) -> None:
    record["decisions"].append(decisions)
    record["reward"].append(reward)
    record["mph"].append(mph)
    record["epsilon"].append(brain.epsilon)
    record["loss"].append(brain.last_loss)
    record["seconds"].append(time.perf_counter() - start)


class LearningCurve:
    """A learning curve redrawn in place in a notebook: mph and reward, epsilon, loss."""

    def __init__(self):
        from IPython.display import display

        self.handle = display(display_id=True)

    def update(self, record) -> None:
        import matplotlib.pyplot as plt
        from IPython.display import Image

        fig = plot_record(record)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=80)
        plt.close(fig)
        self.handle.update(Image(buffer.getvalue()))


def plot_record(record, axes=None):
    """Plot a training record (mph with its reward, epsilon and loss against decisions)."""
    import matplotlib.pyplot as plt

    if axes is None:
        fig, axes = plt.subplots(1, 3, figsize=(11, 2.8), constrained_layout=True)
    else:
        fig = axes[0].figure
    x = np.asarray(record["decisions"])
    axes[0].plot(x, record["mph"], color="tab:red")
    axes[0].set(xlabel="decisions", ylabel="mph (ego, while training)",
                title="speed while learning")
    axes[1].plot(x, record["epsilon"], color="tab:blue")
    axes[1].set(xlabel="decisions", ylabel="epsilon", title="exploration", ylim=(-0.02, 1.02))
    axes[2].plot(x, record["loss"], color="tab:gray")
    axes[2].set(xlabel="decisions", ylabel="TD loss per experience", title="loss")
    if np.nanmax(np.asarray(record["loss"], dtype=float), initial=0) > 0:
        axes[2].set_yscale("log")
    return fig


def config_from_file(path) -> TrainingConfig:
    """A training config from a file: ``.json`` (a dict of settings) or ``.py``.

    A ``.py`` file either assigns ``config = TrainingConfig(...)`` (or ``default_config(...)``)
    or, like the course page's code, assigns the settings as variables (``lanes_side = 1``,
    ``temporal_window = 3``, ``layer_defs = [...]``, ...); unset settings keep their defaults.
    The file runs as Python: use it for your own configs, never for someone else's.
    """
    import json
    import runpy

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such config file: {path}")
    if path.suffix == ".json":
        try:
            return TrainingConfig.from_dict(json.loads(path.read_text()))
        except (json.JSONDecodeError, TypeError, ValueError) as exc:
            raise ValueError(f"{path.name}: {exc}") from None
    if path.suffix != ".py":
        raise ValueError(f"a config file is .py or .json, got {path.name}")
    names = runpy.run_path(str(path))
    if isinstance(names.get("config"), TrainingConfig):
        return names["config"]
    if "config" in names:
        raise TypeError(f"{path.name}: `config` must be a TrainingConfig (from "
                        f"coursekit.deeptraffic import default_config), got "
                        f"{type(names['config']).__name__}")
    fields = sorted(f.name for f in dataclasses.fields(TrainingConfig))
    settings = {k: v for k, v in names.items() if k in fields}
    unknown = [k for k, v in names.items() if k not in fields and not k.startswith("_")
               and not callable(v) and not isinstance(v, types.ModuleType)]
    if unknown:
        hints = []
        for name in unknown:
            snake = re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()
            close = [snake] if snake in fields else difflib.get_close_matches(name, fields, 1)
            hints.append(f"{name}" + (f" (did you mean {close[0]}?)" if close else ""))
        raise ValueError(f"{path.name} sets unknown setting(s): {', '.join(hints)}. The course "
                         "page's camelCase names are snake_case here, and tdtrainer_options / "
                         "opt.* become settings of their own (learning_rate, gamma, ...); "
                         f"the settings are {', '.join(fields)}")
    if not settings:
        raise ValueError(f"{path.name} sets no training settings: assign `config = "
                         f"default_config(...)` or settings such as `lanes_side = 1`")
    return TrainingConfig(**settings)
