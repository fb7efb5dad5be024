"""Schedules: values (exploration rate epsilon, step size alpha, ...) that change with a count.

A schedule is a small object called with a count ``t = 0, 1, 2, ...`` (an int or an integer
array, for example the episode number or the environment step) that returns the value at that
count. Tabular methods (:mod:`coursekit.tabular`) count episodes; deep RL counts steps. A plain
Python function ``f(t)`` works wherever a schedule is expected.

* :class:`Constant` -- the same value for every t.
* :class:`Linear` -- from ``start`` to ``end`` in ``duration`` counts, then stays at ``end``
  (the epsilon schedule of DQN, Mnih et al. 2015).
* :class:`Exponential` -- ``end + (start - end) * rate**t``: a geometric decay towards ``end``.
* :class:`VisitCount` -- the step size ``1 / n**power`` of the n-th update of a state-action
  pair (Sutton & Barto section 2.5; ``power = 1`` is the sample average, eq. 2.3).

>>> Linear(1.0, 0.1, duration=10)([0, 5, 10, 20])
array([1.  , 0.55, 0.1 , 0.1 ])
>>> VisitCount()([1, 2, 4])
array([1.  , 0.5 , 0.25])
"""

from __future__ import annotations

from numbers import Integral, Real
from typing import Callable, Union

import numpy as np

__all__ = ["Schedule", "Constant", "Linear", "Exponential", "VisitCount", "as_schedule",
           "schedule_values"]


def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(value):
        raise TypeError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _counts(t) -> np.ndarray:
    t = np.asarray(t)
    whole = np.issubdtype(t.dtype, np.integer) or (
        np.issubdtype(t.dtype, np.floating) and bool(np.all(t == np.round(t))))
    if t.dtype == bool or not whole:
        raise TypeError(f"a schedule is called with integer counts t = 0, 1, 2, ...; got {t!r}")
    if np.any(t < 0):
        raise ValueError(f"counts must be >= 0, got {t!r}")
    return t


def _result(values: np.ndarray, t) -> float | np.ndarray:
    """A float for a scalar count, an array for an array of counts."""
    return float(values) if np.ndim(t) == 0 else values


class Schedule:
    """Base class: ``schedule(t)`` is the value at count ``t`` (int -> float, array -> array).

    ``per_visit`` is False for schedules indexed by a global count (episodes or steps) and True
    for :class:`VisitCount`, whose count is the number of updates of one state-action pair.
    """

    per_visit = False

    def __call__(self, t):
        raise NotImplementedError

    def __repr__(self):
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items())
        return f"{type(self).__name__}({fields})"


class Constant(Schedule):
    """The same ``value`` at every count (a constant epsilon or step size)."""

    def __init__(self, value: float):
        self.value = _number("value", value)

    def __call__(self, t):
        t = _counts(t)
        return _result(np.full(np.shape(t), self.value), t)


class Linear(Schedule):
    """``start + (end - start) * min(t, duration) / duration``: a straight line from ``start`` at
    t = 0 to ``end`` at t = ``duration``, constant afterwards."""

    def __init__(self, start: float, end: float, duration: int):
        self.start, self.end = _number("start", start), _number("end", end)
        if isinstance(duration, bool) or not isinstance(duration, Integral) or duration < 1:
            raise ValueError(f"duration must be a positive integer count, got {duration!r}")
        self.duration = int(duration)

    def __call__(self, t):
        t = _counts(t)
        fraction = np.minimum(t, self.duration) / self.duration
        return _result(self.start + (self.end - self.start) * fraction, t)


class Exponential(Schedule):
    """``end + (start - end) * rate**t``: starts at ``start`` and decays geometrically towards
    ``end`` (default 0) by the factor ``rate`` in (0, 1] per count."""

    def __init__(self, start: float, rate: float, end: float = 0.0):
        self.start, self.end = _number("start", start), _number("end", end)
        self.rate = _number("rate", rate)
        if not 0.0 < self.rate <= 1.0:
            raise ValueError(f"rate must be in (0, 1] (a decay factor per count), got {rate}")

    def __call__(self, t):
        t = _counts(t)
        return _result(self.end + (self.start - self.end) * self.rate ** t, t)


class VisitCount(Schedule):
    """Step size ``alpha_n = 1 / n**power`` for the n-th update (n = 1, 2, ...) of a pair (s, a).

    With ``power = 1`` each Q(s, a) is the sample average of its targets (Sutton & Barto eq. 2.3).
    The stochastic-approximation conditions ``sum alpha_n = inf, sum alpha_n**2 < inf`` (S&B
    eq. 2.7), under which tabular Q-learning converges to Q* (Watkins & Dayan 1992), hold for
    ``power`` in (0.5, 1]. Values lie in (0, 1]; the first update has step size 1.
    """

    per_visit = True

    def __init__(self, power: float = 1.0):
        self.power = _number("power", power)
        if not 0.0 < self.power <= 1.0:
            raise ValueError(f"power must be in (0, 1] so that step sizes lie in (0, 1], got "
                             f"{power} (Robbins-Monro conditions need 0.5 < power <= 1)")

    def __call__(self, n):
        n = _counts(n)
        if np.any(n < 1):
            raise ValueError(f"visit counts start at 1 (the first update), got {n!r}")
        n = n.astype(np.float64)
        return _result(1.0 / n if self.power == 1.0 else n ** -self.power, n)


ScheduleLike = Union[float, Schedule, Callable[[int], float]]


def as_schedule(value: ScheduleLike) -> Schedule | Callable[[int], float]:
    """A number becomes :class:`Constant`; schedules and callables are returned unchanged."""
    if isinstance(value, Schedule) or (callable(value) and not isinstance(value, Real)):
        return value
    return Constant(value)


def schedule_values(schedule: ScheduleLike, n: int) -> np.ndarray:
    """The values at counts ``0 .. n-1``, shape (n,), float64 (vectorised for :class:`Schedule`
    objects; a plain function is called once per count)."""
    schedule = as_schedule(schedule)
    t = np.arange(n)
    if isinstance(schedule, Schedule):
        values = np.asarray(schedule(t), dtype=np.float64)
    else:
        values = np.array([schedule(int(i)) for i in t], dtype=np.float64)
    if values.shape != (n,):
        raise ValueError(f"schedule {schedule!r} must return one number per count, "
                         f"got shape {values.shape} for {n} counts")
    return values
