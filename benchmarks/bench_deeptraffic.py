"""Benchmark: coursekit.deeptraffic speed, and the full exact check against the original.

Run from the repository root::

    .venv/bin/python benchmarks/bench_deeptraffic.py            # everything (several minutes)
    .venv/bin/python benchmarks/bench_deeptraffic.py --quick    # small sizes, a smoke test

What it measures
----------------
* Frames per second of ``Simulation.frame`` (constant policy "no action") for 1, 64 and 500
  roads: road-frames/s = roads x frames / s. CPU time (``time.process_time``) and wall time.
* The full 500 x 2000 evaluation of a constant policy (action 0) in fast mode and in exact
  mode, and of the course's default network (``trained_net_default.json``, 30 inputs, fc 10,
  relu, fc 5) in fast mode. The original JavaScript takes about 245 s for the 500 x 2000
  evaluation (about 4,000 frames/s); targets: fast mode under 2.5 s (100x), exact mode under
  49 s (5x).
* Exact check: the 500 run scores of the three fixture policies (0, 2, 3; three chains
  advancing together) against the original's, and the fast-mode scores against the original's.

``main(argv)`` returns 0 when every exact check passed, 1 otherwise (speed targets are
reported, not enforced: they depend on the machine and its load).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

try:
    import coursekit  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coursekit.deeptraffic import Simulation, evaluate, evaluate_many

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "deeptraffic"
POLICIES = {"a0_other0.json": 0, "a2_other0.json": 2, "a3_other0.json": 3}
ORIGINAL_SECONDS = 245.0
FAST_TARGET, EXACT_TARGET = ORIGINAL_SECONDS / 100, ORIGINAL_SECONDS / 5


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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a smoke test")
    args = parser.parse_args(argv)
    quick = args.quick
    runs, frames = (10, 300) if quick else (500, 2000)
    ok = True
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"DeepTraffic benchmark ({'quick' if quick else 'full'}), {os.cpu_count()} cores, "
          f"load average {load:.1f}")

    print("\nSimulation.frame, constant policy")
    print(f"{'roads':>6} {'road-frames/s (cpu)':>20} {'(wall)':>10}")
    for n_roads in (1, 64, 500):
        n_frames = (50 if quick else 1000) if n_roads > 1 else (200 if quick else 5000)
        cpu_rate, wall_rate = frames_per_second(n_roads, n_frames)
        print(f"{n_roads:>6} {cpu_rate:>20,.0f} {wall_rate:>10,.0f}")

    print(f"\nEvaluation {runs} runs x {frames} frames "
          f"(original: about {ORIGINAL_SECONDS:.0f} s for 500 x 2000)")
    print(f"{'what':<34} {'score':>6} {'mean':>7} {'cpu s':>7} {'wall s':>7} {'target':>8}")

    def row(what, res, cpu, wall, target=None):
        tgt = f"< {target:.1f}" if target else ""
        print(f"{what:<34} {res.score:>6.2f} {res.mean:>7.3f} {cpu:>7.1f} {wall:>7.1f} {tgt:>8}")

    res, cpu, wall = timed(lambda: evaluate(0, runs=runs, frames=frames, mode="fast"))
    row("fast, constant 0", res, cpu, wall, FAST_TARGET)
    net = FIXTURES / "trained_net_default.json"
    res, cpu, wall = timed(lambda: evaluate(net, runs=runs, frames=frames, mode="fast"))
    row("fast, default network", res, cpu, wall, FAST_TARGET)
    res, cpu, wall = timed(lambda: evaluate(0, runs=runs, frames=frames, mode="exact"))
    row("exact, constant 0", res, cpu, wall, EXACT_TARGET)

    print("\nExact check against the original (three chains together)")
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
