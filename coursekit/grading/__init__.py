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

from coursekit.grading.assemble import assemble, load_lab, resolve_lab
from coursekit.grading.batch import grade, student_ids
from coursekit.grading.sandbox import GradeOptions, lab_views, sandbox_available
from coursekit.grading.submission import grade_submission, student_id

__all__ = ["GradeOptions", "assemble", "grade", "grade_submission", "lab_views", "load_lab",
           "resolve_lab", "sandbox_available", "student_id", "student_ids"]
