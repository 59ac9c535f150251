"""Short physics rollouts of every shipped looping style as the starting style and of looping clip
files from outside the shipped set (refitted into the shipped model's sources, walked as CPG styles),
with the shipped gains: each stays up and moves at about its reference speed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synergait.controllers import balance
from synergait.controllers.cpg_reference import REFIT_PERIOD_S, CPGReference, make_reference, refit_style
from synergait.controllers.physics import PhysicsWalker
from synergait.controllers.reference import ClipReference, GaitReferenceError
from synergait.learning import mocap

CLIPS = Path(__file__).parent / "data" / "clips"
SECONDS = 6.0


def _walk(ref, seconds=SECONDS):
    return PhysicsWalker(ref, balance.load_gains(), seed=0).run(seconds).metrics


@pytest.mark.parametrize("style", ["walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1"])
def test_looping_styles_walk_as_the_starting_style(style):
    ref = make_reference("cpg", style)
    m = _walk(ref)
    assert not m["fell"], f"{style} fell at {m['fall_time_s']} s"
    assert m["reference_speed_mps"] == pytest.approx(ref.path_speed_mps, rel=1e-12)
    assert m["path_speed_mps"] == pytest.approx(ref.path_speed_mps, rel=0.25)


def test_turning_styles_walk_their_curve():
    """A turning style walks a curve in its own direction; the walking heading advances at the style's
    own turn rate and follows the pelvis (``WalkerConfig.heading_follow``), so it stays with the body."""
    for style in ("turn_left0", "turn_left1", "turn_right0", "turn_right1"):
        ref = make_reference("cpg", style)
        w = PhysicsWalker(ref, balance.load_gains(), seed=0)
        turned = [0.0, float(w.pelvis_yaw()[0])]  # the pelvis's accumulated yaw, last yaw

        def count(wk):
            y = float(wk.pelvis_yaw()[0])
            turned[0] += (y - turned[1] + np.pi) % (2 * np.pi) - np.pi
            turned[1] = y

        r = w.run(SECONDS, callback=count)
        m = r.metrics
        assert not m["fell"]
        own = ref.yaw_rate * SECONDS  # the style's clip turn over the run
        # measured with the shipped gains over 6 s: the body turns 0.4-0.6 of the clip's turn, more than
        # 1.5 rad (turn_left0 1.52 of 2.55 rad, turn_left1 2.78 of 4.72, turn_right0 -3.54 of -8.42,
        # turn_right1 -2.22 of -4.49)
        assert 0.2 < turned[0] / own < 1.0 and abs(turned[0]) > 1.2
        assert abs(w.yaw_cmd[0] - turned[0]) < 0.4  # the heading frame stays with the body
        # a curve, not a straight line: the direction of travel (pelvis displacement over a gait cycle) turns
        # its way from the first cycle to the last: measured +0.56 / +1.01 / -1.20 / -0.75 rad (walk: -0.23;
        # before the stance ankle let go of the clip's roll, turn_right0 +0.21)
        k = int(round(ref.period_s / w.dt))
        first, last = r.pelvis[0, k, :2] - r.pelvis[0, 0, :2], r.pelvis[0, -1, :2] - r.pelvis[0, -1 - k, :2]
        travel_turn = float(np.angle(complex(*last) / complex(*first)))
        assert travel_turn * np.sign(own) > 0.4, (style, travel_turn)


def test_strike_phases_are_half_a_cycle_apart_for_every_style():
    for style in ("walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1"):
        sp = ClipReference(mocap.shipped_clip(style)).strike_phase
        gap = (sp["left"] - sp["right"]) % 1.0
        assert 0.38 < gap < 0.62, (style, sp)


def test_a_clip_file_outside_the_model_becomes_a_cpg_style_with_the_clips_timing():
    path = CLIPS / "zombie_walk.txt"
    clip = mocap.load_clip(path)
    ref = make_reference("cpg", str(path))
    assert isinstance(ref, CPGReference) and ref.style == "zombie_walk"
    assert "zombie_walk" in ref.model.styles and "zombie_walk" not in CPGReference().model.styles
    # the clip's cadence, clamped to the walker's range (zombie_walk's 1.68 s cycle -> 1.4 s), its speed (the
    # speed commands scale from, speed_mps, blends it with the home style's: tests/test_refit_walker.py)
    assert ref.period_s == pytest.approx(min(clip.duration, REFIT_PERIOD_S[1]))
    assert ref.clip_speed_mps == pytest.approx(clip.mean_speed)
    # the CPG's own limit cycle reproduces the clip's hinge angles (refit into the model's fixed sources)
    q_clip = ClipReference(clip).sample(np.arange(64) / 64)[0]
    q_cpg = ref._own_sample(np.arange(64) / 64)
    assert np.sqrt(np.mean((q_clip - q_cpg) ** 2)) < 0.1
    w = PhysicsWalker(ref, balance.load_gains(), seed=0)
    w.run(0.3)
    assert not w.fell[0] and w.t == pytest.approx(0.3)


def test_refit_keeps_a_file_named_like_a_model_style_apart():
    clip = mocap.shipped_clip("walk")
    model, name, q = refit_style(clip)
    assert name == "walk_refit" and "walk" in model.styles and q > 0.9


def test_refit_rejects_a_one_shot_clip():
    with pytest.raises(GaitReferenceError, match="'punch'.*one-shot"):
        refit_style(mocap.shipped_clip("punch"))


def _bench_json(capsys, argv):
    import json

    from synergait import cli

    assert cli.main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_bench_speed_keys_and_commanded_speed(capsys):
    r = _bench_json(capsys, ["bench", "speed", "--json", "--ratios", "0.8", "--seconds", "3", "--window", "1"])
    row = r["ratios"]["0.8"]
    assert set(row) >= {"fell", "commanded_mps", "measured_mps"}
    assert row["commanded_mps"] == pytest.approx(0.8 * mocap.shipped_clip("walk").mean_speed, rel=1e-3)
    assert not row["fell"] and r["max_ratio_error"] == pytest.approx(abs(row["measured_mps"] / row["commanded_mps"] - 1),
                                                                     abs=1e-3)


def test_bench_morph_keys(capsys):
    r = _bench_json(capsys, ["bench", "morph", "--json", "--styles", "walk", "walk_forward", "--weights", "0.5",
                             "--seconds", "2"])
    assert r["blend"] == "parameters" and len(r["runs"]) == 1
    run = r["runs"][0]
    assert (run["a"], run["b"], run["weight"]) == ("walk", "walk_forward", 0.5)
    assert r["falls"] == int(run["fell"]) == 0
