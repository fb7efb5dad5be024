"""The ``coursekit`` command line (also ``python -m coursekit``): ``coursekit init``,
``coursekit demo``, ``coursekit assign``, ``coursekit grade``,
``coursekit deeptraffic watch|evaluate|train|leaderboard``, ``coursekit driving watch``.

Bad input ends in one line ``error: what was wrong and what was expected`` and exit status 2.
Progress bars show only when stderr is a terminal, and never with ``--no-progress``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from coursekit import __version__


def _progress(args) -> bool:
    """Progress bars: on in a terminal, off in logs (stderr not a terminal) or --no-progress."""
    return not args.no_progress and sys.stderr.isatty()


def check_output_path(path: str, allowed, what: str) -> None:
    """An ``--out`` file: its extension one of ``allowed`` and its folder there (a ValueError
    saying what was expected)."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in allowed:
        raise ValueError(f"--out must be {what}, got {path!r}")
    if not Path(path).parent.is_dir():
        raise ValueError(f"--out {path!r}: no such folder {str(Path(path).parent)!r}")


def _init(args) -> int:
    from coursekit.course import init_course

    try:
        done = init_course(args.folder, kernel=not args.no_kernel)
    except OSError as exc:  # a missing package folder, a file in the way, no permission
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"copied {len(done['copied'])} notebooks into {args.folder}/labs and "
          f"{args.folder}/lectures" + (f", kept {len(done['kept'])} already there"
                                       if done["kept"] else ""))
    if "kernel" in done:
        print(f"registered the Jupyter kernel 'coursekit' ({done['kernel'][0]})")
    return 0


