"""Learning curves: a training record drawn as panels side by side, one curve each.

Every learner of the package keeps its learning curve in a *record*: a dict of lists of
numbers (the step or decision counts, and per point the loss, the reward, epsilon, ...). Its
``plot_record`` says which lists to draw and how to label them; :func:`plot_curves` draws
them, the same way for all of them (DeepTraffic's ``deeptraffic.curves.plot_record``, the
driving learners' ``driving.agents.plot_record``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["plot_curves"]


def plot_curves(x, curves, axes=None, figsize=None, title_size=None):
    """Learning curves side by side against the same ``x``, one panel each; returns the axes.

    x: the horizontal axis's values (a record's step counts). curves: one ``(y, settings)``
    per panel: y the values (x is cut to their length: a curve recorded for fewer points than
    x has its first ones), settings the panel's ``Axes.set`` keywords (title, xlabel, ylabel,
    ylim, yscale, ...) and optionally ``color``, the line's. axes: the Axes to draw into (one
    per curve); by default a new figure, one row of ``figsize`` inches (3.2 x 2.6 a panel).
    title_size: the titles' font size (matplotlib's default if None).
    """
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, len(curves), figsize=figsize or (3.2 * len(curves), 2.6),
                               layout="constrained", squeeze=False)
        axes = axes[0]
    x = np.asarray(x)
    for ax, (y, settings) in zip(np.atleast_1d(axes), curves):
        settings = dict(settings)
        ax.plot(x[:len(y)], y, color=settings.pop("color", None))
        title = settings.pop("title", "")
        ax.set(**settings)
        ax.set_title(title, **({} if title_size is None else {"fontsize": title_size}))
    return axes
