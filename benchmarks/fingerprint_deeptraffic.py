"""Fingerprints of the DeepTraffic engine's outputs, to check a refactoring changes nothing.

Run from the repository root (or with PYTHONPATH pointing at another copy of the package)::

    .venv/bin/python benchmarks/fingerprint_deeptraffic.py > /tmp/now.json
    .venv/bin/python benchmarks/fingerprint_deeptraffic.py --compare BASELINE.json

Each entry hashes (sha256 of the raw float64/int64 bytes, frame after frame) one family of
outputs: fast-mode evaluations (several policies, seeds, configs), ``Simulation``
trajectories (positions, speeds, lanes, gas, safety factors, streams, score sums, the map of
values and every red car's learning input, after every frame) on 1 road and on many (the two
sides of the few-roads switch), the exact mode's run scores on the fixture policies and
others, ``ExactRoad``'s trajectory, ``DecisionSim`` episodes, the Gymnasium env and a short
training run. A change that keeps every hash keeps the outputs bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time

import numpy as np

from coursekit.deeptraffic import DeepTrafficConfig, evaluate, evaluate_many
from coursekit.deeptraffic.decisions import DecisionSim
from coursekit.deeptraffic.exact import ExactRoad
from coursekit.deeptraffic.sim import Simulation


class Hasher:
    def __init__(self):
        self.h = hashlib.sha256()

    def add(self, *arrays):
        for a in arrays:
            a = np.ascontiguousarray(np.asarray(a))
            if a.dtype.kind == "b":
                a = a.astype(np.int8)
            elif a.dtype.kind == "f":
                a = a.astype(np.float64)
            elif a.dtype.kind in "iu":
                a = a.astype(np.int64)
            self.h.update(str(a.shape).encode())
            self.h.update(a.tobytes())

    def hexdigest(self):
        return self.h.hexdigest()[:16]


def values_map(sim) -> np.ndarray:
    """The map of values (road, 70 patches, 7 lanes): 100 empty, a car's stamped speed."""
    if hasattr(sim, "occupancy_map"):  # the public API (after the refactoring)
        return sim.occupancy_map()
    from coursekit.deeptraffic.config import LANES, PATCHES  # before: decode the private map
    codes = sim._occ[:, sim._pr:sim._pr + PATCHES, sim._pc:sim._pc + LANES]
    return np.take_along_axis(sim._table, codes.reshape(sim.n_roads, -1).astype(np.int64) + 1,
                              axis=1).reshape(codes.shape)


def mixed_policy(inputs):
    """A deterministic policy that uses its input (so that it exercises every action)."""
    s = np.nan_to_num(inputs).sum(axis=1)
    return (np.floor(s * 37.0) % 5).astype(np.int64)


def trajectory(n_roads, config, frames, general=False, track_passed=False, seed=7):
    sim = Simulation(n_roads, config, track_passed=track_passed)
    if general:
        if hasattr(sim, "map"):
            sim.map.general_stamps = True
        else:
            sim._general_stamps = True
    sim.reset(np.arange(seed, seed + n_roads), np.random.default_rng(seed).random((n_roads, 40)))
    h = Hasher()
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(frames):
            sim.frame(mixed_policy)
            h.add(sim.x, sim.y, sim.lane, sim.a, sim.c, sim.speed, sim.u, sim.v,
                  sim.speed_sums if hasattr(sim, "speed_sums") else sim.N,
                  sim.score_sum, values_map(sim))
            for car in range(sim.n_red):
                h.add(sim.learning_inputs(car))
            if track_passed:
                h.add(sim.passed)
    h.add(sim.run_scores())
    return h.hexdigest()


