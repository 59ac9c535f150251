"""The servo biped's walking controller (controllers/biped.py) and retargeting (controllers/retarget.py)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from synergait.controllers import biped, biped_rollout, retarget
from synergait.controllers.timing import ControlPeriodError
from synergait.hardware.targets import OP3_STANCE
from synergait.learning import mocap


@pytest.fixture(scope="module")
def model():
    return biped.load_model()


# ------------------------------------------------------------------------------------------ IK
def test_leg_ik_round_trip_and_stance():
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(-0.05, 0.05, 50), rng.uniform(-0.03, 0.03, 50), rng.uniform(-0.2, -0.13, 50)])
    leg = biped.leg_ik(p)
    assert leg.shape == (50, 4)
    np.testing.assert_allclose(biped.leg_fk(leg), p, atol=1e-12)
    assert np.all(leg[:, 2] > 0)  # knees bend forward only
    # the OP3 stance (hip pitch 0.597, knee 1.131) is ankle 5.85 mm ahead and 185.7 mm below the hip
    stance = biped.leg_fk(np.array([0.0, 0.597, 1.131, 0.534]))
    np.testing.assert_allclose(stance, [0.00585, 0.0, -0.18566], atol=1e-5)


def test_leg_ik_rejects_unreachable_targets():
    with pytest.raises(biped.LegReachError, match=r"ankle target at 0.2500 m from the hip is outside the leg's reach"):
        biped.leg_ik(np.array([0.0, 0.0, -0.25]))


@pytest.mark.parametrize("side", ["l", "r"])
def test_ik_agrees_with_the_mujoco_model(model, side):
    """Joint angles from the IK put the model's ankle at the target and keep the sole level."""
    d = mujoco.MjData(model)
    target = np.array([0.03, 0.015 if side == "l" else -0.02, -0.16])
    angles = biped.leg_to_joints(biped.leg_ik(target), side)
    for name, value in angles.items():
        d.qpos[model.jnt_qposadr[model.joint(name).id]] = value
    mujoco.mj_kinematics(model, d)
    hip = d.xpos[model.body(f"{side}_hip_roll_link").id]
    ankle = d.xpos[model.body(f"{side}_foot").id]
    np.testing.assert_allclose(ankle - hip, target, atol=1e-9)
    np.testing.assert_allclose(d.xmat[model.body(f"{side}_foot").id].reshape(3, 3), np.eye(3), atol=1e-9)


# ------------------------------------------------------------------------------------ pattern
def test_pattern_stance_is_the_config_stance():
    stance = biped.StepPattern().stance
    for name, value in OP3_STANCE.items():
        assert stance[biped.J[name]] == pytest.approx(value, abs=2e-3)


def test_pattern_lifts_each_foot_in_its_half_cycle():
    pat = biped.StepPattern(biped.GaitParams(foot_lift=0.05, step_length=0.04, double_support=0.2))
    ph = np.linspace(0.0, 1.0, 201)[:-1]
    q = pat(ph)
    assert q.shape == (200, 20)
    feet = pat.feet(ph)
    lift = {s: feet[s][:, 2] + pat.params.hip_height for s in "lr"}
    assert lift["l"].max() == pytest.approx(0.05) and ph[np.argmax(lift["l"])] == pytest.approx(0.25)
    assert lift["r"].max() == pytest.approx(0.05) and ph[np.argmax(lift["r"])] == pytest.approx(0.75)
    assert np.all(lift["l"][ph >= 0.45] == 0.0)  # down from 0.5 - 0.2/4 on
    assert np.all((lift["l"] == 0.0) | (lift["r"] == 0.0))  # never both feet up
    x = feet["l"][:, 0] - pat.params.foot_x
    assert x.max() == pytest.approx(0.02, abs=1e-4) and x.min() == pytest.approx(-0.02, abs=1e-4)
    # one call for a batch of phases equals per-phase calls
    np.testing.assert_allclose(q[37], pat(np.asarray(ph[37])))


