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

# The names below are imported on first use (PEP 562), not with the package: the harness
# (``coursekit.grading.kernel``) is imported inside every student's kernel, and it must not
# pay for nbformat and the grader's side, which it never uses.
_HOMES = {"assemble": "assemble", "load_lab": "assemble", "resolve_lab": "assemble",
          "grade": "batch", "student_ids": "batch",
          "GradeOptions": "sandbox", "lab_views": "sandbox", "sandbox_available": "sandbox",
          "grade_submission": "submission", "student_id": "submission"}

__all__ = sorted(_HOMES)


def __getattr__(name):
    if name not in _HOMES:
        raise AttributeError(f"module 'coursekit.grading' has no attribute {name!r}")
    return getattr(importlib.import_module(f"coursekit.grading.{_HOMES[name]}"), name)


def __dir__():
    return sorted(set(globals()) | set(_HOMES))
