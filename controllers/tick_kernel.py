"""The physics walker's balance tick, compiled (numba): servo targets and motor torques of every
character from the ``mujoco.MjData`` arrays, in one call.

Why compiled: one character's tick is ~60 small vector operations on 3- to 28-element arrays; in
numpy each costs a microsecond of call overhead, which made the controller a third of the physics
time. Here the same expressions run as one loop over characters (``controller_share`` 0.3 -> ~0.15).
The specification stays :func:`synergait.controllers.balance.control_arrays` (pure numpy, one
function per term); ``tests/test_balance.py`` checks that the walker's ticks equal it on recorded
states. ``NUMBA_DISABLE_JIT=1`` runs this module as plain Python (same results, slow).

Indices into MjData are resolved once by the walker (:func:`pack_indices`); the gains travel as one
float array in :class:`~synergait.controllers.balance.BalanceGains` field order, read through
:data:`G` (an IntEnum: compile-time constants, so a new gain set needs no recompilation).
"""

from __future__ import annotations

import math
from dataclasses import fields
from enum import IntEnum

import numpy as np
from numba import njit

from .balance import GRAVITY, PRESS_DOWN_M, BalanceGains

#: Index of each balance gain in the array :func:`gains_vector` builds.
G = IntEnum("G", [(f.name, i) for i, f in enumerate(fields(BalanceGains))])

#: Rows of the per-hinge index table (n, 6, H) that :func:`pack_indices` builds.
QPOS, QVEL, SERVO, MOTOR, JOINT, BODY = range(6)
#: Columns of the per-character body table (n, 4).
PELVIS, FOOT_LEFT, FOOT_RIGHT, ROOT_DOF = range(4)
#: Columns of the per-tick table (n, 13): inputs the walker fills before the kernel (ACTIVE 0: the
#: character is standing, controllers/standing.py drives it; STOP_SAG > 0: its last step lands at least
#: this x the inverted-pendulum step ahead; SPEED_GAIN: the foot placement's gain on the speed error,
#: ``ip_speed_gain`` or the speed loop's own; LAT_BIAS: the lateral drift correction added to the foot's
#: lateral target [m], controllers/steering.py), and the pelvis yaw the kernel writes (the steering's
#: heading follows the body with it, next tick).
(PITCH_REF, ROLL_REF, YAW_REF, D_NOM, PROGRESS, YAW_CMD, TURN_RATE, V_DES, STANCE, ACTIVE, STOP_SAG,
 SPEED_GAIN, LAT_BIAS, PELVIS_YAW) = range(14)
N_TICK_INPUTS = 14

IG2 = 1.0 / (4.0 * GRAVITY * GRAVITY)


def gains_vector(g: BalanceGains) -> np.ndarray:
    """The gains as one float array in field order (the kernel's ``gains``)."""
    return np.array([float(getattr(g, f.name)) for f in fields(BalanceGains)])


def pack_indices(idx_list, jnt_list, jbody_list) -> tuple[np.ndarray, np.ndarray]:
    """(hinges (n, 6, H) int64, bodies (n, 4) int64) from the walker's per-character index sets."""
    hinges = np.array([[i.qpos, i.qvel, i.servo, i.motor, j, b] for i, j, b in zip(idx_list, jnt_list, jbody_list)],
                      dtype=np.int64)
    bodies = np.array([[i.body["pelvis"], i.body["left_foot"], i.body["right_foot"], i.qvel_root] for i in idx_list],
                      dtype=np.int64)
    return hinges, bodies


@njit(cache=True)
def _clamp(x, lo, hi):
    return min(max(x, lo), hi)