def test_feedback_matrices():
    g = biped.FeedbackGains(hip_roll=0.1, ankle_roll=0.2, knee=0.3, ankle_pitch=0.4, tilt_hip_pitch=0.5)
    M = biped.gyro_matrix(g)
    assert M.shape == (20, 3) and np.count_nonzero(M) == 8
    assert M[biped.J["l_hip_roll"], 0] == 0.1 and M[biped.J["r_ankle_roll"], 0] == 0.2
    assert M[biped.J["l_knee"], 1] == 0.3 and M[biped.J["r_knee"], 1] == -0.3
    assert M[biped.J["l_ankle_pitch"], 1] == -0.4 and M[biped.J["r_ankle_pitch"], 1] == 0.4
    T = biped.tilt_matrix(g)
    assert T[biped.J["l_hip_pitch"], 1] == -0.5 and T[biped.J["r_hip_pitch"], 1] == 0.5
    roll, pitch = biped.torso_roll_pitch(np.array([np.cos(0.05), 0.0, np.sin(0.05), 0.0]))  # 0.1 rad about +y
    assert roll == pytest.approx(0.0) and pitch == pytest.approx(0.1)


def test_control_period_must_be_a_multiple_of_the_step():
    with pytest.raises(ControlPeriodError, match="control period 0.005 s is not a positive integer multiple "
                                                       "of the physics step 0.002 s"):
        biped.BipedWalker(config=biped.BipedConfig(control_period=0.005))


# ------------------------------------------------------------------------------------ walking
def test_short_rollout_stays_up_and_walks_forward():
    r = biped_rollout.rollout(seconds=6.0, seed=0)
    assert {"fell", "distance_m", "mean_speed_mps", "seconds"} <= set(r)
    assert r["fell"] is False and r["seconds"] == pytest.approx(6.0)
    assert r["forward_m"] > 0.6  # measured 0.93 m (gait faded in over the first 1.2 s)
    assert abs(r["lateral_m"]) < 0.15 and abs(r["heading_rad"]) < 0.15
    assert r["min_up_z"] > 0.95 and r["min_torso_height_m"] > 0.25
    assert r["foot_slip_mps"] < 0.05
    assert r["mean_speed_mps"] == pytest.approx(r["distance_m"] / r["seconds"])


def test_without_balance_feedback_or_with_flipped_signs_it_falls():
    g = biped.FeedbackGains()
    off = g.with_values(hip_roll=0.0, ankle_roll=0.0, knee=0.0, ankle_pitch=0.0, tilt_hip_pitch=0.0,
                        tilt_ankle_pitch=0.0, tilt_hip_roll=0.0, tilt_ankle_roll=0.0)
    r = biped_rollout.rollout(seconds=6.0, seed=0, gains=off)
    assert r["fell"] is True and r["fall_time_s"] < 4.0  # measured 1.8 s
    flipped = g.with_values(hip_roll=-g.hip_roll, ankle_roll=-g.ankle_roll, ankle_pitch=-g.ankle_pitch)
    r = biped_rollout.rollout(seconds=6.0, seed=0, gains=flipped)
    assert r["fell"] is True and r["fall_time_s"] < 4.0  # measured 1.4 s


def test_push_is_an_external_disturbance_only_while_it_lasts():
    w = biped.BipedWalker(seed=0)
    out = w.run(1.0, push=biped.Push(0.5, (0.0, 40.0, 0.0), 0.1))  # 4 N s sideways: knocks it over
    assert out.fell is True
    assert np.all(w.data.xfrc_applied == 0.0)


# ---------------------------------------------------------------------------------- retarget
PINNED = [
    ("head_pan", "neck_z", 1), ("head_tilt", "neck_y", 1),
    ("l_shoulder_pitch", "left_shoulder_y", 1), ("l_shoulder_roll", "left_shoulder_x", 1),
    ("l_elbow", "left_elbow", 1),
    ("r_shoulder_pitch", "right_shoulder_y", -1), ("r_shoulder_roll", "right_shoulder_x", 1),
    ("r_elbow", "right_elbow", -1),
    ("l_hip_yaw", "left_hip_z", 1), ("l_hip_roll", "left_hip_x", 1), ("l_hip_pitch", "left_hip_y", 1),
    ("l_knee", "left_knee", -1), ("l_ankle_pitch", "left_ankle_y", -1), ("l_ankle_roll", "left_ankle_x", 1),
    ("r_hip_yaw", "right_hip_z", 1), ("r_hip_roll", "right_hip_x", 1), ("r_hip_pitch", "right_hip_y", -1),
    ("r_knee", "right_knee", 1), ("r_ankle_pitch", "right_ankle_y", 1), ("r_ankle_roll", "right_ankle_x", 1),
]


