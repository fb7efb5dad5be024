"""coursekit.driving: tracks, the car, the camera, the expert, the Gymnasium envs."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from coursekit.driving import (
    Camera,
    DrivingEnv,
    DrivingSim,
    ExpertDriver,
    Track,
    VectorDrivingEnv,
    evaluate,
    expert_steering,
    heldout_tracks,
    make_track,
    named_track,
    training_tracks,
)
from coursekit.driving.ground import GROUND


def test_expert_completes_every_heldout_track_and_the_named_ones():
    tracks = heldout_tracks(8) + [named_track(n) for n in ("oval", "figure8", "hairpins")]
    m = evaluate("expert", tracks, max_laps=1)
    assert not m.off_road.any()
    assert np.all(m.laps >= 1)
    assert np.all(m.mean_abs_offset < 0.3)
    assert np.all(m.steering_smoothness < 0.05)


def test_hard_steering_leaves_the_road_and_terminates():
    for u in (1.0, -1.0):
        env = DrivingEnv("state", track="oval", start="line", seed=0)
        env.reset()
        for step in range(200):
            _, _, terminated, truncated, info = env.step(np.array([u], np.float32))
            if terminated:
                break
        assert terminated and not truncated and step < 60
        assert abs(info["lateral"]) > 3.5 and "metrics" in info
        assert info["metrics"]["off_road"] == 1.0


def test_truncation_after_the_step_and_lap_limits():
    env = DrivingEnv("state", track="oval", start="line", max_steps=50)
    env.reset(seed=0)
    for _ in range(50):
        *_, terminated, truncated, _ = env.step(expert_steering(env))
    assert truncated and not terminated
    sim = DrivingSim(["oval"], max_laps=0.5, max_steps=10_000)
    sim.reset(start="line")
    while not sim.done[0]:
        _, _, truncated = sim.step(expert_steering(sim))
    assert truncated[0] and 0.5 <= sim.distance[0] / named_track("oval").length < 0.52


def test_reward_is_progress_along_the_centre_line():
    sim = DrivingSim(["oval"], max_steps=100)
    sim.reset(start="line")
    total = 0.0
    for _ in range(100):
        reward, _, _ = sim.step(expert_steering(sim))
        total += reward[0]
    assert total == pytest.approx(sim.distance[0])
    assert 0.45 * 100 < total <= 0.5 * 100 + 1e-9  # 10 m/s * 0.05 s a step, nearly straight


def test_camera_sees_the_road_where_it_is():
    sim = DrivingSim(["oval"])
    sim.reset(start="line")  # centred on the start of the straight, heading along it
    img = Camera().observe(sim)[0]
    assert img.shape == (32, 64) and img.dtype == np.uint8
    road = img >= GROUND["road"]  # asphalt and markings are brighter than grass
    sky = img == GROUND["sky"]
    seen = road & ~sky
    # Symmetric left-right, up to the texel grid (0.25 m): each row's road edges agree within a
    # pixel, and fewer than 1% of the pixels differ from the mirror image.
    assert np.mean(seen != seen[:, ::-1]) < 0.01
    for row in seen[Camera().first_ground_row:]:
        cols = np.flatnonzero(row)
        assert abs(cols.min() - (63 - cols.max())) <= 1
    assert road[-1].all()  # 2 m ahead the road fills the picture
    far = road[Camera().first_ground_row + 2]  # 20 m ahead: road in the middle, grass aside
    assert far[28:36].all() and not far[:10].any() and not far[-10:].any()
    assert sky[0].all()
    # Offset cameras: the left camera sees the road shifted to the right.
    left, centre, right = Camera(offsets=(1.0, 0.0, -1.0)).observe(sim)[0]
    assert np.array_equal(centre, img)
    cols = np.arange(64)
    row = Camera().first_ground_row + 4
    mid = [np.mean(cols[(im >= GROUND["road"])[row]]) for im in (left, centre, right)]
    assert mid[0] > mid[1] > mid[2]


def test_observation_modes_shapes_and_values():
    for mode, shape, dtype in [("camera", (32, 64), np.uint8), ("topdown", (32, 32), np.uint8),
                               ("rays", (11,), np.float32), ("state", (6,), np.float32)]:
        env = DrivingEnv(mode, track="oval", start="line")
        obs, _ = env.reset(seed=0)
        assert obs.shape == shape and obs.dtype == dtype and env.observation_space.contains(obs)
    rays = DrivingEnv("rays", track="oval", start="line").reset()[0]
    assert rays[0] == pytest.approx(3.5, abs=0.3) and rays[-1] == pytest.approx(3.5, abs=0.3)
    assert rays[5] == 30.0  # straight ahead along the straight: clear to the maximum range
    state = DrivingEnv("state", track="oval", start="line").reset()[0]
    assert np.allclose(state[:2], 0.0, atol=1e-6) and np.all(state[3:] == 0.0)  # straight
    big = DrivingEnv("camera", height=64, width=128, track="oval").reset()[0]
    assert big.shape == (64, 128)


def test_same_seed_same_episode():
    def episode(seed):
        env = DrivingEnv("camera", seed=seed, n_tracks=4)
        obs, _ = env.reset()
        driver = ExpertDriver(noise=0.2, swerve_prob=0.05, seed=seed)
        frames = [obs]
        for _ in range(60):
            obs, _, terminated, truncated, _ = env.step(driver(env))
            frames.append(obs)
            if terminated or truncated:
                break
        return np.array(frames), env.sim.distance[0]

    (a, da), (b, db), (c, _) = episode(3), episode(3), episode(4)
    assert np.array_equal(a, b) and da == db
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_env_passes_the_gymnasium_checker():
    check_env(DrivingEnv("camera", n_tracks=2, seed=0, render_mode="rgb_array"))
    check_env(DrivingEnv("state", n_tracks=2, speed_control=True), skip_render_check=True)


def test_bad_input_gives_a_clear_error():
    env = DrivingEnv("state", track="oval")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan]))
    with pytest.raises(ValueError, match="unknown observation mode"):
        DrivingEnv("lidar")
    sim = DrivingSim(["oval"], n_cars=3)
    sim.reset()
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        sim.step(np.zeros(2))
    theta = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    with pytest.raises(ValueError, match="intersects itself"):
        Track(np.column_stack([50 * np.sin(theta), 30 * np.sin(2 * theta)]))  # a real "8"
    with pytest.raises(ValueError, match="too large"):
        Track(named_track("oval").points, width=61.0)  # wider than twice the turn radius
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)  # a dumbbell with a 10 m waist
    dumbbell = np.column_stack([60 * np.cos(t), 25 * np.sin(t) * (0.2 + np.cos(t) ** 2)])
    Track(dumbbell, width=9.0)
    with pytest.raises(ValueError, match="overlap itself"):
        Track(dumbbell, width=12.0)
    with pytest.raises(ValueError, match="unknown track"):
        DrivingEnv(track="monza")
    with pytest.raises(ValueError, match="either track"):
        DrivingEnv(track="oval", tracks="heldout")


def test_tracks_are_reproducible_and_split():
    assert np.array_equal(make_track(5).points, make_track.__wrapped__(5).points)
    train = {t.name for t in training_tracks(16)}
    held = {t.name for t in heldout_tracks(8)}
    assert not train & held and len(train) == 16
    turns = [np.sign(t.turning) for t in training_tracks(16)]
    assert 1.0 in turns and -1.0 in turns  # both directions
    for t in training_tracks(4):
        assert t.min_radius >= 12.0
        i, _, lat = t.project(*t.points[10].T)
        assert i == 10 and abs(lat) < 1e-9


def test_vector_env_steps_many_cars_and_autoresets_next_step():
    env = VectorDrivingEnv(6, observation="camera", seed=1, n_tracks=3)
    obs, _ = env.reset()
    assert obs.shape == (6, 32, 64) and env.observation_space.contains(obs)
    actions = np.zeros((6, 1), np.float32)
    actions[0] = 1.0  # car 0 steers hard left: it will leave the road
    ended = None
    for step in range(80):
        obs, reward, terminated, truncated, _ = env.step(actions)
        assert obs.shape == (6, 32, 64) and reward.shape == (6,)
        if terminated[0]:
            ended = step
            break
    assert ended is not None
    assert env.sim.off_road[0]
    obs, reward, terminated, truncated, _ = env.step(actions)  # next step: car 0 restarts
    assert reward[0] == 0.0 and not terminated[0] and not truncated[0]
    assert env.sim.steps[0] == 0 and not env.sim.done[0]
    assert np.all(env.sim.steps[1:] == ended + 2)
    # the expert labels every car's state, e.g. for DAgger
    assert expert_steering(env).shape == (6,)
    # same seed, same trajectory
    a, b = VectorDrivingEnv(4, "state", seed=7, n_tracks=3), VectorDrivingEnv(4, "state",
                                                                               n_tracks=3)
    oa, _ = a.reset()
    ob, _ = b.reset(seed=7)
    for _ in range(20):
        oa = a.step(expert_steering(a))[0]
        ob = b.step(expert_steering(b))[0]
    assert np.array_equal(oa, ob)
    with pytest.raises(ValueError, match=r"\(4, 1\)"):
        a.step(np.zeros((3, 1)))


def test_gymnasium_registration():
    import gymnasium as gym

    import coursekit.driving.env as module

    module.register()  # idempotent
    env = gym.make("coursekit/Driving-v0", observation="rays", n_tracks=2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (11,)
    assert expert_steering(env).shape == (1,)
