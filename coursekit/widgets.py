"""Interactive widgets for the lecture notebooks, each with a static fallback picture.

* :func:`policy_explorer`: sliders for the step reward, the noise and the discount that redraw
  the optimal policy and values of a grid world (:func:`optimal_policy_figure`).
* :func:`sweep_player`: a slider and a play button over the sweeps of value iteration, showing
  the values and the greedy policy after k sweeps (:func:`sweep_figure`).

Both return an ipywidgets widget, live in Jupyter. Where no widget frontend runs (a notebook
executed by nbconvert, nbclient or nbval, or viewed on GitHub or nbviewer) the same output shows
a static PNG of the widget's current settings instead: the widget's display data carries that
PNG next to the widget view, and every frontend shows the richest form it can render.
"""

from __future__ import annotations

import base64
import io

import ipywidgets as widgets
import matplotlib.pyplot as plt
from IPython.display import Image, display

from coursekit.mdp import NotConvergingError, q_values, value_iteration
from coursekit.plots import plot_convergence, plot_gridworld

__all__ = ["optimal_policy_figure", "policy_explorer", "sweep_figure", "sweep_player"]


class LiveFigure(widgets.VBox):
    """Controls above an Output widget that shows ``draw(**values of the controls)``.

    ``draw`` returns a matplotlib Figure; it is redrawn whenever a control changes. Each
    drawing is rendered once, to a PNG that the Output shows and that also stands in for the
    whole widget where no widget frontend runs.
    """

    def __init__(self, draw, controls: dict, header=None):
        self.draw, self.controls, self.png = draw, controls, b""
        output = widgets.interactive_output(self._show, controls)  # draws once right away
        super().__init__([header or widgets.VBox(list(controls.values())), output])

    def _show(self, **values):
        fig = self.draw(**values)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
        plt.close(fig)
        self.png = buffer.getvalue()
        display(Image(self.png))

    def _repr_mimebundle_(self, **kwargs):
        bundle = super()._repr_mimebundle_(**kwargs)
        bundle["image/png"] = base64.b64encode(self.png).decode("ascii")
        return bundle


def _slider(description, low, high, step, value, fmt):
    return widgets.FloatSlider(value=value, min=low, max=high, step=step, readout_format=fmt,
                               description=description, continuous_update=False,
                               style={"description_width": "8em"},
                               layout={"width": "32em"})


# ----------------------------------------------------------------------------------------------
# Optimal policy for a step reward, a noise and a discount
# ----------------------------------------------------------------------------------------------
def optimal_policy_figure(world_factory, step_reward=-0.04, noise=0.2, gamma=1.0):
    """The optimal values and policy of ``world_factory(step_reward=..., noise=...)``.

    When they are infinite (gamma = 1 with a positive step reward) the figure says so instead.
    """
    world = world_factory(step_reward=step_reward, noise=noise)
    _, ax = plt.subplots(figsize=(6, 4.8), layout="constrained")
    title = f"step reward r = {step_reward:+.2f}, noise = {noise:.2f}, γ = {gamma:.3f}"
    try:
        result = value_iteration(world, gamma=gamma, keep_history=False)
    except NotConvergingError:
        plot_gridworld(world, ax=ax, title=title)
        ax.text(0.5, 0.5, "No finite values: with γ = 1 and r > 0 the robot\n"
                "collects reward forever by never leaving.\nLower γ below 1.",
                transform=ax.transAxes, ha="center", va="center", fontsize=12, color="darkred",
                bbox={"facecolor": "white", "edgecolor": "darkred", "boxstyle": "round"})
        return ax.figure
    plot_gridworld(world, result.V, result.policy, ax=ax, title=title)
    return ax.figure


def policy_explorer(world_factory, step_reward=-0.04, noise=0.2, gamma=1.0):
    """Sliders for step reward (-2 .. 0.1), noise (0 .. 0.5) and discount (0.5 .. 1) that
    redraw :func:`optimal_policy_figure` of ``world_factory``."""
    controls = {
        "step_reward": _slider("step reward r", -2.0, 0.1, 0.01, step_reward, ".2f"),
        "noise": _slider("noise", 0.0, 0.5, 0.05, noise, ".2f"),
        "gamma": _slider("discount γ", 0.5, 1.0, 0.001, gamma, ".3f"),
    }
    return LiveFigure(lambda **values: optimal_policy_figure(world_factory, **values), controls)


# ----------------------------------------------------------------------------------------------
# Value iteration, sweep by sweep
# ----------------------------------------------------------------------------------------------
def sweep_figure(world, history, k, gamma=1.0, states=None, labels=None):
    """Values and greedy policy after ``k`` sweeps (left) and the convergence plot (right).

    ``history`` is ``value_iteration(world, gamma).history``. Where several actions tie for the
    best, all of them are drawn (after 0 sweeps every action ties).
    """
    Q = q_values(world, history[k], gamma)
    best = Q >= Q.max(axis=1, keepdims=True) - 1e-9
    fig, (grid_ax, curve_ax) = plt.subplots(1, 2, figsize=(12, 4.6), width_ratios=[1, 1.2],
                                            layout="constrained")
    plot_gridworld(world, history[k], best / best.sum(axis=1, keepdims=True), ax=grid_ax,
                   title=f"after k = {k} sweeps: V_k and its greedy policy")
    _, change_ax = plot_convergence(history, states=states, labels=labels, ax=curve_ax)
    change_ax.legend(handles=curve_ax.get_lines() + change_ax.get_lines(), fontsize="small",
                     loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=6)  # below the axes
    curve_ax.axvline(k, color="tab:red", linewidth=2, alpha=0.6)
    curve_ax.set_title(f"value iteration, γ = {gamma:g} (red line: sweep k)")
    return fig


def sweep_player(world, gamma=1.0, states=None, labels=None):
    """A slider (and play button) over k = 0 .. iterations of ``value_iteration(world, gamma)``,
    drawing :func:`sweep_figure`. ``states`` and ``labels`` choose the curves on the right."""
    history = value_iteration(world, gamma=gamma).history
    k = widgets.IntSlider(value=0, min=0, max=len(history) - 1, description="sweeps k",
                          continuous_update=False)
    play = widgets.Play(value=0, min=0, max=len(history) - 1, interval=1000)  # 1 sweep/second
    widgets.jslink((play, "value"), (k, "value"))
    return LiveFigure(lambda k: sweep_figure(world, history, k, gamma, states, labels),
                      {"k": k}, header=widgets.HBox([play, k]))
