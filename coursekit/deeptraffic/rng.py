"""The Park-Miller "minimal standard" generator that the original DeepTraffic game uses.

Park & Miller (1988), *Random number generators: good ones are hard to find*: the state is an
integer g in [1, 2**31 - 2]; one step is ``g = 16807 * g mod (2**31 - 1)`` and a uniform draw
is ``U = (g - 1) / (2**31 - 2)``, in [0, 1). Seeding with s sets ``g = s mod (2**31 - 1)``
with JavaScript's remainder (the sign of s), and adds ``2**31 - 2`` when that is <= 0.

Every number here is exact: states are int64 (a product of two states is below 2**62), and the
division producing U is the same IEEE double division as the original's, so the draws are
bit-for-bit those of the game.

The simulation keeps one state per road in an int64 array and draws from all roads at once:
``state * 16807**k mod m`` is the k-th next state, so a block of k draws per road is a single
vectorised product with the precomputed powers ``POWERS``. The remainder is taken by folding
(``_mod``), which numpy does about twice as fast as its integer ``%``; ``step`` and ``uniform``
are the same arithmetic on Python integers, for the few draws that are taken one at a time.
"""

from __future__ import annotations

from bisect import bisect_left
from numbers import Integral

import numpy as np

__all__ = [
    "MODULUS",
    "MULTIPLIER",
    "POWERS",
    "DrawTable",
    "ParkMiller",
    "advance",
    "next_states",
    "seed_state",
    "step",
    "to_uniform",
    "uniform",
]

MODULUS = 2_147_483_647  # 2**31 - 1, a prime
MULTIPLIER = 16_807  # 7**5, a primitive root of MODULUS
_MAX_POWER = 256  # more draws than one frame of one road can ever need (at most 80)

# POWERS[k] = 16807**k mod m: a state times POWERS[k] (mod m) is that state k steps later.
POWERS = np.empty(_MAX_POWER + 1, dtype=np.int64)
POWERS[0] = 1
for _k in range(1, _MAX_POWER + 1):
    POWERS[_k] = POWERS[_k - 1] * MULTIPLIER % MODULUS


def seed_state(seed) -> int:
    """The generator state after seeding with the integer ``seed``, as the original seeds it."""
    if isinstance(seed, bool) or not isinstance(seed, Integral):
        raise TypeError(f"a Park-Miller seed must be an integer, got {seed!r}")
    seed = int(seed)
    g = abs(seed) % MODULUS
    if seed < 0:  # JavaScript's % keeps the sign of the dividend
        g = -g
    if g <= 0:
        g += MODULUS - 1
    return g


def to_uniform(states):
    """Uniform draws in [0, 1) from generator states (an int or an int64 array)."""
    return (np.asarray(states, dtype=np.float64) - 1.0) / (MODULUS - 1)


def step(state: int) -> int:
    """The state after one draw, for a Python integer state."""
    return state * MULTIPLIER % MODULUS


def uniform(state: int) -> float:
    """The uniform draw of a Python integer state. Python's int / int is the correctly rounded
    quotient, the same double as the original's (and ``to_uniform``'s) float division."""
    return (state - 1) / (MODULUS - 1)


def _mod(x: np.ndarray, scratch: np.ndarray | None = None) -> np.ndarray:
    """``x mod (2**31 - 1)`` in place, for int64 ``x`` with 0 < x < 2**62 and x not a multiple
    of the modulus (true for a product of a state and a power of the multiplier).

    Since 2**31 = 1 (mod 2**31 - 1), x = hi*2**31 + lo leaves the remainder hi + lo. The first
    fold gives a number below 2**32 - 1, the second one below 2**31, which is the remainder
    (it cannot be 2**31 - 1 itself: that would mean x = 0 mod m).
    """
    hi = np.empty_like(x) if scratch is None else scratch
    for _ in range(2):
        np.right_shift(x, 31, out=hi)
        x &= MODULUS
        x += hi
    return x


