"""Benchmark: coursekit.deeptraffic speed, and the full exact check against the original.

Run from the repository root::

    .venv/bin/python benchmarks/bench_deeptraffic.py            # everything (several minutes)
    .venv/bin/python benchmarks/bench_deeptraffic.py --quick    # small sizes, a smoke test
    .venv/bin/python benchmarks/bench_deeptraffic.py --baseline DIR  # also time an older copy

The speed part is measured for each of ``Simulation``'s engines (numpy's, and the compiled
one when numba is installed: ``coursekit[fast]``), each in a subprocess of its own.
``--baseline DIR`` times it once more, in a subprocess that imports the ``coursekit`` package
found in DIR (for instance a copy of the code before an optimisation), and prints the ratios:
on a shared, noisy machine ratios measured in one run say more than absolute times.
``--repeat N`` measures every copy and engine N times, alternating, and keeps each one's best
(the load changes from minute to minute; alternating exposes them to it alike).

What it measures
----------------
* Frames per second of ``Simulation.frame`` (constant policy "no action") for 1, 64 and 500
  roads: road-frames/s = roads x frames / s. CPU time (``time.process_time``) and wall time.
  The first frame of a process is timed apart ("first frame"): for the compiled engine it
  includes importing numba and loading the compiled loop from numba's cache (or compiling it,
  the first time after an install); the figures after it do not.
* The full 500 x 2000 evaluation of a constant policy (action 0) in fast mode and in exact
  mode, and of the course's default network (``trained_net_default.json``, 30 inputs, fc 10,
  relu, fc 5) in fast mode. The original JavaScript takes about 245 s for the 500 x 2000
  evaluation (about 4,000 frames/s; 170-250 s measured); targets (issue 16): fast mode at least
  300x the original (under 0.82 s of CPU), exact mode at least 10x (under 24.5 s). The column
  "x orig" is 245 s over the CPU time.
* Exact check: the 500 run scores of the three fixture policies (0, 2, 3; three chains
  advancing together) against the original's, and the fast-mode scores against the original's.
  Exact mode runs its chains on ``Simulation`` (one road per chain) when the compiled engine
  is there, else a few chains on the plain-Python engine (``exact.py``); ``--simulation-chains``
  runs them on ``Simulation`` in any case. With ``COURSEKIT_DEEPTRAFFIC_ENGINE`` (numpy or
  compiled) every engine can be checked on all 1500 runs.

``main(argv)`` returns 0 when every exact check passed, 1 otherwise (speed targets are
reported, not enforced: they depend on the machine and its load).
"""

from __future__ import annotations

import argparse
import importlib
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

try:
    from coursekit.deeptraffic import compiled
    from coursekit.deeptraffic.sim import ENGINES
except ImportError:  # an older copy (--baseline) with numpy's engine only
    compiled, ENGINES = None, ("numpy",)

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


def first_frame() -> tuple[float, float]:
    """CPU and wall seconds of a process's first ``Simulation`` reset and frame (for the
    compiled engine: numba's import and the loops' loading or compiling)."""
    def first():
        sim = Simulation(1)
        sim.reset([1], np.random.default_rng(0).random((1, 40)))
        sim.frame(no_action)

    _, cpu, wall = timed(first)
    return cpu, wall


def speeds(quick: bool) -> dict:
    """The speed measurements (CPU seconds and road-frames/s of this process's coursekit)."""
    runs, frames = (10, 300) if quick else (500, 2000)
    out = {"engine": getattr(Simulation(1), "engine", "numpy"), "first frame": first_frame()}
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


def subprocess_speeds(quick: bool, engine: str, directory: str | None = None) -> dict:
    """``speeds`` of ``engine``, measured in a subprocess, of the coursekit package in
    ``directory`` (default: this one)."""
    env = dict(os.environ, COURSEKIT_DEEPTRAFFIC_ENGINE=engine)
    if directory is not None:
        env["PYTHONPATH"] = str(Path(directory).resolve())
    cwd = directory or ROOT
    args = [sys.executable, str(Path(__file__).resolve()), "--speeds-json"] + (["--quick"] if quick else [])
    done = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def where_is_coursekit(directory: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(Path(directory).resolve()))
    code = "import sys, coursekit; print(coursekit.__file__, file=sys.stderr)"
    return subprocess.run([sys.executable, "-c", code], env=env, cwd=directory,
                          capture_output=True, text=True, check=True).stderr.strip()


