"""Benchmark: Q-learning runs vectorised over runs (coursekit.tabular.run_many) against the
simple one-run loop (coursekit.tabular.q_learning) on Gymnasium's CliffWalking-v1.

Run from the repository root::

    .venv/bin/python benchmarks/bench_tabular.py           # 100 runs x 500 episodes (~15 s)
    .venv/bin/python benchmarks/bench_tabular.py --quick   # tiny sizes, a smoke test

What it measures
----------------
* The task of Sutton & Barto Example 6.6: ``gymnasium.make("CliffWalking-v1")``, Q-learning with
  alpha 0.5, epsilon 0.1, gamma 1.
* Vectorised: ``run_many(q_learning, env, runs, episodes, ...)``, all runs in lock-step with
  numpy on the env's MDP (converted with ``from_gymnasium``); best of a few timings.
* Simple loop: ``q_learning(env, episodes, ..., seed=seeds[r])``, one run at a time, stepping
  the Gymnasium env itself through ``env.step``. Timing all runs this way is slow, so only the
  first few runs are timed and the time for all runs is extrapolated (time per run x runs):
  the output says how many.
* Both give bit-for-bit the same Q tables and returns for the runs timed both ways (CliffWalking
  is deterministic, and both consume the run's random numbers identically); this is checked.

``main(argv)`` returns 0 when the results agree, 1 otherwise (timings never fail it).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

try:
    import coursekit  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym

from coursekit.tabular import q_learning, run_many

ALPHA, EPSILON, GAMMA = 0.5, 0.1, 1.0
SEED = 2024
TARGET_RATIO = 20.0


def time_vectorised(env, runs, episodes, repeats):
    """Best wall-clock time of ``repeats`` calls of run_many; returns (result, best seconds)."""
    best, result = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run_many(q_learning, env, runs, episodes, alpha=ALPHA, epsilon=EPSILON,
                          gamma=GAMMA, seed=SEED)
        best = min(best, time.perf_counter() - t0)
    return result, best


def time_simple(env, episodes, seeds):
    """Time the one-run loop on the Gymnasium env for each seed; returns (results, seconds)."""
    results, seconds = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        results.append(q_learning(env, episodes, alpha=ALPHA, epsilon=EPSILON, gamma=GAMMA,
                                  seed=seed))
        seconds.append(time.perf_counter() - t0)
    return results, seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="10 runs x 50 episodes, 2 simple runs: a smoke test of a second")
    parser.add_argument("--runs", type=int, default=None, help="runs (default 100)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes (default 500)")
    parser.add_argument("--simple-runs", type=int, default=None,
                        help="runs timed with the simple loop (default 5), then extrapolated")
    args = parser.parse_args(argv)
    runs = args.runs or (10 if args.quick else 100)
    episodes = args.episodes or (50 if args.quick else 500)
    simple_runs = min(args.simple_runs or (2 if args.quick else 5), runs)
    repeats = 1 if args.quick else 3

    env = gym.make("CliffWalking-v1")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"Tabular Q-learning benchmark: CliffWalking-v1 (S&B Example 6.6), alpha={ALPHA}, "
          f"epsilon={EPSILON}, gamma={GAMMA}, {runs} runs x {episodes} episodes, seed {SEED}"
          f"{' (--quick)' if args.quick else ''}")
    print(f"numpy {np.__version__}, gymnasium {gym.__version__}, Python "
          f"{sys.version.split()[0]}, {os.cpu_count()} CPUs, load average {load:.2f}")
    print()

    many, t_vec = time_vectorised(env, runs, episodes, repeats)
    singles, t_single = time_simple(env, episodes, many.seeds[:simple_runs])
    per_run = float(np.mean(t_single))
    t_simple_all = per_run * runs

    vec_eps = runs * episodes / t_vec
    simple_eps = episodes / per_run
    ratio = t_simple_all / t_vec
    steps = int(many.lengths.sum())
    print(f"{'runner':<44} {'time':>10} {'episodes/s':>12} {'steps/s':>11}")
    print("-" * 80)
    print(f"{f'vectorised run_many, {runs} runs (best of {repeats})':<44} {t_vec:>9.2f}s "
          f"{vec_eps:>12,.0f} {steps / t_vec:>11,.0f}")
    simple_steps = sum(int(r.lengths.sum()) for r in singles)
    label = f"simple loop on gym env, {runs} runs" + ("" if simple_runs == runs
                                                      else " (extrap.*)")
    print(f"{label:<44} {t_simple_all:>9.2f}s {simple_eps:>12,.0f} "
          f"{simple_steps / sum(t_single):>11,.0f}")
    if simple_runs < runs:
        print(f"* the simple loop was timed on the first {simple_runs} of the {runs} runs "
              f"({', '.join(f'{s:.2f}' for s in t_single)} s each) and extrapolated as "
              f"{per_run:.2f} s per run x {runs} runs.")
    print()
    last = min(100, episodes)
    print(f"mean return over the last {last} episodes: vectorised "
          f"{many.returns[:, -last:].mean():.2f} (all runs), simple loop "
          f"{np.mean([r.returns[-last:].mean() for r in singles]):.2f} ({simple_runs} runs); "
          "S&B Figure 6.4: about -50")
    same = all(np.array_equal(r.Q, many.Q[i]) and np.array_equal(r.returns, many.returns[i])
               and np.array_equal(r.lengths, many.lengths[i]) for i, r in enumerate(singles))
    print(f"simple-loop runs identical to the vectorised runs with the same seeds (Q, returns, "
          f"lengths, bit for bit): {'yes' if same else 'NO'}  [{'PASS' if same else 'FAIL'}]")
    verdict = ("PASS" if ratio >= TARGET_RATIO else "FAIL") if not args.quick else \
        "not checked with --quick: 10 runs are too few to amortise numpy's overhead"
    print(f"speed-up of the vectorised runner: {ratio:,.1f}x (target >= {TARGET_RATIO:.0f}x)  "
          f"[{verdict}]")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
