"""Labs are generated from solutions: markers, ids, instructor cells, and the --check gate."""

import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from coursekit.notebooks import AssignError, assign, make_student_notebook, read_lab

ROOT = Path(__file__).resolve().parents[1]


def _cell(source, **meta):
    cell = new_code_cell(source)
    if meta:
        cell.metadata["coursekit"] = meta
    return cell


def _write(tmp_path, cells, name="lab9_test.ipynb"):
    nb = new_notebook(cells=cells)
    nb.metadata["coursekit"] = {"checks": "coursekit.labs.lab1"}
    path = tmp_path / "solutions" / name
    path.parent.mkdir(exist_ok=True)
    nbformat.write(nb, path)
    return path


def test_solution_blocks_become_todos(tmp_path):
    path = _write(tmp_path, [
        new_markdown_cell("# A lab"),
        _cell("import numpy as np", id="setup", kind="setup"),
        _cell("def f(x):\n    ### BEGIN SOLUTION\n    return 2 * x\n    ### END SOLUTION\n",
              id="q1", kind="solution", todo="double x"),
        _cell('check("q1", f)', id="check-q1", kind="check"),
        _cell("secret_tests()", kind="hidden"),
        _cell("print('for the instructor')", kind="instructor"),
    ])
    lab = read_lab(path)
    student = make_student_notebook(lab)
    sources = [c.source for c in student.cells]
    assert sources[2] == "def f(x):\n    # TODO: double x\n    raise NotImplementedError"
    assert "return 2 * x" not in "".join(sources)
    assert not any("secret_tests" in s or "instructor" in s for s in sources)
    assert [c.metadata["coursekit"]["id"] for c in student.cells[1:]] == ["setup", "q1", "check-q1"]
    assert student.cells[1].metadata["editable"] is False  # locked cells
    assert all(c.outputs == [] for c in student.cells if c.cell_type == "code")


@pytest.mark.parametrize("cells, message", [
    ([_cell("### BEGIN SOLUTION\n### BEGIN SOLUTION\n### END SOLUTION", id="q1", kind="solution")],
     "cell 0, line 2: nested"),
    ([_cell("x = 1\n### BEGIN SOLUTION\nx = 2", id="q1", kind="solution")],
     "cell 0: '### BEGIN SOLUTION' is never closed"),
    ([_cell("### END SOLUTION", id="q1", kind="solution")], "without a '### BEGIN SOLUTION'"),
    ([new_markdown_cell("x"), _cell("### BEGIN SOLUTION\nx\n### END SOLUTION")],
     "cell 1: solution markers in a cell without a question id"),
    ([_cell("### BEGIN SOLUTION\nx\n### END SOLUTION", id="q1", kind="solution"),
      _cell("### BEGIN SOLUTION\ny\n### END SOLUTION", id="q1", kind="solution")],
     "cell 1: id 'q1' is also used by cell 0"),
    ([_cell("x = 1", id="q1", kind="answer")], "unknown kind 'answer'"),
    ([_cell("x = 1", id="bad id!", kind="setup")], "needs an id"),
])
def test_bad_markers_are_errors_with_the_cell_number(tmp_path, cells, message):
    path = _write(tmp_path, cells)
    with pytest.raises(AssignError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_lab(path)


def test_assign_check_detects_stale_labs(tmp_path):
    _write(tmp_path, [_cell("### BEGIN SOLUTION\nx = 1\n### END SOLUTION", id="q1", kind="solution")])
    solutions, labs = tmp_path / "solutions", tmp_path / "labs"
    assert assign(solutions, labs, check=True) == [str(labs / "lab9_test.ipynb")]
    assign(solutions, labs)
    assert assign(solutions, labs, check=True) == []
    (labs / "lab9_test.ipynb").write_text((labs / "lab9_test.ipynb").read_text() + " ")
    assert assign(solutions, labs, check=True) != []


def test_repository_labs_are_up_to_date():
    result = subprocess.run([sys.executable, "-m", "coursekit.cli", "assign", "--check"],
                            cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_committed_notebooks_are_small_and_labs_have_no_outputs():
    for path in (ROOT / "labs").glob("*.ipynb"):
        nb = nbformat.read(path, as_version=4)
        assert all(not c.get("outputs") for c in nb.cells), f"{path.name} has outputs"
    for folder in ("solutions", "lectures"):
        for path in (ROOT / folder).glob("*.ipynb"):
            assert path.stat().st_size < 300_000, f"{path} is {path.stat().st_size} bytes"


@pytest.mark.parametrize("path", sorted((ROOT / "solutions").glob("*.ipynb")), ids=lambda p: p.stem)
def test_check_cells_check_each_question_of_their_lab_by_its_name(path):
    """Every check cell is ``check("qid")`` or ``check("qid", name)`` calls on the lab's own
    questions, ``name`` being the one the question's answer defines, and every question is
    checked. (The grader does not run check cells, and Labs 3 and 4's solutions are not run
    under nbval: this is what holds their check cells to the lab.)"""
    import ast
    import importlib

    source = read_lab(path)
    lab = importlib.import_module(source.checks_module).lab
    checked = []
    for index, cell in source.cells_of("check"):
        for statement in ast.parse(cell.source).body:
            call = statement.value if isinstance(statement, ast.Expr) else None
            assert (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)
                    and call.func.id == "check" and not call.keywords
                    and 1 <= len(call.args) <= 2 and isinstance(call.args[0], ast.Constant)
                    ), f"cell {index}: {ast.unparse(statement)} is not check('qid'[, name])"
            qid = call.args[0].value
            assert qid in lab.questions, f"cell {index}: no question {qid!r} in {lab.name}"
            if len(call.args) == 2:
                assert ast.unparse(call.args[1]) == lab[qid].name, (index, qid, lab[qid].name)
            checked.append(qid)
    assert sorted(checked) == sorted(lab.questions), (path.name, checked)


def test_reading_notebooks_after_import_coursekit_skips_the_iri_grammar():
    """jsonschema, under nbformat, compiles rfc3987_syntax's grammar when it is installed
    (about 2 s of CPU in every process that reads a notebook: each ``coursekit grade`` and
    each grading worker); coursekit keeps it from being imported (``coursekit/__init__.py``)."""
    code = ("import sys, coursekit, nbformat; import jsonschema._format; "
            "print(repr(sys.modules.get('rfc3987_syntax', 'absent')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "None", done.stdout  # blocked, not imported nor just absent