def next_states(states: np.ndarray, k: int, out: np.ndarray | None = None,
                scratch: np.ndarray | None = None) -> np.ndarray:
    """The next ``k`` states of every generator in ``states`` (shape (n,)): shape (n, k).

    ``out`` and ``scratch`` (int64, shape (n, k)) avoid allocating in a hot loop."""
    product = np.multiply(states[:, None], POWERS[1:k + 1], out=out)
    if product.size < 1024:  # small: one call of % costs less than the six of _mod
        return np.remainder(product, MODULUS, out=product)
    return _mod(product, scratch)


def advance(states: np.ndarray, counts) -> np.ndarray:
    """The states after ``counts`` more draws (an int or one count per generator)."""
    counts = np.asarray(counts)
    if counts.size and counts.max() > _MAX_POWER:  # jump ahead: 16807**n mod m
        mult = np.array([pow(MULTIPLIER, int(n), MODULUS) for n in counts.ravel()],
                        dtype=np.int64).reshape(counts.shape)
        return states * mult % MODULUS
    return states * POWERS[counts] % MODULUS


class ParkMiller:
    """One Park-Miller stream, for scalar use (tests, the game's load-time draws)."""

    def __init__(self, seed=1):
        self.state = seed_state(seed)

    def seed(self, seed) -> None:
        self.state = seed_state(seed)

    def random(self) -> float:
        """The next uniform draw in [0, 1)."""
        self.state = step(self.state)
        return uniform(self.state)

    def uniforms(self, n: int) -> np.ndarray:
        """The next ``n`` uniform draws, as a float64 array."""
        return np.array([self.random() for _ in range(n)], dtype=np.float64)


class DrawTable:
    """One stream's states computed ahead, a block of draws at a time (for one road, in Python).

    ``state(n)`` is the state of draw n (0, 1, ...: draw 0 is the first after ``start``),
    ``first_above(n)`` the first draw at or after n whose state exceeds ``threshold``, and
    ``after(n)`` the stream's state once n draws have been taken. A block is one vectorised
    product ``start * 16807**k mod m`` (the powers are computed once, ``_block_powers``).

    exact mode's lane-change draws use it: only a state above ``config.LANE_CHANGE_STATE``
    can start a lane change, and most frames have none, so their draws are skipped at once.
    """

    BLOCK = 1 << 16  # about 1.5 runs of 2000 frames

    def __init__(self, start: int, threshold: int):
        self.start, self.threshold = int(start), int(threshold)
        self._blocks: list[np.ndarray] = []
        self._above: list[int] = []
        self._extend()

    def _extend(self) -> None:
        last = int(self._blocks[-1][-1]) if self._blocks else self.start
        block = last * _block_powers() % MODULUS
        offset = len(self._blocks) * self.BLOCK
        self._above += (np.flatnonzero(block > self.threshold) + offset).tolist()
        self._blocks.append(block)

    def state(self, n: int) -> int:
        """The state of draw n (the stream's state right after it)."""
        b, i = divmod(n, self.BLOCK)
        while b >= len(self._blocks):
            self._extend()
        return int(self._blocks[b][i])

    def first_above(self, n: int) -> int:
        """The first draw at or after n whose state is above the threshold."""
        while not self._above or self._above[-1] < n:
            self._extend()
        return self._above[bisect_left(self._above, n)]

    def after(self, n: int) -> int:
        """The stream's state after n draws (``start`` for n = 0)."""
        return self.state(n - 1) if n else self.start


_POWERS_BLOCK: list = []


def _block_powers() -> np.ndarray:
    """16807**k mod m for k = 1 .. DrawTable.BLOCK, int64 (computed once, 256 at a time)."""
    if not _POWERS_BLOCK:
        out = np.empty(DrawTable.BLOCK, dtype=np.int64)
        step = _MAX_POWER
        out[:step] = POWERS[1:step + 1]
        for lo in range(step, DrawTable.BLOCK, step):
            out[lo:lo + step] = out[lo - 1] * POWERS[1:step + 1] % MODULUS
        _POWERS_BLOCK.append(out)
    return _POWERS_BLOCK[0]
