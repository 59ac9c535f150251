"""Contract tests for mjcf/humanoid.xml, the gain table and scene composition."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from synergait.learning import mocap
from synergait.mjcf import gains, scene
from synergait.paths import resolve_model

HINGES = mocap.HINGES


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(resolve_model("humanoid")))


def _names(m, obj, n):
    return [mujoco.mj_id2name(m, obj, i) for i in range(n)]


def test_counts_pinned(model):
    assert model.nbody == 14  # world + 13 bodies
    assert model.njnt == 29  # free root + 28 hinges
    assert model.nq == 35 and model.nv == 34
    assert model.nu == 56  # 28 servos + 28 motors
    assert model.nsensor == 7
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_every_joint_and_actuator_named_like_the_hinges(model):
    joints = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)
    assert joints[0] == "root"
    assert sorted(joints[1:]) == sorted(HINGES)
    acts = _names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)
    assert acts == list(HINGES) + [h + gains.MOTOR_SUFFIX for h in HINGES]
    for a in range(28):
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0]) == HINGES[a]
    sensors = _names(model, mujoco.mjtObj.mjOBJ_SENSOR, model.nsensor)
    assert sensors == ["right_foot_touch", "left_foot_touch", "right_foot_force", "left_foot_force",
                       "pelvis_gyro", "pelvis_accel", "pelvis_quat"]


def test_hinge_axes_and_order(model):
    for joint, kind in mocap.SKELETON:
        if kind == "spherical":
            ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{joint}_{a}") for a in "yxz"]
            assert ids == sorted(ids) and ids[1] == ids[0] + 1 and ids[2] == ids[0] + 2  # y, x, z in one body
            assert len({model.jnt_bodyid[i] for i in ids}) == 1
            np.testing.assert_allclose(model.jnt_axis[ids], np.eye(3)[[1, 0, 2]])
        else:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
            np.testing.assert_allclose(model.jnt_axis[j], [0.0, -1.0, 0.0])


def test_masses_match_provenance(model):
    def mass(body):
        return float(model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)])

    assert model.body_subtreemass[1] == pytest.approx(45.0)
    assert mass("pelvis") == pytest.approx(6.0)
    assert mass("chest") == pytest.approx(14.0)
    assert mass("head") == pytest.approx(2.0)
    assert mass("right_thigh") == pytest.approx(4.5)
    assert mass("left_shin") == pytest.approx(3.0)
    assert mass("right_foot") == pytest.approx(1.0)
    assert mass("left_upper_arm") == pytest.approx(1.5)
    assert mass("right_forearm") == pytest.approx(1.5)  # forearm 1 kg + hand 0.5 kg


def test_segment_offsets_match_provenance(model):
    def pos(body):
        return model.body_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)]

    np.testing.assert_allclose(pos("chest"), [0, 0, 0.236])
    np.testing.assert_allclose(pos("head"), [0, 0, 0.224])
    np.testing.assert_allclose(pos("right_thigh"), [0, -0.085, 0])
    np.testing.assert_allclose(pos("left_shin"), [0, 0, -0.421])
    np.testing.assert_allclose(pos("left_foot"), [0, 0, -0.410])
    np.testing.assert_allclose(pos("right_upper_arm"), [-0.024, -0.183, 0.244])
    np.testing.assert_allclose(pos("left_forearm"), [0, 0, -0.274])
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "left_foot")
    np.testing.assert_allclose(model.geom_size[g], [0.0885, 0.045, 0.0275])
    np.testing.assert_allclose(model.geom_pos[g], [0.045, 0, -0.0225])


def test_every_hinge_has_a_range(model):
    for j in range(1, model.njnt):
        assert model.jnt_limited[j], mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        lo, hi = model.jnt_range[j]
        assert lo < 0.0 < hi or (lo < hi and hi <= 0.1)


def test_gains_match_table(model):
    gains.check_model(model)
    kp, kv, force = gains.gain_arrays()
    assert kp[HINGES.index("chest_y")] == 1000.0 and kv[HINGES.index("left_knee")] == 50.0
    assert force[HINGES.index("right_ankle_x")] == 200.0


def test_gain_check_names_the_actuator():
    m = mujoco.MjModel.from_xml_path(str(resolve_model("humanoid")))
    a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "left_knee")
    m.actuator_gainprm[a, 0] = 123.0
    with pytest.raises(gains.GainMismatchError, match="servo 'left_knee': kp 123"):
        gains.check_model(m)


def test_compiles_steps_and_stays_finite(model):
    d = mujoco.MjData(model)
    mujoco.mj_step(model, d, nstep=500)  # servos hold the zero pose for 0.5 s
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert d.qpos[2] > 0.8
    touch = d.sensordata[:2]
    assert touch.min() > 100.0  # both feet carry weight
    quat = d.sensordata[2 + 6 + 3 + 3:]  # after touch (2), force (6), gyro (3), accelerometer (3)
    assert quat.shape == (4,) and np.linalg.norm(quat) == pytest.approx(1.0)
    np.testing.assert_allclose(d.sensordata[11:14], [0, 0, 9.81], atol=0.5)  # standing still: accel = -gravity


def test_scene_prefixes_and_poses():
    m, names = scene.build_scene(3, [scene.Pose(0, 0), scene.Pose(1.0, 2.0, 0.88, np.pi / 2), scene.Pose(-1, -2)])
    assert names == ("c0/", "c1/", "c2/")
    assert m.nu == 3 * 56 and m.nq == 3 * 35
    for p in names:
        gains.check_model(m, p)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    idx = scene.character_indices(m, "c1/")
    np.testing.assert_allclose(d.qpos[idx.qpos_root:idx.qpos_root + 3], [1.0, 2.0, 0.88], atol=1e-9)
    heading = mocap.yaw_of(d.qpos[idx.qpos_root + 3:idx.qpos_root + 7])
    assert heading == pytest.approx(np.pi / 2)
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in m.actuator_trnid[idx.servo, 0]] == \
        ["c1/" + h for h in HINGES]


def test_scene_rejects_bad_requests():
    with pytest.raises(scene.SceneError, match="2 poses given for 3 characters"):
        scene.build_scene(3, [scene.Pose(), scene.Pose()])
    with pytest.raises(scene.SceneError, match="n_characters must be >= 1"):
        scene.build_scene(0)
    m, _ = scene.build_scene(1)
    with pytest.raises(scene.SceneError, match="no joint 'c5/root'"):
        scene.character_indices(m, "c5/")


def test_mjcf_reads_the_hinge_order_of_the_learning_side_from_the_model():
    assert gains.humanoid_hinges() == mocap.HINGES


def _compatible(a, b):
    """MuJoCo's filter: contype of one and conaffinity of the other share a bit."""
    return bool((a[0] & b[1]) or (b[0] & a[1]))


