"""MuJoCo offscreen render: backend choice, one-line refusals, and real frames where GL exists."""

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from navsim.cli.main import main
from navsim.figures.render import (
    choose_backend,
    frame_times,
    has_display,
    missing_library,
    with_sky,
)

BACKEND = choose_backend()
NO_GL = missing_library(BACKEND)


def test_backend_choice():
    assert choose_backend({"MUJOCO_GL": "EGL"}) == "egl"
    if sys.platform.startswith("linux"):
        assert choose_backend({}, gpu=True) == "egl"
        assert choose_backend({}, gpu=False) == "osmesa"


def test_a_missing_osmesa_names_the_package_in_one_line():
    message = missing_library("osmesa", find=lambda name: None)
    assert "libosmesa6" in message and "\n" not in message
    assert missing_library("osmesa", find=lambda name: "libOSMesa.so.8") is None
    assert missing_library("glfw", find=lambda name: None) is None


def test_render_without_osmesa_is_one_line_exit_2(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr("navsim.figures.render.choose_backend", lambda *a, **k: "osmesa")
    monkeypatch.setattr("ctypes.util.find_library", lambda name: None)
    out = tmp_path / "r.mp4"
    assert main(["render", "--objects", "15", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "libosmesa6" in err[0] and err[0].startswith("navsim render:")
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["render", "--out", "x.avi"], "--out"),
        (["render", "--out", "x.png", "--width", "8"], "--width"),
        (["render", "--out", "x.png", "--frames", "0"], "--frames"),
        (["render"], "--out"),
    ],
)
def test_render_argument_errors_are_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_view_without_a_display_says_so(monkeypatch, capsys):
    if sys.platform in ("darwin", "win32"):
        pytest.skip("a desktop platform always has a display")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not has_display()
    assert main(["view", "--objects", "15"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no display" in err[0]


def test_frame_times_and_sky():
    np.testing.assert_allclose(frame_times(10.0, 3), [0.0, 5.0, 10.0])
    assert frame_times(7.5, 1).tolist() == [7.5]  # a still shows the end
    with pytest.raises(ValueError):
        frame_times(1.0, 0)
    image = np.zeros((4, 2, 3), dtype=np.uint8)
    image[1, 1] = (200, 10, 10)
    sky = with_sky(image)
    assert tuple(sky[1, 1]) == (200, 10, 10) and sky[0, 0].min() > 100


@pytest.mark.skipif(NO_GL is not None, reason=f"no offscreen OpenGL here: {NO_GL}")
def test_render_writes_the_requested_frames(tmp_path):
    """A fresh process, as from the shell: MUJOCO_GL must be chosen before mujoco is imported."""
    import imageio_ffmpeg

    video, still, animated = tmp_path / "r.mp4", tmp_path / "r.png", tmp_path / "a.png"
    common = ["--agent", "binary-t075", "--objects", "15", "--seed", "1"]
    size = ["--width", "160", "--height", "120"]
    script = (
        "import sys; from navsim.cli.main import main; "
        f"sys.exit(main({['render', *common, '--out', str(video), '--frames', '6', *size]!r}) "
        f"or main({['render', *common, '--out', str(still), *size]!r}) "
        f"or main({['render', *common, '--out', str(animated), '--frames', '3', *size]!r}))"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(video))
    assert frames == 6
    with Image.open(still) as image:
        assert image.size == (160, 120) and getattr(image, "n_frames", 1) == 1
        pixels = np.asarray(image.convert("RGB"))
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 20  # a scene, not one colour
    with Image.open(animated) as image:
        assert image.n_frames == 3
    assert f"(MUJOCO_GL={BACKEND})" in done.stderr
    # progress: what is flown, then the frames drawn out of the total
    assert "navsim render: flying binary-t075 N=15 seed=1" in done.stderr
    assert "/6 [" in done.stderr and "/3 [" in done.stderr  # the bar knows the total
