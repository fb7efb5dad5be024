"""The course competition: rank every submitted net by the original evaluation.

``leaderboard(folder, out)`` loads every ``*.pt`` file of ``folder`` with :func:`load_agent`
(data only: a file is never executed, so a malicious or broken file is reported, not run),
evaluates the valid ones with the official protocol (500 runs x 2000 frames, the original's
score; ``mode="exact"`` by default, the original's chained runs) and writes a ranked table,
``leaderboard.csv`` and ``leaderboard.md``, to ``out``.

Speed: exact mode simulates one road per net, so nets with the same game parameters are
evaluated together, ``group`` nets per chain batch (one vectorised simulation), and the batches
run in parallel over ``workers`` processes.
"""

from __future__ import annotations

import csv
import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from coursekit.deeptraffic.agent import NetFileError, load_agent
from coursekit.deeptraffic.config import PASS_MARK
from coursekit.deeptraffic.evaluate import MODES, evaluate_many

__all__ = ["leaderboard"]




def _evaluate_group(paths, runs, frames, mode):
    agents = [load_agent(p) for p in paths]
    results = evaluate_many(agents, runs=runs, frames=frames, mode=mode,
                            config=agents[0].config.game)
    return [(str(p), r.score, r.mean, r.std, r.seconds) for p, r in zip(paths, results)]


def leaderboard(folder, out, *, mode: str = "exact", runs: int = 500, frames: int = 2000,
                workers: int = 2, group: int = 16, progress: bool = True) -> list[dict]:
    """Evaluate and rank the nets in ``folder``; returns the rows, best first."""
    folder, out = Path(folder), Path(out)
    if not folder.is_dir():
        raise NotADirectoryError(f"submissions folder not found: {folder}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    rows, groups = {}, {}
    for path in files:
        row = {"submission": path.stem, "file": path.name, "score": None, "mean": None,
               "std": None, "passed": False, "error": ""}
        rows[str(path)] = row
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
    with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(_evaluate_group, b, runs, frames, mode): b for b in batches}
        for future, batch in futures.items():
            try:
                results = future.result()
            except Exception as exc:  # noqa: BLE001 -- a net that cannot drive: report it
                for p in batch:
                    rows[str(p)]["error"] = f"evaluation failed: {type(exc).__name__}: {exc}"
                results = []
            for path, score, mean, std, _ in results:
                rows[path].update(score=score, mean=round(mean, 3), std=round(std, 3),
                                  passed=score >= PASS_MARK)
            bar.update(len(batch))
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
