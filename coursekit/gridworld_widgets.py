"""Interactive grid-world widgets for the lecture notebooks (Lectures 1 and 2), each with a
static fallback picture.

* :func:`policy_explorer`: sliders for the step reward, the noise and the discount that redraw
  the optimal policy and values of a grid world (:func:`optimal_policy_figure`).
* :func:`sweep_player`: a slider and a play button over the sweeps of value iteration, showing
  the values and the greedy policy after k sweeps (:func:`sweep_figure`).
* :func:`q_learning_player`: a slider and a play button over the episodes of a learning run,
  showing Q after k episodes as four triangles per cell with the greedy arrows, and the return
  of every episode so far (:func:`q_learning_figure`); its static picture is a strip of a few
  episodes (:func:`q_learning_filmstrip`).

All return an ipywidgets widget, live in Jupyter, with a static picture where no widget
frontend runs (see :mod:`coursekit.display`).
"""

from __future__ import annotations

import ipywidgets as widgets
import matplotlib.pyplot as plt
import numpy as np

from coursekit.display import LiveFigure, float_slider
from coursekit.gridworld_plots import plot_convergence, plot_gridworld, plot_q_values
from coursekit.mdp import NotConvergingError, q_values, value_iteration

__all__ = ["optimal_policy_figure", "policy_explorer", "q_learning_figure", "q_learning_filmstrip",
           "q_learning_player", "sweep_figure", "sweep_player"]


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
        "step_reward": float_slider("step reward r", -2.0, 0.1, 0.01, step_reward, ".2f"),
        "noise": float_slider("noise", 0.0, 0.5, 0.05, noise, ".2f"),
        "gamma": float_slider("discount γ", 0.5, 1.0, 0.001, gamma, ".3f"),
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

    Left: :func:`~coursekit.gridworld_plots.plot_q_values` with the greedy actions as arrows (all tied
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
