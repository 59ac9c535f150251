"""Contract tests for mjcf/servo_biped.xml (the OP3-class servo biped) and its servo table."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from synergait.hardware import control_table
from synergait.hardware.robot_config import OP3_JOINTS, load_robot
from synergait.hardware.targets import OP3_STANCE
from synergait.mjcf import servo_gains
from synergait.paths import resolve_model

SENSORS = ["l_foot_touch", "r_foot_touch", "imu_gyro", "imu_accel", "imu_quat"]


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(resolve_model("servo_biped")))


def _names(m, obj, n):
    return [mujoco.mj_id2name(m, obj, i) for i in range(n)]


def test_counts_pinned(model):
    assert model.nbody == 22  # world + torso + neck, head + 3 per arm + 6 per leg
    assert model.njnt == 21  # free root + 20 hinges
    assert model.nq == 27 and model.nv == 26
    assert model.nu == 20
    assert model.nsensor == 5 and model.nsensordata == 1 + 1 + 3 + 3 + 4
    assert model.nkey == 1
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.timestep == 0.002


def test_names_and_order_match_the_robot_config(model):
    joints = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)
    assert joints[0] == "root"
    assert tuple(joints[1:]) == OP3_JOINTS == servo_gains.JOINTS
    assert tuple(_names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)) == OP3_JOINTS
    for a in range(model.nu):
        assert model.actuator_trnid[a, 0] == a + 1  # actuator i drives joint i (after the root)
    assert _names(model, mujoco.mjtObj.mjOBJ_SENSOR, model.nsensor) == SENSORS
    config = load_robot("servo_biped")
    assert config.names == OP3_JOINTS


def test_joint_ranges_are_the_config_limits(model):
    lo, hi = load_robot("servo_biped").limits()
    np.testing.assert_allclose(model.jnt_range[1:, 0], lo)
    np.testing.assert_allclose(model.jnt_range[1:, 1], hi)
    assert model.jnt_limited[1:].all()


def test_mass_and_dimensions(model):
    def mass(body):
        return float(model.body_mass[model.body(body).id])

    assert model.body_subtreemass[1] == pytest.approx(3.03)
    assert mass("torso") == pytest.approx(0.9)
    assert mass("l_hip_roll_link") == pytest.approx(0.17) and mass("r_foot") == pytest.approx(0.08)
    np.testing.assert_allclose(model.body("l_hip_yaw_link").pos, [0, 0.035, -0.0285])
    np.testing.assert_allclose(model.body("r_hip_roll_link").pos, [0, 0, -0.0385])
    np.testing.assert_allclose(model.body("l_shin").pos, [0, 0, -0.11])
    np.testing.assert_allclose(model.body("r_ankle_link").pos, [0, 0, -0.11])
    np.testing.assert_allclose(model.geom("l_foot").size, [0.06, 0.035, 0.006])


def test_axes_follow_the_config_sign_conventions(model):
    def axis(j):
        return model.jnt_axis[model.joint(j).id]

    for side, s in (("l", 1.0), ("r", -1.0)):
        for j in ("hip_pitch", "knee", "shoulder_pitch"):
            np.testing.assert_allclose(axis(f"{side}_{j}"), [0, s, 0])
        for j in ("ankle_pitch", "elbow"):
            np.testing.assert_allclose(axis(f"{side}_{j}"), [0, -s, 0])
        for j in ("hip_roll", "ankle_roll", "shoulder_roll"):
            np.testing.assert_allclose(axis(f"{side}_{j}"), [1, 0, 0])
        np.testing.assert_allclose(axis(f"{side}_hip_yaw"), [0, 0, 1])


def test_servo_table_matches_the_compiled_model(model):
    servo_gains.check_model(model)
    p = servo_gains.param_arrays()
    assert p["kp"].shape == (20,) and np.all(p["kp"] == 18.876) and np.all(p["force"] == 4.1)
    assert np.all(model.actuator_gainprm[:, 0] == 18.876)
    np.testing.assert_allclose(model.dof_damping[6:], 1.084)
    np.testing.assert_allclose(model.dof_armature[6:], 0.045)
    np.testing.assert_allclose(model.dof_frictionloss[6:], 0.03)


def test_p_gain_conversion():
    # 800/128 PWM per tick, 4096/2pi ticks per rad, 4.1 N m at 885 PWM
    assert servo_gains.kp_from_p_gain(800) == pytest.approx(6.25 * 4096 / (2 * math.pi) * 4.1 / 885)
    assert servo_gains.kp_from_p_gain(800) == pytest.approx(18.8756, abs=1e-4)
    assert servo_gains.saturation_error_rad(800) == pytest.approx(0.21721, abs=1e-5)
    # the table's servo constants are the hardware model's
    xm = control_table.servo_model("XM430-W350")
    assert servo_gains.STALL_TORQUE_NM == xm.stall_torque_nm
    assert servo_gains.NO_LOAD_SPEED_RAD_S == pytest.approx(xm.no_load_speed_rad_s)
    assert servo_gains.TICKS_PER_REV == xm.ticks_per_rev


def test_gain_check_names_the_actuator_and_joint():
    m = mujoco.MjModel.from_xml_path(str(resolve_model("servo_biped")))
    a = m.actuator("l_knee").id
    m.actuator_gainprm[a, 0] = 21.1
    with pytest.raises(servo_gains.ServoGainMismatchError, match="servo 'l_knee': kp 21.1"):
        servo_gains.check_model(m)
    m = mujoco.MjModel.from_xml_path(str(resolve_model("servo_biped")))
    m.actuator_forcerange[m.actuator("r_hip_roll").id] = [-5, 5]
    with pytest.raises(servo_gains.ServoGainMismatchError, match=r"servo 'r_hip_roll': force range \[-5.0, 5.0\]"):
        servo_gains.check_model(m)
    m = mujoco.MjModel.from_xml_path(str(resolve_model("servo_biped")))
    m.dof_armature[m.joint("head_tilt").dofadr[0]] = 0.01
    with pytest.raises(servo_gains.ServoGainMismatchError, match="joint 'head_tilt': armature 0.01"):
        servo_gains.check_model(m)


def test_actuator_xml_is_the_model_block():
    text = resolve_model("servo_biped").read_text()
    for line in servo_gains.actuator_xml().splitlines():
        assert line in text


def test_stand_keyframe_is_the_config_stance_with_soles_on_the_floor(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    mujoco.mj_forward(model, d)
    for name, value in OP3_STANCE.items():
        assert d.qpos[model.jnt_qposadr[model.joint(name).id]] == pytest.approx(value)
    for side in "lr":
        g = model.geom(f"{side}_foot").id
        assert d.geom_xpos[g][2] - model.geom_size[g][2] == pytest.approx(0.0, abs=1e-3)  # sole on the floor
        np.testing.assert_allclose(d.geom_xmat[g].reshape(3, 3)[:, 2], [0, 0, 1], atol=1e-3)  # flat
    assert d.xpos[model.body("torso").id][2] == pytest.approx(0.2832)


def test_compiles_steps_stands_and_stays_finite(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    mujoco.mj_step(model, d, nstep=1000)  # servos hold the stance for 2 s
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    torso = model.body("torso").id
    assert d.xpos[torso][2] > 0.27  # still standing at ~0.28 m
    assert d.xmat[torso][8] > 0.99  # upright
    touch = d.sensordata[:2]
    assert touch.min() > 10.0 and touch.sum() == pytest.approx(3.03 * 9.81, rel=0.02)  # feet carry the weight
    np.testing.assert_allclose(d.sensordata[5:8], [0, 0, 9.81], atol=0.8)  # accelerometer: -gravity, torso frame
    quat = d.sensordata[8:12]
    assert np.linalg.norm(quat) == pytest.approx(1.0)
    assert np.abs(d.sensordata[2:5]).max() < 0.05  # gyro: at rest
    # the position servos hit their stall-torque limit, never more
    assert np.abs(d.actuator_force).max() <= 4.1 + 1e-9
