"""What runs next to a student's code: executes one submission and reports plain data.

The sandbox (:mod:`coursekit.grading.sandbox`) starts ``python -m coursekit.grading.worker``
and writes the job (cells, the cases to run, guards, lab views, limits) to its **stdin**: no job
file ever exists on disk, and this process is made non-dumpable, so the student's kernel (same
user) can read neither the job nor this process's memory. The worker

1. drops privileges and sets resource limits (memory, CPU time, processes, file size), which
   the kernel it starts inherits;
2. starts a fresh IPython kernel (nbclient), installs the harness
   (:mod:`coursekit.grading.kernel`: lab views without references, guards by identity) and runs
   the job's cells, each with a timeout;
3. hands the kernel **one case at a time**, asks it to call the student's function on it and
   to return the result as plain data (:func:`coursekit.checking.encode`); a value answer
   (a trained net, say) is asked for and sent once, however many cases judge it;
4. prints one JSON line per event on stdout, flushed at once, so whatever happens later (a
   dead kernel, the wall-clock limit) the grader keeps what was already reported.

A cell that runs past its timeout is interrupted (``KeyboardInterrupt``): what it assigned
before stays in the kernel. A cell that ignores the interrupt, kills the kernel (``os._exit``,
a segfault) or ends in ``MemoryError`` is skipped: the kernel is restarted and the cells run
again without it, so the questions that work still earn points. (A kernel that raised
``MemoryError`` keeps what it allocated, and under the address-space limit what fails next
depends on how much the imports took, torch's above all: a fresh kernel without the cell is
the same for every submission.) Expected answers never enter this process: the grader
compares results in its own process.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import traceback

# (run as ``python -m coursekit.grading.worker``: coursekit's __init__ has run before this line,
# and keeps nbclient's jsonschema from compiling rfc3987_syntax's grammar)
from coursekit.grading.kernel import MIME_CALL, MIME_RESULT

MAX_RESTARTS = 8
INTERRUPT_GRACE = 5  # s a timed-out cell has to stop after the interrupt, or it is lost
HARNESS_TIMEOUT = 120  # s, for the grader's own cells (installing the harness imports coursekit)
_HARNESS = "__import__('coursekit.grading.kernel', fromlist=['kernel'])"


def emit(event: dict) -> None:
    sys.stdout.write(json.dumps(event) + "\n")
    sys.stdout.flush()


def limit_resources(limits: dict) -> None:
    """Drop root (inside the sandbox) and set the resource limits the kernel will inherit."""
    uid = limits.get("uid")
    if uid is not None and os.getuid() == 0:
        os.setgroups([])
        os.setgid(uid)
        os.setuid(uid)
    _not_dumpable()
    mb = 1024 * 1024
    for name, value in [("RLIMIT_AS", limits.get("memory_mb", 0) * mb),
                        ("RLIMIT_CPU", limits.get("cpu_seconds", 0)),
                        ("RLIMIT_NPROC", limits.get("processes", 0)),
                        ("RLIMIT_FSIZE", limits.get("file_mb", 0) * mb),
                        ("RLIMIT_CORE", 0)]:
        if value or name == "RLIMIT_CORE":
            resource.setrlimit(getattr(resource, name), (value, value))


def _not_dumpable() -> None:
    """Make this process non-dumpable (Linux): the kernel it starts, running as the same user,
    then cannot read its memory or open ``/proc/<worker>/fd/1`` to forge the grader's lines."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_DUMPABLE = 4
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_DUMPABLE, 0, 0, 0, 0)


class _CellOutOfMemory(Exception):
    """A student's cell ended in MemoryError: the kernel is restarted without it."""


