"""``coursekit grade``: a batch of untrusted notebooks, and its reports.

``grade(lab, submissions, out)`` grades every ``*.ipynb`` of a folder (symlinks are refused:
a link could point at another student's file or the grader's own), writes
``results/<student>.json`` atomically as soon as a submission is done, then rebuilds
``grades.csv``, ``results.json`` and ``feedback/<student>.md``. Re-running skips submissions
whose content hash is already graded. Temporary folders live in ``out/.scratch`` and are
removed when a batch starts, so a killed batch leaves nothing behind for long.

Student id: the file name without ``.ipynb`` (as a course platform names the files it exports),
NFC-normalised, with Unicode letters and digits kept. Ids are recorded in ``out/ids.json`` the
first time a file is seen and never change: two files whose names give the same id are told
apart by a suffix that stays theirs. A ``metadata.coursekit.student`` in the notebook is never
trusted (a student could claim another's id); when it differs the feedback notes it for a TA.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
import sys
import tempfile
import unicodedata
from concurrent.futures import Executor, ThreadPoolExecutor, as_completed
from dataclasses import asdict, replace
from pathlib import Path

from coursekit.grading.assemble import load_lab, resolve_lab
from coursekit.grading.sandbox import GradeOptions, sandbox_available
from coursekit.grading.submission import (
    RESULTS_VERSION, QuestionResult, grade_submission, student_id,
)

__all__ = ["grade", "student_ids"]

SCRATCH = ".scratch"  # temporary folders of a batch, inside ``out``


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
        f.write(text)
    os.replace(tmp, path)


def _feedback(record: dict, lab) -> str:
    lines = [f"# {lab.name}: feedback for {record['student']}", "",
             f"**Total: {record['total']:g} / {record['max']:g}** (status: {record['status']})", ""]
    for note in record["notes"]:
        lines.append(f"- {note}")
    for qid, q in record["questions"].items():
        lines += ["", f"## {qid}: {q['title']} ({q['points']:g} / {q['max']:g})"]
        if q["note"]:
            lines.append(f"- {q['note']}")
        for case in q["public"]:
            mark = "passed" if case["passed"] else "FAILED"
            lines.append(f"- {mark}: {case['description'] or 'check'}" +
                         ("" if case["passed"] else f"\n\n  ```\n  {case['message']}\n  ```"))
        if q["hidden_total"]:
            failed = q.get("hidden_failed") or []
            lines.append(f"- hidden checks: {q['hidden_passed']} of {q['hidden_total']} passed" +
                         "".join(f"\n  - failed: {kind or 'a hidden case'}" for kind in failed))
    return "\n".join(lines) + "\n"


def _write_reports(out: Path, records: list[dict], lab, isolation: str,
                   feedback_for: set[str] | None = None) -> None:
    """grades.csv and results.json for all records; feedback for the files in ``feedback_for``
    (all when None), so that a batch writes each student's feedback once, not once per finish."""
    qids = list(lab.questions)
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["file", "student", *qids, "total", "max", "status"])
    for r in sorted(records, key=lambda r: r["file"]):
        writer.writerow([r["file"], r["student"],
                         *[f"{r['questions'][q]['points']:g}" for q in qids],
                         f"{r['total']:g}", f"{r['max']:g}", r["status"]])
    _atomic_write(out / "grades.csv", buffer.getvalue())
    summary = {"lab": lab.name, "max": lab.max_points, "isolation": isolation,
               "submissions": sorted(records, key=lambda r: r["file"])}
    _atomic_write(out / "results.json", json.dumps(summary, indent=1))
    for r in records:
        if feedback_for is None or r["file"] in feedback_for:
            _atomic_write(out / "feedback" / f"{r['student']}.md", _feedback(r, lab))


def student_ids(files: list[Path], registry: Path) -> dict[str, str]:
    """File name -> student id, stable forever: an id recorded in ``registry`` (``ids.json``)
    stays with its file; a new file whose id is taken gets the next free ``-2``, ``-3``..."""
    try:
        known = json.loads(registry.read_text(encoding="utf-8")) if registry.is_file() else {}
        known = {str(k): str(v) for k, v in known.items()} if isinstance(known, dict) else {}
    except (ValueError, OSError):
        known = {}
    taken = set(known.values())
    for p in sorted(files, key=lambda p: unicodedata.normalize("NFC", p.name)):
        if p.name in known:
            continue
        base, n = student_id(p), 1
        candidate = base
        while candidate in taken:
            n += 1
            candidate = f"{base}-{n}"
        known[p.name] = candidate
        taken.add(candidate)
    _atomic_write(registry, json.dumps(known, indent=1, ensure_ascii=False, sort_keys=True))
    return known


