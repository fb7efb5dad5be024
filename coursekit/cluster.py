"""Running a batch on a Dask cluster: ``--scheduler tcp://HOST:8786`` or ``--scheduler local:N``.

``cluster_executor(scheduler)`` is a context manager that yields a
``concurrent.futures.Executor`` whose tasks run on the workers of a Dask cluster
(``dask.distributed``, the optional extra ``coursekit[cluster]``):

* ``"tcp://HOST:8786"`` (any address ``dask.distributed.Client`` accepts) connects to a running
  scheduler (``dask scheduler`` on one machine, ``dask worker tcp://HOST:8786`` on each of the
  others);
* ``"local:N"`` starts a ``LocalCluster`` of N worker processes on this machine (one thread
  each) and stops it afterwards.

The callers (``coursekit.grading``, ``coursekit.deeptraffic.leaderboard``) submit functions of
plain data (a submission's bytes, a net file's bytes, the lab's name), so a worker needs only
the installed package, not a shared disk. Dask re-runs a task whose worker died on another
worker, and gives up with ``KilledWorker`` after ``allowed_failures`` deaths (bounded); the
callers report that, with its reason, as the task's result.
"""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Iterator
from concurrent.futures import Executor

__all__ = ["ALLOWED_FAILURES", "cluster_executor", "parse_scheduler", "stop_local_cluster"]

# Worker deaths a task may cause before Dask gives up on it (Dask's own default is 3).
ALLOWED_FAILURES = 2


def parse_scheduler(scheduler: str) -> tuple[str, int | str]:
    """("local", N) for "local:N", ("address", scheduler) for a scheduler address, or a
    ValueError saying what is expected."""
    text = str(scheduler).strip()
    match = re.fullmatch(r"local:(\d+)", text)
    if match:
        n = int(match.group(1))
        if not 1 <= n <= 256:
            raise ValueError(f"--scheduler local:N needs 1 <= N <= 256 workers, got {n}")
        return "local", n
    if re.fullmatch(r"(tcp|tls|inproc|ws|wss)://\S+", text):
        return "address", text
    raise ValueError(f"--scheduler must be local:N (a cluster of N workers on this machine) or "
                     f"a scheduler address such as tcp://HOST:8786, got {scheduler!r}")


def _distributed():
    try:
        import distributed
    except ImportError:
        raise ImportError("--scheduler needs dask.distributed: pip install 'coursekit[cluster]' "
                          "(or: pip install distributed)") from None
    return distributed


@contextlib.contextmanager
def cluster_executor(scheduler: str, *, retries: int = 0) -> Iterator[Executor]:
    """An executor on the Dask cluster named by ``scheduler`` (see the module docstring).

    retries: how often a task that *raised* is re-run (worker deaths are handled by Dask's
    ``allowed_failures``). The client is closed (and a local cluster stopped) on exit.
    """
    kind, where = parse_scheduler(scheduler)
    distributed = _distributed()
    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        cluster = None
        if kind == "local":
            cluster = distributed.LocalCluster(n_workers=where, threads_per_worker=1,
                                               processes=True, dashboard_address=None)
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(where, timeout="20s")
            except OSError as exc:
                raise ConnectionError(f"cannot reach the Dask scheduler at {where}: {exc} "
                                      "(start one with `dask scheduler`)") from None
        try:
            yield client.get_executor(pure=False, retries=retries)
        finally:
            client.close()
            if cluster is not None:
                stop_local_cluster(cluster)


def stop_local_cluster(cluster, pause: float = 1.0) -> None:
    """Stop a ``LocalCluster`` once its results are in.

    A task that killed its worker leaves the worker's nanny starting a new process; stopping
    the cluster just then fails inside dask (the nanny joins the process before it has
    started: ``AssertionError: can only join a started process``), which would turn a batch
    whose results are all written into a traceback. So the cluster is closed once more after
    a pause, and a second failure is let go: the worker processes are daemonic, none outlives
    this process.
    """
    try:
        cluster.close()
    except AssertionError:
        time.sleep(pause)
        with contextlib.suppress(Exception):
            cluster.close()
