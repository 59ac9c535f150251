"""The render path: GL backend choice, clear errors, no broken files, and real frames where a
backend exists (runs with `apt-get install libosmesa6` or EGL; skips cleanly elsewhere)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from synergait import render
from synergait.cli import main


def test_no_backend_names_what_to_install(monkeypatch):
    monkeypatch.setattr(render, "probe", lambda backend, timeout_s=60.0: False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    with pytest.raises(render.RenderError) as err:
        render.ensure_backend()
    text = str(err.value)
    assert "tried MUJOCO_GL=glfw, egl, osmesa" in text
    assert "apt-get install libegl1" in text and "apt-get install libosmesa6" in text


def test_user_backend_first_then_egl_then_osmesa(monkeypatch):
    tried = []

    def fake(backend, timeout_s=60.0):
        tried.append(backend)
        return backend == "osmesa"

    monkeypatch.setattr(render, "probe", fake)
    monkeypatch.setenv("MUJOCO_GL", "glx")
    assert render.choose_backend() == "osmesa"
    assert tried == ["glx", "egl", "osmesa"]


def test_failed_video_leaves_no_file(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "v.mp4"
    with pytest.raises(RuntimeError, match="boom"):
        with render.VideoWriter(out, (64, 48), 10) as video:
            video.send(np.zeros((48, 64, 3), dtype=np.uint8))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_viewer_without_display_points_to_video(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["play", "--kinematic", "--viewer", "--seconds", "1"]) == 2
    err = capsys.readouterr().err
    assert "--viewer needs a display" in err and "--video FILE.mp4" in err


def test_missing_ffmpeg_is_one_message(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(render, "ensure_backend", lambda: "osmesa")

    def no_ffmpeg():
        raise render.RenderError(f"writing MP4 needs ffmpeg (missing); {render.FFMPEG_HINT}")

    monkeypatch.setattr(render, "ensure_ffmpeg", no_ffmpeg)
    out = tmp_path / "never.mp4"
    assert main(["play", "--kinematic", "--video", str(out), "--seconds", "1"]) == 2
    assert "pip install imageio-ffmpeg" in capsys.readouterr().err
    assert not out.exists()


BACKEND = render.choose_backend()


@pytest.mark.skipif(BACKEND is None, reason="no offscreen OpenGL backend here (apt-get install libosmesa6)")
@pytest.mark.parametrize("clip", ["walk", str(Path(__file__).parent / "data" / "bvh" / "cmu_mb_12_01_walk.bvh")],
                         ids=["shipped", "bvh"])
def test_video_has_the_asked_length_and_is_not_blank(tmp_path, clip):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "walk.mp4"
    env = {**os.environ, "MUJOCO_GL": BACKEND}
    cmd = [sys.executable, "-m", "synergait", "play", "--kinematic", "--clip", clip, "--seconds", "1", "--fps", "10",
           "--size", "64x48", "--video", str(out)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    n, secs = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert n == 10 and secs == pytest.approx(1.0, abs=0.05)
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    frame = np.frombuffer(next(reader), dtype=np.uint8).reshape(meta["size"][1], meta["size"][0], 3)
    assert frame.std() > 5.0  # the scene is drawn, not a blank image
    assert [p.name for p in tmp_path.iterdir()] == ["walk.mp4"]
    assert out.stat().st_mode & 0o044  # readable by others like any new file (not mkstemp's 0600)


@pytest.mark.skipif(BACKEND is None, reason="no offscreen OpenGL backend here (apt-get install libosmesa6)")
def test_crowd_video_draws_the_skeletons(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "crowd.mp4"
    env = {**os.environ, "MUJOCO_GL": BACKEND}
    cmd = [sys.executable, "-m", "synergait", "crowd", "father_son", "--seconds", "1", "--fps", "10",
           "--size", "64x48", "--video", str(out), "--json"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    video = json.loads(done.stdout)["video"]
    assert video == {"path": str(out), "frames": 10, "fps": 10, "width": 64, "height": 48}
    n, secs = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert n == 10 and secs == pytest.approx(1.0, abs=0.05)
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert tuple(meta["size"]) == (64, 48)
    frame = np.frombuffer(next(reader), dtype=np.uint8).reshape(48, 64, 3)
    assert frame.std() > 5.0
    assert [p.name for p in tmp_path.iterdir()] == ["crowd.mp4"]


def test_recorded_run_without_skeletons_is_named():
    from synergait.controllers import scenarios as sc

    res = sc.run_scenario("father_son", seconds=0.5)  # not recorded
    with pytest.raises(render.RenderError, match="scenario 'father_son': the run has no recorded skeletons"):
        render.scenario_video(res, "never.mp4")
