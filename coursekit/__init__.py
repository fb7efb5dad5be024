"""coursekit: reinforcement learning from tabular MDPs to deep RL for self-driving."""

__version__ = "0.1.0"
