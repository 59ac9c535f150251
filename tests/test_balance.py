"""The physics tick's array functions (controllers/balance.py) are the specification of the walker's
fused per-character tick: on states recorded from rollouts, the fused tick's servo targets, motor
torques, phase, stance and placement state equal the array functions' (the oracle)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from synergait.controllers import balance
from synergait.controllers import tick_kernel as tk
from synergait.controllers.balance import BalanceGains, TickInputs
from synergait.controllers.cpg_reference import CPGReference
from synergait.controllers.physics import SIDES, PhysicsWalker
from synergait.controllers.reference import ClipReference
from synergait.learning import mocap


def _gather(w: PhysicsWalker, pre: dict, progress: np.ndarray, q_ref: np.ndarray) -> TickInputs:
    """The oracle's inputs from the walker's MjData and state (``pre``: its state before the tick)."""
    m, d = w.model, w.data
    n, H = w.n, w.H
    rows = []
    feats = np.array([w.ref.features(p % 1.0) for p in w.phase])  # (n, H + 9)
    for c, idx in enumerate(w.idx):
        st, sw = SIDES[int(w.stance[c])], SIDES[1 - int(w.stance[c])]
        pel = idx.body["pelvis"]
        jnt = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, w.prefixes[c] + h) for h in w.ref.hinges])
        bodies = m.jnt_bodyid[jnt]
        weight = w.gains.gravity_comp * m.body_subtreemass[bodies] * balance.GRAVITY
        weight[w.leg[st]] = 0.0
        jac = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jac, None, d.xpos[idx.body[st + "_foot"]], idx.body[st + "_foot"])
        rows.append(dict(
            q=d.qpos[idx.qpos], qd=d.qvel[idx.qvel], R=d.xmat[pel], omega_local=d.qvel[idx.qvel_root + 3:idx.qvel_root + 6],
            com=d.subtree_com[pel], comv=d.subtree_linvel[pel], ankle=d.xpos[idx.body[st + "_foot"]],
            swing_foot=d.xpos[idx.body[sw + "_foot"]], swing_hip=d.xanchor[jnt[w.hip[sw][0]]],
            swing_foot_R=d.xmat[idx.body[sw + "_foot"]], axes=d.xaxis[jnt], anchors=d.xanchor[jnt],
            subtree_com=d.subtree_com[bodies], gc_weight=weight, jac_leg=jac[:, idx.qvel[w.leg[st]]]))
    stack = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    s_i = w.stance.astype(int)
    return TickInputs(q_ref=q_ref, tilt_ref=feats[:, H:H + 3], d_nom=feats[np.arange(n), H + 3 + 2 * s_i],
                      stance=s_i, progress=progress, yaw_cmd=w.yaw_cmd.copy(), v_des=w.speed_cmd * w.gains.speed_scale,
                      turn_rate=w.steering.turn_rate.copy(), v_nom=np.full(n, w.ref.speed_mps * w.gains.speed_scale),
                      speed_gain=w.placement_speed_gain, lateral_bias=w.lateral_bias,
                      liftoff=pre["liftoff"], new_step=w.switch_time != pre["t_switch_seen"], v_int=pre["v_int"],
                      q_switch=w.q_switch.copy(), since_switch=w.t - w.switch_time, **stack)


def _check_ticks(w: PhysicsWalker, ticks: int, start_ticks: int, lateral_bias=None) -> int:
    """Roll out; from ``start_ticks`` on compare every tick with the oracle. Returns the touch-downs seen.
    ``lateral_bias`` (n,) [m]: set as the steering's drift correction after the start ticks."""
    for _ in range(start_ticks):
        w.step()
    if lateral_bias is not None:
        w._tick[:, tk.LAT_BIAS] = lateral_bias
    strike = np.array([w.ref.strike_phase[s] for s in SIDES])
    cfg = w.config
    switches = 0
    for _ in range(ticks):
        pre = {"liftoff": w.liftoff.copy(), "v_int": w.v_int.copy(), "t_switch_seen": w.t_switch_seen.copy(),
               "phase": w.phase.copy(), "step_start": w.step_start.copy(), "stance": w.stance.copy()}
        touch = np.array([w.data.sensordata[i.sensor_adr[f"{SIDES[1 - int(s)]}_foot_touch"][0]]
                          for i, s in zip(w.idx, w.stance)])
        qrefs = w.control()
        # phase update: the clip reference advances by dt / period x cadence
        adv = w.dt / w.ref.period_s * np.sqrt(np.maximum(w.speed_cmd, 0.05) / w.ref.speed_mps)
        pu = balance.phase_update(pre["phase"], pre["step_start"], pre["stance"], adv, touch, strike,
                                  cfg.contact_force_N, cfg.min_step_fraction, cfg.max_step_fraction)
        np.testing.assert_allclose(w.phase, pu.phase, atol=1e-12)
        np.testing.assert_allclose(w.step_start, pu.step_start, atol=1e-12)
        np.testing.assert_array_equal(w.stance, pu.stance)
        switches += int(pu.switched.sum())
        x = _gather(w, pre, pu.progress, qrefs)
        out = balance.control_arrays(w.gains, x, w.limbs, w.kp, w.kv, w.mass, w.dt)
        for c, idx in enumerate(w.idx):
            np.testing.assert_allclose(w.data.ctrl[idx.servo], out.servo[c], atol=1e-9)
            np.testing.assert_allclose(w.data.ctrl[idx.motor], out.motor[c], atol=1e-7)
        np.testing.assert_allclose(w.liftoff, out.liftoff, atol=1e-12)
        np.testing.assert_allclose(w.v_int, out.v_int, atol=1e-12)
        mujoco.mj_step(w.model, w.data, nstep=w.nsub)
        w.ticks += 1
        w.t = w.ticks * w.dt
    return switches


