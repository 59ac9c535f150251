"""The one table of servo actuator parameters for the OP3-class servo biped (``mjcf/servo_biped.xml``).

Every joint is driven by one ROBOTIS XM430-W350 in position control mode. MuJoCo models it as a
``<position>`` actuator (stiffness ``kp``, no actuator damping: the servo's D gain is 0 on the OP3)
with a torque limit at the stall torque, plus the joint's ``damping`` (the motor's back-EMF),
``armature`` (rotor inertia through the 353.5:1 gearbox) and ``frictionloss`` (gearbox friction).

From the Dynamixel P gain to ``kp`` [N m / rad]
------------------------------------------------
The firmware's position loop (e-Manual, "Position P Gain", address 84) computes a PWM command
``PWM = KPP * e``, ``KPP = KPP(TBL) / 128`` with the position error ``e`` in ticks; the PWM
saturates at the PWM limit, 885 (100 %). At standstill the motor's torque is proportional to the
PWM: 885 gives the stall torque (4.1 N m at 12 V). With 4096 ticks per revolution,

    kp = (P / 128) [PWM/tick] * (4096 / 2 pi) [tick/rad] * (tau_stall / 885) [N m / PWM]
       = 6.25 * 651.9 * 4.1 / 885 = 18.9 N m / rad          (P = 800, the OP3's gain)

and the torque saturates at 885 PWM, i.e. at ``e = 885 / 6.25 = 142 ticks = 0.217 rad``:
``forcerange = +-tau_stall``. mujoco_menagerie's OP3 uses kp 21.1 (with a +-5 N m range), the
same order (their figure corresponds to a stall torque of about 4.6 N m at 0.217 rad).

Back-EMF as joint damping: at full PWM the torque falls linearly from stall to zero at the no-load
speed (46 rpm = 4.82 rad/s), so the motor acts as a damper of ``tau_stall / omega_0 = 0.85``
N m s / rad; the table uses menagerie's 1.084 (CONTROL-NOTES), armature 0.045 kg m^2 and
frictionloss 0.03 N m.

``servo_biped.xml`` carries the same numbers (``actuator_xml()`` wrote its actuator block);
:func:`check_model` compares a compiled model with this table and raises
:class:`ServoGainMismatchError` naming the actuator or joint at fault. This module depends on
nothing of ours but the leaf modules (``synergait.angles``, ``synergait.errors``); tests check its servo constants against
``synergait.hardware.control_table``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from synergait.angles import TWO_PI

from .errors import MjcfError

# -- XM430-W350 at 12 V (e-Manual; DYNAMIXEL-NOTES) ---------------------------------------------
TICKS_PER_REV = 4096
PWM_LIMIT = 885  # goal PWM range 0..885 = 0..100 %
KPP_DIVISOR = 128  # KPP = KPP(TBL) / 128
STALL_TORQUE_NM = 4.1
NO_LOAD_SPEED_RAD_S = 46.0 * TWO_PI / 60.0
OP3_POSITION_P_GAIN = 800  # control table address 84 on the ROBOTIS OP3


def kp_from_p_gain(p_gain: float, stall_torque: float = STALL_TORQUE_NM) -> float:
    """Dynamixel position P gain (control table units) -> position stiffness [N m / rad]."""
    kpp = p_gain / KPP_DIVISOR  # [PWM / tick]
    return kpp * (TICKS_PER_REV / TWO_PI) * (stall_torque / PWM_LIMIT)


def saturation_error_rad(p_gain: float) -> float:
    """Position error [rad] at which the P loop reaches 100 % PWM (the torque limit)."""
    return PWM_LIMIT / (p_gain / KPP_DIVISOR) * (TWO_PI / TICKS_PER_REV)


class ServoParams(NamedTuple):
    kp: float  # [N m / rad], position actuator stiffness
    force: float  # [N m], symmetric torque limit
    damping: float  # [N m s / rad], joint damping (back-EMF)
    armature: float  # [kg m^2], reflected rotor inertia
    frictionloss: float  # [N m], dry friction


XM430_W350 = ServoParams(kp=round(kp_from_p_gain(OP3_POSITION_P_GAIN), 3), force=STALL_TORQUE_NM,
                         damping=1.084, armature=0.045, frictionloss=0.03)

#: The 20 joints of an OP3-class servo biped, in the order of ``hardware/robots/servo_biped.toml``
#: (= the actuator order of ``servo_biped.xml``) -- the one definition: ``controllers.biped.JOINTS``
#: and the robot config's ``kind = "op3"`` check use it.
OP3_JOINTS: tuple[str, ...] = (
    "head_pan", "head_tilt",
    "l_shoulder_pitch", "l_shoulder_roll", "l_elbow", "r_shoulder_pitch", "r_shoulder_roll", "r_elbow",
    "l_hip_yaw", "l_hip_roll", "l_hip_pitch", "l_knee", "l_ankle_pitch", "l_ankle_roll",
    "r_hip_yaw", "r_hip_roll", "r_hip_pitch", "r_knee", "r_ankle_pitch", "r_ankle_roll",
)
JOINTS = OP3_JOINTS

#: Servo parameters per joint (all XM430-W350 at P gain 800, as on the OP3).
SERVO_TABLE: dict[str, ServoParams] = {j: XM430_W350 for j in JOINTS}


class ServoGainMismatchError(MjcfError):
    """A compiled model's actuator or joint differs from the servo table."""


