"""Episode metrics of a driver: how far, how many laps, how centred, how smooth.

``DrivingMetrics.of(sim)`` reads them off a ``DrivingSim`` (arrays, one entry per car):

* ``distance``: progress along the centre line (m) in the episode;
* ``laps``: completed laps (distance / track length, rounded down);
* ``mean_abs_offset``: mean |lateral offset| from the centre line over the steps (m);
* ``steering_smoothness``: mean |change of the steering command| from one step to the next
  (command units per step; the wheels start straight; 0 for a steady hand, high for a
  driver that weaves);
* ``steps``: steps driven; ``off_road``: whether the episode ended by leaving the road.

``summary()`` gives the means over cars as a dict of floats, for printing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DrivingMetrics"]


@dataclass
class DrivingMetrics:
    distance: np.ndarray
    laps: np.ndarray
    mean_abs_offset: np.ndarray
    steering_smoothness: np.ndarray
    steps: np.ndarray
    off_road: np.ndarray

    @classmethod
    def of(cls, sim) -> DrivingMetrics:
        steps = np.maximum(sim.steps, 1)
        return cls(distance=sim.distance.copy(), laps=sim.laps,
                   mean_abs_offset=sim.abs_lateral_sum / steps,
                   steering_smoothness=sim.abs_dsteer_sum / steps,
                   steps=sim.steps.copy(), off_road=sim.off_road.copy())

    def summary(self) -> dict:
        """Means over cars (``off_road``: the fraction of cars that left the road)."""
        return {name: float(np.mean(getattr(self, name))) for name in
                ("distance", "laps", "mean_abs_offset", "steering_smoothness", "steps",
                 "off_road")}

    def __str__(self):
        m = self.summary()
        return (f"{m['distance']:.0f} m, {m['laps']:.2f} laps, mean |offset| "
                f"{m['mean_abs_offset']:.2f} m, steering change {m['steering_smoothness']:.3f}"
                f"/step, {m['steps']:.0f} steps, off road {100 * m['off_road']:.0f}%")
