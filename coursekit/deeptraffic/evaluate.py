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
simulated in order, on one road.

``mode="fast"`` simulates all runs at once as independent roads (``batch_roads`` per batch):
run r still has both streams seeded with r, but its 40 constructor draws come from
``numpy.random.default_rng(seed)`` instead of the chain. It is the same game, so its scores
have the same distribution; they differ from the exact ones run by run (the white cars start
at other speeds) by the run-to-run noise, and the evaluation score by about the noise of a
median of 500 runs (see ``tests/test_deeptraffic_fast.py``).

Exact mode runs on ``Simulation``, one road per policy, when its compiled engine is there
(numba, ``coursekit[fast]``: on one road about 4 times faster than the plain-Python engine);
without it, on ``exact.ExactRoad``, the game in plain Python floats (on one road several times
faster than numpy, whose per-call overhead dominates on 20 cars), and for many policies at once
(``evaluate_many``, more than ``_PYTHON_CHAINS``) on numpy's ``Simulation``. All give the same
numbers bit for bit.

The course's older protocol (``protocol="2017"``)
-------------------------------------------------
Before the 2018 site, the course scored a policy over 10 runs of about 30 simulated minutes
each, and took the median of the run scores (the reference, ``deeptraffic.md``, section
"Scores": "The course's older protocol (2017): 10 runs of about 30 simulated minutes, score =
median"). Here that is 10 runs of 54,000 frames (30 min x 60 s x 30 frames/s), and the score is
``numpy.median`` of the 10 run scores (the mean of the two middle ones). Only the protocol is
the 2017 one: the game is the 2018 game described above, and the runs are seeded and, in exact
mode, chained as in the 2018 evaluation. (The reference does not describe the 2017 site's code
or seeding, so no mode claims to reproduce 2017 scores run for run.) A 30-minute run averages
27 times more frames than a 2000-frame run, so its run scores spread about sqrt(27) = 5 times
less (for "no action": a standard deviation of 0.9 mph against 4.3), and the median of 10 of
them is about 1.5 times noisier than the 2018 score (about 0.36 mph against 0.24).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from coursekit.deeptraffic import rng
from coursekit.deeptraffic.config import LOAD_DRAWS, DeepTrafficConfig, check_actions
from coursekit.deeptraffic.exact import ExactRoad
from coursekit.deeptraffic.policy import ConvNetJSNet, as_policy
from coursekit.deeptraffic.sim import Simulation, default_engine

__all__ = [
    "MODES",
    "PROTOCOLS",
    "EvaluationResult",
    "evaluate",
    "evaluate_many",
    "loaded_game_v_state",
    "median_of_runs",
    "score_of_runs",
]

MODES = ("exact", "fast")
# protocol -> (runs, frames per run): the 2018 site's doEvalRun(500, 2000), and the 2017
# course's 10 runs of 30 simulated minutes (30 min x 60 s x 30 frames/s).
PROTOCOLS = {"2018": (500, 2000), "2017": (10, 30 * 60 * 30)}
# Without the compiled engine, exact mode with up to this many policies (chains) uses the
# plain-Python engine, one road after the other; with more, numpy's Simulation with one road
# per chain costs less per road
# (measured: a frame costs about 40 us per road in Python, and in numpy about 120 us plus
# 5 us per road, so they break even at 3 to 4 chains).
_PYTHON_CHAINS = 3


@dataclass
class EvaluationResult:
    """Scores of an evaluation. ``score`` is the protocol's: for "2018" the original's
    (sorted element ``runs // 2``, ``score_of_runs``), for "2017" the median of the runs
    (``median_of_runs``)."""

    score: float
    per_run_scores: np.ndarray  # in run order: run r (seeded with r) at index r - 1
    mean: float
    std: float  # run-to-run standard deviation (ddof=1)
    mode: str
    runs: int
    frames: int
    seconds: float = 0.0
    config: DeepTrafficConfig = field(default_factory=DeepTrafficConfig)
    protocol: str = "2018"

    @property
    def score_noise(self) -> float:
        """About the standard error of the score (the median of the runs): 1.2533 std/sqrt(n)."""
        return 1.2533 * self.std / np.sqrt(self.runs)

    def __repr__(self) -> str:
        return (f"EvaluationResult(score={self.score:.2f} mph, mean={self.mean:.3f}, "
                f"std={self.std:.2f}, runs={self.runs}, frames={self.frames}, "
                f"mode={self.mode!r}, protocol={self.protocol!r}, {self.seconds:.1f} s)")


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


def median_of_runs(per_run_scores) -> float:
    """The 2017 protocol's score: the median of the run scores (``numpy.median``)."""
    scores = np.asarray(per_run_scores, dtype=np.float64)
    if not scores.size:
        raise ValueError("no run scores")
    return float(np.median(scores))


_SCORE_RULES = {"2018": score_of_runs, "2017": median_of_runs}


def loaded_game_v_state() -> int:
    """The ``v`` stream's state on a freshly loaded game: seeded with 1, then 40 draws."""
    return int(rng.advance(np.int64(rng.seed_state(1)), LOAD_DRAWS))


def _check_positive(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def evaluate(policy, runs: int | None = None, frames: int | None = None, mode: str = "exact",
             config: DeepTrafficConfig | None = None, *, protocol: str = "2018", seed: int = 0,
             batch_roads: int = 500, progress: bool = False, **config_kwargs) -> EvaluationResult:
    """Evaluate ``policy`` as the original game does; see the module docstring.

    policy: an action 0..4, a function from inputs (n, n_inputs) to n actions, a trained net
    (``Agent``, from ``train`` or ``load_agent``), a ConvNetJS network or the path of its
    ``Net.toJSON()`` file. config (or keyword arguments ``lanes_side``, ``patches_ahead``,
    ``patches_behind``, ``other_agents``): the game's parameters; left out for a trained net,
    the game it was trained for. protocol: "2018" (default: 500 runs of 2000 frames, the original's score) or
    "2017" (10 runs of 54,000 frames, about 30 simulated minutes each, the median run score;
    the course's older protocol, from the reference ``deeptraffic.md``, "Scores"). runs,
    frames: override the protocol's (e.g. a shorter 2017-style check). seed: the fast mode's
    constructor draws. progress: a tqdm progress bar.
    """
    return evaluate_many([policy], runs, frames, mode, config, protocol=protocol, seed=seed,
                         batch_roads=batch_roads, progress=progress, **config_kwargs)[0]


def evaluate_many(policies, runs: int | None = None, frames: int | None = None,
                  mode: str = "exact", config: DeepTrafficConfig | None = None, *,
                  protocol: str = "2018", seed: int = 0, batch_roads: int = 500,
                  progress: bool = False, **config_kwargs) -> list[EvaluationResult]:
    """``evaluate`` for several policies (submissions) with the same settings.

    In exact mode the policies' evaluations are independent chains that advance together
    (frame by frame, each policy asked in turn), a road each.
    """
    if isinstance(policies, (str, bytes)) or not hasattr(policies, "__len__") or not policies:
        raise TypeError("policies must be a non-empty list of policies")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {tuple(PROTOCOLS)}, got {protocol!r}")
    default_runs, default_frames = PROTOCOLS[protocol]
    runs = _check_positive("runs", default_runs if runs is None else runs)
    frames = _check_positive("frames", default_frames if frames is None else frames)
    batch_roads = _check_positive("batch_roads", batch_roads)
    trained_for = {p.config.game for p in policies if hasattr(getattr(p, "config", None), "game")}
    if config is None and not config_kwargs and len(trained_for) == 1:
        config = trained_for.pop()  # a trained net (Agent) brings the game it was trained for
    elif config is None:
        config = DeepTrafficConfig(**config_kwargs)
    elif config_kwargs:
        raise TypeError("give either config or its fields as keyword arguments, not both")
    policies = [as_policy(p) for p in policies]
    for policy in policies:
        n_inputs = getattr(getattr(policy, "config", None), "num_states", None)
        if n_inputs is not None and n_inputs != config.n_inputs:
            raise ValueError(f"the net was trained on {n_inputs} inputs but lanes_side="
                             f"{config.lanes_side}, patches_ahead={config.patches_ahead}, "
                             f"patches_behind={config.patches_behind} give {config.n_inputs}")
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
    score = _SCORE_RULES[protocol]
    return [EvaluationResult(score=score(scores), per_run_scores=scores,
                             mean=float(np.mean(scores)),
                             std=float(np.std(scores, ddof=1)) if runs > 1 else 0.0,
                             mode=mode, runs=runs, frames=frames, seconds=seconds, config=config,
                             protocol=protocol)
            for scores in table]


def _run_frames(run, n_roads: int, frames: int, bar) -> None:
    """Advance ``n_roads`` roads ``frames`` frames with ``run(k)`` (k frames at a time),
    updating ``bar`` every tenth of them."""
    step = max(1, frames // 10)
    for start in range(0, frames, step):
        k = min(step, frames - start)
        run(k)
        if bar is not None:
            bar.update(k * n_roads)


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
    if len(policies) > _PYTHON_CHAINS or default_engine() == "compiled":
        return _exact_runs_on_simulation(policies, runs, frames, config, bar)
    roads = [ExactRoad(config) for _ in policies]
    v = [loaded_game_v_state()] * len(policies)
    scores = np.empty((len(policies), runs))

    def advance(frames):
        for _ in range(frames):
            for road, policy in zip(roads, policies):  # the policies asked in road order, as
                road.frame(policy)                     # Simulation asks them for its roads

    for r in range(1, runs + 1):
        for road, state in zip(roads, v):
            road.reset(r, rng.to_uniform(rng.next_states(np.array([state]), LOAD_DRAWS))[0])
        _run_frames(advance, len(roads), frames, bar)
        scores[:, r - 1] = [road.run_score() for road in roads]
        v = [road.v for road in roads]
    return scores


def _exact_runs_on_simulation(policies, runs, frames, config, bar) -> np.ndarray:
    """``_exact_runs`` on a ``Simulation``, one road per chain."""
    sim = Simulation(len(policies), config)
    policy = _OnePolicyPerRoad(policies)
    v = np.full(len(policies), loaded_game_v_state(), dtype=np.int64)
    scores = np.empty((len(policies), runs))
    for r in range(1, runs + 1):
        draws = rng.to_uniform(rng.next_states(v, LOAD_DRAWS))
        sim.reset(np.full(len(policies), r), draws)
        _run_frames(partial(sim.run, policy), sim.n_roads, frames, bar)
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
        _run_frames(partial(sim.run, policy), sim.n_roads, frames, bar)
        scores[lo:hi] = sim.run_scores()
    return scores
