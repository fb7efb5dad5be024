"""The course competition: rank every submitted net by the original evaluation.

``leaderboard(folder, out)`` loads every ``*.pt`` file of ``folder`` with :func:`load_agent`
(data only: a file is never executed, so a malicious or broken file is reported, not run),
evaluates the valid ones with the official protocol (500 runs x 2000 frames, the original's
score; ``mode="exact"`` by default, the original's chained runs) and writes a ranked table,
``leaderboard.csv`` and ``leaderboard.md``, to ``out``.

Speed: exact mode simulates one road per net, so nets with the same game parameters are
evaluated together, ``group`` nets per chain batch (one vectorised simulation), and the batches
run in parallel over ``workers`` processes, or, with ``scheduler="tcp://HOST:8786"`` or
``"local:N"``, on the workers of a Dask cluster (``coursekit.cluster``). A batch is plain data,
the net files' names and bytes, so a worker needs no shared disk; the scores are the same as a
local run's to the last digit (the same batches, the same arithmetic). ``rank_nets`` takes any
``concurrent.futures.Executor``.

Besides the tables, ``leaderboard_scores.png`` plots the distribution of the scores.
"""

from __future__ import annotations

import csv
import os
import tempfile
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from coursekit.deeptraffic.agent import NetFileError, load_agent
from coursekit.deeptraffic.config import PASS_MARK
from coursekit.deeptraffic.evaluate import MODES, evaluate_many

__all__ = ["evaluate_group", "leaderboard", "rank_nets"]


def evaluate_group(nets, runs, frames, mode):
    """Evaluate nets of the same game together; ``nets``: (name, file bytes) pairs.

    The task a worker runs: plain data in, plain data out, [(name, score, mean, std, seconds)].
    The bytes are read back by ``load_agent`` (data only) from a private temporary folder.
    """
    with tempfile.TemporaryDirectory(prefix="coursekit-nets-") as tmp:
        agents = []
        for i, (_, raw) in enumerate(nets):
            path = Path(tmp) / f"{i}.pt"
            path.write_bytes(raw)
            agents.append(load_agent(path))
    results = evaluate_many(agents, runs=runs, frames=frames, mode=mode,
                            config=agents[0].config.game)
    return [(name, r.score, r.mean, r.std, r.seconds) for (name, _), r in zip(nets, results)]


def rank_nets(executor: Executor, batches, rows, *, runs, frames, mode, bar=None) -> None:
    """Evaluate ``batches`` (lists of net paths) on ``executor``; fill in ``rows`` (keyed by
    path) as the results come back. A batch that fails marks its nets with the reason."""
    futures = {executor.submit(evaluate_group, [(str(p), p.read_bytes()) for p in batch],
                               runs, frames, mode): batch for batch in batches}
    for future in as_completed(futures):
        batch = futures[future]
        try:
            results = future.result()
        except Exception as exc:  # noqa: BLE001 -- a net that cannot drive: report it
            for p in batch:
                rows[str(p)]["error"] = f"evaluation failed: {type(exc).__name__}: {exc}"
            results = []
        for path, score, mean, std, _ in results:
            rows[path].update(score=score, mean=round(mean, 3), std=round(std, 3),
                              passed=score >= PASS_MARK)
        if bar is not None:
            bar.update(len(batch))


