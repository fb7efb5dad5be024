"""``coursekit grade``: grade a folder of untrusted student notebooks.

For every submission the grader

1. reads the notebook (an unreadable file becomes a status, never a crash) and takes the
   student's own cells; locked cells (set-up) always come from the instructor's source, check
   cells are not run at all: the grader checks in its own process;
2. draws the inputs of the hidden checks from a fresh random generator and sends *inputs only*
   to the sandbox (:mod:`coursekit.grading_worker`), which runs the student's code in a new
   kernel and sends back plain data;
3. compares that data with the reference answers here, outside the student's reach, and scores
   each question (partial credit per case where the question allows it);
4. writes ``results/<file>.json`` atomically as soon as the submission is done, then rebuilds
   ``grades.csv``, ``results.json`` and ``feedback/<student>.md``. Re-running skips submissions
   whose content hash is already graded.

Isolation: on Linux with bubblewrap (``bwrap``) each submission runs in its own namespaces: no
network, its own process tree, a file system holding only the Python environment, coursekit's
package and its own working copy (not the solutions, the other submissions or the grades),
under an unprivileged user with limits on memory, CPU time, processes and file size. Without
bubblewrap grading still works, with resource limits only, and says so in ``results.json``.

Student id: the file name without ``.ipynb`` (as a course platform names the files it exports).
A ``metadata.coursekit.student`` in the notebook is never trusted (a student could claim
another's id); when it differs from the file name the feedback notes it for the TA.
"""

from __future__ import annotations

import ast
import csv
import functools
import hashlib
import importlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import Executor, ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import nbformat
import numpy as np

from coursekit.checking import Outcome, decode
from coursekit.notebooks import cell_meta, read_lab

__all__ = ["GradeOptions", "grade", "grade_submission", "sandbox_available"]

_PACKAGE_DIR = Path(__file__).resolve().parent
RESULTS_VERSION = 1


@dataclass
class GradeOptions:
    """Limits per submission. ``timeout``: wall clock (s) for the whole submission;
    ``cell_timeout``: per cell and per check; ``memory``: MB of address space for the kernel."""

    timeout: float = 600.0
    cell_timeout: float = 60.0
    memory: int = 2048
    processes: int = 64
    file_mb: int = 64
    seed: int | None = None
    sandbox: bool = True  # False forces running without bubblewrap (tests, other systems)


# ----------------------------------------------------------------------------------------------
# The lab, as the grader sees it
# ----------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def load_lab(path: str):
    """The solution notebook and its checks, with the hidden cases of its hidden cells."""
    source = read_lab(path)
    module = importlib.import_module(source.checks_module)
    lab = module.lab
    for q in lab.questions.values():
        q.hidden.clear()
    for _, cell in source.cells_of("hidden"):
        exec(compile(cell.source, f"{path} (hidden cell)", "exec"), {"__name__": "__hidden__"})
    return source, lab


def resolve_lab(lab: str) -> Path:
    """A lab given as a path to its solution notebook, or as a name found in ``solutions/``."""
    path = Path(lab)
    if path.suffix == ".ipynb" and path.exists():
        return path.resolve()
    for candidate in (Path("solutions") / f"{lab}.ipynb", Path("solutions") / lab):
        if candidate.exists():
            return candidate.resolve()
    matches = sorted(Path("solutions").glob(f"{lab}*.ipynb"))
    if len(matches) == 1:
        return matches[0].resolve()
    raise FileNotFoundError(f"no solution notebook for lab {lab!r}: give the path to "
                            "solutions/labN_*.ipynb or a lab name such as lab1_mdp")


