"""Lab 4, end-to-end driving: reference answers, checks and judges.

Students import ``check`` from here (``check("q1", flip_batch)``). The code questions (q1-q6)
are exact numpy functions on given inputs: PilotNet's data tricks, DAgger's aggregation, the
DQN's action map, the REINFORCE loss and the DDPG actor loss. The trained policies (q7, q8)
come back from the student's kernel as data (network config and weights, never code,
``coursekit.checking``'s ``"__driving_policy__"``) and the grader drives them itself on the 8
held-out tracks (seeds 1_000_000..1_000_007), one lap from the start line.
"""

from __future__ import annotations

import hashlib

import numpy as np

from coursekit.checking import Case, Lab

lab = Lab("lab4_driving")
check = lab.check

#: What the answers must not call: coursekit's own versions of the same pieces.
FORBID = [f"coursekit.driving.agents.{module}.{name}" for module, names in {
    "cloning": ("make_dataset", "aggregate"),
    "reinforce": ("rewards_to_go", "reinforce_loss"),
    "ddpg": ("actor_loss",)}.items() for name in names]

STEERING = (-0.7, -0.3, 0.0, 0.3, 0.7)
HELDOUT = 8  # tracks the grader drives on
PASS_LAPS = 6  # full laps needed out of HELDOUT


# -- q1, q2: PilotNet's data tricks ---------------------------------------------------------------
@lab.question("q1", name="flip_batch", points=1, forbid=FORBID, atol=1e-9,
              title="Horizontal flips")
def q1(images, steering):
    return np.asarray(images)[:, :, ::-1], -np.asarray(steering)


def _images(rng, m, cams=None):
    shape = (m, 4, 6) if cams is None else (m, cams, 4, 6)
    return rng.integers(0, 256, size=shape).astype(np.uint8)


@q1.public_cases
def _():
    rng = np.random.default_rng(1)
    return [
        Case(np.array([[[0, 1, 2]]], np.uint8), np.array([0.5]),
             description="one 1 x 3 image: [0 1 2] becomes [2 1 0], 0.5 becomes -0.5"),
        Case(_images(rng, 5), rng.uniform(-1, 1, 5), description="5 random 4 x 6 images"),
    ]


@lab.question("q2", name="side_cameras", points=2, forbid=FORBID, atol=1e-6,
              title="Side cameras with a steering correction")
def q2(images, steering, correction):
    images, steering = np.asarray(images), np.asarray(steering)
    return (np.concatenate([images[:, 0], images[:, 1], images[:, 2]]),
            np.clip(np.concatenate([steering - correction, steering, steering + correction]),
                    -1, 1))


@q2.public_cases
def _():
    rng = np.random.default_rng(2)
    return [
        Case(_images(rng, 1, 3), np.array([0.1]), 0.25,
             description="one sample: left -0.15, centre 0.1, right 0.35"),
        Case(_images(rng, 2, 3), np.array([0.9, -0.9]), 0.25,
             description="commands stay in [-1, 1]"),
        Case(_images(rng, 6, 3), rng.uniform(-1, 1, 6), 0.2, description="6 random samples"),
    ]


# -- q3: DAgger ---------------------------------------------------------------------------------
@lab.question("q3", name="aggregate", points=1, forbid=FORBID, atol=0,
              title="DAgger's aggregation")
def q3(images, steering, new_images, new_steering):
    return (np.concatenate([images, new_images]),
            np.concatenate([steering, new_steering]))


@q3.public_cases
def _():
    rng = np.random.default_rng(3)
    return [
        Case(_images(rng, 3), rng.uniform(-1, 1, 3), _images(rng, 2), rng.uniform(-1, 1, 2),
             description="3 old and 2 new samples: 5, the old first"),
        Case(_images(rng, 1), np.zeros(1), _images(rng, 4), np.ones(4),
             description="1 old and 4 new"),
    ]


# -- q4: DQN's discrete actions -------------------------------------------------------------------
@lab.question("q4", name="steering_of", points=1, forbid=FORBID, atol=1e-12,
              title="DQN: from Q-values to steering")
def q4(q_values):
    return np.asarray(STEERING)[np.argmax(np.asarray(q_values), axis=1)]


@q4.public_cases
def _():
    rng = np.random.default_rng(4)
    return [
        Case(np.array([[0.0, 0.0, 1.0, 0.0, 0.0], [5.0, 0.0, 0.0, 0.0, 0.0]]),
             description="the best actions 2 and 0: steering 0 and -0.7"),
        Case(np.array([[1.0, 1.0, 0.0, 0.0, 3.0]]), description="action 4: hard left, 0.7"),
        Case(rng.normal(size=(16, 5)), description="16 random cars"),
    ]


# -- q5: REINFORCE ------------------------------------------------------------------------------
@lab.question("q5", name="reinforce_loss", points=2, forbid=FORBID, atol=1e-8,
              title="The REINFORCE loss with reward-to-go and a baseline")
