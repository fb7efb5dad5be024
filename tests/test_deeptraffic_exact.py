"""Exact mode: coursekit.deeptraffic reproduces the original DeepTraffic evaluation run for run.

The fixtures (tests/fixtures/deeptraffic/, copied from the reference data) hold the per-run
scores of the original game for the constant policies 0 (no action), 2 (decelerate) and 3 (try
a lane change left), evaluated with doEvalRun(500, 2000, true) on a freshly loaded game. The
runs form a chain, so run k is only right if runs 1..k-1 were. The tests check the first
PREFIX_RUNS runs of each fixture exactly (the three chains advance together, one road each);
benchmarks/bench_deeptraffic.py checks all 500. Exact mode runs on the plain-Python engine
(exact.py) for a few policies and on numpy's Simulation for many; the last tests check that the
two engines agree bit for bit.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from coursekit.deeptraffic import (
    DeepTrafficConfig,
    evaluate,
    evaluate_many,
    exact,
    rng,
    score_of_runs,
)
from coursekit.deeptraffic.evaluate import _PYTHON_CHAINS, loaded_game_v_state
from coursekit.deeptraffic.exact import ExactRoad
from coursekit.deeptraffic.sim import ENGINES, Simulation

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


# -- The plain-Python engine of exact mode (exact.py) against numpy's Simulation ------------------

def _input_policy(inputs):
    """A deterministic policy that depends on every input value (so inputs must agree too)."""
    h = (inputs * np.arange(1, inputs.shape[1] + 1)).sum(axis=1) * 1000
    return (np.floor(h) % 5).astype(int)


@pytest.mark.parametrize("config", [
    DeepTrafficConfig(),
    DeepTrafficConfig(other_agents=3, lanes_side=2, patches_ahead=5, patches_behind=4),
    DeepTrafficConfig(lanes_side=0, patches_ahead=1),
], ids=["default", "other-agents", "narrow"])
@pytest.mark.parametrize("engine", ENGINES)  # Simulation's numpy and compiled engines
def test_python_engine_equals_simulation_frame_by_frame(config, engine):
    for seed in (1, 2):
        draws = np.random.default_rng(seed).random(40)
        sim = Simulation(1, config, engine=engine)
        sim.reset([seed], draws[None])
        road = ExactRoad(config)
        road.reset(seed, draws)
        with np.errstate(all="ignore"):
            for frame in range(1500):
                sim.frame(_input_policy)
                road.frame(_input_policy)
                for name in ("x", "y", "a", "c", "lane", "speed"):
                    ours, numpy_sim = np.array(getattr(road, name)), getattr(sim, name)[0]
                    assert np.array_equal(ours, numpy_sim), (seed, frame, name)
                assert road.v == sim.v[0] and road.score_sum == sim.score_sum[0], (seed, frame)
        assert road.run_score() == sim.run_scores()[0]


def test_exact_mode_gives_the_same_chains_on_either_engine(monkeypatch):
    # With the compiled engine every chain runs on Simulation (one road each); without it one
    # policy alone runs on the plain-Python engine, and more than _PYTHON_CHAINS on numpy's
    # Simulation. The chains are the same.
    policies = [0, 1, 2, 3, 4]
    assert len(policies) > _PYTHON_CHAINS
    together = evaluate_many(policies, runs=3, frames=500, mode="exact")
    monkeypatch.setenv("COURSEKIT_DEEPTRAFFIC_ENGINE", "numpy")
    on_numpy = evaluate_many(policies, runs=3, frames=500, mode="exact")
    for policy, result, numpy_result in zip(policies, together, on_numpy):
        alone = evaluate(policy, runs=3, frames=500, mode="exact")  # (exact.py)
        assert list(alone.per_run_scores) == list(result.per_run_scores), policy
        assert list(numpy_result.per_run_scores) == list(result.per_run_scores), policy


def test_python_engine_divides_by_zero_as_ieee_arithmetic():
    assert exact._divide(1.0, 0.0) == math.inf and exact._divide(-1.0, 0.0) == -math.inf
    assert exact._divide(1.0, -0.0) == -math.inf and math.isnan(exact._divide(0.0, 0.0))
    # A NaN from 0/0 spreads through the minimum, as in the original's Math.min.
    assert math.isnan(exact._safety_factor((0.0, 100.0, 1.0, 100.0), 0.0))
    assert exact._safety_factor((100.0, 1.0, float("nan"), 100.0), 0.0) == 0.5


def test_big_blocks_of_draws_are_exact():
    # rng.next_states folds the remainder for big arrays; it must equal plain modular powers.
    states = np.random.default_rng(0).integers(1, rng.MODULUS, 200)
    got = rng.next_states(states, 30)
    assert got.size >= 1024  # (the folding branch)
    expected = [[int(s) * pow(rng.MULTIPLIER, k, rng.MODULUS) % rng.MODULUS
                 for k in range(1, 31)] for s in states]
    assert got.tolist() == expected


def test_draw_table_is_the_stream_across_blocks():
    # exact.py draws v from a DrawTable: its states are the stream's, also past a block's end,
    # and first_above finds the same draws as a plain scan.
    start, threshold = 12345, int(0.9 * rng.MODULUS)
    table = rng.DrawTable(start, threshold)
    block = rng.DrawTable.BLOCK
    around = list(range(5)) + list(range(block - 5, block + 5)) + [2 * block + 7]
    for n in around:
        assert table.state(n) == start * pow(rng.MULTIPLIER, n + 1, rng.MODULUS) % rng.MODULUS
    assert table.after(0) == start and table.after(block) == table.state(block - 1)
    scan = [n for n in range(block - 300, block + 300) if table.state(n) > threshold]
    found, n = [], block - 300
    while (n := table.first_above(n)) < block + 300:
        found.append(n)
        n += 1
    assert found == scan and len(scan) > 20
