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
    import matplotlib.pyplot as plt

    if axes is None:
        fig, axes = plt.subplots(1, 3, figsize=(11, 2.8), constrained_layout=True)
    else:
        fig = axes[0].figure
    x = np.asarray(record["decisions"])
    axes[0].plot(x, record["mph"], color="tab:red")
    axes[0].set(xlabel="decisions", ylabel="mph (ego, while training)",
                title="speed while learning")
    axes[1].plot(x, record["epsilon"], color="tab:blue")
    axes[1].set(xlabel="decisions", ylabel="epsilon", title="exploration", ylim=(-0.02, 1.02))
    axes[2].plot(x, record["loss"], color="tab:gray")
    axes[2].set(xlabel="decisions", ylabel="TD loss per experience", title="loss")
    if np.nanmax(np.asarray(record["loss"], dtype=float), initial=0) > 0:
        axes[2].set_yscale("log")
    return fig
