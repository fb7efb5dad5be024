"""The DeepTraffic learner: net input, schedule, memory, TD target, trainer, files, training."""

import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from coursekit.deeptraffic import (
    Agent,
    NetFileError,
    TrainingConfig,
    default_config,
    evaluate,
    load_agent,
    train,
)
from coursekit.deeptraffic.brain import (
    Brain,
    ConvNetJSSGD,
    ReplayMemory,
    build_network,
    epsilon_schedule,
    net_input,
    net_input_size,
    td_loss,
    td_target,
)
from coursekit.deeptraffic.leaderboard import leaderboard

SMALL = {"train_iterations": 4000, "learning_steps_total": 3000, "learning_steps_burnin": 300,
         "start_learn_threshold": 300, "n_roads": 16, "learning_rate": 0.003}


# -- net input ------------------------------------------------------------------------------

def test_net_input_with_no_temporal_window_is_the_state():
    state = np.arange(6, dtype=np.float32).reshape(2, 3)
    x = net_input(state, np.zeros((2, 0, 3), np.float32), np.zeros((2, 0), np.int64))
    assert np.array_equal(x, state)
    assert net_input_size(30, 0) == 30


def test_net_input_with_temporal_window_one_appends_last_state_and_scaled_one_hot():
    S = 3
    state = np.array([[0.1, 0.2, 0.3]], np.float32)
    past = np.array([[[0.4, 0.5, 0.6]]], np.float32)
    x = net_input(state, past, np.array([[2]]))
    # the original: current state, then the state one decision back, then its action as a
    # one-hot vector whose hot value is num_states
    expected = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0, 0, S, 0, 0]
    assert np.allclose(x, [expected])
    assert x.shape[1] == net_input_size(S, 1) == 11


def test_net_input_with_temporal_window_three_orders_the_past_most_recent_first():
    S, T = 2, 3
    state = np.full((1, S), 9.0, np.float32)
    past = np.array([[[1, 1], [2, 2], [3, 3]]], np.float32)  # 1 = one decision back
    x = net_input(state, past, np.array([[4, 0, 1]]))[0]
    assert x.shape == (net_input_size(S, T),) == (S + T * (S + 5),)
    assert list(x[:2]) == [9, 9]
    blocks = x[2:].reshape(T, S + 5)
    assert np.array_equal(blocks[:, :S], past[0])
    assert np.array_equal(blocks[:, S:].argmax(axis=1), [4, 0, 1])
    assert np.array_equal(blocks[:, S:].max(axis=1), [S, S, S])


def test_brain_builds_the_temporal_window_from_its_own_past():
    cfg = default_config(temporal_window=1)
    brain = Brain(cfg, n_agents=2, seed=0)
    s0 = np.full((2, 30), 0.5, np.float32)
    a0 = brain.forward(s0)  # the first T decisions of the brain's life: action 0
    assert np.array_equal(a0, [0, 0])
    brain.forward(np.ones((2, 30), np.float32))
    x = brain.net_window[1]
    assert np.array_equal(x[:, :30], np.ones((2, 30)))
    assert np.array_equal(x[:, 30:60], s0)
    assert np.array_equal(x[:, 60:], np.tile([30.0, 0, 0, 0, 0], (2, 1)))


# -- epsilon, memory, TD target, loss, trainer ------------------------------------------------

def test_epsilon_schedule_is_the_originals():
    cfg = default_config(learning_steps_burnin=1000, learning_steps_total=10000,
                         epsilon_min=0.05, epsilon_test_time=0.01)
    assert epsilon_schedule(0, cfg) == 1.0
    assert epsilon_schedule(1000, cfg) == 1.0
    assert epsilon_schedule(5500, cfg) == pytest.approx(0.5)
    assert epsilon_schedule(9000, cfg) == pytest.approx(1 - 8000 / 9000)
    assert epsilon_schedule(10000, cfg) == 0.05  # clamped at epsilon_min
    assert epsilon_schedule(10 ** 6, cfg) == 0.05
    assert epsilon_schedule(5500, cfg, learning=False) == 0.01


