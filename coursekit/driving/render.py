"""Seeing the driving: the track from above with the car and its trail, next to its camera.

The top view draws the painted ground itself (``ground.py``: grass, asphalt, edge lines,
dashed centre line, start line), so it shows exactly what the camera samples; x to the right,
y up, metres. The car is a rectangle (``CarParams.length`` x ``body_width``) pointing along
its heading. The camera image is drawn as the learner gets it (row 0 at the top).

API
---
``draw(sim_or_env, car=0, trail=None, camera=None, zoom=None)``  a matplotlib Figure.
``frame_image(sim_or_env, car=0, trail=None, ...)``  the same as an RGB uint8 array (H, W, 3).
``record(driver="expert", track="oval", steps=400, seed=0)``  drive one car: a ``Recording``
    (poses, steering, camera images, metrics).
``animate(recording, every=2)``  a ``matplotlib.animation.FuncAnimation``; in a notebook
    ``IPython.display.HTML(anim.to_jshtml())``.
``player(recording, every=2)``  an ipywidgets player (play / pause / slider); a static figure
    without a notebook kernel.
``save_gif(path, driver="expert", track="oval", steps=400, every=2)``  what
    ``coursekit driving watch`` does (Pillow, through matplotlib's ``PillowWriter``).

A driver is "expert" (pure pursuit), "noisy-expert" (noise and swerves, see ``expert.py``),
"straight" (steering 0), or a callable ``driver(sim) -> steering`` of shape (n_cars,).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coursekit.driving.camera import Camera
from coursekit.driving.expert import ExpertDriver, expert_steering, simulation_of
from coursekit.driving.ground import _painted
from coursekit.driving.sim import DrivingSim

__all__ = ["DRIVERS", "Recording", "animate", "as_driver", "draw", "frame_image", "player",
           "record", "save_gif"]

DRIVERS = ("expert", "noisy-expert", "straight")


def as_driver(driver, seed: int = 0):
    """A callable ``driver(sim) -> steering`` from a name in DRIVERS or a callable."""
    if callable(driver):
        return driver
    if driver == "expert":
        return expert_steering
    if driver == "noisy-expert":
        return ExpertDriver(noise=0.1, swerve_prob=0.02, seed=seed)
    if driver == "straight":
        return lambda sim: np.zeros(sim.n_cars)
    raise ValueError(f"driver must be one of {', '.join(DRIVERS)} or a callable, got "
                     f"{driver!r}")


def _car_outline(x, y, psi, length, width):
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    c, s = np.cos(psi), np.sin(psi)
    return np.column_stack([x + c * corners[:, 0] - s * corners[:, 1],
                            y + s * corners[:, 0] + c * corners[:, 1]])


def _draw_top(ax, sim, car, trail, zoom):
    from matplotlib.patches import Polygon

    track_index = int(sim.track[car])
    ground = _painted(sim.world.tracks[track_index])
    ax.imshow(ground.gray, cmap="gray", vmin=0, vmax=255, origin="lower",
              extent=ground.extent, interpolation="nearest")
    if trail is not None and len(trail):
        trail = np.asarray(trail)
        ax.plot(trail[:, 0], trail[:, 1], color="tab:orange", lw=1.2)
    p = sim.params
    body = Polygon(_car_outline(sim.x[car], sim.y[car], sim.psi[car], p.length, p.body_width),
                   closed=True, color="tab:red", zorder=3)
    ax.add_patch(body)
    pts = sim.world.tracks[track_index].points
    if zoom is None:
        lo, hi = pts.min(axis=0) - 10, pts.max(axis=0) + 10
    else:
        lo = np.array([sim.x[car], sim.y[car]]) - zoom
        hi = lo + 2 * zoom
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    return body


def draw(sim_or_env, car: int = 0, trail=None, camera: Camera | None = None, zoom=None,
         fig=None):
    """The track from above (the car, its ``trail`` of (x, y) points) and the car's camera
    image side by side; a matplotlib Figure. zoom: half-width (m) of a view around the car,
    None for the whole track. camera: the env's camera if it has one, else ``Camera()``."""
    import matplotlib.pyplot as plt

    sim = simulation_of(sim_or_env)
    if camera is None:
        obs = getattr(sim_or_env, "observer", None)
        camera = obs if isinstance(obs, Camera) else Camera()
    if trail is None and hasattr(sim_or_env, "trail"):
        trail = sim_or_env.trail
    if fig is None:
        fig = plt.figure(figsize=(8.0, 4.0))
    fig.clear()
    top = fig.add_axes((0.01, 0.02, 0.48, 0.9))
    cam = fig.add_axes((0.52, 0.25, 0.47, 0.5))
    _draw_top(top, sim, car, trail, zoom)
    img = camera.observe(sim)[car]
    if img.ndim == 3:  # side cameras: left | centre | right
        img = np.hstack(list(img))
    cam.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    cam.set_xticks([])
    cam.set_yticks([])
    m = sim.metrics()
    top.set_title(f"{sim.world.tracks[int(sim.track[car])].name}: {m.distance[car]:.0f} m, "
                  f"lap {m.laps[car]}, offset {sim.lateral[car]:+.2f} m", fontsize=9)
    cam.set_title(f"camera {img.shape[0]}x{img.shape[1]}, steering {sim.steering[car]:+.2f}",
                  fontsize=9)
    return fig


