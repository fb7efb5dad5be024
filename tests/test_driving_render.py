"""coursekit.driving: pictures, the GIF command, manual-driving recording, the benchmark."""

import argparse
import runpy
from pathlib import Path

import numpy as np
import pytest

from coursekit.driving import DrivingEnv, expert_steering
from coursekit.driving.cli import add_parser
from coursekit.driving.manual import Demonstration
from coursekit.driving.render import animate, frame_image, player, record

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_driving.py"


def test_render_and_recording():
    env = DrivingEnv("camera", track="figure8", render_mode="rgb_array", seed=0)
    env.reset()
    for _ in range(5):
        env.step(expert_steering(env))
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert env.trail.shape == (6, 2)
    rec = record("noisy-expert", "oval", steps=30)
    assert len(rec) == 31 and rec.images.shape == (31, 32, 64)
    assert animate(rec, every=5) is not None
    assert player(rec, static=True) is not None
    assert frame_image(rec.sim, zoom=20).shape == img.shape


def test_widget_player_at_natural_size_with_a_static_fallback():
    import base64

    from coursekit.display import png_size

    rec = record("expert", "oval", steps=20)
    box = player(rec, every=5, static=False)
    _play, slider = box.children[0].children
    image = box.children[-1]
    width, height = png_size(image.value)
    assert (width, height) == (640, 320)  # the 8 x 4 inch figure at 80 dpi
    assert image.layout.width == "640px" and box.layout.align_items == "flex-start"
    first = image.value
    slider.value = slider.max
    assert image.value != first  # the car moved
    assert base64.b64decode(box._repr_mimebundle_()["image/png"]) == image.value


def test_watch_command_writes_a_gif(tmp_path):
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "drive.gif"
    args = parser.parse_args(["driving", "watch", "--track", "3", "--out", str(out),
                              "--steps", "12", "--every", "4"])
    assert args.func(args) == 0 and out.stat().st_size > 0
    bad = parser.parse_args(["driving", "watch", "--track", "monza", "--out", str(out)])
    assert bad.func(bad) == 2


def test_manual_demonstration_records_steps_and_expert_labels():
    demo = Demonstration(observation="camera", track="oval", start="line")
    for _ in range(5):
        demo.step(0.0)
    data = demo.arrays()
    assert data["observations"].shape == (5, 32, 64)
    assert data["actions"].shape == data["expert_actions"].shape == (5,)
    with pytest.raises(ValueError, match="finite"):
        demo.step(float("nan"))


def test_benchmark_runs_quick(capsys):
    runpy.run_path(str(BENCH), run_name="bench")["main"](["--quick"])
    assert "DrivingEnv, 1 car" in capsys.readouterr().out
