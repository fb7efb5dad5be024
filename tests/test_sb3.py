"""Stable-Baselines3, unmodified, on the coursekit envs: PPO's CnnPolicy on the camera image,
DQN on DeepTraffic, PPO on 64 roads and 4 cars through ``coursekit.sb3.SB3VecEnv``.

A few hundred steps each: these tests show that SB3 takes the envs as they are (spaces,
resets, autoresets, the info layout), not that it learns (issue 14 measured that on the state
observations: DQN on DeepTraffic 65.8 mph, PPO on driving 508 of ~520)."""

import gymnasium as gym
import numpy as np
import pytest

# Not skipped without SB3: make test installs coursekit[dev], which brings coursekit[sb3].
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.vec_env import VecMonitor

import coursekit  # noqa: F401  (registers the envs)
from coursekit.sb3 import SB3VecEnv, make_sb3_vec_env
from coursekit.threads import torch_threads


@pytest.fixture(autouse=True)
def one_torch_thread():
    with torch_threads(1):
        yield


def test_ppo_cnn_policy_takes_the_camera_image_as_it_is():
    env = gym.make("coursekit/DrivingImage-v0", n_tracks=2, max_steps=100)
    model = PPO("CnnPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps == 256
    # SB3 moved the channel axis first by itself and built NatureCNN on 1 x 64 x 128
    assert model.observation_space.shape == (1, 64, 128)
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert env.action_space.contains(action)


def test_dqn_on_deeptraffic():
    env = gym.make("coursekit/DeepTraffic-v0", frames=600)
    model = DQN("MlpPolicy", env, learning_starts=64, batch_size=32, train_freq=4, seed=0,
                device="cpu")
    model.learn(300)
    assert model.num_timesteps == 300 and model.replay_buffer.size() == 300
    # episodes of 600 frames are 20 decisions: 15 of them ended in 300 steps, each stored by
    # SB3 as a done
    dones = model.replay_buffer.dones[:300, 0]
    assert dones.sum() == 15 and model.replay_buffer.observations.shape[-1] == 30


def test_ppo_on_64_deeptraffic_roads_through_the_adapter():
    venv = VecMonitor(make_sb3_vec_env("coursekit/DeepTraffic-v0", num_envs=64, frames=300))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=256, n_epochs=1, seed=0, device="cpu")
    model.learn(64 * 32)
    assert model.num_timesteps == 64 * 32
    # 300 frames are 10 decisions: every road ended 3 times, and SB3 saw every episode
    episodes = list(model.ep_info_buffer)
    assert len(episodes) == 100 and {e["l"] for e in episodes} == {10}  # a full buffer (100)


def test_the_adapter_speaks_sb3s_vecenv_api():
    venv = make_sb3_vec_env("coursekit/Driving-v0", num_envs=4, observation="rays",
                            max_steps=3, n_tracks=2)
    venv.seed(7)
    obs = venv.reset()
    assert obs.shape == (4, 11) and venv.observation_space.shape == (11,)
    for step in range(3):
        obs, rewards, dones, infos = venv.step(np.zeros((4, 1), dtype=np.float32))
    assert dones.all() and rewards.dtype == np.float32 and len(infos) == 4
    for info in infos:  # truncated by max_steps, the last observation kept
        assert info["TimeLimit.truncated"] and info["terminal_observation"].shape == (11,)
    assert not np.array_equal(obs, np.stack([i["terminal_observation"] for i in infos]))
    assert venv.get_attr("num_envs") == [4] * 4
    # PPO on the cars for a few hundred steps
    PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu").learn(256)
    with pytest.raises(ValueError, match="same-step autoreset"):
        SB3VecEnv(gym.make_vec("coursekit/DeepTraffic-v0", num_envs=2))