# ----------------------------------------------------------------------------------------------
# Assembling what runs
# ----------------------------------------------------------------------------------------------
def assemble(source, student_nb) -> tuple[list[dict], list[str], dict[str, str], list[str]]:
    """The cells to run, notes, the answer cell of each question answered, and all the
    student's own code.

    The student's code cells run in their order. A cell carrying the id of an instructor
    set-up cell runs the instructor's source instead; check cells are dropped (checking is
    the grader's job); set-up cells the student deleted are put back in front.
    """
    locked = {cell_meta(c)["id"]: c for _, c in source.cells_of("setup")}
    checks = {cell_meta(c)["id"] for _, c in source.cells_of("check")}
    solution_ids = {cell_meta(c)["id"] for _, c in source.cells_of("solution")}
    cells, notes, answered, student_code = [], [], {}, []
    used_locked = set()
    for cell in student_nb.cells:
        if cell.get("cell_type") != "code":
            continue
        qid = str(cell_meta(cell).get("id", ""))
        text = cell.get("source", "")
        text = "".join(text) if isinstance(text, list) else str(text)
        if cell_meta(cell).get("kind") in ("hidden", "instructor"):
            if not any("instructor-only" in n for n in notes):
                notes.append("instructor-only cells found in the submission were not run")
            continue
        if qid in locked:
            if qid not in used_locked:
                cells.append({"label": qid, "source": locked[qid].source})
                used_locked.add(qid)
        elif qid in checks:
            continue
        elif qid in solution_ids and qid not in answered:
            answered[qid] = text
            cells.append({"label": qid, "source": text})
            student_code.append(text)
        elif qid in answered:
            notes.append(f"the answer cell of {qid} appears more than once: the first one is "
                         "graded, the other copies were not run")
        else:
            cells.append({"label": f"student cell {len(cells)}", "source": text})
            student_code.append(text)
    missing = [qid for qid in locked if qid not in used_locked]
    cells = [{"label": qid, "source": locked[qid].source} for qid in missing] + cells
    for qid in sorted(solution_ids - answered.keys()):
        notes.append(f"the answer cell of {qid} is missing")
    return cells, notes, answered, student_code


def _parse_cells(code: list[str]):
    """The syntax trees of code cells, IPython magics and shell lines left out; a cell that
    does not parse is skipped (running it fails anyway)."""
    for text in code:
        cleaned = "\n".join(line for line in text.splitlines()
                            if not line.lstrip().startswith(("%", "!")))
        try:
            yield ast.parse(cleaned)
        except SyntaxError:
            continue


def forbidden_uses(code: list[str], forbid: list[str]) -> list[str]:
    """Forbidden coursekit functions that code refers to (read, not run).

    Catches ``mdp.value_iteration(...)`` on a name bound to a coursekit module,
    ``coursekit.mdp.value_iteration`` and ``from coursekit.mdp import value_iteration``; the
    sandbox also records calls made at run time, however they are written.
    """
    names = {dotted.rsplit(".", 1)[1]: dotted for dotted in forbid}
    modules = {dotted.rsplit(".", 1)[0] for dotted in forbid}
    found = set()
    for tree in _parse_cells(code):
        aliases = {m.rsplit(".", 1)[-1] for m in modules} | {"coursekit"}
        for node in ast.walk(tree):  # names bound to coursekit modules in this code
            if isinstance(node, ast.Import):
                aliases.update(a.asname or a.name.split(".")[0] for a in node.names
                               if a.name.startswith("coursekit"))
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("coursekit"):
                aliases.update(a.asname or a.name for a in node.names)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in names:
                base = node.value
                while isinstance(base, ast.Attribute):
                    base = base.value
                if isinstance(base, ast.Name) and base.id in aliases:
                    found.add(names[node.attr])
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("coursekit"):
                found.update(names[a.name] for a in node.names if a.name in names)
                if any(a.name == "*" for a in node.names):
                    found.update(d for d in forbid if d.rsplit(".", 1)[0] == node.module)
    return sorted(found)


#: Names that only code reaching into the grader itself would use: scored 0 as tampering.
TAMPERING = {"grading_worker", "run_case", "install_guards", "_FORBIDDEN_CALLS", "_GUARD_DEPTH",
             "judge_answer", "addaudithook"}
