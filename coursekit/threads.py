"""``torch_threads``: run torch on a few threads inside a block.

Small networks are fastest on one thread, and several processes training or evaluating at once
(a leaderboard's workers, a test suite on two workers) then do not fight over the cores.
"""

from __future__ import annotations

import contextlib

import torch

__all__ = ["torch_threads"]


@contextlib.contextmanager
def torch_threads(n: int = 1):
    """Use ``n`` torch threads inside the block, then restore the previous number."""
    before = torch.get_num_threads()
    if before == n:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
