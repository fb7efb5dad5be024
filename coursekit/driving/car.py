"""The car: a kinematic bicycle model, stepped for many cars at once.

Model (Rajamani, *Vehicle Dynamics and Control*, 2nd ed., sec. 2.2, the kinematic bicycle
model referred to the centre of gravity). The two front wheels and the two rear wheels are
lumped into one front and one rear wheel, which do not slip. With the front wheel angle
delta, the distances lf, lr from the centre of gravity to the front and rear axles, and the
speed v of the centre of gravity::

    beta   = arctan(lr / (lf + lr) * tan(delta))    slip angle at the centre of gravity
    dx/dt  = v cos(psi + beta)
    dy/dt  = v sin(psi + beta)
    dpsi/dt = v / lr * sin(beta)

integrated with the explicit Euler method at the time step ``dt`` (default 0.05 s, 20 steps a
second, the camera's frame rate). At 10 m/s a step moves the car 0.5 m.

Units and signs: metres, seconds, radians; psi is the heading counter-clockwise from +x.
**Positive steering turns left** (counter-clockwise), as positive curvature does: a steering
command u in [-1, 1] sets delta = u * max_steer. Commands outside [-1, 1] are clipped.

The throttle is fixed: every car drives at ``speed`` (default 10 m/s = 36 km/h), as in the
student project this lab follows. With ``speed_control=True`` (an environment option) a second
command a in [-1, 1] accelerates: v <- clip(v + a * max_accel * dt, min_speed, max_speed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CarParams", "bicycle_step"]


@dataclass(frozen=True)
class CarParams:
    """Car constants (m, s, rad). The defaults are a small car: wheelbase 2.6 m, maximum wheel
    angle 0.45 rad (26 degrees), so the tightest turn has a radius of about 5.5 m."""

    lf: float = 1.3  # centre of gravity to front axle (m)
    lr: float = 1.3  # centre of gravity to rear axle (m)
    max_steer: float = 0.45  # maximum front wheel angle (rad), steering command +-1
    speed: float = 10.0  # the constant speed, and the start speed with speed control (m/s)
    dt: float = 0.05  # time step (s)
    min_speed: float = 2.0  # with speed control (m/s)
    max_speed: float = 16.0  # with speed control (m/s)
    max_accel: float = 4.0  # with speed control: acceleration of command +1 (m/s^2)
    length: float = 4.2  # body, for drawing (m)
    body_width: float = 1.8  # body, for drawing (m)

    def __post_init__(self):
        for name in ("lf", "lr", "max_steer", "speed", "dt", "max_speed", "max_accel"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"CarParams.{name} must be a positive number, got {value!r}")
        if not 0 < self.min_speed <= self.speed <= self.max_speed:
            raise ValueError("CarParams needs 0 < min_speed <= speed <= max_speed, got "
                             f"{self.min_speed}, {self.speed}, {self.max_speed}")

    @property
    def wheelbase(self) -> float:
        return self.lf + self.lr

    @property
    def min_turn_radius(self) -> float:
        """Radius (m) of the circle the centre of gravity drives at full lock."""
        beta = np.arctan(self.lr / self.wheelbase * np.tan(self.max_steer))
        return float(self.lr / np.sin(beta))


def bicycle_step(params: CarParams, x, y, psi, v, steering):
    """One Euler step of the kinematic bicycle model for arrays of cars.

    steering: commands in [-1, 1] (already clipped), positive to the left. Returns the new
    (x, y, psi); psi is not wrapped (it is an angle, use it through cos and sin).
    """
    beta = np.arctan(np.tan(steering * params.max_steer) * (params.lr / params.wheelbase))
    course = psi + beta
    step = v * params.dt
    return (x + step * np.cos(course), y + step * np.sin(course),
            psi + step * np.sin(beta) * (1 / params.lr))
