"""Benchmark: DeepTraffic training speed, and the course's default network end to end.

Run from the repository root::

    .venv/bin/python benchmarks/bench_deeptraffic_train.py            # about 3 to 5 minutes
    .venv/bin/python benchmarks/bench_deeptraffic_train.py --quick    # a smoke test
    .venv/bin/python benchmarks/bench_deeptraffic_train.py --seeds 0 1 2 3 4
    .venv/bin/python benchmarks/bench_deeptraffic_train.py --lab3   # Lab 3's solution, seeds 0-3

What it measures
----------------
* Decisions per second of training the course's default network (30 inputs, fc 10 relu, fc 5;
  one decision = 30 frames of the game plus the learner's work), measured over the first
  ``--decisions`` decisions after the memory has passed start_learn_threshold (so every
  decision includes its SGD step):

  - faithful, 1 road: the original's loop exactly (one road, one SGD step per decision);
  - faithful, 32 roads: the same learning, experience collected on 32 roads at once;
  - batched (modern), 64 roads: Adam, 2 SGD steps of batch 64 per 64 decisions.

* The default network trained for the original's 30000 iterations in faithful mode (32 roads)
  for each seed, then evaluated with the 500 x 2000 protocol (fast mode): training and
  evaluation seconds and the score. The original JavaScript takes about 375 s to train and
  245 s to evaluate on this kind of machine, and scores about 66 mph; the target is at least
  20x faster for the same work.

* ``--lab3``: Lab 3's solution config (read from the solution notebook's config cell), trained
  as the notebook trains it (``LAB3_TRAIN``) for each of ``--seeds`` (default 0 1 2 3) and
  scored as the grader scores it (500 x 2000, fast mode, seed 0): the seed -> mph table the
  notebook, ``coursekit.labs.lab3`` and ``tests/test_lab3.py`` quote, with CPU seconds
  (``time.process_time``, which other jobs on the machine do not inflate much) and wall
  seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

try:
    import coursekit  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coursekit.deeptraffic import default_config, evaluate, train

ORIGINAL_TRAIN, ORIGINAL_EVAL, ORIGINAL_SCORE = 375.0, 245.0, "66-67"
LAB3 = Path(__file__).resolve().parents[1] / "solutions" / "lab3_deeptraffic.ipynb"
#: How the Lab 3 solution trains its config (the notebook's training cell says the same).
LAB3_TRAIN = {"faithful": False}


def lab3_config():
    """The config of Lab 3's solution notebook: its config cell run without the print."""
    cells = json.loads(LAB3.read_text())["cells"]
    source = next("".join(c["source"]) for c in cells if c["cell_type"] == "code"
                  and "config = default_config(" in "".join(c["source"]))
    namespace = {"default_config": default_config}
    exec(source.split("\nprint(")[0], namespace)  # noqa: S102 -- our own notebook, not a submission
    return namespace["config"]


def lab3_table(seeds) -> int:
    """Train Lab 3's solution config for each seed as the notebook does; print the table."""
    config = lab3_config()
    call = ", ".join(f"{k}={v!r}" for k, v in LAB3_TRAIN.items())
    print(f"Lab 3's solution config, train(config, seed, {call}), then 500 x 2000 (fast, "
          f"seed 0); load average {os.getloadavg()[0]:.1f} at the start:")
    print("| seed | mph | training CPU s | training wall s |\n|---:|---:|---:|---:|")
    scores = []
    for seed in seeds:
        cpu, wall = time.process_time(), time.perf_counter()
        agent = train(config, seed=seed, progress=False, **LAB3_TRAIN)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        scores.append(evaluate(agent, config=config.game, runs=500, frames=2000, mode="fast",
                               seed=0).score)
        print(f"| {seed} | {scores[-1]:.2f} | {cpu:.0f} | {wall:.0f} |", flush=True)
    print(f"lowest {min(scores):.2f}, median {statistics.median(scores):.2f} mph")
    return 0


def decisions_per_second(decisions: int, n_roads: int, faithful: bool) -> float:
    """Decisions/s once learning runs: from the training record's clock, between the first
    record point past the warm-up and the last one (wall time)."""
    warm = 640  # past start_learn_threshold (500): every later decision learns
    changes = {} if faithful else {"optimizer": "adam", "updates_per_step": 2}
    config = default_config(train_iterations=warm + decisions, n_roads=n_roads, **changes)
    record = train(config, seed=0, faithful=faithful, progress=False, log_every=64).record
    decided, seconds = np.asarray(record["decisions"]), np.asarray(record["seconds"])
    first = int(np.searchsorted(decided, warm))
    return (decided[-1] - decided[first]) / (seconds[-1] - seconds[first])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a smoke test")
    parser.add_argument("--decisions", type=int, default=3000, help="decisions timed per mode")
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="training seeds (default 0 1 2; with --lab3, 0 1 2 3)")
    parser.add_argument("--lab3", action="store_true",
                        help="Lab 3's solution config: the seed -> mph table")
    args = parser.parse_args(argv)
    if args.lab3:
        return lab3_table(args.seeds or [0, 1, 2, 3])
    args.seeds = args.seeds or [0, 1, 2]
    decisions = 300 if args.quick else args.decisions

    print("Training speed, the course's default network (wall time):")
    for label, roads, faithful in [("faithful, 1 road (the original's loop)", 1, True),
                                   ("faithful, 32 roads", 32, True),
                                   ("batched (Adam, 2 updates per step), 64 roads", 64, False)]:
        rate = decisions_per_second(decisions, roads, faithful)
        print(f"  {label:48s} {rate:8.0f} decisions/s")

    iterations, runs = (3000, 50) if args.quick else (30000, 500)
    print(f"\nThe default network, {iterations} iterations (faithful, 32 roads), then "
          f"{runs} x 2000 evaluation (fast mode):")
    scores, totals = [], []
    for seed in args.seeds[:1] if args.quick else args.seeds:
        start = time.perf_counter()
        agent = train(default_config(train_iterations=iterations), seed=seed, progress=False)
        trained = time.perf_counter() - start
        result = evaluate(agent, runs=runs, mode="fast")
        scores.append(result.score)
        totals.append(trained + result.seconds)
        print(f"  seed {seed}: train {trained:6.1f} s, evaluate {result.seconds:5.1f} s, "
              f"score {result.score:.2f} mph")
    original = ORIGINAL_TRAIN + ORIGINAL_EVAL
    median_total = statistics.median(totals)
    if args.quick:
        print("  (quick mode: not the original's work, so no comparison)")
        return 0
    print(f"  median score {statistics.median(scores):.2f} mph (the original: about "
          f"{ORIGINAL_SCORE}); median time {median_total:.1f} s against the original's "
          f"about {original:.0f} s: {original / median_total:.1f}x (target 20x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