class _Session:
    """One kernel: runs cells, evaluates requests; nbclient errors mean the kernel is lost."""

    def __init__(self, job):
        import asyncio

        from jupyter_core.utils import ensure_async
        from nbclient import NotebookClient
        from nbclient.exceptions import CellTimeoutError
        from nbformat.v4 import new_notebook

        worker = self

        class Client(NotebookClient):
            def output(self, outs, msg, display_id, cell_index):
                content = msg.get("content", {})
                worker.output_bytes += len(str(content))
                if msg["msg_type"] == "error":
                    worker.last_error = f"{content.get('ename')}: {content.get('evalue')}"[:500]
                data = content.get("data", {}) if msg["msg_type"] == "display_data" else {}
                if MIME_RESULT in data and len(worker.replies) < 10_000:
                    worker.replies.append(data[MIME_RESULT])
                if MIME_CALL in data and isinstance(data[MIME_CALL], dict):
                    said = data[MIME_CALL]
                    names = [said.get("call")] + (said.get("calls") if isinstance(
                        said.get("calls"), list) else [])
                    worker.calls.update(str(n)[:200] for n in names[:1000] if n is not None)
                    if isinstance(said.get("printed"), int):  # what the kernel's code wrote
                        worker.printed = max(worker.printed, said["printed"])
                return None  # outputs are never kept: megabytes of prints cost nothing

            async def _async_handle_timeout(self, timeout, cell=None):
                # First an interrupt (the cell stops, what it assigned stays); a cell that
                # ignores it is lost with its kernel.
                if not worker.interrupted:
                    worker.interrupted = True
                    await self._async_interrupt()
                    for _ in range(INTERRUPT_GRACE * 10):  # the reply, if the cell stops
                        if await ensure_async(self.kc.shell_channel.msg_ready()):
                            return None
                        await asyncio.sleep(0.1)
                raise CellTimeoutError.error_from_timeout_and_cell(
                    "Cell execution timed out", timeout, cell)

            async def _async_interrupt(self):
                await ensure_async(self.km.interrupt_kernel())

        self.job = job
        self.output_bytes, self.replies, self.last_error = 0, [], None
        self.printed = 0  # characters the kernel's code wrote, as the harness counted them
        self.calls: set[str] = set()
        self.interrupted = False
        self.nb = new_notebook()
        self.client = Client(self.nb, timeout=job["cell_timeout"], allow_errors=True,
                             kernel_name="python3", startup_timeout=120,
                             interrupt_on_timeout=True, iopub_timeout=30)

    def run(self, code: str, timeout: float | None = None):
        from nbformat.v4 import new_code_cell

        self.client.timeout = timeout or self.job["cell_timeout"]
        self.nb.cells = [new_code_cell(code)]
        self.last_error, self.replies, self.calls, self.interrupted = None, [], set(), False
        self.client.execute_cell(self.nb.cells[0], 0)

    def run_student(self, code: str):
        """A student's cell, with the guards' announcements summed up after it and cleared for
        what runs next (one execution of the grader's own after each cell)."""
        self.run(code)
        ran = (self.calls, self.interrupted, self.last_error, self.replies)
        self.run(f"{_HARNESS}.collect(); {_HARNESS}.begin()", timeout=HARNESS_TIMEOUT)
        self.calls |= ran[0]
        self.interrupted, self.last_error, self.replies = ran[1], ran[2], ran[3]

    def run_case(self, request: dict, nonce: str):
        """One check: the harness calls the student's function on the case's inputs, in one
        execution (the reply carries the guarded calls it saw, as the kernel's channel did)."""
        self.run(f"{_HARNESS}.begin(); {_HARNESS}.case(globals(), {json.dumps(request)!r}, "
                 f"{nonce!r})")


