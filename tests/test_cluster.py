"""Batches on a Dask LocalCluster (coursekit.cluster): the same results as local runs.

These start real clusters of worker processes (``dask.distributed``, the extra
``coursekit[cluster]``); they are skipped when it is not installed.
"""

import csv

import pytest
import torch

pytest.importorskip("distributed")

from coursekit.cluster import cluster_executor, parse_scheduler  # noqa: E402
from coursekit.deeptraffic import Agent, default_config  # noqa: E402
from coursekit.deeptraffic.brain import build_network  # noqa: E402
from coursekit.deeptraffic.leaderboard import leaderboard  # noqa: E402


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