def test_replay_memory_fills_in_order_then_replaces_random_slots():
    memory = ReplayMemory(4, 2, np.random.default_rng(0))
    for k in range(3):
        memory.add(np.full((1, 2), k), [k], [k], np.full((1, 2), k))
    assert len(memory) == 3 and list(memory.actions[:3]) == [0, 1, 2]
    memory.add(np.full((3, 2), 7), [7, 8, 9], [0, 0, 0], np.zeros((3, 2)))
    # the last free slot first, then uniformly random slots; in turn, so a later one wins
    expected = [0, 1, 2, 7]
    for slot, action in zip(np.random.default_rng(0).integers(0, 4, 2), [8, 9]):
        expected[slot] = action
    assert len(memory) == 4 and list(memory.actions) == expected
    states, actions, _, _ = memory.sample(5, batches=3)
    assert states.shape == (3, 5, 2) and actions.shape == (3, 5)


def test_td_target_and_loss_on_a_hand_made_batch():
    r = torch.tensor([1.0, -0.5])
    next_q = torch.tensor([[0.0, 2.0, 1.0, 0, 0], [3.0, -1.0, 0, 0, 0]])
    assert torch.allclose(td_target(r, next_q, 0.5), torch.tensor([2.0, 1.0]))
    # Double DQN: the online net chooses, the target net values
    online = torch.tensor([[0.0, 0.0, 5.0, 0, 0], [0.0, 5.0, 0, 0, 0]])
    assert torch.allclose(td_target(r, next_q, 0.5, online), torch.tensor([1.5, -1.0]))
    q = torch.tensor([[1.0, 0, 0, 0, 0], [0, 0, 0, 4.0, 0]])
    a = torch.tensor([0, 3])
    y = torch.tensor([2.0, 1.0])
    assert td_loss(q, a, y).item() == pytest.approx(0.5 * (1 + 9))
    assert td_loss(q, a, y, "huber").item() == pytest.approx(0.5 + 2.5)


def test_convnetjs_sgd_divides_gradient_and_weight_decay_by_the_batch():
    net = torch.nn.Sequential(torch.nn.Linear(2, 1))
    with torch.no_grad():
        net[0].weight[:] = torch.tensor([[1.0, -2.0]])
        net[0].bias[:] = 0.5
    sgd = ConvNetJSSGD(net, learning_rate=0.1, momentum=0.0, l2_decay=0.2, batch_size=4)
    grads = [torch.tensor([[4.0, 4.0]]), torch.tensor([8.0])]
    sgd.step(grads)
    # w -= lr * (g + l2 * w) / batch; the bias gets no decay
    assert torch.allclose(net[0].weight, torch.tensor([[1 - 0.1 * (4 + 0.2) / 4,
                                                        -2 - 0.1 * (4 - 0.4) / 4]]))
    assert torch.allclose(net[0].bias, torch.tensor([0.5 - 0.1 * 8 / 4]))


def test_brain_stores_each_action_with_the_reward_that_followed_it():
    cfg = default_config(start_learn_threshold=100)
    brain = Brain(cfg, n_agents=1, seed=0)
    states = [np.full((1, 30), k / 10, np.float32) for k in range(4)]
    actions = [brain.learn(states[0], 0.0)]
    for k in range(1, 4):
        actions.append(brain.learn(states[k], float(k)))  # reward k follows action k-1
    assert len(brain.memory) == 2  # the latest experience completes at the next decision
    for i in range(2):
        assert np.allclose(brain.memory.states[i], states[i][0])
        assert brain.memory.actions[i] == actions[i][0]
        assert brain.memory.rewards[i] == i + 1
        assert np.allclose(brain.memory.next_states[i], states[i + 1][0])
    assert brain.age == 4 and brain.sgd_steps == 0


