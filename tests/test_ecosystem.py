"""coursekit as the ecosystem uses it: envs by id after a bare ``import coursekit``, the
command line's edges (``--version``, ``python -m coursekit``, one-line errors, progress bars),
``coursekit init``."""

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import coursekit
from coursekit.cli import main
from coursekit.course import course_notebooks, init_course, trained_net
from coursekit.envs import ENV_IDS


def _run(*args, **kwargs):
    return subprocess.run([sys.executable, *args], check=False, capture_output=True, text=True,
                          timeout=120, **kwargs)


def test_every_env_is_made_by_id_after_a_bare_import_coursekit(tmp_path):
    # A fresh interpreter that imports nothing but coursekit: no submodule registers anything.
    script = ("import coursekit, gymnasium as gym, sys\n"
              "assert 'coursekit.driving' not in sys.modules  # registering imports no simulator\n"
              "for env_id in coursekit.envs.ENV_IDS:\n"
              "    env = gym.make(env_id); env.reset(seed=0); env.step(env.action_space.sample())\n"
              "    print(env_id, env.spec.max_episode_steps, env.observation_space.shape)\n")
    done = _run("-c", script, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert len(done.stdout.splitlines()) == len(ENV_IDS) == 4
    assert {"coursekit/GridWorld-v0", "coursekit/DeepTraffic-v0", "coursekit/Driving-v0",
            "coursekit/DrivingImage-v0"} == set(ENV_IDS)


def test_the_image_variant_passes_gymnasiums_checker():
    # (the classes behind the other ids are checked in test_gridworld, test_deeptraffic_env
    # and test_driving)
    check_env(gym.make("coursekit/DrivingImage-v0", n_tracks=2).unwrapped,
              skip_render_check=True)


@pytest.mark.parametrize("env_id,vector", [("coursekit/DeepTraffic-v0", "DeepTrafficVectorEnv"),
                                           ("coursekit/Driving-v0", "VectorDrivingEnv"),
                                           ("coursekit/DrivingImage-v0", "VectorDrivingEnv")])
def test_vector_entry_points_give_the_fast_vector_envs(env_id, vector):
    env = gym.make_vec(env_id, num_envs=3)
    assert type(env).__name__ == vector
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, *gym.make(env_id).observation_space.shape)


def test_the_grid_world_has_an_episode_limit():
    env = gym.make("coursekit/GridWorld-v0")  # "always left" never reaches a terminal
    env.reset(seed=0)
    for step in range(1, 1000):
        _, _, terminated, truncated, _ = env.step(3)
        if terminated or truncated:
            break
    assert (step, terminated, truncated) == (100, False, True)


def test_the_image_variant_is_what_natures_cnn_takes():
    space = gym.make("coursekit/DrivingImage-v0").observation_space
    assert space.shape == (64, 128, 1) and space.dtype == np.uint8
    assert space.low.min() == 0 and space.high.max() == 255
    # the image is the camera's picture with a channel axis, nothing else
    image = gym.make("coursekit/DrivingImage-v0", seed=3)
    camera = gym.make("coursekit/Driving-v0", height=64, width=128, seed=3)
    np.testing.assert_array_equal(image.reset()[0][..., 0], camera.reset()[0])
    three = gym.make("coursekit/DrivingImage-v0", offsets=(1.0, 0.0, -1.0))
    assert three.observation_space.shape == (64, 128, 3)  # one channel per camera


