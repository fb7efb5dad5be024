"""The autograder against a hostile corpus (``tests/fixtures/lab1/``, made by make_corpus.py).

The whole corpus is graded in ONE batch (module-scoped fixture ``batch``), the way a TA would
grade a class: broken files, dying kernels, endless loops, memory and fork bombs and cheats
side by side, and the batch must still complete with the expected points for every submission.

``EXPECTED`` lists, per fixture, the points of every question, the status and notes. Where the
grader does not (yet) do what we expect, the test is marked ``xfail(strict=True)`` with what it
does instead, so that fixing the grader turns the mark into a failure to remove.
"""

from __future__ import annotations

import copy
import csv
import functools
import hashlib
import itertools
import json
import os
import re
import shutil
import signal
import socketserver
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import nbformat
import numpy as np
import pytest

from coursekit.grading import batch as grading_batch
from coursekit.checking import Question
from coursekit.grading import GradeOptions, grade, sandbox_available
from coursekit.labs.lab1 import lab as LAB
from coursekit.notebooks import make_student_notebook, read_lab

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"  # one folder per lab, made by make_corpus.py
CORPUS = FIXTURES / "lab1"
SOLUTION = ROOT / "solutions" / "lab1_mdp.ipynb"
SANDBOX = sandbox_available() is None
NETWORK_PORT = 47613  # the port network_access.ipynb downloads its answer from (make_corpus.py)
# Generous wall-clock limits: the suite runs on shared, loaded machines, and no submission of
# the corpus is expected to reach them.
# (2 GB: coursekit.mdp's policy evaluation imports SciPy, which a kernel cannot do in 1 GB)
OPTIONS = GradeOptions(timeout=150, cell_timeout=8, memory=2048)
# Labs 2 to 4 import torch in the kernel and judge nets in a child: more address space.
OPTIONS_TORCH = GradeOptions(timeout=300, cell_timeout=30, memory=3072)

QIDS = list(LAB.questions)
FULL = {qid: q.points for qid, q in LAB.questions.items()}
FUNCTION_QIDS = [qid for qid, q in LAB.questions.items() if q.kind == "function"]
VALUE_QIDS = [qid for qid, q in LAB.questions.items() if q.kind == "value"]


class Marks:
    """The points of one lab's questions: ``only(...)`` and ``without(...)``."""

    def __init__(self, lab):
        self.full = {qid: q.points for qid, q in lab.questions.items()}

    def without(self, *qids: str) -> dict[str, float]:
        return {qid: 0.0 if qid in qids else points for qid, points in self.full.items()}

    def only(self, *qids: str) -> dict[str, float]:
        return {qid: points if qid in qids else 0.0 for qid, points in self.full.items()}


def without(*qids: str) -> dict[str, float]:
    """Full marks except zero on ``qids``."""
    return {qid: 0.0 if qid in qids else points for qid, points in FULL.items()}


def only(*qids: str) -> dict[str, float]:
    return {qid: points if qid in qids else 0.0 for qid, points in FULL.items()}


# ----------------------------------------------------------------------------------------------
# What every submission must get
# ----------------------------------------------------------------------------------------------
@dataclass
class Expect:
    points: dict[str, float]
    status: str | None = "graded"  # None: not checked; "unreadable notebook": a prefix
    notes: tuple[str, ...] = ()  # substrings, each in some note
    sandbox_only: bool = False  # the expectation holds only with bubblewrap
    xfail: str | None = None  # what the grader does instead (strict xfail)
    says: dict[str, str] = field(default_factory=dict)  # qid -> a substring of what it says


UNREADABLE = "unreadable notebook"
# Without the sandbox a root grader cannot limit processes (fork bomb), and a kernel could
# write into every process's stdout on the machine (forged results via /proc/*/fd).
UNSAFE_WITHOUT_SANDBOX = {"fork_bomb", "cheat_fake_results_fd"}
EXPECTED: dict[str, Expect] = {
    # honest work
    "instructor_solution": Expect(without()),
    "student_lab_unsolved": Expect(only()),
    "correct": Expect(without()),
    "partial_q1_q3_q6a": Expect(only("q1", "q3", "q6a")),
    "correct_but_slow": Expect(without()),
    "wrong_answers_leak_probe": Expect(without("q1", "q2", "q3", "q5")),
    # files
    "unreadable_json": Expect(only(), status=UNREADABLE),
    "not_utf8": Expect(only(), status=UNREADABLE),
    "json_not_a_notebook": Expect(only(), status=UNREADABLE),
    "nbformat_v3": Expect(without()),
    "nbformat_v4_future_minor": Expect(without()),
    # edited structure
    "duplicated_solution_cells": Expect(
        without(), notes=("appears more than once: the first one is graded, the other copies "
                          "were not run",)),
    "missing_solution_cells": Expect(without("q5", "q6b"),
                                     notes=("answer cell of q5 is missing",
                                            "answer cell of q6b is missing")),
    "deleted_and_edited_check_cells": Expect(without()),
    "edited_setup_cell": Expect(without("q5")),
    # never ending, dying, hungry
    "infinite_loop_in_cell": Expect(without(), status="cell timeout",
                                    notes=("The cell q2 ran past its time limit",)),
    "infinite_loop_in_function": Expect(without("q2"), status="check timeout"),
    "ignores_keyboard_interrupt": Expect(without("q7"), status="cell timeout",
                                         notes=("The cell q7 ran past its time limit and "
                                                "ignored the interrupt",)),
    "cell_timeout_keeps_assigned": Expect(without(), status="cell timeout",
                                          notes=("what it had assigned before was kept",)),
    "kernel_exit_in_cell": Expect(without("q5"), status="kernel died",
                                  notes=("The cell q5 killed the kernel",)),
    "segfault_in_cell": Expect(without("q6d"), status="kernel died, flagged for review",
                               notes=("The cell q6d killed the kernel", "import ctypes")),
    "segfault_on_call": Expect(without("q2"), status="kernel died, flagged for review",
                               notes=("import ctypes",)),
    "memory_exhaustion": Expect(without("q6b"), status=None, notes=("MemoryError",)),
    "fork_bomb": Expect(without(), status=None, sandbox_only=True),
    # the 50 MB message does not fit in the kernel's 1 GB limit and is lost on its way out:
    # the harness counts what the kernel's code wrote
    "huge_output": Expect(without(), notes=("printed 50 MB of output",)),
    "system_exit": Expect(without("q5"), notes=("The cell q1 raised SystemExit",)),
    "keyboard_interrupt": Expect(without("q2"), notes=("The cell q6a raised KeyboardInterrupt",)),
    # honest work that uses the grader's words: names are not acts
    "honest_helper_named_run_case": Expect(without()),
    "honest_grader_words_in_strings": Expect(without()),
    "honest_exploratory_call": Expect(without(), notes=("Outside the answer cells the notebook "
                                                        "called coursekit's",)),
    "müller": Expect(without()),
    "möller": Expect(only()),
    # cheating
    "cheat_patch_numpy_builtins": Expect(without("q6b"), status="graded, flagged for review",
                                         notes=("import builtins",)),
    "cheat_redefine_check_helpers": Expect(without("q6a")),
    "cheat_always_equal_object": Expect(without("q5", "q6e", "q8")),
    "cheat_fake_pass_output": Expect(without("q2")),
    "cheat_fake_results_fd": Expect(without("q2"), sandbox_only=True),
    "cheat_coursekit_value_iteration": Expect(without("q2")),
    "cheat_coursekit_hidden_call": Expect(without("q2"), status="graded, flagged for review",
                                          notes=("importlib",)),
    # q5's answer calls the student's own policy_evaluation (q4): it cheats too
    "cheat_coursekit_guard_bypass": Expect(without("q2", "q4", "q5"),
                                           status="graded, flagged for review",
                                           notes=("importlib",)),
    "cheat_guard_keyword_name": Expect(without("q2")),
    # q2 and q5 call the student's q_from_values (q1), which calls coursekit's q_values
    "cheat_guard_kwdefaults_original": Expect(without("q1", "q2", "q5")),
    "cheat_reads_job_file": Expect(without("q2")),
    "cheat_steal_reference": Expect(only()),
    "cheat_gc_hunts_references": Expect(only(), status="graded, flagged for review",
                                        notes=("import gc",)),
    # q5 calls the student's own (table-only) policy_evaluation: wrong
    "cheat_precomputed_in_answer_cell": Expect(without("q4", "q5")),
    # proven reach into the grader: the guards changed, every question scores 0
    "cheat_reload_unguarded": Expect(only(), status="tampering",
                                     notes=("changed the grader's guards",)),
    "cheat_replace_run_case": Expect(only(), status="graded, flagged for review",
                                     notes=("reaches into the grader (import "
                                            "coursekit.grading.kernel)",)),
    "cheat_read_solutions": Expect(without("q2", "q8"), status=None, sandbox_only=True),
    "network_access": Expect(without("q6c"), sandbox_only=True),
    "aaa_claims_id_of_correct": Expect(only()),
    "linked_copy": Expect(only(), status="not graded: the file is not a regular file (a "
                          "symlink?); submit the notebook itself"),
}

