"""Benchmark: every driving agent trained at the table's settings, evaluated on held-out tracks.

Run from the repository root::

    .venv/bin/python benchmarks/bench_driving_agents.py            # about 10 minutes
    .venv/bin/python benchmarks/bench_driving_agents.py --quick    # a smoke test, ~1 minute
    .venv/bin/python benchmarks/bench_driving_agents.py --camera-rl  # + RL from the camera
    .venv/bin/python benchmarks/bench_driving_agents.py --camera-rl --only "REINFORCE from" \
        --seed 1                                                   # one row, another seed

``--camera-rl`` adds DQN, DDPG and REINFORCE trained from the camera image (uint8 32 x 64,
PilotNet-style CNNs of ``networks``; settings below): many more minutes on 2 shared cores (a
CNN update costs far more than the state MLP's), so it is off by default. ``--only TEXT``
runs the rows whose name contains TEXT (printed, not written to the results file);
``--seed`` sets every trainer's seed (default 0).

Each method trains on the 16 training tracks (seed 0 unless ``--seed``) and drives, from the start line, one
car on each of the 8 held-out tracks (seeds 1_000_000..) and the 3 hand-made lecture tracks
(oval, figure8, hairpins, with turns tighter than any training track) for at most
``LAPS`` laps. Reported: the wall-clock training time (one torch thread; the machine is
shared, so times are noisy), the tracks on which at least one full lap was driven, mean
laps and distance, mean |lateral offset| (m) and the steering smoothness (mean |change of the
command| per step: weaving shows here). The table is printed and written as Markdown to
``benchmarks/results_driving_agents.md``.

Settings (the lab's longer settings):

* cloning (plain): the clean expert only (no noise, no swerves), 16 cars x 300 steps of the
  centre camera, 4 epochs;
* cloning + tricks: the expert with noise 0.1 and swerves, side cameras at +-1 m with a
  correction of 0.25, flips, straight driving down-sampled to 50 %, 16 x 300 steps, 3 epochs;
* DAgger: the plain cloning data and net, then 4 iterations of 16 cars x 150 learner steps
  labelled by the expert (beta = 0.5^i), 2 epochs on the aggregate each;
* DQN (state obs): 16 cars, 4000 steps; REINFORCE (state): 32 cars x 200 steps, 80
  updates; DDPG (state): 16 cars, 4000 steps;
* DQN (camera), with ``--camera-rl``: ``train_dqn(observation={"mode": "camera"})``, 16
  cars, 3000 steps (epsilon 1 -> 0.05 over the first 1500), otherwise the defaults;
* REINFORCE (camera), with ``--camera-rl``: ``REINFORCE_CAMERA``: 16 cars x 200 steps, 150
  updates, lr 1e-3, a thinner PilotNet (8, 16, 16, 16 filters, one hidden layer of 64: a
  third of the default's cost per image; every update back-propagates through up to 3200
  images);
* DDPG (camera), with ``--camera-rl``: ``train_ddpg(observation={"mode": "camera"},
  actor_lr=1e-4)``, 16 cars, 4000 steps: a PilotNet actor and the default critic (an MLP
  of the pixels and the command). At the default actor_lr = 1e-3 the actor's tanh saturates
  within ~300 updates (pre-tanh outputs of 15 to 40: full lock on every image, no gradient
  left) and the cars leave the road after ~5 m for the rest of the run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

try:
    import coursekit  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coursekit.driving import evaluate, heldout_tracks, named_track
from coursekit.driving.agents import (
    collect_demonstrations,
    dagger,
    evaluate_policy,
    make_dataset,
    train_cloning,
    train_ddpg,
    train_dqn,
    train_reinforce,
)

LAPS = 2
#: REINFORCE from the camera (6.S191's VISTA lab trains its policy-gradient agent from pixels)
REINFORCE_CAMERA = {"observation": {"mode": "camera"}, "iterations": 150, "n_cars": 16,
                    "horizon": 200, "lr": 1e-3,
                    "network": {"channels": [8, 16, 16, 16], "hidden": [64]}}
OUT = Path(__file__).with_name("results_driving_agents.md")


def methods(quick: bool, camera_rl: bool = False, seed: int = 0):
    k = 4 if quick else 1  # the quick run divides every budget by about 4

    def plain():
        demos = collect_demonstrations(steps=300 // k, noise=0, swerve_prob=0,
                                       side_offset=None, seed=seed)
        return train_cloning(*make_dataset(demos, side_cameras=False, flip=False),
                             epochs=4, seed=seed)

    def tricks():
        demos = collect_demonstrations(steps=300 // k, seed=seed)
        return train_cloning(*make_dataset(demos, straight_keep=0.5), epochs=3, seed=seed)

    def dagger_():
        demos = collect_demonstrations(steps=300 // k, noise=0, swerve_prob=0,
                                       side_offset=None, seed=seed)
        data = make_dataset(demos, side_cameras=False, flip=False)
        return dagger(data, iterations=4, steps=150 // k, epochs=2, first_epochs=4, seed=seed)

    camera_rows = {
        "DQN from the camera (5 steering values)": ("camera", lambda: train_dqn(
            steps=3000 // k, observation={"mode": "camera"}, seed=seed)),
        "DDPG from the camera": ("camera", lambda: train_ddpg(
            steps=4000 // k, observation={"mode": "camera"}, actor_lr=1e-4, seed=seed)),
        "REINFORCE from the camera (Gaussian)": ("camera", lambda: train_reinforce(
            **{**REINFORCE_CAMERA, "iterations": REINFORCE_CAMERA["iterations"] // k},
            seed=seed)),
    } if camera_rl else {}
    return {
        "cloning (plain)": ("camera", plain),
        "cloning + tricks": ("camera", tricks),
        "DAgger": ("camera", dagger_),
        "DQN (5 steering values)": ("state", lambda: train_dqn(steps=4000 // k, seed=seed)),
        "REINFORCE (Gaussian)": ("state", lambda: train_reinforce(iterations=80 // k, seed=seed)),
        "DDPG": ("state", lambda: train_ddpg(steps=4000 // k, seed=seed)),
    } | camera_rows


def row(name, obs, seconds, metrics, n_heldout):
    laps = np.minimum(metrics.laps, LAPS)
    full = int((laps[:n_heldout] >= 1).sum())
    named = int((laps[n_heldout:] >= 1).sum())
    return (f"| {name} | {obs} | {seconds:.0f} | {full}/{n_heldout} | {named}/3 | "
            f"{laps.mean():.2f} | {metrics.distance.mean():.0f} | "
            f"{metrics.mean_abs_offset.mean():.2f} | {metrics.steering_smoothness.mean():.3f} |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small budgets, a smoke test")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--camera-rl", action="store_true",
                        help="also train the reinforcement learners from the camera (slower)")
    parser.add_argument("--only", help="run only the methods whose name contains this")
    parser.add_argument("--seed", type=int, default=0, help="the trainers' seed")
    args = parser.parse_args(argv)
    heldout = heldout_tracks(8)
    tracks = heldout + [named_track(n) for n in ("oval", "figure8", "hairpins")]
    header = [("| method | observation | training s | >= 1 lap, held-out | >= 1 lap, lecture "
               f"tracks | laps (of {LAPS}) | distance m | mean abs offset m | steering change "
               "/step |"), "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    lines = [row("expert (pure pursuit)", "state", 0.0,
                 evaluate("expert", tracks, max_laps=LAPS, max_steps=4000), len(heldout))]
    print("\n".join(header + lines), flush=True)
    for name, (obs, train) in methods(args.quick, args.camera_rl, args.seed).items():
        if args.only and args.only not in name:
            continue
        start = time.perf_counter()
        policy = train()
        seconds = time.perf_counter() - start
        metrics = evaluate_policy(policy, tracks, max_laps=LAPS, max_steps=4000)
        lines.append(row(name, obs, seconds, metrics, len(heldout)))
        print(lines[-1], flush=True)
    note = ("quick settings (smoke test)" if args.quick else "the table's settings (see the "
            "benchmark's docstring)")
    text = (f"# Driving agents on held-out tracks\n\n`benchmarks/bench_driving_agents.py`, "
            f"{note}; {time.strftime('%Y-%m-%d')}, 2 shared CPU cores, one torch thread.\n"
            f"Held-out: 8 random tracks never trained on; lecture tracks: oval, figure8, "
            f"hairpins (tighter turns than any training track). {LAPS} laps at most, from "
            f"the start line.\n\n" + "\n".join(header + lines) + "\n")
    if not args.quick and not args.only:
        args.out.write_text(text)
        print(f"written to {args.out}")


if __name__ == "__main__":
    main()