def fingerprints(quick=False) -> dict:
    out = {}
    t = time.process_time()
    from coursekit.course import trained_net
    net = trained_net("default")
    # Fast mode.
    for name, policy, kwargs in (
            ("fast a0 seed0", 0, {}), ("fast a3 seed1", 3, {"seed": 1}),
            ("fast mixed other2 ls2", mixed_policy, {"other_agents": 2, "lanes_side": 2}),
            ("fast mixed behind5 batch70", mixed_policy, {"patches_behind": 5,
                                                          "batch_roads": 70}),
            ("fast net seed0", net, {})):
        res = evaluate(policy, runs=120, frames=400, mode="fast", **kwargs)
        h = Hasher()
        h.add(res.per_run_scores)
        out[name] = h.hexdigest()
    # Simulation trajectories.
    cfgs = {"default": DeepTrafficConfig(),
            "other3 ls2 behind4": DeepTrafficConfig(other_agents=3, lanes_side=2,
                                                    patches_behind=4),
            "ls0 ahead30": DeepTrafficConfig(lanes_side=0, patches_ahead=30)}
    for cname, cfg in cfgs.items():
        for n_roads in (1, 5, 40):
            out[f"sim {cname} roads{n_roads}"] = trajectory(n_roads, cfg, 700)
    out["sim default roads3 general"] = trajectory(3, cfgs["default"], 400, general=True)
    out["sim default roads20 general"] = trajectory(20, cfgs["default"], 300, general=True)
    out["sim other3 roads30 passed"] = trajectory(30, cfgs["other3 ls2 behind4"], 500,
                                                  track_passed=True)
    # Exact mode.
    runs = 12
    res = evaluate_many([0, 2, 3], runs=runs, mode="exact")
    for p, r in zip((0, 2, 3), res):
        h = Hasher()
        h.add(r.per_run_scores)
        out[f"exact a{p} runs{runs}"] = h.hexdigest()
    res = evaluate_many([0, 2, 3, mixed_policy], runs=4, mode="exact")  # numpy chains
    h = Hasher()
    for r in res:
        h.add(r.per_run_scores)
    out["exact numpy chains 4 policies"] = h.hexdigest()
    res = evaluate(mixed_policy, runs=6, mode="exact", other_agents=2, patches_behind=3)
    h = Hasher()
    h.add(res.per_run_scores)
    out["exact mixed other2"] = h.hexdigest()
    h = Hasher()
    h.add(evaluate(net, runs=4, mode="exact").per_run_scores)
    out["exact net runs4"] = h.hexdigest()
    for cname, cfg in cfgs.items():
        road = ExactRoad(cfg)
        road.reset(5, np.random.default_rng(5).random(40))
        h = Hasher()
        with np.errstate(divide="ignore", invalid="ignore"):
            for _ in range(1500):
                road.frame(mixed_policy)
                h.add(road.x, road.y, road.a, road.c, road.lane, road.speed, [road.v],
                      [road.score_sum])
        h.add([road.run_score()])
        out[f"exactroad {cname}"] = h.hexdigest()
    # DecisionSim and the env.
    for cname, cfg in (("default", cfgs["default"]), ("other3", cfgs["other3 ls2 behind4"])):
        for n_roads in (3, 24):
            ds = DecisionSim(n_roads, cfg, frames=500, track_passed=True)
            h = Hasher()
            rs = np.random.default_rng(3)
            obs = ds.reset(np.arange(1, n_roads + 1), draw_seed=11)
            h.add(obs)
            done = False
            while not done:
                actions = rs.integers(0, 5, (n_roads, ds.n_agents))
                obs, reward, mph, done = ds.step(actions)
                h.add(obs, reward, mph)
            h.add(ds.scores())
            out[f"decisions {cname} roads{n_roads}"] = h.hexdigest()
    from coursekit.deeptraffic.env import DeepTrafficEnv, DeepTrafficVectorEnv
    env = DeepTrafficEnv(frames=300)
    h = Hasher()
    obs, _ = env.reset(seed=4)
    h.add(obs)
    rs = np.random.default_rng(4)
    for _ in range(60):
        obs, r, term, trunc, _ = env.step(int(rs.integers(5)))
        h.add(obs, [r, term, trunc])
        if term or trunc:
            obs, _ = env.reset()
    out["env"] = h.hexdigest()
    venv = DeepTrafficVectorEnv(num_envs=6, frames=300)
    obs, _ = venv.reset(seed=2)
    h = Hasher()
    for _ in range(20):
        obs, r, term, trunc, _ = venv.step(rs.integers(0, 5, 6))
        h.add(obs, r, term, trunc)
    out["vector env"] = h.hexdigest()
    # A short training run (torch; same machine, same seed: same weights).
    from coursekit.deeptraffic.brain import default_config
    from coursekit.deeptraffic.train import train
    config = default_config(train_iterations=3000, n_roads=8, start_learn_threshold=200,
                            learning_steps_total=2000, learning_steps_burnin=100)
    agent = train(config, seed=0, progress=False)
    h = Hasher()
    for p in agent.net.parameters() if hasattr(agent.net, "parameters") else []:
        h.add(p.detach().numpy())
    h.add(np.asarray(agent.record["reward"], dtype=float), np.asarray(agent.record["mph"],
                                                                       dtype=float))
    out["train 3000 seed0"] = h.hexdigest()
    out["_cpu_seconds"] = round(time.process_time() - t, 1)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--compare", metavar="JSON")
    args = parser.parse_args(argv)
    import coursekit

    print(f"package: {coursekit.__file__}", file=sys.stderr)
    now = fingerprints()
    if not args.compare:
        print(json.dumps(now, indent=1))
        return 0
    with open(args.compare) as f:
        base = json.load(f)
    keys = [k for k in base if not k.startswith("_")]
    bad = [k for k in keys if base[k] != now.get(k)]
    for k in keys:
        print(f"{'OK  ' if k not in bad else 'DIFF'} {k}: {now.get(k)}")
    print(f"{len(keys) - len(bad)}/{len(keys)} fingerprints equal "
          f"({now['_cpu_seconds']} s cpu)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