def frame_image(sim_or_env, car: int = 0, trail=None, camera: Camera | None = None,
                zoom=None, dpi: int = 80) -> np.ndarray:
    """``draw(...)`` as an RGB uint8 array (H, W, 3)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 4.0), dpi=dpi)
    FigureCanvasAgg(fig)
    draw(sim_or_env, car, trail, camera, zoom, fig=fig)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


@dataclass
class Recording:
    """One car driven for some steps: its poses (T+1,), the commands (T,), camera images
    (T+1, H, W) uint8, and the episode's metrics. ``sim`` is the simulation at the end."""

    sim: DrivingSim
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    steering: np.ndarray
    images: np.ndarray
    lateral: np.ndarray
    metrics: object

    def __len__(self):
        return len(self.x)


def record(driver="expert", track="oval", steps: int = 400, seed: int = 0,
           camera: Camera | None = None, start: str = "line") -> Recording:
    """Drive one car with ``driver`` on ``track`` for up to ``steps`` steps (less if it
    leaves the road) and record it."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    camera = camera if camera is not None else Camera()
    sim = DrivingSim([track], n_cars=1, max_steps=int(steps))
    sim.reset(seed=seed, start=start)
    drive = as_driver(driver, seed)
    xs, ys, psis, steer, imgs, lats = [sim.x[0]], [sim.y[0]], [sim.psi[0]], [], [], \
        [sim.lateral[0]]
    imgs.append(camera.observe(sim)[0])
    while not sim.done[0]:
        u = np.asarray(drive(sim), dtype=np.float64).reshape(1)
        sim.step(u)
        xs.append(sim.x[0])
        ys.append(sim.y[0])
        psis.append(sim.psi[0])
        steer.append(sim.steering[0])
        lats.append(sim.lateral[0])
        imgs.append(camera.observe(sim)[0])
    return Recording(sim, np.array(xs), np.array(ys), np.array(psis), np.array(steer),
                     np.array(imgs), np.array(lats), sim.metrics())


def _frames(recording: Recording, every: int):
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    return np.arange(0, len(recording), every)


def _moving_figure(recording: Recording, every: int):
    """A figure of the recording and ``update(k)`` that shows its k-th picture."""
    import matplotlib.pyplot as plt

    frames = _frames(recording, every)
    sim = recording.sim
    p = sim.params
    fig = plt.figure(figsize=(8.0, 4.0), dpi=80)
    plt.close(fig)  # do not also show the still figure in a notebook
    top = fig.add_axes((0.01, 0.02, 0.48, 0.9))
    cam = fig.add_axes((0.52, 0.25, 0.47, 0.5))
    body = _draw_top(top, sim, 0, None, None)
    (line,) = top.plot([], [], color="tab:orange", lw=1.2)
    image = cam.imshow(recording.images[0], cmap="gray", vmin=0, vmax=255,
                       interpolation="nearest")
    cam.set_xticks([])
    cam.set_yticks([])
    title = cam.set_title("", fontsize=9)

    def update(k):
        i = frames[k]
        body.set_xy(_car_outline(recording.x[i], recording.y[i], recording.psi[i], p.length,
                                 p.body_width))
        line.set_data(recording.x[:i + 1], recording.y[:i + 1])
        image.set_data(recording.images[i])
        u = recording.steering[i - 1] if i > 0 else 0.0
        title.set_text(f"t = {i * p.dt:.1f} s, steering {u:+.2f}, offset "
                       f"{recording.lateral[i]:+.2f} m")
        return [body, line, image, title]

    update(0)
    return fig, update, frames


def animate(recording: Recording, every: int = 2, interval: float | None = None):
    """A FuncAnimation of a Recording: the car moving along its trail, and its camera.
    interval defaults to real time (1000 * every * dt ms)."""
    from matplotlib.animation import FuncAnimation

    fig, update, frames = _moving_figure(recording, every)
    p = recording.sim.params
    return FuncAnimation(fig, update, frames=len(frames),
                         interval=interval if interval is not None else 1000 * every * p.dt,
                         blit=False, repeat=False)


def save_gif(path, driver="expert", track="oval", steps: int = 400, every: int = 2,
             seed: int = 0, camera: Camera | None = None) -> Path:
    """Write a GIF of ``driver`` on ``track`` (real time, 1 / (every * dt) frames a second)."""
    from matplotlib.animation import PillowWriter

    path = Path(path)
    rec = record(driver, track, steps, seed, camera)
    anim = animate(rec, every)
    fps = max(1, round(1 / (every * rec.sim.params.dt)))
    anim.save(str(path), writer=PillowWriter(fps=fps))
    return path


def player(recording: Recording, every: int = 2, static: bool | None = None):
    """An ipywidgets player of a Recording (play / pause, a step slider). Without a notebook
    kernel, or with ``static=True``, returns the figure of the last step instead."""
    import matplotlib.pyplot as plt

    frames = _frames(recording, every)
    if static is None:
        from coursekit.display import in_notebook

        static = not in_notebook()
    if static:
        fig = plt.figure(figsize=(8.0, 4.0))
        plt.close(fig)
        return draw(recording.sim, trail=np.column_stack([recording.x, recording.y]), fig=fig)
    import io

    from coursekit.display import PicturePlayer

    fig, update, frames = _moving_figure(recording, every)

    def png(k):
        update(k)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=80)
        return buf.getvalue()

    return PicturePlayer(png, len(frames), int(1000 * every * recording.sim.params.dt))
