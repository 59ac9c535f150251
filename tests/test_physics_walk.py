"""Short headless rollouts of the physics walker, the play command and the viewer path (determinism:
tests/test_determinism.py)."""

from __future__ import annotations

import importlib
import json
import os
import re
import sys

import numpy as np
import pytest

from synergait import cli
from synergait.controllers import balance, physics
from synergait.controllers.physics import ControlPeriodError, PhysicsWalker, WalkerConfig
from synergait.controllers.reference import ClipReference, GaitReferenceError
from synergait.learning import mocap


@pytest.fixture(scope="module")
def ref():
    return ClipReference(mocap.shipped_clip("walk"))


@pytest.fixture(scope="module")
def walk4(ref):
    w = PhysicsWalker(ref, balance.load_gains(), seed=0)
    return w.run(4.0)


def test_reference_interface(ref):
    assert ref.period_s == pytest.approx(38 * 0.033332, rel=1e-3)
    q, qd = ref.sample(0.25)
    assert q.shape == (28,) and qd.shape == (28,)
    qs, _ = ref.sample(np.array([0.25, 1.25]))
    np.testing.assert_allclose(qs[0], qs[1])  # periodic
    np.testing.assert_allclose(qs[0], q)
    # phase 0 is the clip's first frame
    np.testing.assert_allclose(ref.sample(0.0)[0], mocap.hinge_targets(ref.clip)[0], atol=1e-9)
    # velocity is the phase derivative over the period
    eps = 1e-4
    fd = (ref.sample(0.3 + eps)[0] - ref.sample(0.3 - eps)[0]) / (2 * eps * ref.period_s)
    np.testing.assert_allclose(ref.sample(0.3)[1], fd, atol=0.05)
    # the two touch-downs are half a cycle apart
    gap = (ref.strike_phase["left"] - ref.strike_phase["right"]) % 1.0
    assert 0.4 < gap < 0.6
    row = ref.features(0.3)
    np.testing.assert_allclose(row[:28], ref.sample(0.3)[0])


def test_reference_rejects_one_shot_clip():
    with pytest.raises(GaitReferenceError, match="'punch' is a one-shot clip"):
        ClipReference(mocap.shipped_clip("punch"))


def test_control_period_must_be_a_multiple_of_the_step(ref):
    with pytest.raises(ControlPeriodError, match="0.0075 s is not a positive integer multiple of the physics step 0.005 s"):
        PhysicsWalker(ref, config=WalkerConfig(timestep=0.005, control_period=0.0075))


def test_walks_forward_and_stays_up(walk4):
    m = walk4.metrics
    assert not m["fell"]
    assert m["seconds"] == pytest.approx(4.0, abs=0.011)
    assert walk4.pelvis[0, :, 2].min() > 0.7
    forward = walk4.pelvis[0, -1, 0] - walk4.pelvis[0, 0, 0]
    assert forward > 2.0  # metres in 4 s
    # the stance leg alternates: at least 4 touch-downs in 4 s
    assert np.count_nonzero(np.diff(walk4.stance[0])) >= 4


def test_metrics_keys_and_ranges(walk4):
    m = walk4.metrics
    for key in ("fell", "distance_m", "mean_speed_mps", "tracking_rmse_rad", "foot_slip_mps",
                "realtime_factor", "controller_share"):
        assert key in m
    assert 0.0 < m["tracking_rmse_rad"] < 0.5
    assert 0.0 <= m["foot_slip_mps"] < 0.5
    assert m["controller_share"] > 0.0


def test_only_actuators_move_the_character(ref):
    w = PhysicsWalker(ref, balance.load_gains(), seed=0)
    w.run(0.5)
    d = w.data
    assert np.all(d.qfrc_applied == 0.0) and np.all(d.xfrc_applied == 0.0)
    assert w.model.neq == 0  # no welds or other equality constraints
    root = w.idx[0].qvel_root
    assert np.all(d.qfrc_actuator[root:root + 6] == 0.0)  # nothing acts on the free joint


def test_two_characters_walk_side_by_side(ref):
    w = PhysicsWalker(ref, balance.load_gains(), n_characters=2, seed=0)
    r = w.run(2.0)
    assert r.pelvis.shape[0] == 2 and not r.fell.any()
    np.testing.assert_allclose(r.pelvis[0, :, 0], r.pelvis[1, :, 0], atol=1e-6)  # same gait, same start
    np.testing.assert_allclose(r.pelvis[1, :, 1] - r.pelvis[0, :, 1], 1.5, atol=1e-6)


def test_gains_file_round_trip_and_unknown_key(tmp_path):
    g = balance.BalanceGains(lean=0.05)
    p = tmp_path / "g.json"
    p.write_text(json.dumps({"gains": g.to_dict()}))
    assert balance.load_gains(p) == g
    p.write_text(json.dumps({"gains": {"no_such_gain": 1.0}}))
    with pytest.raises(balance.GainsFileError, match="unknown balance gain"):
        balance.load_gains(p)


def test_shipped_gains_carry_their_command():
    from synergait.paths import DATA_DIR

    doc = json.loads((DATA_DIR / "balance_gains.json").read_text())
    assert doc["command"].startswith(".venv/bin/python -m synergait.controllers.walker_tuning")
    assert set(doc["gains"]) == {f.name for f in balance.fields(balance.BalanceGains)}