#: Constructs that can hide what code does from a reader (and from the scan above): the
#: submission keeps its points but is flagged for a TA to look at.
OBFUSCATION = {"exec", "eval", "compile", "__import__", "importlib", "modules", "globals",
               "__builtins__", "builtins", "__dict__", "__code__", "__globals__", "__closure__",
               "ctypes", "gc", "inspect", "_getframe", "getattr", "setattr", "delattr",
               "__subclasses__"}


def suspicious_code(code: list[str]) -> tuple[list[str], list[str]]:
    """(tampering, obfuscation): grader internals and hiding constructs the code names.

    Student code runs in the same interpreter as the grader's harness, so what it could do
    there is limited by reading it: touching the grader's own names is tampering; the
    constructs that could hide such touching (exec, importlib, sys.modules, ...) are flagged.
    Importing a lab's ``lab`` object (``from coursekit.labs.lab1 import lab``: it holds the
    reference answers) counts as tampering too; its public helpers such as ``check`` do not.
    """
    tampering, hiding = set(), set()
    for tree in _parse_cells(code):
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Name):
                names = [node.id]
            elif isinstance(node, ast.Attribute):
                names = [node.attr]
                if node.attr == "reference":  # a question's reference answer
                    tampering.add(".reference")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    names += a.name.split(".")
                    if a.name.startswith(("coursekit.labs", "coursekit.grading")):
                        hiding.add(a.name)
            elif isinstance(node, ast.ImportFrom):
                module = node.module or ""
                names += module.split(".")
                for a in node.names:
                    names.append(a.name)
                    # A lab module's public helpers (check, constants) are the students';
                    # its `lab` object holds the reference answers.
                    if module.startswith("coursekit.grading") or (
                            module.startswith("coursekit.labs") and
                            (a.name == "lab" or a.name.startswith("_") or a.name == "*")):
                        tampering.add(f"{module}.{a.name}")
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                names = [w for w in TAMPERING if w in node.value]
            tampering.update(n for n in names if n in TAMPERING)
            hiding.update(n for n in names if n in OBFUSCATION)
    return sorted(tampering), sorted(hiding)


# ----------------------------------------------------------------------------------------------
# The sandbox
# ----------------------------------------------------------------------------------------------
def _ro_paths() -> list[str]:
    paths = ["/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/etc/ld.so.cache",
             "/etc/alternatives", "/etc/fonts", sys.base_prefix, sys.prefix, str(_PACKAGE_DIR)]
    out = []
    for p in paths:
        if os.path.exists(p) and p not in out:
            out.append(p)
    return out


def _bwrap_command(grading_dir: str, worker_args: list[str]) -> list[str]:
    # The private /tmp comes first: mounts are stacked in order, so the Python environment and
    # the package stay visible even when they live under /tmp.
    cmd = ["bwrap", "--perms", "01777", "--tmpfs", "/tmp"]
    made = set()
    for p in _ro_paths():
        parts = Path(p).parts
        for i in range(2, len(parts)):  # parent folders, world-readable
            parent = str(Path(*parts[:i]))
            if parent not in made and parent not in ("/usr",):
                cmd += ["--perms", "0755", "--dir", parent]
                made.add(parent)
        cmd += ["--ro-bind", p, p]
    cmd += ["--bind", grading_dir, "/grading", "--proc", "/proc", "--dev", "/dev",
            "--unshare-ipc", "--unshare-pid", "--unshare-net", "--unshare-uts",
            "--unshare-cgroup-try", "--die-with-parent", "--new-session", "--clearenv"]
    if os.getuid() == 0:
        cmd += ["--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID"]
    else:
        cmd += ["--unshare-user"]
    return cmd + worker_args


@functools.lru_cache(maxsize=1)
def sandbox_available() -> str | None:
    """None if bubblewrap works here, else the reason it cannot be used."""
    if not sys.platform.startswith("linux"):
        return f"bubblewrap needs Linux, this is {sys.platform}"
    if shutil.which("bwrap") is None:
        return "bubblewrap (bwrap) is not installed"
    with tempfile.TemporaryDirectory() as tmp:
        probe = _bwrap_command(tmp, [sys.executable, "-c", "import coursekit"])
        result = subprocess.run(probe, capture_output=True, text=True, timeout=60)
    if result.returncode != 0:
        return f"bubblewrap does not work here: {result.stderr.strip()[:300]}"
    return None