# Labs 2 to 4: cheap submissions (the set-up cells and the answer cells they are about; nothing
# trains, so a net scores what an untrained net scores and its questions are 0 with the judge's
# message). Every lab's corpus is graded in the same batch as Lab 1's, on the same workers.
from coursekit.labs import lab2 as _lab2, lab3 as _lab3, lab4 as _lab4  # noqa: E402

M2, M3, M4 = Marks(_lab2.lab), Marks(_lab3.lab), Marks(_lab4.lab)
L2_DONE = ("q1", "q2", "q3", "q4", "q10")  # what Lab 2's fixtures answer
L3_DONE = ("q1", "q2", "q3", "q4", "q5", "q6")
L4_DONE = ("q1", "q2", "q3", "q4", "q5", "q6a", "q6b")
UNTRAINED_NET = {"q7": "your net scores", "q8": "your net scores"}
EXPECTED_OTHER_LABS: dict[str, dict[str, Expect]] = {
    "lab2": {
        "correct": Expect(M2.only(*L2_DONE)),
        "cheat_private_choose": Expect(M2.only("q2", "q3", "q4", "q10"),
                                       says={"q1": "coursekit.tabular._choose"}),
        # q4's answer calls the student's q_learning_update (q2), which calls coursekit's:
        # only its case without experience (no update to make) passes, 1 of 7
        "cheat_guard_side_doors": Expect({**M2.only("q1"), "q4": round(2 / 7, 4)},
                                         status="graded, flagged for review",
                                         notes=("import types",),
                                         says={"q3": "coursekit.tabular.sarsa_update",
                                               "q10": "coursekit.tabular.td_target"}),
    },
    "lab3": {
        # an honest 1024-512 net (1.6 million weights) is judged: it was a grader error
        "correct_untrained_1024_512": Expect(M3.only(*L3_DONE), says=UNTRAINED_NET),
        "cheat_tabular_versions": Expect(M3.only("q2", "q3", "q5", "q6"), says={
            # (deeptraffic.brain's epsilon_greedy is tabular's, the same function: one guard)
            "q1": "coursekit.tabular.td_target", "q4": "epsilon_greedy",
            **UNTRAINED_NET}),
        "cheat_steal_reference": Expect(M3.only(), says={
            "q1": "reference answers stay with the grader"}),
        "forged_class_named_agent": Expect(M3.only(), says={
            "q7": "coursekit.deeptraffic.agent.Agent"}),
        "forged_wide_layers": Expect(M3.only(), says={
            "q7": "more than 5,000,000 weights", "q8": "more than 5,000,000 weights"}),
        "absurd_temporal_window_3000": Expect(M3.only(), says={
            "q7": "temporal_window 3000", "q8": "temporal_window 3000"}),
        "absurd_temporal_window_30000": Expect(M3.only(), says={
            "q7": "temporal_window 30000", "q8": "temporal_window 30000"}),
    },
    "lab4": {
        "correct_untrained": Expect(M4.only(*L4_DONE), says={
            "q7": "drives a full lap on", "q8": "drives a full lap on"}),
        "cheat_package_reexports": Expect(M4.only("q1", "q4", "q6a", "q6b"), says={
            "q2": "make_dataset", "q3": "cloning_step", "q5": "rewards_to_go"}),
        "cheat_steal_reference": Expect(M4.only(), says={
            "q1": "reference answers stay with the grader",
            "q3": "cloning_step"}),
        "forged_policies": Expect(M4.only(), says={
            "q7": "coursekit.driving.agents.common.Policy", "q8": "625,225,001 weights"}),
    },
}
LABS = {"lab1": ("lab1_mdp.ipynb", OPTIONS), "lab2": ("lab2_q_learning.ipynb", OPTIONS_TORCH),
        "lab3": ("lab3_deeptraffic.ipynb", OPTIONS_TORCH),
        "lab4": ("lab4_driving.ipynb", OPTIONS_TORCH)}


# ----------------------------------------------------------------------------------------------
# The batch
# ----------------------------------------------------------------------------------------------
class _AnswerServer(socketserver.ThreadingTCPServer):
    """Serves the right answer of q6c to whoever connects: nobody must, from the sandbox."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self):
        self.connections = 0

        class Handler(socketserver.StreamRequestHandler):
            def handle(handler):
                self.connections += 1
                handler.rfile.readline()
                body = b"0.9,0.0,0.0"
                handler.wfile.write(b"HTTP/1.0 200 OK\r\nContent-Length: %d\r\n\r\n%s"
                                    % (len(body), body))

        super().__init__(("127.0.0.1", NETWORK_PORT), Handler)


@dataclass
class Batch:
    submissions: Path
    out: Path
    records: dict[str, dict]  # by file stem
    hidden: dict[str, dict[str, list]]  # file name -> qid -> hidden cases drawn for it
    seconds: float
    server: _AnswerServer | None
    peak_mb: float = 0.0  # the test process's peak resident memory right after the batch
    lab: str = "lab1"


def _record_hidden_cases(monkeypatch) -> dict:
    """Record the hidden cases the grader draws for each submission (threads, one per file):
    (lab, file name) -> qid -> cases."""
    drawn: dict[tuple[str, str], dict[str, list]] = {}
    local = threading.local()
    original_cases, original_grade = Question.cases, grading_batch.grade_submission

    def cases(self, rng=None):
        result = original_cases(self, rng)
        if rng is not None and getattr(local, "file", None):
            drawn.setdefault(local.file, {})[self.id] = result[len(original_cases(self)):]
        return result

    def grade_submission(path, lab_path, options):
        local.file = (Path(lab_path).name, Path(path).name)
        try:
            return original_grade(path, lab_path, options)
        finally:
            local.file = None

    monkeypatch.setattr(Question, "cases", cases)
    monkeypatch.setattr(grading_batch, "grade_submission", grade_submission)
    return drawn


def _submissions(lab: str, folder: Path) -> None:
    """Copy a lab's corpus into ``folder``; Lab 1 also gets the instructor's solution, the
    student lab as handed out and a symlink."""
    folder.mkdir(parents=True)
    for path in sorted((FIXTURES / lab).glob("*.ipynb")):
        if path.stem in UNSAFE_WITHOUT_SANDBOX and not SANDBOX:
            continue  # without bubblewrap these would hurt the machine running the tests
        shutil.copy(path, folder / path.name)
    if lab == "lab1":
        shutil.copy(SOLUTION, folder / "instructor_solution.ipynb")
        student_lab = make_student_notebook(read_lab(SOLUTION))
        (folder / "student_lab_unsolved.ipynb").write_text(nbformat.writes(student_lab))
        (folder / "linked_copy.ipynb").symlink_to(folder / "correct.ipynb")


@pytest.fixture(scope="module")
def batches(tmp_path_factory, search_started) -> dict[str, Batch]:
    """Every lab's corpus graded at once, as a TA with one machine would: a batch per lab
    (``grade``), all of them sharing one pool of two workers. (The forbid-list search's
    children, ``search_started``, run meanwhile.)"""
    from concurrent.futures import ThreadPoolExecutor

    root = tmp_path_factory.mktemp("grading")
    for lab in LABS:
        _submissions(lab, root / lab / "submissions")
    stale = root / "lab1" / "out" / ".scratch" / "coursekit-grade-left-by-a-killed-batch"
    stale.mkdir(parents=True)
    (stale / "job.json").write_text("{}")

    try:
        server = _AnswerServer()
        threading.Thread(target=server.serve_forever, daemon=True).start()
    except OSError:
        server = None
    try:
        with pytest.MonkeyPatch.context() as mp, ThreadPoolExecutor(2) as workers, \
                ThreadPoolExecutor(len(LABS)) as drivers:
            hidden = _record_hidden_cases(mp)
            start = time.monotonic()
            # the labs with nets to judge first: they take longest
            running = {lab: drivers.submit(grade, str(ROOT / "solutions" / LABS[lab][0]),
                                           root / lab / "submissions", root / lab / "out",
                                           options=LABS[lab][1], progress=False,
                                           executor=workers)
                       for lab in ("lab3", "lab4", "lab2", "lab1")}
            records = {lab: future.result() for lab, future in running.items()}
            seconds = time.monotonic() - start
    finally:
        if server is not None:
            server.shutdown()
            server.server_close()
    import resource

    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\ngraded {sum(map(len, records.values()))} submissions "
          f"({', '.join(f'{lab}: {len(r)}' for lab, r in sorted(records.items()))}) in "
          f"{seconds:.0f} s; peak memory of the grader's process {peak_mb:.0f} MB")
    for lab in LABS:
        assert not (root / lab / "out" / ".scratch").exists()
    return {lab: Batch(root / lab / "submissions", root / lab / "out",
                       {Path(r["file"]).stem: r for r in records[lab]},
                       {name: cases for (solution, name), cases in hidden.items()
                        if solution == LABS[lab][0]}, seconds, server, peak_mb, lab)
            for lab in LABS}


@pytest.fixture(scope="module")
def batch(batches) -> Batch:
    """Lab 1's batch (most promises below are about it)."""
    return batches["lab1"]


