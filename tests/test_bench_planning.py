"""Smoke test for benchmarks/bench_planning.py: ``main(["--quick"])`` runs in about a second."""

import runpy
from pathlib import Path

import numpy as np
import pytest

from coursekit.gridworld import robot_in_a_room
from coursekit.mdp import value_iteration

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_planning.py"


@pytest.fixture(scope="module")
def bench():
    return runpy.run_path(str(SCRIPT), run_name="bench_planning")


def test_quick_run_prints_the_table_and_values_agree(bench, capsys):
    code = bench["main"](["--quick"])
    out = capsys.readouterr().out
    assert code == 0, out
    # The results table, with one row per quick grid.
    assert "vec sweeps/s" in out and "plain sweeps/s" in out and "ratio/sweep" in out
    for grid in ("4x3", "6x6", "10x10"):
        assert f"\n{grid:>8} " in out, out
    assert "to convergence" in out and "sweeps only*" in out
    # How P is stored, the scaling table and the agreement check.
    assert "FactoredTransitions" in out
    assert "us/sweep/1000 states" in out
    assert "V agree (max abs diff < 1e-06) on every grid: yes  [PASS]" in out


def test_plain_value_iteration_matches_vectorised(bench):
    world = robot_in_a_room()
    V_plain, sweeps = bench["plain_value_iteration"](bench["to_dict_mdp"](world), world.n_states,
                                                     gamma=0.99, tol=1e-8)
    result = value_iteration(world, gamma=0.99, tol=1e-8, keep_history=False)
    assert sweeps == result.iterations
    np.testing.assert_allclose(V_plain, result.V, atol=1e-9)


def test_random_layout_is_reproducible(bench):
    layout = bench["random_layout"](12, 15)
    assert layout == bench["random_layout"](12, 15)
    assert len(layout) == 12 and all(len(row) == 15 for row in layout)
    text = "".join(layout)
    assert layout[-1][0] == "S" and layout[0][-1] == "+" and text.count("-") == 1
    assert text.count("#") == round(0.1 * 12 * 15)
