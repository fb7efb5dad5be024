"""Plots and lecture figures: everything draws, the demos write PNGs, the policies are right."""

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrow, Polygon, Rectangle

from coursekit import gridworld_demos as demos
from coursekit.gridworld import (
    bridge_grid,
    cliff_grid,
    cliff_walking,
    discount_grid,
    frozen_lake,
    robot_in_a_room,
)
from coursekit.gridworld_plots import plot_convergence, plot_gridworld, plot_q_values, plot_regimes
from coursekit.mdp import step_reward_regimes, value_iteration

matplotlib.use("Agg")  # no display needed (no figure exists yet, so switching is safe)

PRESETS = {
    "robot_in_a_room": (robot_in_a_room, 1.0),
    "bridge_grid": (bridge_grid, 0.9),
    "discount_grid": (discount_grid, 0.9),
    "cliff_grid": (cliff_grid, 0.9),
    "cliff_walking": (cliff_walking, 1.0),
    "frozen_lake_4x4": (lambda: frozen_lake("4x4"), 0.99),
    "frozen_lake_8x8": (lambda: frozen_lake("8x8"), 0.99),
}


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _arrows(ax):
    return [p for p in ax.patches if isinstance(p, FancyArrow)]


def _cliff_cells(world):
    return sum(row.count("C") for row in world.layout)


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_draws_with_values_and_policy(name):
    make_world, gamma = PRESETS[name]
    world = make_world()
    result = value_iteration(world, gamma=gamma)
    ax = plot_gridworld(world, result.V, result.policy, title=name)
    assert ax.get_title() == name
    # one arrow per non-terminal cell, none on terminals or cliff cells
    assert len(_arrows(ax)) == (~world.terminal).sum() - _cliff_cells(world)
    ax.figure.canvas.draw()


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_draws_without_values_or_policy(name):
    world = PRESETS[name][0]()
    ax = plot_gridworld(world)
    assert _arrows(ax) == []
    ax.figure.canvas.draw()


def test_plot_gridworld_draws_on_given_axes_and_checks_shapes():
    world = robot_in_a_room()
    _, ax = plt.subplots()
    assert plot_gridworld(world, np.zeros(world.n_states), ax=ax, show_values=False) is ax
    assert ax.texts  # terminal labels and the start mark
    stochastic = np.full((world.n_states, 4), 0.25)
    ax = plot_gridworld(world, policy=stochastic)
    assert len(_arrows(ax)) == 4 * (~world.terminal).sum()
    with pytest.raises(ValueError):
        plot_gridworld(world, values=np.zeros(3))


def test_plot_q_values_draws_four_triangles_per_cell():
    world = robot_in_a_room()
    result = value_iteration(world, gamma=1.0)
    ax = plot_q_values(world, result.Q, title="Q")
    triangles = [p for p in ax.patches
                 if isinstance(p, Polygon) and not isinstance(p, Rectangle)]
    assert len(triangles) == 4 * (~world.terminal).sum()
    numbers = [t.get_text() for t in ax.texts]
    assert f"{result.Q[0, 1]:.2f}" in numbers  # small world: numbers are shown
    with pytest.raises(ValueError):
        plot_q_values(world, result.Q[:, :2])


def test_plot_convergence_two_panels_or_twin_axes():
    history = value_iteration(robot_in_a_room(), gamma=0.9).history
    values_ax, change_ax = plot_convergence(history[:, :5])
    assert values_ax is not change_ax and change_ax.get_yscale() == "log"
    assert len(values_ax.get_lines()) == 5  # few states: all of them
    _, ax = plt.subplots()
    values_ax, change_ax = plot_convergence(history, states=[0, 2], labels=["a", "b"], ax=ax)
    assert values_ax is ax and change_ax.get_yscale() == "log"
    assert len(ax.get_lines()) == 2
    big = value_iteration(frozen_lake("8x8"), gamma=0.9).history
    assert len(plot_convergence(big)[0].get_lines()) == 8  # at most 8 states by default


def test_step_reward_policies_positive_reward_avoids_both_exits():
    results = demos.step_reward_policies()
    assert [r for r, _, _ in results] == list(demos.STEP_REWARDS)
    assert len(results) == 5
    reward, gamma, result = results[-1]
    assert reward > 0 and gamma == demos.POSITIVE_REWARD_GAMMA < 1
    world = robot_in_a_room(step_reward=reward, noise=demos.NOISE)
    for s in np.flatnonzero(~world.terminal):
        into_terminal = world.P[result.policy[s], s, world.terminal].sum()
        assert into_terminal == 0, f"state {world.cell(s)} risks an exit"
    # the negative rewards are undiscounted; -0.04 gives the policy of AIMA Figure 17.2(a)
    assert all(g == 1.0 for r, g, _ in results if r < 0)
    aima = robot_in_a_room(step_reward=-0.04)
    policy = {r: res.policy for r, _, res in results}[-0.04]
    assert aima.policy_to_text(policy) == "→ → → +\n↑ # ↑ -\n↑ ← ← ←"


@pytest.mark.parametrize("figure", [demos.step_rewards_figure, demos.regimes_figure])
def test_demo_figures_write_png(tmp_path, figure):
    out = tmp_path / "new folder" / "figure.png"
    path = figure(out=out)
    assert path == out and out.stat().st_size > 10_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plt.get_fignums() == []  # closed after saving


def test_demo_figure_without_out_returns_the_figure():
    fig = demos.step_rewards_figure()
    assert isinstance(fig, Figure)
    titles = [ax.get_title() for ax in fig.axes]
    assert len(titles) == 5 and "0.999" in titles[-1]


def test_plot_regimes_one_policy_panel_per_regime():
    regimes = step_reward_regimes(robot_in_a_room, -3.0, 0.0, gamma=1.0)
    fig = plot_regimes(robot_in_a_room, regimes, title="regimes")
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(panels) == len(regimes) > 1
    for i, (ax, regime) in enumerate(zip(panels, regimes, strict=True)):
        assert ax.get_title().startswith(f"{i + 1}: {regime.low:.4f} < r < {regime.high:.4f}")
        assert len(_arrows(ax)) == 9  # the 4x3 world has 9 non-terminal cells
    band_ax = fig.axes[0]
    assert len(band_ax.get_xticks()) == len(regimes) + 1
    with pytest.raises(ValueError):
        plot_regimes(robot_in_a_room, regimes, axes=[band_ax])