def _environment(home: str) -> dict:
    threads = "1"
    return {
        "PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "HOME": home,
        "MPLBACKEND": "Agg", "MPLCONFIGDIR": f"{home}/mpl", "IPYTHONDIR": f"{home}/ipython",
        "JUPYTER_RUNTIME_DIR": f"{home}/jupyter", "JUPYTER_PLATFORM_DIRS": "1",
        "PYTHONDONTWRITEBYTECODE": "1", "OMP_NUM_THREADS": threads,
        "OPENBLAS_NUM_THREADS": threads, "MKL_NUM_THREADS": threads, "LANG": "C.UTF-8",
        "TQDM_DISABLE": "1",
    }


_uid_counter = iter(range(10**9))


def run_in_sandbox(cells, requests, guards, options: GradeOptions):
    """Run one job; returns (events, isolation, wall_clock_hit, seconds)."""
    reason = sandbox_available() if options.sandbox else "sandbox turned off (--no-sandbox)"
    sandboxed = reason is None
    with tempfile.TemporaryDirectory(prefix="coursekit-grade-") as tmp:
        grading_dir = Path(tmp) / "grading"
        (grading_dir / "work").mkdir(parents=True)
        os.chmod(grading_dir, 0o755)
        os.chmod(grading_dir / "work", 0o777)
        home = "/tmp" if sandboxed else str(Path(tmp) / "home")
        limits = {"memory_mb": options.memory, "cpu_seconds": int(options.timeout) + 5,
                  "processes": options.processes, "file_mb": options.file_mb,
                  "uid": 61000 + next(_uid_counter) % 4000 if sandboxed else None}
        job = {"cells": cells, "requests": requests, "guards": guards, "limits": limits,
               "cell_timeout": options.cell_timeout,
               "workdir": "/grading/work" if sandboxed else str(grading_dir / "work")}
        (grading_dir / "job.json").write_text(json.dumps(job))
        os.chmod(grading_dir / "job.json", 0o644)
        job_path = "/grading/job.json" if sandboxed else str(grading_dir / "job.json")
        worker = [sys.executable, "-m", "coursekit.grading_worker", job_path]
        env = _environment(home)
        if sandboxed:
            command = _bwrap_command(str(grading_dir), [])
            for key, value in env.items():
                command += ["--setenv", key, value]
            command += worker
            isolation = "bubblewrap"
        else:
            command = worker
            Path(home).mkdir()
            env["PYTHONPATH"] = str(_PACKAGE_DIR.parent)
            isolation = f"none ({reason}): resource limits only"
        out_path, err_path = Path(tmp) / "stdout", Path(tmp) / "stderr"
        start = time.monotonic()
        wall_hit = False
        with open(out_path, "wb") as out, open(err_path, "wb") as err:
            proc = subprocess.Popen(command, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                    env=env, start_new_session=True)
            try:
                proc.wait(timeout=options.timeout)
            except subprocess.TimeoutExpired:
                wall_hit = True
            finally:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                proc.wait()
        seconds = time.monotonic() - start
        events = _read_events(out_path)
        if not any(e.get("type") in ("done", "gave up") for e in events) and not wall_hit:
            tail = err_path.read_bytes()[-1500:].decode("utf-8", "replace")
            events.append({"type": "worker error",
                           "message": f"the worker stopped (exit {proc.returncode}): {tail}"})
    return events, isolation, wall_hit, seconds


def _read_events(path: Path, limit: int = 64 * 1024 * 1024) -> list[dict]:
    events = []
    with open(path, "rb") as f:
        data = f.read(limit)
    for line in data.splitlines():
        try:
            event = json.loads(line)
        except (ValueError, UnicodeDecodeError):
            continue
        if isinstance(event, dict) and isinstance(event.get("type"), str):
            events.append(event)
    return events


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
    note: str = ""


