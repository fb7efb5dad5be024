"""The driving agents on tiny settings: each loss on a hand-made batch, DAgger's aggregation,
policies as data, and short training runs that beat the untrained policy."""

import numpy as np
import pytest
import torch

from coursekit.driving import heldout_tracks, training_tracks
from coursekit.driving.agents import (
    MLP,
    STEERING,
    Observer,
    PilotNet,
    Policy,
    ReplayBuffer,
    actor_loss,
    aggregate,
    build_network,
    cloning_loss,
    collect_demonstrations,
    critic_loss,
    dagger,
    dqn_loss,
    evaluate_policy,
    gaussian_log_prob,
    load_policy,
    make_dataset,
    policy_from_data,
    reinforce_loss,
    rewards_to_go,
    soft_update,
    train_cloning,
    train_ddpg,
    train_dqn,
    train_reinforce,
)
from coursekit.driving.agents.cloning import Demonstrations
from coursekit.driving.agents.reinforce import MIN_ADVANTAGE_SCALE
from coursekit.driving.sim import DrivingSim


# --- networks -----------------------------------------------------------------------------
def test_pilotnet_shapes_and_config_round_trip():
    net = PilotNet(frames=2, outputs=5)
    x = torch.randint(0, 256, (3, 2, 32, 64), dtype=torch.uint8)
    assert net(x).shape == (3, 5)
    assert PilotNet()(x[:, 0]).shape == (3, 1)  # (B, H, W): one frame
    again = build_network(net.config)
    assert again.config == net.config
    with pytest.raises(ValueError, match="too small"):
        PilotNet(height=16, width=16)
    with pytest.raises(ValueError, match="unknown"):
        build_network({"kind": "mlp", "inputs": 3, "code": "os.system"})
    with pytest.raises(ValueError, match="kind"):
        build_network({"kind": "transformer"})


def test_mlp_scales_its_inputs():
    net = MLP(2, 1, hidden=(), input_scale=[2.0, 0.0])
    with torch.no_grad():
        net.body[0].weight.fill_(1.0)
        net.body[0].bias.zero_()
    assert net(torch.tensor([[1.0, 5.0]])).item() == pytest.approx(2.0)


# --- the losses on hand-made batches ------------------------------------------------------
def test_cloning_loss_is_the_mean_squared_error():
    loss = cloning_loss(torch.tensor([0.0, 1.0]), torch.tensor([1.0, 1.0]))
    assert loss.item() == pytest.approx(0.5)


def test_dqn_loss_uses_the_taken_action_and_stops_at_the_road_edge():
    q = torch.tensor([[1.0, 2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 3.0, 0.0]], requires_grad=True)
    next_q = torch.tensor([[0.0, 4.0, 0.0, 0.0, 0.0], [9.0, 0.0, 0.0, 0.0, 0.0]])
    # targets: 0.5 + 0.5 * 4 = 2.5 (bootstrapped) and 1.0 (terminal: no bootstrap)
    loss = dqn_loss(q, torch.tensor([1, 3]), torch.tensor([0.5, 1.0]), next_q,
                    torch.tensor([0.0, 1.0]), gamma=0.5)
    # Huber: |2 - 2.5| = 0.5 -> 0.125; |3 - 1| = 2 -> 1.5; mean 0.8125
    assert loss.item() == pytest.approx(0.8125)
    loss.backward()
    assert q.grad[0, 0] == 0 and q.grad[1, 0] == 0  # other actions untouched


def test_epsilon_greedy_explores_at_the_given_rate():
    from coursekit.tabular import epsilon_greedy  # the one the DQN driver calls

    rng = np.random.default_rng(0)
    q = np.tile([0.0, 0.0, 1.0, 0.0, 0.0], (4000, 1))
    assert np.all(epsilon_greedy(q, 0.0, rng, ties="first") == 2)
    share = np.mean(epsilon_greedy(q, 0.5, rng, ties="first") != 2)
    assert share == pytest.approx(0.5 * 4 / 5, abs=0.03)