def _clean_scratch(scratch: Path) -> None:
    """Remove what an earlier (killed) batch left in ``out/.scratch``."""
    if scratch.is_symlink():
        scratch.unlink()
    elif scratch.exists():
        shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True, exist_ok=True)


def grade(lab: str, submissions, out, workers: int = 2, options: GradeOptions | None = None,
          executor: Executor | None = None, progress: bool = True) -> list[dict]:
    """Grade every ``*.ipynb`` in ``submissions`` into ``out``; returns the result records.

    ``executor`` is any ``concurrent.futures.Executor`` (default: threads, each driving one
    sandboxed process); its tasks are ``grade_submission(path, lab_path, options)`` with plain,
    picklable arguments, so a process pool or a cluster executor can take their place.
    """
    from tqdm.auto import tqdm

    options = options or GradeOptions()
    lab_path = str(resolve_lab(lab))
    _, lab_obj = load_lab(lab_path)
    submissions, out = Path(submissions), Path(out)
    if not submissions.is_dir():
        raise NotADirectoryError(f"{submissions} is not a folder of submitted notebooks")
    out.mkdir(parents=True, exist_ok=True)
    scratch = out / SCRATCH
    _clean_scratch(scratch)
    options = replace(options, scratch=str(scratch.resolve()))
    files = sorted(p for p in submissions.glob("*.ipynb") if p.is_file() or p.is_symlink())
    ids = student_ids(files, out / "ids.json")
    done_dir = out / "results"
    records, todo = {}, []
    for p in files:
        saved = done_dir / f"{ids[p.name]}.json"
        if saved.is_file() and not saved.is_symlink():
            try:
                old = json.loads(saved.read_text(encoding="utf-8"))
                digest = "" if p.is_symlink() else hashlib.sha256(p.read_bytes()).hexdigest()
                if old.get("file") == p.name and old.get("version") == RESULTS_VERSION and \
                        old.get("sha256") == digest:
                    records[p.name] = old
                    continue
            except (ValueError, OSError):
                pass
        todo.append(p)
    isolation = "bubblewrap" if options.sandbox and sandbox_available() is None else \
        f"none: {sandbox_available() if options.sandbox else 'sandbox turned off'}"
    if isolation != "bubblewrap":
        print(f"WARNING: grading without isolation ({isolation}); student code can read "
              "this machine's files.", file=sys.stderr)
    own = executor is None
    executor = executor or ThreadPoolExecutor(max_workers=max(1, workers))
    try:
        futures = {executor.submit(grade_submission, str(p), lab_path, options): p for p in todo}
        bar = tqdm(total=len(files), initial=len(records), desc=f"grading {lab_obj.name}",
                   disable=not progress)
        for future in as_completed(futures):
            p = futures[future]
            try:
                record = future.result()
            except Exception as exc:  # noqa: BLE001 - one bad submission never stops the batch
                record = {"version": RESULTS_VERSION, "file": p.name, "sha256": "",
                          "status": f"grader error: {type(exc).__name__}: {exc}"[:300],
                          "total": 0.0, "max": lab_obj.max_points, "notes": [],
                          "isolation": isolation, "seconds": 0.0,
                          "questions": {qid: asdict(QuestionResult(0.0, q.points, q.title))
                                        for qid, q in lab_obj.questions.items()}}
            record["student"] = ids[p.name]
            _atomic_write(done_dir / f"{ids[p.name]}.json", json.dumps(record, indent=1))
            records[p.name] = record
            bar.update(1)
            _write_reports(out, list(records.values()), lab_obj, isolation,
                           feedback_for={p.name})
        bar.close()
    finally:
        if own:
            executor.shutdown(wait=True)
        shutil.rmtree(scratch, ignore_errors=True)
    final = [dict(r, student=ids[name]) for name, r in records.items()]
    _write_reports(out, final, lab_obj, isolation)
    return sorted(final, key=lambda r: r["file"])