def _run_job(job: dict) -> None:
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    cells, requests = job["cells"], job["requests"]
    skip: set[int] = set()
    done: set[int] = set()
    reported: set[int] = set()
    values: dict[str, int] = {}  # value answers already sent: name -> request index
    restarts = 0
    while True:
        session = _Session(job)
        lost = None
        try:
            with session.client.setup_kernel(stdout=subprocess.DEVNULL,
                                             stderr=subprocess.DEVNULL):
                session.run(f"{_HARNESS}.install({job['guards']!r}, {job['views']!r}); "
                            f"{_HARNESS}.begin()", timeout=HARNESS_TIMEOUT)
                if session.last_error:
                    emit({"type": "worker error",
                          "message": f"The grader's harness failed: {session.last_error}"})
                    return
                for i, cell in enumerate(cells):
                    if i in skip:
                        continue
                    lost = ("cell", i)
                    session.run_student(cell["source"])
                    if not session.interrupted and \
                            str(session.last_error).startswith("MemoryError"):
                        raise _CellOutOfMemory
                    if i not in reported:
                        reported.add(i)
                        emit({"type": "cell", "index": i, "label": cell["label"],
                              "error": None if session.interrupted else session.last_error,
                              "interrupted": session.interrupted,
                              "calls": sorted(session.calls)})
                for j, request in enumerate(requests):
                    if j in done:
                        continue
                    lost = ("request", j)
                    if request["kind"] == "value" and request["name"] in values:
                        emit({"type": "request", "index": j, "same_as": values[request["name"]]})
                        done.add(j)
                        continue
                    nonce = os.urandom(8).hex()
                    session.run_case(request, nonce)
                    reply = next((r for r in session.replies if isinstance(r, dict) and
                                  r.get("nonce") == nonce), None)
                    if reply is None:
                        reply = {"status": "error", "message": session.last_error or
                                 "The kernel returned no result."}
                    reply.pop("nonce", None)
                    seen = reply.pop("calls", [])
                    seen = {c for c in seen if isinstance(c, str)} if isinstance(seen, list) \
                        else set()
                    reply["forbidden"] = sorted(session.calls | seen)
                    if session.interrupted:
                        reply.update(status="timeout", message="A check of " + request["name"] +
                                     f" ran past its time limit ({job['cell_timeout']:g} s) and "
                                     "was interrupted, so its remaining checks were not run.")
                    emit({"type": "request", "index": j, **reply})
                    done.add(j)
                    if session.interrupted:  # retrying each check would spend the whole limit
                        for k, other in enumerate(requests):
                            if k not in done and other["question"] == request["question"]:
                                done.add(k)
                                emit({"type": "request", "index": k, "status": "timeout",
                                      "forbidden": [], "message": reply["message"]})
                    if request["kind"] == "value" and reply.get("status") == "ok":
                        values[request["name"]] = j
                emit({"type": "done", "output_bytes": max(session.output_bytes,
                                                          session.printed)})
                return
        except (CellTimeoutError, DeadKernelError, RuntimeError, TimeoutError,
                _CellOutOfMemory) as exc:
            what = "timeout" if isinstance(exc, (CellTimeoutError, TimeoutError)) else \
                "memory" if isinstance(exc, _CellOutOfMemory) else "died"
            kind, index = lost or ("cell", -1)
            if kind == "cell":
                skip.add(index)
                reported.add(index)
                emit({"type": "cell", "index": index, "label": cells[index]["label"] if index >= 0
                      else "start", "error": "MemoryError" if what == "memory" else
                      f"kernel {what}", "lost": what,
                      "calls": sorted(session.calls)})
            else:
                # One endless or fatal check condemns its question's remaining checks too:
                # retrying each would spend the whole time limit on one broken answer.
                question = requests[index]["question"]
                for j, request in enumerate(requests):
                    if j not in done and (j == index or request["question"] == question):
                        done.add(j)
                        emit({"type": "request", "index": j, "status": what,
                              "forbidden": sorted(session.calls) if j == index else [],
                              "message": ("A check of " + request["name"] + " ran past its time "
                                          "limit and ignored the interrupt" if what == "timeout"
                                          else "The kernel died during a check of " +
                                          request["name"]) + ", so its remaining checks were "
                              "not run."})
            restarts += 1
            if restarts > MAX_RESTARTS:
                emit({"type": "gave up", "message": f"The kernel was lost {restarts} times, so "
                      "grading stopped."})
                return


def main(argv: list[str] | None = None) -> int:
    # The job comes on stdin, never from a file; read it whole before anything of the
    # student's runs.
    job = json.loads(sys.stdin.buffer.read())
    sys.stdin.close()
    # Only the worker's own lines go to stdout; nbclient's logging goes to stderr.
    limit_resources(job.get("limits", {}))
    os.chdir(job.get("workdir", "."))
    try:
        _run_job(job)
    except Exception:  # noqa: BLE001 - report, never hang
        emit({"type": "worker error", "message": traceback.format_exc()[-2000:]})
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
