"""Kept for the lecture notebooks students already have (``from coursekit import widgets``,
``widgets.policy_explorer(...)``): the widgets live in :mod:`coursekit.gridworld_widgets`
(grid worlds) and :mod:`coursekit.neural_widgets` (Lecture 0)."""

from coursekit.gridworld_widgets import *  # noqa: F403
from coursekit.gridworld_widgets import __all__ as _gridworld
from coursekit.neural_widgets import *  # noqa: F403
from coursekit.neural_widgets import __all__ as _neural

__all__ = [*_gridworld, *_neural]
