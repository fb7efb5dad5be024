"""The original DeepTraffic evaluation: average mph over many runs, exactly or fast.

The original protocol (``doEvalRun(500, 2000, true)``)
------------------------------------------------------
Runs 1..500 of 2000 frames each, run r seeded with r. A run scores its average mph truncated
to two decimals, ``floor(O / F * 2000) / 100``. The evaluation's score is the element at
index 250 (``runs // 2``) of the run scores after sorting them; the original sorts them *as
text* (JavaScript's default sort), which is numeric order while all scores have two digits
before the point, and we sort the same way.

Two modes
---------
``mode="exact"`` reproduces the original run for run, starting from a freshly loaded game. The
runs are a chain: each run's cars are constructed from the ``v`` stream the previous run left
(white-car starting speeds), before the streams are re-seeded, and loading the game itself
constructs the cars once (40 draws from ``v`` seeded with 1). So the runs of one evaluation are
simulated in order, one road, 20 cars vectorised.

``mode="fast"`` simulates all runs at once as independent roads (``batch_roads`` per batch):
run r still has both streams seeded with r, but its 40 constructor draws come from
``numpy.random.default_rng(seed)`` instead of the chain. It is the same game, so its scores
have the same distribution; they differ from the exact ones run by run (the white cars start
at other speeds) by the run-to-run noise, and the evaluation score by about the noise of a
median of 500 runs (see ``tests/test_deeptraffic_fast.py``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from coursekit.deeptraffic import rng
from coursekit.deeptraffic.config import N_CARS, DeepTrafficConfig
from coursekit.deeptraffic.policy import ConvNetJSNet, as_policy
from coursekit.deeptraffic.sim import Simulation, check_actions

__all__ = [
    "MODES",
    "EvaluationResult",
    "evaluate",
    "evaluate_many",
    "loaded_game_v_state",
    "score_of_runs",
]

MODES = ("exact", "fast")
LOAD_DRAWS = 2 * N_CARS  # loading the game constructs the 20 cars once: 40 draws from v


@dataclass
class EvaluationResult:
    """Scores of an evaluation. ``score`` is the original's (sorted element ``runs // 2``)."""

    score: float
    per_run_scores: np.ndarray  # in run order: run r (seeded with r) at index r - 1
    mean: float
    std: float  # run-to-run standard deviation (ddof=1)
    mode: str
    runs: int
    frames: int
    seconds: float = 0.0
    config: DeepTrafficConfig = field(default_factory=DeepTrafficConfig)

    @property
    def score_noise(self) -> float:
        """About the standard error of the score (the median of the runs): 1.2533 std/sqrt(n)."""
        return 1.2533 * self.std / np.sqrt(self.runs)

    def __repr__(self) -> str:
        return (f"EvaluationResult(score={self.score:.2f} mph, mean={self.mean:.3f}, "
                f"std={self.std:.2f}, runs={self.runs}, frames={self.frames}, "
                f"mode={self.mode!r}, {self.seconds:.1f} s)")


def _js_number_text(x: float) -> str:
    """JavaScript's String(x) for the run scores (shortest round trip, no trailing '.0')."""
    text = repr(float(x))
    return text.removesuffix(".0")


