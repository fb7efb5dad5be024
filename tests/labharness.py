"""The lab tests' one harness (tests/test_lab*.py).

Every lab is tested the same way:

* an answer written independently of coursekit (loops, other formulas) passes every public
  case and every hidden case of its question (the hidden ones come from the solution
  notebook's hidden cell, as the grader makes them);
* a wrong answer fails exactly the cases that should catch its mistake: the test names the
  cases that catch it (:func:`failing_cases`) or, when that is shorter, the ones that do not
  (:func:`passing_cases`), so a case that stops catching it shows, and so does one that
  starts;
* the solution notebook gets its marks and the blank student notebook none, graded by the real
  grader in real kernels.

An answer is judged as the grader judges it: its result goes through plain data
(``encode``/``decode``) before the judge sees it.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
import numpy as np

from coursekit.checking import decode, encode
from coursekit.grading import GradeOptions, grade, load_lab
from coursekit.notebooks import make_student_notebook, read_lab

ROOT = Path(__file__).resolve().parents[1]


def lab_cases(solution: Path, seed: int) -> dict:
    """``{qid: public cases + hidden cases}``, the hidden ones from ``solution``'s hidden cell."""
    _, graded_lab = load_lab(str(solution))
    rng = np.random.default_rng(seed)
    return {qid: q.cases(rng) for qid, q in graded_lab.questions.items()}


def judge(question, case, answer):
    """The outcome of ``answer`` on ``case``, its result sent through plain data first."""
    return question.judge_answer(case, decode(encode(question.call(answer, case))))


def assert_passes_every_case(question, cases, answer) -> None:
    """``answer`` passes every public and hidden case (and hidden cases are there)."""
    assert len(cases) > len(question.cases()), f"{question.id}: no hidden cases"
    for case in cases:
        outcome = judge(question, case, answer)
        assert outcome.passed, (question.id, case.description, outcome.message)


def passing_cases(question, cases, answer) -> list[str]:
    """The descriptions of the cases ``answer`` passes, in the cases' order (for a wrong
    answer: the cases that do not catch its mistake)."""
    return [case.description for case in cases if judge(question, case, answer).passed]


def failing_cases(question, cases, answer) -> list[str]:
    """The descriptions of the cases ``answer`` fails, in the cases' order (for a wrong
    answer: the cases that catch its mistake)."""
    return [case.description for case in cases if not judge(question, case, answer).passed]


def check_in_notebook(check, qid: str, **namespace):
    """``check(qid)`` as a notebook's check cell calls it, with no answer: the answer is found by
    its name in the notebook's globals, here ``namespace``. Returns the report."""
    notebook = {"check": check, **namespace}
    exec(f"report = check({qid!r}, quiet=True)", notebook)
    return notebook["report"]


def grade_solution_and_blank(solution: Path, tmp_path: Path, **options) -> tuple[dict, dict]:
    """Grade the solution notebook and the blank student notebook made from it (the real
    grader, two workers); their records. The solution must grade with no cell raising."""
    submissions = tmp_path / "submissions"
    submissions.mkdir()
    (submissions / "solution.ipynb").write_bytes(solution.read_bytes())
    nbformat.write(make_student_notebook(read_lab(solution)), submissions / "blank.ipynb")
    records = grade(str(solution), submissions, tmp_path / "out", workers=2,
                    options=GradeOptions(**options), progress=False)
    by_name = {Path(r["file"]).stem: r for r in records}
    solution_record, blank = by_name["solution"], by_name["blank"]
    assert solution_record["status"] == "graded", solution_record["notes"]
    # No cell of a solution may raise: Labs 3 and 4's run only here, not under nbval too
    # (pyproject.toml). (The grader notes every error but NotImplementedError, which it reads
    # as a question not answered yet.)
    assert not [n for n in solution_record["notes"] if " raised " in n], solution_record["notes"]
    assert blank["status"] == "graded", blank["notes"]
    return solution_record, blank


def assert_full_marks(record: dict, qids) -> None:
    """Every question of ``qids`` has all its points and passes all its hidden cases."""
    for qid in qids:
        q = record["questions"][qid]
        assert q["points"] == q["max"], (qid, q)
        assert q["hidden_passed"] == q["hidden_total"] > 0, (qid, q)


def assert_blank_scores_zero(blank: dict, qids) -> None:
    """The blank notebook scores 0 and each question of ``qids`` says it is not written yet."""
    assert blank["total"] == 0, blank
    for qid in qids:
        assert blank["questions"][qid]["note"].lower().rstrip(".") == "not implemented yet", qid
