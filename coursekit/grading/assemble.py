"""Assembling what runs: the lab as the grader sees it, and a submission's cells in order.

Locked cells (set-up) always come from the instructor's source; check cells are not run at
all (the grader checks in its own process); the student's own cells run in their order.
"""

from __future__ import annotations

import functools
import importlib
from pathlib import Path

from coursekit.notebooks import cell_meta, read_lab

__all__ = ["assemble", "load_lab", "resolve_lab"]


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


def resolve_lab(lab: str, solutions="solutions") -> Path:
    """A lab given as a path to its solution notebook, or as a name found in ``solutions``."""
    path, folder = Path(lab), Path(solutions)
    if path.suffix == ".ipynb" and path.exists():
        return path.resolve()
    if len(path.parts) > 1:
        raise FileNotFoundError(f"no such solution notebook: {lab}")
    for candidate in (folder / f"{lab}.ipynb", folder / lab):
        if candidate.exists():
            return candidate.resolve()
    matches = sorted(folder.glob(f"{lab}*.ipynb"))
    if len(matches) == 1:
        return matches[0].resolve()
    raise FileNotFoundError(f"no solution notebook for lab {lab!r} in {folder}/: give the path "
                            "to a solution notebook, or a lab name such as lab1_mdp and the "
                            "instructor's notebooks folder with --solutions DIR")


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


