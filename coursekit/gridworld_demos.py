"""The lecture figures behind ``coursekit demo ...``.

* ``coursekit demo step-rewards --out FILE.png``: :func:`step_rewards_figure`, the optimal
  policy and values of the AIMA 4x3 world for five step rewards (AIMA Figure 17.2).
* ``coursekit demo regimes --out FILE.png``: :func:`regimes_figure`, every interval of step
  rewards in [-3, 0] with its optimal policy (AIMA Figure 17.2(b), computed exactly).

Each figure function saves to ``out`` and returns the path, or returns the Figure itself when
``out`` is None (for notebooks).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from coursekit.gridworld import robot_in_a_room
from coursekit.gridworld_plots import plot_gridworld, plot_regimes
from coursekit.mdp import step_reward_regimes, value_iteration

__all__ = [
    "GAMMA", "NOISE", "POSITIVE_REWARD_GAMMA", "REGIME_RANGE", "STEP_REWARDS",
    "regimes_figure", "step_reward_policies", "step_rewards_figure",
]

#: The step rewards of :func:`step_rewards_figure`, from desperate to pleasant.
STEP_REWARDS = (-2.0, -0.1, -0.04, -0.01, 0.01)
#: The 4x3 world's slip probability (80 % intended direction, 10 % to each side).
NOISE = 0.2
#: The discount for the negative step rewards: undiscounted, as in AIMA.
GAMMA = 1.0
#: The discount for a positive step reward. With gamma = 1 the values are infinite (living
#: forever pays +0.01 per step), so value iteration cannot converge. At 0.99 living forever is
#: worth 0.01 / (1 - 0.99) = 1, exactly the +1 exit: a tie. At 0.999 it is worth 10 and the
#: robot avoids both exits, as in the textbook.
POSITIVE_REWARD_GAMMA = 0.999
#: The step rewards searched by :func:`regimes_figure`.
REGIME_RANGE = (-3.0, 0.0)


def _save(fig, out):
    """Return ``fig`` if ``out`` is None, else save it to ``out``, close it and return the path."""
    if out is None:
        return fig
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return out


def step_reward_policies():
    """Plan the 4x3 world for every reward in ``STEP_REWARDS``.

    Returns:
        A list of ``(step_reward, gamma, result)`` with ``result`` the
        :class:`~coursekit.mdp.PlanningResult` of value iteration: gamma is ``GAMMA`` (1) for
        the negative rewards and ``POSITIVE_REWARD_GAMMA`` for the positive one.
    """
    results = []
    for reward in STEP_REWARDS:
        gamma = GAMMA if reward < 0 else POSITIVE_REWARD_GAMMA
        world = robot_in_a_room(step_reward=reward, noise=NOISE)
        results.append((reward, gamma, value_iteration(world, gamma=gamma)))
    return results


def step_rewards_figure(out=None):
    """Optimal policies and values of the 4x3 world for the step rewards in ``STEP_REWARDS``.

    Args:
        out: file to save the figure to (its folder is created if needed), or None.

    Returns:
        The path ``out`` (a :class:`~pathlib.Path`), or the Figure if ``out`` is None.
    """
    results = step_reward_policies()
    fig, axes = plt.subplots(1, len(results), figsize=(3.4 * len(results), 3.3),
                             layout="constrained", subplot_kw={"xticks": [], "yticks": []})
    for ax, (reward, gamma, result) in zip(axes, results):
        title = f"r = {reward:+g}"
        if gamma != GAMMA:
            title += f"\n(γ = {gamma:g}: no finite values at γ = {GAMMA:g})"
        world = robot_in_a_room(step_reward=reward, noise=NOISE)
        plot_gridworld(world, result.V, result.policy, ax=ax, title=title)
    fig.suptitle(f"4x3 world (noise {NOISE:g}, γ = {GAMMA:g} unless noted): optimal policy "
                 "and values for each step reward r", fontsize=13)
    return _save(fig, out)


def regimes_figure(out=None):
    """Every step reward regime of the 4x3 world in ``REGIME_RANGE``, with its optimal policy.

    Computed exactly by :func:`coursekit.mdp.step_reward_regimes` (gamma = 1, noise 0.2) and
    drawn by :func:`coursekit.gridworld_plots.plot_regimes`.

    Args:
        out: file to save the figure to (its folder is created if needed), or None.

    Returns:
        The path ``out`` (a :class:`~pathlib.Path`), or the Figure if ``out`` is None.
    """
    low, high = REGIME_RANGE
    regimes = step_reward_regimes(robot_in_a_room, low, high, gamma=GAMMA)
    fig = plot_regimes(robot_in_a_room, regimes,
                       title=f"4x3 world (noise {NOISE:g}, γ = {GAMMA:g}): the optimal policy "
                             f"for every step reward r in [{low:g}, {high:g}]")
    return _save(fig, out)