@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def balance_tick(gains, tick, q_ref, hinges, bodies, hip, leg, knee, ankle_y, chest, kp, kv, gc_weight, mass, dt,
                 t, v_nom, xmat, xpos, qpos, qvel, subtree_com, subtree_linvel, xaxis, xanchor, jac, ctrl,
                 v_int, liftoff, t_switch_seen, switch_time, q_switch):
    """One tick for every character; writes ``ctrl`` and updates ``v_int``, ``liftoff`` and
    ``t_switch_seen`` in place. Same expressions, in the same order, as ``control_arrays``.

    gains: (n_gains,) in :data:`G` order. tick: (n, N_TICK_INPUTS) per-tick inputs (columns :data:`PITCH_REF` ..).
    q_ref: (n, H) reference targets. hinges (n, 6, H), bodies (n, 4): MjData indices. hip (2, 3),
    leg (2, 7), knee (2,), ankle_y (2,), chest (3,): hinge indices per side (0 left, 1 right).
    kp, kv: (H,) servo gains. gc_weight: (n, 2, H) subtree mass x g by stance side (0 on the stance leg).
    jac: (n, 3, nv) translational Jacobian of each character's stance foot at its body origin.
    """
    n, H = q_ref.shape
    tgt = np.empty(H)
    tau = np.empty(H)
    q = np.empty(H)
    qd = np.empty(H)
    axes = np.empty((H, 3))
    tau_other = np.empty(3)
    for c in range(n):
        if tick[c, ACTIVE] == 0.0:
            continue
        s_i = int(tick[c, STANCE])
        w_i = 1 - s_i
        progress = tick[c, PROGRESS]
        yaw_cmd = tick[c, YAW_CMD]
        v_des = tick[c, V_DES]
        for k in range(H):
            q[k] = qpos[hinges[c, QPOS, k]]
            qd[k] = qvel[hinges[c, QVEL, k]]
            tgt[k] = q_ref[c, k]
        # ---- body state
        pel = bodies[c, PELVIS]
        R = xmat[pel]
        yaw = math.atan2(R[3], R[0])
        tick[c, PELVIS_YAW] = yaw
        pitch = -math.asin(_clamp(R[6], -1.0, 1.0))
        roll = math.atan2(R[7], R[8])
        r0 = bodies[c, ROOT_DOF] + 3
        wl0, wl1, wl2 = qvel[r0], qvel[r0 + 1], qvel[r0 + 2]
        om0 = R[0] * wl0 + R[1] * wl1 + R[2] * wl2
        om1 = R[3] * wl0 + R[4] * wl1 + R[5] * wl2
        om2 = R[6] * wl0 + R[7] * wl1 + R[8] * wl2
        com = subtree_com[pel]
        comv = subtree_linvel[pel]
        hy = yaw_cmd + gains[G.yaw_scale] * tick[c, YAW_REF]
        ch, sh = math.cos(yaw_cmd), math.sin(yaw_cmd)  # heading frame
        stance_foot = bodies[c, FOOT_LEFT + s_i]
        swing_foot = bodies[c, FOOT_LEFT + w_i]
        ankle = xpos[stance_foot]
        dx, dy = com[0] - ankle[0], com[1] - ankle[1]
        d_f, d_l = ch * dx + sh * dy, -sh * dx + ch * dy
        v_f, v_l = ch * comv[0] + sh * comv[1], -sh * comv[0] + ch * comv[1]
        lat_sign = 1.0 if w_i == 0 else -1.0
        e_lean = _clamp(v_des - v_f, -gains[G.lean_speed_max], gains[G.lean_speed_max])
        pitch_d = tick[c, PITCH_REF] + gains[G.lean] + gains[G.lean_speed] * e_lean
        roll_d = tick[c, ROLL_REF] * gains[G.roll_scale]
        hs0, hs1, hs2 = hip[w_i, 0], hip[w_i, 1], hip[w_i, 2]
        # ---- swing hip in the heading frame
        if gains[G.ip_placement] != 0.0:
            h = max(com[2] - ankle[2], 0.3)
            e_v = v_des - v_f
            vi = _clamp(v_int[c] + e_v * dt, -gains[G.speed_int_max], gains[G.speed_int_max])
            v_int[c] = vi
            hg = h / GRAVITY
            tx = (gains[G.ip_sag] * v_f * math.sqrt(hg + v_f * v_f * IG2) + gains[G.sag_offset]
                  - tick[c, SPEED_GAIN] * e_v - gains[G.speed_ki] * vi + gains[G.step_speed_ff] * (v_des - v_nom))
            ty = (gains[G.ip_lat] * v_l * math.sqrt(hg + v_l * v_l * IG2) + lat_sign * gains[G.step_width]
                  - gains[G.turn_placement] * v_f * tick[c, TURN_RATE] * hg  # outward of a curve
                  + max(lat_sign * tick[c, LAT_BIAS], 0.0) * lat_sign)  # outward steps only: no crossing
            if tick[c, STOP_SAG] > 0.0:  # the last step lands on the capture point
                tx = max(tx, tick[c, STOP_SAG] * v_f * math.sqrt(hg + v_f * v_f * IG2))
            foot = xpos[swing_foot]
            fxw, fyw = foot[0] - com[0], foot[1] - com[1]
            fn_f, fn_l = ch * fxw + sh * fyw, -sh * fxw + ch * fyw  # heading frame, from the COM
            if switch_time[c] != t_switch_seen[c]:
                liftoff[c, 0] = fn_f
                liftoff[c, 1] = fn_l
                t_switch_seen[c] = switch_time[c]
            sp = _clamp(progress, 0.0, 1.0)
            sm = sp * sp * (3.0 - 2.0 * sp)  # smoothstep
            fd_f = liftoff[c, 0] + (tx - liftoff[c, 0]) * sm
            fd_l = liftoff[c, 1] + (ty - liftoff[c, 1]) * sm
            hipa = xanchor[hinges[c, JOINT, hs0]]
            lx, ly, lz = foot[0] - hipa[0], foot[1] - hipa[1], foot[2] - hipa[2]
            down = max(-lz, 0.2)
            e = gains[G.swing_track]
            ef, el = e * (fd_f - fn_f), e * (fd_l - fn_l)
            if gains[G.swing_pelvis_frame] != 0.0:  # the hip moves the foot in the pelvis's frame
                cp_, sp_ = math.cos(yaw), math.sin(yaw)
                l_f, l_l = cp_ * lx + sp_ * ly, -sp_ * lx + cp_ * ly
                dyw = yaw - yaw_cmd
                cd_, sd_ = math.cos(dyw), math.sin(dyw)
                ef, el = cd_ * ef + sd_ * el, -sd_ * ef + cd_ * el
            else:
                l_f, l_l = ch * lx + sh * ly, -sh * lx + ch * ly
            dpitch = math.atan2(l_f + ef, down) - math.atan2(l_f, down)
            droll = math.atan2(l_l + el, down) - math.atan2(l_l, down)
            tgt[hs0] = q[hs0] - dpitch
            tgt[hs1] = q[hs1] + droll
        else:
            dp = -(gains[G.cd_sag] * (d_f - tick[c, D_NOM]) + gains[G.cv_sag] * (v_f - v_des))
            dr = gains[G.cd_lat] * (d_l - lat_sign * gains[G.lat_offset]) + gains[G.cv_lat] * v_l
            tgt[hs0] += (pitch_d - pitch) + dp
            tgt[hs1] += (roll_d - roll) + dr
        pk = _clamp((progress - 0.5) * 2.0, 0.0, 1.0)  # balance.knee_lift_shape
        tgt[knee[w_i]] += gains[G.swing_knee_lift] * (1.0 - gains[G.swing_knee_fade] * pk * pk * (3.0 - 2.0 * pk))
        if gains[G.swing_height_gain] != 0.0:  # balance.swing_height_target
            ph = max(progress, 0.0)
            h_des = gains[G.swing_clearance] * 4.0 * ph * (1.0 - ph) if ph < 1.0 else PRESS_DOWN_M
            tgt[knee[w_i]] += gains[G.swing_height_gain] * (xpos[swing_foot][2] - ankle[2] - h_des)
        if gains[G.swing_yaw_world] != 0.0:
            tgt[hs2] += gains[G.swing_yaw_world] * _wrap(hy - yaw)
        beta = (t - switch_time[c]) / max(gains[G.swing_blend_s], 1e-6)
        if beta < 1.0:
            for k in range(leg.shape[1]):
                j = leg[w_i, k]
                tgt[j] = (1.0 - beta) * q_switch[c, j] + beta * tgt[j]
        tgt[ankle_y[s_i]] += gains[G.stance_ankle_pitch]
        if gains[G.stance_ankle_roll_free] != 0.0:  # balance.control_arrays: the stance ankle's roll let go
            a_x = ankle_y[s_i] + 1
            tgt[a_x] += gains[G.stance_ankle_roll_free] * (q[a_x] - tgt[a_x])
        if gains[G.swing_foot_flat] != 0.0:
            Rf = xmat[swing_foot]
            fp = -math.asin(_clamp(Rf[6], -1.0, 1.0))
            fr = math.atan2(Rf[7], Rf[8])
            w_flat = gains[G.swing_foot_flat] * _clamp(progress, 0.0, 1.0)
            a_y = ankle_y[w_i]
            tgt[a_y] -= w_flat * fp
            tgt[a_y + 1] -= w_flat * fr
        # ---- torques: gravity compensation on every hinge, the stance leg's weight zero
        for k in range(H):
            jn = hinges[c, JOINT, k]
            ax = xaxis[jn]
            axes[k, 0], axes[k, 1], axes[k, 2] = ax[0], ax[1], ax[2]
            if gains[G.gravity_comp] != 0.0:
                bc = subtree_com[hinges[c, BODY, k]]
                an = xanchor[jn]
                r_x, r_y = bc[0] - an[0], bc[1] - an[1]
                tau[k] = gains[G.gravity_comp] * gc_weight[c, s_i, k] * (ax[0] * r_y - ax[1] * r_x)
            else:
                tau[k] = 0.0
        # pelvis attitude PD (world frame)
        cy, sy = math.cos(yaw), math.sin(yaw)
        wx = cy * om0 + sy * om1
        wy = -sy * om0 + cy * om1
        t_r = gains[G.torso_kp_roll] * (roll_d - roll) - gains[G.torso_kd_roll] * wx
        t_p = gains[G.torso_kp_pitch] * (pitch_d - pitch) - gains[G.torso_kd_pitch] * wy
        t_y = gains[G.torso_kp_yaw] * _wrap(hy - yaw) - gains[G.torso_kd_yaw] * om2
        t_y = _clamp(t_y, -gains[G.torso_yaw_max], gains[G.torso_yaw_max])
        tt0, tt1, tt2 = cy * t_r - sy * t_p, sy * t_r + cy * t_p, t_y
        # swing hip + chest torque on the pelvis side (predicted servo torques), world frame
        tau_other[0] = tau_other[1] = tau_other[2] = 0.0
        for k in range(6):
            j = hip[w_i, k] if k < 3 else chest[k - 3]
            servo = kp[j] * (tgt[j] - q[j]) - kv[j] * qd[j] + tau[j]
            tau_other[0] += servo * axes[j, 0]
            tau_other[1] += servo * axes[j, 1]
            tau_other[2] += servo * axes[j, 2]
        r0x, r1x, r2x = -tt0 - tau_other[0], -tt1 - tau_other[1], -tt2 - tau_other[2]
        for k in range(3):
            j = hip[s_i, k]
            tau[j] = axes[j, 0] * r0x + axes[j, 1] * r1x + axes[j, 2] * r2x
        if gains[G.stance_yaw_servo] != 0.0:  # the torso yaw torque shares the stance hip's yaw servo
            tau[hip[s_i, 2]] *= 1.0 - gains[G.stance_yaw_servo]
        # virtual force on the COM through the stance leg (Jacobian transpose)
        fx = _clamp(mass * gains[G.vf_kv_sag] * (v_des - v_f), -gains[G.vf_max_sag], gains[G.vf_max_sag])
        fy = _clamp(mass * (gains[G.vf_kd_lat] * (lat_sign * gains[G.lat_offset] - d_l) - gains[G.vf_kv_lat] * v_l),
                    -gains[G.vf_max_lat], gains[G.vf_max_lat])
        fw0, fw1, fw2 = ch * fx - sh * fy, sh * fx + ch * fy, gains[G.weight_support] * mass * GRAVITY
        for k in range(leg.shape[1]):
            j = leg[s_i, k]
            dof = hinges[c, QVEL, j]
            tau[j] -= fw0 * jac[c, 0, dof] + fw1 * jac[c, 1, dof] + fw2 * jac[c, 2, dof]
        # ---- write
        for k in range(H):
            ctrl[hinges[c, SERVO, k]] = tgt[k]
            ctrl[hinges[c, MOTOR, k]] = tau[k]
        for k in range(3):
            j = hip[s_i, k]
            ctrl[hinges[c, SERVO, j]] = q[j]
        if gains[G.stance_yaw_servo] != 0.0:
            j = hip[s_i, 2]
            ctrl[hinges[c, SERVO, j]] = q[j] + gains[G.stance_yaw_servo] * (tgt[j] - q[j])


