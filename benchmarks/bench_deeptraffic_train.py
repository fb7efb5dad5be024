"""Benchmark: DeepTraffic training speed, and the course's default network end to end.

Run from the repository root::

    .venv/bin/python benchmarks/bench_deeptraffic_train.py            # about 3 to 5 minutes
    .venv/bin/python benchmarks/bench_deeptraffic_train.py --quick    # a smoke test
    .venv/bin/python benchmarks/bench_deeptraffic_train.py --seeds 0 1 2 3 4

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
"""

from __future__ import annotations

import argparse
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
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                        help="training seeds of the default network (default 0 1 2)")
    args = parser.parse_args(argv)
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
