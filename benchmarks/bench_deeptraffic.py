"""Benchmark: coursekit.deeptraffic speed, and the full exact check against the original.

Run from the repository root::

    .venv/bin/python benchmarks/bench_deeptraffic.py            # everything (several minutes)
    .venv/bin/python benchmarks/bench_deeptraffic.py --quick    # small sizes, a smoke test
    .venv/bin/python benchmarks/bench_deeptraffic.py --baseline DIR  # also time an older copy

``--baseline DIR`` times the speed part a second time, in a subprocess that imports the
``coursekit`` package found in DIR (for instance a copy of the code before an optimisation),
and prints both and their ratios: on a shared, noisy machine ratios measured in one run say more
than absolute times. ``--repeat N`` measures both N times, alternating, and keeps each one's
best (the load changes from minute to minute; alternating exposes both copies to it alike).

What it measures
----------------
* Frames per second of ``Simulation.frame`` (constant policy "no action") for 1, 64 and 500
  roads: road-frames/s = roads x frames / s. CPU time (``time.process_time``) and wall time.
* The full 500 x 2000 evaluation of a constant policy (action 0) in fast mode and in exact
  mode, and of the course's default network (``trained_net_default.json``, 30 inputs, fc 10,
  relu, fc 5) in fast mode. The original JavaScript takes about 245 s for the 500 x 2000
  evaluation (about 4,000 frames/s; 170-250 s measured); targets (issue 16): fast mode at least
  300x the original (under 0.82 s of CPU), exact mode at least 10x (under 24.5 s). The column
  "x orig" is 245 s over the CPU time.
* Exact check: the 500 run scores of the three fixture policies (0, 2, 3; three chains
  advancing together) against the original's, and the fast-mode scores against the original's.
  Exact mode runs a few chains on the plain-Python engine (``exact.py``); ``--numpy-chains``
  runs the check on numpy's ``Simulation`` instead (one road per chain, what ``evaluate_many``
  uses for many policies), so that both engines can be checked on all 1500 runs.

``main(argv)`` returns 0 when every exact check passed, 1 otherwise (speed targets are
reported, not enforced: they depend on the machine and its load).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

try:
    import coursekit  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coursekit.course import trained_net
from coursekit.deeptraffic import Simulation, evaluate, evaluate_many

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "deeptraffic"
POLICIES = {"a0_other0.json": 0, "a2_other0.json": 2, "a3_other0.json": 3}
ORIGINAL_SECONDS = 245.0
FAST_TARGET, EXACT_TARGET = ORIGINAL_SECONDS / 300, ORIGINAL_SECONDS / 10


def no_action(inputs):
    return np.zeros(len(inputs), dtype=np.int64)


def frames_per_second(n_roads: int, frames: int) -> tuple[float, float]:
    sim = Simulation(n_roads)
    sim.reset(np.arange(1, n_roads + 1), np.random.default_rng(0).random((n_roads, 40)))
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(20):  # warm up
            sim.frame(no_action)
        wall, cpu = time.perf_counter(), time.process_time()
        for _ in range(frames):
            sim.frame(no_action)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return n_roads * frames / cpu, n_roads * frames / wall


def timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn()
    return result, time.process_time() - cpu, time.perf_counter() - wall


def speeds(quick: bool) -> dict:
    """The speed measurements (CPU seconds and road-frames/s of this process's coursekit)."""
    runs, frames = (10, 300) if quick else (500, 2000)
    out = {}
    for n_roads in (1, 64, 500):
        n_frames = (50 if quick else 1000) if n_roads > 1 else (200 if quick else 5000)
        out[f"fps {n_roads}"] = frames_per_second(n_roads, n_frames)
    net = trained_net("default")
    for what, policy, mode in (("fast, constant 0", 0, "fast"),
                               ("fast, default network", net, "fast"),
                               ("exact, constant 0", 0, "exact")):
        res, cpu, wall = timed(lambda p=policy, m=mode: evaluate(p, runs=runs, frames=frames,
                                                                 mode=m))
        out[what] = (res.score, res.mean, cpu, wall)
    return out


def baseline_speeds(directory: str, quick: bool) -> dict:
    """``speeds`` of the coursekit package in ``directory``, measured in a subprocess."""
    env = dict(os.environ, PYTHONPATH=str(Path(directory).resolve()))
    args = [sys.executable, str(Path(__file__).resolve()), "--speeds-json"] + (["--quick"] if quick else [])
    code = ("import sys, coursekit; print(coursekit.__file__, file=sys.stderr)")
    where = subprocess.run([sys.executable, "-c", code], env=env, cwd=directory,
                           capture_output=True, text=True, check=True).stderr.strip()
    print(f"baseline: {where}")
    done = subprocess.run(args, env=env, cwd=directory, capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def best_of(measurements: list[dict]) -> dict:
    """Per measurement, the best of several: the highest frame rate, the least CPU time."""
    out = {}
    for key in measurements[0]:
        if key.startswith("fps"):
            out[key] = max((m[key] for m in measurements), key=lambda v: v[0])
        else:
            out[key] = min((m[key] for m in measurements), key=lambda v: v[2])
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a smoke test")
    parser.add_argument("--baseline", metavar="DIR",
                        help="also time the coursekit package in DIR (before/after)")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="with --baseline: measure both N times, alternating; keep the best")
    parser.add_argument("--numpy-chains", action="store_true",
                        help="run the exact check on numpy's Simulation (the many-policy engine)")
    parser.add_argument("--speeds-json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    quick = args.quick
    if args.speeds_json:  # the baseline subprocess
        print(json.dumps(speeds(quick)))
        return 0
    runs, frames = (10, 300) if quick else (500, 2000)
    ok = True
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"DeepTraffic benchmark ({'quick' if quick else 'full'}), {os.cpu_count()} cores, "
          f"load average {load:.1f}")
    before, now = [], []
    for _ in range(max(1, args.repeat) if args.baseline else 1):
        if args.baseline:
            before.append(baseline_speeds(args.baseline, quick))
        now.append(speeds(quick))
    before = best_of(before) if before else None
    now = best_of(now)
    if args.repeat > 1 and args.baseline:
        print(f"(best of {args.repeat} alternating measurements of each)")

    print("\nSimulation.frame, constant policy")
    print(f"{'roads':>6} {'road-frames/s (cpu)':>20} {'(wall)':>10}"
          + (f" {'before (cpu)':>13} {'speed-up':>9}" if before else ""))
    for n_roads in (1, 64, 500):
        cpu_rate, wall_rate = now[f"fps {n_roads}"]
        line = f"{n_roads:>6} {cpu_rate:>20,.0f} {wall_rate:>10,.0f}"
        if before:
            old = before[f"fps {n_roads}"][0]
            line += f" {old:>13,.0f} {cpu_rate / old:>8.2f}x"
        print(line)

    print(f"\nEvaluation {runs} runs x {frames} frames "
          f"(original: about {ORIGINAL_SECONDS:.0f} s for 500 x 2000)")
    print(f"{'what':<34} {'score':>6} {'mean':>7} {'cpu s':>7} {'wall s':>7} {'target':>8} "
          f"{'x orig':>7}" + (f" {'before':>7} {'x orig':>7} {'speed-up':>9}" if before else ""))
    for what, target in (("fast, constant 0", FAST_TARGET), ("fast, default network", FAST_TARGET),
                         ("exact, constant 0", EXACT_TARGET)):
        score, mean, cpu, wall = now[what]
        line = (f"{what:<34} {score:>6.2f} {mean:>7.3f} {cpu:>7.2f} {wall:>7.2f} "
                f"{f'< {target:.2f}':>8} {ORIGINAL_SECONDS / cpu * runs * frames / 1e6:>6.0f}x")
        if before:
            old_score, _, old_cpu, _ = before[what]
            line += (f" {old_cpu:>7.2f} {ORIGINAL_SECONDS / old_cpu * runs * frames / 1e6:>6.0f}x"
                     f" {old_cpu / cpu:>8.2f}x")
            if old_score != score:
                line += "  SCORE CHANGED"
                ok = False
        print(line)

    engine = "numpy Simulation" if args.numpy_chains else "plain-Python engine"
    print(f"\nExact check against the original (three chains together, {engine})")
    if args.numpy_chains:
        import coursekit.deeptraffic.evaluate as evaluate_module
        evaluate_module._PYTHON_CHAINS = 0
    results, cpu, wall = timed(lambda: evaluate_many(list(POLICIES.values()), runs=runs,
                                                     frames=frames, mode="exact"))
    fast = evaluate_many(list(POLICIES.values()), runs=runs, frames=frames, mode="fast")
    print(f"  ({cpu:.1f} s cpu, {wall:.1f} s wall for the three)")
    print(f"{'fixture':<16} {'equal runs':>11} {'score':>6} {'orig':>6} {'fast':>6} "
          f"{'fast-orig':>9} {'3 SE':>5}")
    for (name, _), exact, fst in zip(POLICIES.items(), results, fast):
        original = json.loads((FIXTURES / name).read_text())
        if frames == original["frames"]:
            expected = np.array(original["per_run_scores"][:runs])
            equal = int(np.sum(exact.per_run_scores == expected))
            ok &= equal == runs
            orig_score = original["score"] if runs == original["runs"] else float("nan")
            se = 1.2533 * np.sqrt(fst.std**2 / runs + np.var(expected, ddof=1) / runs)
        else:  # quick mode runs shorter runs: nothing to compare with
            equal, orig_score, se = -1, float("nan"), float("nan")
        print(f"{name:<16} {equal:>5}/{runs:<5} {exact.score:>6.2f} {orig_score:>6.2f} "
              f"{fst.score:>6.2f} {fst.score - orig_score:>+9.2f} {3 * se:>5.2f}")
    print("\nall exact checks passed" if ok else "\nSOME EXACT CHECKS FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
