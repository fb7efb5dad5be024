"""The sandbox: where a submission's code runs, and what it can see there.

On Linux with bubblewrap (``bwrap``) each submission runs in its own namespaces: no network,
its own process tree, a file system holding only the Python environment, coursekit's package
and its own empty working folder (not the solutions, the other submissions or the grades),
under an unprivileged user with limits on memory, CPU time, processes and file size. Without
bubblewrap grading still works, with resource limits only, and says so in ``results.json``.

What the kernel sees of the labs: :func:`lab_views`. The lab modules (``coursekit.labs.*``)
define each question's reference answer next to its public cases; inside the sandbox their
folder is an empty in-memory file system and the kernel gets **views** of them instead: the same
modules with every reference answer's body replaced by an error and ``check`` replaced by a
note that the grader checks. So nothing the kernel can import, read or find in its memory
computes a reference answer; judges, hidden cases and their inputs stay in the grader.

The job (cells, cases, guards, views) reaches the worker through a pipe, never a file; the
worker's events come back through a file outside the sandbox.
"""

from __future__ import annotations

import ast
import contextlib
import fcntl
import functools
import json
import os
import pkgutil
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from coursekit.grading.scan import parse

__all__ = ["GradeOptions", "lab_views", "run_in_sandbox", "sandbox_available"]

PACKAGE_DIR = Path(__file__).resolve().parents[1]  # coursekit/
LABS_DIR = PACKAGE_DIR / "labs"


@dataclass
class GradeOptions:
    """Limits per submission. ``timeout``: wall clock (s) for the whole submission, judging
    included; ``cell_timeout``: per cell and per check; ``memory``: MB of address space for the
    kernel and for judging a net. ``scratch``: the folder for temporary files (``grade`` puts
    it inside ``--out``)."""

    timeout: float = 600.0
    cell_timeout: float = 60.0
    memory: int = 2048
    processes: int = 64
    file_mb: int = 64
    seed: int | None = None
    sandbox: bool = True  # False forces running without bubblewrap (tests, other systems)
    scratch: str | None = None


# ----------------------------------------------------------------------------------------------
# What the kernel sees of the labs
# ----------------------------------------------------------------------------------------------
_VIEW_TRAILER = '''

def check(qid, answer=None, *, quiet=False):
    """Inside the grader's sandbox the grader runs every check itself, in its own process."""
    if not quiet:
        print(f"{qid}: the grader checks this answer itself")
'''


def _is_question_decorator(node: ast.expr) -> bool:
    return isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
        node.func.attr == "question"


def view_source(source: str, filename: str = "<lab>") -> str:
    """A lab module's source as the kernel may see it: each ``@lab.question`` reference
    answer's body becomes ``raise LookupError`` and ``check`` only says the grader checks."""
    tree = parse(source, filename)
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                any(_is_question_decorator(d) for d in node.decorator_list):
            node.body = [ast.Raise(exc=ast.Call(
                func=ast.Name("LookupError", ast.Load()),
                args=[ast.Constant("reference answers stay with the grader")], keywords=[]),
                cause=None)]
    return ast.unparse(ast.fix_missing_locations(tree)) + _VIEW_TRAILER


@functools.lru_cache(maxsize=1)
def lab_views() -> dict[str, str]:
    """Module name -> source of the kernel's view of every lab module (``coursekit.labs``
    itself first)."""
    views = {"coursekit.labs": (LABS_DIR / "__init__.py").read_text(encoding="utf-8")}
    for info in pkgutil.iter_modules([str(LABS_DIR)]):
        path = LABS_DIR / f"{info.name}.py"
        if not info.ispkg and path.is_file() and not path.is_symlink():
            views[f"coursekit.labs.{info.name}"] = view_source(
                path.read_text(encoding="utf-8"), str(path))
    return views


# ----------------------------------------------------------------------------------------------
# bubblewrap
# ----------------------------------------------------------------------------------------------
def _ro_paths() -> list[str]:
    paths = ["/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/etc/ld.so.cache",
             "/etc/alternatives", "/etc/fonts", sys.base_prefix, sys.prefix, str(PACKAGE_DIR)]
    out = []
    for p in paths:
        if os.path.exists(p) and p not in out:
            out.append(p)
    return out


def _bwrap_command(work_dir: str, worker_args: list[str]) -> list[str]:
    # The private /tmp comes first: mounts are stacked in order, so the Python environment and
    # the package stay visible even when they live under /tmp.
    cmd = ["bwrap", "--perms", "01777", "--tmpfs", "/tmp"]
    made = set()
    for p in _ro_paths():
        parts = Path(p).parts
        for i in range(2, len(parts)):  # parent folders, world-readable
            parent = str(Path(*parts[:i]))
            if parent not in made and parent not in ("/usr",):
                cmd += ["--perms", "0755", "--dir", parent]
                made.add(parent)
        cmd += ["--ro-bind", p, p]
    # The lab modules (reference answers) are hidden under an empty folder: the kernel gets
    # their views from the job instead.
    cmd += ["--perms", "0555", "--tmpfs", str(LABS_DIR)]
    cmd += ["--perms", "0755", "--dir", "/grading", "--bind", work_dir, "/grading/work", "--proc", "/proc", "--dev", "/dev",
            "--unshare-ipc", "--unshare-pid", "--unshare-net", "--unshare-uts",
            "--unshare-cgroup-try", "--die-with-parent", "--new-session", "--clearenv"]
    if os.getuid() == 0:
        cmd += ["--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID"]
    else:
        cmd += ["--unshare-user"]
    return cmd + worker_args