_warm = False


def warm_up() -> None:
    """Compile :func:`balance_tick` for the walker's argument types once per process, on empty
    arrays (no character), so that the first control tick is not timed with the compilation."""
    global _warm
    if _warm:
        return
    f, i = np.zeros, np.int64
    balance_tick(f(len(G)), f((0, N_TICK_INPUTS)), f((0, 1)), f((0, 6, 1), i), f((0, 4), i), f((2, 3), i),
                 f((2, 7), i), f(2, i), f(2, i), f(3, i), f(1), f(1), f((0, 2, 1)), 1.0, 0.01, 0.0, 1.0,
                 f((1, 9)), f((1, 3)), f(1), f(1), f((1, 3)), f((1, 3)), f((1, 3)), f((1, 3)), f((0, 3, 1)), f(1),
                 f(0), f((0, 2)), f(0), f(0), f((0, 1)))
    _warm = True


@njit(cache=True)
def turning_heading_step(yaw_cmd, yaw_target, style_rate, dt, follow_step, body_yaw):
    """One tick of an uncommanded turning style's heading (controllers/steering.py, ``Steering._advance``):
    along the style's own turn, then toward the pelvis's yaw by ``follow_step`` (heading_follow x dt),
    in place on yaw_cmd and yaw_target (n,). The numpy path's expressions in its order (its ~14 calls on
    one-element arrays cost the turning styles a tenth of the control time)."""
    for c in range(yaw_cmd.shape[0]):
        y = yaw_cmd[c] + style_rate[c] * dt
        r = (body_yaw[c] - y + math.pi) % (2.0 * math.pi) - math.pi  # angles.wrap
        if r >= math.pi:
            r = r - 2.0 * math.pi
        y = y + follow_step[c] * r
        yaw_cmd[c] = y
        yaw_target[c] = y
