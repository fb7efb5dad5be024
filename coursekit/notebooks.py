"""Lab notebooks from one source: ``solutions/`` (instructor) -> ``labs/`` (students).

Cell metadata (``cell.metadata["coursekit"]``):

``{"id": "q1", "kind": "solution"}``
    The student's answer to question ``q1``. Code between ``### BEGIN SOLUTION`` and
    ``### END SOLUTION`` (nbgrader's markers) is replaced by ``# TODO`` and
    ``raise NotImplementedError`` (markdown: "YOUR ANSWER HERE").
``{"id": "setup", "kind": "setup"}`` and ``{"id": "check-q1", "kind": "check"}``
    Locked cells (imports, public checks): kept in the lab, but the grader always runs the
    instructor's copy, never the student's.
``{"kind": "hidden"}`` and ``{"kind": "instructor"}``
    Hidden checks and instructor notes: removed from the lab.

Cells without ``coursekit`` metadata are ordinary teaching cells, copied as they are. Every
``solution``, ``setup`` and ``check`` cell needs an ``id``, unique in the notebook.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from pathlib import Path

import nbformat

__all__ = ["AssignError", "LabNotebook", "read_lab", "make_student_notebook", "assign"]

BEGIN, END = "### BEGIN SOLUTION", "### END SOLUTION"
KINDS = {"solution", "setup", "check", "hidden", "instructor"}
LOCKED = {"setup", "check"}
REMOVED = {"hidden", "instructor"}
_ID = re.compile(r"^[A-Za-z0-9_.-]+$")


class AssignError(ValueError):
    """A solution notebook that cannot be turned into a lab (the message names the cell)."""


def cell_meta(cell) -> dict:
    return cell.get("metadata", {}).get("coursekit", {}) or {}


@dataclass
class LabNotebook:
    """A parsed solution notebook: the notebook, its name and its cells by question id."""

    path: Path
    notebook: nbformat.NotebookNode

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def checks_module(self) -> str:
        return self.notebook.metadata["coursekit"]["checks"]

    def cells_of(self, kind: str):
        return [(i, c) for i, c in enumerate(self.notebook.cells) if cell_meta(c).get("kind") == kind]


def _strip_solution(source: str, cell_type: str, where: str, todo: str) -> str:
    """Replace every solution block; raises AssignError for nested or unclosed markers."""
    out, inside, indent = [], False, ""
    for number, line in enumerate(source.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith(BEGIN):
            if inside:
                raise AssignError(f"{where}, line {number}: nested {BEGIN!r} (the previous "
                                  "block is not closed)")
            inside, indent = True, line[: len(line) - len(line.lstrip())]
            if cell_type == "code":
                out += [f"{indent}# TODO: {todo}", f"{indent}raise NotImplementedError"]
            else:
                out.append("YOUR ANSWER HERE")
        elif stripped.startswith(END):
            if not inside:
                raise AssignError(f"{where}, line {number}: {END!r} without a {BEGIN!r}")
            inside = False
        elif not inside:
            out.append(line)
    if inside:
        raise AssignError(f"{where}: {BEGIN!r} is never closed by {END!r}")
    return "\n".join(out)


def read_lab(path) -> LabNotebook:
    """Read and validate a solution notebook (markers, ids, kinds)."""
    path = Path(path)
    try:
        nb = nbformat.read(path, as_version=4)
    except Exception as exc:  # noqa: BLE001 - report any parse error with the file name
        raise AssignError(f"{path}: not a readable notebook ({exc})") from exc
    if "checks" not in nb.metadata.get("coursekit", {}):
        raise AssignError(f"{path}: notebook metadata needs coursekit.checks, the module holding "
                          "the lab's checks (e.g. 'coursekit.labs.lab1')")
    seen = {}
    for i, cell in enumerate(nb.cells):
        meta, where = cell_meta(cell), f"{path.name}, cell {i}"
        kind, qid = meta.get("kind"), meta.get("id")
        has_markers = any(m in cell.source for m in (BEGIN, END))
        if kind is not None and kind not in KINDS:
            raise AssignError(f"{where}: unknown kind {kind!r}; expected one of {sorted(KINDS)}")
        if has_markers and (kind != "solution" or not qid):
            raise AssignError(f"{where}: solution markers in a cell without a question id; give "
                              "it metadata coursekit = {\"id\": \"q1\", \"kind\": \"solution\"}")
        if kind in {"solution"} | LOCKED:
            if not qid or not _ID.match(str(qid)):
                raise AssignError(f"{where}: a {kind} cell needs an id of letters, digits, "
                                  f"'_', '-' or '.', got {qid!r}")
            if qid in seen:
                raise AssignError(f"{where}: id {qid!r} is also used by cell {seen[qid]}")
            seen[qid] = i
        if kind == "solution" and cell.cell_type == "code" and not has_markers:
            raise AssignError(f"{where}: solution cell {qid!r} has no {BEGIN!r} block")
        if has_markers:
            _strip_solution(cell.source, cell.cell_type, where, "")  # validates the markers
    return LabNotebook(path, nb)


def make_student_notebook(lab: LabNotebook) -> nbformat.NotebookNode:
    """The student's version: solutions stripped, instructor cells removed, outputs cleared."""
    nb = copy.deepcopy(lab.notebook)
    cells = []
    for i, cell in enumerate(nb.cells):
        meta = cell_meta(cell)
        if meta.get("kind") in REMOVED:
            continue
        if meta.get("kind") == "solution":
            todo = meta.get("todo", "your code here")
            cell.source = _strip_solution(cell.source, cell.cell_type,
                                          f"{lab.path.name}, cell {i}", todo)
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
        if meta.get("kind") in LOCKED:
            cell.metadata["editable"] = False
            cell.metadata["deletable"] = False
        cell.metadata.pop("execution", None)
        cells.append(cell)
    nb.cells = cells
    nb.metadata["coursekit"] = {"lab": lab.name, "checks": lab.checks_module}
    return nb


def assign(solutions="solutions", labs="labs", check: bool = False) -> list[str]:
    """Generate ``labs/X.ipynb`` from every ``solutions/X.ipynb``.

    With ``check=True`` nothing is written; returns the labs that are missing or out of date.
    """
    solutions, labs = Path(solutions), Path(labs)
    sources = sorted(solutions.glob("lab*.ipynb"))
    if not sources:
        raise AssignError(f"no solution notebooks (lab*.ipynb) in {solutions}/")
    stale = []
    for source in sources:
        text = nbformat.writes(make_student_notebook(read_lab(source))) + "\n"
        target = labs / source.name
        if not target.exists() or target.read_text() != text:
            stale.append(str(target))
            if not check:
                labs.mkdir(parents=True, exist_ok=True)
                target.write_text(text)
    return stale
