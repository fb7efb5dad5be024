"""The ``coursekit`` command line: ``coursekit demo``, ``coursekit assign``, ``coursekit grade``."""

from __future__ import annotations

import argparse
import sys


def _demo(args) -> int:
    from coursekit import demos

    figure = {"step-rewards": demos.step_rewards_figure, "regimes": demos.regimes_figure}[args.name]
    path = figure(out=args.out)
    print(f"wrote {path}")
    return 0


def _assign(args) -> int:
    from coursekit.notebooks import AssignError, assign

    try:
        stale = assign(args.solutions, args.labs, check=args.check)
    except AssignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        if stale:
            print("out of date (run `coursekit assign`): " + ", ".join(stale), file=sys.stderr)
            return 1
        print("labs/ is up to date with solutions/")
        return 0
    print("wrote " + ", ".join(stale) if stale else "labs/ already up to date")
    return 0


def _grade(args) -> int:
    from coursekit.grading import GradeOptions, grade

    options = GradeOptions(timeout=args.timeout, memory=args.memory, seed=args.seed,
                           cell_timeout=args.cell_timeout or min(120.0, args.timeout),
                           sandbox=not args.no_sandbox)
    try:
        records = grade(args.lab, args.submissions, args.out, workers=args.workers,
                        options=options)
    except (FileNotFoundError, NotADirectoryError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    total = sum(r["total"] for r in records)
    print(f"graded {len(records)} submissions into {args.out}/ (grades.csv, results.json, "
          f"feedback/); mean {total / max(1, len(records)):.2f} points")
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

    assign = sub.add_parser("assign", help="generate labs/ (student notebooks) from solutions/")
    assign.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 if labs/ is out of date")
    assign.add_argument("--solutions", default="solutions", help="instructor notebooks folder")
    assign.add_argument("--labs", default="labs", help="student notebooks folder")
    assign.set_defaults(func=_assign)

    grade = sub.add_parser("grade", help="grade a folder of submitted notebooks")
    grade.add_argument("lab", help="solution notebook (solutions/lab1_mdp.ipynb) or lab name")
    grade.add_argument("submissions", help="folder of submitted .ipynb files")
    grade.add_argument("--out", required=True, help="folder for grades.csv, results.json, feedback/")
    grade.add_argument("--workers", type=int, default=2, help="submissions graded in parallel")
    grade.add_argument("--timeout", type=float, default=600.0,
                       help="wall-clock limit per submission, seconds (default 600)")
    grade.add_argument("--cell-timeout", type=float, default=None,
                       help="limit per cell and per check, seconds (default min(120, timeout))")
    grade.add_argument("--memory", type=int, default=2048, help="memory limit per kernel, MB")
    grade.add_argument("--seed", type=int, default=None,
                       help="seed of the hidden checks' inputs (default: fresh each run)")
    grade.add_argument("--no-sandbox", action="store_true",
                       help="run without bubblewrap even where it is available")
    grade.set_defaults(func=_grade)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
