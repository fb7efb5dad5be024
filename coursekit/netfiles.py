"""A trained network's file: plain data in torch's zip format, written atomically, read as
data only.

A DeepTraffic ``Agent`` (``Agent.save`` / ``load_agent``) and a driving ``Policy``
(``Policy.save`` / ``load_policy``) are saved as a dict of plain data: the config as numbers
and strings, the weights as tensors, the training record as lists of numbers. Such a file may
come from anyone (a student's submission, a download), so reading it is careful:

* its size is checked against a cap before anything is read (an absurd file is refused
  before it can fill the memory);
* it is read with ``torch.load(weights_only=True)``, which refuses anything but plain data: a
  pickled object could run code when it is loaded, so a file is refused, never run;
* what it holds is then checked by the caller, like any data (``agent_from_data``,
  ``policy_from_data``).

Writing goes to a temporary file beside the target, renamed over it: a reader never sees half
a file, and an interrupted save leaves the previous file as it was.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

__all__ = ["load_data", "save_data"]


def save_data(data: dict, path) -> Path:
    """Write ``data`` (plain data and tensors) to ``path`` with ``torch.save``, atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        torch.save(data, tmp)
        os.replace(tmp, path)
    except BaseException:
        # A failed save (a full disk, an object torch cannot write, Ctrl-C) leaves the file
        # that was there untouched, and no half-written temporary file beside it.
        tmp.unlink(missing_ok=True)
        raise
    return path


def load_data(path: Path, max_bytes: int, what: str, refused, error=ValueError):
    """The plain data in the file ``path``, read with ``torch.load(weights_only=True)``.

    A file larger than ``max_bytes`` raises ``error`` naming its size and the cap (``what``:
    the kind of file, as in "a policy file"); one that torch refuses or cannot read raises
    ``error(refused(exc))``: the caller says what the file should have been.
    """
    size = path.stat().st_size
    if size > max_bytes:
        raise error(f"{path}: {size} bytes; {what} is at most {max_bytes} bytes")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - pickled code or a broken file: refused
        raise error(refused(exc)) from None