def score_of_runs(per_run_scores) -> float:
    """The original's evaluation score: sort the run scores as text, take element n // 2."""
    scores = [float(s) for s in per_run_scores]
    if not scores:
        raise ValueError("no run scores")
    return sorted(scores, key=_js_number_text)[len(scores) // 2]


def loaded_game_v_state() -> int:
    """The ``v`` stream's state on a freshly loaded game: seeded with 1, then 40 draws."""
    return int(rng.advance(np.int64(rng.seed_state(1)), LOAD_DRAWS))


def _check_positive(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def evaluate(policy, runs: int = 500, frames: int = 2000, mode: str = "exact",
             config: DeepTrafficConfig | None = None, *, seed: int = 0,
             batch_roads: int = 500, progress: bool = False, **config_kwargs) -> EvaluationResult:
    """Evaluate ``policy`` as the original game does; see the module docstring.

    policy: an action 0..4, a function from inputs (n, n_inputs) to n actions, a ConvNetJS
    network or the path of its ``Net.toJSON()`` file. config (or keyword arguments
    ``lanes_side``, ``patches_ahead``, ``patches_behind``, ``other_agents``): the game's
    parameters. seed: the fast mode's constructor draws. progress: a tqdm progress bar.
    """
    return evaluate_many([policy], runs, frames, mode, config, seed=seed,
                         batch_roads=batch_roads, progress=progress, **config_kwargs)[0]


def evaluate_many(policies, runs: int = 500, frames: int = 2000, mode: str = "exact",
                  config: DeepTrafficConfig | None = None, *, seed: int = 0,
                  batch_roads: int = 500, progress: bool = False,
                  **config_kwargs) -> list[EvaluationResult]:
    """``evaluate`` for several policies (submissions) with the same settings.

    In exact mode the policies' evaluations are independent chains that advance together, one
    road each, so k policies take little more time than one.
    """
    if isinstance(policies, (str, bytes)) or not hasattr(policies, "__len__") or not policies:
        raise TypeError("policies must be a non-empty list of policies")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    runs, frames = _check_positive("runs", runs), _check_positive("frames", frames)
    batch_roads = _check_positive("batch_roads", batch_roads)
    if config is None:
        config = DeepTrafficConfig(**config_kwargs)
    elif config_kwargs:
        raise TypeError("give either config or its fields as keyword arguments, not both")
    policies = [as_policy(p) for p in policies]
    for policy in policies:
        if isinstance(policy, ConvNetJSNet) and policy.n_inputs != config.n_inputs:
            raise ValueError(f"the network takes {policy.n_inputs} inputs but lanes_side="
                             f"{config.lanes_side}, patches_ahead={config.patches_ahead}, "
                             f"patches_behind={config.patches_behind} give {config.n_inputs}")
    start = time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=runs * frames * len(policies), unit="frame", unit_scale=True,
                   desc=f"{mode} evaluation")
    with np.errstate(divide="ignore", invalid="ignore"):  # v/a with a == 0, as in the original
        if mode == "exact":
            table = _exact_runs(policies, runs, frames, config, bar)
        else:
            table = np.stack([_fast_runs(p, runs, frames, config, seed, batch_roads, bar)
                              for p in policies])
    if bar is not None:
        bar.close()
    seconds = (time.perf_counter() - start) / len(policies)
    return [EvaluationResult(score=score_of_runs(scores), per_run_scores=scores,
                             mean=float(np.mean(scores)),
                             std=float(np.std(scores, ddof=1)) if runs > 1 else 0.0,
                             mode=mode, runs=runs, frames=frames, seconds=seconds, config=config)
            for scores in table]


def _run_frames(sim: Simulation, policy, frames: int, bar) -> None:
    step = max(1, frames // 10)
    for f in range(frames):
        sim.frame(policy)
        if bar is not None and (f + 1) % step == 0:
            bar.update(step * sim.n_roads)
    if bar is not None and frames % step:
        bar.update((frames % step) * sim.n_roads)


class _OnePolicyPerRoad:
    """Road i is driven by policies[i] (exact mode: one road per evaluation)."""

    def __init__(self, policies):
        self.policies = policies

    def __call__(self, inputs):
        if len(self.policies) == 1:
            return self.policies[0](inputs)
        return np.concatenate([check_actions(p(inputs[i:i + 1]), 1)
                               for i, p in enumerate(self.policies)])


def _exact_runs(policies, runs, frames, config, bar) -> np.ndarray:
    """The chains: run r's cars are constructed from the v stream run r - 1 left.

    Returns the run scores, shape (len(policies), runs)."""
    sim = Simulation(len(policies), config)
    policy = _OnePolicyPerRoad(policies)
    v = np.full(len(policies), loaded_game_v_state(), dtype=np.int64)
    scores = np.empty((len(policies), runs))
    for r in range(1, runs + 1):
        draws = rng.to_uniform(rng.next_states(v, LOAD_DRAWS))
        sim.reset(np.full(len(policies), r), draws)
        _run_frames(sim, policy, frames, bar)
        scores[:, r - 1] = sim.run_scores()
        v = sim.v
    return scores


def _fast_runs(policy, runs, frames, config, seed, batch_roads, bar) -> np.ndarray:
    """Independent roads: run r seeded with r, constructor draws from a seeded numpy stream."""
    draws = np.random.default_rng(seed).random((runs, LOAD_DRAWS))
    scores = np.empty(runs)
    sim = None
    for lo in range(0, runs, batch_roads):
        hi = min(runs, lo + batch_roads)
        if sim is None or sim.n_roads != hi - lo:
            sim = Simulation(hi - lo, config)
        sim.reset(np.arange(lo + 1, hi + 1), draws[lo:hi])
        _run_frames(sim, policy, frames, bar)
        scores[lo:hi] = sim.run_scores()
    return scores
