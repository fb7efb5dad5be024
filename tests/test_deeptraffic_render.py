"""Rendering DeepTraffic: overlays, frame images, the animation, the player and the CLI."""

import matplotlib

matplotlib.use("Agg")  # headless: no window, and the player falls back to a static figure

import numpy as np
import pytest

from coursekit.cli import main
from coursekit.course import trained_net
from coursekit.deeptraffic import (
    DeepTrafficConfig,
    Simulation,
    render,
)
from coursekit.deeptraffic.config import LOAD_DRAWS
from coursekit.deeptraffic.env import DeepTrafficEnv

NET = trained_net("default")


def _sim(frames=90, n_roads=1, config=None, policy=0):
    from coursekit.deeptraffic import as_policy

    policy = as_policy(policy)
    sim = Simulation(n_roads, config, track_passed=True)
    sim.reset(np.arange(1, n_roads + 1), np.random.default_rng(0).random((n_roads, LOAD_DRAWS)))
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(frames):
            sim.frame(policy)
    return sim


def _random_policy(seed=0):
    rng = np.random.default_rng(seed)
    return lambda inputs: rng.integers(0, 5, len(inputs))


@pytest.fixture(scope="module")
def sim():
    return _sim()


@pytest.mark.parametrize("overlay", [None, "none", *render.OVERLAYS, "Learning-Input",
                                     "full_map"])
def test_each_overlay_draws(sim, overlay):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    render.draw_road(sim, overlay=overlay, ax=ax)
    assert len(ax.collections) >= 1  # the cars (and the overlay's cells)
    assert ax.get_ylim() == (700.0, 0.0)  # y down, the front of the road at the top
    assert "mph" in ax.get_title() and "passed" in ax.get_title()
    plt.close(fig)


def test_frame_image_shape_and_overlays_differ(sim):
    images = {o: render.frame_image(sim, overlay=o) for o in (None, *render.OVERLAYS)}
    for image in images.values():
        assert image.shape == (640, 192, 3) and image.dtype == np.uint8
    plain = images[None]
    for name in render.OVERLAYS:
        assert np.any(images[name] != plain), name


def test_bad_overlay_names_raise_a_clear_error(sim):
    with pytest.raises(ValueError, match="unknown overlay 'lidar'.*learning input"):
        render.draw_road(sim, overlay="lidar")
    with pytest.raises(ValueError, match="unknown overlay"):
        render.frame_image(sim, overlay="safety")
    with pytest.raises(TypeError, match="overlay must be None or one of"):
        render.check_overlay(3)
    with pytest.raises(ValueError, match="unknown overlay"):
        render.animate(0, frames=2, overlay="map")


