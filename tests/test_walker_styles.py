"""Short physics rollouts of every shipped looping style as the starting style and of looping clip
files from outside the shipped set (refitted into the shipped model's sources, walked as CPG styles),
with the shipped gains: each stays up and moves at about its reference speed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synergait.controllers import balance
from synergait.controllers.cpg_reference import CPGReference, make_reference, refit_style
from synergait.controllers.physics import PhysicsWalker
from synergait.controllers.reference import ClipReference, ReferenceError
from synergait.learning import mocap

CLIPS = Path(__file__).parent / "data" / "clips"
SECONDS = 6.0


def _walk(ref, seconds=SECONDS):
    return PhysicsWalker(ref, balance.load_gains(), seed=0).run(seconds).metrics


@pytest.mark.parametrize("style", ["walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1"])
def test_every_looping_style_walks_as_the_starting_style(style):
    ref = make_reference("cpg", style)
    m = _walk(ref)
    assert not m["fell"], f"{style} fell at {m['fall_time_s']} s"
    assert m["path_speed_mps"] == pytest.approx(ref.speed_mps, rel=0.25)


def test_turning_styles_walk_their_curve():
    """The heading follows the style's own turn (its clip's turn per cycle), in the right direction."""
    for style in ("turn_left0", "turn_right1"):
        ref = make_reference("cpg", style)
        w = PhysicsWalker(ref, balance.load_gains(), seed=0)
        w.run(SECONDS)
        turned = float(w.pelvis_yaw()[0])
        expected = ref.yaw_rate * SECONDS
        assert np.sign(turned) == np.sign(expected)
        assert abs(turned) > 0.5 * abs(expected)


def test_strike_phases_are_half_a_cycle_apart_for_every_style():
    for style in ("walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1"):
        sp = ClipReference(mocap.shipped_clip(style)).strike_phase
        gap = (sp["left"] - sp["right"]) % 1.0
        assert 0.38 < gap < 0.62, (style, sp)


def test_a_clip_file_outside_the_model_is_refitted_and_walked():
    path = CLIPS / "zombie_walk.txt"
    ref = make_reference("cpg", str(path))
    assert isinstance(ref, CPGReference) and ref.style == "zombie_walk"
    assert ref.period_s == pytest.approx(mocap.load_clip(path).duration)
    assert ref.speed_mps == pytest.approx(mocap.load_clip(path).mean_speed)
    m = _walk(ref)
    assert not m["fell"], f"zombie_walk fell at {m['fall_time_s']} s"
    assert m["path_speed_mps"] == pytest.approx(ref.speed_mps, rel=0.35)


def test_refit_keeps_a_file_named_like_a_model_style_apart():
    clip = mocap.shipped_clip("walk")
    model, name, q = refit_style(clip)
    assert name == "walk*" and "walk" in model.styles and q > 0.9


def test_refit_rejects_a_one_shot_clip():
    with pytest.raises(ReferenceError, match="'punch'.*one-shot"):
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