def leaderboard(folder, out, *, mode: str = "exact", runs: int = 500, frames: int = 2000,
                workers: int = 2, group: int = 16, progress: bool = True,
                scheduler: str | None = None) -> list[dict]:
    """Evaluate and rank the nets in ``folder``; returns the rows, best first.

    scheduler: None (``workers`` local processes), ``"local:N"`` or a Dask scheduler address
    (``"tcp://HOST:8786"``): the batches run on that cluster's workers."""
    folder, out = Path(folder), Path(out)
    if not folder.is_dir():
        raise NotADirectoryError(f"submissions folder not found: {folder}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if scheduler is not None:
        from coursekit.cluster import parse_scheduler

        parse_scheduler(scheduler)  # a bad address is an error before any work
    files = sorted(p for p in folder.iterdir() if (p.is_file() or p.is_symlink()) and
                   not p.name.startswith("."))
    rows, groups = {}, {}
    for path in files:
        row = {"submission": path.stem, "file": path.name, "score": None, "mean": None,
               "std": None, "passed": False, "error": ""}
        rows[str(path)] = row
        if path.is_symlink():  # a link could rank a copy of another net twice
            row["error"] = "a symlink, not evaluated: submit the net file itself"
            continue
        if path.suffix != ".pt":
            row["error"] = "not a net file (expected NAME.pt saved with Agent.save)"
            continue
        try:
            agent = load_agent(path)
        except (NetFileError, ValueError, OSError) as exc:
            row["error"] = str(exc).replace(str(path), path.name)
            continue
        game = agent.config.game
        groups.setdefault(game, []).append(path)
    batches = [paths[i:i + group] for paths in groups.values()
               for i in range(0, len(paths), group)]
    from tqdm.auto import tqdm

    bar = tqdm(total=sum(map(len, batches)), desc="evaluating", unit="net",
               disable=not progress)
    if scheduler is not None:
        from coursekit.cluster import cluster_executor

        with cluster_executor(scheduler) as executor:
            rank_nets(executor, batches, rows, runs=runs, frames=frames, mode=mode, bar=bar)
    else:
        with ProcessPoolExecutor(max_workers=max(1, workers),
                                 mp_context=get_context("spawn")) as executor:
            rank_nets(executor, batches, rows, runs=runs, frames=frames, mode=mode, bar=bar)
    bar.close()
    ranked = sorted(rows.values(), key=lambda r: (r["score"] is None, -(r["score"] or 0),
                                                  r["submission"]))
    for rank, row in enumerate(ranked, start=1):
        row["rank"] = rank if row["score"] is not None else ""
    _write(ranked, out, mode, runs, frames)
    return ranked


def _write(rows, out: Path, mode, runs, frames) -> None:
    out.mkdir(parents=True, exist_ok=True)
    fields = ["rank", "submission", "score", "mean", "std", "passed", "file", "error"]
    tmp = out / f".leaderboard.csv.{os.getpid()}"
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows({k: r[k] for k in fields} for r in rows)
    os.replace(tmp, out / "leaderboard.csv")
    lines = ["# DeepTraffic leaderboard\n",
             (f"{runs} runs x {frames} frames, {mode} mode; score = the original's (median "
              f"run, mph). Pass mark {PASS_MARK:.0f} mph.\n"),
             "| rank | submission | score (mph) | mean | run-to-run std | passed |",
             "|---:|---|---:|---:|---:|:---:|"]
    for r in rows:
        if r["score"] is not None:
            lines.append(f"| {r['rank']} | {r['submission']} | {r['score']:.2f} | "
                         f"{r['mean']:.2f} | {r['std']:.2f} | {'yes' if r['passed'] else 'no'} |")
    errors = [r for r in rows if r["error"]]
    if errors:
        lines += ["", "## Not ranked", ""]
        lines += [f"- **{r['file']}**: {r['error']}" for r in errors]
    tmp = out / f".leaderboard.md.{os.getpid()}"
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, out / "leaderboard.md")
    _plot_scores([r["score"] for r in rows if r["score"] is not None], out, mode, runs, frames)


def _plot_scores(scores, out: Path, mode, runs, frames) -> None:
    """``leaderboard_scores.png``: a histogram of the scores, with the pass mark."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    if scores:
        ax.hist(scores, bins=min(40, max(5, len(scores) // 3)), color="#4c72b0",
                edgecolor="white")
    ax.axvline(PASS_MARK, color="#c44e52", linestyle="--", label=f"pass mark {PASS_MARK:.0f} mph")
    ax.set_xlabel("score (mph, the original's: median run)")
    ax.set_ylabel("nets")
    ax.set_title(f"DeepTraffic leaderboard: {len(scores)} nets ({runs} x {frames}, {mode} mode)")
    ax.legend(loc="upper left")
    fig.tight_layout()
    tmp = out / f".leaderboard_scores.png.{os.getpid()}"
    fig.savefig(tmp, format="png")
    plt.close(fig)
    os.replace(tmp, out / "leaderboard_scores.png")
