"""Looping clips from outside the shipped set walked by the physics walker: a refitted style is played
with its cycle clamped to the walker's range, blended with the shipped walk in hinge space and started
after a foot strike (controllers/cpg_reference.py ``walker_reference``); short rollouts of a DeepMimic
clip and a BVH walk stay up and move."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synergait.controllers import balance
from synergait.controllers.cpg_reference import (REFIT_HOME_STYLE, REFIT_HOME_WEIGHT, REFIT_PERIOD_S,
                                                 START_AFTER_STRIKE, CPGReference, make_reference,
                                                 refit_home_weight)
from synergait.learning import mocap
from synergait.controllers.physics import PhysicsWalker
from synergait.controllers.reference import GaitReferenceError, strike_alignment

DATA = Path(__file__).parent / "data"
SECONDS = 12.0


def _bvh_reference(path):
    return make_reference("cpg", str(path))


@pytest.fixture(scope="module")
def zombie():
    return make_reference("cpg", str(DATA / "clips" / "zombie_walk.txt"))


def test_refitted_style_is_blended_with_the_home_style_on_its_strikes(zombie):
    ref = zombie
    clip = mocap.load_clip(DATA / "clips" / "zombie_walk.txt")
    assert ref.period_s == pytest.approx(REFIT_PERIOD_S[1]) and clip.duration > 1.6  # 1.68 s clamped
    assert ref.home == REFIT_HOME_STYLE
    assert ref.home_weight == pytest.approx(1 - (1 - REFIT_HOME_WEIGHT) * REFIT_PERIOD_S[1] / clip.duration)
    home = CPGReference(model=ref.model, style=REFIT_HOME_STYLE, styles=(REFIT_HOME_STYLE,))
    shift = strike_alignment(ref.strike_phase, ref.style, (REFIT_HOME_STYLE,))[REFIT_HOME_STYLE]
    p = np.arange(16) / 16
    a = ref.home_weight
    want = (1 - a) * ref._own_sample(p) + a * home.sample(p - shift)[0]
    np.testing.assert_allclose(ref.sample(p)[0], want, atol=2e-3)  # tables on different grids
    # the live CPG's targets carry the same blend
    ref.begin(1, 0.01, ref.start_phase)
    q, _, ph = ref.advance()
    np.testing.assert_allclose(q[0], ref.sample(ph[0])[0], atol=0.02)
    assert ref.start_phase == pytest.approx((ref.strike_phase["right"] + START_AFTER_STRIKE) % 1.0)
    assert REFIT_PERIOD_S[0] <= ref.period_s <= REFIT_PERIOD_S[1]


def test_home_weight_grows_with_the_cadence_clamp():
    assert refit_home_weight(1.2, 1.2) == pytest.approx(REFIT_HOME_WEIGHT)
    assert refit_home_weight(4.0, 1.4) == pytest.approx(1 - (1 - REFIT_HOME_WEIGHT) * 0.35)
    assert refit_home_weight(0.8, 0.9) == pytest.approx(1 - (1 - REFIT_HOME_WEIGHT) * 0.8 / 0.9)


def test_home_blend_rejects_a_weight_of_one():
    with pytest.raises(GaitReferenceError, match="home_weight 1.0"):
        CPGReference(style="walk_forward", home="walk", home_weight=1.0)


def test_shipped_styles_are_walked_unchanged():
    ref = make_reference("cpg", "walk_forward")
    assert ref.home is None and ref.start_phase == 0.0
    assert PhysicsWalker(ref, balance.load_gains()).phase0[0] == 0.0


@pytest.mark.parametrize("clip", ["clips/zombie_walk.txt", "clips/stealthy_walk.txt", "bvh/cmu_mb_12_01_walk.bvh",
                                  "bvh/bandai_walk_normal_001.bvh"])
def test_an_outside_clip_walks_and_moves(clip, zombie):
    path = DATA / clip
    if clip.endswith("zombie_walk.txt"):
        ref = zombie
    else:
        ref = _bvh_reference(path) if clip.endswith(".bvh") else make_reference("cpg", str(path))
    w = PhysicsWalker(ref, balance.load_gains(), seed=0)
    assert w.phase0[0] == pytest.approx(ref.start_phase)
    m = w.run(SECONDS).metrics
    # measured over 30 s (`synergait play --physics --clip PATH --seconds 30 --json`): all four stay up
    # (before: falls at 0.9 / 1.0 / 1.0 / 3.9 s); zombie_walk and stealthy_walk walk faster than their clips
    # (0.96 vs 0.67 m/s, 0.67 vs 0.40 m/s): the walker does not walk that slowly
    assert not m["fell"], f"{clip} fell at {m['fall_time_s']} s"
    assert m["path_speed_mps"] > 0.6 and m["distance_m"] > 0.6 * SECONDS


def test_play_reports_how_a_refitted_clip_is_fed(capsys):
    import json

    from synergait import cli

    path = DATA / "clips" / "zombie_walk.txt"
    assert cli.main(["play", "--physics", "--clip", str(path), "--seconds", "1", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    clip = mocap.load_clip(path)
    assert m["refit"]["clip_period_s"] == pytest.approx(clip.duration)
    assert m["refit"]["period_s"] == pytest.approx(REFIT_PERIOD_S[1])
    assert m["refit"]["home_style"] == REFIT_HOME_STYLE
    assert m["refit"]["home_weight"] == pytest.approx(refit_home_weight(clip.duration, REFIT_PERIOD_S[1]))
    assert not m["fell"] and m["path_speed_mps"] > 0.5


def test_bench_clips_keys(capsys):
    import json

    from synergait import cli

    path = DATA / "clips" / "zombie_walk.txt"
    assert cli.main(["bench", "clips", str(path), "--seconds", "1", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    (run,) = r["runs"]
    assert run["clip"] == str(path) and r["falls"] == int(run["fell"]) == 0
    assert run["period_s"] == pytest.approx(REFIT_PERIOD_S[1]) and run["clip_period_s"] > run["period_s"]
    assert run["home_weight"] == pytest.approx(refit_home_weight(run["clip_period_s"], run["period_s"]))


def test_the_user_chooses_the_clip_share():
    """``--clip-share`` / ``clip_share``: the walker plays that share of the clip's own pose (1: the clip
    alone, no home blend); a share outside (0, 1] is refused; a shipped style takes no share."""
    path = str(DATA / "clips" / "zombie_walk.txt")
    half = make_reference("cpg", path, clip_share=0.5)
    assert half.home == REFIT_HOME_STYLE and half.home_weight == pytest.approx(0.5)
    alone = make_reference("cpg", path, clip_share=1.0)
    assert alone.home is None and alone.home_weight == 0.0
    with pytest.raises(GaitReferenceError, match="clip share 0.0"):
        make_reference("cpg", path, clip_share=0.0)


def test_play_reports_the_clip_share_and_refuses_it_for_a_shipped_style(capsys):
    import json

    from synergait import cli

    assert cli.main(["play", "--physics", "--clip", str(DATA / "clips" / "zombie_walk.txt"), "--seconds", "0.5",
                     "--clip-share", "0.4", "--json"]) == 0
    refit = json.loads(capsys.readouterr().out)["refit"]
    assert refit["clip_share"] == pytest.approx(0.4) and refit["home_weight"] == pytest.approx(0.6)
    assert refit["period_s"] == pytest.approx(REFIT_PERIOD_S[1]) and refit["clip_period_s"] > REFIT_PERIOD_S[1]
    assert cli.main(["play", "--physics", "--clip", "walk", "--clip-share", "0.4", "--seconds", "0.5"]) == 2
    assert "--clip-share is for a clip file" in capsys.readouterr().err


def test_a_faded_refitted_style_stands_still(zombie):
    """At the CPG's amplitude 0 (a stop's fade) the blended targets hold still: the home style's cycle
    is scaled about its own means like the refitted style's (before, the home's 83 % kept swinging and a
    standing BVH walker swayed 0.13 m); at amplitude 1 the blend is the table's."""
    ref = zombie
    ref.begin(1, 0.01, ref.start_phase)
    ref.cpg.set_amplitude(0.0)
    poses = np.array([ref.advance()[0][0] for _ in range(150)])  # 1.5 s, the oscillators running
    assert np.ptp(poses[20:], axis=0).max() < 1e-6
    from synergait.controllers import kinematic
    from synergait.angles import wrap

    means = ref.model.style(REFIT_HOME_STYLE).means
    rest = kinematic.channels_to_hinges_fast(np.asarray(means, dtype=float)[None])[0]  # the home's amplitude-0 pose
    a = ref.home_weight
    home_part = (poses[-1] - (1 - a) * ref.cpg.hinge_targets()[0]) / a
    np.testing.assert_allclose(wrap(home_part - rest), 0.0, atol=1e-6)