def test_mapping_is_pinned():
    m = retarget.make_map()
    assert [(j, h, int(s)) for j, h, s, *_ in m.table()] == PINNED
    assert m.index.tolist() == [mocap.HINGES.index(h) for _, h, _ in PINNED]
    assert m.scale[biped.J["l_knee"]] == 0.45 and m.scale[biped.J["head_pan"]] == 0.0
    np.testing.assert_allclose(m.offset, biped.StepPattern().stance)


def test_batch_maps_with_fancy_indexing_and_clamps():
    lo, hi = np.full(20, -0.5), np.full(20, 0.5)
    m = retarget.make_map(center=np.linspace(-0.2, 0.2, 28), scale={"knee": 0.7, "r_elbow": 1.0},
                          offset=np.linspace(-0.3, 0.3, 20), limits=(lo, hi))
    h = np.random.default_rng(0).uniform(-1.5, 1.5, (5, 28))
    out = m(h)
    assert out.shape == (5, 20)
    ref = np.empty((5, 20))  # the per-element reference implementation
    for c in range(5):
        for j, (joint, hinge, sign) in enumerate(PINNED):
            k = m.scale[j]
            v = m.offset[j] + sign * k * (h[c, mocap.HINGES.index(hinge)] - np.linspace(-0.2, 0.2, 28)[mocap.HINGES.index(hinge)])
            ref[c, j] = min(max(v, -0.5), 0.5)
    np.testing.assert_allclose(out, ref)
    assert out.max() == 0.5 and out.min() == -0.5  # clamped
    assert m.scale[biped.J["l_knee"]] == 0.7 and m.scale[biped.J["r_elbow"]] == 1.0
    assert m(h[0]).shape == (20,) and m(h.reshape(1, 5, 28)).shape == (1, 5, 20)


def test_retarget_rejects_bad_input():
    m = retarget.make_map()
    with pytest.raises(retarget.RetargetError, match=r"expected 28 humanoid hinge angles in the last axis, got shape \(3, 20\)"):
        m(np.zeros((3, 20)))
    with pytest.raises(retarget.RetargetError, match="scale given for unknown joint\\(s\\) l_wrist"):
        retarget.make_map(scale={"l_wrist": 1.0})


@pytest.mark.parametrize("joint", ["l_hip_pitch", "r_hip_pitch", "l_knee", "r_knee", "l_ankle_pitch",
                                   "r_ankle_pitch", "l_hip_roll", "r_hip_roll", "l_shoulder_pitch",
                                   "r_shoulder_pitch", "l_elbow", "r_elbow", "l_hip_yaw", "r_ankle_roll"])
def test_signs_move_both_models_the_same_way(model, joint):
    """A small humanoid hinge rotation and its retargeted biped rotation move the limb's distal end the
    same way in the world (both models at their zero pose, arms down)."""
    from synergait.paths import resolve_model

    hum = mujoco.MjModel.from_xml_path(str(resolve_model("humanoid")))
    hinge, sign = retarget.SOURCE[joint]
    tip = {"hip": "foot", "knee": "foot", "ankle": "foot", "shoulder": "forearm", "elbow": "forearm"}
    part = joint[2:].split("_")[0]
    side = {"l": "left", "r": "right"}[joint[0]]
    # humanoid: the child body's frame moved by the hinge; measure a point 0.1 m ahead/below in it
    probe = np.array([0.1, 0.0, -0.1])

    def moved(m, qadr, body, delta):
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        p0 = d.xpos[body] + d.xmat[body].reshape(3, 3) @ probe
        d.qpos[qadr] += delta
        mujoco.mj_kinematics(m, d)
        return d.xpos[body] + d.xmat[body].reshape(3, 3) @ probe - p0

    h_body = hum.body(f"{side}_{tip[part]}").id
    dh = moved(hum, hum.jnt_qposadr[hum.joint(hinge).id], h_body, 0.05)
    b_tip = {"foot": f"{joint[0]}_foot", "forearm": f"{joint[0]}_forearm"}[tip[part]]
    db = moved(model, model.jnt_qposadr[model.joint(joint).id], model.body(b_tip).id, sign * 0.05)
    assert np.dot(dh, db) > 0.9 * np.linalg.norm(dh) * np.linalg.norm(db)