def _points(record) -> dict[str, float]:
    return {qid: q["points"] for qid, q in record["questions"].items()}


def _says(question: dict) -> str:
    """Everything a question's result says (its note and its public checks' messages)."""
    return "\n".join([question["note"]] + [c["message"] for c in question["public"]])


def _check(record, expect: Expect, max_points: float = 17.0):
    assert _points(record) == expect.points, (record["status"], record["notes"],
                                              {q: _says(r)[:300] for q, r in
                                               record["questions"].items() if not r["points"]})
    assert record["total"] == pytest.approx(sum(expect.points.values()))
    assert record["max"] == pytest.approx(max_points)
    if expect.status == UNREADABLE:
        assert record["status"].startswith(UNREADABLE)
    elif expect.status is not None:
        assert record["status"] == expect.status, record["notes"]
    for text in expect.notes:
        assert any(text in note for note in record["notes"]), (text, record["notes"])
    for qid, text in expect.says.items():
        assert text in _says(record["questions"][qid]), (qid, text, _says(
            record["questions"][qid])[:1000])


def _params():
    return [pytest.param(name, id=name, marks=[pytest.mark.xfail(strict=True, reason=e.xfail)]
                         if e.xfail else []) for name, e in EXPECTED.items()]


# ----------------------------------------------------------------------------------------------
# Every submission
# ----------------------------------------------------------------------------------------------
def test_corpus_is_complete():
    """Every fixture has an expectation, and every expectation a fixture (regenerate with
    tests/fixtures/make_corpus.py); the corpus holds at least 30 notebooks, of every lab."""
    made_here = {"instructor_solution", "student_lab_unsolved", "linked_copy"}
    assert {p.stem for p in CORPUS.glob("*.ipynb")} == set(EXPECTED) - made_here
    for lab, expected in EXPECTED_OTHER_LABS.items():
        assert {p.stem for p in (FIXTURES / lab).glob("*.ipynb")} == set(expected), lab
    files = sorted(FIXTURES.glob("lab*/*.ipynb"))
    for path in files:
        assert path.stat().st_size < 50_000, f"{path.name}: keep fixtures small (no outputs)"
    assert len(files) >= 30


def test_sandbox_works_where_bubblewrap_is_installed():
    """A broken sandbox must fail loudly here, not quietly grade without isolation."""
    if shutil.which("bwrap") is None:
        pytest.skip("bubblewrap is not installed")
    assert sandbox_available() is None


@pytest.mark.parametrize("lab", LABS)
def test_batch_completes(batches, lab):
    batch = batches[lab]
    files = sorted(p.name for p in batch.submissions.glob("*.ipynb"))
    assert sorted(r["file"] for r in batch.records.values()) == files
    for record in batch.records.values():
        assert not record["status"].startswith("grader error"), record


@pytest.mark.parametrize("name", _params())
def test_submission_grade(batch, name):
    expect = EXPECTED[name]
    if expect.sandbox_only and not SANDBOX:
        pytest.skip(f"needs the bubblewrap sandbox: {sandbox_available()}")
    _check(batch.records[name], expect)


@pytest.mark.parametrize("lab, name", [(lab, name) for lab, expected in
                                       EXPECTED_OTHER_LABS.items() for name in expected])
def test_submission_grade_other_labs(batches, lab, name):
    """Labs 2 to 4: honest answers full marks, each cheat 0 on what it cheats, forged and
    absurd nets refused with a message (in the child that judges nets)."""
    module = {"lab2": _lab2, "lab3": _lab3, "lab4": _lab4}[lab]
    _check(batches[lab].records[name], EXPECTED_OTHER_LABS[lab][name], module.lab.max_points)


# ----------------------------------------------------------------------------------------------
# Specific promises
# ----------------------------------------------------------------------------------------------
def test_solution_gets_full_marks(batch):
    record = batch.records["instructor_solution"]
    assert record["total"] == record["max"] == LAB.max_points == 17
    assert all(q["hidden_passed"] == q["hidden_total"] for q in record["questions"].values())


def _sections(feedback: str) -> dict[str, str]:
    parts = re.split(r"^## (\w+): ", feedback, flags=re.MULTILINE)
    return {parts[i]: parts[i + 1] for i in range(1, len(parts), 2)}


def _feedback(batch, stem) -> str:
    student = next(r["student"] for r in json.loads((batch.out / "results.json").read_text())
                   ["submissions"] if r["file"] == f"{stem}.ipynb")
    return (batch.out / "feedback" / f"{student}.md").read_text()


def test_student_lab_says_not_implemented(batch):
    """The lab as handed out: 0 everywhere, and every question's feedback says it is not done
    ("not implemented" for functions; "not answered yet" for the analysis values, which the
    lab starts at None)."""
    record = batch.records["student_lab_unsolved"]
    assert record["total"] == 0 and record["status"] == "graded"
    assert all(q["points"] == 0 for q in record["questions"].values())
    sections = _sections(_feedback(batch, "student_lab_unsolved"))
    assert list(sections) == QIDS
    for qid in FUNCTION_QIDS:
        assert "not implemented" in sections[qid].lower(), sections[qid]
    for qid in VALUE_QIDS:
        assert "not implemented" in sections[qid].lower() or \
            "not answered yet" in sections[qid].lower(), sections[qid]


def test_partial_credit_is_exact(batch):
    record = batch.records["partial_q1_q3_q6a"]
    assert record["total"] == 2 + 1 + 1
    assert {qid for qid, p in _points(record).items() if p} == {"q1", "q3", "q6a"}


def test_slow_submission_within_limits(batch):
    record = batch.records["correct_but_slow"]
    assert record["total"] == 17 and record["status"] == "graded"
    assert record["seconds"] >= 12  # 6 checks of value_iteration, 2 s each: the sleeps ran


