"""DeepTraffic's learning curves: a training record drawn (:func:`plot_record`), and redrawn
in place in a notebook while ``train(..., live=True)`` runs (:class:`LearningCurve`).

A record is what ``train`` keeps in ``agent.record``: per point, the decisions so far, the
mean reward and mph while training, epsilon and the TD loss.
"""

from __future__ import annotations

import io

import numpy as np

__all__ = ["LearningCurve", "plot_record"]


class LearningCurve:
    """A learning curve redrawn in place in a notebook: mph and reward, epsilon, loss."""

    def __init__(self):
        from IPython.display import display

        self.handle = display(display_id=True)

    def update(self, record) -> None:
        import matplotlib.pyplot as plt
        from IPython.display import Image

        fig = plot_record(record)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=80)
        plt.close(fig)
        self.handle.update(Image(buffer.getvalue()))


def plot_record(record, axes=None):
    """Plot a training record (mph with its reward, epsilon and loss against decisions)."""
    from coursekit.learning_curves import plot_curves

    loss = record["loss"]
    log = np.nanmax(np.asarray(loss, dtype=float), initial=0) > 0  # (all zeros: no log axis)
    axes = plot_curves(record["decisions"], [
        (record["mph"], {"color": "tab:red", "xlabel": "decisions",
                         "ylabel": "mph (ego, while training)", "title": "speed while learning"}),
        (record["epsilon"], {"color": "tab:blue", "xlabel": "decisions", "ylabel": "epsilon",
                             "title": "exploration", "ylim": (-0.02, 1.02)}),
        (loss, {"color": "tab:gray", "xlabel": "decisions", "ylabel": "TD loss per experience",
                "title": "loss", **({"yscale": "log"} if log else {})}),
    ], axes=axes, figsize=(11, 2.8))
    return np.atleast_1d(axes)[0].figure
