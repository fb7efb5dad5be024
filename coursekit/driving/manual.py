"""Manual driving from a notebook, to record a "human" demonstration (like the Udacity
simulator's training mode).

``drive_manually(env=None, **env_options)`` shows the car's camera and the track from above,
a steering slider (-1 full right ... +1 full left; keys: click the slider, then the arrow
keys), buttons to steer left / straight / right, and a play button that runs the simulation
in real time (20 steps a second). Every step is recorded in the returned ``Demonstration``:
the observation the car saw, the steering you gave and the expert's steering in that state
(for comparison, or for DAgger). When the car leaves the road, the episode restarts.

``Demonstration.step(steering)`` is the same step without widgets (used by the tests, and by
any other input device); ``arrays()`` returns the recording as numpy arrays.
"""

from __future__ import annotations

import numpy as np

from coursekit.driving.env import DrivingEnv
from coursekit.driving.expert import expert_steering

__all__ = ["Demonstration", "drive_manually"]


class Demonstration:
    """Steps of one env driven by hand, recorded (see the module docstring)."""

    def __init__(self, env: DrivingEnv | None = None, seed: int = 0, **env_options):
        if env is None:
            env_options.setdefault("render_mode", "rgb_array")
            env = DrivingEnv(**env_options)
        elif env_options:
            raise ValueError("give either an env or options for a new DrivingEnv, not both")
        self.env = env
        self.observations, self.actions, self.expert_actions, self.rewards = [], [], [], []
        self.episode_ends: list[int] = []  # indices of the steps that ended an episode
        self.obs, _ = env.reset(seed=seed)

    def step(self, steering: float):
        """Drive one step with ``steering`` in [-1, 1] and record it; restarts the episode
        when it ends. Returns (reward, done)."""
        steering = float(steering)
        if not np.isfinite(steering):
            raise ValueError(f"steering must be a finite number in [-1, 1], got {steering!r}")
        self.observations.append(self.obs)
        self.expert_actions.append(float(expert_steering(self.env)[0]))
        self.actions.append(float(np.clip(steering, -1, 1)))
        self.obs, reward, terminated, truncated, _ = self.env.step(
            np.array([steering], dtype=np.float32))
        self.rewards.append(reward)
        done = terminated or truncated
        if done:
            self.episode_ends.append(len(self.actions) - 1)
            self.obs, _ = self.env.reset()
        return reward, done

    def __len__(self):
        return len(self.actions)

    def arrays(self) -> dict:
        """observations (T, ...), actions (T,), expert_actions (T,), rewards (T,)."""
        return {"observations": np.array(self.observations),
                "actions": np.array(self.actions, dtype=np.float32),
                "expert_actions": np.array(self.expert_actions, dtype=np.float32),
                "rewards": np.array(self.rewards)}


def drive_manually(env: DrivingEnv | None = None, seed: int = 0, **env_options):
    """Notebook widgets to drive ``env`` by hand (see the module docstring); returns
    ``(widget, demonstration)``: display the widget, read the recording afterwards."""
    import io

    import ipywidgets as widgets
    from PIL import Image

    from coursekit.driving.render import frame_image

    demo = Demonstration(env, seed=seed, **env_options)
    env = demo.env
    steer = widgets.FloatSlider(value=0.0, min=-1.0, max=1.0, step=0.05,
                                description="steering", readout_format="+.2f")
    left = widgets.Button(description="left")
    straight = widgets.Button(description="straight")
    right = widgets.Button(description="right")
    clock = widgets.Play(interval=int(1000 * env.sim.params.dt), min=0, max=10**9, step=1,
                         description="drive")
    view = widgets.Image(format="png")
    status = widgets.Label()

    def nudge(delta):
        return lambda _: setattr(steer, "value", float(np.clip(steer.value + delta, -1, 1)))

    left.on_click(nudge(+0.25))
    right.on_click(nudge(-0.25))
    straight.on_click(lambda _: setattr(steer, "value", 0.0))

    def refresh():
        buf = io.BytesIO()
        Image.fromarray(frame_image(env)).save(buf, format="png")
        view.value = buf.getvalue()
        status.value = (f"{len(demo)} steps recorded, {len(demo.episode_ends)} episodes ended; "
                        f"distance {env.sim.distance[0]:.0f} m")

    def tick(_):
        demo.step(steer.value)
        if len(demo) % 2 == 0:  # redraw at 10 pictures a second
            refresh()

    clock.observe(tick, names="value")
    refresh()
    ui = widgets.VBox([widgets.HBox([clock, left, straight, right]), steer, view, status])
    return ui, demo
