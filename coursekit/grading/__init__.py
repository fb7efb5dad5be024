"""``coursekit grade``: grade a folder of untrusted student notebooks.

One module per job, read in this order:

``assemble``    the lab as the grader sees it (solution notebook, questions, hidden cases) and
                the cells of a submission to run
``sandbox``     where the code runs (bubblewrap, limits) and what it sees there: the lab
                modules without their reference answers; the job goes through a pipe
``worker``      the process in the sandbox: runs the cells in a kernel, one case at a time
``kernel``      the harness inside the kernel: guards by identity, one call per check
``nets``        trained nets judged as untrusted data in a child process with limits
``scan``        what the code does that a TA should look at (flags, never points)
``submission``  one notebook: run, judge the replies against the references, score
``batch``       a folder of notebooks, stable student ids, ``grades.csv``, feedback

Threat model (see the README's "For TAs"): references, judges and hidden inputs never enter
the student's kernel; calls of forbidden coursekit functions are seen by identity whoever
makes them; every answer crosses back as plain data and is judged here.
"""

import importlib

# Where each public name lives. Imported on first use, not with the package: the harness
# (``kernel``) is imported in every student's kernel and the worker in every sandbox, and
# neither needs the notebook readers the batch does (``nbformat`` takes seconds to import).
_HOMES = {"assemble": "assemble", "load_lab": "assemble", "resolve_lab": "assemble",
          "grade": "batch", "student_ids": "batch", "GradeOptions": "sandbox",
          "lab_views": "sandbox", "sandbox_available": "sandbox",
          "grade_submission": "submission", "student_id": "submission"}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name in _HOMES:
        value = getattr(importlib.import_module(f"coursekit.grading.{_HOMES[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'coursekit.grading' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_HOMES))