def test_a_refitted_style_is_commanded_at_the_speed_its_blend_carries(zombie):
    """A refitted style's ``speed_mps`` (what speed commands, stride and cadence scale from) blends the
    clip's speed with the home style's at the home weight, as its root velocity does; ``clip_speed_mps``
    stays the clip's. The walker's feedback keeps the clip's speed in a plain walk (unchanged gait)."""
    ref = zombie
    home = CPGReference(model=ref.model, style=REFIT_HOME_STYLE, styles=(REFIT_HOME_STYLE,))
    clip = mocap.load_clip(DATA / "clips" / "zombie_walk.txt")
    a = ref.home_weight
    assert ref.clip_speed_mps == pytest.approx(ref._clip_ref.speed_mps)
    assert ref.speed_mps == pytest.approx((1 - a) * ref.clip_speed_mps + a * home.speed_mps)
    assert ref.clip_speed_mps < 0.75 < ref.speed_mps  # the zombie clip's 0.69 m/s; the blend 0.93
    w = PhysicsWalker(ref, balance.load_gains(), seed=0)
    assert w.caps.speed_mps == pytest.approx(ref.speed_mps)
    assert w._feedback_speed * w.caps.speed_mps == pytest.approx(ref.clip_speed_mps)
    assert clip.loops


