"""Kept for the lab and lecture notebooks students already have (``from coursekit.plots import
plot_gridworld``): the grid-world pictures live in :mod:`coursekit.gridworld_plots`."""

from coursekit.gridworld_plots import *  # noqa: F403
from coursekit.gridworld_plots import __all__  # noqa: F401
