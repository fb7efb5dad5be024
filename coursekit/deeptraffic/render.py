"""Seeing DeepTraffic: the road, its cars and the original's three road overlays (matplotlib).

The view is the original game's: a vertical road of 7 lanes x 70 patches (140 x 700 px, y
growing downward, cars driving up), white traffic cars, red cars driven by the policy, the
ego car (red, outlined in yellow), and a read-out of the ego's speed (mph) and cars passed.

Overlays (``overlay=``; names are case-insensitive, "-", "_" and " " are the same)
-----------------------------------------------------------------------------------
``None`` / "none"   the road only.
"learning input"    the cut-out of the map the network sees around the ego: lanes_side lanes to
                    each side of its *target* lane, patches_ahead patches ahead of and
                    patches_behind behind its top edge. Cells are shaded by the value the
                    network reads (``Simulation.learning_inputs``): empty 1.0 light, a car's
                    speed/100 dark blue, off the road 0 dark red.
"safety system"     the 4 cells the safety system reads ahead of the ego (yellow; orange when a
                    car there makes it brake) and the cells a lane change left / right needs
                    free (green when free, red when blocked: a car or off the road).
"full map"          the occupancy grid coloured by value: empty (100) dark, a car's cells by its
                    speed in mph.

The maps drawn are the simulation's own (``Simulation.occupancy_map``, copied into the
``RoadState``): the value in a cell is the speed the car covering it was stamped with this
frame, as the original stores it. Where the safety system and a lane change look is computed
here from the rules' constants in ``config`` (the reference's "safety" and "try a lane
change"); ``tests/test_deeptraffic_render.py`` pins both maps and cells to the simulation.

API
---
``draw_road(sim, road=0, overlay=None, ax=None)``   draw one road onto a matplotlib Axes.
``frame_image(sim, road=0, overlay=None)``          the same as an RGB uint8 array (H, W, 3).
``occupancy_map(sim, road=0)``                      the (70, 7) map, 100 empty, else a speed.
``snapshot(sim, road=0)``                           a ``RoadState``, what the drawing needs.
``simulate(policy, frames, seed=...)``              a policy driving one road: RoadStates.
``animate(policy, frames=300, overlay=None, seed=1)`` a ``matplotlib.animation.FuncAnimation``
                                                    (``.to_jshtml()`` in a notebook).
``player(policy, frames=300, overlay=None, seed=1)`` an ipywidgets player (play / pause /
                                                    slider, overlay dropdown); a static
                                                    figure when there is no notebook kernel.
``save_gif(policy, path, frames=300, ...)``         what ``coursekit deeptraffic watch`` does.

``sim`` may be a ``Simulation`` (any number of roads; ``road`` picks one), a ``RoadState``,
or a ``DeepTrafficEnv`` (its one road).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coursekit.deeptraffic.config import (
    LANE_CHANGE_AHEAD_PER_GAS,
    LANE_CHANGE_BEHIND,
    LANE_WIDTH,
    LANES,
    LOAD_DRAWS,
    PATCH_LENGTH,
    PATCHES,
    SAFETY_DX,
    SAFETY_DY,
    DeepTrafficConfig,
)

__all__ = [
    "OVERLAYS",
    "RoadState",
    "animate",
    "check_overlay",
    "draw_road",
    "frame_image",
    "occupancy_map",
    "player",
    "save_gif",
    "simulate",
    "snapshot",
]

OVERLAYS = ("learning input", "safety system", "full map")

ROAD_W, ROAD_H = LANES * LANE_WIDTH, PATCHES * PATCH_LENGTH  # 140 x 700 px
CAR_W, CAR_H = 12.0, 34.0  # px: x = 20*lane + 4 centres a 12 px car; cars re-spawn at y = -34
EGO_Y = 525.0

_ROAD = "#3a3a3a"
_MARK = "#d8d8d8"
_WHITE_CAR = "#f4f4f4"
_RED_CAR = "#d62728"
_EGO_EDGE = "#ffd700"


def check_overlay(overlay) -> str | None:
    """The canonical overlay name (None for no overlay), or a ValueError naming the choices."""
    if overlay is None:
        return None
    if not isinstance(overlay, str):
        raise TypeError(f"overlay must be None or one of {OVERLAYS}, got {type(overlay).__name__}")
    name = " ".join(overlay.lower().replace("-", " ").replace("_", " ").split())
    if name in ("", "none"):
        return None
    if name not in OVERLAYS:
        raise ValueError(f"unknown overlay {overlay!r}: choose None or one of "
                         + ", ".join(repr(o) for o in OVERLAYS))
    return name


# ----------------------------------------------------------------------------------------------
# The state a picture needs
# ----------------------------------------------------------------------------------------------
@dataclass
class RoadState:
    """One road at one moment, as the drawing needs it (copies of the simulation's arrays).

    x, y: the cars' top-left corners (px); lane: target lanes; a, c: gas and safety factor;
    n_red: the ego and other agents (cars 0..n_red-1 are red); inputs: the ego's learning input
    as the simulation reads it (or None); passed: cars passed (None when not tracked);
    frame: frames done; score: the run's average mph so far (None before the first frame);
    map: the simulation's occupancy map of the road (70, 7), or None (not given).
    """

    x: np.ndarray
    y: np.ndarray
    lane: np.ndarray
    a: np.ndarray
    c: np.ndarray
    n_red: int
    config: DeepTrafficConfig
    inputs: np.ndarray | None = None
    passed: int | None = None
    frame: int = 0
    score: float | None = None
    map: np.ndarray | None = None

    @property
    def speed(self) -> np.ndarray:
        return self.c * self.a

    @property
    def mph(self) -> float:
        """The ego's speed in mph, 20*c*a."""
        return float(20 * self.c[0] * self.a[0])


def snapshot(sim, road: int = 0) -> RoadState:
    """A ``RoadState`` of ``road`` of a Simulation (or a DeepTrafficEnv's road)."""
    if isinstance(sim, RoadState):
        return sim
    sim = getattr(sim, "simulation", sim)  # a DeepTrafficEnv
    sim = getattr(sim, "sim", sim)  # a DecisionSim
    if not hasattr(sim, "x") or not hasattr(sim, "n_roads"):
        raise TypeError("draw a Simulation, a DeepTrafficEnv or a RoadState; got "
                        f"{type(sim).__name__} (did you call reset()?)")
    if not 0 <= road < sim.n_roads:
        raise ValueError(f"road must be in 0..{sim.n_roads - 1}, got {road}")
    frames_done = int(getattr(sim, "frames_done", 0))
    inputs = None
    if frames_done:  # before the first frame the simulation's map is not filled in yet
        with np.errstate(invalid="ignore"):
            inputs = np.array(sim.learning_inputs(0)[road])
    score = None
    if frames_done:
        score = float(sim.score_sum[road] / frames_done * 20)
    passed = int(sim.passed[road]) if getattr(sim, "track_passed", False) else None
    return RoadState(x=np.array(sim.x[road], dtype=float), y=np.array(sim.y[road], dtype=float),
                     lane=np.array(sim.lane[road]), a=np.array(sim.a[road], dtype=float),
                     c=np.array(sim.c[road], dtype=float), n_red=int(sim.n_red),
                     config=sim.config, inputs=inputs, passed=passed, frame=frames_done,
                     score=score, map=np.array(sim.occupancy_map(road)))


def occupancy_map(sim, road: int = 0) -> np.ndarray:
    """The occupancy map of one road, shape (70 patches, 7 lanes): 100 empty, else the speed
    the car covering the cell was stamped with; row 0 is the top of the road (the far front).

    It is the simulation's own map (``Simulation.occupancy_map``); a ``RoadState`` made by
    hand without one has an empty map.
    """
    state = snapshot(sim, road)
    if state.map is None:
        return np.full((PATCHES, LANES), 100.0)
    return np.array(state.map, dtype=float)


def _read(grid: np.ndarray, row: int, col: int, default: float) -> float:
    if 0 <= row < PATCHES and 0 <= col < LANES:
        return float(grid[row, col])
    return default


def safety_cells(state: RoadState, grid: np.ndarray):
    """The ego's safety-system cells, where the simulation's rules read (``config``'s
    SAFETY_DX, SAFETY_DY and the lane change's LANE_CHANGE_AHEAD_PER_GAS, LANE_CHANGE_BEHIND).

    Returns (ahead, sides): ``ahead`` a list of (row, col, braking) for d = 1..4 (braking: a car
    there, value < 100); ``sides`` a dict {-1: [...], +1: [...]} of (row, col, free) for the
    cells a lane change left / right needs free (off the road counts as blocked).
    """
    x, y, a = state.x[0], state.y[0], state.a[0]
    column = (x + SAFETY_DX) / LANE_WIDTH  # (a float: a lane change adds s before the floor)
    col = int(np.floor(column))
    ahead = []
    for dy in SAFETY_DY:
        row = int(np.floor((y - dy) / PATCH_LENGTH))
        ahead.append((row, col, _read(grid, row, col, 100.0) < 100))
    sides = {}
    for s in (-1, 1):
        side, cells = int(np.floor(column + s)), []
        f = -LANE_CHANGE_AHEAD_PER_GAS * a
        while f < LANE_CHANGE_BEHIND:  # f += 1 from -3a, as the rule counts (fractional f)
            row = int(np.floor(y / PATCH_LENGTH + f))
            cells.append((row, side, _read(grid, row, side, 0.0) >= 100))
            f += 1
        sides[s] = cells
    return ahead, sides


# ----------------------------------------------------------------------------------------------
# Drawing
# ----------------------------------------------------------------------------------------------
def _cell_rect(row, col, **kw):
    from matplotlib.patches import Rectangle

    return Rectangle((col * LANE_WIDTH, row * PATCH_LENGTH), LANE_WIDTH, PATCH_LENGTH, **kw)


def _draw_learning_input(patches: list, state: RoadState, grid: np.ndarray) -> None:
    cfg = state.config
    L, A, B = cfg.lanes_side, cfg.patches_ahead, cfg.patches_behind
    row0 = int(np.floor(np.floor(state.y[0]) / PATCH_LENGTH))
    lane = int(state.lane[0])
    values = None
    if state.inputs is not None and len(state.inputs) == cfg.n_inputs:
        values = np.asarray(state.inputs).reshape(A + B, 2 * L + 1)
    for i, h in enumerate(range(-A, B)):
        for j, g in enumerate(range(-L, L + 1)):
            row, col = row0 + h, lane + g
            if values is not None:
                v = values[i, j]
            else:
                v = _read(grid, row, col, 0.0) / 100
            on_road = 0 <= col < LANES and 0 <= row < PATCHES
            if not on_road:
                if -1 <= col <= LANES and -2 <= row <= PATCHES + 1:
                    patches.append(_cell_rect(row, col, facecolor="#7a1f1f", alpha=0.6,
                                              edgecolor="#ff8080", lw=0.4, zorder=3))
                continue
            if v >= 1:  # empty: the network reads 1.0
                face, alpha = "#5fd3ff", 0.35
            else:  # a car: speed/100
                face, alpha = "#0b3d91", 0.75
            patches.append(_cell_rect(row, col, facecolor=face, alpha=alpha,
                                      edgecolor="#9fe6ff", lw=0.4, zorder=3))
    # The cut-out's outline (clipped to what the axes show).
    from matplotlib.patches import Rectangle

    patches.append(Rectangle(((lane - L) * LANE_WIDTH, (row0 - A) * PATCH_LENGTH),
                             (2 * L + 1) * LANE_WIDTH, (A + B) * PATCH_LENGTH,
                             facecolor="none", edgecolor="#5fd3ff", lw=1.5, zorder=6))


def _draw_safety(patches: list, state: RoadState, grid: np.ndarray) -> None:
    ahead, sides = safety_cells(state, grid)
    for row, col, braking in ahead:
        if 0 <= col < LANES and 0 <= row < PATCHES:
            patches.append(_cell_rect(row, col, facecolor="#ff7f0e" if braking else "#ffd700",
                                      alpha=0.8 if braking else 0.45, edgecolor="#ffd700",
                                      lw=0.5, zorder=3))
    for cells in sides.values():
        for row, col, free in cells:
            if -1 <= col <= LANES and 0 <= row < PATCHES:
                patches.append(_cell_rect(row, col, facecolor="#2ca02c" if free else "#e41a1c",
                                          alpha=0.4 if free else 0.7, edgecolor="none",
                                          zorder=3))


def _draw_full_map(ax, grid: np.ndarray, cmap="RdYlGn"):
    occupied = np.ma.masked_where(grid >= 100, 20 * grid)  # mph of the car in each cell
    ax.imshow(np.zeros_like(grid), cmap="gray", vmin=0, vmax=1, alpha=0.55,
              extent=(0, ROAD_W, ROAD_H, 0), interpolation="nearest", zorder=2)
    im = ax.imshow(occupied, cmap=cmap, vmin=0, vmax=80, alpha=0.85,
                   extent=(0, ROAD_W, ROAD_H, 0), interpolation="nearest", zorder=3)
    ax.hlines(np.arange(PATCHES + 1) * PATCH_LENGTH, 0, ROAD_W, color="#555555", lw=0.2,
              zorder=3)
    return im


def draw_road(sim, road: int = 0, overlay=None, ax=None, *, title: bool = True):
    """Draw one road (cars, overlay, read-out) onto ``ax`` (a new figure when None).

    sim: a Simulation (after ``reset``), a DeepTrafficEnv or a RoadState; road: which road of a
    many-road Simulation; overlay: None, "learning input", "safety system" or "full map".
    Returns the Axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import FancyBboxPatch, Rectangle

    overlay = check_overlay(overlay)
    state = snapshot(sim, road)
    if ax is None:
        _, ax = plt.subplots(figsize=(2.4, 8.0))
    ax.clear()
    ax.set_facecolor("#6b8e4e")  # grass beyond the road
    ax.add_patch(Rectangle((0, 0), ROAD_W, ROAD_H, facecolor=_ROAD, zorder=0))
    for k in range(1, LANES):  # dashed lane markings
        ax.plot([k * LANE_WIDTH] * 2, [0, ROAD_H], color=_MARK, lw=0.8, ls=(0, (4, 6)),
                zorder=1)
    for xk in (0, ROAD_W):
        ax.plot([xk, xk], [0, ROAD_H], color="white", lw=1.5, zorder=1)

    patches: list = []  # added as collections by zorder (add_patch one by one is slow)
    grid = occupancy_map(state) if overlay is not None else None
    if overlay == "full map":
        _draw_full_map(ax, grid)
    elif overlay == "learning input":
        _draw_learning_input(patches, state, grid)
    elif overlay == "safety system":
        _draw_safety(patches, state, grid)

    for car in list(range(len(state.x) - 1, 0, -1)) + [0]:
        red = car < state.n_red
        ego = car == 0
        patches.append(FancyBboxPatch(
            (state.x[car], state.y[car]), CAR_W, CAR_H, boxstyle="round,pad=0,rounding_size=2.5",
            facecolor=_RED_CAR if red else _WHITE_CAR,
            edgecolor=_EGO_EDGE if ego else "#202020", lw=1.6 if ego else 0.6,
            zorder=5 if not ego else 7))
        # windscreen: cars drive up, the front is the top
        patches.append(Rectangle((state.x[car] + 2, state.y[car] + 6), CAR_W - 4, 4,
                                 facecolor="#8fb8d8", edgecolor="none",
                                 zorder=5 if not ego else 7))
    # One collection per zorder, in drawing order within it.
    for z in sorted({p.get_zorder() for p in patches}):
        group = [p for p in patches if p.get_zorder() == z]
        ax.add_collection(PatchCollection(group, match_original=True, zorder=z), autolim=False)

    ax.set_xlim(-8, ROAD_W + 8)
    ax.set_ylim(ROAD_H, 0)  # y grows downward; the front of the road at the top
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        passed = "n/a" if state.passed is None else f"{state.passed}"
        text = f"{state.mph:.0f} mph   passed {passed}"
        sub = f"frame {state.frame}"
        if state.score is not None:
            sub += f"   avg {state.score:.2f} mph"
        if overlay is not None:
            sub += f"\n{overlay}"
        ax.set_title(f"{text}\n{sub}", fontsize=8, family="monospace")
    return ax


def _figure(width: float = 2.4, height: float = 8.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=80)
    ax = fig.add_axes((0.02, 0.01, 0.96, 0.90))
    return fig, ax


def _to_rgb(fig) -> np.ndarray:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def frame_image(sim, road: int = 0, overlay=None, *, dpi: int = 80) -> np.ndarray:
    """One road as an RGB image, a uint8 array (height, width, 3): (640, 192, 3) at dpi 80."""
    fig, ax = _figure()
    fig.set_dpi(dpi)
    draw_road(sim, road, overlay, ax)
    return _to_rgb(fig)


# ----------------------------------------------------------------------------------------------
# A policy driving
# ----------------------------------------------------------------------------------------------
def _new_sim(policy, seed: int, config, config_kwargs):
    from coursekit.deeptraffic.policy import ConvNetJSNet, as_policy
    from coursekit.deeptraffic.sim import Simulation

    if config is None:
        config = DeepTrafficConfig(**config_kwargs)
    elif config_kwargs:
        raise TypeError("give either config or its fields as keyword arguments, not both")
    policy = as_policy(policy)
    if isinstance(policy, ConvNetJSNet) and policy.n_inputs != config.n_inputs:
        raise ValueError(f"the network takes {policy.n_inputs} inputs but lanes_side="
                         f"{config.lanes_side}, patches_ahead={config.patches_ahead}, "
                         f"patches_behind={config.patches_behind} give {config.n_inputs}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 1:
        raise ValueError(f"seed must be a positive integer (the run number), got {seed!r}")
    sim = Simulation(1, config, track_passed=True)
    draws = np.random.default_rng(int(seed)).random((1, LOAD_DRAWS))
    sim.reset(np.array([int(seed)]), draws)
    return sim, policy


def _check_frames(frames, every=1):
    for name, v in (("frames", frames), ("every", every)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")


def simulate(policy, frames: int = 300, seed: int = 1, *, every: int = 1, config=None,
             **config_kwargs) -> list[RoadState]:
    """Run ``policy`` on one road (run number ``seed``) and keep a RoadState every ``every``
    frames: the start, then after frames every, 2*every, ... up to ``frames``."""
    _check_frames(frames, every)
    sim, policy = _new_sim(policy, seed, config, config_kwargs)
    states = [snapshot(sim)]
    with np.errstate(divide="ignore", invalid="ignore"):
        for f in range(1, frames + 1):
            sim.frame(policy)
            if f % every == 0:
                states.append(snapshot(sim))
    return states


def animate(policy, frames: int = 300, overlay=None, seed: int = 1, *, every: int = 2,
            interval: float | None = None, config=None, **config_kwargs):
    """A ``matplotlib.animation.FuncAnimation`` of ``policy`` driving one road.

    frames: simulated frames; every: frames per picture (the game runs at 30 frames a second,
    so interval defaults to real time, 1000*every/30 ms). In a notebook show it with
    ``IPython.display.HTML(anim.to_jshtml())``; save it with ``anim.save("x.gif")``.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation

    overlay = check_overlay(overlay)
    states = simulate(policy, frames, seed, every=every, config=config, **config_kwargs)
    fig = plt.figure(figsize=(2.4, 8.0), dpi=80)
    ax = fig.add_axes((0.02, 0.01, 0.96, 0.90))
    plt.close(fig)  # do not also show the empty figure in a notebook

    def update(i):
        draw_road(states[i], overlay=overlay, ax=ax)
        return []

    update(0)
    return FuncAnimation(fig, update, frames=len(states),
                         interval=interval if interval is not None else 1000 * every / 30,
                         blit=False, repeat=False)


def save_gif(policy, path, frames: int = 300, overlay=None, seed: int = 1, *, every: int = 2,
             config=None, **config_kwargs) -> Path:
    """Write a GIF of ``policy`` driving (Pillow), real time at 30/every pictures a second."""
    from matplotlib.animation import PillowWriter

    path = Path(path)
    _check_frames(frames, every)
    anim = animate(policy, frames, overlay, seed, every=every, config=config, **config_kwargs)
    anim.save(str(path), writer=PillowWriter(fps=max(1, round(30 / every))))
    return path


def player(policy, frames: int = 300, overlay=None, seed: int = 1, *, every: int = 2,
           static: bool | None = None, config=None, **config_kwargs):
    """An ipywidgets player of ``policy`` driving: play / pause, a frame slider, an overlay
    dropdown. Without a notebook kernel (or ipywidgets), or with ``static=True``, returns a
    static matplotlib Figure of the first picture instead."""
    overlay = check_overlay(overlay)
    states = simulate(policy, frames, seed, every=every, config=config, **config_kwargs)
    if static is None:
        from coursekit.display import in_notebook

        static = not in_notebook()
    widgets = None
    if not static:
        try:
            import ipywidgets as widgets
        except ImportError:  # pragma: no cover - ipywidgets is a dependency
            widgets = None
    if widgets is None:
        fig, ax = _figure()
        draw_road(states[0], overlay=overlay, ax=ax)
        return fig

    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from coursekit.display import PicturePlayer

    fig, ax = _figure()
    canvas = FigureCanvasAgg(fig)
    cache: dict = {}

    def png(i, overlay):
        key = (i, overlay)
        if key not in cache:
            draw_road(states[i], overlay=None if overlay == "none" else overlay, ax=ax)
            buf = io.BytesIO()
            canvas.print_png(buf)
            cache[key] = buf.getvalue()
        return cache[key]

    # "none", not None: a Dropdown whose value is None shows an empty box
    choose = widgets.Dropdown(options=["none", *OVERLAYS], value=overlay or "none",
                              description="overlay")
    box = PicturePlayer(png, len(states), int(1000 * every / 30), {"overlay": choose})
    box.states = states  # for inspection
    return box