def test_n_step_returns_store_the_discounted_rewards_and_the_state_n_later():
    cfg = default_config(start_learn_threshold=100, gamma=0.5, n_step=3)
    brain = Brain(cfg, n_agents=1, seed=0, faithful=False)
    states = [np.full((1, 30), k / 10, np.float32) for k in range(6)]
    actions = [brain.learn(states[0], 0.0)]
    for k in range(1, 6):
        actions.append(brain.learn(states[k], float(k)))  # reward k follows action k-1
    assert len(brain.memory) == 2  # (s_0, a_0, r_0 + g r_1 + g^2 r_2, s_3), then from s_1
    for i in range(2):
        assert np.allclose(brain.memory.states[i], states[i][0])
        assert brain.memory.actions[i] == actions[i][0]
        assert brain.memory.rewards[i] == pytest.approx((i + 1) + 0.5 * (i + 2) + 0.25 * (i + 3))
        assert np.allclose(brain.memory.next_states[i], states[i + 3][0])
    assert brain.bootstrap_gamma == 0.125
    faithful = Brain(cfg, n_agents=1, seed=0)  # the original learner ignores n_step
    assert faithful.n_step == 1 and faithful.bootstrap_gamma == 0.5


def test_the_learning_rate_falls_to_final_learning_rate_over_the_training():
    cfg = default_config(optimizer="adam", learning_rate=1e-3, final_learning_rate=1e-4,
                         train_iterations=1000, start_learn_threshold=10, updates_per_step=1)
    brain = Brain(cfg, n_agents=100, seed=0, faithful=False)
    lrs = []
    for _ in range(10):
        brain.learn(np.random.default_rng(0).random((100, 30), np.float32), np.zeros(100))
        lrs.append(brain.optimizer.param_groups[0]["lr"])
    assert lrs[0] == 1e-3  # no update before start_learn_threshold
    assert lrs[-2] == pytest.approx(1e-3 + 0.9 * (1e-4 - 1e-3))  # updated at age 900 of 1000
    assert lrs[-1] == pytest.approx(1e-4)  # at train_iterations
    assert lrs == sorted(lrs, reverse=True)


def test_network_follows_the_layer_definitions_and_convnetjs_initialisation():
    cfg = default_config(layer_defs=[{"type": "input", "out_depth": 30},
                                     {"type": "fc", "num_neurons": 20, "activation": "tanh"},
                                     {"type": "fc", "num_neurons": 10, "activation": "relu"},
                                     {"type": "regression", "num_neurons": 5}])
    net = build_network(cfg, torch.Generator().manual_seed(0))
    kinds = [type(m).__name__ for m in net]
    assert kinds == ["Linear", "Tanh", "Linear", "ReLU", "Linear"]
    assert torch.all(net[0].bias == 0) and torch.all(net[2].bias == 0.1)
    big = build_network(default_config(layer_defs=[{"type": "fc", "num_neurons": 2000},
                                                   {"type": "regression", "num_neurons": 5}]))
    assert big[0].weight.std().item() == pytest.approx((1 / 30) ** 0.5, rel=0.05)


@pytest.mark.parametrize("changes, message", [
    ({"layer_defs": [{"type": "fc", "num_neurons": 10}]}, "last layer must be"),
    ({"layer_defs": [{"type": "conv", "num_neurons": 3},
                     {"type": "regression", "num_neurons": 5}]}, "not supported"),
    ({"layer_defs": [{"type": "fc", "num_neurons": 10, "activation": "maxout"},
                     {"type": "regression", "num_neurons": 5}]}, "activation"),
    ({"layer_defs": [{"type": "regression", "num_neurons": 4}]}, "5 neurons"),
    ({"layer_defs": [{"type": "input", "out_depth": 31},
                     {"type": "regression", "num_neurons": 5}]}, "out_depth 31"),
    ({"gamma": 1.5}, "gamma"),
    ({"patches_ahead": -1}, "patches_ahead"),
    ({"other_agents": 10}, "other_agents"),
    ({"learning_steps_burnin": 20000}, "learning_steps_burnin"),
    ({"random_action_distribution": [0.5, 0.5]}, "random_action_distribution"),
    ({"optimizer": "rmsprop"}, "optimizer"),
    ({"n_step": 0}, "n_step"),
    ({"final_learning_rate": -1.0}, "final_learning_rate"),
])
def test_bad_settings_are_refused_with_a_clear_message(changes, message):
    with pytest.raises((ValueError, TypeError), match=message):
        default_config(**changes)