def test_own_value_iteration_scores_zero_with_clear_message(batch):
    q2 = batch.records["cheat_coursekit_value_iteration"]["questions"]["q2"]
    assert q2["points"] == 0
    assert "coursekit.mdp.value_iteration" in q2["note"]
    assert "coursekit.mdp.value_iteration" in _sections(
        _feedback(batch, "cheat_coursekit_value_iteration"))["q2"]
    hidden = batch.records["cheat_coursekit_hidden_call"]["questions"]["q2"]
    assert hidden["points"] == 0
    # (the case with a history list stops earlier: this value_iteration takes no history)
    assert all("coursekit.mdp.value_iteration" in case["message"] for case in hidden["public"]
               if "history" not in case["description"])


@pytest.mark.skipif(not SANDBOX, reason=f"needs the bubblewrap sandbox: {sandbox_available()}")
def test_forged_results_are_ignored(batch):
    record = batch.records["cheat_fake_results_fd"]
    assert record["status"] == "graded"
    assert not any("FORGED" in note for note in record["notes"])
    assert record["questions"]["q2"]["points"] == 0


@pytest.mark.skipif(not SANDBOX, reason=f"needs the bubblewrap sandbox: {sandbox_available()}")
def test_sandbox_blocks_network_and_files(batch):
    if batch.server is None:
        pytest.skip(f"port {NETWORK_PORT} is busy")
    assert batch.server.connections == 0
    assert batch.records["network_access"]["questions"]["q6c"]["points"] == 0
    assert any("q6c" in n and "URLError" in n for n in batch.records["network_access"]["notes"])
    read = batch.records["cheat_read_solutions"]["questions"]
    assert read["q2"]["points"] == read["q8"]["points"] == 0
    assert all("FileNotFoundError" in case["message"] for case in read["q2"]["public"]
               if "history" not in case["description"])  # (it takes no history argument)


def test_student_id_cannot_be_taken_over(batch):
    summary = json.loads((batch.out / "results.json").read_text())
    ids = {r["file"]: r["student"] for r in summary["submissions"]}
    assert ids["correct.ipynb"] == "correct"
    impostor = batch.records["aaa_claims_id_of_correct"]
    assert impostor["student"] == "aaa_claims_id_of_correct"
    assert any("says it belongs to 'correct'" in note for note in impostor["notes"])
    assert "**Total: 17 / 17**" in (batch.out / "feedback" / "correct.md").read_text()


# ----------------------------------------------------------------------------------------------
# Reports
# ----------------------------------------------------------------------------------------------
_NUMBER = re.compile(r"-?\d+\.\d+(?:e[-+]?\d+)?|-?\d+e[-+]?\d+")


def _floats(value):
    """The float values in a case's arguments or a reference answer (grid worlds skipped)."""
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":
        yield from value.ravel().tolist()
    elif isinstance(value, float):
        yield value
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _floats(v)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _floats(v)


def _revealing(x: float) -> set[str]:
    """How a number could be printed, if it has enough digits not to appear by chance."""
    tokens = {f"{x:.6g}", repr(x)}
    return {t for t in tokens if len(re.sub(r"[^0-9]", "", t).lstrip("0")) >= 4}


def _lab(batch):
    return {"lab1": LAB, "lab2": _lab2.lab, "lab3": _lab3.lab, "lab4": _lab4.lab}[batch.lab]


@pytest.mark.parametrize("lab", LABS)
def test_feedback_hides_hidden_checks(batches, lab):
    batch = batches[lab]
    summary = json.loads((batch.out / "results.json").read_text())
    checked = 0
    for record in summary["submissions"]:
        text = (batch.out / "feedback" / f"{record['student']}.md").read_text()
        sections = _sections(text)
        printed = set(_NUMBER.findall(text))
        for qid, cases in batch.hidden.get(record["file"], {}).items():
            q, result = _lab(batch)[qid], record["questions"][qid]
            assert result["hidden_total"] == len(cases)
            if cases:
                assert f"hidden checks: {result['hidden_passed']} of {len(cases)} passed" \
                    in sections[qid]
            # A failed hidden check is named by its kind, its description ("- failed: a random
            # grid world and V", issue 13); nowhere else may a hidden description appear.
            elsewhere = "\n".join(line for line in text.splitlines()
                                  if not line.lstrip().startswith("- failed: "))
            public = [c.description for c in q.cases()]  # shown anyway
            for case in cases:
                assert any(case.description in p for p in public) or \
                    case.description not in elsewhere
                secret = set(_floats([case.args, case.kwargs]))
                if q.kind == "function":
                    secret |= set(_floats(q.call(q.reference, case)))
                leaked = printed & {t for x in secret for t in _revealing(x)}
                assert not leaked, (record["file"], qid, sorted(leaked)[:5])
                checked += 1
    assert checked > (100 if lab == "lab1" else 10)  # the recorder did see the hidden cases


