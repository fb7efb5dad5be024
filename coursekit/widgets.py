"""Interactive widgets for the lecture notebooks, each with a static fallback picture.

* :func:`policy_explorer`: sliders for the step reward, the noise and the discount that redraw
  the optimal policy and values of a grid world (:func:`optimal_policy_figure`).
* :func:`sweep_player`: a slider and a play button over the sweeps of value iteration, showing
  the values and the greedy policy after k sweeps (:func:`sweep_figure`).
* :func:`q_learning_player`: a slider and a play button over the episodes of a learning run,
  showing Q after k episodes as four triangles per cell with the greedy arrows, and the return
  of every episode so far (:func:`q_learning_figure`); its static picture is a strip of a few
  episodes (:func:`q_learning_filmstrip`).

* :func:`perceptron_explorer`: sliders for a two-input perceptron's weights and bias over its
  decision line and truth table (:func:`perceptron_figure`).
* :func:`digit_training_player`: a 64-15-10 network learning the 8x8 digits, with sliders for
  its hidden neurons and learning rate and a play button over the epochs: the cost curve and a
  grid of test digits with the network's answers (:func:`digit_training_figure`).
* :class:`PicturePlayer`: play / pause and a slider over pictures rendered on demand, shown at
  their natural size (the DeepTraffic and driving players are built on it).

All return an ipywidgets widget, live in Jupyter. Where no widget frontend runs (a notebook
executed by nbconvert, nbclient or nbval, or viewed on GitHub or nbviewer) the same output shows
a static PNG of the widget's current settings instead: the widget's display data carries that
PNG next to the widget view, and every frontend shows the richest form it can render. A
notebook saved from JupyterLab and reopened without its kernel shows the widgets' last
pictures when JupyterLab saves the widget state (the setting coursekit installs,
``share/jupyter/lab/settings/overrides.d/coursekit.json``), instead of "Error displaying
widget: model not found".
"""

from __future__ import annotations

import base64
import functools
import io

import ipywidgets as widgets
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

from coursekit import neural
from coursekit.mdp import NotConvergingError, q_values, value_iteration
from coursekit.plots import plot_convergence, plot_gridworld, plot_q_values

__all__ = ["PicturePlayer", "digit_training", "digit_training_figure", "digit_training_player",
           "optimal_policy_figure", "perceptron_explorer", "perceptron_figure", "policy_explorer",
           "q_learning_figure", "q_learning_filmstrip", "q_learning_player", "sweep_figure",
           "sweep_player"]


class LiveFigure(widgets.VBox):
    """Controls above an Output widget that shows ``draw(**values of the controls)``.

    ``draw`` returns a matplotlib Figure; it is redrawn whenever a control changes. Each
    drawing is rendered once, to a PNG that the Output shows and that also stands in for the
    whole widget where no widget frontend runs. ``fallback`` (optional) is a function
    returning another Figure to stand in instead, for example several settings side by side.
    """

    def __init__(self, draw, controls: dict, header=None, fallback=None):
        self.draw, self.controls, self.png = draw, controls, b""
        self.fallback_png = _png(fallback()) if fallback is not None else None
        output = widgets.interactive_output(self._show, controls)  # draws once right away
        super().__init__([header or widgets.VBox(list(controls.values())), output])

    def _show(self, **values):
        self.png = _png(self.draw(**values))
        display(Image(self.png))

    def _repr_mimebundle_(self, **kwargs):
        bundle = super()._repr_mimebundle_(**kwargs)
        png = self.fallback_png if self.fallback_png is not None else self.png
        bundle["image/png"] = base64.b64encode(png).decode("ascii")
        return bundle


def png_size(png: bytes) -> tuple[int, int]:
    """(width, height) in pixels of PNG bytes (from its IHDR header)."""
    if png[:8] != b"\x89PNG\r\n\x1a\n" or len(png) < 24:
        raise ValueError("not PNG data")
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