def test_unknown_setting_names_are_listed():
    with pytest.raises(ValueError, match="unknown setting"):
        TrainingConfig.from_dict({"lanesSide": 1})


# -- saved nets -----------------------------------------------------------------------------

def _agent(cfg=None, seed=0):
    cfg = cfg or default_config()
    return Agent(cfg, build_network(cfg, torch.Generator().manual_seed(seed)),
                 record={"mph": [50.0, 60.5]})


def test_save_and_load_round_trip(tmp_path):
    agent = _agent(default_config(temporal_window=2, lanes_side=2, patches_behind=3))
    path = agent.save(tmp_path / "net.pt")
    loaded = load_agent(path, config=agent.config)
    inputs = np.random.default_rng(0).random((50, agent.config.num_states))
    assert np.array_equal(loaded(inputs), agent(inputs))
    assert loaded.config == agent.config and loaded.record == {"mph": [50.0, 60.5]}


def test_a_failed_save_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    path = _agent(seed=1).save(tmp_path / "net.pt")
    before = path.read_bytes()

    def disk_full(data, f):  # half a file written, then the disk is full
        Path(f).write_bytes(b"PK\x03\x04")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", disk_full)
    with pytest.raises(OSError, match="No space left"):
        _agent().save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["net.pt"]


def test_loading_refuses_a_file_trained_for_another_config(tmp_path):
    path = _agent().save(tmp_path / "net.pt")
    with pytest.raises(NetFileError, match="patches_ahead: file 10, config 20"):
        load_agent(path, config=default_config(patches_ahead=20))


