"""Benchmark: vectorised value iteration (coursekit.mdp) against a plain "aima-python" version.

Run from the repository root::

    .venv/bin/python benchmarks/bench_planning.py           # the full benchmark (about 15 s)
    .venv/bin/python benchmarks/bench_planning.py --quick   # tiny sizes, a smoke test

What it measures
----------------
* Grid worlds: the AIMA 4x3 ``robot_in_a_room()`` and random 30x30 / 100x100 layouts (about 10 %
  walls, +1 in the top-right corner, -1 at a random cell, start in the bottom-left corner, step
  reward -0.04, noise 0.2), generated reproducibly from a seed.
* ``coursekit.mdp.value_iteration(world, gamma=0.99, tol=1e-8, keep_history=False)``: sweeps to
  converge, time to converge (best and median of several runs, ``time.perf_counter``), sweeps/s.
* The same algorithm written "the aima-python way": the MDP as Python dicts
  ``mdp[s][a] = [(prob, next_state, reward), ...]`` and value iteration as nested Python loops over
  states, actions and outcomes, with the same gamma, tol and stopping rule. Both must give the
  same V (max abs difference < 1e-6). On 100x100 the plain version only runs a fixed number of
  sweeps (compared with as many vectorised backups) instead of running to convergence.
* Linear scaling: microseconds per sweep per 1000 states for 30x30, 100x100 and 300x300.

``main(argv)`` returns 0 when every check of agreement passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    import coursekit  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coursekit.gridworld import FactoredTransitions, GridWorld, robot_in_a_room
from coursekit.mdp import NotConvergingError, bellman_backup, value_iteration

GAMMA = 0.99
TOL = 1e-8
STEP_REWARD = -0.04
NOISE = 0.2
AGREE_TOL = 1e-6
SEED = 2024

TARGET_RATIO_30 = 100.0  # plain / vectorised time per sweep on 30x30
TARGET_TIME_100 = 1.0  # seconds for 100x100 to converge ("well under a second")
CHECK_TIME_100 = 0.5  # what we call "well under"


# ----------------------------------------------------------------------------------------------
# Worlds
# ----------------------------------------------------------------------------------------------
def random_layout(n_rows: int, n_cols: int, wall_fraction: float = 0.10, seed: int = SEED):
    """A reproducible random layout: free cells with about ``wall_fraction`` walls, ``S`` in the
    bottom-left corner, ``+`` in the top-right corner, ``-`` at a random cell.

    The same (size, seed) always gives the same layout. If the walls happen to cut the start off
    from the +1 exit, the next seed is tried (deterministically).
    """
    if n_rows < 2 or n_cols < 2:
        raise ValueError("a random layout needs at least 2 rows and 2 columns")
    start, goal = (n_rows - 1, 0), (0, n_cols - 1)
    for attempt in range(100):
        rng = np.random.default_rng(seed + attempt)
        grid = np.full((n_rows, n_cols), ".")
        grid[start], grid[goal] = "S", "+"
        others = [i for i in range(n_rows * n_cols)
                  if divmod(i, n_cols) not in (start, goal)]
        n_walls = round(wall_fraction * n_rows * n_cols)
        chosen = rng.choice(others, size=n_walls + 1, replace=False)
        grid[divmod(int(chosen[0]), n_cols)] = "-"
        for i in chosen[1:]:
            grid[divmod(int(i), n_cols)] = "#"
        if _connected(grid, start, goal):
            return ["".join(row) for row in grid]
    raise RuntimeError("could not generate a connected layout")  # pragma: no cover


def _connected(grid, start, goal) -> bool:
    """Breadth-first search from start to goal through non-wall cells."""
    n_rows, n_cols = grid.shape
    seen, queue = {start}, deque([start])
    while queue:
        r, c = queue.popleft()
        if (r, c) == goal:
            return True
        for dr, dc in ((-1, 0), (0, 1), (1, 0), (0, -1)):
            nxt = (r + dr, c + dc)
            if (0 <= nxt[0] < n_rows and 0 <= nxt[1] < n_cols and nxt not in seen
                    and grid[nxt] != "#"):
                seen.add(nxt)
                queue.append(nxt)
    return False


def make_world(size: str) -> GridWorld:
    """``"4x3"`` is AIMA's robot_in_a_room(); ``"RxC"`` otherwise a random layout (R rows)."""
    if size == "4x3":
        return robot_in_a_room(step_reward=STEP_REWARD, noise=NOISE)
    n_rows, n_cols = (int(x) for x in size.split("x"))
    return GridWorld(random_layout(n_rows, n_cols), step_reward=STEP_REWARD, noise=NOISE)