class PicturePlayer(widgets.VBox):
    """A play button and a slider over pictures ``render(k, **values of the controls) -> PNG
    bytes``, k = 0 .. frames - 1, with optional extra ``controls`` (name -> widget, e.g. a
    Dropdown) below them; the play button advances one picture every ``interval`` ms.

    The picture is shown at its natural size, one PNG pixel per CSS pixel (narrower only if
    the cell is narrower than it), never stretched to the cell's width; where no widget
    frontend runs, the current picture stands in for the whole widget.
    """

    def __init__(self, render, frames: int, interval: int, controls: dict | None = None,
                 description: str = "picture"):
        self.render, self.controls = render, dict(controls or {})
        self.play = widgets.Play(value=0, min=0, max=frames - 1, step=1, interval=interval)
        self.slider = widgets.IntSlider(value=0, min=0, max=frames - 1,
                                        description=description)
        widgets.jslink((self.play, "value"), (self.slider, "value"))
        first = self._render()
        width, _ = png_size(first)
        # width in px and height auto: the natural size, scaled down (never up, never out of
        # proportion) by the Image's max-width: 100% in a narrow cell
        self.image = widgets.Image(value=first, format="png",
                                   layout=widgets.Layout(width=f"{width}px", height="auto"))
        for control in (self.slider, *self.controls.values()):
            control.observe(self._refresh, names="value")
        super().__init__([widgets.HBox([self.play, self.slider]), *self.controls.values(),
                          self.image], layout=widgets.Layout(align_items="flex-start"))

    def _render(self) -> bytes:
        return self.render(self.slider.value,
                           **{name: c.value for name, c in self.controls.items()})

    def _refresh(self, _=None):
        self.image.value = self._render()

    def _repr_mimebundle_(self, **kwargs):
        bundle = super()._repr_mimebundle_(**kwargs)
        bundle["image/png"] = base64.b64encode(self.image.value).decode("ascii")
        return bundle