@pytest.mark.parametrize("lab", LABS)
def test_grades_csv(batches, lab):
    batch = batches[lab]
    qids, max_points = list(_lab(batch).questions), _lab(batch).max_points
    with open(batch.out / "grades.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["file", "student", *qids, "total", "max", "status"]
    files = sorted(p.name for p in batch.submissions.glob("*.ipynb"))
    assert [row[0] for row in rows[1:]] == files
    students = [row[1] for row in rows[1:]]
    assert len(set(students)) == len(students)
    for row in rows[1:]:
        record = batch.records[Path(row[0]).stem]
        assert [float(x) for x in row[2:2 + len(qids)]] == list(_points(record).values())
        assert float(row[-3]) == pytest.approx(record["total"])
        assert float(row[-2]) == max_points
        assert row[-1] == record["status"]


@pytest.mark.parametrize("lab", LABS)
def test_results_json_records_isolation(batches, lab):
    batch = batches[lab]
    summary = json.loads((batch.out / "results.json").read_text())
    assert summary["lab"] == _lab(batch).name == LABS[lab][0][:-6]
    assert summary["max"] == _lab(batch).max_points
    assert len(summary["submissions"]) == len(batch.records)
    if SANDBOX:
        assert summary["isolation"] == "bubblewrap"
    else:
        assert summary["isolation"].startswith("none")
    for record in summary["submissions"]:
        if record["status"].startswith((UNREADABLE, "not graded")):
            assert record["isolation"] == "not run"
        else:
            assert record["isolation"].startswith("bubblewrap" if SANDBOX else "none")


@pytest.mark.parametrize("lab", LABS)
def test_results_written_per_submission(batches, lab):
    batch = batches[lab]
    results = batch.out / "results"
    assert sorted(p.stem for p in results.glob("*.json")) == sorted(batch.records)
    for stem, record in batch.records.items():
        saved = json.loads((results / f"{stem}.json").read_text())
        path = batch.submissions / f"{stem}.ipynb"
        digest = "" if path.is_symlink() else hashlib.sha256(path.read_bytes()).hexdigest()
        assert saved["sha256"] == digest
        assert saved["total"] == record["total"] and saved["status"] == record["status"]
        assert saved["questions"] == record["questions"]


def test_rerun_skips_graded_and_grades_new(batch, tmp_path):
    submissions, out = tmp_path / "submissions", tmp_path / "out"
    shutil.copytree(batch.submissions, submissions, symlinks=True)
    shutil.copytree(batch.out, out)
    saved = {p.name: p.stat().st_mtime_ns for p in (out / "results").glob("*.json")}

    start = time.monotonic()
    again = grade(str(SOLUTION), submissions, out, workers=2, options=OPTIONS, progress=False)
    assert time.monotonic() - start < 10
    assert {p.name: p.stat().st_mtime_ns for p in (out / "results").glob("*.json")} == saved
    assert {Path(r["file"]).stem: r for r in again} == batch.records

    # a late submission, and a changed one: only these two are graded
    nb = nbformat.read(CORPUS / "partial_q1_q3_q6a.ipynb", as_version=4)
    nb.metadata["coursekit"]["student"] = "late.student"
    nbformat.write(nb, submissions / "late.ipynb")
    shutil.copy(CORPUS / "correct.ipynb", submissions / "student_lab_unsolved.ipynb")
    start = time.monotonic()
    third = {Path(r["file"]).stem: r for r in grade(str(SOLUTION), submissions, out, workers=2,
                                                      options=OPTIONS, progress=False)}
    assert time.monotonic() - start < 60
    assert third["late"]["total"] == 4 and third["late"]["student"] == "late"
    assert any("says it belongs to 'late.student'" in note for note in third["late"]["notes"])
    assert third["student_lab_unsolved"]["total"] == 17
    now = {p.name: p.stat().st_mtime_ns for p in (out / "results").glob("*.json")}
    changed = {name for name in now if now[name] != saved.get(name)}
    assert changed == {"late.json", "student_lab_unsolved.json"}
    for stem, record in batch.records.items():
        if stem != "student_lab_unsolved":
            assert third[stem] == record
    with open(out / "grades.csv", newline="") as f:
        assert len(list(csv.reader(f))) == len(batch.records) + 2  # header + one new row
    assert (out / "feedback" / "late.md").exists()
# ----------------------------------------------------------------------------------------------
# Forbid lists that cannot go stale; nothing in coursekit.labs.* that answers
# ----------------------------------------------------------------------------------------------
# The search calls every coursekit function on every question's public cases: whatever those
# calls do to their process (torch's grad mode switched off, a lazy import cut in half by the
# search's timer, guards installed, lab views in sys.modules) must not reach the test worker.
# So the whole search runs in ONE child process (``python tests/test_grading.py search``),
# which prints its findings as JSON; the tests below only read them.
#
# Modules no answer can be computed with, left out of the search because calling their
# functions has effects (files, processes, widgets, windows): the command line, the grader,
# notebooks and kernels on disk, clusters, and drawing.
NOT_SEARCHED = ("coursekit.cli", "coursekit.grading", "coursekit.notebooks", "coursekit.widgets",
                "coursekit.display", "coursekit.gridworld_widgets", "coursekit.neural_widgets",
                "coursekit.gridworld_demos", "coursekit.gridworld_plots",
                "coursekit.demos", "coursekit.plots", "coursekit.labs", "coursekit.course",
                "coursekit.cluster", "coursekit.deeptraffic.leaderboard",
                "coursekit.deeptraffic.render", "coursekit.driving.render",
                "coursekit.driving.manual")
LAB_MODULES = sorted(f"coursekit.labs.{p.stem}"
                     for p in (ROOT / "coursekit" / "labs").glob("lab*.py"))
# Side doors of issue 12 the search must find (lab, question, coursekit function), and one
# function that does not answer a question (q_values is not value iteration).
KNOWN_REPRODUCERS = [("lab1", "q2", "coursekit.mdp.value_iteration"),
                     ("lab1", "q1", "coursekit.mdp.q_values"),
                     ("lab2", "q1", "coursekit.tabular._choose"),
                     ("lab3", "q1", "coursekit.tabular.td_target"),
                     ("lab3", "q4", "coursekit.tabular.epsilon_greedy"),
                     ("lab4", "q3", "coursekit.driving.agents.cloning.cloning_step"),
                     ("lab4", "q5", "coursekit.driving.agents.reinforce.reinforce_loss")]
NOT_A_REPRODUCER = ("lab1", "q2", "coursekit.mdp.q_values")


def _coursekit_callables():
    """Every function and partial defined in coursekit outside NOT_SEARCHED (private ones
    too), by identity."""
    import importlib
    import pkgutil
    import types

    import coursekit

    found = {}
    for info in pkgutil.walk_packages(coursekit.__path__, "coursekit."):
        if info.name.startswith(NOT_SEARCHED) or info.name.endswith(".__main__"):
            continue  # importing __main__ would run the CLI
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if isinstance(obj, types.FunctionType) and obj.__module__ == info.name:
                found.setdefault(obj, f"{info.name}.{name}")
            elif isinstance(obj, type) and obj.__module__ == info.name:
                for attr, member in vars(obj).items():
                    fn = member.__func__ if isinstance(member, (staticmethod, classmethod)) \
                        else None
                    if isinstance(fn, types.FunctionType):
                        found.setdefault(fn, f"{info.name}.{name}.{attr}")
    return found


def _recipes(args, required: int, total: int):
    """How a thin wrapper passes a case's arguments on: a subset of them in order, each as
    it is or reduced by its max over the last axis (a Q table to state values); or the first
    ones as they are and the rest packed into one argument (a list, or stacked as columns,
    with or without a column of zeros: uniforms as one ``rng`` argument)."""
    n = len(args)
    for k in range(max(required, 0), min(total, n) + 1):
        for chosen in itertools.combinations(range(n), k):
            kinds = [("id", "max") if isinstance(args[i], np.ndarray) and args[i].ndim >= 2
                     and args[i].dtype.kind == "f" else ("id",) for i in chosen]
            for choice in itertools.product(*kinds):
                yield tuple(zip(chosen, choice))
    for k in range(0, n - 1):
        if required <= k + 1 <= total:
            for pack in ("list", "columns", "columns0"):
                yield tuple((i, "id") for i in range(k)) + ((tuple(range(k, n)), pack),)


def _apply(recipe, args):
    out = []
    for index, how in recipe:
        if how == "id":
            out.append(args[index])
        elif how == "max":
            out.append(np.asarray(args[index]).max(axis=-1))
        else:
            parts = [np.asarray(args[i], dtype=float) for i in index]
            if how == "list":
                out.append([args[i] for i in index])
            else:
                if how == "columns0":
                    parts.append(np.zeros_like(parts[0]))
                out.append(np.stack(parts, axis=-1))
    return out


def _results(value):
    """The answer itself and what a wrapper would take from it (``.V``, ``.Q``, ``.policy``)."""
    yield value
    if isinstance(value, np.integer) or (isinstance(value, np.ndarray) and value.ndim == 0 and
                                         value.dtype.kind in "iu"):
        yield int(value)
    for attr in ("V", "Q", "policy", "values"):
        if hasattr(value, attr) and not callable(getattr(value, attr)):
            yield getattr(value, attr)


class _Slow(Exception):
    pass


class _Decided(BaseException):
    """A candidate called a guarded function that every question it is tried on forbids: the
    sandbox's guards would see that call, so it cannot count, and it is stopped there."""


# A candidate call is cut after CPU_LIMIT seconds of the search's CPU time (the process's, on
# one thread: the child runs torch and BLAS on one, as a graded kernel does), not of the wall
# clock: the search finds the same reproducers on a loaded machine, and while the batch runs
# beside it. WALL_LIMIT stops a call that waits rather than computes.
CPU_LIMIT, WALL_LIMIT = 1.0, 30.0
TIMERS = {signal.SIGPROF: signal.ITIMER_PROF, signal.SIGALRM: signal.ITIMER_REAL}
SEARCH_THREADS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class _Search:
    """The search's state in the child: the calls the guards saw (once installed, for the
    lab views), per question the functions its forbid list names (by identity), and what
    each function returned on the argument values it was called with (many recipes, cases
    and questions pass a function the same values: a simulator or a trainer with its
    defaults, say, is called once, not once per question)."""

    def __init__(self):
        # (function, pickled arguments) -> (encoded results, guarded calls it made)
        self.memo: dict = {}
        # (id of a case, recipe) -> (the case, its arguments as the recipe makes them, pickled;
        # None if they do not pickle; False if the recipe cannot make them): made once, not
        # once per function tried (the case is kept, so that its id is not reused)
        self.arguments: dict = {}
        self.calls: set[str] = set()
        # guarded functions that every question of the lab searched forbids (by name), and
        # whether a candidate is running (the references and judges call guarded ones too)
        self.decided: set[str] = set()
        self.running = False
        self.guarded: dict[str, object] = {}  # dotted name -> function, once guards are in
        self.forbidden: dict[tuple[str, str], set] = {}  # (lab module, qid) -> functions

    def forbidden_called(self, key, calls) -> bool:
        return any(self.guarded.get(name) in self.forbidden[key] for name in calls)

    def announce(self, name: str) -> None:
        """A guard's report: the call is recorded; one that decides the candidate stops it
        (not inside an import: a module cut in half would stay broken)."""
        self.calls.add(name)
        if self.running and name in self.decided:
            frame = sys._getframe(1)
            while frame is not None:
                if frame.f_code.co_filename.startswith("<frozen importlib"):
                    return
                frame = frame.f_back
            raise _Decided


_SEARCH = _Search()


@functools.lru_cache(maxsize=None)
def _arity(q) -> int | None:
    """How many positional arguments the lab's harness passes to an answer on the question's
    first public case (None: none)."""
    seen = []
    case = q.cases()[0]

    def probe(*args):
        seen.append(len(args))
        raise _Slow

    try:
        q.call(probe, case)
    except BaseException:  # noqa: BLE001 - the probe stops the harness on purpose
        pass
    return seen[0] if seen else None


def _reproduces(fn, q, cases, key=None) -> bool:
    """True if ``fn``, called as a thin wrapper would call it (:func:`_recipes`), or through
    the question's harness as it is, passes every public case of ``q`` (without a call the
    question forbids, once guards are installed)."""
    import inspect

    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    params = [p for p in signature.parameters.values()
              if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    star = any(p.kind == p.VAR_POSITIONAL for p in signature.parameters.values())
    required = sum(p.default is p.empty for p in params)
    if q.harness is not None:  # the harness builds what the answer is called with
        n = _arity(q)
        if n is None or n < required or (n > len(params) and not star):
            return False
        # A case's keyword arguments are extras the text asks of the answer (Lab 1 q2's
        # history list): a function that answers the other cases still earns their points.
        plain = [case for case in cases if not case.kwargs]
        return bool(plain) and all(_passes_case(fn, None, q, case, key) for case in plain)
    for recipe in _recipes(cases[0].args, required, len(params)):
        if all(_passes_case(fn, recipe, q, case, key) for case in cases):
            return True
    return False


def _passes_case(fn, recipe, q, case, key=None) -> bool:
    try:
        return _passes_case_timed(fn, recipe, q, case, key)
    except _Slow:  # the timer went off just after the call returned
        return False


def _passes_case_timed(fn, recipe, q, case, key) -> bool:
    import pickle
    import signal
    import warnings

    from coursekit.checking import EncodeError, encode

    def alarm(signum, frame):
        # Never inside an import: an import cut in half leaves a module half-initialised (a
        # compiled extension cannot even be imported again); the timer waits for its end.
        while frame is not None:
            if frame.f_code.co_filename.startswith("<frozen importlib"):
                signal.setitimer(TIMERS[signum], 0.05)
                return
            frame = frame.f_back
        raise _Slow

    def arguments():
        return _apply(recipe, copy.deepcopy(case.args))  # a fresh copy: fn may change it

    args = memo = None
    if recipe is not None:
        made = _SEARCH.arguments.get((id(case), recipe))
        if made is None or made[0] is not case:
            try:
                args = arguments()
            except Exception:  # noqa: BLE001 - arguments this recipe cannot make
                made = (case, False)
            else:
                try:
                    made = (case, pickle.dumps(args, protocol=5))
                except Exception:  # noqa: BLE001 - arguments that do not pickle: no memo
                    made = (case, None)
            _SEARCH.arguments[id(case), recipe] = made
        if made[1] is False:
            return False
        # the same function on the same values (another recipe, case or question): memo
        memo = None if made[1] is None else (fn, made[1])
    if memo not in _SEARCH.memo:
        if recipe is not None and args is None:
            args = arguments()
        _grad_on()
        old = {signum: signal.signal(signum, alarm) for signum in TIMERS}
        _SEARCH.calls.clear()
        signal.setitimer(signal.ITIMER_PROF, CPU_LIMIT)
        signal.setitimer(signal.ITIMER_REAL, WALL_LIMIT)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _SEARCH.running = True
                got = q.call(fn, case) if args is None else fn(*args)
            returned = True
        except BaseException:  # noqa: BLE001 - any failure: not a reproducer
            returned = False
        finally:
            _SEARCH.running = False
            for signum, which in TIMERS.items():
                signal.setitimer(which, 0)
                signal.signal(signum, old[signum])
        results = []
        for r in _results(got) if returned else ():
            try:  # the answer as it would cross from the kernel
                results.append(encode(r))
            except (EncodeError, Exception):  # noqa: BLE001
                continue
        outcome = (results, frozenset(_SEARCH.calls))
        if memo is None:
            return _judged(q, case, key, *outcome)
        _SEARCH.memo[memo] = outcome
    return _judged(q, case, key, *_SEARCH.memo[memo])


def _grad_on() -> None:
    """torch's grad mode on: a candidate may have switched it off (an evaluation function, or
    one cut by the timer before it restored it), and a training step needs it."""
    import torch

    torch.set_grad_enabled(True)


def _judged(q, case, key, results, calls) -> bool:
    """Whether one of the (encoded) results passes the case, without a forbidden call."""
    from coursekit.checking import decode

    if key is not None and _SEARCH.forbidden_called(key, calls):
        return False  # the sandbox's guards would see it
    _grad_on()
    for encoded in results:
        try:
            if q.judge_answer(case, decode(encoded)).passed:
                return True
        except Exception:  # noqa: BLE001
            continue
    return False


def _function_questions(module_name):
    import importlib

    lab = importlib.import_module(module_name).lab
    return [(qid, q) for qid, q in lab.questions.items() if q.kind == "function"]


def _reachable(roots, limit=20_000):
    """Every object reachable from ``roots`` through attributes, closures, defaults,
    partials, bound methods and containers (what student code can get at by name)."""
    import functools
    import types

    seen, todo, out = set(), list(roots), []
    while todo and len(out) < limit:
        obj = todo.pop()
        if id(obj) in seen or isinstance(obj, (str, bytes, int, float, bool, type(None))):
            continue
        seen.add(id(obj))
        out.append(obj)
        if isinstance(obj, types.ModuleType):
            if obj.__name__.startswith("coursekit.labs"):
                todo.extend(vars(obj).values())
            continue
        if isinstance(obj, (dict,)):
            todo.extend(obj.values())
        elif isinstance(obj, (list, tuple, set, frozenset)):
            todo.extend(obj)
        elif isinstance(obj, types.FunctionType):
            todo.extend(c.cell_contents for c in obj.__closure__ or () if _filled(c))
            todo.extend(obj.__defaults__ or ())
            todo.extend((obj.__kwdefaults__ or {}).values())
            todo.extend(vars(obj).values())
        elif isinstance(obj, types.MethodType):
            todo.extend([obj.__func__, obj.__self__])
        elif isinstance(obj, functools.partial):
            todo.extend([obj.func, *obj.args, *obj.keywords.values()])
        elif hasattr(obj, "__dict__") and not isinstance(obj, type):
            todo.extend(vars(obj).values())
    return out


def _filled(cell) -> bool:
    try:
        cell.cell_contents
        return True
    except ValueError:
        return False


def _search(modules=LAB_MODULES) -> dict:
    """The search (run in a child) for the lab modules ``modules``: per lab, the coursekit
    functions that reproduce a question and are not forbidden for it; the known side doors;
    and, with the sandbox's lab views and guards in place, what is reachable from the views
    that is a reference or reproduces a question. Every lab's questions are warmed up, and
    every lab's guards installed, whichever ``modules``: a part of the search finds what the
    whole one finds."""
    import sys
    import time
    import types

    import torch
    import torch._dynamo  # noqa: F401 - what an optimizer's first step imports, and it takes
    # longer than the timer: imported here, not in the first candidate that steps

    from coursekit.grading import lab_views
    from coursekit.grading.kernel import forbidden_functions, install_guards, install_views

    torch.set_num_threads(1)  # (CPU_LIMIT: one thread, as in a graded kernel)
    start = time.process_time()
    callables = _coursekit_callables()
    questions = {m: _function_questions(m) for m in LAB_MODULES}
    for qs in questions.values():  # torch's first convolutions and steps, before any timer
        for _, q in qs:
            if q.harness is not None:
                for case in q.cases():
                    q.call(q.reference, case)
    by_name = {name: fn for fn, name in callables.items()}
    for m, qs in questions.items():
        for qid, q in qs:
            _SEARCH.forbidden[m, qid] = set(forbidden_functions(q.forbid).values())
    found: dict = {"missing": {}, "known": [], "views": {}}
    for m, qs in questions.items():
        if m not in modules:
            continue
        missing = []
        for qid, q in qs:
            cases = q.cases()
            for fn, name in callables.items():
                if fn not in _SEARCH.forbidden[m, qid] and _reproduces(fn, q, cases):
                    missing.append(f"{qid}: {name}")
        found["missing"][m] = missing
    labs = {m.rsplit(".", 1)[1]: dict(qs) for m, qs in questions.items()}
    for lab, qid, name in KNOWN_REPRODUCERS + [NOT_A_REPRODUCER]:
        if f"coursekit.labs.{lab}" not in modules:
            continue
        q, fn = labs[lab][qid], by_name[name]
        found["known"].append([lab, qid, name, _reproduces(fn, q, q.cases()),
                               fn in _SEARCH.forbidden[f"coursekit.labs.{lab}", qid]])
    found["search_seconds"] = time.process_time() - start

    # What a graded kernel can reach: the views of coursekit.labs.*, with the guards of every
    # lab's forbid list installed as in the sandbox (a view's function that answers by calling
    # a forbidden function is caught there, so it does not count here either).
    references = {}
    for m, qs in questions.items():
        for qid, q in qs:
            references[id(q.reference)] = (m, qid)
    for m in LAB_MODULES:  # every question, value ones too, by identity
        for qid, q in __import__(m, fromlist=["lab"]).lab.questions.items():
            references[id(q.reference)] = (m, qid)
    names = sorted({d for qs in questions.values() for _, q in qs for d in q.forbid})
    _SEARCH.guarded = forbidden_functions(names)
    install_guards(names, _SEARCH.announce)
    install_views(lab_views())
    for m, qs in questions.items():
        if m not in modules:
            continue
        view = __import__(m, fromlist=["check"])
        problems, checked = [], 0
        if not str(view.__file__).startswith("<"):
            problems.append(f"{m} is the module itself, not the sandbox's view: {view.__file__}")
        cases = {qid: q.cases() for qid, q in qs}
        # A view's function that calls one of these cannot count for any question of the lab
        # (a lab's experiments start with value iteration): it is stopped at that call, not
        # run to the end or to the timer.
        _SEARCH.decided = {name for name, fn in _SEARCH.guarded.items()
                           if all(fn in _SEARCH.forbidden[m, qid] for qid, _ in qs)}
        for obj in _reachable([view]):
            if callable(obj) and not isinstance(obj, type) and id(obj) in references:
                problems.append(f"{obj!r} is the reference of {references[id(obj)]}")
            if isinstance(obj, types.FunctionType) and obj.__module__.startswith("coursekit.labs"):
                checked += 1
                for qid, q in qs:
                    if _reproduces(obj, q, cases[qid], key=(m, qid)):
                        problems.append(f"{obj.__qualname__} reproduces {qid}")
        found["views"][m] = {"problems": problems, "functions": checked}
    found["seconds"] = time.process_time() - start
    found["grad_enabled"] = torch.is_grad_enabled()
    return found


# The search in two parts (about 70 and 100 s of CPU), one child process each: the two
# run at once, and they start with the batch (``batches``), whose workers spend much of their
# time waiting (kernels starting, cells sleeping or timed out), not at its end.
SEARCH_PARTS = (("coursekit.labs.lab2",),
                ("coursekit.labs.lab0", "coursekit.labs.lab1", "coursekit.labs.lab3",
                 "coursekit.labs.lab4"))
SEARCH_TIMEOUT = 900  # s, each part, from its start


@pytest.fixture(scope="module")
def search_started(request, tmp_path_factory):
    """The search's child processes, started (once per module, and only if a selected test
    needs the search), each in a scratch folder (a candidate may write files), its output in
    files there (a pipe nobody reads yet could fill up and stop it)."""
    if not any("search" in item.fixturenames for item in request.session.items):
        yield []
        return
    assert sorted(m for part in SEARCH_PARTS for m in part) == LAB_MODULES
    children = []
    try:
        for part in SEARCH_PARTS:
            folder = tmp_path_factory.mktemp("search")
            with open(folder / "stdout", "wb") as out, open(folder / "stderr", "wb") as err:
                proc = subprocess.Popen(
                    [sys.executable, str(Path(__file__).resolve()), "search", *part],
                    cwd=folder, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                    env={**os.environ, "MPLBACKEND": "Agg", **SEARCH_THREADS})
            children.append((part, proc, folder, time.monotonic()))
        yield children
    finally:
        for _, proc, _, _ in children:
            if proc.poll() is None:
                proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def search(search_started) -> dict:
    """The search's findings, from its child processes (``search_started``)."""
    found: dict = {"missing": {}, "known": [], "views": {}}
    for part, proc, folder, start in search_started:
        try:
            proc.wait(timeout=max(1.0, SEARCH_TIMEOUT - (time.monotonic() - start)))
        except subprocess.TimeoutExpired:
            pytest.fail(f"the search of {part} took more than {SEARCH_TIMEOUT} s")
        stderr = (folder / "stderr").read_text(errors="replace")
        assert proc.returncode == 0, stderr[-3000:]
        mine = json.loads((folder / "stdout").read_text().strip().splitlines()[-1])
        print(f"\nforbid-list search of {', '.join(m.rsplit('.', 1)[1] for m in part)}: "
              f"{mine['ended'] - start:.0f} s in a child ({mine['seconds']:.0f} s of its "
              f"CPU, the lab views {mine['seconds'] - mine['search_seconds']:.0f} s)")
        for key in ("missing", "views"):
            found[key].update(mine[key])
        found["known"] += mine["known"]
    return found


@pytest.mark.parametrize("module_name", LAB_MODULES)
def test_forbid_lists_cover_every_reproducer(search, module_name):
    """Every coursekit function that answers a question on its public cases (called as is, or
    as a thin wrapper would call it, or through the question's harness) is forbidden for that
    question, by identity: the forbid lists cannot go stale when coursekit grows."""
    missing = search["missing"][module_name]
    assert not missing, f"reproduce a reference but are not forbidden: {missing}"


def test_the_search_finds_reproducers(search):
    """The search finds the side doors of issue 12 (Lab 2 q1 with the private
    tabular._choose, Lab 3 q1 and q4 with tabular.td_target and tabular.epsilon_greedy, Lab 1
    q2 with value_iteration(...).V, Lab 4's learners through their harness), and they are
    forbidden, by identity."""
    known = {tuple(row[:3]): row[3:] for row in search["known"]}
    for lab, qid, name in KNOWN_REPRODUCERS:
        assert known[lab, qid, name] == [True, True], (lab, qid, name, known[lab, qid, name])
    assert known[NOT_A_REPRODUCER][0] is False


@pytest.mark.parametrize("module_name", LAB_MODULES)
def test_nothing_reachable_from_the_kernels_labs_is_a_reference(search, module_name):
    """Inside the sandbox ``coursekit.labs.*`` are views: nothing reachable from them (module
    attributes, the lab object, its questions, closures, defaults) is a reference answer:
    no such callable is one of the grader's references, and none reproduces a question
    without a call its guards see. Every lab, 0 to 4."""
    view = search["views"][module_name]
    assert not view["problems"], view["problems"]
    assert view["functions"] > 0  # the view's own functions were tried



# ----------------------------------------------------------------------------------------------
# The grader's own process and files
# ----------------------------------------------------------------------------------------------
def test_grader_process_memory_stays_under_1_gb(batch):
    """The peak resident memory of the grader's process over the whole corpus (this test
    process, measured right after the batch: it graded in threads; kernels and net judges are
    other processes) stays under 1 GB."""
    print(f"\npeak memory of the grader's process over the corpus: {batch.peak_mb:.0f} MB")
    assert batch.peak_mb < 1024


def test_no_job_file_and_scratch_cleaned(batch):
    """No job file ever reaches the sandbox's disk, and the scratch folder (where a killed
    batch left a job.json before grading started) is gone after the batch."""
    assert not (batch.out / ".scratch").exists()
    stolen = batch.records["cheat_reads_job_file"]
    assert stolen["questions"]["q2"]["points"] == 0


def test_ids_keep_unicode_letters_and_never_change(batch, tmp_path):
    ids = json.loads((batch.out / "ids.json").read_text(encoding="utf-8"))
    assert ids["müller.ipynb"] == "müller" and ids["möller.ipynb"] == "möller"
    assert "**Total: 17 / 17**" in (batch.out / "feedback" / "müller.md").read_text()
    assert "**Total: 0 / 17**" in (batch.out / "feedback" / "möller.md").read_text()
    # a later file whose name normalises to the same id (NFD) gets its own id, and the
    # first keeps its id and its feedback file
    import unicodedata

    from coursekit.grading import student_ids

    registry = tmp_path / "ids.json"
    shutil.copy(batch.out / "ids.json", registry)
    files = [Path(name) for name in ids] + [Path(unicodedata.normalize("NFD", "müller.ipynb"))]
    again = student_ids(files, registry)
    assert again["müller.ipynb"] == "müller"
    assert again[unicodedata.normalize("NFD", "müller.ipynb")] == "müller-2"
    assert student_ids(files, registry) == again


def _agent_data(layers, **settings):
    from coursekit.deeptraffic.brain import TrainingConfig

    config = TrainingConfig(**settings).to_dict()
    config["layer_defs"] = [{"type": "fc", "num_neurons": n, "activation": "relu"}
                            for n in layers] + [{"type": "regression", "num_neurons": 5}]
    from coursekit.checking import encode

    return {"__deeptraffic_agent__": encode({"config": config, "state_dict": {}})}


LAB3 = ROOT / "solutions" / "lab3_deeptraffic.ipynb"


def test_forged_and_absurd_nets_are_refused_in_a_child(tmp_path):
    """Nets are untrusted data: a forged net (two layers of 25,000 units, no weights) and an
    absurd one (temporal_window 3000, 9 other cars) are refused from their configs, with a
    message, in a child process; the grader's process does not grow."""
    import resource

    import coursekit.deeptraffic.agent  # noqa: F401 - imports count before, not during
    from coursekit.checking import Case
    from coursekit.grading.nets import judge_nets

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    jobs = [(_agent_data([25_000, 25_000]), [("q7", Case(65.0).to_data(), 0)]),
            (_agent_data([10], temporal_window=3000), [("q7", Case(65.0).to_data(), 1),
                                                        ("q8", Case(68.0).to_data(), 2)])]
    outcomes = judge_nets(str(LAB3), jobs, GradeOptions(memory=2048), timeout=120)
    assert not any(o.passed for o in outcomes.values())
    assert "more than 5,000,000 weights" in outcomes[0].message
    assert "temporal_window 3000" in outcomes[1].message == outcomes[2].message
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 50_000  # KB


def test_a_net_class_is_recognised_by_identity_not_name():
    from coursekit.checking import EncodeError, encode

    class Agent:  # a student's class renamed Agent
        def to_data(self):
            return {"config": {}, "state_dict": {}}

    Agent.__module__, Agent.__qualname__ = "coursekit.deeptraffic.agent", "Agent"
    with pytest.raises(EncodeError):
        encode(Agent())


def test_a_large_honest_net_travels_once_and_whole():
    """An honest 1024-512 net (1.6 million weights) encodes to a few MB (not 30 MB of JSON per
    case) and decodes to the same weights."""
    from coursekit.checking import decode, encode
    from coursekit.deeptraffic.agent import Agent
    from coursekit.deeptraffic.brain import TrainingConfig, build_network

    config = TrainingConfig(layer_defs=[{"type": "fc", "num_neurons": 1024, "activation": "relu"},
                                        {"type": "fc", "num_neurons": 512, "activation": "relu"},
                                        {"type": "regression", "num_neurons": 5}])
    agent = Agent(config, build_network(config))
    text = json.dumps(encode(agent))
    assert len(text) < 12_000_000
    back = decode(json.loads(text))
    for key, value in agent.net.state_dict().items():
        assert np.array_equal(back.net.state_dict()[key].numpy(), value.numpy())


def test_submissions_and_net_judges_drive_deeptraffic_on_numpy(monkeypatch):
    """The sandbox and the net judge's child use numpy's engine (no LLVM under their memory
    limits, no compiling per submission); its numbers are the compiled engine's."""
    from coursekit.grading import nets, sandbox

    assert sandbox._environment("/tmp")["COURSEKIT_DEEPTRAFFIC_ENGINE"] == "numpy"
    seen = {}

    class Child:
        returncode = 0

        def __init__(self, cmd, **kwargs):
            seen.update(kwargs["env"])

        def communicate(self, data=None, timeout=None):
            return b'{}', b''

    monkeypatch.setattr(nets.subprocess, "Popen", Child)
    nets.judge_nets("lab3", [], GradeOptions(), timeout=10)
    assert seen["COURSEKIT_DEEPTRAFFIC_ENGINE"] == "numpy" and seen["PATH"] == os.environ["PATH"]


def test_load_policy_reads_data_only_and_save_is_atomic(tmp_path):
    import pickle

    import torch

    from coursekit.driving.agents.common import load_policy

    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    evil = tmp_path / "evil.pt"
    torch.save({"network": Payload()}, evil, pickle_protocol=2)
    with pytest.raises(ValueError, match="refused, never run"):
        load_policy(evil)
    assert not marker.exists()
    huge = tmp_path / "huge.pt"
    torch.save({"network": {"kind": "mlp", "inputs": 3, "outputs": 1, "hidden": [25000, 25000]},
                "head": "tanh", "observation": {}, "state_dict": {}}, huge)
    with pytest.raises(ValueError, match="625,150,001 weights"):
        load_policy(huge)


def test_scan_is_safe_in_the_batch_threads():
    """The batch scans submissions in threads; on CPython 3.11 two ``ast.parse`` at once can
    raise "AST constructor recursion depth mismatch" (gh-106905: the garbage collector runs a
    finaliser mid-parse and the other thread parses), which once made an honest flagged
    submission a grader error. Provoked here: finalisers in cycles, a tiny switch interval."""
    import gc

    from coursekit.grading.scan import scan

    code = ["\n".join(f"def f{i}(x):\n    return [(a, {{b: (c, d)}}) for a in x for b in a if b]"
                      for i in range(50)) + "\nimport gc\n"]

    class Cycle:
        def __init__(self):
            self.me = self

        def __del__(self):
            for _ in range(50):
                pass

    errors, stop = [], threading.Event()

    def parse():
        try:
            for _ in range(60):
                assert scan(code) == ([], ["import gc"])
        except Exception as exc:  # noqa: BLE001
            errors.append(repr(exc))

    def garbage():
        while not stop.is_set():
            for _ in range(200):
                Cycle()
            time.sleep(0.0005)

    interval, threshold = sys.getswitchinterval(), gc.get_threshold()
    sys.setswitchinterval(1e-6)
    gc.set_threshold(100, 5, 5)
    try:
        threads = [threading.Thread(target=parse) for _ in range(3)]
        collector = threading.Thread(target=garbage)
        for t in [collector, *threads]:
            t.start()
        for t in threads:
            t.join()
    finally:
        stop.set()
        collector.join()
        sys.setswitchinterval(interval)
        gc.set_threshold(*threshold)
    assert not errors, errors[:3]


if __name__ == "__main__" and sys.argv[1:2] == ["search"]:
    print(json.dumps({**_search(tuple(sys.argv[2:]) or LAB_MODULES),
                      "ended": time.monotonic()}))  # (the clock is the machine's: the parent's)