def best_of(measurements: list[dict]) -> dict:
    """Per measurement, the best of several: the highest frame rate, the least CPU time."""
    out = {}
    for key in measurements[0]:
        if key == "engine":
            out[key] = measurements[0][key]
        elif key == "first frame":
            out[key] = min((m[key] for m in measurements), key=lambda v: v[0])
        elif key.startswith("fps"):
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
                        help="measure every copy and engine N times, alternating; keep the best")
    parser.add_argument("--simulation-chains", "--numpy-chains", action="store_true",
                        help="run the exact check on Simulation (the many-policy engine)")
    parser.add_argument("--speeds-json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    quick = args.quick
    if args.speeds_json:  # a subprocess measuring one copy and engine
        print(json.dumps(speeds(quick)))
        return 0
    runs, frames = (10, 300) if quick else (500, 2000)
    ok = True
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"DeepTraffic benchmark ({'quick' if quick else 'full'}), {os.cpu_count()} cores, "
          f"load average {load:.1f}")
    engines = [e for e in ENGINES if e == "numpy" or not compiled.unavailable()]
    if "compiled" not in engines:
        print(f"(the compiled engine is not measured: {compiled.unavailable()}; "
              "pip install 'coursekit[fast]')")
    before, now = [], {e: [] for e in engines}
    if args.baseline:
        print(f"baseline: {where_is_coursekit(args.baseline)}")
    for _ in range(max(1, args.repeat)):
        if args.baseline:  # (the copy before issue 16's work has numpy's engine only)
            before.append(subprocess_speeds(quick, "numpy", args.baseline))
        for e in engines:
            now[e].append(subprocess_speeds(quick, e))
    before = best_of(before) if before else None
    now = {e: best_of(m) for e, m in now.items()}
    if args.repeat > 1:
        print(f"(best of {args.repeat} alternating measurements of each)")
    columns = ([("before", before)] if before else []) + [(e, now[e]) for e in engines]

    print("\nSimulation.frame, constant policy: road-frames/s (cpu), and the speed-up against "
          + ("the baseline" if before else "numpy's engine"))
    reference = before or now["numpy"]
    print(f"{'roads':>6}" + "".join(f" {name:>12}" for name, _ in columns)
          + "".join(f" {name + ' x':>11}" for name, _ in columns if _ is not reference))
    for n_roads in (1, 64, 500):
        rates = [m[f"fps {n_roads}"][0] for _, m in columns]
        ref = reference[f"fps {n_roads}"][0]
        print(f"{n_roads:>6}" + "".join(f" {r:>12,.0f}" for r in rates)
              + "".join(f" {m[f'fps {n_roads}'][0] / ref:>10.2f}x" for _, m in columns
                        if m is not reference))
    print("first frame of a process (cpu s, wall s): "
          + ", ".join(f"{name} {m['first frame'][0]:.2f}, {m['first frame'][1]:.2f}"
                      for name, m in columns))

    print(f"\nEvaluation {runs} runs x {frames} frames "
          f"(original: about {ORIGINAL_SECONDS:.0f} s for 500 x 2000); cpu s and x the original")
    print(f"{'what':<24} {'score':>6} {'target':>8}"
          + "".join(f" {name:>9} {'x orig':>7}" for name, _ in columns)
          + "".join(f" {name + ' x':>11}" for name, _ in columns if _ is not reference))
    for what, target in (("fast, constant 0", FAST_TARGET), ("fast, default network", FAST_TARGET),
                         ("exact, constant 0", EXACT_TARGET)):
        score = columns[-1][1][what][0]
        line = f"{what:<24} {score:>6.2f} {f'< {target:.2f}':>8}"
        for _, m in columns:
            cpu = m[what][2]
            line += f" {cpu:>9.2f} {ORIGINAL_SECONDS / cpu * runs * frames / 1e6:>6.0f}x"
        line += "".join(f" {reference[what][2] / m[what][2]:>10.2f}x" for _, m in columns
                        if m is not reference)
        if any(m[what][:2] != columns[-1][1][what][:2] for _, m in columns):
            line += "  SCORE CHANGED"
            ok = False
        print(line)

    on_simulation = args.simulation_chains or Simulation(1).engine == "compiled"
    engine = (f"Simulation, {Simulation(1).engine} engine" if on_simulation
              else "plain-Python engine")
    print(f"\nExact check against the original (three chains together, {engine})")
    if args.simulation_chains:
        # (the module, not the function of the same name that the package exports)
        evaluate_module = importlib.import_module("coursekit.deeptraffic.evaluate")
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
