"""Exact mode: coursekit.deeptraffic reproduces the original DeepTraffic evaluation run for run.

The fixtures (tests/fixtures/deeptraffic/, copied from the reference data) hold the per-run
scores of the original game for the constant policies 0 (no action), 2 (decelerate) and 3 (try
a lane change left), evaluated with doEvalRun(500, 2000, true) on a freshly loaded game. The
runs form a chain, so run k is only right if runs 1..k-1 were. The tests check the first
PREFIX_RUNS runs of each fixture exactly (the three chains advance together, one road each);
benchmarks/bench_deeptraffic.py checks all 500.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from coursekit.deeptraffic import evaluate, evaluate_many, rng, score_of_runs
from coursekit.deeptraffic.evaluate import loaded_game_v_state
from coursekit.deeptraffic.sim import Simulation

FIXTURES = Path(__file__).parent / "fixtures" / "deeptraffic"
POLICIES = {"a0_other0.json": 0, "a2_other0.json": 2, "a3_other0.json": 3}
PREFIX_RUNS = 40


def load(name):
    return json.loads((FIXTURES / name).read_text())


@pytest.fixture(scope="module")
def prefix_results():
    return evaluate_many(list(POLICIES.values()), runs=PREFIX_RUNS, mode="exact")


@pytest.mark.parametrize("index, name", list(enumerate(POLICIES)))
def test_first_runs_equal_the_original_run_for_run(prefix_results, index, name):
    expected = np.array(load(name)["per_run_scores"][:PREFIX_RUNS])
    got = prefix_results[index].per_run_scores
    mismatches = [(r + 1, g, e) for r, (g, e) in enumerate(zip(got, expected)) if g != e]
    assert not mismatches, f"{name}: runs (run, ours, original) differ: {mismatches[:5]}"


def test_evaluate_single_policy_equals_the_chain_of_evaluate_many(prefix_results):
    # One policy alone (one road) gives the same chain as three policies side by side.
    alone = evaluate(2, runs=5, mode="exact")
    assert list(alone.per_run_scores) == list(prefix_results[1].per_run_scores[:5])


@pytest.mark.parametrize("name", list(POLICIES))
def test_score_is_the_middle_element_as_the_original_selects_it(name):
    data = load(name)
    assert score_of_runs(data["per_run_scores"]) == data["score"]
    assert np.mean(data["per_run_scores"]) == pytest.approx(data["mean"], abs=1e-9)


def test_score_sorts_as_text_like_the_original():
    # JavaScript's default sort compares strings: "9.5" sorts after "10.25" and "100".
    assert score_of_runs([9.5, 10.25, 100.0]) == 100.0  # sorted as text: 10.25, 100, 9.5
    assert score_of_runs([50.0, 49.99, 50.01]) == 50.0


def test_park_miller_matches_the_published_check_value():
    # Park & Miller (1988): from seed 1, the 10000th state is 1043618065.
    gen = rng.ParkMiller(1)
    for _ in range(10000):
        gen.random()
    assert gen.state == 1043618065
    assert int(rng.advance(np.int64(1), 10000)) == 1043618065
    states = rng.next_states(np.array([1], dtype=np.int64), 3)[0]
    assert list(states) == [16807, 282475249, 1622650073]


def test_park_miller_seeding_follows_the_original():
    assert rng.seed_state(5) == 5
    assert rng.seed_state(0) == 2147483646  # g <= 0 -> g += 2**31 - 2
    assert rng.seed_state(2147483647) == 2147483646
    assert rng.seed_state(-5) == 2147483641  # JavaScript's % keeps the sign: -5 + 2**31 - 2
    with pytest.raises(TypeError, match="integer"):
        rng.seed_state(1.5)


def test_loaded_game_is_40_draws_into_the_stream_seeded_with_1():
    gen = rng.ParkMiller(1)
    gen.uniforms(40)
    assert loaded_game_v_state() == gen.state


def _original_placement(seed):
    """The original placement, written as plain list operations (independent of sim.py)."""
    free = list(range(490))

    def remove(entry):
        if entry in free:
            free.remove(entry)
        else:  # indexOf returns -1 and splice(-1, 1) deletes the last element
            free.pop()

    def remove_block(patch, lane):
        for g in range(-4, 12):
            p = patch + g
            remove(7 * p + lane if 0 <= p < 70 else -1)

    u = rng.ParkMiller(seed)
    remove_block(56, 3)  # the ego: lane 3, patch floor(525/10 + 4)
    cars = []
    for _ in range(19):
        k = free[int(np.floor(len(free) * u.random()))]
        patch, lane = k // 7, k % 7
        remove_block(patch, lane)
        cars.append((20 * lane + 4, float(np.floor(patch / 70 * 700)), lane))
    return cars


def test_placement_equals_the_original_list_algorithm():
    seeds = np.arange(1, 41)
    sim = Simulation(len(seeds))
    sim.reset(seeds, np.full((len(seeds), 40), 0.5))
    for road, seed in enumerate(seeds):
        expected = _original_placement(int(seed))
        got = [(sim.x[road, i], sim.y[road, i], sim.lane[road, i]) for i in range(1, 20)]
        assert got == expected, f"seed {seed}"
    assert (sim.x[:, 0] == 64).all() and (sim.y[:, 0] == 525).all() and (sim.a[:, 0] == 2).all()


def test_spawn_rows_are_one_pixel_high_for_seven_patches():
    rows = np.floor(np.arange(70) / 70 * 700)
    off = np.nonzero(rows != 10 * np.arange(70))[0]
    assert list(off) == [9, 18, 19, 36, 38, 47, 49]
    assert (rows[off] == 10 * off - 1).all()


def test_white_car_speeds_come_from_the_constructor_draws():
    draws = np.random.default_rng(3).random((2, 40))
    sim = Simulation(2)
    sim.reset([1, 2], draws)
    assert np.array_equal(sim.a[:, 1:], 1 + 0.7 * (0.5 * draws[:, 3::2]))
    assert (sim.a[:, 1:] >= 1).all() and (sim.a[:, 1:] < 1.35).all()
