"""Benchmark: coursekit.driving steps per second with the camera, against Gymnasium's CarRacing.

Run from the repository root::

    .venv/bin/python benchmarks/bench_driving.py            # about a minute
    .venv/bin/python benchmarks/bench_driving.py --quick    # shorter, a smoke test
    .venv/bin/python benchmarks/bench_driving.py --baseline DIR  # also time an older copy

``--baseline DIR`` times the coursekit package found in DIR (a copy of the code before an
optimisation) in subprocesses, alternating with this one's, and prints both ratios to
CarRacing-v3 measured in the same run (the machine is shared and noisy).

What it measures (CPU time, ``time.process_time``, and wall time; one process):

* ``DrivingEnv("camera")``: one car, a 32 x 64 camera, Gymnasium's API, steps per second.
  The actions are recorded expert commands with noise (so the car stays on the road for
  whole episodes, like a trained policy) and episodes are reset when they end, inside the
  timing.
* ``VectorDrivingEnv(64, "camera")``: 64 cars in lock-step; car-steps per second (64 x steps /
  s), autoresets included.
* The bare simulation (``DrivingSim.step`` + ``Camera.observe``) for 1 and 64 cars, to see the
  cost of the Gymnasium layer.
* Gymnasium's ``CarRacing-v3`` (96 x 96 RGB pixels from Box2D and pygame; install with
  ``pip install box2d pygame``), random gas/steering actions, when it is installed; otherwise
  a note. Then the ratios.

Targets (issue 7): one car at least 100x CarRacing-v3, 64 cars at least 1000x in aggregate.
They are reported, not enforced: the machine is shared and noisy; ratios measured in the same
run say more than absolute numbers.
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

from coursekit.driving import Camera, DrivingEnv, DrivingSim, VectorDrivingEnv, expert_steering
from coursekit.driving.tracks import training_tracks


def _actions(n_cars: int, steps: int, seed: int = 0) -> np.ndarray:
    """Expert commands of a car driving the training tracks, plus noise: (steps, n_cars)."""
    sim = DrivingSim(training_tracks(16), n_cars=n_cars, max_steps=10**9)
    sim.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = np.empty((steps, n_cars))
    for i in range(steps):
        out[i] = expert_steering(sim)
        sim.step(out[i])
        if sim.done.any():
            sim.reset(rng, cars=sim.done)
    return np.clip(out + 0.05 * rng.standard_normal(out.shape), -1, 1)


def _timed(run, seconds: float) -> tuple[float, float, int]:
    """Call run() until `seconds` of wall time have passed: (cpu s, wall s, calls)."""
    run()  # warm up
    calls, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < seconds:
        run()
        calls += 1
    return time.process_time() - cpu0, time.perf_counter() - wall0, calls


def bench_env(seconds: float) -> dict:
    env = DrivingEnv("camera", seed=0)
    env.reset()
    acts = _actions(1, 2000)[:, :, None].astype(np.float32)  # (steps, 1, 1)
    state = {"i": 0}

    def run():  # 100 steps
        for _ in range(100):
            i = state["i"] = (state["i"] + 1) % len(acts)
            _, _, terminated, truncated, _ = env.step(acts[i, 0])
            if terminated or truncated:
                env.reset()

    cpu, wall, calls = _timed(run, seconds)
    return {"cpu": 100 * calls / cpu, "wall": 100 * calls / wall}


def bench_vector(n_cars: int, seconds: float) -> dict:
    env = VectorDrivingEnv(n_cars, observation="camera", seed=0)
    env.reset()
    acts = _actions(n_cars, 500)[:, :, None]
    state = {"i": 0}

    def run():  # 10 steps
        for _ in range(10):
            i = state["i"] = (state["i"] + 1) % len(acts)
            env.step(acts[i])

    cpu, wall, calls = _timed(run, seconds)
    return {"cpu": n_cars * 10 * calls / cpu, "wall": n_cars * 10 * calls / wall}


def bench_sim(n_cars: int, seconds: float) -> dict:
    sim = DrivingSim(training_tracks(16), n_cars=n_cars, max_steps=10**9)
    rng = np.random.default_rng(0)
    sim.reset(rng)
    cam = Camera()
    acts = _actions(n_cars, 500)

    state = {"i": 0}

    def run():  # 10 steps
        for _ in range(10):
            i = state["i"] = (state["i"] + 1) % len(acts)
            sim.step(acts[i])
            cam.observe(sim)
            if sim.done.any():
                sim.reset(rng, cars=sim.done)

    cpu, wall, calls = _timed(run, seconds)
    return {"cpu": n_cars * 10 * calls / cpu, "wall": n_cars * 10 * calls / wall}


def bench_car_racing(seconds: float) -> dict | None:
    import gymnasium as gym

    try:
        env = gym.make("CarRacing-v3")
        env.reset(seed=0)
    except (ImportError, gym.error.Error) as exc:  # DependencyNotInstalled: no box2d/pygame
        print(f"note: CarRacing-v3 is not available ({type(exc).__name__}: {exc}); install "
              f"box2d and pygame into the venv to compare (pip install box2d pygame)")
        return None
    rng = np.random.default_rng(0)
    acts = np.column_stack([rng.uniform(-1, 1, 1000), rng.uniform(0, 1, 1000),
                            np.zeros(1000)]).astype(np.float32)
    state = {"i": 0}

    def run():  # 10 steps
        for _ in range(10):
            i = state["i"] = (state["i"] + 1) % len(acts)
            _, _, terminated, truncated, _ = env.step(acts[i])
            if terminated or truncated:
                env.reset()

    cpu, wall, calls = _timed(run, seconds)
    env.close()
    return {"cpu": 10 * calls / cpu, "wall": 10 * calls / wall}


def _in_subprocess(directory: str, what: str, seconds: float) -> dict:
    """``bench_env`` or ``bench_vector`` of the coursekit package in ``directory``."""
    env = dict(os.environ, PYTHONPATH=str(Path(directory).resolve()))
    done = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--one", what,
                           "--seconds", str(seconds)], env=env, cwd=directory,
                          capture_output=True, text=True, check=True)
    return dict(json.loads(done.stdout.strip().splitlines()[-1]),
                where=done.stderr.strip().splitlines()[-1])


_ONE = {"env": lambda s: bench_env(s), "vector": lambda s: bench_vector(64, s)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke test)")
    parser.add_argument("--baseline", metavar="DIR",
                        help="also time the coursekit package in DIR (before/after)")
    parser.add_argument("--one", choices=sorted(_ONE), help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:  # a subprocess of --baseline
        import coursekit

        print(coursekit.__file__, file=sys.stderr)
        print(json.dumps(_ONE[args.one](args.seconds)))
        return 0
    seconds = 0.3 if args.quick else 5.0
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"driving benchmark, {os.cpu_count()} cores, load average {load:.1f}")
    if args.baseline:
        # Alternate baseline and this code, twice, in fresh processes; keep each one's best.
        here = str(Path(__file__).resolve().parents[1])
        best = {}
        for _ in range(2):
            for who, directory in (("before", args.baseline), ("now", here)):
                for what in ("env", "vector"):
                    r = _in_subprocess(directory, what, seconds)
                    key = (who, what)
                    if key not in best or r["cpu"] > best[key]["cpu"]:
                        best[key] = r
        racing = bench_car_racing(seconds)
        print(f"before: {best[('before', 'env')]['where']}\nnow:    {best[('now', 'env')]['where']}")
        print(f"{'(best of 2, alternated)':40s} {'before':>10s} {'now':>10s} {'speed-up':>9s}")
        for what, name in (("env", "DrivingEnv, 1 car, camera (steps/s CPU)"),
                           ("vector", "VectorDrivingEnv, 64 cars (car-steps/s)")):
            old, new = best[("before", what)]["cpu"], best[("now", what)]["cpu"]
            print(f"{name:40s} {old:10,.0f} {new:10,.0f} {new / old:8.2f}x")
        if racing is not None:
            print(f"{'Gymnasium CarRacing-v3, 1 car':40s} {racing['cpu']:10,.0f}")
            for what, target in (("env", 100), ("vector", 1000)):
                old, new = best[("before", what)]["cpu"], best[("now", what)]["cpu"]
                print(f"ratio to CarRacing-v3, {what:6s}: before {old / racing['cpu']:.0f}x, "
                      f"now {new / racing['cpu']:.0f}x (target {target}x)")
        return 0

    rows = [("DrivingEnv, 1 car, camera 32x64", bench_env(seconds)),
            ("VectorDrivingEnv, 64 cars, camera", bench_vector(64, seconds)),
            ("DrivingSim + Camera, 1 car", bench_sim(1, seconds)),
            ("DrivingSim + Camera, 64 cars", bench_sim(64, seconds))]
    racing = bench_car_racing(seconds)
    if racing is not None:
        rows.append(("Gymnasium CarRacing-v3, 1 car", racing))
    print(f"{'':40s} {'steps/s (CPU)':>14s} {'steps/s (wall)':>15s}")
    for name, r in rows:
        print(f"{name:40s} {r['cpu']:14,.0f} {r['wall']:15,.0f}")
    if racing is not None:
        one, many = rows[0][1], rows[1][1]
        print(f"\nratio to CarRacing-v3 (CPU time): one car {one['cpu'] / racing['cpu']:.0f}x "
              f"(target 100x), 64 cars {many['cpu'] / racing['cpu']:.0f}x (target 1000x)")
    else:
        print("\nno ratio: CarRacing-v3 was not measured (it runs at well under 100 steps/s "
              "on this kind of machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