def test_scene_contact_codes_collide_every_other_character_never_itself():
    n = 70  # more characters than contype bits
    bits = [scene.contact_bits(i) for i in range(n)]
    compat = np.array([[_compatible(bits[i], bits[j]) for j in range(n)] for i in range(n)])
    np.testing.assert_array_equal(compat, ~np.eye(n, dtype=bool))
    floor = (1, 1)
    assert all(_compatible(b, floor) for b in bits)
    assert all(0 < b[0] < 2 ** 31 and 0 < b[1] < 2 ** 31 for b in bits)  # int32 masks
    assert scene.contact_bits(5, contact=False) == (1, 0)  # the humanoid's own: the floor only
    with pytest.raises(scene.SceneError, match="character -1: contact codes cover characters 0 .. 1073741822"):
        scene.contact_bits(-1)


def test_scene_characters_touch_each_other_but_not_themselves():
    poses = [scene.Pose(0.0, 0.0), scene.Pose(0.0, 0.25), scene.Pose(3.0, 0.0)]  # c0 and c1 overlap at the hips
    m, pf = scene.build_scene(3, poses)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    owner = scene.character_of_geom(m, pf)
    assert owner[0] == -1 and sorted(set(owner[1:])) == [0, 1, 2]  # geom 0 the floor
    pairs, dist = scene.character_contacts(m, d, owner)
    assert len(pairs) > 0 and {tuple(p) for p in pairs} == {(0, 1)}
    assert dist.min() < 0.0  # placed interpenetrating
    g = d.contact.geom[:d.ncon]
    mine = owner[g]
    assert not np.any((mine[:, 0] == mine[:, 1]) & (mine[:, 0] >= 0))  # no self contacts
    floor = np.sum((mine[:, 0] == -1) | (mine[:, 1] == -1))
    assert floor >= 6  # two foot boxes per character on the floor (at least corners)
    # the earlier scene, and the runtime switch, have no contacts between characters
    m0, _ = scene.build_scene(3, poses, contact=False)
    d0 = mujoco.MjData(m0)
    mujoco.mj_forward(m0, d0)
    assert len(scene.character_contacts(m0, d0, owner)[0]) == 0
    scene.set_character_contact(m, pf, False)
    mujoco.mj_forward(m, d)
    assert len(scene.character_contacts(m, d, owner)[0]) == 0 and d.ncon == d0.ncon
    np.testing.assert_array_equal(m.body_contype, m0.body_contype)
    scene.set_character_contact(m, pf, True)
    mujoco.mj_forward(m, d)
    assert {tuple(p) for p in scene.character_contacts(m, d, owner)[0]} == {(0, 1)}
    one, _ = scene.build_scene(1)  # a lone character keeps the humanoid's bits
    assert set(one.geom_contype[1:]) == {1} and set(one.geom_conaffinity[1:]) == {0}