def test_play_json(capsys):
    assert cli.main(["play", "--physics", "--seconds", "1.0", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["fell"] is False and m["seconds"] == pytest.approx(1.0, abs=0.011)
    assert m["distance_m"] > 0.5


def test_play_speed_ratio_commands_a_speed(capsys):
    """--speed-ratio R commands R x the style's speed: the slow run walks a shorter path than the fast one."""
    paths = {}
    for ratio in ("0.7", "1.3"):
        assert cli.main(["play", "--physics", "--seconds", "6", "--speed-ratio", ratio, "--json"]) == 0
        m = json.loads(capsys.readouterr().out)
        assert m["fell"] is False
        assert m["commanded_speed_mps"] == pytest.approx(float(ratio) * m["reference_chord_speed_mps"])  # as bench speed
        paths[ratio] = m["path_speed_mps"]
    assert paths["0.7"] < paths["1.3"] - 0.1, paths
    assert cli.main(["play", "--kinematic", "--speed-ratio", "0.7"]) == 2


def test_play_text_summary(capsys):
    assert cli.main(["play", "--physics", "--seconds", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "stayed up" in out and "mean speed" in out and "controller" in out


def test_viewer_path_imports_and_refuses_without_display(monkeypatch):
    from synergait import render

    importlib.import_module("synergait.commands.play")
    if not os.environ.get("DISPLAY"):
        monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
        monkeypatch.setattr(sys, "platform", "linux")
        with pytest.raises(render.RenderError, match="--viewer needs a display"):
            render.open_viewer(None, None)
    else:
        assert callable(importlib.import_module("mujoco.viewer").launch_passive)


def test_push_and_steer_benchmarks_are_discovered():
    from synergait.benchmarks import discover

    found = discover()
    assert {"push", "steer"} <= set(found)
    assert found["steer"].schedule(10.0, 60.0, 1.0) == (pytest.approx(np.pi / 2), 1.0)
    assert found["steer"].schedule(45.0, 60.0, 1.0) == (0.0, pytest.approx(0.7))


def test_push_benchmark_pushes_only_during_the_window(ref):
    from synergait.benchmarks import push

    # an impulse far beyond recovery fells the walker; none keeps it up (2 s before, 1 s after)
    g = balance.load_gains()
    assert push.survives(ref, g, 0.0, (1.0, 0.0), 2.0, 1.0)
    assert not push.survives(ref, g, 400.0, (0.0, 1.0), 2.0, 1.0)


def test_morph_reference_blends_and_walker_resets_it(ref):
    from synergait.controllers.reference import MorphReference

    turns = [ClipReference(mocap.shipped_clip(n)) for n in ("turn_left0", "turn_right1")]
    morph = MorphReference([ref] + turns)
    np.testing.assert_allclose(morph.sample(0.3)[0], ref.sample(0.3)[0])  # base only at start
    morph.set_weights([0.5, 0.5, 0.0])
    assert morph.yaw_rate > ref.clip.cycle_yaw_delta / ref.period_s
    with pytest.raises(GaitReferenceError, match="summing to 1"):
        morph.set_weights([0.5, 0.6, 0.0])
    PhysicsWalker(morph, balance.load_gains())
    np.testing.assert_array_equal(morph.weights, [1.0, 0.0, 0.0])


def test_minimal_reference_interface_is_enough_to_run(ref):
    """A reference with only period_s, hinges, strike_phase and sample() (e.g. the synergy CPG) runs."""
    from synergait.controllers.reference import GaitReference

    class Minimal(GaitReference):
        period_s = ref.period_s
        hinges = ref.hinges
        strike_phase = dict(ref.strike_phase)
        speed_mps = ref.speed_mps

        def sample(self, phase):
            return ref.sample(phase)

    w = PhysicsWalker(Minimal(), balance.load_gains())
    r = w.run(0.3)
    assert np.all(np.isfinite(r.qpos)) and r.time[-1] == pytest.approx(0.3)


@pytest.mark.parametrize("command, what", [
    ({"speed": float("nan")}, "speed command nan is not finite"),
    ({"speed": -0.5}, "speed command -0.5 m/s is negative"),
    ({"yaw": float("inf")}, "yaw command inf is not finite"),
    ({"speed": [1.0, 2.0, 3.0]}, "expected a number or one per character (2)"),
    ({"yaw": "north"}, "yaw command 'north'"),
])
def test_bad_commands_are_refused_and_change_nothing(command, what):
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import WalkerCommandError

    w = PhysicsWalker(make_reference("cpg", "walk"), n_characters=2)
    before = (w.speed_cmd.copy(), w.yaw_target.copy(), w.mode.copy())
    with pytest.raises(WalkerCommandError, match=re.escape(what)):
        w.set_command(**command)
    np.testing.assert_array_equal(w.speed_cmd, before[0])
    np.testing.assert_array_equal(w.yaw_target, before[1])
    np.testing.assert_array_equal(w.mode, before[2])


def test_crab_angle_is_the_walking_direction_off_the_pelvis():
    """crab_angle_deg: a body moving at +30 deg while its pelvis points at 0 crabs +30 deg; one moving where it
    points, 0; a pelvis yaw that wraps past pi changes nothing."""
    T = 400
    t = np.arange(T) * 0.01
    for heading, drift in ((0.0, 30.0), (3.1, 0.0), (-1.0, -12.0)):
        move = heading + np.radians(drift)
        pel = np.stack([t * np.cos(move), t * np.sin(move), np.full(T, 0.9)], axis=-1)[None]
        yaw = np.full((1, T), heading) + 0.05 * np.sin(2 * np.pi * t)  # a sway of the yaw over a 1 s cycle
        yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
        assert physics.crab_angle_deg(pel, yaw, 100) == pytest.approx(drift, abs=0.01)
    assert physics.crab_angle_deg(pel[:, :120], yaw[:, :120], 100) is None  # second half shorter than a cycle
