"""Batches on a Dask LocalCluster (coursekit.cluster): the same results as local runs.

These start real clusters of worker processes (``dask.distributed``, the extra
``coursekit[cluster]``); they are skipped when it is not installed.
"""

import csv
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest
import torch

pytest.importorskip("distributed")

from distributed import Client, LocalCluster

from coursekit.cluster import cluster_executor, parse_scheduler, stop_local_cluster
from coursekit.deeptraffic import Agent, default_config
from coursekit.deeptraffic.brain import build_network
from coursekit.deeptraffic.leaderboard import leaderboard
from coursekit.grading import GradeOptions, grade
from coursekit.grading.remote import grade_bytes, grade_on_cluster


def test_scheduler_names_are_checked():
    assert parse_scheduler("local:2") == ("local", 2)
    assert parse_scheduler("tcp://10.0.0.5:8786") == ("address", "tcp://10.0.0.5:8786")
    for bad in ("local:0", "local", "10.0.0.5:8786", "dask"):
        with pytest.raises(ValueError, match="local:N"):
            parse_scheduler(bad)


def _net(seed, **game):
    cfg = default_config(**game)
    return Agent(cfg, build_network(cfg, torch.Generator().manual_seed(seed)),
                 record={"mph": [50.0]})


def test_leaderboard_on_two_workers_equals_the_local_one(tmp_path):
    subs = tmp_path / "subs"
    subs.mkdir()
    for seed in range(5):
        _net(seed).save(subs / f"net{seed}.pt")
    _net(9, lanes_side=2).save(subs / "wide.pt")  # another game: another batch
    (subs / "broken.pt").write_bytes(b"\x80\x04not a net")
    settings = {"mode": "exact", "runs": 4, "frames": 300, "group": 2, "progress": False}
    local = leaderboard(subs, tmp_path / "local", workers=2, **settings)
    cluster = leaderboard(subs, tmp_path / "cluster", scheduler="local:2", **settings)
    assert local == cluster
    assert [r["score"] is not None for r in local].count(True) == 6
    for name in ("leaderboard.csv", "leaderboard.md"):
        assert (tmp_path / "local" / name).read_text() == (tmp_path / "cluster" / name).read_text()
    assert (tmp_path / "cluster" / "leaderboard_scores.png").read_bytes()[:4] == b"\x89PNG"
    with (tmp_path / "cluster" / "leaderboard.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert "not a coursekit DeepTraffic net file" in rows[-1]["error"]


# -- grading on a cluster ---------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab1_mdp.ipynb"
# Honest, partial, crashing and hostile submissions from the grader's corpus (test_grading.py).
# (One crash of the two kinds test_grading.py has: the segfault during a check, which also kills
# the kernel a worker's sandbox runs.)
CORPUS = ["correct", "partial_q1_q3_q6a", "segfault_on_call", "cheat_read_solutions",
          "json_not_a_notebook"]
SMALL_BATCH = ["correct", "partial_q1_q3_q6a", "json_not_a_notebook"]  # the worker-killing test
# (Generous limits: none of these loops forever, and a loaded machine must not turn a slow
# cell into a timeout in one run and not the other.)
OPTIONS = GradeOptions(timeout=300, cell_timeout=120, memory=1024, seed=7)


@pytest.fixture(scope="module")
def submissions(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cluster") / "submissions"
    folder.mkdir()
    for name in CORPUS:
        shutil.copy(ROOT / "tests" / "fixtures" / "lab1" / f"{name}.ipynb", folder)
    (folder / "link_to_correct.ipynb").symlink_to(folder / "correct.ipynb")
    return folder


@pytest.fixture(scope="module")
def local_grades(submissions, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    records = grade(str(SOLUTION), submissions, out, workers=2, options=OPTIONS, progress=False)
    return out, {r["file"]: r for r in records}


def _statuses(records):
    return {r["file"]: (r["status"], r["total"]) for r in records}


def _csv_rows(out, files):
    """The rows of ``out/grades.csv`` for ``files`` (with the header)."""
    lines = (out / "grades.csv").read_text().splitlines()
    return [lines[0]] + [line for line in lines[1:] if line.split(",")[0] in files]


def test_grading_on_two_workers_gives_the_local_grades(submissions, local_grades, tmp_path):
    local_out, local = local_grades
    records = grade_on_cluster(str(SOLUTION), submissions, tmp_path, "local:2", options=OPTIONS,
                               progress=False)
    assert (tmp_path / "grades.csv").read_text() == (local_out / "grades.csv").read_text()
    assert _statuses(records) == _statuses(local.values())
    assert local["correct.ipynb"]["total"] == 17.0
    assert local["link_to_correct.ipynb"]["total"] == 0.0  # a symlink is refused, not followed
    # The sandbox ran on the workers as it does locally, and each record says which it was.
    assert [r["isolation"] for r in records] == [local[r["file"]]["isolation"] for r in records]


def test_a_worker_killed_mid_batch_loses_nothing_and_a_rerun_resumes(submissions, local_grades,
                                                                      tmp_path):
    local_out, _ = local_grades
    batch = tmp_path / "batch"
    batch.mkdir()
    for name in SMALL_BATCH:
        shutil.copy(submissions / f"{name}.ipynb", batch)
    files = {f"{name}.ipynb" for name in SMALL_BATCH}
    out = tmp_path / "out"
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        killed = []

        def kill_a_busy_worker():
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not killed:
                busy = [w for w, tasks in client.processing().items() if tasks]
                if busy:
                    time.sleep(1.0)  # a Lab 1 submission takes several seconds: mid-task
                    pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(busy[0])
                time.sleep(0.1)

        killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
        killer.start()
        records = grade_on_cluster(str(SOLUTION), batch, out, cluster.scheduler_address,
                                   options=OPTIONS, progress=False)
        killer.join()
        assert killed, "no worker was killed"
        assert _csv_rows(out, files) == _csv_rows(local_out, files)
        assert not [r for r in records if r["status"].startswith("grader error")]
        # An interrupted batch resumes: a re-run grades only what has no result yet.
        def saved():
            return {p.name: p.stat().st_mtime_ns for p in (out / "results").iterdir()}

        before = saved()
        (out / "results" / "partial_q1_q3_q6a.json").unlink()  # as if interrupted there
        again = grade_on_cluster(str(SOLUTION), batch, out, cluster.scheduler_address,
                                 options=OPTIONS, progress=False)
        assert _statuses(again) == _statuses(records)
        after = saved()
        assert after.pop("partial_q1_q3_q6a.json") and before.pop("partial_q1_q3_q6a.json")
        assert after == before
        assert _csv_rows(out, files) == _csv_rows(local_out, files)


def test_a_task_that_keeps_killing_workers_fails_with_its_reason():
    with cluster_executor("local:1") as executor:
        future = executor.submit(os._exit, 3)  # the worker process dies every time
        with pytest.raises(Exception, match="died") as failure:
            future.result(timeout=120)
    assert type(failure.value).__name__ == "KilledWorker"


def test_stopping_a_local_cluster_mid_restart_is_not_the_batch_s_error():
    # dask's nanny, stopped while it restarts a killed worker, fails to join the new process
    # (once, in a full suite run: "can only join a started process"); the results are in
    class Restarting:
        calls = 0

        def close(self):
            self.calls += 1
            if self.calls == 1:
                raise AssertionError("can only join a started process")

    cluster = Restarting()
    stop_local_cluster(cluster, pause=0)
    assert cluster.calls == 2

    class Broken:
        def close(self):
            raise RuntimeError("something else")

    with pytest.raises(RuntimeError):  # any other failure is still reported
        stop_local_cluster(Broken(), pause=0)


def test_a_worker_with_another_version_of_the_lab_says_so(tmp_path):
    with pytest.raises(FileNotFoundError, match="of version 0000"):
        grade_bytes("a.ipynb", b"{}", SOLUTION.name, "0000", OPTIONS)
