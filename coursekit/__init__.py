"""coursekit: reinforcement learning from tabular MDPs to deep RL for self-driving.

Importing it registers every environment with Gymnasium (``coursekit.envs``), so
``gymnasium.make("coursekit/DeepTraffic-v0")`` works after a bare ``import coursekit``.
"""

__version__ = "0.1.0"

from coursekit.envs import register_envs as _register_envs

_register_envs()