# ----------------------------------------------------------------------------------------------
# The plain, aima-python style implementation
# ----------------------------------------------------------------------------------------------
def to_dict_mdp(world):
    """The MDP as Python dicts: ``mdp[s][a] = [(prob, next_state, reward), ...]``.

    Built outcome by outcome from ``world.outcomes(s, a)``. A next state equal to
    ``world.n_states`` means "the episode ends" and is worth 0. Everything is converted to Python
    floats and ints, as aima-python would have it (numpy scalars would make the loops slower still).
    """
    mdp = {}
    for s in range(world.n_states):
        actions = {}
        for a in range(world.n_actions):
            probs, next_states, rewards = world.outcomes(s, a)
            actions[a] = [(float(p), int(s2), float(r))
                          for p, s2, r in zip(probs, next_states, rewards)]
        mdp[s] = actions
    return mdp


def plain_value_iteration(mdp, end_state, gamma=GAMMA, tol=TOL, max_sweeps=None):
    """Value iteration with nested Python loops over states, actions and outcomes.

    Same algorithm and stopping rule as ``coursekit.mdp.value_iteration``: synchronous sweeps
    ``V'(s) = max_a sum_k p_k (r_k + gamma V(s2_k))`` from V = 0, stopping after the first sweep
    whose largest change is below ``tol``. With ``max_sweeps`` it stops after that many sweeps
    (converged or not). Returns ``(V as a list, number of sweeps)``.
    """
    V = {s: 0.0 for s in mdp}
    sweeps = 0
    while True:
        V_new = {}
        delta = 0.0
        for s, actions in mdp.items():
            best = None
            for outcomes in actions.values():
                q = 0.0
                for p, s2, r in outcomes:
                    if s2 == end_state:  # the episode ends: nothing follows
                        q += p * r
                    else:
                        q += p * (r + gamma * V[s2])
                if best is None or q > best:
                    best = q
            V_new[s] = best
            delta = max(delta, abs(best - V[s]))  # as aima-python does
        V = V_new
        sweeps += 1
        if delta < tol or (max_sweeps is not None and sweeps >= max_sweeps):
            return [V[s] for s in range(len(V))], sweeps


def vectorised_backups(world, n_sweeps, gamma=GAMMA):
    """V after ``n_sweeps`` Bellman backups from V = 0 (the reference for a fixed-sweep check)."""
    V = np.zeros(world.n_states)
    for _ in range(n_sweeps):
        V = bellman_backup(world, V, gamma)
    return V


def value_iteration_sweeps(world, n_sweeps, gamma=GAMMA):
    """Exactly ``n_sweeps`` sweeps of ``coursekit.mdp.value_iteration`` itself: with ``tol=0`` it
    never stops early, so it runs ``max_iter`` sweeps and then reports that it did not converge."""
    try:
        value_iteration(world, gamma=gamma, tol=0.0, max_iter=n_sweeps, keep_history=False)
    except NotConvergingError:
        return
    raise RuntimeError("value_iteration stopped early with tol=0")  # pragma: no cover


# ----------------------------------------------------------------------------------------------
# Timing
# ----------------------------------------------------------------------------------------------
def timed(fn, min_repeats=3, max_repeats=50, budget=1.0):
    """Run ``fn`` repeatedly (gc off, as timeit does); return (last result, best, median, runs).

    At least ``min_repeats`` runs, then more until ``budget`` seconds have passed or
    ``max_repeats`` runs are done.
    """
    times, result = [], None
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        total_start = time.perf_counter()
        while len(times) < max_repeats:
            t0 = time.perf_counter()
            result = fn()
            times.append(time.perf_counter() - t0)
            if len(times) >= min_repeats and time.perf_counter() - total_start > budget:
                break
    finally:
        if gc_was_enabled:
            gc.enable()
    return result, min(times), statistics.median(times), len(times)