def param_arrays() -> dict[str, np.ndarray]:
    """Each field of :class:`ServoParams` as an array (20,) in :data:`JOINTS` order."""
    rows = np.array([SERVO_TABLE[j] for j in JOINTS], dtype=float)
    return {f: rows[:, i].copy() for i, f in enumerate(ServoParams._fields)}


def actuator_xml(indent: str = "    ") -> str:
    """The ``<actuator>`` body of servo_biped.xml, one position servo per joint in JOINTS order."""
    lines = []
    for j in JOINTS:
        p = SERVO_TABLE[j]
        lines.append(f'{indent}<position name="{j}" joint="{j}" kp="{p.kp:g}" forcerange="{-p.force:g} {p.force:g}"/>')
    return "\n".join(lines)


def check_model(model, prefix: str = "") -> None:
    """Raise :class:`ServoGainMismatchError` unless every servo of ``model`` (actuator and joint named
    ``prefix + joint``) has the table's kp, zero actuator damping, force limit, and the joint the
    table's damping, armature and frictionloss."""
    import mujoco

    for j in JOINTS:
        p = SERVO_TABLE[j]
        name = prefix + j
        a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        if a < 0:
            raise ServoGainMismatchError(f"model has no servo actuator {name!r}")
        kp = float(model.actuator_gainprm[a, 0])
        kv = float(-model.actuator_biasprm[a, 2])
        if not (np.isclose(kp, p.kp) and np.isclose(-model.actuator_biasprm[a, 1], p.kp) and np.isclose(kv, 0.0)):
            raise ServoGainMismatchError(f"servo {name!r}: kp {kp:g}, kv {kv:g}; the servo table says kp {p.kp:g}, kv 0")
        fr = model.actuator_forcerange[a]
        if not (model.actuator_forcelimited[a] and np.allclose(fr, [-p.force, p.force])):
            raise ServoGainMismatchError(f"servo {name!r}: force range {fr.tolist()}; "
                                         f"the servo table says +-{p.force:g} N m")
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ServoGainMismatchError(f"model has no joint {name!r}")
        if model.actuator_trnid[a, 0] != jid:
            raise ServoGainMismatchError(f"servo {name!r} drives joint "
                                         f"{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0])!r}")
        dof = model.jnt_dofadr[jid]
        for field, value in (("damping", model.dof_damping[dof]), ("armature", model.dof_armature[dof]),
                             ("frictionloss", model.dof_frictionloss[dof])):
            if not np.isclose(value, getattr(p, field)):
                raise ServoGainMismatchError(f"joint {name!r}: {field} {value:g}; the servo table says "
                                             f"{getattr(p, field):g}")