@pytest.mark.parametrize("clip, gains", [
    ("walk_forward", None),  # the shipped gains (Cartesian placement)
    ("walk_forward", BalanceGains(ip_placement=0.0, swing_foot_flat=0.5, swing_yaw_world=0.3, stance_yaw_servo=0.5,
                 speed_ki=0.5, torso_yaw_max=30.0, turn_placement=1.0, step_speed_ff=0.3,
                                  lean_speed=0.2, stance_ankle_roll_free=0.4)),
    # a turning clip (its heading turns at 0.42 rad/s): the curve's placement term, the pelvis frame
    ("turn_left0", BalanceGains(ip_placement=1.0, swing_pelvis_frame=1.0, turn_placement=1.0, swing_yaw_world=0.3)),  # SIMBICON offsets and every optional term
])
def test_fused_tick_equals_the_array_functions(clip, gains):
    ref = ClipReference(mocap.shipped_clip(clip))
    w = PhysicsWalker(ref, gains, n_characters=2, phase0=np.array([0.0, 0.3]), seed=0)
    w.set_command(speed=0.8 * ref.speed_mps)
    switches = _check_ticks(w, ticks=90, start_ticks=20)
    assert ref.yaw_rate == 0.0 or np.all(np.abs(w.steering.turn_rate) > 0.3)
    assert switches >= 2  # touch-downs (stance switches, lift-off points, leg blends) were covered


def test_fused_tick_moves_the_foot_outward_by_the_lateral_bias():
    """The drift correction's lateral offset: outward steps take it, inward ones do not (both cases:
    each character steps with both feet in the ticks checked)."""
    ref = ClipReference(mocap.shipped_clip("walk_forward"))
    w = PhysicsWalker(ref, None, n_characters=2, phase0=np.array([0.0, 0.3]), seed=0)
    switches = _check_ticks(w, ticks=90, start_ticks=20, lateral_bias=np.array([0.04, -0.03]))
    assert switches >= 2
    bias = np.array([0.04, -0.03])
    left_swing = balance.placement_target(w.gains, np.zeros((2, 2)), np.full(2, 0.9), np.zeros(2), np.ones(2),
                                          np.zeros(2), 0.01, lateral_bias=bias)[0][:, 1]
    right_swing = balance.placement_target(w.gains, np.zeros((2, 2)), np.full(2, 0.9), np.zeros(2), -np.ones(2),
                                           np.zeros(2), 0.01, lateral_bias=bias)[0][:, 1]
    sw = w.gains.step_width
    np.testing.assert_allclose(left_swing, [sw + 0.04, sw])  # the left foot goes further left, never inward
    np.testing.assert_allclose(right_swing, [-sw, -sw - 0.03])