def q5(log_probs, rewards, gamma):
    rewards = np.asarray(rewards, dtype=float)
    returns = np.zeros_like(rewards)
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        running = rewards[t] + gamma * running
        returns[t] = running
    return float(-np.mean(np.asarray(log_probs) * (returns - returns.mean())))


@q5.public_cases
def _():
    rng = np.random.default_rng(5)
    return [
        Case(np.array([-1.0, -2.0]), np.array([1.0, 1.0]), 0.5,
             description="G = [1.5, 1], baseline 1.25: -(-1 * 0.25 + -2 * -0.25) / 2 = -0.125"),
        Case(np.array([-0.5, -0.5, -0.5]), np.array([0.0, 0.0, 3.0]), 1.0,
             description="gamma = 1: every step earns the final reward, advantages 0"),
        Case(rng.normal(size=50), rng.uniform(0, 0.5, 50), 0.99,
             description="a random episode of 50 steps"),
    ]


# -- q6: DDPG's actor -------------------------------------------------------------------------
def _critic(rng, d, h=8):
    return {"W1": rng.normal(size=(h, d + 1)), "b1": rng.normal(size=h),
            "w2": rng.normal(size=h), "b2": float(rng.normal())}


@lab.question("q6", name="ddpg_actor_loss", points=2, forbid=FORBID, atol=1e-8,
              title="The DDPG actor loss")
def q6(states, actor_outputs, critic):
    a = np.tanh(np.asarray(actor_outputs))
    x = np.concatenate([np.asarray(states), a[:, None]], axis=1)
    q = np.tanh(x @ np.asarray(critic["W1"]).T + critic["b1"]) @ critic["w2"] + critic["b2"]
    return float(-np.mean(q))


@q6.public_cases
def _():
    rng = np.random.default_rng(6)
    linear = {"W1": np.array([[0.0, 1.0]]), "b1": np.zeros(1), "w2": np.array([2.0]),
              "b2": 0.5}
    return [
        Case(np.array([[3.0]]), np.array([0.0]), linear,
             description="a = tanh(0) = 0: Q = 2 tanh(0) + 0.5, loss -0.5"),
        Case(rng.normal(size=(10, 6)), rng.normal(size=10), _critic(rng, 6),
             description="10 random states, a random critic"),
    ]


# -- q7, q8: the trained policies ------------------------------------------------------------
_LAPS: dict[str, np.ndarray] = {}


def policy_laps(policy) -> np.ndarray:
    """Laps (0 or 1) on the held-out tracks, driven as the grader does (cached by weights)."""
    from coursekit.driving import heldout_tracks
    from coursekit.driving.agents import Policy, evaluate_policy

    if not isinstance(policy, Policy):
        raise TypeError(f"expected a driving Policy, got {type(policy).__name__}")
    digest = hashlib.sha256(repr({k: v for k, v in policy.to_data().items()
                                  if k != "state_dict"}).encode())
    for value in policy.to_data()["state_dict"].values():
        digest.update(np.ascontiguousarray(value).tobytes())
    key = digest.hexdigest()
    if key not in _LAPS:
        _LAPS[key] = evaluate_policy(policy, heldout_tracks(HELDOUT), max_laps=1,
                                     max_steps=3000).laps
    return _LAPS[key]


def _policy_judge(name, camera):
    def judge(policy, needed=PASS_LAPS):
        from coursekit.driving.agents import Policy

        if not isinstance(policy, Policy):
            return (f"expected {name} to be a trained Policy (what the trainers return), got "
                    f"{type(policy).__name__}")
        if camera and policy.observation.get("mode") != "camera":
            return f"{name} must drive from the camera, not {policy.observation.get('mode')!r}"
        if not camera and policy.head not in ("q", "gaussian", "tanh"):
            return f"{name} must be a DQN, REINFORCE or DDPG policy, not a {policy.head!r} head"
        laps = policy_laps(policy)
        full = int((laps >= 1).sum())
        if full >= needed:
            return None
        return f"{name} drives a full lap on {full} of {HELDOUT} held-out tracks: below {needed}"
    return judge


lab.question("q7", name="my_policy", points=4, kind="value",
             title="A camera policy that drives held-out tracks")(
    _policy_judge("my_policy", camera=True))
lab.question("q8", name="my_rl_policy", points=2, kind="value", cell="q7",
             title="A reinforcement-learning policy that drives held-out tracks")(
    _policy_judge("my_rl_policy", camera=False))


@lab["q7"].public_cases
def _():
    return [Case(PASS_LAPS, description=f"a full lap on {PASS_LAPS} of {HELDOUT} held-out "
                                        "tracks")]


@lab["q8"].public_cases
def _():
    return [Case(PASS_LAPS, description=f"a full lap on {PASS_LAPS} of {HELDOUT} held-out "
                                        "tracks")]
