"""What runs next to a student's code: executes one submission and reports plain data.

The grader (:mod:`coursekit.grading`) starts ``python -m coursekit.grading_worker JOB.json``
inside the sandbox. The worker

1. drops privileges and sets resource limits (memory, CPU time, processes, file size), which
   the kernel it starts inherits;
2. starts a fresh IPython kernel (nbclient) and runs the job's cells: the instructor's set-up
   cells and the student's own cells, each with a timeout;
3. asks the kernel, case by case, to call the student's function on inputs sent by the grader
   and to return the result encoded as plain data (:func:`coursekit.checking.encode`);
4. prints one JSON line per event on stdout, flushed at once, so whatever happens later (a
   dead kernel, the wall-clock limit) the grader keeps what was already reported.

A cell that kills the kernel (``os._exit``, a segfault) or never ends is skipped: the kernel is
restarted and the cells run again without it, so the questions that work still earn points.
Expected answers never enter this process: the grader compares results in its own process.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import traceback

MIME = "application/x-coursekit-result+json"
MAX_RESTARTS = 8


# ----------------------------------------------------------------------------------------------
# Inside the kernel
# ----------------------------------------------------------------------------------------------
_FORBIDDEN_CALLS: list[str] = []
_GUARD_DEPTH = [0]


def install_guards(names: list[str]) -> None:
    """Wrap coursekit functions that answers must not call, so that a call is recorded.

    Only the outermost call counts (coursekit's value_iteration calling its own q_values is one
    forbidden call, not two).
    """
    import importlib

    for dotted in names:
        module_name, attr = dotted.rsplit(".", 1)
        module = importlib.import_module(module_name)
        original = getattr(module, attr)

        def guard(*args, _original=original, _name=dotted, **kwargs):
            if _GUARD_DEPTH[0] == 0:
                _FORBIDDEN_CALLS.append(_name)
            _GUARD_DEPTH[0] += 1
            try:
                return _original(*args, **kwargs)
            finally:
                _GUARD_DEPTH[0] -= 1

        guard.__doc__, guard.__name__ = original.__doc__, original.__name__
        setattr(module, attr, guard)


def run_case(namespace: dict, request_json: str, nonce: str) -> None:
    """Evaluate one request in the kernel and display the encoded result (called by the worker)."""
    from IPython.display import display

    from coursekit.checking import Case, EncodeError, encode, student_traceback

    request = json.loads(request_json)
    reply = {"nonce": nonce, "status": "ok"}
    name = request["name"]
    try:
        if name not in namespace:
            reply.update(status="missing", message=f"{name} is not defined")
        else:
            target = namespace[name]
            _FORBIDDEN_CALLS.clear()  # only calls made by this check count
            if request["kind"] == "function":
                if not callable(target):
                    raise TypeError(f"{name} is a {type(target).__name__}, not a function")
                case = Case.from_data(request["case"])
                target = target(*case.args, **case.kwargs)
            reply["result"] = encode(target)
            reply["forbidden"] = sorted(set(_FORBIDDEN_CALLS))
    except NotImplementedError:
        reply.update(status="not implemented", message=f"{name} is not implemented yet")
    except EncodeError as exc:
        reply.update(status="error", message=f"{name} returned {exc}; expected numbers or arrays")
    except BaseException as exc:  # noqa: BLE001 - SystemExit and KeyboardInterrupt too
        reply.update(status="error", message=student_traceback(exc)[-2000:])
    display({MIME: reply}, raw=True)


# ----------------------------------------------------------------------------------------------
# The worker process
# ----------------------------------------------------------------------------------------------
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
    then cannot open ``/proc/<worker>/fd/1`` to forge the lines the grader reads."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_DUMPABLE = 4
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_DUMPABLE, 0, 0, 0, 0)


class _Session:
    """One kernel: runs cells, evaluates requests; raises _Restart when the kernel is lost."""

    def __init__(self, job):
        from nbclient import NotebookClient
        from nbformat.v4 import new_notebook

        worker = self

        class Client(NotebookClient):
            def output(self, outs, msg, display_id, cell_index):
                content = msg.get("content", {})
                worker.output_bytes += len(str(content))
                if msg["msg_type"] == "error":
                    worker.last_error = f"{content.get('ename')}: {content.get('evalue')}"[:500]
                data = content.get("data", {}) if msg["msg_type"] == "display_data" else {}
                if MIME in data and len(worker.replies) < 10_000:
                    worker.replies.append(data[MIME])
                return None  # outputs are never kept: megabytes of prints cost nothing

        self.job = job
        self.output_bytes, self.replies, self.last_error = 0, [], None
        self.nb = new_notebook()
        self.client = Client(self.nb, timeout=job["cell_timeout"], allow_errors=True,
                             kernel_name="python3", startup_timeout=120,
                             interrupt_on_timeout=False, iopub_timeout=10)

    def run(self, code: str):
        from nbformat.v4 import new_code_cell

        self.nb.cells = [new_code_cell(code)]
        self.last_error, self.replies = None, []
        self.client.execute_cell(self.nb.cells[0], 0)


def _run_job(job: dict) -> None:
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    cells, requests = job["cells"], job["requests"]
    skip: set[int] = set()
    done: set[int] = set()
    reported: set[int] = set()
    restarts = 0
    while True:
        session = _Session(job)
        lost = None
        try:
            with session.client.setup_kernel(stdout=subprocess.DEVNULL,
                                             stderr=subprocess.DEVNULL):
                session.run(f"import coursekit.grading_worker as _g\n"
                            f"_g.install_guards({job['guards']!r})\ndel _g")
                for i, cell in enumerate(cells):
                    if i in skip:
                        continue
                    lost = ("cell", i)
                    session.run(cell["source"])
                    if i not in reported:
                        reported.add(i)
                        emit({"type": "cell", "index": i, "label": cell["label"],
                              "error": session.last_error})
                for j, request in enumerate(requests):
                    if j in done:
                        continue
                    lost = ("request", j)
                    nonce = os.urandom(8).hex()
                    session.run(f"import coursekit.grading_worker as _g\n"
                                f"_g.run_case(globals(), {json.dumps(request)!r}, {nonce!r})\n"
                                "del _g")
                    reply = next((r for r in session.replies if r.get("nonce") == nonce), None)
                    if reply is None:
                        reply = {"status": "error", "message": session.last_error or
                                 "the kernel returned no result"}
                    reply.pop("nonce", None)
                    emit({"type": "request", "index": j, **reply})
                    done.add(j)
                emit({"type": "done", "output_bytes": session.output_bytes})
                return
        except (CellTimeoutError, DeadKernelError, RuntimeError, TimeoutError) as exc:
            what = "timeout" if isinstance(exc, (CellTimeoutError, TimeoutError)) else "died"
            kind, index = lost or ("cell", -1)
            if kind == "cell":
                skip.add(index)
                reported.add(index)
                emit({"type": "cell", "index": index, "label": cells[index]["label"] if index >= 0
                      else "start", "error": f"kernel {what}", "lost": what})
            else:
                # One endless or fatal check condemns its question's remaining checks too:
                # retrying each would spend the whole time limit on one broken answer.
                question = requests[index]["question"]
                for j, request in enumerate(requests):
                    if j not in done and (j == index or request["question"] == question):
                        done.add(j)
                        emit({"type": "request", "index": j, "status": what,
                              "message": "the kernel " + ("ran out of time" if what == "timeout"
                                                          else "died") + " on a check of "
                              f"{request['name']}; its remaining checks were not run"})
            restarts += 1
            if restarts > MAX_RESTARTS:
                emit({"type": "gave up", "message": f"the kernel was lost {restarts} times"})
                return


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0]) as f:
        job = json.load(f)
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