def test_rewards_to_go_and_the_reinforce_loss():
    r = torch.tensor([[1.0, 0.0], [1.0, 2.0], [1.0, 0.0]])
    g = rewards_to_go(r, 0.5)
    assert torch.allclose(g, torch.tensor([[1.75, 1.0], [1.5, 2.0], [1.0, 0.0]]))
    mask = torch.tensor([[1, 1], [1, 1], [1, 0]])
    # advantages: G minus the per-step mean over driving cars; step 2 has one car, so its
    # advantage is 0; the masked car gets no gradient
    adv = torch.tensor([[0.375, -0.375], [-0.25, 0.25], [0.0, 0.0]])
    rms = (adv.pow(2).sum() / 5).sqrt()  # over the 5 driving steps
    # divided by max(RMS, MIN_ADVANTAGE_SCALE): by 5 for these rewards, by their RMS (29)
    # for 100 times larger ones
    for scale, divisor in ((1.0, MIN_ADVANTAGE_SCALE), (100.0, 100 * rms)):
        log_prob = torch.zeros(3, 2, requires_grad=True)
        reinforce_loss(log_prob, scale * r, mask, 0.5).backward()
        assert torch.allclose(log_prob.grad, -(scale * adv / divisor) / 5, atol=1e-6)
        assert log_prob.grad[2, 1] == 0
    assert 100 * rms > MIN_ADVANTAGE_SCALE > rms  # (the two cases take the two branches)


def test_the_update_functions_step_the_trained_net_only_from_zero_gradients():
    from coursekit.driving.agents import (cloning_step, ddpg_actor_update, ddpg_critic_update,
                                          dqn_update)

    torch.manual_seed(0)
    nets = {name: MLP(3 + (name.endswith("critic")), 5 if name.startswith("q") else 1,
                      hidden=(8,)) for name in ("q", "q_target", "actor", "critic",
                                                "target_actor", "target_critic")}
    s, s2 = torch.randn(16, 3), torch.randn(16, 3)
    r, term = torch.randn(16), (torch.rand(16) < 0.3).float()
    calls = {
        "q": lambda opt: dqn_update(nets["q"], nets["q_target"], opt,
                                    (s, torch.randint(0, 5, (16,)), r, s2, term), 0.9),
        "critic": lambda opt: ddpg_critic_update(nets["critic"], nets["target_critic"],
                                                 nets["target_actor"], opt,
                                                 (s, torch.rand(16, 1), r, s2, term), 0.9),
        "actor": lambda opt: ddpg_actor_update(nets["actor"], nets["critic"], opt, s),
    }
    for trained, call in calls.items():
        before = {n: [p.detach().clone() for p in net.parameters()] for n, net in nets.items()}
        for p in nets[trained].parameters():
            p.grad = torch.full_like(p, 100.0)  # stale: must be cleared first
        opt = torch.optim.SGD(nets[trained].parameters(), lr=0.01)
        loss = call(opt)
        assert isinstance(loss, float)
        for name, net in nets.items():
            moved = max((p - b).abs().max().item() for p, b in zip(net.parameters(),
                                                                   before[name]))
            assert (0 < moved < 0.5) if name == trained else moved == 0, (trained, name, moved)
    net = MLP(6, 1, hidden=(4,))
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    x, y = torch.randn(32, 6), torch.randn(32)
    expected = ((net(x)[:, 0] - y) ** 2).mean().item()
    first = cloning_step(net, opt, x, y)  # the loss before its step
    assert first == pytest.approx(expected, rel=1e-6)
    assert cloning_step(net, opt, x, y) < first


def test_gaussian_log_prob_matches_torch():
    z, mean, log_std = torch.tensor([0.3, -1.0]), torch.tensor([0.0, 0.5]), torch.tensor(
        [-1.0, 0.2])
    expected = torch.distributions.Normal(mean, log_std.exp()).log_prob(z)
    assert torch.allclose(gaussian_log_prob(z, mean, log_std), expected)