def _demo(args) -> int:
    from matplotlib.figure import Figure

    from coursekit import gridworld_demos

    formats = Figure().canvas.get_supported_filetypes()
    try:
        check_output_path(args.out, formats, "an image file matplotlib writes (" +
                      ", ".join(f".{f}" for f in sorted(formats)) + ")")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    figure = {"step-rewards": gridworld_demos.step_rewards_figure,
              "regimes": gridworld_demos.regimes_figure}[args.name]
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
    from coursekit.grading import GradeOptions, grade, resolve_lab

    options = GradeOptions(timeout=args.timeout, memory=args.memory, seed=args.seed,
                           cell_timeout=args.cell_timeout or min(120.0, args.timeout),
                           sandbox=not args.no_sandbox)
    try:
        lab = str(resolve_lab(args.lab, args.solutions))
        if args.scheduler:
            from coursekit.grading.remote import grade_on_cluster

            records = grade_on_cluster(lab, args.submissions, args.out, args.scheduler,
                                       options=options, progress=_progress(args))
        else:
            records = grade(lab, args.submissions, args.out, workers=args.workers,
                            options=options, progress=_progress(args))
    except (FileNotFoundError, NotADirectoryError, ValueError, ImportError,
            ConnectionError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    total = sum(r["total"] for r in records)
    print(f"graded {len(records)} submissions into {args.out}/ (grades.csv, results.json, "
          f"feedback/); mean {total / max(1, len(records)):.2f} points")
    return 0


def _deeptraffic_policy(text: str):
    """POLICY on the command line: an action number 0..4, a net file or a ConvNetJS file."""
    if text.strip().lstrip("-").isdigit():
        action = int(text)
        if not 0 <= action <= 4:
            raise ValueError(f"a constant policy is an action 0..4 (0 no action, 1 accelerate, "
                             f"2 decelerate, 3 left, 4 right), got {action}")
        return action
    if not Path(text).is_file():
        raise FileNotFoundError(f"POLICY must be an action 0..4, a net file (.pt) or a ConvNetJS "
                                f".json file; no such file: {text}")
    if Path(text).suffix == ".pt":
        from coursekit.deeptraffic import load_agent

        return load_agent(text)
    if Path(text).suffix != ".json":
        raise ValueError(f"POLICY must be an action 0..4, a net file (.pt) or a ConvNetJS "
                         f"network file (.json), got {text}")
    import json

    from coursekit.deeptraffic import from_convnetjs

    try:
        return from_convnetjs(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{text} is not a ConvNetJS network file (the JSON text of "
                         f"Net.toJSON()): {exc}") from None


def _deeptraffic_config(args, policy=None):
    from coursekit.deeptraffic import Agent, DeepTrafficConfig

    if isinstance(policy, Agent):  # a net file knows the game it was trained for
        view = (args.lanes_side, args.patches_ahead, args.patches_behind)
        game = policy.config.game
        trained = (game.lanes_side, game.patches_ahead, game.patches_behind)
        if view not in (trained, (1, 10, 0)):
            raise ValueError(f"the net sees lanes_side, patches_ahead, patches_behind = "
                             f"{trained}, set by its file: leave out --lanes-side/--patches-*")
        return dataclasses.replace(game, other_agents=args.other_agents)
    return DeepTrafficConfig(lanes_side=args.lanes_side, patches_ahead=args.patches_ahead,
                             patches_behind=args.patches_behind, other_agents=args.other_agents)


def _deeptraffic_watch(args) -> int:
    from coursekit.deeptraffic.render import check_overlay, save_gif

    try:
        check_output_path(args.out, ("gif",), "a .gif file")
        overlay = check_overlay(args.overlay)
        policy = _deeptraffic_policy(args.policy)
        config = _deeptraffic_config(args, policy)
        path = save_gif(policy, args.out, frames=args.frames, overlay=overlay, seed=args.seed,
                        every=args.every, config=config)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({args.frames} frames of run {args.seed}, one picture every "
          f"{args.every} frames, overlay {overlay or 'none'})")
    return 0


def _deeptraffic_evaluate(args) -> int:
    from coursekit.deeptraffic import evaluate

    try:
        policy = _deeptraffic_policy(args.policy)
        config = _deeptraffic_config(args, policy)
        result = evaluate(policy, runs=args.runs, frames=args.frames, mode=args.mode,
                          config=config, protocol=args.protocol, seed=args.seed,
                          progress=_progress(args))
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"score {result.score:.2f} mph  (mean {result.mean:.2f}, run-to-run std "
          f"{result.std:.2f}, score noise +-{result.score_noise:.2f}; {result.runs} runs x "
          f"{result.frames} frames, {result.mode} mode, protocol {result.protocol}, "
          f"{result.seconds:.1f} s)")
    return 0


def _deeptraffic_train(args) -> int:
    from coursekit.deeptraffic import NetFileError, evaluate, train
    from coursekit.deeptraffic.config_files import config_from_file

    try:
        config = config_from_file(args.config)
        if args.iterations is not None:
            config = dataclasses.replace(config, train_iterations=args.iterations)
        agent = train(config, seed=args.seed, faithful=not args.modern, n_roads=args.roads,
                      checkpoint=args.out, checkpoint_every=max(1, config.train_iterations // 10),
                      progress=_progress(args))
    except (ValueError, TypeError, FileNotFoundError, NetFileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seconds = agent.record["seconds_total"]
    print(f"trained {config.train_iterations} decisions in {seconds:.1f} s "
          f"({'modern' if args.modern else 'faithful'} mode, {agent.record['n_roads']} roads); "
          f"wrote {args.out}")
    if args.evaluate:
        result = evaluate(agent, mode="fast", config=config.game, progress=_progress(args))
        print(f"score {result.score:.2f} mph (fast mode, 500 x 2000, {result.seconds:.1f} s)")
    return 0


_SCHEDULER_HELP = ("run on a Dask cluster: tcp://HOST:8786 (a running `dask scheduler`) or "
                   "local:N (N worker processes on this machine); needs coursekit[cluster]")


def _deeptraffic_leaderboard(args) -> int:
    from coursekit.deeptraffic.leaderboard import leaderboard

    try:
        rows = leaderboard(args.submissions, args.out, mode=args.mode, runs=args.runs,
                           frames=args.frames, workers=args.workers, scheduler=args.scheduler,
                           progress=_progress(args))
    except (ValueError, NotADirectoryError, ImportError, ConnectionError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    ranked = [r for r in rows if r["score"] is not None]
    print(f"ranked {len(ranked)} of {len(rows)} submissions into {args.out}/leaderboard.csv "
          f"and leaderboard.md" + (f"; best {ranked[0]['submission']} {ranked[0]['score']:.2f} "
                                   "mph" if ranked else ""))
    for r in rows:
        if r["error"]:
            print(f"  not ranked: {r['file']}: {r['error']}", file=sys.stderr)
    return 0


def _no_progress(parser) -> None:
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (there is none either when stderr is not a "
                             "terminal)")


def _add_deeptraffic(sub) -> None:
    dt = sub.add_parser("deeptraffic", help="DeepTraffic: watch a policy drive, evaluate it")
    dsub = dt.add_subparsers(dest="deeptraffic_command", required=True)
    policy_help = "an action 0..4 (0 no action, 1 accelerate, 2 decelerate, 3 left, 4 right), " \
                  "a trained net file (NET.pt) or a ConvNetJS network file (Net.toJSON() " \
                  "from the course website)"

    def game_options(p):
        g = p.add_argument_group("game parameters (must match the network's input)")
        g.add_argument("--lanes-side", type=int, default=1, help="lanesSide (default 1)")
        g.add_argument("--patches-ahead", type=int, default=10, help="patchesAhead (default 10)")
        g.add_argument("--patches-behind", type=int, default=0,
                       help="patchesBehind (default 0)")
        g.add_argument("--other-agents", type=int, default=0, help="otherAgents 0..9 (default 0)")

    watch = dsub.add_parser("watch", help="write a GIF of a policy driving")
    watch.add_argument("policy", help=policy_help)
    watch.add_argument("--out", required=True, help="output file, e.g. drive.gif")
    watch.add_argument("--frames", type=int, default=300,
                       help="simulated frames (30 a second; default 300)")
    watch.add_argument("--every", type=int, default=2,
                       help="frames per picture (default 2: a 15 fps GIF in real time)")
    watch.add_argument("--overlay", default="none",
                       choices=["none", "learning-input", "safety-system", "full-map"],
                       help="road overlay (default none)")
    watch.add_argument("--seed", type=int, default=1, help="run number of the road (default 1)")
    game_options(watch)
    watch.set_defaults(func=_deeptraffic_watch)

    ev = dsub.add_parser("evaluate", help="score a policy as the course website did")
    ev.add_argument("policy", help=policy_help)
    ev.add_argument("--protocol", choices=["2018", "2017"], default="2018",
                    help="2018: 500 runs x 2000 frames, the original's score (default); 2017: "
                         "the course's older 10 runs x 54000 frames (30 min), median")
    ev.add_argument("--runs", type=int, default=None, help="runs (default: the protocol's)")
    ev.add_argument("--frames", type=int, default=None,
                    help="frames per run (default: the protocol's)")
    ev.add_argument("--mode", choices=["exact", "fast"], default="exact",
                    help="exact (default, as coursekit.deeptraffic.evaluate): the original's "
                         "chained runs, run for run; fast: independent roads at once")
    ev.add_argument("--seed", type=int, default=0, help="fast mode's constructor draws")
    _no_progress(ev)
    game_options(ev)
    ev.set_defaults(func=_deeptraffic_evaluate)

    tr = dsub.add_parser("train", help="train a net from a config file, save it")
    tr.add_argument("config", help="CONFIG.py (settings as on the course page) or CONFIG.json")
    tr.add_argument("--out", required=True, help="net file to write, e.g. net.pt (also written "
                                                 "as a checkpoint during training)")
    tr.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    tr.add_argument("--roads", type=int, default=None,
                    help="roads learning at once (default: the config's n_roads)")
    tr.add_argument("--iterations", type=int, default=None,
                    help="override trainIterations (decisions of experience)")
    tr.add_argument("--modern", action="store_true",
                    help="use the config's modern options (Adam, target network, ...)")
    tr.add_argument("--evaluate", action="store_true", help="evaluate the net afterwards")
    _no_progress(tr)
    tr.set_defaults(func=_deeptraffic_train)

    lb = dsub.add_parser("leaderboard", help="rank a folder of submitted nets (NAME.pt)")
    lb.add_argument("submissions", help="folder of net files")
    lb.add_argument("--out", required=True, help="folder for leaderboard.csv and .md")
    lb.add_argument("--mode", choices=["exact", "fast"], default="exact",
                    help="exact (default): the original's evaluation run for run; fast")
    lb.add_argument("--runs", type=int, default=500, help="runs (default 500)")
    lb.add_argument("--frames", type=int, default=2000, help="frames per run (default 2000)")
    lb.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    lb.add_argument("--scheduler", default=None, help=_SCHEDULER_HELP)
    _no_progress(lb)
    lb.set_defaults(func=_deeptraffic_leaderboard)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coursekit", description="Reinforcement learning course kit: demos, labs, grading, DeepTraffic."
    )
    parser.add_argument("--version", action="version", version=f"coursekit {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    init = sub.add_parser("init", help="make a course folder: the student labs, the lectures "
                                       "and the 'coursekit' Jupyter kernel")
    init.add_argument("folder", help="course folder (created if missing; notebooks already "
                                     "there are kept)")
    init.add_argument("--no-kernel", action="store_true",
                      help="copy the notebooks only, do not register the kernel")
    init.set_defaults(func=_init)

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
    grade.add_argument("lab", help="solution notebook (solutions/lab1_mdp.ipynb) or lab name "
                                   "(lab1_mdp, looked up in --solutions)")
    grade.add_argument("--solutions", default="solutions",
                       help="the instructor's notebooks folder (default solutions)")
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
    grade.add_argument("--scheduler", default=None, help=_SCHEDULER_HELP)
    _no_progress(grade)
    grade.set_defaults(func=_grade)

    _add_deeptraffic(sub)
    from coursekit.driving.cli import add_parser as add_driving

    add_driving(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