@dataclass
class Row:
    grid: str
    states: int
    sweeps: int
    vec_best: float
    vec_median: float
    vec_runs: int
    plain_sweeps: int
    plain_best: float
    plain_converged: bool
    max_diff: float

    @property
    def vec_per_sweep(self):
        return self.vec_best / self.sweeps

    @property
    def plain_per_sweep(self):
        return self.plain_best / self.plain_sweeps

    @property
    def ratio(self):
        return self.plain_per_sweep / self.vec_per_sweep

    @property
    def agree(self):
        return self.max_diff < AGREE_TOL


def bench_size(size, plain_fixed_sweeps=None, plain_budget=3.0, vec_budget=1.0):
    """Benchmark one grid. ``plain_fixed_sweeps``: time only that many plain sweeps."""
    world = make_world(size)
    result, vec_best, vec_median, vec_runs = timed(
        lambda: value_iteration(world, gamma=GAMMA, tol=TOL, keep_history=False),
        min_repeats=3, max_repeats=200, budget=vec_budget)
    mdp = to_dict_mdp(world)
    end = world.n_states
    if plain_fixed_sweeps is None:
        (V_plain, plain_sweeps), plain_best, _, _ = timed(
            lambda: plain_value_iteration(mdp, end), min_repeats=1, max_repeats=20,
            budget=plain_budget)
        V_ref = result.V
        if plain_sweeps != result.iterations:
            print(f"  note: {size}: plain took {plain_sweeps} sweeps, vectorised "
                  f"{result.iterations}")
    else:
        (V_plain, plain_sweeps), plain_best, _, _ = timed(
            lambda: plain_value_iteration(mdp, end, max_sweeps=plain_fixed_sweeps),
            min_repeats=1, max_repeats=3, budget=plain_budget)
        V_ref = vectorised_backups(world, plain_sweeps)  # as many vectorised backups
    max_diff = float(np.max(np.abs(np.asarray(V_plain) - V_ref)))
    return world, Row(size, world.n_states, result.iterations, vec_best, vec_median, vec_runs,
                      plain_sweeps, plain_best, plain_fixed_sweeps is None, max_diff)


def scaling(sizes, n_sweeps, budget=1.5):
    """Time ``n_sweeps`` sweeps of value_iteration per grid, best of at least 5 runs (more until
    ``budget`` seconds); returns [(size, S, seconds per sweep)]."""
    out = []
    for size in sizes:
        world = make_world(size)
        value_iteration_sweeps(world, 3)  # warm up
        _, best, _, _ = timed(lambda world=world: value_iteration_sweeps(world, n_sweeps),
                              min_repeats=5, max_repeats=50, budget=budget)
        out.append((size, world.n_states, best / n_sweeps))
    return out


# ----------------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------------
def _fmt_time(seconds):
    if seconds < 1e-3:
        return f"{seconds * 1e6:.0f} us"
    if seconds < 1:
        return f"{seconds * 1e3:.1f} ms"
    return f"{seconds:.2f} s"


def print_table(rows):
    header = (f"{'grid':>8} {'states':>7} {'sweeps':>6} {'vec time (best/median)':>23} "
              f"{'vec sweeps/s':>12} {'plain sweeps/s':>14} {'ratio/sweep':>11} "
              f"{'max|dV|':>8}  plain run")
    print(header)
    print("-" * len(header))
    for r in rows:
        vec_time = f"{_fmt_time(r.vec_best)} / {_fmt_time(r.vec_median)}"
        mode = (f"to convergence ({r.plain_sweeps} sweeps)" if r.plain_converged
                else f"{r.plain_sweeps} sweeps only*")
        print(f"{r.grid:>8} {r.states:>7} {r.sweeps:>6} {vec_time:>23} "
              f"{1 / r.vec_per_sweep:>12,.0f} {1 / r.plain_per_sweep:>14,.1f} "
              f"{r.ratio:>10,.0f}x {r.max_diff:>8.1e}  {mode}")
    if any(not r.plain_converged for r in rows):
        print("* too slow to run to convergence in plain Python: the plain version ran a fixed "
              "number of sweeps,\n  compared per sweep with the vectorised one and checked "
              "against the same number of vectorised backups.")
    print("vec time = value_iteration to convergence (incl. the final Q and greedy policy); "
          "ratio = plain / vectorised time per sweep;\nmax|dV| = max abs difference of the two "
          f"V's (must be < {AGREE_TOL:g}).")


def _fmt_bytes(n):
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.2f} {unit}"
    return f"{n:.0f} B"


