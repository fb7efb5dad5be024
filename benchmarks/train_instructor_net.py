"""Train the instructor's DeepTraffic net and evaluate it (about 15-20 minutes on 2 cores).

Run from the repository root::

    .venv/bin/python benchmarks/train_instructor_net.py --out instructor_net.pt [--seed 0]

It trains ``coursekit.deeptraffic.brain.instructor_config()`` with the modern options
(``faithful=False``), keeping the net that scores best on validation roads of its own every
100,000 decisions (never the evaluation's roads), saves it, and prints its 500 x 2000 score
in fast and in exact mode. Measured on a 2-core machine shared with other jobs: 1020 to 1230 s
of training; seeds 0, 1, 2 score 72.11, 72.10, 72.14 mph fast; seeds 0 and 1 score 71.32 and
72.05 mph exact. The net of seed 1 (best validation score, 73.2) is
``benchmarks/instructor_net.pt``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

try:
    import coursekit  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coursekit.deeptraffic import evaluate, train
from coursekit.deeptraffic.brain import instructor_config


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="instructor_net.pt", help="net file to write")
    parser.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    args = parser.parse_args(argv)
    agent = train(instructor_config(), seed=args.seed, faithful=False, keep_best=100_000,
                  validation_runs=100, checkpoint=args.out, checkpoint_every=100_000)
    agent.save(args.out)
    print(f"trained in {agent.record['seconds_total']:.0f} s; validation scores "
          f"{agent.record['validation']}; wrote {args.out}")
    for mode in ("fast", "exact"):
        result = evaluate(agent, mode=mode, progress=True)
        print(f"{mode:5s} mode: {result.score:.2f} mph (mean {result.mean:.2f}, "
              f"{result.seconds:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
