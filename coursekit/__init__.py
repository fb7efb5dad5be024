"""coursekit: reinforcement learning from tabular MDPs to deep RL for self-driving.

Importing it registers every environment with Gymnasium (``coursekit.envs``), so
``gymnasium.make("coursekit/DeepTraffic-v0")`` works after a bare ``import coursekit``.
"""

__version__ = "0.1.0"

import sys as _sys

# jsonschema (under nbformat: the notebook tools, the grader, its sandbox) imports
# rfc3987_syntax, when installed (JupyterLab brings it), to check "iri" strings: compiling its
# grammar takes about 2 s of CPU in every process that reads a notebook, for a format no
# notebook uses. Without it, jsonschema leaves that one format unchecked.
_sys.modules.setdefault("rfc3987_syntax", None)  # (None: "import rfc3987_syntax" fails)

from coursekit.envs import register_envs as _register_envs

_register_envs()