def test_ddpg_losses_and_soft_update():
    actor, critic = MLP(2, 1, hidden=()), MLP(3, 1, hidden=())
    with torch.no_grad():  # critic Q(s, a) = a; actor mu(s) = s_0
        critic.body[0].weight.copy_(torch.tensor([[0.0, 0.0, 1.0]]))
        critic.body[0].bias.zero_()
        actor.body[0].weight.copy_(torch.tensor([[1.0, 0.0]]))
        actor.body[0].bias.zero_()
    s = torch.tensor([[0.5, 0.0], [-0.5, 0.0]])
    assert actor_loss(actor, critic, s).item() == pytest.approx(0.0, abs=1e-7)  # tanh odd
    batch = (s, torch.tensor([[1.0], [0.0]]), torch.tensor([1.0, 2.0]), s,
             torch.tensor([0.0, 1.0]))
    # y = 1 + 0.5 * tanh(0.5) and 2 (terminal); Q = a = 1 and 0
    y = torch.tensor([1 + 0.5 * np.tanh(0.5), 2.0])
    expected = ((torch.tensor([1.0, 0.0]) - y) ** 2).mean()
    assert critic_loss(critic, critic, actor, batch, 0.5).item() == pytest.approx(
        expected.item(), rel=1e-6)
    target = MLP(2, 1, hidden=())
    before = target.body[0].weight.clone()
    soft_update(target, actor, 0.25)
    assert torch.allclose(target.body[0].weight, 0.75 * before + 0.25 * actor.body[0].weight)


# --- data: demonstrations, PilotNet's tricks, DAgger's aggregation -----------------------------
def _demos():
    images = np.arange(4 * 3 * 2 * 2, dtype=np.uint8).reshape(4, 3, 2, 2)
    return Demonstrations(images, np.array([0.0, 0.5, -0.5, 0.01], np.float32), {}, 1.0)


def test_side_cameras_flips_and_straight_down_sampling():
    demos = _demos()
    x, y = make_dataset(demos, side_cameras=True, correction=0.2, flip=False)
    assert x.shape == (12, 2, 2)
    assert np.array_equal(x[:4], demos.images[:, 0])  # the left cameras first
    assert np.allclose(y, np.r_[demos.labels - 0.2, demos.labels, demos.labels + 0.2])
    x, y = make_dataset(demos, side_cameras=False, flip=True)
    assert np.array_equal(x[4:], demos.images[:, 1, :, ::-1]) and np.allclose(y[4:], -y[:4])
    x, y = make_dataset(demos, side_cameras=False, flip=False, straight_keep=0.0)
    assert np.allclose(y, [0.5, -0.5])  # the two straight samples are gone
    with pytest.raises(ValueError, match="no side cameras"):
        make_dataset(Demonstrations(demos.images[:, 1], demos.labels, {}), side_cameras=True)


def test_aggregation_keeps_everything():
    a = (np.zeros((3, 2, 2), np.uint8), np.zeros(3, np.float32))
    b = (np.ones((2, 2, 2), np.uint8), np.ones(2, np.float32))
    x, y = aggregate(a, b)
    assert x.shape == (5, 2, 2) and np.array_equal(y, [0, 0, 0, 1, 1])
    with pytest.raises(ValueError, match="do not match"):
        aggregate(a, (np.ones((2, 3, 3), np.uint8), np.ones(2)))


def test_demonstrations_are_labelled_by_the_clean_expert():
    demos = collect_demonstrations(training_tracks(2), steps=5, n_cars=2, seed=1)
    assert demos.images.shape == (10, 3, 32, 64) and demos.labels.shape == (10,)
    again = collect_demonstrations(training_tracks(2), steps=5, n_cars=2, seed=1)
    assert np.array_equal(demos.images, again.images)  # seeded


# --- observing, policies, replay ---------------------------------------------------------
def test_observer_stacks_frames_and_restarts_cars():
    sim = DrivingSim(training_tracks(2), max_steps=50)
    sim.reset(seed=0)
    observer = Observer({"mode": "state", "frames": 3})
    first = observer.observe(sim)
    assert first.shape == (2, 3, 6) and np.allclose(first[:, 0], first[:, 2])
    sim.step(np.array([0.5, -0.5]))
    second = observer.observe(sim)
    assert np.allclose(second[:, 1], first[:, 2]) and not np.allclose(second[:, 2], first[:, 2])
    sim.reset(seed=1, cars=[0])
    third = observer.restart(sim, second, [0])
    assert np.allclose(third[0, 0], third[0, 2]) and np.allclose(third[1], second[1])
    with pytest.raises(ValueError, match="observation spec"):
        Observer({"frames": 2})


def test_replay_buffer_is_a_ring():
    buf = ReplayBuffer(3, (1,))
    for k in range(4):
        buf.add(np.full((1, 1), k), [k], [float(k)], np.zeros((1, 1)), [0.0])
    assert len(buf) == 3 and sorted(buf.reward) == [1.0, 2.0, 3.0]
    s, a, *_ = buf.sample(8, np.random.default_rng(0))
    assert s.shape == (8, 1) and set(a.tolist()) <= {1, 2, 3}