def _png(fig) -> bytes:
    """A Figure as PNG bytes (the figure is closed)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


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


# ----------------------------------------------------------------------------------------------
# Q-learning, episode by episode
# ----------------------------------------------------------------------------------------------
# (dx, dy) of the actions up, right, down, left in plot coordinates (row 0 on top).
_DIRECTIONS = np.array([(0, -1), (1, 0), (0, 1), (-1, 0)])


def _check_snapshots(world, snapshots, returns):
    snapshots = np.asarray(snapshots, dtype=np.float64)
    returns = np.asarray(returns, dtype=np.float64)
    if snapshots.ndim != 3 or snapshots.shape[1:] != (world.n_states, 4):
        raise ValueError(f"snapshots must have shape (episodes + 1, {world.n_states}, 4): "
                         f"snapshots[k] = Q after k episodes; got {snapshots.shape}")
    if returns.shape != (len(snapshots) - 1,):
        raise ValueError(f"returns must have one entry per episode, shape "
                         f"({len(snapshots) - 1},), got {returns.shape}")
    return snapshots, returns


def _draw_greedy_arrows(ax, world, Q):
    """Arrows for the greedy actions of ``Q`` on a :func:`plot_q_values` picture: one centred
    arrow where one action is best; where several tie, one short arrow per tied action from the
    centre (all four before a state has been tried)."""
    for s, (row, col) in enumerate(world.cells):
        if world.terminal[s] or world.layout[row][col] == "C":
            continue
        best = np.flatnonzero(Q[s] >= Q[s].max() - 1e-9)
        single = len(best) == 1
        for action in best:
            dx, dy = _DIRECTIONS[action]
            if single:  # centred, 0.2 cells long: clear of the numbers in the triangles
                x, y, length = col - 0.1 * dx, row - 0.1 * dy, 0.2
            else:
                x, y, length = col + 0.02 * dx, row + 0.02 * dy, 0.1
            ax.arrow(x, y, length * dx, length * dy, width=0.028 if single else 0.018,
                     head_width=0.11 if single else 0.07, head_length=0.08 if single else 0.05,
                     length_includes_head=True, color="black", zorder=3)


def _plot_returns(ax, returns, k, window, v_start, marks=(), ylim=None):
    """Returns of episodes 1..k (dots) and their running mean, on axes sized for all episodes."""
    n = len(returns)
    episodes = np.arange(1, n + 1)
    shown = returns[:k]
    ax.plot(episodes[:k], shown, ".", color="tab:blue", alpha=0.35, markersize=4,
            label="return of each episode")
    if k:
        cumulative = np.cumsum(np.insert(shown, 0, 0.0))
        start = np.maximum(np.arange(1, k + 1) - window, 0)
        running = (cumulative[1:] - cumulative[start]) / (np.arange(1, k + 1) - start)
        ax.plot(episodes[:k], running, color="tab:blue", linewidth=2,
                label=f"mean of the last {window}")
    if v_start is not None:
        ax.axhline(v_start, color="black", linestyle="--", linewidth=1,
                   label=f"V*(start) = {v_start:.3f}")
    for mark in marks:
        ax.axvline(mark, color="tab:red", linewidth=1.5, alpha=0.6)
    if ylim is None:
        low, high = np.nanmin(returns), np.nanmax(returns)
        pad = 0.05 * (high - low) + 1e-9
        ylim = (low - pad, high + pad)
    ax.set_xlim(0, n + 1)
    ax.set_ylim(*ylim)
    ax.set_xlabel("episode")
    ax.set_ylabel("return (sum of rewards)")
    ax.legend(loc="lower right", fontsize="small")


def q_learning_figure(world, snapshots, returns, k, v_start=None, window=10, ylim=None,
                      title=None):
    """Q after ``k`` episodes (left) and the return of every episode so far (right).

    Args:
        world: a :class:`~coursekit.gridworld.GridWorld` with 4 actions.
        snapshots: (episodes + 1, S, 4) array; ``snapshots[k]`` is Q after k episodes
            (``snapshots[0]`` the initial Q).
        returns: (episodes,) array; ``returns[i]`` is the return of episode i + 1.
        k: the episode to show, 0 .. episodes.
        v_start: optional reference line on the returns, e.g. ``V*(start)``.
        window: the running mean of the returns is over this many episodes.
        ylim: optional (low, high) of the returns axis (default: all returns); a few very
            long early episodes can otherwise squash the curve.
        title: optional title of the left panel.

    Left: :func:`~coursekit.plots.plot_q_values` with the greedy actions as arrows (all tied
    actions where several are best). Right: returns of episodes 1..k and their running mean;
    the axes are fixed to all episodes, so stepping k draws the curve as learning proceeds.
    Works for Q tables from any method (Q-learning, SARSA, ...).
    """
    snapshots, returns = _check_snapshots(world, snapshots, returns)
    k = int(k)
    if not 0 <= k < len(snapshots):
        raise ValueError(f"k must be in 0..{len(snapshots) - 1}, got {k}")
    fig, (q_ax, r_ax) = plt.subplots(1, 2, figsize=(12, 4.6), width_ratios=[1, 1.1],
                                     layout="constrained")
    plot_q_values(world, snapshots[k], ax=q_ax,
                  title=title or f"Q after {k} episode{'s' * (k != 1)} (arrows: greedy)")
    _draw_greedy_arrows(q_ax, world, snapshots[k])
    _plot_returns(r_ax, returns, k, window, v_start, ylim=ylim)
    r_ax.set_title(f"episode {k}: return {returns[k - 1]:+.2f}" if k else
                   "no episode yet")
    return fig


def q_learning_filmstrip(world, snapshots, returns, episodes=None, v_start=None, window=10,
                         ylim=None):
    """Q after a few episodes side by side (top) above the returns of all episodes (bottom).

    The static picture of :func:`q_learning_player`. ``episodes`` are the k to show (default:
    0, 1, 10% and 100% of the run); red lines on the returns mark them.
    """
    snapshots, returns = _check_snapshots(world, snapshots, returns)
    n = len(returns)
    if episodes is None:
        episodes = sorted({0, 1, max(1, n // 10), n})
    episodes = [int(k) for k in episodes]
    if any(not 0 <= k <= n for k in episodes):
        raise ValueError(f"episodes must lie in 0..{n}, got {episodes}")
    cols = len(episodes)
    cell = 1.2  # inches: room for the numbers in the triangles next to the arrows
    panel_w, panel_h = cell * world.shape[1] + 0.3, cell * world.shape[0] + 0.4
    fig = plt.figure(figsize=(cols * panel_w, panel_h + 3.2), layout="constrained")
    grid = fig.add_gridspec(2, cols, height_ratios=[panel_h, 3.2])
    for i, k in enumerate(episodes):
        ax = fig.add_subplot(grid[0, i])
        plot_q_values(world, snapshots[k], ax=ax, title=f"after {k} episode{'s' * (k != 1)}")
        _draw_greedy_arrows(ax, world, snapshots[k])
    r_ax = fig.add_subplot(grid[1, :])
    _plot_returns(r_ax, returns, n, window, v_start, marks=[k for k in episodes if k], ylim=ylim)
    r_ax.set_title("return of every episode (red lines: the episodes shown above)")
    return fig


def q_learning_player(world, snapshots, returns, v_start=None, window=10, ylim=None,
                      episodes=None, interval=1000):
    """A slider (and play button) over k = 0 .. episodes, drawing :func:`q_learning_figure`.

    ``snapshots[k]`` is Q after k episodes and ``returns[i]`` the return of episode i + 1, for
    example recorded by a hand-written Q-learning loop. The play button advances one episode
    every ``interval`` milliseconds (drawing one takes a few tenths of a second). Where no
    widget frontend runs, the picture is :func:`q_learning_filmstrip` at ``episodes``.
    """
    snapshots, returns = _check_snapshots(world, snapshots, returns)
    n = len(returns)
    k = widgets.IntSlider(value=0, min=0, max=n, description="episodes k",
                          continuous_update=False, layout={"width": "40em"})
    play = widgets.Play(value=0, min=0, max=n, interval=interval)
    widgets.jslink((play, "value"), (k, "value"))
    return LiveFigure(
        lambda k: q_learning_figure(world, snapshots, returns, k, v_start, window, ylim),
        {"k": k}, header=widgets.HBox([play, k]),
        fallback=lambda: q_learning_filmstrip(world, snapshots, returns, episodes, v_start,
                                              window, ylim))


# ----------------------------------------------------------------------------------------------
# Lecture 0: a perceptron, and a network learning the digits
# ----------------------------------------------------------------------------------------------
_GATES = {(0, 0, 0, 1): "AND", (0, 1, 1, 1): "OR", (1, 1, 1, 0): "NAND", (1, 0, 0, 0): "NOR",
          (0, 1, 1, 0): "XOR", (1, 0, 0, 1): "XNOR"}


def perceptron_figure(w1=-2.0, w2=-2.0, b=3.0):
    """A two-input perceptron: its decision line ``w1 x1 + w2 x2 + b = 0`` over the plane, the
    side where it fires shaded, the four binary inputs coloured by its output (left), and its
    truth table, named when it is a logic gate (right)."""
    fig, (ax, table_ax) = plt.subplots(1, 2, figsize=(8, 3.8), width_ratios=[1.3, 1],
                                       layout="constrained")
    grid = np.linspace(-0.5, 1.5, 201)
    x1, x2 = np.meshgrid(grid, grid)
    fires = neural.perceptron([w1, w2], b, np.stack([x1.ravel(), x2.ravel()], axis=1)).reshape(x1.shape)
    ax.contourf(x1, x2, fires, levels=[-0.5, 0.5, 1.5], colors=["#f6d5d5", "#d5f0d5"])
    if w2 != 0:
        ax.plot(grid, -(w1 * grid + b) / w2, color="k")
    elif w1 != 0:
        ax.axvline(-b / w1, color="k")
    inputs = np.array([(0, 0), (0, 1), (1, 0), (1, 1)])
    outputs = neural.perceptron([w1, w2], b, inputs)
    for (a, c), out in zip(inputs, outputs):
        ax.scatter(a, c, s=160, color="tab:green" if out else "tab:red", edgecolor="k", zorder=3)
        ax.annotate(str(out), (a, c), xytext=(9, 7), textcoords="offset points", fontsize=12)
    ax.set(xlim=(-0.5, 1.5), ylim=(-0.5, 1.5), xlabel="$x_1$", ylabel="$x_2$", aspect="equal",
           title=f"${w1:+.1f}\\,x_1 {w2:+.1f}\\,x_2 {b:+.1f} > 0$: fires (green side)")
    gate = _GATES.get(tuple(int(o) for o in outputs), "")
    rows = [[str(a), str(c), str(o)] for (a, c), o in zip(inputs, outputs)]
    table_ax.axis("off")
    table = table_ax.table(cellText=rows, colLabels=["$x_1$", "$x_2$", "output"], loc="center",
                           cellLoc="center")
    table.scale(1, 2)
    table_ax.set_title(f"truth table{': ' + gate if gate else ''}", fontsize=12)
    return fig


def perceptron_explorer(w1=-2.0, w2=-2.0, b=3.0):
    """Sliders for a two-input perceptron's weights and bias over :func:`perceptron_figure`
    (the defaults are Nielsen's NAND perceptron)."""
    controls = {"w1": _slider("weight w1", -4.0, 4.0, 0.1, w1, ".1f"),
                "w2": _slider("weight w2", -4.0, 4.0, 0.1, w2, ".1f"),
                "b": _slider("bias b", -5.0, 5.0, 0.1, b, ".1f")}
    return LiveFigure(perceptron_figure, controls)


def digit_training(data, hidden=15, eta=3.0, epochs=30, batch_size=10, seed=0):
    """Train a 64-hidden-10 sigmoid network on ``data = (X_train, labels_train, X_test,
    labels_test)`` by :func:`coursekit.neural.sgd`; returns the run and the parameters before
    training and after every epoch (``snapshots[k]``: after k epochs)."""
    X_train, labels_train, X_test, labels_test = data
    start = neural.init_network((X_train.shape[1], hidden, 10), seed=seed)
    snapshots = [start]
    run = neural.sgd(start, X_train, neural.one_hot(labels_train), epochs, batch_size, eta,
                     seed=seed, test=(X_test, labels_test),
                     callback=lambda epoch, run: snapshots.append(run.params))
    return run, snapshots


def digit_training_figure(data, run, snapshots, k, n_digits=24):
    """After ``k`` epochs: the cost and test accuracy per epoch (left, red line at k) and the
    first ``n_digits`` test digits with the network's answers, mistakes in red (right)."""
    X_train, labels_train, X_test, labels_test = data
    costs = [neural.quadratic_cost(snapshots[0], X_train, neural.one_hot(labels_train))] + list(run.costs)
    accs = [neural.accuracy(snapshots[0], X_test, labels_test)] + list(run.test_accuracy)
    fig = plt.figure(figsize=(12, 4.2), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=[1, 1.15])
    cost_ax = left.subplots()
    epochs = np.arange(len(costs))
    cost_ax.plot(epochs, costs, color="tab:blue", label="cost C on the training digits")
    cost_ax.set(xlabel="epoch", ylabel="quadratic cost C", ylim=(0, None))
    acc_ax = cost_ax.twinx()
    acc_ax.plot(epochs, accs, color="tab:green", label="accuracy on the test digits")
    acc_ax.set(ylabel="test accuracy", ylim=(0, 1))
    cost_ax.axvline(k, color="tab:red", linewidth=2, alpha=0.6)
    cost_ax.legend(handles=cost_ax.get_lines()[:1] + acc_ax.get_lines(), loc="center right",
                   fontsize="small")
    cost_ax.set_title(f"after {k} epochs: C = {costs[k]:.3f}, test accuracy "
                      f"{100 * accs[k]:.1f}%")
    predicted = np.argmax(neural.feedforward(snapshots[k], X_test[:n_digits]), axis=1)
    axes = right.subplots(3, int(np.ceil(n_digits / 3)))
    for ax, image, label, guess in zip(axes.flat, X_test, labels_test, predicted):
        ax.imshow(image.reshape(8, 8), cmap="gray_r")
        ax.set_title(str(guess), fontsize=10, color="black" if guess == label else "tab:red")
        ax.axis("off")
    right.suptitle("test digits and the network's answers (red: wrong)", fontsize=10)
    return fig


def digit_training_player(data, hidden=15, eta=3.0, epochs=30, batch_size=10, seed=0):
    """Sliders for the hidden neurons and the learning rate (each change trains a new network,
    about a second) and a slider with a play button over the epochs, drawing
    :func:`digit_training_figure`."""
    train = functools.lru_cache(maxsize=16)(
        lambda hidden, eta: digit_training(data, hidden, eta, epochs, batch_size, seed))
    k = widgets.IntSlider(value=epochs, min=0, max=epochs, description="epochs k",
                          continuous_update=False, layout={"width": "32em"})
    play = widgets.Play(value=0, min=0, max=epochs, interval=700)
    widgets.jslink((play, "value"), (k, "value"))
    controls = {"hidden": widgets.IntSlider(value=hidden, min=1, max=40, continuous_update=False,
                                            description="hidden neurons",
                                            style={"description_width": "8em"},
                                            layout={"width": "32em"}),
                "eta": _slider("learning rate η", 0.1, 10.0, 0.1, eta, ".1f"), "k": k}
    header = widgets.VBox([controls["hidden"], controls["eta"], widgets.HBox([play, k])])
    return LiveFigure(lambda hidden, eta, k: digit_training_figure(data, *train(hidden, eta), k),
                      controls, header=header)
