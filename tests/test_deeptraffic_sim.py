"""The DeepTraffic game's rules: safety system, lane changes, learning input, seeding, errors;
and the two engines of ``Simulation.drive`` (numpy, compiled) against each other."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coursekit.course import trained_net
from coursekit.deeptraffic import DeepTrafficConfig, Simulation, compiled, evaluate, from_convnetjs
from coursekit.deeptraffic import sim as sim_module
from coursekit.deeptraffic.config import NAN_POSITION_ERROR, PATCHES
from coursekit.deeptraffic.decisions import DecisionSim
from coursekit.deeptraffic.kernels import EMPTY, FEW_ROADS

FIXTURES = Path(__file__).parent / "fixtures" / "deeptraffic"
NO_ACTION = lambda inputs: np.zeros(len(inputs), dtype=int)


NEEDS_NUMBA = pytest.mark.skipif(bool(compiled.unavailable()),
                                 reason=f"{compiled.unavailable()} (coursekit[fast])")


@pytest.fixture(params=["numpy", pytest.param("compiled", marks=NEEDS_NUMBA)])
def engine(request):
    """Each engine of ``Simulation.drive`` in turn (the game's rules hold in both)."""
    return request.param


def fresh(n_roads=1, seed=0, engine=None, **config):
    sim = Simulation(n_roads, DeepTrafficConfig(**config), engine=engine)
    sim.reset(np.arange(1, n_roads + 1), np.random.default_rng(seed).random((n_roads, 40)))
    return sim


def clear_road(sim):
    """Put every car but the ego far behind, off the map (they come back only much later)."""
    sim.y[:, 1:] = 760.0
    sim.x[:, 1:] = sim.tx[:, 1:] = 4.0
    sim.lane[:, 1:] = 0


def test_settled_cars_never_run_into_each_other_in_the_middle_of_the_road(engine):
    # The safety system stops a car one patch behind another and never lets it drive faster
    # than a car within 4 patches (at the speed that car had this frame: a car braking in a
    # chain can lose a few px), so cars settled in one lane never run into each other by more
    # than a patch. (The original does let cars overlap where it does not look: re-spawned cars
    # are placed without a check, and the safety system reads nothing above the top of the
    # map; such overlaps start at the map's edges, so we look at rows 5..60 only.)
    sim = fresh(40, engine=engine)
    # Placement can put a car right ahead of the ego, overlapping it (the ego's spawn block
    # starts at its own top patch): overlaps present at the start are carried on.
    before = ((np.abs(sim.x[:, :, None] - sim.x[:, None, :]) < 20)
              & (np.abs(sim.y[:, :, None] - sim.y[:, None, :]) < 30))
    upper = np.triu(np.ones((20, 20), dtype=bool), 1)
    new_overlaps = checked = deep = 0
    with np.errstate(all="ignore"):
        for _ in range(1500):
            sim.frame(NO_ACTION)
            y = sim.y
            settled = sim.x == sim.tx
            same = ((sim.lane[:, :, None] == sim.lane[:, None, :])
                    & settled[:, :, None] & settled[:, None, :] & upper)
            middle = (y > 50) & (y < 600)
            pair = same & middle[:, :, None] & middle[:, None, :]
            dy = np.abs(y[:, :, None] - y[:, None, :])
            overlap = pair & (dy < 30)
            new_overlaps += np.count_nonzero(overlap & ~before)
            deep += np.count_nonzero(pair & ~before & (dy < 20))
            checked += np.count_nonzero(pair)
            # Pairs that overlap anywhere, settled or not, may carry that overlap on.
            before = (np.abs(sim.x[:, :, None] - sim.x[:, None, :]) < 20) & (dy < 30)
    assert checked > 10000
    assert deep == 0
    assert new_overlaps <= 1e-5 * checked, (new_overlaps, checked)


def test_safety_system_stops_one_patch_behind_and_follows_within_four(engine):
    sim = fresh(engine=engine)
    clear_road(sim)
    sim.x[0, 5] = sim.tx[0, 5] = 64.0
    sim.lane[0, 5] = 3
    sim.y[0, 5] = sim.y[0, 0] - 100  # a white car 10 patches ahead of the ego, same lane
    sim.a[0, 5] = 1.0
    for _ in range(60):
        sim.frame(NO_ACTION)
        gap = sim.y[0, 0] - sim.y[0, 5]
        rows_ahead = [int(np.floor((sim.y[0, 0] - 10 * d) / 10)) for d in (1, 2, 3, 4)]
        white_rows = range(int(np.floor(sim.y[0, 5] / 10)), int(np.floor(sim.y[0, 5] / 10)) + 4)
        hit = [d for d, row in zip((1, 2, 3, 4), rows_ahead) if row in white_rows]
        if hit:  # c = min(2, 0.5*(d-1), v/a) for the nearest occupied cell d
            v = 2.0 * sim.a[0, 5] if sim.frames_done > 1 else 1.0 * sim.a[0, 5]
            assert sim.c[0, 0] == min(2.0, 0.5 * (hit[0] - 1), v / sim.a[0, 0])
        else:
            assert sim.c[0, 0] == 2.0
        assert gap > 20, "the ego drove into the car ahead"
    # The ego (80 mph) caught up and now follows at the white car's speed, 40 mph.
    assert sim.c[0, 0] * sim.a[0, 0] == pytest.approx(2.0 * sim.a[0, 5])


def test_lane_change_takes_30_frames_and_is_refused_when_blocked(engine):
    sim = fresh(engine=engine)
    clear_road(sim)
    sim.frame(NO_ACTION)
    sim.try_lane_change(np.array([0]), np.array([0]), -1)  # ego, left, free road
    assert sim.lane[0, 0] == 2
    xs = []
    for _ in range(35):
        sim.frame(NO_ACTION)
        xs.append(sim.x[0, 0])
    # 20 px in 30 steps of 20/30 px; float64 rounding leaves it 1e-14 px short after 30
    # frames, and the 31st frame snaps it onto the lane.
    assert abs(xs[28] - 44) > 0.6 and abs(xs[29] - 44) < 1e-9
    assert xs[30] == 44.0 and sim.x[0, 0] == sim.tx[0, 0]
    assert all(b < a for a, b in zip(xs[:29], xs[1:30]))  # noqa: RUF007
    # Now block lane 1 next to the ego with a white car and try again: refused.
    sim.x[0, 7] = sim.tx[0, 7] = 24.0
    sim.lane[0, 7], sim.y[0, 7] = 1, sim.y[0, 0]
    sim.frame(NO_ACTION)
    sim.try_lane_change(np.array([0]), np.array([0]), -1)
    assert sim.lane[0, 0] == 2
    # Off the road counts as blocked: from lane 0 nobody turns left.
    sim.lane[0, 0], sim.x[0, 0], sim.tx[0, 0] = 0, 4.0, 4.0
    sim.frame(NO_ACTION)
    sim.try_lane_change(np.array([0]), np.array([0]), -1)
    assert sim.lane[0, 0] == 0


def test_lane_change_is_refused_while_between_lanes(engine):
    sim = fresh(engine=engine)
    clear_road(sim)
    sim.frame(NO_ACTION)
    sim.try_lane_change(np.array([0]), np.array([0]), 1)
    sim.frame(NO_ACTION)  # now 20/30 px on the way to lane 4
    sim.try_lane_change(np.array([0]), np.array([0]), 1)
    assert sim.lane[0, 0] == 4


def test_learning_input_layout_and_scaling(engine):
    # lanes_side 1, patches_ahead 10, patches_behind 2: 3 x 12 values, row-major from the
    # farthest patch ahead; empty 1.0, a car's speed / 100, off the road 0.
    sim = fresh(lanes_side=1, patches_ahead=10, patches_behind=2, engine=engine)
    clear_road(sim)
    sim.frame(NO_ACTION)
    sim.x[0, 0] = sim.tx[0, 0] = 4.0  # the ego in lane 0: lane offset -1 is off the road
    sim.lane[0, 0] = 0
    sim.x[0, 9] = sim.tx[0, 9] = 24.0  # a white car in lane 1, 6 patches ahead
    sim.lane[0, 9] = 1
    sim.y[0, 9] = np.floor(sim.y[0, 0] / 10) * 10 - 60
    sim.frame(NO_ACTION)
    sim.y[0, 9] = np.floor(sim.y[0, 0] / 10) * 10 - 60  # pin it to whole patches
    sim.frame(NO_ACTION)
    inputs, _ = sim.ego_decision_inputs()
    grid = inputs.reshape(12, 3)  # (h + A, g + L)
    assert (grid[:, 0] == 0).all()  # off the road
    top = int(np.floor(sim.y[0, 0] / 10))
    white_rows = [int(np.floor((sim.y[0, 9] + dy) / 10)) - top + 10 for dy in (0, 10, 20, 30)]
    assert white_rows == [4, 5, 6, 7]
    assert np.allclose(grid[white_rows, 2], sim.c[0, 9] * sim.a[0, 9] / 100, rtol=0, atol=0.021)
    assert (grid[white_rows, 2] < 0.05).all()
    others = np.delete(np.arange(12), white_rows)
    assert (grid[others, 2] == 1.0).all()
    # The ego's own cells (rows 10, 11: its top and the patch below) hold its speed / 100.
    assert grid[10, 1] == pytest.approx(sim.c[0, 0] * sim.a[0, 0] / 100)
    assert (grid[:10, 1] == 1.0).all()


def test_same_seed_same_trajectory_and_independent_of_batch_size(engine):
    a, b = fresh(3, seed=4, engine=engine), fresh(3, seed=4, engine=engine)
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    for _ in range(300):
        a.frame(lambda x: rng_a.integers(0, 5, len(x)))
        b.frame(lambda x: rng_b.integers(0, 5, len(x)))
    assert np.array_equal(a.y, b.y) and np.array_equal(a.a, b.a)
    # A road's trajectory does not depend on the other roads simulated with it.
    draws = np.random.default_rng(4).random((3, 40))
    alone = Simulation(1, engine=engine)
    alone.reset([2], draws[1:2])
    together = Simulation(3, engine=engine)
    together.reset([1, 2, 3], draws)
    for _ in range(600):
        alone.frame(lambda x: np.full(len(x), 3))
        together.frame(lambda x: np.full(len(x), 3))
    assert np.array_equal(alone.y[0], together.y[1]) and alone.v[0] == together.v[1]


def test_stamps_of_overlapping_cars_keep_the_later_car(engine):
    sim = fresh(engine=engine)
    clear_road(sim)
    for car in (4, 11):  # two cars on top of each other in lane 2
        sim.x[0, car] = sim.tx[0, car] = 44.0
        sim.lane[0, car], sim.y[0, car] = 2, 300.0
    sim.frame(NO_ACTION)
    pr, pc = sim.map.pad_rows, sim.map.pad_cols
    row = int(np.floor(sim.y[0, 4] / 10)) + 1
    assert sim.map.codes[0, pr + row, pc + 2] == 11
    assert sim.map.codes[0, pr + 5, pc + 5] == EMPTY


@pytest.mark.parametrize("kwargs, message", [
    ({"patches_ahead": -1}, "patches_ahead"),
    ({"other_agents": 10}, "other_agents"),
    ({"lanes_side": 1.5}, "lanes_side"),
    ({"patches_ahead": 0, "patches_behind": 0}, "at least 1"),
])
def test_bad_configuration_raises_a_clear_error(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        DeepTrafficConfig(**kwargs)


def test_bad_policies_and_actions_raise_clear_errors():
    with pytest.raises(ValueError, match="actions must be 0..4"):
        evaluate(lambda x: np.full(len(x), 5), runs=1, frames=2)
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        evaluate(lambda x: np.zeros((len(x), 2), dtype=int), runs=1, frames=2)
    with pytest.raises(ValueError, match="integer"):
        evaluate(7, runs=1, frames=2)
    with pytest.raises(ValueError, match="mode"):
        evaluate(0, runs=1, frames=2, mode="quick")
    with pytest.raises(ValueError, match="runs"):
        evaluate(0, runs=0)
    ds = DecisionSim(2, frames=60)
    ds.reset([1, 2])
    with pytest.raises(ValueError, match="actions must be 0..4"):
        ds.step(np.array([[0], [-1]]))
    with pytest.raises(ValueError, match=r"shape \(n_roads, n_agents\)"):
        ds.step(np.zeros((3, 1), dtype=int))


def test_decision_api_rewards_and_speeds_are_the_games():
    ds = DecisionSim(2, DeepTrafficConfig(other_agents=2), frames=100)
    obs = ds.reset([5, 6], draw_seed=1)
    assert obs.shape == (2, 3, 30)
    obs, reward, speeds, done = ds.step(np.array([[1, 0, 2], [3, 4, 0]]))
    assert speeds.shape == (2, 3, 30) and not done
    # The reward is (sum of c*a over the 30 frames - 60) / 20, i.e. 0.075 * mean mph - 3:
    # the ego and agent 1 drive free at 80 and 68 mph.
    assert reward[0, 0] == 3.0 and reward[0, 1] == pytest.approx(0.075 * 68 - 3)
    assert np.allclose(speeds[0, 0], 80.0)
    steps = 1
    while not done:
        obs, reward, speeds, done = ds.step(np.zeros((2, 3), dtype=int))
        steps += 1
    assert steps == 4 and speeds.shape[2] == 10  # 100 frames: 30 + 30 + 30 + 10


def test_no_action_with_other_agents_is_the_original_game():
    # With "no action" nothing differs from the original's multi-agent game: the extra red
    # cars keep 68 mph gas, and the run score averages the red cars.
    res = evaluate(0, runs=2, frames=300, other_agents=3)
    sim = Simulation(1, DeepTrafficConfig(other_agents=3))
    assert sim.n_red == 4
    assert res.per_run_scores.shape == (2,) and (res.per_run_scores > 20).all()


def _convnetjs_forward(net, x):
    """ConvNetJS's forward pass, transcribed loop by loop (independent of policy.py)."""
    acts = list(x)
    for layer in net["layers"][1:]:
        kind = layer["layer_type"]
        if kind == "fc":
            out = []
            for i, f in enumerate(layer["filters"]):
                a = 0.0
                for d in range(len(acts)):
                    a += acts[d] * f["w"][str(d)]
                a += layer["biases"]["w"][str(i)]
                out.append(a)
            acts = out
        elif kind == "relu":
            acts = [0.0 if v < 0 else v for v in acts]
    return acts


def test_convnetjs_network_gives_the_originals_outputs():
    path = trained_net("default")
    raw = json.loads(path.read_text())
    net = from_convnetjs(path)
    inputs = np.random.default_rng(0).choice([0.0, 1.0, 0.016, 0.023, 0.032, 0.04], (64, 30))
    values = net.values(inputs)
    for row, v in zip(inputs, values):
        assert list(v) == _convnetjs_forward(raw, row)  # bit for bit
    assert list(net(inputs)) == [int(np.argmax(_convnetjs_forward(raw, r))) for r in inputs]
    with pytest.raises(ValueError, match="30 inputs"):
        evaluate(path, runs=1, frames=2, patches_ahead=5)


def in_lockstep(sim_a, sim_b, frames):
    """Run two simulations frame by frame with the same random actions; yield after each."""
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    with np.errstate(all="ignore"):
        for frame in range(frames):
            sim_a.frame(lambda x: rng_a.integers(0, 5, len(x)))
            sim_b.frame(lambda x: rng_b.integers(0, 5, len(x)))
            yield frame


@pytest.mark.parametrize("n_roads", [3, 30])  # below and above kernels.FEW_ROADS
def test_fast_stamping_equals_the_originals_sample_by_sample_stamps(n_roads):
    # _stamp_rows (few roads: one division per car, 8 cells) and _stamp_tops (many roads: top
    # cells and a running maximum) must build the same map as _stamp_samples (the original's
    # 7 x 2 samples per car), frame after frame.
    assert (n_roads < FEW_ROADS) == (n_roads == 3)
    fast, general = fresh(n_roads, seed=3, engine="numpy"), fresh(n_roads, seed=3, engine="numpy")
    general.map.general_stamps = True
    for _ in in_lockstep(fast, general, frames=800):
        assert np.array_equal(fast.map.codes, general.map.codes)
        assert np.array_equal(fast.y, general.y) and np.array_equal(fast.c, general.c)


def test_many_road_stamps_by_lane_equal_the_column_formulas():
    # On many roads a car at x == tx is stamped in its lane's column without the column
    # formulas (RoadMaps._stamp_tops); stamping every car by the formulas (no lane given) must
    # give the same maps and safety factors, frame after frame, cars changing lanes included.
    by_lane, by_formula = fresh(30, seed=3, engine="numpy"), fresh(30, seed=3, engine="numpy")
    stamp = by_formula.map.stamp
    by_formula.map.stamp = lambda x, y, speed, lane=None, tx=None: stamp(x, y, speed)
    changing = 0
    for _ in in_lockstep(by_lane, by_formula, frames=600):
        assert np.array_equal(by_lane.map.codes, by_formula.map.codes)
        assert np.array_equal(by_lane.c, by_formula.c) and np.array_equal(by_lane.y, by_formula.y)
        changing += int(np.sum(by_lane.x != by_lane.tx))
    assert changing > 100  # the shortcut's other branch (cars between lanes) was exercised


@pytest.mark.parametrize("n_roads", [1, 30])
def test_a_car_on_a_row_boundary_is_stamped_by_the_original_formulas(n_roads):
    # With y/10 a whole number the shifted samples may floor either way: stamp falls back to
    # the sample-by-sample stamps (on one road instead of _stamp_rows, on many instead of
    # _stamp_tops), whose safety cells, (d, road, car), are read by the original's formulas.
    sim = fresh(n_roads)
    clear_road(sim)
    sim.frame(NO_ACTION)
    sim.x[0, 4] = sim.tx[0, 4] = 44.0
    sim.lane[0, 4], sim.y[0, 4] = 2, 300.0  # rows 30..33 exactly
    cells = sim.map.stamp(sim.x, sim.y, sim.speed, sim.lane, sim.tx)
    assert cells.shape == (4, n_roads, 20)
    pr, pc = sim.map.pad_rows, sim.map.pad_cols
    column = sim.map.codes[0, pr:pr + PATCHES, pc + 2]
    assert list(np.flatnonzero(column == 4)) == [30, 31, 32, 33]


def test_a_lane_change_of_two_lanes_is_refused():
    sim = fresh()
    sim.frame(NO_ACTION)
    with pytest.raises(ValueError, match=r"direction must be -1 \(left\) or \+1 \(right\)"):
        sim.try_lane_change(np.array([0]), np.array([1]), np.array([2]))


def test_lane_change_requests_car_by_car_and_in_numpy_agree(monkeypatch):
    """``try_lane_change`` checks up to FEW_REQUESTS requests car by car in Python and more with
    numpy: both ways give the same lanes, frame after frame (a random policy asks for many)."""
    def run(few_requests):
        monkeypatch.setattr(sim_module, "FEW_REQUESTS", few_requests)
        sim = fresh(40, seed=3, engine="numpy", other_agents=4)
        rng = np.random.default_rng(0)
        lanes = []
        with np.errstate(divide="ignore", invalid="ignore"):
            for _ in range(150):
                sim.frame(lambda inputs: rng.integers(0, 5, len(inputs)))
                sim.try_lane_change(np.arange(40), np.full(40, 7), rng.choice([-1, 1], 40))
                lanes.append(sim.lane.copy())
        return np.array(lanes), sim.x.copy()

    (python_lanes, python_x), (numpy_lanes, numpy_x) = run(10**9), run(0)
    assert (python_lanes == numpy_lanes).all() and (python_x == numpy_x).all()
    assert (np.diff(python_lanes, axis=0) != 0).sum() > 100  # many changes were started


# -- The two engines of Simulation.drive ---------------------------------------------------------

STATE = ("x", "y", "lane", "tx", "a", "c", "speed", "v", "scroll", "speed_sums", "score_sum",
         "passed")


def assert_same_state(sim_a, sim_b, where):
    """Every state array and the map equal byte for byte (so a -0.0 or a NaN counts too)."""
    for name in STATE:
        a, b = getattr(sim_a, name), getattr(sim_b, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (where, name)
    assert sim_a.map.codes.tobytes() == sim_b.map.codes.tobytes(), (where, "map codes")
    assert sim_a.map.values.tobytes() == sim_b.map.values.tobytes(), (where, "map values")


def test_the_compiled_engine_is_installed_where_the_suite_runs():
    # The suite installs coursekit[dev], which brings numba (coursekit[fast]); without it the
    # tests below would test one engine against itself.
    assert not compiled.unavailable(), f"{compiled.unavailable()}: pip install 'coursekit[fast]'"
    assert sim_module.default_engine() in ("compiled", "numpy")


@NEEDS_NUMBA
@pytest.mark.parametrize("n_roads, config", [
    (1, {}), (3, {"other_agents": 3, "lanes_side": 2, "patches_ahead": 5, "patches_behind": 4}),
    (40, {}), (40, {"other_agents": 9, "lanes_side": 3, "patches_ahead": 30,
                    "patches_behind": 10}),
    (300, {"other_agents": 1}),
], ids=["1-road", "3-roads-agents", "40-roads", "40-roads-widest", "300-roads"])
def test_the_engines_give_the_same_game_bit_for_bit(n_roads, config):
    # Random actions (lane changes, gas up and down) and the count of passed cars; every state
    # array, the map and the learning inputs after every frame.
    frames = 1500 if n_roads < 300 else 300
    sims = [fresh(n_roads, seed=7, engine=e, **config) for e in ("numpy", "compiled")]
    for sim in sims:
        sim.track_passed = True
    for frame in in_lockstep(*sims, frames=frames):
        assert_same_state(*sims, frame)
        if frame % 7 == 0:
            for car in range(sims[0].n_red):
                assert np.array_equal(sims[0].learning_inputs(car), sims[1].learning_inputs(car),
                                      equal_nan=True), (frame, car)
    changing = sims[0].x != sims[0].tx
    assert sims[0].passed.any() and sims[0].lane.std() > 0, "the game was not exercised"
    assert changing.any() or n_roads == 1


@NEEDS_NUMBA
@pytest.mark.parametrize("n_roads", [3, 30])
def test_the_engines_agree_where_the_game_divides_by_zero_and_rows_are_whole(n_roads):
    # The red cars' gas walks down to 0 and below (a policy that mostly brakes, from a gas of
    # 0.1: the safety system's v/a with a = 0, a hair above or below, -0.0 speeds, the NaN
    # error), and cars are put where their move ends on a whole row or within ROW_MARGIN of
    # one (the stamps and safety cells by the original's formulas).
    config = {"other_agents": 3}
    sims = [fresh(n_roads, seed=11, engine=e, **config) for e in ("numpy", "compiled")]
    picks = [np.random.default_rng(2) for _ in sims]
    moves = [np.random.default_rng(3) for _ in sims]
    for sim in sims:
        sim.a[:, :sim.n_red] = 0.1
    errors, zero_gas = [], 0
    with np.errstate(all="ignore"):
        for frame in range(1200):
            for sim, pick, move in zip(sims, picks, moves):
                for _ in range(3):  # land cars on row k (+ a hair) after this frame's move
                    road, car = int(move.integers(n_roads)), int(move.integers(1, 20))
                    eps = (0.0, 1e-8, -1e-8, 5e-15, -5e-15, 3e-8)[int(move.integers(6))]
                    sim.y[road, car] = (10.0 * int(move.integers(-7, 77)) + eps
                                        + (sim.speed[road, car] - sim.scroll[road, 0]))
                try:
                    sim.frame(lambda x, p=pick: p.choice(5, len(x), p=[.1, .15, .55, .1, .1]))
                except FloatingPointError as exc:
                    errors.append((frame, str(exc)))
            assert_same_state(*sims, frame)
            zero_gas += int((sims[0].a[:, :sims[0].n_red] <= 0).sum())
            if len(errors) == 2 * len(sims):  # (two errors each: the game is over)
                break
    assert zero_gas > 0, "no red car's gas reached 0"
    assert errors[::2] == errors[1::2]  # the same errors at the same frames


@NEEDS_NUMBA
def test_the_engines_agree_on_views_and_replaced_arrays():
    # Someone may set a state array to a view or another array: both engines read it as it is.
    sims = [fresh(30, seed=2, engine=e) for e in ("numpy", "compiled")]
    for sim in sims:
        sim.frame(NO_ACTION)
        wide = np.zeros((30, 40))
        wide[:, ::2] = sim.y
        sim.y = wide[:, ::2]  # a strided view
        sim.c = np.asfortranarray(sim.c)  # not C-contiguous
        sim.a = sim.a.copy()
        sim.a[:, 0] = 1.3
    for frame in in_lockstep(*sims, frames=200):
        assert_same_state(*sims, frame)


def test_compiled_minimum_is_numpys():
    # The compiled safety system takes numpy's minimum: a NaN if either is one, and on a tie of
    # 0.0 and -0.0 the second (bit for bit: the safety factor's sign of zero).
    values = [0.0, -0.0, 1.0, -1.0, np.inf, np.nan, 5e-324]
    for p in values:
        for q in values:
            expected = np.minimum(np.float64(p), np.float64(q))
            got = np.float64(compiled._minimum.py_func(p, q) if hasattr(compiled._minimum, "py_func")
                             else compiled._minimum(p, q))
            assert got.tobytes() == expected.tobytes() or (np.isnan(got) and np.isnan(expected)), (p, q)


@NEEDS_NUMBA
def test_the_compiled_entry_points_are_keyed_on_the_rules(monkeypatch):
    # numba caches machine code with the constants in it and checks only compiled.py: the
    # entry points' cache key holds a digest of every constant, which changes with any of them.
    key = compiled._rules_key()
    for name in ("LATERAL_STEP", "ROW_MARGIN", "SPAWN_TOP", "LANE_CHANGE_STATE", "EGO_Y"):
        with monkeypatch.context() as patch:
            patch.setattr(compiled, name, getattr(compiled, name) + 1)
            assert compiled._rules_key() != key, name
    assert compiled._rules_key() == key


@NEEDS_NUMBA
def test_the_compiled_engine_starts_in_threads_and_where_nothing_is_writable(tmp_path):
    # Four threads driving their first frames at once compile once (under a lock), here with
    # the package folder and the home read-only, so that numba has nowhere to cache and
    # compiles anyway (one compile: the test's cost).
    script = tmp_path / "threads.py"
    script.write_text(
        "import threading, numpy as np\n"
        "from coursekit.deeptraffic.sim import Simulation\n"
        "errors = []\n"
        "def run():\n"
        "    try:\n"
        "        sim = Simulation(4, engine='compiled')\n"
        "        sim.reset(np.arange(1, 5), np.random.default_rng(0).random((4, 40)))\n"
        "        sim.run(lambda x: np.zeros(len(x), dtype=int), 40)\n"
        "    except Exception as exc:\n"
        "        errors.append(repr(exc))\n"
        "threads = [threading.Thread(target=run) for _ in range(4)]\n"
        "[t.start() for t in threads]; [t.join() for t in threads]\n"
        "print('errors', errors)\n")
    env = {k: v for k, v in os.environ.items() if k != "COURSEKIT_DEEPTRAFFIC_ENGINE"}
    command = [sys.executable, str(script)]
    if shutil.which("bwrap") is not None:  # (without it: threads only, numba's cache as it is)
        command = ["bwrap", "--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc",
                   "--setenv", "HOME", "/nonexistent", "--unsetenv", "NUMBA_CACHE_DIR"] + command
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600,
                          check=False)
    assert done.stdout.strip() == "errors []", done.stdout + done.stderr[-2000:]


@NEEDS_NUMBA
@pytest.mark.parametrize("advance", ["frame", "run"])
def test_the_engines_stop_with_the_same_error_when_a_position_becomes_nan(advance):
    # The ego's gas at exactly 0 behind a stopped car: its safety factor is 0/0 = NaN, and
    # in the next frame its position. (run: inside a stretch of frames nobody decides in.)
    sims = [fresh(engine=e) for e in ("numpy", "compiled")]
    for sim in sims:
        clear_road(sim)
        sim.frame(NO_ACTION)
        sim.x[0, 5] = sim.tx[0, 5] = 64.0
        sim.lane[0, 5], sim.y[0, 5] = 3, sim.y[0, 0] - 25  # 2 patches ahead, same lane
        sim.speed[0, 5] = 0.0  # stopped (the value its stamp holds this frame)
        sim.a[0, 0] = 0.0
        with np.errstate(invalid="ignore"), \
                pytest.raises(FloatingPointError, match="position became NaN"):
            if advance == "run":
                sim.run(NO_ACTION, 10)
            else:
                sim.frame(NO_ACTION)
                assert np.isnan(sim.c[0, 0])
                sim.frame(NO_ACTION)
        assert sim.frames_done == 2  # the frame that failed is not counted
    assert NAN_POSITION_ERROR.startswith("a car's position became NaN")
    assert_same_state(*sims, "after the error")


def test_choosing_an_engine(monkeypatch):
    with pytest.raises(ValueError, match="engine must be one of numpy, compiled, got 'gpu'"):
        Simulation(2, engine="gpu")
    monkeypatch.setenv("COURSEKIT_DEEPTRAFFIC_ENGINE", "numpy")
    assert Simulation(2).engine == "numpy"
    monkeypatch.setenv("COURSEKIT_DEEPTRAFFIC_ENGINE", "fastest")
    with pytest.raises(ValueError, match="COURSEKIT_DEEPTRAFFIC_ENGINE must be one of"):
        Simulation(2)
    monkeypatch.delenv("COURSEKIT_DEEPTRAFFIC_ENGINE")
    monkeypatch.setattr(compiled, "unavailable", lambda: "numba is not installed")  # as without
    assert Simulation(2).engine == "numpy"
    with pytest.raises(ValueError, match=r"needs numba \(numba is not installed\): "
                                         r"pip install 'coursekit\[fast\]'"):
        Simulation(2, engine="compiled")
    sim = Simulation(2, engine="numpy")
    with pytest.raises(ValueError, match="engine must be one of numpy, compiled, got 'Compiled'"):
        sim.engine = "Compiled"


@NEEDS_NUMBA
@pytest.mark.parametrize("n_roads", [1, 7, 300])
def test_the_engines_place_the_cars_alike(n_roads):
    # The placement's quirks (a missing entry deletes the last one) over many seeds, some
    # negative, on one road (compiled: one loop per road) and on many (numpy: across roads).
    for seed in range(3):
        seeds = np.random.default_rng(seed).integers(-10**9, 10**9, n_roads)
        draws = np.random.default_rng(seed).random((n_roads, 40))
        sims = [Simulation(n_roads, engine=e) for e in ("numpy", "compiled")]
        for sim in sims:
            sim.reset(seeds, draws)
        for name in ("x", "y", "lane", "tx", "a", "u", "v"):
            a, b = getattr(sims[0], name), getattr(sims[1], name)
            assert a.tobytes() == b.tobytes(), (seed, name)


@pytest.mark.parametrize("other_agents", [0, 4])
def test_run_is_frame_after_frame(engine, other_agents):
    # Simulation.run(policy, n) is n calls of frame(policy); on the compiled engine the frames
    # in which nobody decides run in one call (with other agents deciding on frames 3i, fewer).
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    stepped, run = (fresh(20, seed=5, engine=engine, other_agents=other_agents)
                    for _ in range(2))
    with np.errstate(all="ignore"):
        for chunk in (1, 7, 29, 30, 31, 100, 203):
            for _ in range(chunk):
                stepped.frame(lambda x: rng_a.integers(0, 5, len(x)))
            run.run(lambda x: rng_b.integers(0, 5, len(x)), chunk)
            assert run.frames_done == stepped.frames_done
            assert_same_state(stepped, run, chunk)
    assert np.array_equal(stepped.run_scores(), run.run_scores())