def test_policy_heads_and_data_round_trip(tmp_path):
    torch.manual_seed(0)
    obs = np.random.default_rng(0).normal(size=(4, 6)).astype(np.float32)
    for head, outputs, actions in (("linear", 1, None), ("tanh", 1, None),
                                   ("gaussian", 2, None), ("q", 5, STEERING)):
        policy = Policy(MLP(6, outputs), head, {"mode": "state"}, actions)
        steer = policy(obs)
        assert steer.shape == (4,) and np.all(np.abs(steer) <= 1)
        if head == "q":
            assert set(steer.tolist()) <= set(STEERING)
        back = policy_from_data(policy.to_data())
        assert np.array_equal(back(obs), steer)
        assert np.array_equal(load_policy(policy.save(tmp_path / f"{head}.pt"))(obs), steer)
    data = Policy(MLP(6, 1), "linear", {"mode": "state"}).to_data()
    data["state_dict"]["body.0.weight"] = np.zeros((3, 3))
    with pytest.raises(ValueError, match="do not fit"):
        policy_from_data(data)
    with pytest.raises(ValueError, match="head"):
        Policy(MLP(6, 1), "softmax", {"mode": "state"})
    with pytest.raises(ValueError, match="q head"):
        Policy(MLP(6, 3), "q", {"mode": "state"}, STEERING)


# --- short training runs beat the untrained policy ----------------------------------------
TRACKS = heldout_tracks(3)


def _distance(policy):
    return evaluate_policy(policy, TRACKS, max_steps=400).distance.mean()


def test_cloning_and_dagger_learn_to_drive():
    demos = collect_demonstrations(training_tracks(4), steps=40, n_cars=8, seed=0)
    data = make_dataset(demos)
    untrained = train_cloning(*data, epochs=1, lr=1e-12, seed=0)
    policy = train_cloning(*data, epochs=2, seed=0)
    assert policy.record["loss"][-1] < untrained.record["loss"][0]
    assert _distance(policy) > _distance(untrained) + 20
    more = dagger(data, iterations=1, tracks=training_tracks(4), steps=20, n_cars=4,
                  epochs=1, policy=policy)
    assert more.record["samples"] == [len(data[1]) + 80]


@pytest.mark.parametrize("train", [
    lambda: train_dqn(steps=1500, n_cars=16, seed=0),
    lambda: train_reinforce(iterations=15, n_cars=16, horizon=100, seed=0),
    lambda: train_ddpg(steps=1200, n_cars=16, seed=0),
], ids=["dqn", "reinforce", "ddpg"])
def test_a_short_rl_run_beats_the_untrained_policy(train):
    policy = train()
    untrained = policy_from_data({**policy.to_data(), "state_dict": {
        k: v for k, v in build_network(policy.net.config).state_dict().items()}})
    assert _distance(policy) > _distance(untrained) + 20, policy.record["distance"]


def test_plot_record_draws_each_list_against_the_step():
    import matplotlib

    matplotlib.use("Agg")
    from coursekit.driving.agents import plot_record

    record = {"step": [0, 100, 200, 300], "loss": [3.0, 2.0, 1.5, 1.0], "distance": [5.0, 9.0],
              "seconds": 1.5, "empty": []}
    axes = plot_record(record)
    assert [a.get_title() for a in axes] == ["loss", "distance"]  # lists with values only
    assert [a.get_xlabel() for a in axes] == ["step", "step"]
    x, y = axes[1].lines[0].get_data()
    assert x.tolist() == [0, 100] and y.tolist() == [5.0, 9.0]  # x cut to the curve's length
    assert axes[0].title.get_fontsize() == 9
    matplotlib.pyplot.close("all")


def test_a_policy_file_with_code_is_refused_in_one_line(tmp_path):
    class Payload:
        def __reduce__(self):
            return (print, ("ran",))

    torch.save({"network": Payload()}, tmp_path / "evil.pt")
    with pytest.raises(ValueError, match="refused, never run") as refused:
        load_policy(tmp_path / "evil.pt")
    assert "\n" not in str(refused.value) and "weights_only=False" not in str(refused.value)