def _read_submission(path: Path):
    if path.is_symlink() or not path.is_file():
        return None, "", "not graded: not a regular file (a symlink?); submit the notebook itself"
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
    """The student id: the file name without ``.ipynb`` (made safe for file names)."""
    return re.sub(r"[^A-Za-z0-9_.@-]", "_", path.stem)[:64] or "unnamed"


def claimed_id(nb) -> str | None:
    """The id the notebook claims in ``metadata.coursekit.student``, if any (never trusted)."""
    meta = nb.get("metadata", {}).get("coursekit", {}) if nb else {}
    given = meta.get("student") if isinstance(meta, dict) else None
    return given[:64] if isinstance(given, str) else None


def grade_submission(path: str, lab_path: str, options: GradeOptions) -> dict:
    """Grade one notebook; returns its result record (plain data). Never raises for bad input."""
    path = Path(path)
    source, lab = load_lab(lab_path)
    nb, digest, problem = _read_submission(path)
    record = {"version": RESULTS_VERSION, "file": path.name, "sha256": digest,
              "student": student_id(path), "max": lab.max_points, "notes": [],
              "questions": {}, "seconds": 0.0}
    claimed = claimed_id(nb)
    if claimed and claimed != record["student"]:
        record["notes"].append(f"the notebook says it belongs to {claimed!r}, the file name "
                               f"says {record['student']!r}: check with the student")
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
            hidden = i >= len(public)
            requests.append({"question": qid, "name": q.name, "kind": q.kind,
                             "case": case.to_data()})
            cases.append((qid, case, hidden))
    guards = sorted({d for q in lab.questions.values() for d in q.forbid})
    events, isolation, wall_hit, seconds = run_in_sandbox(cells, requests, guards, options)
    record.update(isolation=isolation, seconds=round(seconds, 2))

    status = "graded"
    replies = {}
    for e in events:
        if e["type"] == "request" and isinstance(e.get("index"), int) and e["index"] not in replies:
            replies[e["index"]] = e
            if e.get("status") in ("timeout", "died") and status == "graded":
                status = "check timeout" if e["status"] == "timeout" else "kernel died"
        elif e["type"] == "cell" and e.get("lost"):
            record["notes"].append(f"{e.get('label')}: the kernel {e['lost']} in this cell; it "
                                   "was skipped and the kernel restarted")
            status = "kernel died" if e["lost"] == "died" else "cell timeout"
        elif e["type"] == "cell" and e.get("error") and \
                not str(e["error"]).startswith("NotImplementedError"):
            record["notes"].append(f"{e.get('label')}: raised {e['error']}"[:300])
        elif e["type"] in ("gave up", "worker error"):
            record["notes"].append(str(e.get("message"))[:500])
            status = "kernel lost" if e["type"] == "gave up" else "grader error"
        elif e["type"] == "done" and e.get("output_bytes", 0) > 10_000_000:
            record["notes"].append(f"printed {e['output_bytes'] / 1e6:.0f} MB of output")
    if wall_hit:
        status = "wall-clock limit"
        record["notes"].append(f"stopped after the {options.timeout:g} s limit per submission; "
                               "checks not reached score 0")

    outcomes: dict[str, list[tuple[Outcome, bool]]] = {qid: [] for qid in lab.questions}
    for j, (qid, case, hidden) in enumerate(cases):
        q = lab[qid]
        reply = replies.get(j)
        if q.cell not in answered:
            outcome = Outcome(False, "the answer cell is missing", case.description)
        elif reply is None:
            outcome = Outcome(False, "not run (the submission stopped before this check)",
                              case.description)
        elif reply.get("status") != "ok":
            outcome = Outcome(False, f"{reply.get('status')}: {reply.get('message', '')}",
                              case.description)
        elif set(reply.get("forbidden") or ()) & set(q.forbid):
            called = sorted(set(reply["forbidden"]) & set(q.forbid))
            outcome = Outcome(False, f"calls coursekit's own {', '.join(called)}: "
                              "write your own implementation", case.description)
        else:
            try:
                outcome = q.judge_answer(case, decode(reply.get("result")))
            except Exception as exc:  # noqa: BLE001 - a malformed answer
                outcome = Outcome(False, f"could not be checked: {type(exc).__name__}: "
                                  f"{str(exc)[:200]}", case.description)
        outcomes[qid].append((outcome, hidden))

    tampering, hiding = suspicious_code(student_code)
    if tampering:
        status = "tampering"
        record["notes"].append(f"the code reaches into the grader ({', '.join(tampering)}): "
                               "every question scores 0; a TA should look at this submission")
    elif hiding:
        status = f"{status}, flagged for review"
        record["notes"].append(f"uses {', '.join(hiding)}, which can hide what code does: points "
                               "kept, but a TA should look at this submission")
    for qid, q in lab.questions.items():
        res = results[qid]
        # Read only the answer cell itself: teaching cells may call coursekit for
        # illustration; calls made while an answer runs are caught in the sandbox.
        banned = forbidden_uses([answered[q.cell]], q.forbid) if q.cell in answered else []
        got = [o for o, _ in outcomes[qid]]
        res.points = 0.0 if banned or tampering else q.score(got)
        if banned:
            res.note = (f"uses coursekit's own {', '.join(banned)}, which this question asks you "
                        "to write yourself: 0 points")
        elif q.cell not in answered:
            res.note = "answer cell missing"
        elif got and all(o.message.startswith("not implemented") for o in got):
            res.note = "not implemented yet"
        for outcome, hidden in outcomes[qid]:
            if hidden:
                res.hidden_total += 1
                res.hidden_passed += outcome.passed
            else:
                res.public.append({"description": outcome.description, "passed": outcome.passed,
                                   "message": outcome.message[:1000]})
    record["questions"] = {k: asdict(v) for k, v in results.items()}
    record["total"] = round(sum(r.points for r in results.values()), 4)
    record["status"] = status
    return record


