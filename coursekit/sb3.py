"""Stable-Baselines3 on coursekit's fast vector envs: ``SB3VecEnv`` (needs ``coursekit[sb3]``).

SB3 does not take Gymnasium's ``VectorEnv``: it has its own ``VecEnv`` API, in which
``reset()`` returns only the observations, ``step`` returns ``(obs, rewards, dones, infos)``
with one info dict per sub-env, and a sub-env whose episode ended has already been reset: its
last observation is in ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``
says whether the episode was cut by a time limit rather than ended. That is Gymnasium's
same-step autoreset (``AutoresetMode.SAME_STEP``, the last observation in
``info["final_obs"]``), which ``DeepTrafficVectorEnv`` and ``VectorDrivingEnv`` offer; this
module only translates the layout, so all 64 roads or cars still step in one numpy call::

    from stable_baselines3 import PPO
    from coursekit.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("coursekit/DeepTraffic-v0", num_envs=64)
    PPO("MlpPolicy", venv, n_steps=64).learn(20_000)

The single envs need no adapter: ``PPO("CnnPolicy", gymnasium.make("coursekit/DrivingImage-v0"))``
(SB3 moves the image's channel axis first by itself). ``benchmarks/bench_sb3.py`` measures PPO
through this adapter against SB3's ``DummyVecEnv`` over single envs.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as exc:  # an optional dependency
    raise ImportError("coursekit.sb3 needs Stable-Baselines3: pip install 'coursekit[sb3]'") \
        from exc

__all__ = ["SB3VecEnv", "make_sb3_vec_env"]


def make_sb3_vec_env(env_id: str, num_envs: int = 64, **kwargs) -> SB3VecEnv:
    """``gymnasium.make_vec(env_id, num_envs, **kwargs)`` in same-step autoreset mode, as an
    SB3 ``VecEnv``: the env's own vector env where it has one (DeepTraffic, driving), else
    Gymnasium's ``SyncVectorEnv``."""
    if gym.spec(env_id).vector_entry_point is not None:
        env = gym.make_vec(env_id, num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    else:
        env = gym.make_vec(env_id, num_envs, vectorization_mode="sync",
                           vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kwargs)
    return SB3VecEnv(env)


class SB3VecEnv(VecEnv):
    """A Gymnasium ``VectorEnv`` in same-step autoreset mode as a Stable-Baselines3 ``VecEnv``.

    ``env.reset`` gets the seed SB3 gives the first sub-env (``VecEnv.seed(s)``; the vector
    env seeds its sub-envs from it). Attributes and methods (``get_attr``, ``env_method``) are
    the vector env's, the same for every index.
    """

    def __init__(self, env: gym.vector.VectorEnv):
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"SB3VecEnv needs a vector env in same-step autoreset mode "
                             f"(autoreset_mode=AutoresetMode.SAME_STEP), got {mode!r}")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions = None

    def reset(self):
        options = self._options[0] or None
        obs, info = self.env.reset(seed=self._seeds[0], options=options)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._info_dicts(info)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        dones = np.logical_or(terminated, truncated)
        infos = self._info_dicts(info)
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def _info_dicts(self, info: dict) -> list[dict]:
        """Gymnasium's dict of arrays (``info[k][i]``, valid where ``info["_k"][i]``) as SB3's
        list of dicts (``infos[i][k]``)."""
        infos = [{} for _ in range(self.num_envs)]
        for key, values in info.items():
            if key.startswith("_") or key in ("final_obs", "final_info"):
                continue
            if not (isinstance(values, np.ndarray) and len(values) == self.num_envs):
                continue  # not one value per sub-env
            mask = info.get("_" + key, np.ones(self.num_envs, dtype=bool))
            for i in np.flatnonzero(mask):
                infos[i][key] = values[i]
        return infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]