@pytest.mark.parametrize("name", ["bvh/bandai_walk_normal_001.bvh", "bvh/mixamo_beta_walking.bvh", "clips/jog.txt"])
def test_bench_stop_takes_an_outside_clip_and_stands_still(name, capsys):
    """``bench stop --clip FILE`` refits the file as ``play --physics`` does (a BVH file was an error), stops
    within the bounds, stands still (the Bandai walk swayed 0.135 m) and walks off again (the Mixamo walk fell
    4.5 s after its restart); the jog's stop brakes from the speed it walks (braking from its clip's 2.8 m/s
    it fell in its stop)."""
    import json

    from synergait import cli

    assert cli.main(["bench", "stop", "--clip", str(DATA / name), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["passed"], r
    assert r["standing_drift_m"] <= 0.05 and r["restart_distance_m"] >= 5.0


@pytest.mark.parametrize("start", [["--speed-ratio", "1.0"], ["--start", "standing"]])
def test_a_refitted_jog_takes_a_speed_command(start, capsys):
    """Commanded at the speed its blend carries (1.3 m/s), from walking or from standing, the refitted jog
    walks on: commanded at its clip's 2.8 m/s with the speed loop's placement gain it fell in 1.1 s, and from
    standing in 2.2 s."""
    import json

    from synergait import cli

    assert cli.main(["play", "--physics", "--clip", str(DATA / "clips" / "jog.txt"), *start, "--seconds", "6",
                     "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert not m["fell"] and m["path_speed_mps"] > 0.8


@pytest.mark.parametrize("bench", ["stop", "turn", "stop_go", "speed", "push"])
def test_benches_read_a_bvh_clip_with_the_play_options(bench, tmp_path, capsys):
    """Every bench that walks a ``--clip`` takes ``play``'s BVH options (``--mapping``, ``--cycle``,
    ``--retarget``): a mapping file reaches the BVH reader (its error names the file's bad key), and the
    options without a BVH clip are refused."""
    from synergait import cli

    bad = tmp_path / "rig.toml"
    bad.write_text('[mapping]\nchset = "Chest"\n')
    assert cli.main(["bench", bench, "--clip", str(DATA / "bvh" / "bandai_walk_normal_001.bvh"),
                     "--mapping", str(bad)]) == 1
    assert "key 'chset' is not one of our joints" in capsys.readouterr().err
    assert cli.main(["bench", bench, "--cycle", "auto:2"]) == 2
    assert "--cycle is for a BVH --clip (got --clip walk)" in capsys.readouterr().err