def test_scene_columns_stand_on_the_floor_and_collide_with_characters_unless_switched_off():
    poses = [scene.Pose(0.0, 0.0), scene.Pose(3.0, 0.0)]
    m, pf = scene.build_scene(2, poses, columns=[(0.25, 0.0, 0.3), (3.0, 4.0, 0.5)])  # column 0 inside c0's body
    cols = scene.column_geoms(m)
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in cols] == ["column0", "column1"]
    np.testing.assert_allclose(m.geom_size[cols[1], :2], [0.5, scene.COLUMN_HEIGHT / 2.0])
    np.testing.assert_allclose(m.geom_pos[cols[1]], [3.0, 4.0, scene.COLUMN_HEIGHT / 2.0])
    owner = scene.character_of_geom(m, pf)
    assert np.all(owner[cols] == -1)  # world geoms, no character's
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    np.testing.assert_array_equal(scene.column_contacts(d, owner, cols), [0])  # c0 only; c1 is 3 m away
    g = d.contact.geom[:d.ncon]
    assert not np.any(np.isin(g[:, 0], cols) & np.isin(g[:, 1], cols))
    assert not np.any(np.isin(g, cols).any(1) & (g == 0).any(1))  # no column-floor contact
    scene.set_column_contact(m, False)  # seen, not felt
    mujoco.mj_forward(m, d)
    assert len(scene.column_contacts(d, owner, cols)) == 0
    scene.set_column_contact(m, True)
    mujoco.mj_forward(m, d)
    np.testing.assert_array_equal(scene.column_contacts(d, owner, cols), [0])
    none, _ = scene.build_scene(1)
    assert len(scene.column_geoms(none)) == 0


@pytest.mark.parametrize("columns, match", [([(0.0, 0.0)], r"columns must be \(x, y, radius\) rows, got shape \(1, 2\)"),
                                            ([(0.0, 0.0, 0.3), (1.0, float("nan"), 0.3)], "column 1 .*finite"),
                                            ([(0.0, 0.0, 0.0)], r"column 0 .*radius > 0")])
def test_scene_refuses_bad_columns(columns, match):
    with pytest.raises(scene.SceneError, match=match):
        scene.build_scene(1, columns=columns)
