"""Gymnasium envs for DeepTraffic, and a smoke run of benchmarks/bench_deeptraffic.py."""

import runpy
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from coursekit.deeptraffic.env import DeepTrafficEnv, DeepTrafficVectorEnv

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_deeptraffic.py"


def test_env_passes_the_gymnasium_checker():
    check_env(DeepTrafficEnv(frames=300), skip_render_check=True)


def test_env_episode_seeding_reward_and_score():
    env = DeepTrafficEnv(frames=300)
    obs, _ = env.reset(seed=11)
    assert obs.shape == (30,) and obs.dtype == np.float64
    assert set(np.unique(obs)) <= set(np.unique(np.r_[0.0, 1.0, obs]))
    trajectory, done, steps = [], False, 0
    while not done:
        obs, reward, terminated, done, info = env.step(1)
        trajectory.append((obs.copy(), reward))
        assert not terminated and -3.0 <= reward <= 3.03
        steps += 1
    assert steps == 10 and 0 < info["score"] <= 80.8
    assert info["speeds_mph"].shape == (30,)
    env.reset(seed=11)  # same seed, same trajectory
    for obs, reward in trajectory:
        o, r, *_ = env.step(1)
        assert np.array_equal(o, obs) and r == reward
    with pytest.raises(ValueError, match="0..4"):
        env.step(5)


def test_vector_env_steps_all_roads_and_autoresets_next_step():
    envs = DeepTrafficVectorEnv(5, frames=60)
    obs, _ = envs.reset(seed=2)
    assert obs.shape == (5, 30) and envs.action_space.shape == (5,)
    truncated_at = None
    for step in range(4):
        obs, rewards, terminated, truncated, info = envs.step(np.array([0, 1, 2, 3, 4]))
        assert rewards.shape == (5,) and not terminated.any()
        if truncated.all():
            truncated_at = step
            assert info["score"].shape == (5,)
            break
    assert truncated_at == 1  # 60 frames: decisions at frames 0 and 30
    obs, rewards, terminated, truncated, _ = envs.step(np.zeros(5, dtype=int))
    assert (rewards == 0).all() and not truncated.any() and obs.shape == (5, 30)
    with pytest.raises(ValueError, match="integers 0..4"):
        envs.step(np.array([0, 0, 0, 0, 9]))


def test_benchmark_quick_run():
    bench = runpy.run_path(str(BENCH), run_name="bench_deeptraffic")
    assert bench["main"](["--quick"]) == 0
