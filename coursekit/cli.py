"""The ``coursekit`` command line: ``coursekit demo ...``, ``coursekit assign``, ``coursekit grade``."""

from __future__ import annotations

import argparse
import sys


def _demo(args) -> int:
    from coursekit import demos

    figure = {"step-rewards": demos.step_rewards_figure, "regimes": demos.regimes_figure}[args.name]
    path = figure(out=args.out)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coursekit", description="Reinforcement learning course kit: demos, labs, grading."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="render a lecture figure to a file")
    demo.add_argument("name", choices=["step-rewards", "regimes"], help="which figure")
    demo.add_argument("--out", required=True, help="output image file, e.g. figure.png")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