@pytest.mark.parametrize("env_id", ["coursekit/DeepTraffic-v0", "coursekit/Driving-v0"])
def test_same_step_autoreset_returns_the_new_episode_and_the_final_obs(env_id):
    kwargs = {"frames": 90} if "Deep" in env_id else {"observation": "rays", "max_steps": 4}
    same = gym.make_vec(env_id, 2, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    nxt = gym.make_vec(env_id, 2, **kwargs)
    actions = np.zeros(same.action_space.shape, dtype=same.action_space.dtype)
    obs_s, _ = same.reset(seed=5)
    obs_n, _ = nxt.reset(seed=5)
    for _ in range(3 if "Deep" in env_id else 4):  # up to the end of the first episodes
        obs_s, r_s, te_s, tr_s, info = same.step(actions)
        obs_n, r_n, te_n, tr_n, _ = nxt.step(actions)
    assert (te_s | tr_s).all() and (te_n | tr_n).all()
    np.testing.assert_array_equal(r_s, r_n)
    assert info["_final_obs"].all()
    for i in range(2):
        np.testing.assert_array_equal(info["final_obs"][i], obs_n[i])  # the last observation
    # the next-step env shows its new episode one step later, with reward 0
    obs_n, r_n, *_ = nxt.step(actions)
    assert not np.array_equal(obs_s, info["final_obs"].tolist())
    assert obs_s.shape == obs_n.shape and (r_n == 0).all()
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec(env_id, 2, autoreset_mode="Disabled", **kwargs)


# ----------------------------------------------------------------------------------------------
# The command line
# ----------------------------------------------------------------------------------------------
def test_version_and_python_dash_m(tmp_path):
    done = _run("-m", "coursekit", "--version", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == f"coursekit {coursekit.__version__}"


BAD_INPUTS = [
    (["grade", "/nonexistent/abs/lab1_mdp.ipynb", ".", "--out", "g"], "no such solution notebook"),
    (["grade", "lab1_mdp", ".", "--out", "g", "--solutions", "nowhere"], "--solutions DIR"),
    (["demo", "regimes", "--out", "x.unknown"], "an image file matplotlib writes"),
    (["demo", "regimes", "--out", "nowhere/x.png"], "no such folder"),
    (["deeptraffic", "evaluate", "PICTURE"], "a net file (.pt) or a ConvNetJS network file"),
    (["deeptraffic", "evaluate", "BROKEN"], "is not a ConvNetJS network file"),
    (["deeptraffic", "evaluate", "missing.json"], "no such file"),
    (["deeptraffic", "watch", "0", "--out", "x.mp4"], "a .gif file"),
    (["driving", "watch", "--out", "x.mp4"], "a .gif file"),
]


@pytest.mark.parametrize("argv,expected", BAD_INPUTS, ids=[" ".join(a[:2]) + " " + a[-1]
                                                           for a, _ in BAD_INPUTS])
def test_bad_input_is_one_clear_line(argv, expected, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    (tmp_path / "broken.json").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    argv = [{"PICTURE": "x.png", "BROKEN": "broken.json"}.get(a, a) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert expected in err


def test_grade_finds_the_lab_in_the_solutions_folder_given(tmp_path, monkeypatch, capsys):
    from coursekit.grading import resolve_lab

    solutions = tmp_path / "instructor"
    solutions.mkdir()
    (solutions / "lab1_mdp.ipynb").write_text("{}")
    monkeypatch.chdir(tmp_path)
    assert resolve_lab("lab1_mdp", solutions) == (solutions / "lab1_mdp.ipynb").resolve()
    assert resolve_lab("lab1", solutions) == (solutions / "lab1_mdp.ipynb").resolve()
    with pytest.raises(FileNotFoundError, match="--solutions"):
        resolve_lab("lab1_mdp")  # no solutions/ here


def test_evaluate_has_the_python_apis_defaults_and_no_bars_in_a_log(capsys):
    import inspect

    from coursekit.cli import build_parser
    from coursekit.deeptraffic import evaluate

    args = build_parser().parse_args(["deeptraffic", "evaluate", "0"])
    signature = inspect.signature(evaluate).parameters
    for name in ("mode", "protocol", "seed", "runs", "frames"):
        assert getattr(args, name) == signature[name].default, name
    # stderr is not a terminal here (pytest captures it): no progress bar, only the result
    assert main(["deeptraffic", "evaluate", "0", "--runs", "2", "--frames", "60"]) == 0
    out, err = capsys.readouterr()
    assert "exact mode" in out and err == ""


def test_no_progress_turns_the_bars_off_even_on_a_terminal(monkeypatch):
    from coursekit.cli import _progress, build_parser

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    parser = build_parser()
    for argv in (["grade", "lab1_mdp", "subs", "--out", "g"],
                 ["deeptraffic", "evaluate", "0"], ["deeptraffic", "train", "c.py", "--out", "n.pt"],
                 ["deeptraffic", "leaderboard", "subs", "--out", "lb"]):
        assert _progress(parser.parse_args(argv)) is True
        assert _progress(parser.parse_args(argv + ["--no-progress"])) is False
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)
    assert _progress(parser.parse_args(["deeptraffic", "evaluate", "0"])) is False


# ----------------------------------------------------------------------------------------------
# Course files and coursekit init
# ----------------------------------------------------------------------------------------------
def test_the_package_finds_the_course_files():
    labs = [p.name for p in course_notebooks("labs")]
    assert "lab1_mdp.ipynb" in labs and len(labs) >= 4
    assert len(course_notebooks("lectures")) >= 4
    net = json.loads(trained_net("default").read_text())
    assert net["layers"][0]["layer_type"] == "input"
    with pytest.raises(ValueError, match="labs, lectures"):
        course_notebooks("solutions")


def test_init_copies_the_notebooks_and_keeps_a_students_work(tmp_path):
    course = tmp_path / "course"
    done = init_course(course, kernel=False)
    assert sorted(p.name for p in (course / "labs").iterdir()) == \
        sorted(p.name for p in course_notebooks("labs"))
    assert len(done["copied"]) == len(course_notebooks("labs")) + len(course_notebooks("lectures"))
    work = course / "labs" / "lab1_mdp.ipynb"
    work.write_text("my answers")
    again = init_course(course, kernel=False)
    assert work.read_text() == "my answers" and work in again["kept"] and not again["copied"]
    (tmp_path / "file").write_text("x")
    assert main(["init", str(tmp_path / "file"), "--no-kernel"]) == 2