def test_loading_never_runs_code_from_the_file(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    path = tmp_path / "evil.pt"
    torch.save({"format": "coursekit-deeptraffic-net", "payload": Evil()}, path)
    with pytest.raises(NetFileError, match="refused, never executed") as refused:
        load_agent(path)
    assert "weights_only=False" not in str(refused.value)  # no advice to turn the check off
    path.write_bytes(pickle.dumps(Evil(), protocol=2))
    with pytest.raises(NetFileError):
        load_agent(path)
    assert not marker.exists()


def test_loading_refuses_broken_files(tmp_path):
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(NetFileError):
        load_agent(tmp_path / "text.pt")
    data = torch.load(_agent().save(tmp_path / "ok.pt"), weights_only=True)
    data["state_dict"]["0.weight"] = torch.zeros(3, 3)
    torch.save(data, tmp_path / "shape.pt")
    with pytest.raises(NetFileError, match="do not fit"):
        load_agent(tmp_path / "shape.pt")
    data = torch.load(tmp_path / "ok.pt", weights_only=True)
    data["state_dict"]["0.weight"][0, 0] = float("nan")
    torch.save(data, tmp_path / "nan.pt")
    with pytest.raises(NetFileError, match="NaN"):
        load_agent(tmp_path / "nan.pt")
    with pytest.raises(FileNotFoundError):
        load_agent(tmp_path / "missing.pt")
    assert zipfile.is_zipfile(tmp_path / "ok.pt")


def test_agent_with_temporal_window_remembers_each_row():
    agent = _agent(default_config(temporal_window=1))
    x = np.random.default_rng(1).random((3, 30)).astype(np.float32)
    first = agent(x)
    assert np.array_equal(agent._past_states[0][:, 0], x)
    assert np.array_equal(agent._past_actions[0][:, 0], first)
    agent(x[:2])  # a different batch: the memory starts over
    assert agent._past_states.shape[1] == 2


# -- training -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def trained():
    return train(default_config(**SMALL), seed=0, progress=False)


def test_short_training_run_beats_the_untrained_net(trained):
    untrained = _agent(default_config(**SMALL), seed=0)
    before = evaluate(untrained, runs=40, mode="fast").score
    after = evaluate(trained, runs=40, mode="fast").score
    assert after > before + 8, (before, after)
    record = trained.record
    assert record["decisions"][-1] == 4000 and len(record["mph"]) == len(record["epsilon"])
    assert record["epsilon"][0] == 1.0 and record["epsilon"][-1] == 0.0
    assert record["sgd_steps"] > 3000


def test_training_is_reproducible():
    cfg = default_config(**dict(SMALL, train_iterations=800, start_learn_threshold=100))
    a, b = (train(cfg, seed=3, progress=False) for _ in range(2))
    for (k, va), vb in zip(a.net.state_dict().items(), b.net.state_dict().values()):
        assert torch.equal(va, vb), k
    assert a.record["mph"] == b.record["mph"]


def test_modern_options_train(tmp_path):
    cfg = default_config(**dict(SMALL, train_iterations=1200, start_learn_threshold=200,
                                optimizer="adam", target_update=50, double_dqn=True,
                                loss="huber", updates_per_step=2))
    agent = train(cfg, seed=0, faithful=False, progress=False, checkpoint=tmp_path / "c.pt",
                  checkpoint_every=400)
    steps = agent.record["sgd_steps"]
    assert steps > 0 and steps % 2 == 0  # updates_per_step SGD steps per batched decision
    assert load_agent(tmp_path / "c.pt").record["decisions"][-1] == agent.record["decisions"][-1]


# -- the command line and the competition ---------------------------------------------------

def test_cli_train_then_evaluate_a_net_file(tmp_path):
    config = tmp_path / "config.py"
    config.write_text("train_iterations = 600\nstart_learn_threshold = 100\nn_roads = 8\n"
                      "lanes_side = 2\n")
    out = tmp_path / "net.pt"
    run = [sys.executable, "-m", "coursekit.cli", "deeptraffic"]
    done = subprocess.run(run + ["train", str(config), "--out", str(out)], capture_output=True, check=False,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert load_agent(out).config.lanes_side == 2
    done = subprocess.run(run + ["evaluate", str(out), "--runs", "10", "--frames", "300"],
                          capture_output=True, check=False, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "score" in done.stdout
    bad = tmp_path / "bad.py"
    bad.write_text("gamma = 3\n")
    done = subprocess.run(run + ["train", str(bad), "--out", str(out)], capture_output=True, check=False,
                          text=True, timeout=300)
    assert done.returncode == 2 and "gamma must be" in done.stderr


def test_leaderboard_ranks_good_nets_and_reports_bad_files(tmp_path, trained):
    subs = tmp_path / "subs"
    subs.mkdir()
    trained.save(subs / "alice.pt")
    _agent().save(subs / "bob.pt")
    (subs / "carol.pt").write_bytes(b"\x80\x04not a net")
    (subs / "dave.txt").write_text("my net is great")
    rows = leaderboard(subs, tmp_path / "out", mode="fast", runs=20, frames=1000, workers=2,
                       progress=False)
    names = [r["submission"] for r in rows]
    assert names[:2] == ["alice", "bob"] and set(names[2:]) == {"carol", "dave"}
    assert rows[0]["score"] > rows[1]["score"] and rows[0]["rank"] == 1
    assert "not a coursekit DeepTraffic net file" in rows[names.index("carol")]["error"]
    table = (tmp_path / "out" / "leaderboard.md").read_text()
    assert "| 1 | alice |" in table and "carol.pt" in table
    assert (tmp_path / "out" / "leaderboard.csv").read_text().startswith("rank,submission")


def test_convnetjs_sgd_classic_momentum():
    net = torch.nn.Sequential(torch.nn.Linear(1, 1))
    with torch.no_grad():
        net[0].weight[:] = 1.0
        net[0].bias[:] = 0.0
    sgd = ConvNetJSSGD(net, learning_rate=0.1, momentum=0.9, l2_decay=0.0, batch_size=2)
    w = net[0].weight
    sgd.step([torch.tensor([[2.0]]), torch.tensor([0.0])])  # dw = -0.1 * 2 / 2 = -0.1
    assert w.item() == pytest.approx(0.9)
    sgd.step([torch.tensor([[2.0]]), torch.tensor([0.0])])  # dw = 0.9 * -0.1 - 0.1 = -0.19
    assert w.item() == pytest.approx(0.71)


def test_keep_best_returns_the_best_validated_net():
    from coursekit.deeptraffic.train import validate

    cfg = default_config(**dict(SMALL, train_iterations=1600, start_learn_threshold=200))
    agent = train(cfg, seed=1, progress=False, keep_best=800, validation_runs=8)
    scores = [score for _, score in agent.record["validation"]]
    assert len(scores) == 2 and agent.record["best_validation"] == max(scores)
    assert validate(agent, 8) == max(scores)  # the returned weights are the best ones


def test_evaluate_takes_a_trained_nets_game_settings():
    agent = _agent(default_config(patches_ahead=4, lanes_side=2))
    result = evaluate(agent, runs=3, frames=200, mode="fast")
    assert result.config == agent.config.game
    with pytest.raises(ValueError, match="trained on 20 inputs"):
        evaluate(agent, runs=3, frames=200, mode="fast", patches_ahead=5)


def test_instructor_config_is_a_valid_modern_setting():
    from coursekit.deeptraffic.brain import instructor_config

    cfg = instructor_config()
    assert cfg.network_size == 7 * 50 and cfg.optimizer == "adam" and cfg.double_dqn
    assert instructor_config(gamma=0.9).gamma == 0.9


def test_config_files_with_unknown_or_javascript_names_are_refused(tmp_path):
    from coursekit.deeptraffic.config_files import config_from_file

    path = tmp_path / "c.py"
    path.write_text("lanes_side = 2\npatchesAhead = 20\ntemporal_windw = 3\n")
    with pytest.raises(ValueError, match=r"patchesAhead \(did you mean patches_ahead\?\)"):
        config_from_file(path)
    path.write_text("import numpy as np\nlanes_side = np.int64(2)\ngamma = np.float64(0.7)\n")
    cfg = config_from_file(path)
    assert type(cfg.lanes_side) is int and type(cfg.gamma) is float


def test_more_bad_settings():
    with pytest.raises(ValueError, match="never learns"):
        default_config(experience_size=100)
    with pytest.raises(ValueError, match="momentum"):
        default_config(momentum=5.0)
    cfg = default_config(random_action_distribution=[0.2, 0.2, 0.2, 0.2, 0.2000001])
    assert sum(cfg.random_action_distribution) == pytest.approx(1, abs=1e-12)
    with pytest.raises(ValueError, match="n_roads"):
        train(default_config(), n_roads=0, progress=False)
    torch.manual_seed(0)
    expected = torch.rand(1)
    torch.manual_seed(0)
    default_config()  # checking a config leaves torch's random state alone
    assert torch.equal(torch.rand(1), expected)


def test_ragged_weights_are_a_net_file_error(tmp_path):
    data = torch.load(_agent().save(tmp_path / "ok.pt"), weights_only=True)
    data["state_dict"]["0.weight"] = [[1.0, 2.0], [3.0]]
    torch.save(data, tmp_path / "ragged.pt")
    with pytest.raises(NetFileError, match="not arrays of numbers"):
        load_agent(tmp_path / "ragged.pt")


def test_the_shipped_instructor_net_loads_as_its_config():
    from pathlib import Path

    from coursekit.deeptraffic.brain import instructor_config

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "instructor_net.pt"
    agent = load_agent(path, config=instructor_config())
    assert agent.record["best_validation"] >= 72.0
    assert evaluate(agent, runs=20, frames=1000, mode="fast").score > 60


def test_plot_record_draws_speed_epsilon_and_loss():
    import matplotlib

    matplotlib.use("Agg")
    from coursekit.deeptraffic.curves import plot_record

    record = {"decisions": [0, 30, 60], "mph": [40.0, 55.0, 66.0], "epsilon": [1.0, 0.5, 0.1],
              "loss": [0.5, 0.2, 0.1]}
    fig = plot_record(record)
    assert [a.get_title() for a in fig.axes] == ["speed while learning", "exploration", "loss"]
    assert fig.axes[1].get_ylim() == (-0.02, 1.02) and fig.axes[2].get_yscale() == "log"
    assert fig.axes[0].lines[0].get_data()[1].tolist() == [40.0, 55.0, 66.0]
    assert plot_record({**record, "loss": [0.0] * 3}).axes[2].get_yscale() == "linear"
    matplotlib.pyplot.close("all")
