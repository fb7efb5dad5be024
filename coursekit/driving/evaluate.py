"""Evaluating a driver: one car per track from the start line, driven until it has done its
laps, left the road or run out of steps; the :class:`~.metrics.DrivingMetrics` per track.

``driver(sim) -> steering (n_cars,)`` sees the whole simulation (an expert, a policy's
``driver()``, or anything :func:`~.render.as_driver` accepts); all tracks drive in one
simulation, so evaluating on 8 held-out tracks costs about as much as on one.
"""

from __future__ import annotations

from coursekit.driving.metrics import DrivingMetrics
from coursekit.driving.sim import DrivingSim

__all__ = ["evaluate"]


def evaluate(driver, tracks, max_laps: float = 1.0, max_steps: int = 5000, seed: int = 0,
             start: str = "line") -> DrivingMetrics:
    """Drive one car per track with ``driver(sim) -> steering (n_cars,)`` (all cars in one
    simulation) until every car has driven ``max_laps`` laps, left the road or used
    ``max_steps`` steps; returns the metrics, one entry per track."""
    from coursekit.driving.render import as_driver  # matplotlib: only when evaluating

    drive = as_driver(driver, seed)
    sim = DrivingSim(tracks, max_steps=max_steps, max_laps=max_laps)
    sim.reset(seed=seed, start=start)
    while not sim.done.all():
        sim.step(drive(sim))
    return sim.metrics()