@pytest.mark.parametrize("free", [0.0, 0.5, 1.0])
def test_stance_ankle_roll_lets_go_of_the_reference(free):
    """``stance_ankle_roll_free``: the stance ankle's roll target moves from the reference's angle (0) to
    the angle the ankle has (1, a passive roll joint); the swing ankle keeps the reference's."""
    ref = ClipReference(mocap.shipped_clip("walk_forward"))
    gains = balance.BalanceGains(ip_placement=1.0, stance_ankle_roll_free=free)
    w = PhysicsWalker(ref, gains, seed=0)
    for _ in range(30):
        w.step()
    st = int(w.stance[0])
    a_x = w.limbs.ankle_y[st] + 1  # the stance ankle's roll hinge
    sw_x = w.limbs.ankle_y[1 - st] + 1
    pre = {"liftoff": w.liftoff.copy(), "v_int": w.v_int.copy(), "t_switch_seen": w.t_switch_seen.copy()}
    q_before = w.data.qpos[w.idx[0].qpos].copy()
    qrefs = w.control()
    strike = np.array([ref.strike_phase[s] for s in SIDES])
    progress = (w.phase - w.step_start) / ((strike[1 - w.stance] - strike[w.stance]) % 1.0)
    x = _gather(w, pre, progress, qrefs)
    out = balance.control_arrays(gains, x, w.limbs, w.kp, w.kv, w.mass, w.dt)
    want = qrefs[0, a_x] + free * (q_before[a_x] - qrefs[0, a_x])
    assert abs(qrefs[0, a_x] - q_before[a_x]) > 1e-3  # the two ends differ here
    np.testing.assert_allclose(out.servo[0, a_x], want, atol=1e-12)
    np.testing.assert_allclose(w.data.ctrl[w.idx[0].servo][a_x], want, atol=1e-9)
    np.testing.assert_allclose(out.servo[0, sw_x], qrefs[0, sw_x], atol=1e-12)


def test_fused_tick_equals_the_array_functions_on_the_live_cpg():
    ref = CPGReference(style="turn_left0", styles=("turn_left0",))
    w = PhysicsWalker(ref, seed=0)
    for _ in range(40):
        w.step()
    pre = {"liftoff": w.liftoff.copy(), "v_int": w.v_int.copy(), "t_switch_seen": w.t_switch_seen.copy()}
    qrefs = w.control()
    # the phase update's progress of the present step, from the walker's state after the tick
    strike = np.array([ref.strike_phase[s] for s in SIDES])
    s_i = w.stance.astype(int)
    progress = (w.phase - w.step_start) / ((strike[1 - s_i] - strike[s_i]) % 1.0)
    out = balance.control_arrays(w.gains, _gather(w, pre, progress, qrefs), w.limbs, w.kp, w.kv, w.mass, w.dt)
    np.testing.assert_allclose(w.data.ctrl[w.idx[0].servo], out.servo[0], atol=1e-9)
    np.testing.assert_allclose(w.data.ctrl[w.idx[0].motor], out.motor[0], atol=1e-7)


def test_phase_update_resets_at_touch_down_and_holds_late_steps():
    strike = np.array([0.44, 0.94])
    pu = balance.phase_update(np.array([0.70, 0.70, 0.70, 1.40]), np.array([0.44, 0.44, 0.44, 0.94]),
                              np.array([0, 0, 0, 1]), 0.01, np.array([50.0, 5.0, 50.0, 0.0]), strike, 20.0, 0.5, 1.15)
    # 0: touched after half its step -> right stance, phase reset to the right strike 0.94
    assert pu.switched.tolist() == [True, False, True, False]
    np.testing.assert_allclose(pu.phase[[0, 2]], 0.94)
    assert pu.stance.tolist() == [1, 0, 1, 1]
    # 3: 0.47 cycles into a 0.5-cycle step, no contact: not held; one more long tick holds it at 1.15
    assert not pu.held[3]
    pu2 = balance.phase_update(pu.phase, pu.step_start, pu.stance, 0.2, np.zeros(4), strike, 20.0, 0.5, 1.15)
    assert pu2.held[3] and pu2.phase[3] == pytest.approx(0.94 + 1.15 * 0.5)


def test_placement_target_speed_terms():
    g = BalanceGains(ip_sag=1.0, ip_lat=1.0, sag_offset=0.0, step_width=0.05, ip_speed_gain=0.2, speed_ki=1.0,
                     speed_int_max=0.3)
    v = np.array([[1.0, 0.0], [1.0, 0.0]])
    tgt, vi = balance.placement_target(g, v, np.array([0.9, 0.9]), np.array([1.0, 1.5]), np.array([1.0, -1.0]),
                                       np.array([0.0, 0.29]), 0.01)
    step = 1.0 * np.sqrt(0.9 / 9.81 + 1.0 / (4 * 9.81 ** 2))
    assert tgt[0, 0] == pytest.approx(step)  # at the desired speed: the pendulum step only
    np.testing.assert_allclose(vi, [0.0, 0.295])
    # 0.5 m/s too slow: the step shortens by 0.2 x 0.5 + 1.0 x 0.295 (integral clamped at 0.3)
    assert tgt[1, 0] == pytest.approx(step - 0.1 - 0.295)
    np.testing.assert_allclose(tgt[:, 1], [0.05, -0.05])
