"""Pictures of grid worlds: values, policies, Q-values, convergence and step-reward regimes.

Every function draws with matplotlib only. Functions that draw one picture take an optional
``ax`` (a new figure is made when it is ``None``) and return what they drew on, so that panels
can be combined freely::

    import matplotlib.pyplot as plt
    from coursekit.gridworld import robot_in_a_room
    from coursekit.mdp import value_iteration
    from coursekit.gridworld_plots import plot_gridworld

    world = robot_in_a_room(step_reward=-0.04)
    result = value_iteration(world, gamma=1.0)
    plot_gridworld(world, result.V, result.policy, title="r = -0.04")
    plt.show()

Drawing conventions: cell (row, col) is drawn centred at x = col, y = row, with row 0 at the
top. Values are colours on a diverging colour map centred at 0 (the scale runs from -m to +m,
m = the largest absolute value shown), walls are dark grey, terminal cells have a black
outline and show their reward, cliff cells are hatched brown and the start cell carries an "S".
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import Normalize, to_rgb
from matplotlib.patches import Polygon, Rectangle

__all__ = ["plot_convergence", "plot_gridworld", "plot_q_values", "plot_regimes"]

WALL_COLOUR = "#404040"
FREE_COLOUR = "#f7f7f7"
CLIFF_COLOUR = "#8c5a3c"
LINE_COLOUR = "#9a9a9a"
# (dx, dy) of each action in plot coordinates; y grows downwards because row 0 is on top.
ARROW_DIRECTIONS = np.array([(0, -1), (1, 0), (0, 1), (-1, 0)])  # up, right, down, left


# ----------------------------------------------------------------------------------------------
# Small helpers shared by the plots
# ----------------------------------------------------------------------------------------------
def _grid_axes(ax, world, title, inches_per_cell=0.9):
    """Return axes set up to show ``world`` cell by cell (a new figure if ``ax`` is None)."""
    n_rows, n_cols = world.shape
    if ax is None:
        size = (inches_per_cell * n_cols + 0.4, inches_per_cell * n_rows + 0.6)
        _, ax = plt.subplots(figsize=size, layout="constrained")
    ax.set_xlim(-0.5, n_cols - 0.5)
    ax.set_ylim(n_rows - 0.5, -0.5)  # row 0 at the top
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title is not None:
        ax.set_title(title)
    return ax


def _cell_points(ax, world):
    """The side of one cell in points, to choose font sizes that fit in a cell."""
    engine = ax.figure.get_layout_engine()
    if engine is not None:
        engine.execute(ax.figure)  # let e.g. constrained layout give the axes their real size
    box = ax.get_window_extent()
    n_rows, n_cols = world.shape
    return min(box.width / n_cols, box.height / n_rows) * 72 / ax.figure.dpi


def _symmetric_norm(*arrays):
    """A colour scale from -m to +m, m = the largest absolute finite value in ``arrays``."""
    finite = [np.abs(a[np.isfinite(a)]) for a in map(np.asarray, arrays) if np.size(a)]
    m = max([a.max() for a in finite if a.size] + [1e-12])
    return Normalize(-m, m)


def _face_colour(cmap, norm, value):
    """The colour of ``value``, mixed with 35 % white so that black arrows and text stay readable."""
    return tuple(0.65 * np.array(cmap(norm(value))) + 0.35)


def _text_colour(face):
    """Black text on light colours, white text on dark ones."""
    r, g, b = to_rgb(face)
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"


def _reward_label(reward):
    return "0" if reward == 0 else f"{reward:+g}"


def _is_cliff(world, state):
    row, col = world.cell(state)
    return world.layout[row][col] == "C"


def _draw_special_cells(ax, world, norm, cmap, fontsize):
    """Walls, terminals (coloured by reward, outlined, labelled), cliff cells and the start mark."""
    for row, col in np.argwhere(world.walls):
        ax.add_patch(Rectangle((col - 0.5, row - 0.5), 1, 1, facecolor=WALL_COLOUR,
                               edgecolor=LINE_COLOUR, zorder=1))
    outline = max(1.0, fontsize / 6)
    for s, (row, col) in enumerate(world.cells):
        char = world.layout[row][col]
        if world.terminal[s]:
            reward = world.terminal_rewards[char]
            face = _face_colour(cmap, norm, reward)
            ax.add_patch(Rectangle((col - 0.5, row - 0.5), 1, 1, facecolor=face,
                                   edgecolor=LINE_COLOUR, zorder=1))
            ax.add_patch(Rectangle((col - 0.43, row - 0.43), 0.86, 0.86, fill=False,
                                   edgecolor="black", linewidth=outline, zorder=2))
            ax.text(col, row, _reward_label(reward), ha="center", va="center",
                    fontsize=1.15 * fontsize, fontweight="bold", color=_text_colour(face),
                    zorder=4)
        elif char == "C":
            ax.add_patch(Rectangle((col - 0.5, row - 0.5), 1, 1, facecolor=CLIFF_COLOUR,
                                   edgecolor=LINE_COLOUR, hatch="//", zorder=1))
            ax.text(col, row, "cliff", ha="center", va="center", fontsize=0.8 * fontsize,
                    color="white", zorder=4)
    row, col = world.cell(world.start)
    ax.text(col - 0.44, row - 0.44, "S", ha="left", va="top", fontsize=0.9 * fontsize,
            fontweight="bold", color="#0b3d91", zorder=4)


def _draw_arrow(ax, x, y, action, length, centred=True, head=1.0):
    """An arrow for ``action``: centred on (x, y), or starting at (x, y) if not ``centred``.

    Lengths are in cells; ``head`` scales the size of the arrow head.
    """
    dx, dy = length * ARROW_DIRECTIONS[action]
    if centred:
        x, y = x - dx / 2, y - dy / 2
    ax.arrow(x, y, dx, dy, width=0.035, head_width=0.2 * head, head_length=0.16 * head,
             length_includes_head=True, color="black", zorder=3)


# ----------------------------------------------------------------------------------------------
# Values and policies
# ----------------------------------------------------------------------------------------------
def plot_gridworld(world, values=None, policy=None, ax=None, title=None, cmap="RdYlGn",
                   show_values=True, decimals=2):
    """Draw a grid world, optionally with state values and a policy.

    Args:
        world: a :class:`~coursekit.gridworld.GridWorld`.
        values: optional (S,) state values, shown as cell colours (a diverging colour map
            centred at 0) and, if ``show_values``, as numbers. Terminal cells are always
            coloured by and labelled with their reward.
        policy: optional policy, drawn as arrows on the non-terminal cells: an (S,) integer
            array of actions (0 up, 1 right, 2 down, 3 left) gives one centred arrow per cell;
            an (S, A) array of probabilities gives one arrow per action with probability > 0,
            starting at the cell centre, longer for more probable actions.
        ax: the matplotlib Axes to draw on; a new figure is created if None.
        title: optional title of the Axes.
        cmap: name of the colour map for the values.
        show_values: write the values as numbers in the cells.
        decimals: number of decimals of those numbers.

    Cliff cells (``C``) get neither a value nor an arrow: the agent is never in one, stepping
    onto it sends the agent back to the start.

    Returns:
        The matplotlib Axes.
    """
    ax = _grid_axes(ax, world, title)
    cmap = plt.get_cmap(cmap)
    rewards = np.array(list(world.terminal_rewards.values()))
    if values is not None:
        values = np.asarray(values, dtype=np.float64)
        world.to_grid(values)  # checks the shape
    norm = _symmetric_norm(rewards, values if values is not None else [])
    cell = _cell_points(ax, world)
    fontsize = float(np.clip(0.2 * cell, 5, 12))
    if values is not None:  # shrink long numbers such as -100.00 so that they fit
        width = max(len(f"{v:.{decimals}f}") for v in values)
        number_size = min(fontsize, 1.5 * cell / width)
    if policy is not None:
        policy = np.asarray(policy)
        if policy.shape not in [(world.n_states,), (world.n_states, world.n_actions)]:
            raise ValueError(f"policy must have shape ({world.n_states},) or "
                             f"({world.n_states}, {world.n_actions}), got {policy.shape}")

    for s, (row, col) in enumerate(world.cells):
        if world.terminal[s] or _is_cliff(world, s):
            continue  # drawn by _draw_special_cells
        face = FREE_COLOUR if values is None else _face_colour(cmap, norm, values[s])
        ax.add_patch(Rectangle((col - 0.5, row - 0.5), 1, 1, facecolor=face,
                               edgecolor=LINE_COLOUR, zorder=1))
        numbers = values is not None and show_values
        arrow_y = row - 0.12 if numbers else row  # make room for the number below the arrow
        if policy is not None and policy.ndim == 1:
            _draw_arrow(ax, col, arrow_y, int(policy[s]), length=0.5 if numbers else 0.6)
        elif policy is not None:
            for action, p in enumerate(policy[s]):
                if p > 0:  # start a little off the centre so that the heads stay apart
                    dx, dy = 0.05 * ARROW_DIRECTIONS[action]
                    _draw_arrow(ax, col + dx, arrow_y + dy, action, length=0.14 + 0.14 * p,
                                centred=False, head=0.6)
        if numbers:
            y = row + 0.3 if policy is not None else row
            ax.text(col, y, f"{values[s]:.{decimals}f}", ha="center", va="center",
                    fontsize=number_size, color=_text_colour(face), zorder=4)
    _draw_special_cells(ax, world, norm, cmap, fontsize)
    return ax


def plot_q_values(world, Q, ax=None, title=None, cmap="RdYlGn", show_values=None, decimals=2):
    """Draw Q-values as four triangles per cell, one per action (up, right, down, left).

    Each cell is cut along its diagonals; the triangle touching the top edge shows Q(s, up),
    the one touching the right edge Q(s, right), and so on. Colours use a diverging colour map
    centred at 0; the best action's number is bold.

    Args:
        world: a :class:`~coursekit.gridworld.GridWorld`.
        Q: (S, 4) action values.
        ax: the matplotlib Axes to draw on; a new figure is created if None.
        title: optional title of the Axes.
        cmap: name of the colour map.
        show_values: write the numbers in the triangles; by default only when the cells are
            big enough for them to be readable (small worlds).
        decimals: number of decimals of those numbers.

    Returns:
        The matplotlib Axes.
    """
    Q = np.asarray(Q, dtype=np.float64)
    if Q.shape != (world.n_states, 4):
        raise ValueError(f"Q must have shape ({world.n_states}, 4), got {Q.shape}")
    ax = _grid_axes(ax, world, title, inches_per_cell=1.3)
    cmap = plt.get_cmap(cmap)
    live = ~world.terminal & ~np.array([_is_cliff(world, s) for s in range(world.n_states)])
    norm = _symmetric_norm(Q[live], list(world.terminal_rewards.values()))
    cell = _cell_points(ax, world)
    fontsize = float(np.clip(0.16 * cell, 4, 11))
    if show_values is None:
        show_values = cell >= 60

    for s in np.flatnonzero(live):
        row, col = world.cells[s]
        corners = np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]) + (col, row)
        best = Q[s] >= Q[s].max() - 1e-9
        for action in range(4):
            # up uses the top-left and top-right corners, right the top-right and bottom-right...
            triangle = [corners[action], corners[(action + 1) % 4], (col, row)]
            face = _face_colour(cmap, norm, Q[s, action])
            ax.add_patch(Polygon(triangle, closed=True, facecolor=face, edgecolor=LINE_COLOUR,
                                 linewidth=0.8, zorder=1))
            if show_values:
                dx, dy = 0.3 * ARROW_DIRECTIONS[action]
                ax.text(col + dx, row + dy, f"{Q[s, action]:.{decimals}f}", ha="center",
                        va="center", fontsize=fontsize, color=_text_colour(face),
                        fontweight="bold" if best[action] else "normal", zorder=4)
    _draw_special_cells(ax, world, norm, cmap, float(np.clip(0.2 * cell, 5, 12)))
    return ax


# ----------------------------------------------------------------------------------------------
# Convergence of value iteration
# ----------------------------------------------------------------------------------------------
def plot_convergence(history, states=None, labels=None, ax=None):
    """Plot how value iteration converges: V(s) per sweep, and the largest change per sweep.

    Args:
        history: the (iterations + 1, S) array ``value_iteration(...).history``; row k holds
            the values after k sweeps.
        states: the state indices to plot; default all states, or 8 evenly spaced ones if there
            are more than 8.
        labels: one legend label per plotted state; default ``"V(s=3)"`` and so on.
        ax: None for a new figure with two panels (values on top, changes below); or one Axes,
            in which case the changes are drawn on a twin y-axis (right) of that Axes.

    The change after sweep k is ``max_s |V_k(s) - V_(k-1)(s)|``, on a log scale: for a
    discount gamma < 1 it falls at least as fast as gamma^k, a straight line on this scale.
    Sweeps that change nothing are left out (log 0 is not defined).

    Returns:
        ``(values_ax, change_ax)``, the Axes of the values and of the changes.
    """
    history = np.asarray(history, dtype=np.float64)
    if history.ndim != 2 or len(history) < 2:
        raise ValueError("history must have shape (iterations + 1, S) with at least one sweep, "
                         f"got {history.shape}")
    n_states = history.shape[1]
    if states is None:
        states = np.arange(n_states) if n_states <= 8 else np.linspace(0, n_states - 1, 8)
    states = [int(s) for s in np.asarray(states).round()]
    labels = [f"V(s={s})" for s in states] if labels is None else list(labels)
    if len(labels) != len(states):
        raise ValueError(f"need one label per state: {len(states)} states, {len(labels)} labels")

    twin = ax is not None
    if twin:
        change_ax = ax.twinx()
    else:
        _, (ax, change_ax) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5),
                                          layout="constrained")
    sweeps = np.arange(len(history))
    for s, label in zip(states, labels):
        ax.plot(sweeps, history[:, s], label=label)
    ax.set_ylabel("V(s)")

    change = np.abs(np.diff(history, axis=0)).max(axis=1)
    change[change == 0] = np.nan
    change_ax.plot(sweeps[1:], change, color="black", linestyle="--", label="max change")
    change_ax.set_yscale("log")
    change_ax.set_ylabel("max |V_k - V_(k-1)|")
    # One legend; with a twin y-axis it lists the change too, and sits on top of both.
    lines = ax.get_lines() + (change_ax.get_lines() if twin else [])
    (change_ax if twin else ax).legend(handles=lines, fontsize="small",
                                       ncol=2 if len(lines) > 4 else 1)
    # The bottom panel carries the x label; a twin y-axis has no x-axis of its own.
    (ax if twin else change_ax).set_xlabel("sweep k")
    return ax, change_ax


# ----------------------------------------------------------------------------------------------
# Step-reward regimes
# ----------------------------------------------------------------------------------------------
def _representative_reward(regime):
    """A step reward inside the regime, to build its world."""
    if math.isinf(regime.low) and math.isinf(regime.high):
        return 0.0
    if math.isinf(regime.low):
        return regime.high - 1.0
    if math.isinf(regime.high):
        return regime.low + 1.0
    return (regime.low + regime.high) / 2


def _format_breakpoint(x):
    return {-math.inf: "-∞", math.inf: "+∞"}.get(x, f"{x:.4f}")


def plot_regimes(world_factory, regimes, axes=None, title=None):
    """Draw the step-reward regimes of a world and the optimal policy of each.

    Top row: the step-reward axis cut into one coloured band per regime, numbered 1, 2, ...
    Below: one grid-world panel per regime, showing its optimal policy and titled with the same
    number and its interval; cells whose action differs from the previous regime are shaded in
    the regime's colour.

    The bands are drawn in a *rank layout*: every band gets the same width and the ticks carry
    the true breakpoints (4 decimals). Regimes can be very narrow (in the 4x3 world one is
    0.005 wide next to one 1.35 wide), so on a true linear or symlog scale most bands would be
    invisible slivers; equal widths keep every regime visible and labelled, and the tick labels
    say where each really starts and ends.

    Args:
        world_factory: ``world_factory(r)`` builds the grid world for step reward ``r``, e.g.
            :func:`~coursekit.gridworld.robot_in_a_room`.
        regimes: the list returned by :func:`coursekit.mdp.step_reward_regimes` (each with
            ``.low``, ``.high`` and ``.policy``), in increasing order of step reward.
        axes: optional sequence of ``len(regimes) + 1`` Axes: the band axis first, then one per
            regime. By default a new figure is laid out with at most 5 panels per row.
        title: optional title of the figure.

    Returns:
        The matplotlib Figure.
    """
    n = len(regimes)
    if n == 0:
        raise ValueError("regimes is empty: nothing to draw")
    worlds = [world_factory(_representative_reward(regime)) for regime in regimes]
    if axes is None:
        n_cols = min(n, 5)
        n_rows = math.ceil(n / n_cols)
        panel_w, panel_h = 0.75 * worlds[0].shape[1] + 0.5, 0.75 * worlds[0].shape[0] + 0.6
        fig = plt.figure(figsize=(n_cols * panel_w, 1.4 + n_rows * panel_h),
                         layout="constrained")
        grid = fig.add_gridspec(n_rows + 1, n_cols, height_ratios=[1.0] + [panel_h] * n_rows)
        axes = [fig.add_subplot(grid[0, :])]
        # Grid panels have no ticks; leaving them out from the start keeps the layout fast.
        axes += [fig.add_subplot(grid[1 + i // n_cols, i % n_cols], xticks=[], yticks=[])
                 for i in range(n)]
        for i in range(n, n_rows * n_cols):  # empty slots in the last row
            fig.add_subplot(grid[1 + i // n_cols, i % n_cols]).set_axis_off()
    band_ax, panel_axes = axes[0], list(axes[1:])
    if len(panel_axes) != n:
        raise ValueError(f"axes must hold {n + 1} Axes (the band axis and one per regime), "
                         f"got {len(panel_axes) + 1}")
    fig = band_ax.figure
    colours = [plt.get_cmap("Set3")(i % 12) for i in range(n)]

    # The band axis, in rank layout: band i covers [i, i + 1].
    for i, colour in enumerate(colours):
        band_ax.axvspan(i, i + 1, facecolor=colour, edgecolor="black", linewidth=0.8)
        band_ax.text(i + 0.5, 0.5, str(i + 1), ha="center", va="center", fontsize=12,
                     fontweight="bold")
    breakpoints = [regimes[0].low] + [regime.high for regime in regimes]
    band_ax.set_xlim(0, n)
    band_ax.set_ylim(0, 1)
    band_ax.set_yticks([])
    band_ax.set_xticks(range(n + 1), [_format_breakpoint(b) for b in breakpoints],
                       rotation=45 if n > 12 else 0)
    band_ax.set_xlabel("step reward r (bands drawn equal width; ticks give the true breakpoints)")

    # One policy panel per regime.
    for i, (regime, world, ax) in enumerate(zip(regimes, worlds, panel_axes)):
        label = f"{i + 1}: {_format_breakpoint(regime.low)} < r < {_format_breakpoint(regime.high)}"
        plot_gridworld(world, policy=regime.policy, ax=ax)
        ax.set_title(label, fontsize=10, bbox={"facecolor": colours[i], "edgecolor": "none",
                                               "boxstyle": "round,pad=0.3"})
        if i == 0:
            continue
        changed = regime.policy != regimes[i - 1].policy
        for s in np.flatnonzero(changed & ~world.terminal):
            row, col = world.cell(s)
            if world.layout[row][col] == "C":
                continue  # nobody stands on a cliff cell
            ax.add_patch(Rectangle((col - 0.5, row - 0.5), 1, 1, facecolor=colours[i],
                                   edgecolor=LINE_COLOUR, zorder=1.5))
    fig.supxlabel("shaded cells: the action differs from the previous regime", fontsize=10)
    if title is not None:
        fig.suptitle(title)
    return fig