def test_clip_reference_follows_the_biped_cycle():
    ref = retarget.ClipRetargetReference.from_clip("walk")
    clip = mocap.shipped_clip("walk")
    assert ref.table.shape == (clip.n_frames, 20)
    ph = np.linspace(0, 1, 400, endpoint=False)
    q = ref(ph)
    assert q.shape == (400, 20)
    np.testing.assert_allclose(ref(ph + 1.0), q)  # periodic
    knee = q[:, biped.J["l_knee"]]
    assert abs(ph[np.argmax(knee)] - 0.25) < 1.0 / clip.n_frames  # left knee flexion peak mid left swing
    rk = -q[:, biped.J["r_knee"]]
    assert abs(ph[np.argmax(rk)] - 0.75) < 0.06  # the right half a cycle later
    np.testing.assert_allclose(q.mean(axis=0)[biped.J["l_knee"]], ref.stance[biped.J["l_knee"]], atol=0.02)


def test_retargeted_humanoid_walk_drives_the_biped():
    r = biped_rollout.rollout(seconds=6.0, seed=0, reference="walk")
    assert r["fell"] is False and r["forward_m"] > 0.6  # measured 0.91 m
    assert r["reference"] == "walk"


def test_heading_feedback_steers_to_the_desired_heading():
    for yaw in (0.4, -0.4):
        w = biped.BipedWalker(seed=0)
        w.set_heading(yaw)
        out = w.run(8.0)
        assert out.fell is False
        assert out.metrics["heading_rad"] == pytest.approx(yaw, abs=0.08)  # measured 0.39 / -0.40


def test_stride_profile():
    # double support 0.2: the left foot is up in phase (0.05, 0.45), the stance lasts 0.6 cycles
    pat = biped.StepPattern(biped.GaitParams(double_support=0.2))
    prof, prog = pat.stride(np.array([0.05, 0.25, 0.45, 0.5, 0.75]))
    np.testing.assert_allclose(prof["l"], [-1.0, 0.0, 1.0, 1.0 - 2.0 / 12.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(prof["r"], [2.0 / 3.0, 0.0, -2.0 / 3.0, -5.0 / 6.0, 0.0], atol=1e-12)
    assert prog["l"][1] == pytest.approx(0.5) and prog["r"][4] == pytest.approx(0.5)


def test_the_online_synergy_cpg_drives_the_biped():
    """The synergy CPG (PCA stand-in model of the walk, maps fitted) ticking at 8 ms, retargeted."""
    ref = retarget.pca_cpg_reference()
    assert ref.cpg.n_chars == 1
    phases = [ref.advance(0.008) for _ in range(150)]  # 1.2 s: two biped cycles of 0.6 s
    wraps = np.flatnonzero(np.diff(phases) < -0.5)
    assert len(wraps) == 2 and (wraps[1] - wraps[0]) * 0.008 == pytest.approx(0.6, abs=0.02)
    with pytest.raises(retarget.RetargetError, match=r"the CPG ticks every 0.008 s, the walker every 0.004 s"):
        ref.advance(0.004)
    r = biped_rollout.rollout(seconds=6.0, seed=0, reference="cpg")
    assert r["fell"] is False and r["forward_m"] > 0.6  # measured 0.93 m


def test_time_provider_for_the_hardware_loop():
    pat = biped.StepPattern()
    provider = biped.time_provider(pat, 0.6)
    np.testing.assert_allclose(provider(0.15), pat(np.asarray(0.25)))
    np.testing.assert_allclose(provider(0.75), pat(np.asarray(0.25)), atol=1e-12)
    assert provider.joint_names == biped.JOINTS
    with pytest.raises(biped.BipedError, match="gait period 0.0 s must be positive"):
        biped.time_provider(pat, 0.0)


def test_biped_benchmark_is_discovered_and_reports():
    import argparse

    from synergait.benchmarks import discover

    bench = discover()["biped"]
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--seconds", "2", "--seeds", "1", "--references", "pattern", "--impulses", "0.1",
                              "--push-at", "1.0", "--push-seconds", "2"])
    out = bench.run(args)
    assert out["walks"]["pattern"]["all_stayed_up"] is True
    assert out["walks"]["pattern"]["runs"][0]["seconds"] == pytest.approx(2.0)
    assert set(out["push_recovery"]) == {"forward", "backward", "left", "right"}
    assert all(p["survived_N_s"] == 0.1 for p in out["push_recovery"].values())
    assert "pattern: all stayed up" in bench.format_text(out)
