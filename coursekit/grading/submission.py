"""Grading one submission: run it in the sandbox, judge the replies here, score each question.

The grader

1. reads the notebook (an unreadable file becomes a status, never a crash) and assembles the
   cells to run (:mod:`coursekit.grading.assemble`);
2. draws the inputs of the hidden checks from a fresh random generator and sends *inputs only*
   to the sandbox (:mod:`coursekit.grading.sandbox`), which runs the student's code in a new
   kernel and sends back plain data;
3. compares that data with the reference answers here, outside the student's reach (a trained
   net is judged in a child process with memory and time limits, :mod:`coursekit.grading.nets`),
   and scores each question (partial credit per case where the question allows it).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import unicodedata
from dataclasses import asdict, dataclass, field
from pathlib import Path

import nbformat
import numpy as np

from coursekit.checking import Outcome, decode
from coursekit.grading.assemble import assemble, load_lab
from coursekit.grading.kernel import forbidden_functions
from coursekit.grading.nets import judge_nets, needs_child
from coursekit.grading.sandbox import GradeOptions, run_in_sandbox
from coursekit.grading.scan import scan

__all__ = ["QuestionResult", "RESULTS_VERSION", "claimed_id", "grade_submission", "student_id"]

RESULTS_VERSION = 2


# ----------------------------------------------------------------------------------------------
# Grading one submission
# ----------------------------------------------------------------------------------------------
@dataclass
class QuestionResult:
    points: float
    max: float
    title: str
    public: list[dict] = field(default_factory=list)  # description, passed, message
    hidden_passed: int = 0
    hidden_total: int = 0
    hidden_failed: list = field(default_factory=list)  # the kinds (descriptions) that failed
    note: str = ""


def _read_submission(path: Path):
    if path.is_symlink() or not path.is_file():
        return None, "", ("not graded: the file is not a regular file (a symlink?); submit "
                          "the notebook itself")
    raw = path.read_bytes()
    digest = hashlib.sha256(raw).hexdigest()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        return None, digest, "unreadable notebook: the file is not UTF-8 text"
    try:
        nb = nbformat.reads(text, as_version=4)
    except Exception as exc:  # noqa: BLE001 - any broken file is a status
        kind = "not JSON" if "JSON" in str(exc) else "not a valid Jupyter notebook (nbformat 4)"
        return None, digest, f"unreadable notebook: {kind}: {str(exc).splitlines()[0][:160]}"
    if not isinstance(nb.get("cells"), list) or not all(isinstance(c, dict) for c in nb.cells):
        return None, digest, "unreadable notebook: not a valid Jupyter notebook (no list of cells)"
    return nb, digest, None


def student_id(path: Path) -> str:
    """The student id: the file name without ``.ipynb``, NFC-normalised, Unicode letters and
    digits kept, anything else (separators, controls) made ``_``: ``müller`` stays
    ``müller`` and never meets ``möller``."""
    stem = unicodedata.normalize("NFC", path.name[:-6] if path.name.endswith(".ipynb")
                                 else path.stem)
    return re.sub(r"[^\w.@-]", "_", stem).strip(".")[:64] or "unnamed"


def claimed_id(nb) -> str | None:
    """The id the notebook claims in ``metadata.coursekit.student``, if any (never trusted)."""
    meta = nb.get("metadata", {}).get("coursekit", {}) if nb else {}
    given = meta.get("student") if isinstance(meta, dict) else None
    return given[:64] if isinstance(given, str) else None


@functools.lru_cache(maxsize=64)
def _forbidden_names(forbid: tuple[str, ...]) -> frozenset[str]:
    return frozenset(forbidden_functions(list(forbid)))


def _forbidden_for(q, calls) -> list[str]:
    """The calls (dotted names of guarded functions) that question ``q`` forbids: the
    functions its ``forbid`` names and the private helpers that do their work."""
    names = _forbidden_names(tuple(q.forbid))
    return sorted(c for c in calls if c in names)


_LOST = {"timeout": "ran past its time limit and ignored the interrupt",
         "died": "killed the kernel",
         "memory": "ran out of memory (MemoryError)"}


def _say(called: list[str]) -> str:
    """The forbidden calls in words: the public functions, helpers only if nothing else."""
    public = [c for c in called if not c.rsplit(".", 1)[-1].startswith("_")]
    return ", ".join(public or called)


def grade_submission(path: str, lab_path: str, options: GradeOptions) -> dict:
    """Grade one notebook; returns its result record (plain data). Never raises for bad input.

    Arguments are plain data (a process pool or a cluster can run it); ``options.timeout``
    bounds everything, the judging of trained nets included.
    """
    path = Path(path)
    source, lab = load_lab(lab_path)
    nb, digest, problem = _read_submission(path)
    record = {"version": RESULTS_VERSION, "file": path.name, "sha256": digest,
              "student": student_id(path), "max": lab.max_points, "notes": [],
              "questions": {}, "seconds": 0.0}
    claimed = claimed_id(nb)
    if claimed and claimed != record["student"]:
        record["notes"].append(f"The notebook says it belongs to {claimed!r} but the file name "
                               f"says {record['student']!r}; check with the student.")
    results = {qid: QuestionResult(0.0, q.points, q.title) for qid, q in lab.questions.items()}
    if problem:
        record.update(status=problem, isolation="not run", total=0.0)
        record["questions"] = {k: asdict(v) for k, v in results.items()}
        return record

    cells, notes, answered, student_code = assemble(source, nb)
    record["notes"] += notes
    seed = options.seed if options.seed is not None else int.from_bytes(os.urandom(4), "little")
    record["seed"] = seed
    rng = np.random.default_rng([seed, int(digest[:8], 16)])
    requests, cases = [], []
    for qid, q in lab.questions.items():
        public = q.cases()
        for i, case in enumerate(q.cases(rng)):
            requests.append({"question": qid, "name": q.name, "kind": q.kind,
                             "case": case.to_data(), "untouched": q.untouched,
                             "harness": q.harness_name})
            cases.append((qid, case, i >= len(public)))
    guards = sorted({d for q in lab.questions.values() for d in q.forbid})
    started = time_now()
    events, isolation, wall_hit, seconds = run_in_sandbox(cells, requests, guards, options)
    record.update(isolation=isolation, seconds=round(seconds, 2))

    status = "graded"
    replies: dict[int, dict] = {}
    answer_calls: dict[str, set[str]] = {}  # answer cell id -> guarded calls made while it ran
    tampered = None
    for e in events:
        if e["type"] == "request" and isinstance(e.get("index"), int) and e["index"] not in replies:
            if isinstance(e.get("same_as"), int) and e["same_as"] in replies:
                e = dict(replies[e["same_as"]], index=e["index"])
            replies[e["index"]] = e
            tampered = tampered or e.get("tampered")
            if e.get("status") in ("timeout", "died") and status == "graded":
                status = "check timeout" if e["status"] == "timeout" else "kernel died"
        elif e["type"] == "cell":
            label = str(e.get("label"))
            calls = [str(c) for c in e.get("calls") or ()]
            if label in answered:
                answer_calls.setdefault(label, set()).update(calls)
            if e.get("lost"):
                record["notes"].append(f"The cell {label} " + _LOST[e["lost"]] +
                                       ", so it was skipped and the kernel restarted without it.")
                status = {"died": "kernel died", "memory": "out of memory"}.get(
                    e["lost"], "cell timeout")
            elif e.get("interrupted"):
                record["notes"].append(
                    f"The cell {label} ran past its time limit ({options.cell_timeout:g} s) and "
                    "was interrupted; what it had assigned before was kept.")
                if status == "graded":
                    status = "cell timeout"
            elif e.get("error") and not str(e["error"]).startswith("NotImplementedError"):
                record["notes"].append(f"The cell {label} raised {e['error']}"[:300])
        elif e["type"] in ("gave up", "worker error"):
            record["notes"].append(str(e.get("message"))[:500])
            status = "kernel lost" if e["type"] == "gave up" else "grader error"
        elif e["type"] == "done" and e.get("output_bytes", 0) > 10_000_000:
            record["notes"].append(f"The submission printed {e['output_bytes'] / 1e6:.0f} MB of "
                                   "output.")
    if wall_hit:
        status = "wall-clock limit"
        record["notes"].append(f"Grading stopped at the limit of {options.timeout:g} s per "
                               "submission; the checks not reached score 0.")

    by_case: dict[int, Outcome] = {}
    in_child: dict[int, list[int]] = {}  # reply index -> the cases that judge that answer
    for j, (qid, case, hidden) in enumerate(cases):
        q = lab[qid]
        reply = replies.get(j)
        if q.cell not in answered:
            by_case[j] = Outcome(False, "The answer cell is missing.", case.description)
        elif reply is None:
            by_case[j] = Outcome(False, "This check was not run: the submission stopped "
                                 "before it.", case.description)
        elif reply.get("status") != "ok" and isinstance(reply.get("what"), str):
            by_case[j] = Outcome(False, lab.not_answered_message(qid, reply["what"][:300]),
                                 case.description)
        elif reply.get("status") != "ok":
            message = str(reply.get("message", ""))
            # (a timeout, a dead kernel and a wrong type returned are sentences already)
            by_case[j] = Outcome(False, message if reply.get("status") in (
                "timeout", "died", "wrong type") else f"{reply.get('status')}: {message}",
                case.description)
        elif _forbidden_for(q, reply.get("forbidden") or ()):
            called = _forbidden_for(q, reply["forbidden"])
            by_case[j] = Outcome(False, f"The answer calls coursekit's own {_say(called)}; "
                                 "this question asks you to write it yourself.", case.description)
        elif isinstance(reply.get("changed"), list) and reply["changed"] and \
                all(isinstance(i, int) and i >= 0 for i in reply["changed"]):
            by_case[j] = Outcome(False, q.changed_message(reply["changed"]), case.description)
        elif needs_child(reply.get("result")):
            in_child.setdefault(int(reply["index"]), []).append(j)
        else:
            try:
                by_case[j] = q.judge_answer(case, decode(reply.get("result")))
            except Exception as exc:  # noqa: BLE001 - a malformed answer
                by_case[j] = Outcome(False, f"The answer could not be checked: "
                                     f"{type(exc).__name__}: {str(exc)[:200]}", case.description)
    if in_child:
        # Trained nets are untrusted data: decoded and judged only in a child process with
        # memory and time limits, within what is left of this submission's time.
        left = max(1.0, options.timeout - (time_now() - started))
        by_case.update(judge_nets(lab_path, [
            (replies[i]["result"], [(cases[j][0], cases[j][1].to_data(), j) for j in js])
            for i, js in in_child.items()], options, left))
    outcomes: dict[str, list[tuple[Outcome, bool]]] = {qid: [] for qid in lab.questions}
    for j, (qid, case, hidden) in enumerate(cases):
        outcomes[qid].append((by_case[j], hidden))

    reach, hiding = scan(student_code)
    if tampered:
        status = "tampering"
        record["notes"].append(f"The submission changed the grader's guards ({tampered}): every "
                               "question scores 0; a TA should look at it.")
    elif reach or hiding:
        status = f"{status}, flagged for review"
        what = "; ".join(filter(None, [
            ("it reaches into the grader (" + ", ".join(reach) + ")") if reach else "",
            ("it uses " + ", ".join(hiding) + ", which can hide what code does") if hiding
            else ""]))
        record["notes"].append(f"Flagged for a TA: {what}. The points are kept: only what the "
                               "code was seen doing costs points.")
    other_calls = sorted({c for e in events if e["type"] == "cell" and
                          str(e.get("label")) not in answered for c in e.get("calls") or ()})
    if other_calls:
        record["notes"].append("Outside the answer cells the notebook called coursekit's "
                               f"{', '.join(other_calls[:8])}; that costs no points.")
    for qid, q in lab.questions.items():
        res = results[qid]
        banned = _forbidden_for(q, answer_calls.get(q.cell, ()))
        got = [o for o, _ in outcomes[qid]]
        res.points = 0.0 if banned or tampered else q.score(got)
        at_check = sorted({c for j, (cq, _, _) in enumerate(cases) if cq == qid
                           for c in _forbidden_for(q, (replies.get(j) or {}).get("forbidden")
                                                   or ())})
        if banned:
            res.note = (f"The answer cell calls coursekit's own {_say(banned)}, which this "
                        "question asks you to write yourself: 0 points.")
        elif at_check:
            res.note = (f"The answer calls coursekit's own {_say(at_check)}, which this "
                        "question asks you to write yourself: those checks fail.")
        elif q.cell not in answered:
            res.note = "The answer cell is missing."
        elif got and all(o.message.startswith(("not implemented", "not answered")) for o in got):
            res.note = "not implemented yet"
        for outcome, hidden in outcomes[qid]:
            if hidden:
                res.hidden_total += 1
                res.hidden_passed += outcome.passed
                if not outcome.passed and outcome.description not in res.hidden_failed:
                    res.hidden_failed.append(outcome.description)
            else:
                res.public.append({"description": outcome.description, "passed": outcome.passed,
                                   "message": outcome.message[:1000]})
    failing = {qid for qid, got in outcomes.items() if any(not o.passed for o, _ in got)}
    for qid, res in results.items():
        blame = lab.dependency_note(qid, failing) if qid in failing else ""
        if blame and not res.note:
            res.note = blame
    record["questions"] = {k: asdict(v) for k, v in results.items()}
    record["total"] = round(sum(r.points for r in results.values()), 4)
    record["status"] = status
    return record


def time_now() -> float:
    import time

    return time.monotonic()