def test_the_renderers_map_is_the_simulations_map():
    """What the renderer draws is the simulation's own map, value for value, on every road,
    before the first frame and after (few and many roads: both stamping paths)."""
    for n_roads in (2, 20):
        sim = Simulation(n_roads, DeepTrafficConfig(other_agents=2))
        sim.reset(np.arange(1, n_roads + 1), np.random.default_rng(1).random((n_roads, LOAD_DRAWS)))
        policy = _random_policy()
        with np.errstate(divide="ignore", invalid="ignore"):
            for f in range(120):
                if f % 20 == 0:
                    own = sim.occupancy_map()
                    for road in range(n_roads):
                        assert np.array_equal(render.occupancy_map(sim, road), own[road],
                                              equal_nan=True)
                    # every car on the road is in the map, in the cells the rule gives
                    for road in range(n_roads):
                        car = 7
                        y, x = sim.y[road, car], sim.x[road, car]
                        row, col = int(np.floor((y + 15) // 10)), int(np.floor(x // 20))
                        if 0 <= row < 70:
                            assert own[road, row, col] < 100
                sim.frame(policy)


def test_map_and_safety_cells_agree_with_the_simulation():
    """The map has the simulation's cars in the learning input's cells; the safety cells ahead
    are where the simulation's safety system reads (``RoadMaps.stamp``) and hold a car exactly
    when it slowed the ego (c < 2); a lane change starts exactly when the cells beside are free."""
    import copy
    import dataclasses

    from coursekit.deeptraffic.config import N_CARS
    from coursekit.deeptraffic.kernels import RoadMaps

    config = DeepTrafficConfig(lanes_side=3, patches_ahead=20, patches_behind=10)
    sim = Simulation(4, config, track_passed=True)
    sim.reset(np.arange(1, 5), np.random.default_rng(0).random((4, LOAD_DRAWS)))
    policy, checked, lane_changes = _random_policy(), 0, []
    with np.errstate(divide="ignore", invalid="ignore"):
        for f in range(1, 301):
            sim.frame(policy)
            if f % 15:
                continue
            for road in range(4):
                state = render.snapshot(sim, road)
                grid = render.occupancy_map(state)
                values = state.inputs.reshape(30, 7)
                row0, lane = int(np.floor(np.floor(state.y[0]) / 10)), int(state.lane[0])
                for i, h in enumerate(range(-20, 10)):
                    for j, g in enumerate(range(-3, 4)):
                        r, c = row0 + h, lane + g
                        if 0 <= r < 70 and 0 <= c < 7:
                            assert (values[i, j] >= 1) == (grid[r, c] >= 100), (f, road, r, c)
                        else:
                            assert values[i, j] == 0
                ahead, _ = render.safety_cells(state, grid)
                assert any(b for _, _, b in ahead) == (state.c[0] < 2), (f, road)
                # Every car's cells (the ego's y hardly moves, the others' do), against where
                # the simulation reads: RoadMaps.stamp's safety cells, and its lane-change check
                # run on a copy (a car between lanes cannot start one).
                x, y = sim.x[road:road + 1], sim.y[road:road + 1]
                maps = RoadMaps(1, config)
                cells = maps.stamp(x, y, sim.speed[road:road + 1])
                if cells.ndim == 2:  # the farthest of 4 rows: d = 1..4 are 4 - d rows below it
                    cells = cells + maps.width * np.arange(3, -1, -1)[:, None, None]
                rows, cols = np.divmod(cells[:, 0] - maps.base[0], maps.width)
                started = {}
                for s in (-1, 1):
                    trial = copy.deepcopy(sim)
                    trial.try_lane_change(np.full(N_CARS, road), np.arange(N_CARS), s)
                    started[s] = trial.lane[road] != sim.lane[road]
                for car in range(N_CARS):
                    one = dataclasses.replace(state, x=x[0, car:], y=y[0, car:],
                                              a=sim.a[road, car:])
                    ahead, sides = render.safety_cells(one, grid)
                    assert [(r, c) for r, c, _ in ahead] == list(zip(rows[:, car],
                                                                      cols[:, car])), (f, car)
                    if abs(x[0, car] - (20 * sim.lane[road, car] + 4)) < 0.5:
                        for s in (-1, 1):
                            free = all(ok for _, _, ok in sides[s])
                            assert started[s][car] == free, (f, road, car, s)
                            lane_changes.append(free)
                checked += 1
    assert checked == 80 and 0 < sum(lane_changes) < len(lane_changes)  # both outcomes seen


def test_lane_change_cells_off_the_road_block(sim):
    state = render.snapshot(sim)
    ahead, sides = render.safety_cells(state, render.occupancy_map(state))
    assert len(ahead) == 4 and set(sides) == {-1, 1}
    # f = -3a, -3a + 1, ... while f < 4: 3a + 4 rounded up cells on each side
    assert len(sides[1]) == int(np.ceil(4 + 3 * state.a[0]))
    # An ego on the left edge cannot change lanes to the left: off the road blocks.
    state.x[0], state.lane[0] = 4.0, 0
    _, sides = render.safety_cells(state, render.occupancy_map(state))
    assert not any(free for _, _, free in sides[-1])


def test_multi_road_and_other_agents_draw():
    config = DeepTrafficConfig(lanes_side=2, patches_ahead=6, patches_behind=4, other_agents=3)
    sim = _sim(frames=40, n_roads=2, config=config)
    for overlay in render.OVERLAYS:
        assert render.frame_image(sim, road=1, overlay=overlay).shape == (640, 192, 3)
    with pytest.raises(ValueError, match="road must be in 0..1"):
        render.draw_road(sim, road=2)


def test_frame_zero_draws_before_any_frame():
    sim = Simulation(1, track_passed=False)
    sim.reset([1], np.random.default_rng(0).random((1, LOAD_DRAWS)))
    import matplotlib.pyplot as plt

    for overlay in (None, *render.OVERLAYS):
        ax = render.draw_road(sim, overlay=overlay)
        assert "passed n/a" in ax.get_title()
    plt.close("all")


def test_animation_and_static_player():
    from matplotlib.animation import FuncAnimation
    from matplotlib.figure import Figure

    anim = render.animate(NET, frames=6, overlay="safety system", seed=2, every=2)
    assert isinstance(anim, FuncAnimation)
    html = anim.to_jshtml()
    assert "<img" in html or "img" in html
    fig = render.player(0, frames=4, every=2)  # no notebook kernel here: a static figure
    assert isinstance(fig, Figure)


def test_widget_player_builds():
    widgets = pytest.importorskip("ipywidgets")
    box = render.player(0, frames=4, every=2, overlay="full map", static=False)
    assert isinstance(box, widgets.VBox)
    _play, slider = box.children[0].children
    choose, image = box.children[1], box.children[2]
    first = image.value
    choose.value = "learning input"
    assert image.value != first
    slider.value = 2
    assert len(box.states) == 3 and image.value


def test_widget_player_shows_its_picture_at_natural_size_and_a_static_fallback():
    import base64

    pytest.importorskip("ipywidgets")
    from coursekit.display import png_size

    box = render.player(0, frames=4, every=2, static=False)
    image = box.children[-1]
    assert png_size(image.value) == (192, 640)  # the road picture, one pixel per pixel
    assert image.layout.width == "192px" and image.layout.height == "auto"
    assert box.layout.align_items == "flex-start"  # not stretched to the cell's width
    bundle = box._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle
    assert base64.b64decode(bundle["image/png"]) == image.value  # where no widget runs


def test_env_rgb_array():
    env = DeepTrafficEnv(frames=120, render_mode="rgb_array")
    env.reset(seed=3)
    env.step(1)
    assert env.render().shape == (640, 192, 3)
    env.render_overlay = "learning input"
    assert env.render().shape == (640, 192, 3)
    assert DeepTrafficEnv(frames=60).render() is None
    with pytest.raises(ValueError, match="render_mode"):
        DeepTrafficEnv(render_mode="human")


def test_cli_watch_writes_a_gif(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "drive.gif"
    assert main(["deeptraffic", "watch", str(NET), "--out", str(out), "--frames", "6",
                 "--every", "2", "--overlay", "learning-input", "--seed", "4"]) == 0
    assert out.stat().st_size > 0
    with Image.open(out) as gif:
        assert gif.n_frames >= 3 and gif.size == (192, 640)
    assert "wrote" in capsys.readouterr().out
    out2 = tmp_path / "const.gif"
    assert main(["deeptraffic", "watch", "1", "--out", str(out2), "--frames", "2"]) == 0
    assert out2.stat().st_size > 0


def test_cli_evaluate_prints_a_score(capsys):
    assert main(["deeptraffic", "evaluate", "0", "--runs", "3", "--frames", "60"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("score ") and "mph" in text and "mean" in text and "std" in text
    assert main(["deeptraffic", "evaluate", str(NET), "--runs", "2", "--frames", "60",
                 "--mode", "exact"]) == 0
    assert "exact mode" in capsys.readouterr().out


def test_cli_bad_policy_and_overlay(tmp_path, capsys):
    assert main(["deeptraffic", "evaluate", "7", "--runs", "1", "--frames", "10"]) == 2
    assert "action 0..4" in capsys.readouterr().err
    assert main(["deeptraffic", "evaluate", str(tmp_path / "missing.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["deeptraffic", "watch", "0", "--out", str(tmp_path / "x.gif"),
              "--overlay", "lidar"])
    assert "invalid choice" in capsys.readouterr().err
    # A network whose input does not match the game parameters.
    assert main(["deeptraffic", "watch", str(NET), "--out", str(tmp_path / "y.gif"),
                 "--frames", "2", "--lanes-side", "2"]) == 2
    assert "inputs" in capsys.readouterr().err
