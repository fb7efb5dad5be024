"""Training settings from a file, for ``coursekit deeptraffic train --config FILE``: a JSON
dict of settings, or Python written like the course page's code (``lanes_side = 1``,
``layer_defs = [...]``, ...), with a clear message for the page's camelCase names.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
import types
from pathlib import Path

from coursekit.deeptraffic.brain import TrainingConfig

__all__ = ["config_from_file"]


def config_from_file(path) -> TrainingConfig:
    """A training config from a file: ``.json`` (a dict of settings) or ``.py``.

    A ``.py`` file either assigns ``config = TrainingConfig(...)`` (or ``default_config(...)``)
    or, like the course page's code, assigns the settings as variables (``lanes_side = 1``,
    ``temporal_window = 3``, ``layer_defs = [...]``, ...); unset settings keep their defaults.
    The file runs as Python: use it for your own configs, never for someone else's.
    """
    import json
    import runpy

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such config file: {path}")
    if path.suffix == ".json":
        try:
            return TrainingConfig.from_dict(json.loads(path.read_text()))
        except (json.JSONDecodeError, TypeError, ValueError) as exc:
            raise ValueError(f"{path.name}: {exc}") from None
    if path.suffix != ".py":
        raise ValueError(f"a config file is .py or .json, got {path.name}")
    names = runpy.run_path(str(path))
    if isinstance(names.get("config"), TrainingConfig):
        return names["config"]
    if "config" in names:
        raise TypeError(f"{path.name}: `config` must be a TrainingConfig (from "
                        f"coursekit.deeptraffic import default_config), got "
                        f"{type(names['config']).__name__}")
    fields = sorted(f.name for f in dataclasses.fields(TrainingConfig))
    settings = {k: v for k, v in names.items() if k in fields}
    unknown = [k for k, v in names.items() if k not in fields and not k.startswith("_")
               and not callable(v) and not isinstance(v, types.ModuleType)]
    if unknown:
        hints = []
        for name in unknown:
            snake = re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()
            close = [snake] if snake in fields else difflib.get_close_matches(name, fields, 1)
            hints.append(f"{name}" + (f" (did you mean {close[0]}?)" if close else ""))
        raise ValueError(f"{path.name} sets unknown setting(s): {', '.join(hints)}. The course "
                         "page's camelCase names are snake_case here, and tdtrainer_options / "
                         "opt.* become settings of their own (learning_rate, gamma, ...); "
                         f"the settings are {', '.join(fields)}")
    if not settings:
        raise ValueError(f"{path.name} sets no training settings: assign `config = "
                         f"default_config(...)` or settings such as `lanes_side = 1`")
    return TrainingConfig(**settings)
