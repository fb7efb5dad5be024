"""Benchmark: grading and the DeepTraffic leaderboard on a Dask LocalCluster, against local runs.

Run from the repository root (needs ``coursekit[cluster]``)::

    .venv/bin/python benchmarks/bench_cluster.py            # 8 notebooks, 8 nets (minutes)
    .venv/bin/python benchmarks/bench_cluster.py --quick    # 4 notebooks, 4 nets, short runs

What it measures, wall time and throughput:

* Grading Lab 1: ``--notebooks`` copies of the instructor's solution and of a partial
  submission, graded locally (``grade``, 1 and 2 threads) and on a LocalCluster of 1 and 2
  workers (``grade_on_cluster``); submissions/s.
* The leaderboard: ``--nets`` untrained nets of one game, exact mode, ``--runs`` x 2000
  frames (the full protocol is 500 x 2000), locally (``leaderboard(workers=...)``) and on a
  LocalCluster of 1 and 2 workers; nets/s.
* A projection for a course: 2,000 notebooks and 1,000 nets (full protocol) on N machines of
  ``--cores`` cores each, from the measured cost of one task on one worker (cluster of 1,
  which includes the scheduling overhead), assuming the tasks spread evenly and one task per
  core. On this 2-core machine shared with others the 2-worker figures say little about
  scaling (the workers compete for the same cores); the per-task cost is what carries over.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

try:
    import coursekit  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch

from coursekit.deeptraffic import Agent, default_config
from coursekit.deeptraffic.brain import build_network
from coursekit.deeptraffic.leaderboard import evaluate_group, leaderboard
from coursekit.grading import GradeOptions, grade
from coursekit.grading.remote import grade_on_cluster

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab1_mdp.ipynb"
PARTIAL = ROOT / "tests" / "fixtures" / "lab1" / "partial_q1_q3_q6a.ipynb"
# Generous limits: on a loaded machine a slow cell must not time out in one run only.
OPTIONS = GradeOptions(timeout=900, cell_timeout=600, memory=1024, seed=0)
COURSE_NOTEBOOKS, COURSE_NETS, FULL_FRAMES = 2000, 1000, 500 * 2000


def _timed(fn):
    start, cpu = time.perf_counter(), time.process_time()
    result = fn()
    return result, time.perf_counter() - start, time.process_time() - cpu


def bench_grading(n: int, work: Path) -> dict:
    subs = work / "notebooks"
    subs.mkdir()
    for i in range(n):
        shutil.copy(SOLUTION if i % 2 == 0 else PARTIAL, subs / f"student{i:03d}.ipynb")
    runs = {}
    for name, run in (
            ("local, 1 thread", lambda out: grade(str(SOLUTION), subs, out, workers=1,
                                                  options=OPTIONS, progress=False)),
            ("local, 2 threads", lambda out: grade(str(SOLUTION), subs, out, workers=2,
                                                   options=OPTIONS, progress=False)),
            ("LocalCluster, 1 worker", lambda out: grade_on_cluster(
                str(SOLUTION), subs, out, "local:1", options=OPTIONS, progress=False)),
            ("LocalCluster, 2 workers", lambda out: grade_on_cluster(
                str(SOLUTION), subs, out, "local:2", options=OPTIONS, progress=False))):
        out = work / f"grades-{len(runs)}"
        records, wall, _ = _timed(lambda r=run, o=out: r(o))
        runs[name] = {"wall": wall, "rate": n / wall,
                      "grades": (out / "grades.csv").read_text(), "total": len(records),
                      "task": sum(r["seconds"] for r in records) / len(records)}
    return runs


def bench_nets(n: int, runs: int, work: Path) -> dict:
    subs = work / "nets"
    subs.mkdir()
    cfg = default_config()
    for i in range(n):
        Agent(cfg, build_network(cfg, torch.Generator().manual_seed(i)),
              record={"mph": [50.0]}).save(subs / f"net{i:03d}.pt")
    settings = {"mode": "exact", "runs": runs, "frames": 2000, "group": max(1, n // 2),
                "progress": False}
    out = {}
    for name, kwargs in (("local, 1 process", {"workers": 1}),
                         ("local, 2 processes", {"workers": 2}),
                         ("LocalCluster, 1 worker", {"scheduler": "local:1"}),
                         ("LocalCluster, 2 workers", {"scheduler": "local:2"})):
        folder = work / f"board-{len(out)}"
        rows, wall, _ = _timed(lambda k=kwargs, f=folder: leaderboard(subs, f, **settings, **k))
        out[name] = {"wall": wall, "rate": n / wall, "scores": [r["score"] for r in rows]}
    # The cost of one net's evaluation itself (CPU, in this process), for the projection.
    nets = [(p.name, p.read_bytes()) for p in sorted(subs.iterdir())]
    _, _, cpu = _timed(lambda: evaluate_group(nets, runs, 2000, "exact"))
    out["task"] = cpu / n
    return out


def _table(title: str, runs: dict, unit: str, result: str) -> None:
    """Wall time and throughput per setting, and whether the results equal the first's."""
    print(f"\n{title}")
    print(f"{'':28s} {'wall s':>8s} {unit:>8s} {'same ' + result:>16s}")
    first = next(iter(runs.values()))[result]
    for name, r in runs.items():
        print(f"{name:28s} {r['wall']:8.1f} {r['rate']:8.3f} "
              f"{'yes' if r[result] == first else 'NO':>16s}")
        if r[result] != first:  # show what differs
            for a, b in zip(str(first).splitlines(), str(r[result]).splitlines()):
                if a != b:
                    print(f"    {a}\n != {b}")


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:6.2f} h" if seconds >= 3600 else f"{seconds / 60:6.1f} min"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a smoke test")
    parser.add_argument("--notebooks", type=int, default=None)
    parser.add_argument("--nets", type=int, default=None)
    parser.add_argument("--runs", type=int, default=None, help="runs per net (x 2000 frames)")
    parser.add_argument("--cores", type=int, default=2, help="cores per machine (projection)")
    args = parser.parse_args(argv)
    notebooks = args.notebooks or (4 if args.quick else 8)
    nets = args.nets or (4 if args.quick else 8)
    runs = args.runs or (4 if args.quick else 20)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"cluster benchmark, {os.cpu_count()} cores, load average {load:.1f} at the start")
    with tempfile.TemporaryDirectory(prefix="coursekit-bench-cluster-") as tmp:
        grading = bench_grading(notebooks, Path(tmp))
        boards = bench_nets(nets, runs, Path(tmp))
        net_task = boards.pop("task")
    end_load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")

    _table(f"Grading Lab 1: {notebooks} notebooks (half full marks, half partial)", grading,
           "subm./s", "grades")
    _table(f"Leaderboard: {nets} nets, exact mode, {runs} runs x 2000 frames each", boards,
           "nets/s", "scores")
    per_notebook = grading["LocalCluster, 1 worker"]["task"]
    per_net = net_task * FULL_FRAMES / (runs * 2000)
    print(f"\nProjection from the measured cost of a task: {per_notebook:.1f} s a notebook (its "
          f"sandbox's wall time on one worker), {per_net:.1f} s of CPU a net at the full "
          f"protocol (500 x 2000, exact, {nets} nets simulated together), {args.cores} cores "
          "per machine, one task per core, no scheduling overhead")
    print(f"{'machines':>9s} {f'{COURSE_NOTEBOOKS:,} notebooks':>17s} {f'{COURSE_NETS:,} nets':>12s}")
    for machines in (1, 2, 4, 8, 16, 32, 64):
        slots = machines * args.cores
        print(f"{machines:9d} {_hours(COURSE_NOTEBOOKS * per_notebook / slots):>17s} "
              f"{_hours(COURSE_NETS * per_net / slots):>12s}")
    print(f"\nload average {end_load:.1f} at the end (2 cores shared: wall times are noisy)")
    same = all(r["grades"] == grading["local, 1 thread"]["grades"] for r in grading.values()) \
        and all(r["scores"] == boards["local, 1 process"]["scores"] for r in boards.values())
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
