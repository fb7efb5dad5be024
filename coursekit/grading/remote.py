"""Grading on a cluster: each task is plain data, a submission's bytes and the lab's name.

``grade_on_cluster(lab, submissions, out, scheduler)`` is ``grade`` (``batch.py``) with its
tasks sent to the workers of a Dask cluster (``coursekit.cluster``: ``tcp://HOST:8786`` or
``local:N``). ``grade`` takes any ``concurrent.futures.Executor`` and submits
``grade_submission(path, lab_path, options)``; ``PlainDataExecutor`` turns each such call, on
the client, into ``grade_bytes(file name, file bytes, lab name, lab version, options)`` on the
cluster, so a worker needs only the installed package (with its ``solutions/``), no shared
disk. Everything else is ``grade``'s: results stream back as they finish and the client writes
``results/<student>.json`` atomically, then the reports; a re-run grades only what is missing
(an interrupted batch resumes).

On each worker a submission runs in the sandbox exactly as it does locally
(``sandbox.run_in_sandbox``); a worker without bubblewrap grades with resource limits only and
says so in that submission's ``isolation`` in ``results.json``. A worker that dies mid-task
(killed, out of memory) costs only that task: Dask runs it again on another worker, at most
``cluster.ALLOWED_FAILURES`` times; then the submission gets the status ``grader error:
KilledWorker: ...`` with Dask's reason, and the rest of the batch goes on. A re-run grades it
again.

The lab's version is the SHA-256 of its solution notebook: a worker whose copy differs refuses
the task with a message saying so (grades must never mix two versions of a lab).
"""

from __future__ import annotations

import hashlib
import socket
import tempfile
from concurrent.futures import Executor, Future
from dataclasses import replace
from pathlib import Path

from coursekit.grading.assemble import resolve_lab
from coursekit.grading.batch import grade
from coursekit.grading.sandbox import PACKAGE_DIR, GradeOptions
from coursekit.grading.submission import grade_submission

__all__ = ["PlainDataExecutor", "grade_bytes", "grade_on_cluster", "lab_version"]


def lab_version(lab_path) -> str:
    """The version of a lab: the SHA-256 of its solution notebook (hex, 16 digits)."""
    return hashlib.sha256(Path(lab_path).read_bytes()).hexdigest()[:16]


def _find_lab(name: str, version: str) -> str:
    """This machine's copy of the solution notebook ``name`` at ``version``, or an error."""
    found = []
    for folder in (Path.cwd() / "solutions", PACKAGE_DIR.parent / "solutions"):
        path = folder / name
        if path.is_file() and not path.is_symlink():
            if lab_version(path) == version:
                return str(path.resolve())
            found.append(f"{path} is version {lab_version(path)}")
    raise FileNotFoundError(
        f"worker {socket.gethostname()}: no solutions/{name} of version {version} "
        f"({'; '.join(found) or 'none found'}); install the same coursekit on every worker")


def grade_bytes(name: str, raw: bytes, lab_name: str, version: str,
                options: GradeOptions) -> dict:
    """The cluster task: grade the notebook ``raw`` (file name ``name``) for the lab
    ``lab_name`` at ``version``; returns ``grade_submission``'s record (plain data)."""
    lab_path = _find_lab(lab_name, version)
    with tempfile.TemporaryDirectory(prefix="coursekit-submission-") as tmp:
        path = Path(tmp) / Path(name).name
        path.write_bytes(raw)
        return grade_submission(str(path), lab_path, options)


class PlainDataExecutor(Executor):
    """``grade``'s tasks, ``grade_submission(path, lab_path, options)``, sent to ``executor``
    as ``grade_bytes`` calls (the file read here, on the client). A path that is not a regular
    file (a symlink) is judged here without reading it, as locally. ``shutdown`` leaves
    ``executor`` running: it belongs to the caller."""

    def __init__(self, executor: Executor, lab_path):
        self._executor = executor
        self._lab = (Path(lab_path).name, lab_version(lab_path))

    def submit(self, fn, path, lab_path, options, /):
        if fn is not grade_submission:
            raise TypeError(f"PlainDataExecutor runs grade_submission only, not {fn!r}")
        p = Path(path)
        if p.is_symlink() or not p.is_file():
            done = Future()
            done.set_result(grade_submission(path, lab_path, options))
            return done
        # The client's scratch folder does not exist on another machine: workers use theirs.
        return self._executor.submit(grade_bytes, p.name, p.read_bytes(), *self._lab,
                                     replace(options, scratch=None))

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        pass


def grade_on_cluster(lab: str, submissions, out, scheduler: str,
                     options: GradeOptions | None = None, progress: bool = True,
                     retries: int = 1) -> list[dict]:
    """``grade(lab, submissions, out)`` with the submissions graded on the Dask cluster
    ``scheduler`` ("tcp://HOST:8786" or "local:N"). retries: re-runs of a task that raised
    (a worker's own error; worker deaths are retried by Dask, see the module docstring)."""
    from coursekit.cluster import cluster_executor

    lab_path = str(resolve_lab(lab))
    with cluster_executor(scheduler, retries=retries) as executor:
        return grade(lab_path, submissions, out, options=options, progress=progress,
                     executor=PlainDataExecutor(executor, lab_path))
