"""End-to-end driving agents in torch: imitation (cloning, DAgger) and RL (DQN, REINFORCE, DDPG).

The methods of the HKUST COMP5212 (2018) student project and of MIT 6.S191's driving lab, on
``coursekit.driving``'s simulator, each small enough to train in minutes on a laptop CPU.

Modules (read in this order)
----------------------------
``networks``   the PilotNet-style CNN for camera images, a small MLP; built from plain configs
``common``     observation specs (``Observer``), ``Policy`` (obs batch -> steering),
               ``evaluate_policy(policy, tracks)``, the replay buffer, checkpoints, curves
``cloning``    demonstrations, PilotNet's data tricks, ``cloning_step``, ``train_cloning``,
               ``dagger``
``dqn``        deep Q-learning with steering in {-0.7, -0.3, 0, 0.3, 0.7}: ``dqn_update``
``reinforce``  REINFORCE with a Gaussian policy, reward-to-go and a baseline:
               ``reinforce_loss``
``ddpg``       DDPG: actor, critic, target networks with soft updates, exploration noise:
               ``ddpg_critic_update``, ``ddpg_actor_update``

Each learner's core is one small function (the update or the loss) that its trainer calls
and takes as an argument (``train_dqn(update=...)``, ``train_cloning(step=...)``,
``train_reinforce(loss=...)``, ``train_ddpg(critic_update=..., actor_update=...)``): Lab 4
has students write these and train with their own.

Every trainer takes a ``seed`` and returns a :class:`Policy` with its learning curve in
``policy.record`` (and ``checkpoint=path`` saves it). Cloning and DAgger learn from the
camera (uint8 (32, 64)); the reinforcement learners use the ``state`` observation (lateral
offset, heading error, curvature ahead) by default, any observation spec on request.

Quick start::

    from coursekit.driving import heldout_tracks
    from coursekit.driving.agents import collect_demonstrations, make_dataset, \\
        train_cloning, evaluate_policy
    demos = collect_demonstrations(steps=300, seed=0)          # 16 cars x 300 steps
    policy = train_cloning(*make_dataset(demos), epochs=3)
    print(evaluate_policy(policy, heldout_tracks(8)))          # distance, laps, ...
"""

from coursekit.driving.agents.cloning import (
    Demonstrations,
    aggregate,
    cloning_loss,
    cloning_step,
    collect_demonstrations,
    dagger,
    learner_rollouts,
    make_dataset,
    train_cloning,
)
from coursekit.driving.agents.common import (
    HEADS,
    Observer,
    Policy,
    ReplayBuffer,
    evaluate_policy,
    load_policy,
    plot_record,
    policy_from_data,
)
from coursekit.driving.agents.ddpg import (
    actor_loss,
    critic_loss,
    ddpg_actor_update,
    ddpg_critic_update,
    soft_update,
    train_ddpg,
)
from coursekit.driving.agents.dqn import STEERING, dqn_loss, dqn_update, train_dqn
from coursekit.driving.agents.networks import MLP, PilotNet, build_network, make_net
from coursekit.driving.agents.reinforce import (
    gaussian_log_prob,
    reinforce_loss,
    rewards_to_go,
    train_reinforce,
)

__all__ = [
    "HEADS", "MLP", "STEERING", "Demonstrations", "Observer", "PilotNet", "Policy",
    "ReplayBuffer", "actor_loss", "aggregate", "build_network", "cloning_loss", "cloning_step",
    "collect_demonstrations", "critic_loss", "dagger", "ddpg_actor_update",
    "ddpg_critic_update", "dqn_loss", "dqn_update",
    "evaluate_policy", "gaussian_log_prob", "learner_rollouts", "load_policy",
    "make_dataset", "make_net", "plot_record", "policy_from_data", "reinforce_loss",
    "rewards_to_go", "soft_update", "train_cloning", "train_ddpg", "train_dqn",
    "train_reinforce",
]
