"""Real BVH files from public repositories (tests/data/bvh/PROVENANCE.md): rig detection, units,
up axis, segment alignment, gait cycles, refit through the CLI, export and read-back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from synergait.cli import main
from synergait.learning import bvh, clips, cycles, export, mocap, rigs
from synergait.learning.errors import UnknownJointError

DATA = Path(__file__).parent / "data" / "bvh"
CMU = DATA / "cmu_mb_12_01_walk.bvh"
PYMO = DATA / "generic_pymo_walk.bvh"
BANDAI = DATA / "bandai_walk_normal_001.bvh"
BIOVISION = DATA / "biovision_pybvh_test2.bvh"
MIXAMO = DATA / "mixamo_beta_walking.bvh"

# file -> (rig family, their joint for our chest, right knee, unit, up axis)
EXPECTED = {
    CMU: ("cmu_motionbuilder", "Spine1", "RightLeg", "cmu", "y"),
    PYMO: ("generic", "Spine", "RightLeg", "inch", "y"),
    BANDAI: ("bandai", "Chest", "LowerLeg_R", "cm", "y"),
    BIOVISION: ("cmu_3dsmax", "Chest4", "RightKnee", "cm", "y"),
    MIXAMO: ("mixamo", "Beta:Spine2", "Beta:RightLeg", "cm", "y"),
}


@pytest.mark.parametrize("path", list(EXPECTED), ids=lambda p: p.stem)
def test_rig_units_and_up_axis_detected(path):
    family, chest, knee, unit, up = EXPECTED[path]
    clip, report = bvh.analyse_bvh(path)
    assert report.rig == family
    inverse = {v: k for k, v in report.mapping.items()}
    assert inverse["chest"] == chest and inverse["right_knee"] == knee
    assert set(report.mapping.values()) == {"root", *mocap.JOINTS}
    assert report.unit == unit and report.up == up
    assert 1.3 < report.height_m < 2.0  # metres
    assert 0.7 < report.leg_m < 1.0
    assert clip.joints == mocap.SKELETON and np.isfinite(clip.angles).all()


def test_mixamo_prefix_and_daz_names_are_recognised():
    parents = [-1, 0, 1, 2, 3, 4, 3, 6, 7, 3, 9, 10, 0, 12, 13, 0, 15, 16]
    base = ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm",
            "RightShoulder", "RightArm", "RightForeArm", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg",
            "RightLeg", "RightFoot"]
    for names in (base, [f"mixamorig:{n}" for n in base]):
        match = rigs.detect_rig(names, parents)
        assert match.family == "mixamo"
        assert match.mapping["chest"].endswith("Spine2") and match.mapping["left_elbow"].endswith("LeftForeArm")
    daz = ["hip", "abdomen", "chest", "neck", "head", "lCollar", "lShldr", "lForeArm", "rCollar", "rShldr",
           "rForeArm", "lThigh", "lShin", "lFoot", "rThigh", "rShin", "rFoot"]
    match = rigs.detect_rig(daz, [-1, 0, 1, 2, 3, 2, 5, 6, 2, 8, 9, 0, 11, 12, 0, 14, 15])
    assert match.family == "cmu_daz"
    assert (match.mapping["chest"], match.mapping["right_knee"], match.mapping["left_shoulder"]) == \
        ("chest", "rShin", "lShldr")


def test_unknown_rig_lists_unmatched_joints_and_closest_names():
    names = ["root", "torso", "noggin", "L_upperleg_x", "L_knee_x", "L_ankle_x", "R_thigh2", "R_shin2", "R_ft"]
    with pytest.raises(rigs.UnknownRigError) as err:
        rigs.detect_rig(names, [-1, 0, 1, 0, 3, 4, 0, 6, 7], where="odd.bvh")
    text = str(err.value)
    assert text.startswith("odd.bvh: unknown rig")
    assert "right_shoulder: none of rightarm" in text and "left_hip: none of leftupleg" in text
    assert "closest in the file: R_thigh2" in text  # difflib
    assert "--mapping FILE.toml" in text


def test_mapping_file_gives_the_same_clip(tmp_path):
    _, report = bvh.analyse_bvh(BANDAI)
    lines = ["[mapping]"] + [f'{ours} = "{theirs}"' for theirs, ours in report.mapping.items()]
    path = tmp_path / "bandai.toml"
    path.write_text("\n".join(lines) + "\n")
    auto = clips.resolve_clip(BANDAI)
    mapped = clips.resolve_clip(BANDAI, mapping=path)
    np.testing.assert_allclose(mapped.angles, auto.angles, atol=1e-12)
    path.write_text('[mapping]\nchset = "Chest"\n')
    with pytest.raises(UnknownJointError, match=r"key 'chset' is not one of our joints \(did you mean 'chest'\?\)"):
        clips.resolve_clip(BANDAI, mapping=path)


@pytest.mark.parametrize("align", ["rest", "motion"])
def test_cmu_neutral_walk_has_no_false_ankle_roll(align):
    clip, _ = bvh.analyse_bvh(CMU, align=align)
    h = mocap.channels_to_hinges(clip.angles)[1:]  # frame 0 of cgspeed files is a T-pose
    for side in ("right", "left"):
        assert abs(h[:, mocap.HINGES.index(f"{side}_ankle_x")].mean()) < 0.08  # was -/+0.34 rad (20 deg)


def test_cycle_specs():
    assert cycles.parse_cycle_spec("auto") == cycles.CycleSpec("auto", 1)
    assert cycles.parse_cycle_spec("auto:3") == cycles.CycleSpec("auto", 3)
    assert cycles.parse_cycle_spec(None).kind == "none"
    spec = cycles.parse_cycle_spec("1.2s:2.3s,10:40")
    assert cycles.window_frames(spec, 0.01, 500, "f.bvh") == [(120, 230), (10, 40)]
    with pytest.raises(cycles.CycleError, match="outside the clip's frames 0..99"):
        cycles.window_frames(cycles.parse_cycle_spec("50:120"), 0.01, 100, "f.bvh")
    with pytest.raises(cycles.CycleError, match="expected 'auto', 'auto:N', 'none' or START:END"):
        cycles.parse_cycle_spec("middle")


def test_best_cycle_is_one_stride_and_closes():
    clip, _ = bvh.analyse_bvh(CMU)
    found = cycles.find_cycles(clip)
    best = found[0]
    period = cycles.stride_period(mocap.channels_to_hinges(clip.angles), clip.dt)
    assert 1.0 < period < 1.5  # a stride (two steps) of a walk [s]
    assert abs((best.end - best.start) * clip.dt - period) < 0.25 * period
    score = [c.residual_rad + cycles.TURN_WEIGHT * abs(c.turn_rad) for c in found]
    assert best.residual_rad < 0.1 and score[0] == min(score)
    assert abs(best.turn_rad) < 0.3  # a straight walk
    assert cycles.TURN_WEIGHT == 0.0 and best.residual_rad == min(c.residual_rad for c in found)
    assert all(a.end <= b.start or b.end <= a.start for a in found for b in found if a is not b)
    loop = cycles.cut_cycle(clip, [(best.start, best.end)])
    assert loop.loops and loop.n_frames == best.end - best.start
    averaged = cycles.cut_cycle(clip, [(c.start, c.end) for c in found[:2]])
    assert averaged.loops and averaged.n_frames == round(np.mean([c.end - c.start for c in found[:2]]))


def test_gait_clip_walks_forward_on_our_scale():
    clip = clips.resolve_clip(CMU, gait=True)
    assert clip.loops
    assert clip.cycle_root_delta[0] > 0.5 and abs(clip.cycle_root_delta[1]) < 1e-9
    assert 0.7 < clip.mean_speed < 1.4


@pytest.mark.parametrize("path", [CMU, PYMO, BANDAI, MIXAMO], ids=lambda p: p.stem)
def test_refit_of_a_whole_walk_file_reaches_q(path, capsys):
    assert main(["synergies", "refit", "--clip", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["q"] >= 0.85


def test_inspect_json(capsys):
    assert main(["mocap", "inspect", str(CMU), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rig"] == "cmu_motionbuilder" and out["frames"] == 524 and out["up_axis"] == "y"
    assert out["fps"] == pytest.approx(120.0, rel=1e-3)
    assert out["mapping"]["RightUpLeg"] == "right_hip"
    assert out["cycles"] and set(out["cycles"][0]) >= {"start", "end", "residual_rad"}
    lo, mean, hi = out["hinges"]["right_knee"]
    assert lo < mean < hi < 0.1 and lo < -1.0


def test_export_round_trip_through_bvhio(tmp_path):
    import bvhio

    walk = mocap.shipped_clip("walk")
    h = mocap.hinge_targets(walk)
    path = export.write_bvh(tmp_path / "walk.bvh", h, walk.root_pos, walk.root_quat, walk.dt)
    container = bvhio.readAsBvh(str(path))
    assert container.FrameCount == walk.n_frames and container.FrameTime == pytest.approx(walk.dt)
    assert len(bvhio.readAsHierarchy(str(path)).layout()) == 18
    back, report = bvh.analyse_bvh(path)
    assert report.rig == "synergait" and report.unit == "m" and report.align == "none"
    np.testing.assert_allclose(mocap.channels_to_hinges(back.angles), h, atol=1e-6)
    np.testing.assert_allclose(back.root_pos, walk.root_pos, atol=1e-6)
    assert not list(tmp_path.glob("*.part"))


def test_humanoid_offsets_match_the_mjcf_model():
    import mujoco

    from synergait.mjcf.scene import build_scene

    model, (pfx,) = build_scene(1)
    body = {"chest": "chest", "neck": "head", "right_shoulder": "right_upper_arm", "right_elbow": "right_forearm",
            "left_shoulder": "left_upper_arm", "left_elbow": "left_forearm", "right_hip": "right_thigh",
            "right_knee": "right_shin", "right_ankle": "right_foot", "left_hip": "left_thigh",
            "left_knee": "left_shin", "left_ankle": "left_foot"}
    for joint, parent, offset in export.HUMANOID_OFFSETS:
        if joint in body:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, pfx + body[joint])
            np.testing.assert_allclose(model.body_pos[bid], offset, atol=1e-9, err_msg=joint)
    legs = sum(np.linalg.norm(o) for j, _, o in export.HUMANOID_OFFSETS if j in ("right_knee", "right_ankle"))
    assert legs == pytest.approx(clips.HUMANOID_LEG_M, abs=1e-9)


def test_play_kinematic_with_a_bvh_clip_exports_5_seconds(tmp_path, capsys):
    import bvhio

    out = tmp_path / "gen.bvh"
    assert main(["play", "--kinematic", "--clip", str(CMU), "--seconds", "5", "--json", "--bvh", str(out)]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["bvh"] == [str(out)] and m["distance_m"] > 2.0
    container = bvhio.readAsBvh(str(out))
    assert container.FrameCount * container.FrameTime == pytest.approx(5.0, abs=1e-6)
    assert len(bvhio.readAsHierarchy(str(out)).layout()) >= 15
    assert main(["mocap", "inspect", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["rig"] == "synergait" and info["frames"] == container.FrameCount


def test_play_physics_exports_the_control_period(tmp_path, capsys):
    import bvhio

    out = tmp_path / "phys.bvh"
    assert main(["play", "--physics", "--seconds", "2", "--json", "--bvh", str(out)]) == 0
    m = json.loads(capsys.readouterr().out)
    container = bvhio.readAsBvh(m["bvh"][0])
    assert container.FrameTime == pytest.approx(m["control_period_s"])
    assert container.FrameCount * container.FrameTime == pytest.approx(2.0, abs=1e-6)
    back = clips.resolve_clip(out)
    assert back.n_frames == container.FrameCount and back.joints == mocap.SKELETON


@pytest.mark.parametrize("path", [CMU, BANDAI, MIXAMO], ids=lambda p: p.stem)
def test_play_kinematic_on_a_bvh_gait_does_not_skate(path, capsys):
    assert main(["play", "--kinematic", "--clip", str(path), "--seconds", "10", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["foot_skate_mean_mps"] <= 0.05
    assert abs(m["propagation_speed_mps"] - m["clip_speed_mps"]) < 0.2 * m["clip_speed_mps"]