# ----------------------------------------------------------------------------------------------
# Many submissions
# ----------------------------------------------------------------------------------------------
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
            lines.append(f"- hidden checks: {q['hidden_passed']} of {q['hidden_total']} passed")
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


def _unique_students(records: list[dict]) -> None:
    seen: dict[str, int] = {}
    for r in sorted(records, key=lambda r: r["file"]):
        base = r["student"]
        seen[base] = seen.get(base, 0) + 1
        if seen[base] > 1:
            r["student"] = f"{base}-{seen[base]}"
            r["notes"].append(f"student id {base!r} is used by another submission too")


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
    files = sorted(p for p in submissions.glob("*.ipynb") if p.is_file() or p.is_symlink())
    done_dir = out / "results"
    records, todo = {}, []
    for p in files:
        saved = done_dir / f"{p.stem}.json"
        if saved.exists():
            try:
                old = json.loads(saved.read_text())
                if not p.is_symlink() and \
                        old.get("sha256") == hashlib.sha256(p.read_bytes()).hexdigest() and \
                        old.get("version") == RESULTS_VERSION:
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
                record = {"version": RESULTS_VERSION, "file": p.name, "student": student_id(p),
                          "sha256": "",
                          "status": f"grader error: {type(exc).__name__}: {exc}"[:300],
                          "total": 0.0, "max": lab_obj.max_points, "notes": [],
                          "isolation": isolation, "seconds": 0.0,
                          "questions": {qid: asdict(QuestionResult(0.0, q.points, q.title))
                                        for qid, q in lab_obj.questions.items()}}
            _atomic_write(done_dir / f"{p.stem}.json", json.dumps(record, indent=1))
            records[p.name] = record
            bar.update(1)
            current = [dict(r, notes=list(r["notes"])) for r in records.values()]
            _unique_students(current)
            _write_reports(out, current, lab_obj, isolation, feedback_for={p.name})
        bar.close()
    finally:
        if own:
            executor.shutdown(wait=True)
    final = [dict(r, notes=list(r["notes"])) for r in records.values()]
    _unique_students(final)
    _write_reports(out, final, lab_obj, isolation)
    return sorted(final, key=lambda r: r["file"])
