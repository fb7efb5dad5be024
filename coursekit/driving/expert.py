"""The expert driver: pure pursuit on the track's centre line, for demonstrations and DAgger.

Pure pursuit (Coulter, *Implementation of the Pure Pursuit Path Tracking Algorithm*, CMU-RI-
TR-92-01, 1992): pick the goal point on the centre line a look-ahead distance ``L_d`` ahead,
and steer the rear axle onto the circular arc through it. With alpha the angle between the
car's heading and the line from the rear axle to the goal point, at distance l from it, the
arc's curvature is 2 sin(alpha) / l, and for the bicycle model (wheelbase L) the front wheel
angle is::

    delta = arctan(2 L sin(alpha) / l)

The command is delta / max_steer, clipped to [-1, 1]. The look-ahead grows with speed,
``L_d = max(min_lookahead, lookahead_time * v)`` (defaults 4 m and 0.5 s: 5 m at 10 m/s).

``expert_steering(sim_or_env)`` is a *function of the car state*: it labels whatever state the
cars are in, which is what DAgger needs (Ross, Gordon and Bagnell, 2011): the learner drives,
the expert says what it would have done. It returns one command per car, shape (n_cars,)
(for a ``DrivingEnv``, shape (1,), directly usable as its action).

``ExpertDriver(noise=..., swerve_prob=..., seed=...)`` is the expert as a driver for recording
demonstrations: it executes the expert's command plus Gaussian noise, and now and then a
*swerve* (a few steps of steering held to one side), after which the expert has to recover, so
demonstrations show how to get back to the centre (the recovery data of NVIDIA's PilotNet,
Bojarski et al. 2016, and DART, Laskey et al. 2017). Call ``driver(sim_or_env)`` for the
executed commands and ``expert_steering`` (or ``driver.label``) for the clean labels.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ExpertDriver", "expert_steering", "simulation_of"]


def simulation_of(obj):
    """The ``DrivingSim`` of a DrivingSim, a DrivingEnv or a VectorDrivingEnv (or wrapped)."""
    from coursekit.driving.sim import DrivingSim

    seen = obj
    for _ in range(16):
        if isinstance(obj, DrivingSim):
            return obj
        sim = getattr(obj, "sim", None)
        if isinstance(sim, DrivingSim):
            return sim
        if not hasattr(obj, "env") and not hasattr(obj, "unwrapped"):
            break
        obj = getattr(obj, "env", None) or obj.unwrapped
    raise ValueError(f"expected a DrivingSim or a driving environment, got {type(seen).__name__}")


def expert_steering(sim_or_env, min_lookahead: float = 4.0, lookahead_time: float = 0.5):
    """Pure-pursuit steering commands in [-1, 1] for every car (see the module docstring)."""
    sim = simulation_of(sim_or_env)
    p = sim.params
    ld = np.maximum(min_lookahead, lookahead_time * sim.v)
    c, s = np.cos(sim.psi), np.sin(sim.psi)
    rear_x, rear_y = sim.x - p.lr * c, sim.y - p.lr * s
    # The goal point: L_d ahead of the rear axle, measured along the centre line.
    gx, gy = sim.point_ahead(ld - p.lr)
    dx, dy = gx - rear_x, gy - rear_y
    dist = np.maximum(np.hypot(dx, dy), 1e-6)
    sin_alpha = (c * dy - s * dx) / dist  # sin of the goal's angle left of the heading
    delta = np.arctan(2 * p.wheelbase * sin_alpha / dist)
    cmd = np.clip(delta / p.max_steer, -1.0, 1.0)
    if sim is not sim_or_env and getattr(sim_or_env, "num_envs", None) is None:
        return cmd[:1].astype(np.float32)  # a single DrivingEnv: its action shape (1,)
    return cmd


class ExpertDriver:
    """The expert with noise and recovery manoeuvres (see the module docstring).

    noise: standard deviation of Gaussian noise added to the executed command; swerve_prob:
    probability per step and car of starting a swerve; swerve_steps: (min, max) its length in
    steps; swerve_steering: the command held during a swerve (its sign drawn at random);
    seed: for the noise and the swerves.
    """

    def __init__(self, noise: float = 0.0, swerve_prob: float = 0.0, swerve_steps=(4, 10),
                 swerve_steering: float = 0.6, seed=None, **pursuit):
        if not (np.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be a standard deviation >= 0, got {noise!r}")
        if not 0 <= swerve_prob <= 1:
            raise ValueError(f"swerve_prob must be a probability in [0, 1], got {swerve_prob!r}")
        lo, hi = swerve_steps
        if not 1 <= lo <= hi:
            raise ValueError(f"swerve_steps must be (min, max) with 1 <= min <= max, got "
                             f"{swerve_steps!r}")
        self.noise, self.swerve_prob = float(noise), float(swerve_prob)
        self.swerve_steps, self.swerve_steering = (int(lo), int(hi)), float(swerve_steering)
        self.pursuit = pursuit
        self.rng = np.random.default_rng(seed)
        self._left = None  # steps of swerve left per car
        self._dir = None

    def label(self, sim_or_env):
        """The clean expert commands (what to learn)."""
        return expert_steering(sim_or_env, **self.pursuit)

    def __call__(self, sim_or_env):
        """The executed commands: expert + noise, or a swerve."""
        cmd = np.asarray(self.label(sim_or_env), dtype=np.float64)
        n = cmd.shape[0]
        if self._left is None or len(self._left) != n:
            self._left, self._dir = np.zeros(n, dtype=np.int64), np.ones(n)
        if self.noise:
            cmd = cmd + self.noise * self.rng.standard_normal(n)
        if self.swerve_prob:
            start = (self._left == 0) & (self.rng.random(n) < self.swerve_prob)
            lo, hi = self.swerve_steps
            self._left = np.where(start, self.rng.integers(lo, hi + 1, size=n), self._left)
            self._dir = np.where(start, self.rng.choice([-1.0, 1.0], size=n), self._dir)
            swerving = self._left > 0
            cmd = np.where(swerving, self._dir * self.swerve_steering, cmd)
            self._left = np.maximum(self._left - 1, 0)
        return np.clip(cmd, -1.0, 1.0).astype(np.float32 if n == 1 else np.float64)