@functools.lru_cache(maxsize=1)
def sandbox_available() -> str | None:
    """None if bubblewrap works here, else the reason it cannot be used."""
    if not sys.platform.startswith("linux"):
        return f"bubblewrap needs Linux, this is {sys.platform}"
    if shutil.which("bwrap") is None:
        return "bubblewrap (bwrap) is not installed"
    with tempfile.TemporaryDirectory() as tmp:
        probe = _bwrap_command(tmp, [sys.executable, "-c", "import coursekit"])
        result = subprocess.run(probe, capture_output=True, text=True, timeout=60)
    if result.returncode != 0:
        return f"bubblewrap does not work here: {result.stderr.strip()[:300]}"
    return None


# Submissions drive DeepTraffic on numpy's engine: the same numbers as the compiled one, and no
# LLVM in the sandbox (numba could not use its cache from the read-only package folder there,
# so each submission would compile the loop, seconds and about 300 MB of address space of its
# memory limit). Judging a net does the same (grading.nets).
DEEPTRAFFIC_ENGINE = {"COURSEKIT_DEEPTRAFFIC_ENGINE": "numpy"}


def _environment(home: str) -> dict:
    threads = "1"
    return DEEPTRAFFIC_ENGINE | {
        "PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "HOME": home,
        "MPLBACKEND": "Agg", "MPLCONFIGDIR": f"{home}/mpl", "IPYTHONDIR": f"{home}/ipython",
        "JUPYTER_RUNTIME_DIR": f"{home}/jupyter", "JUPYTER_PLATFORM_DIRS": "1",
        "PYTHONDONTWRITEBYTECODE": "1", "OMP_NUM_THREADS": threads,
        "OPENBLAS_NUM_THREADS": threads, "MKL_NUM_THREADS": threads, "LANG": "C.UTF-8",
        "TQDM_DISABLE": "1",
    }


_uid_counter = iter(range(10**9))
_UIDS = 4000  # sandbox users 61000 .. 64999


@contextlib.contextmanager
def _private_uid():
    """A sandbox uid that no other sandbox on this machine uses now, held by a lock file.

    Several grader processes may share a machine (a cluster runs one per core), and two
    sandboxes under the same uid would share its process limit and could signal each other.
    """
    folder = Path(tempfile.gettempdir()) / "coursekit-sandbox-uids"
    folder.mkdir(mode=0o700, exist_ok=True)
    start = next(_uid_counter) + os.getpid()
    for k in range(_UIDS):
        n = (start + k) % _UIDS
        fd = os.open(folder / f"{n}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        try:
            yield 61000 + n
        finally:
            os.close(fd)  # (closing releases the lock)
        return
    raise RuntimeError(f"all {_UIDS} sandbox uids are in use on this machine")


def run_in_sandbox(cells, requests, guards, options: GradeOptions, timeout: float | None = None):
    """Run one job; returns (events, isolation, wall_clock_hit, seconds)."""
    reason = sandbox_available() if options.sandbox else "sandbox turned off (--no-sandbox)"
    sandboxed = reason is None
    timeout = options.timeout if timeout is None else timeout
    if options.scratch:
        Path(options.scratch).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="coursekit-grade-", dir=options.scratch) as tmp, \
            (_private_uid() if sandboxed else contextlib.nullcontext()) as uid:
        work = Path(tmp) / "work"
        work.mkdir()
        os.chmod(tmp, 0o755)
        os.chmod(work, 0o777)
        home = "/tmp" if sandboxed else str(Path(tmp) / "home")
        limits = {"memory_mb": options.memory, "cpu_seconds": int(timeout) + 5,
                  "processes": options.processes, "file_mb": options.file_mb,
                  "uid": uid}
        job = {"cells": cells, "requests": requests, "guards": guards, "limits": limits,
               "views": lab_views(), "cell_timeout": options.cell_timeout,
               "workdir": "/grading/work" if sandboxed else str(work)}
        worker = [sys.executable, "-m", "coursekit.grading.worker"]
        env = _environment(home)
        if sandboxed:
            command = _bwrap_command(str(work), [])
            for key, value in env.items():
                command += ["--setenv", key, value]
            command += worker
            isolation = "bubblewrap"
        else:
            command = worker
            Path(home).mkdir()
            env["PYTHONPATH"] = str(PACKAGE_DIR.parent)
            isolation = f"none ({reason}): resource limits only"
        out_path, err_path = Path(tmp) / "stdout", Path(tmp) / "stderr"
        start = time.monotonic()
        wall_hit = False
        with open(out_path, "wb") as out, open(err_path, "wb") as err:
            proc = subprocess.Popen(command, stdout=out, stderr=err, stdin=subprocess.PIPE,
                                    env=env, start_new_session=True)
            feeder = threading.Thread(target=_feed, args=(proc, json.dumps(job).encode()),
                                      daemon=True)
            feeder.start()
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                wall_hit = True
            finally:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                proc.wait()
                feeder.join(timeout=5)
        seconds = time.monotonic() - start
        events = _read_events(out_path)
        if not any(e.get("type") in ("done", "gave up") for e in events) and not wall_hit:
            tail = err_path.read_bytes()[-1500:].decode("utf-8", "replace")
            events.append({"type": "worker error",
                           "message": f"The worker stopped (exit {proc.returncode}): {tail}"})
    return events, isolation, wall_hit, seconds


def _feed(proc, data: bytes) -> None:
    try:
        proc.stdin.write(data)
        proc.stdin.close()
    except (BrokenPipeError, OSError):
        pass


def _read_events(path: Path, limit: int = 64 * 1024 * 1024) -> list[dict]:
    events = []
    with open(path, "rb") as f:
        data = f.read(limit)
    for line in data.splitlines():
        try:
            event = json.loads(line)
        except (ValueError, UnicodeDecodeError):
            continue
        if isinstance(event, dict) and isinstance(event.get("type"), str):
            events.append(event)
    return events