def print_storage(world):
    P = world.transitions
    S, A = world.n_states, world.n_actions
    kind = type(P).__name__
    print(f"How P is stored ({world.shape[0]}x{world.shape[1]} grid, {S} states): "
          f"world.transitions is a {kind}")
    if isinstance(P, FactoredTransitions):
        compact = P.moves.nbytes + P.weights.nbytes
        print(f"  moves {P.moves.shape} int64 (4 successors per state: up/right/down/left, "
              f"S = episode ends) + weights {P.weights.shape} (chance of each direction per "
              "action)")
        print("  P @ V = weights @ V_end[moves.T]: four gathers and a (4,4)@(4,S) product, so "
              "time and memory are linear in S")
        print(f"  memory: {_fmt_bytes(compact)}, against {_fmt_bytes(A * S * S * 8)} for a "
              f"dense (A, S, S) = ({A}, {S}, {S}) float64 tensor")


def print_scaling(scale, vi_rows, n_sweeps):
    print(f"Linear scaling: value_iteration run for exactly {n_sweeps} sweeps (tol=0, "
          f"max_iter={n_sweeps}), best of several runs")
    vi = {r.grid: r for r in vi_rows}
    header = (f"{'grid':>8} {'states':>7} {'us/sweep':>9} {'us/sweep/1000 states':>21} "
              f"{'same, from the converged run':>29}")
    print(header)
    print("-" * len(header))
    for size, S, per_sweep in scale:
        from_vi = f"{vi[size].vec_per_sweep * 1e6 / (S / 1000):.1f}" if size in vi else "-"
        print(f"{size:>8} {S:>7} {per_sweep * 1e6:>9.1f} {per_sweep * 1e6 / (S / 1000):>21.1f} "
              f"{from_vi:>29}")


def print_targets(rows):
    by = {r.grid: r for r in rows}
    print("Targets:")
    if "30x30" in by:
        r = by["30x30"]
        ok = r.ratio >= TARGET_RATIO_30
        print(f"  30x30 plain/vectorised per sweep >= {TARGET_RATIO_30:.0f}x: {r.ratio:,.0f}x  "
              f"[{'PASS' if ok else 'FAIL'}]")
    if "100x100" in by:
        r = by["100x100"]
        ok = r.vec_best < CHECK_TIME_100
        print(f"  100x100 converges well under {TARGET_TIME_100:.0f} s (< {CHECK_TIME_100} s): "
              f"{_fmt_time(r.vec_best)} best, {_fmt_time(r.vec_median)} median, "
              f"{r.sweeps} sweeps  [{'PASS' if ok else 'FAIL'}]")
    agree = all(r.agree for r in rows)
    print(f"  vectorised and plain V agree (max abs diff < {AGREE_TOL:g}) on every grid: "
          f"{'yes' if agree else 'NO'}  [{'PASS' if agree else 'FAIL'}]")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="tiny sizes only, a smoke test that runs in a few seconds")
    args = parser.parse_args(argv)

    if args.quick:
        plan = [("4x3", None), ("6x6", None), ("10x10", 5)]
        scale_sizes, scale_sweeps = ["10x10", "20x20", "30x30"], 20
        budgets = {"plain_budget": 0.2, "vec_budget": 0.1}
    else:
        plan = [("4x3", None), ("30x30", None), ("100x100", 20)]
        scale_sizes, scale_sweeps = ["30x30", "100x100", "300x300"], 50
        budgets = {"plain_budget": 3.0, "vec_budget": 1.0}

    print(f"Value iteration benchmark: gamma={GAMMA}, tol={TOL:g}, step reward {STEP_REWARD}, "
          f"noise {NOISE}, layout seed {SEED}{' (--quick)' if args.quick else ''}")
    print(f"numpy {np.__version__}, Python {sys.version.split()[0]}")
    print()
    rows, world = [], None
    for size, fixed in plan:
        world, row = bench_size(size, plain_fixed_sweeps=fixed, **budgets)
        rows.append(row)
    print_table(rows)
    print()
    print_storage(world)
    print()
    scale = scaling(scale_sizes, scale_sweeps, budget=0.2 if args.quick else 1.5)
    print_scaling(scale, rows, scale_sweeps)
    print()
    print_targets(rows)
    return 0 if all(r.agree for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
