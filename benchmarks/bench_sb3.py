"""Stable-Baselines3 PPO on 64 DeepTraffic roads: through ``coursekit.sb3.SB3VecEnv`` over
``DeepTrafficVectorEnv`` (all roads in one numpy simulation) against SB3's own ``DummyVecEnv``
over 64 single ``DeepTrafficEnv``.

    .venv/bin/python benchmarks/bench_sb3.py [--roads 64] [--steps 4096]

Both runs learn the same number of steps with the same PPO settings in one process, one torch
thread (the ratio is what to read on a shared machine); steps/s counts env steps (decisions)
per second of wall-clock time and of CPU time, PPO's updates included.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

import coursekit  # noqa: F401  (registers the envs)
from coursekit.sb3 import make_sb3_vec_env


def steps_per_second(venv, steps: int) -> tuple[float, float]:
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=512, n_epochs=4, seed=0,
                device="cpu")
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(steps)
    done = model.num_timesteps  # whole rollouts: at least n_steps x n_envs, maybe more than asked
    return done / (time.perf_counter() - wall), done / (time.process_time() - cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--roads", type=int, default=64)
    parser.add_argument("--steps", type=int, default=4096, help="env steps each run learns")
    args = parser.parse_args()
    torch.set_num_threads(1)
    adapter = steps_per_second(make_sb3_vec_env("coursekit/DeepTraffic-v0", args.roads),
                               args.steps)
    dummy = steps_per_second(
        DummyVecEnv([lambda: gym.make("coursekit/DeepTraffic-v0")] * args.roads), args.steps)
    load = os.getloadavg()[0]
    print(f"SB3 PPO on {args.roads} DeepTraffic roads, {args.steps} steps (load {load:.1f}): "
          f"SB3VecEnv(DeepTrafficVectorEnv) {adapter[0]:,.0f} steps/s ({adapter[1]:,.0f} per "
          f"CPU s), DummyVecEnv({args.roads} x DeepTrafficEnv) {dummy[0]:,.0f} steps/s "
          f"({dummy[1]:,.0f} per CPU s): {adapter[0] / dummy[0]:.1f}x wall, "
          f"{adapter[1] / dummy[1]:.1f}x CPU")


if __name__ == "__main__":
    main()
