"""Balance feedback for the physics walker (SIMBICON / Coros et al. 2010 family).

Pure functions over arrays; the tick in :mod:`synergait.controllers.physics` calls them with
quantities read from ``mujoco.MjData``. All angles [rad], torques [N m], forces [N].

* :func:`heading_tilt` -- pelvis yaw, pitch, roll (``R = Rz(yaw) Ry(pitch) Rx(roll)``).
* :func:`torso_torque` -- world-frame PD torque that holds the pelvis at a desired attitude; the
  stance hip supplies it (``tau_stance = -tau_torso - tau_swing``).
* :func:`placement_offsets` -- swing-hip pitch/roll offsets from the centre-of-mass offset ``d`` and
  velocity ``v`` in the heading frame (``theta = theta_ref + c_d d + c_v v``).
* :func:`virtual_force` -- a horizontal force on the centre of mass for speed and lateral position
  (mapped to stance-leg torques through the leg's Jacobian transpose by the caller).
* :func:`gravity_compensation` -- hinge torques that cancel gravity on each hinge's subtree.

:class:`BalanceGains` is the frozen parameter set the optimiser in
:mod:`synergait.controllers.tuning` tunes; the shipped result is ``synergait/data/balance_gains.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

GRAVITY = 9.81


class GainsFileError(ValueError):
    """A balance-gains JSON file is missing keys or has unknown ones."""


@dataclass(frozen=True)
class BalanceGains:
    # pelvis attitude PD (world frame), supplied by the stance hip
    torso_kp_pitch: float = 900.0
    torso_kd_pitch: float = 90.0
    torso_kp_roll: float = 900.0
    torso_kd_roll: float = 90.0
    torso_kp_yaw: float = 200.0
    torso_kd_yaw: float = 20.0
    # largest yaw torque of the pelvis PD [N m]: more than the stance foot's torsional friction
    # (about mu N x 0.05 m, 20-25 N m for this model) spins the foot instead of the pelvis
    torso_yaw_max: float = 1e9
    # 0..1: the stance hip's yaw stays on its servo tracking the reference's (a turning gait rotates the
    # pelvis over the stance foot by it), the torso yaw torque on that axis scaled by 1 - this
    stance_yaw_servo: float = 0.0
    lean: float = 0.0  # added pelvis pitch target [rad] (forward positive)
    roll_scale: float = 1.0  # scale of the reference's pelvis roll
    # swing-hip placement (SIMBICON): sagittal and lateral c_d, c_v
    cd_sag: float = 0.5
    cv_sag: float = 0.2
    cd_lat: float = 0.5
    cv_lat: float = 0.2
    lat_offset: float = 0.03  # nominal lateral COM offset from the stance ankle [m]
    # virtual force on the COM through the stance leg (Coros 2010), gains per unit mass
    vf_kv_sag: float = 30.0
    vf_kd_lat: float = 20.0
    vf_kv_lat: float = 9.0
    vf_max_sag: float = 100.0
    vf_max_lat: float = 60.0
    # stance-hip servo damping kept beside the torque [N m s/rad]
    stance_hip_kv: float = 10.0
    # weight of gravity compensation (0 off, 1 full)
    gravity_comp: float = 1.0
    # swing-leg extras
    swing_knee_lift: float = 0.0  # added swing knee flexion [rad] (negative is flexion)
    stance_ankle_pitch: float = 0.0  # added stance ankle pitch target [rad]
    speed_scale: float = 1.0  # desired speed = scale x reference speed
    weight_support: float = 0.0  # vertical virtual force through the stance leg, fraction of m g
    swing_foot_flat: float = 0.0  # 0..1: swing ankle levels the foot in the world by touch-down
    yaw_scale: float = 0.0  # scale of the reference's pelvis yaw oscillation
    swing_blend_s: float = 0.1  # after touch-down the new swing leg's targets blend in over this [s]
    # Cartesian swing-foot placement (Coros 2010 inverted pendulum), used when ip_placement = 1
    ip_placement: float = 0.0
    ip_sag: float = 0.85  # scale of the inverted-pendulum step v sqrt(h/g + v^2/(4 g^2)), sagittal
    ip_lat: float = 1.1  # the same, lateral
    sag_offset: float = 0.0  # added forward step [m]
    step_width: float = 0.06  # lateral offset of the foot from the COM, away from the midline [m]
    swing_track: float = 1.0  # fraction of the foot-position error corrected per tick
    ip_speed_gain: float = 0.0  # [s]: forward step shortened by this x (desired - actual speed)
    swing_yaw_world: float = 0.0  # 0..1: swing hip yaw aims the foot at the walking heading (turning)
    # Raibert-style speed regulation by foot placement: the forward step is also shortened by
    # speed_ki x the integral of (desired - actual speed) [m], the integral clamped to +-speed_int_max
    speed_ki: float = 0.0  # [1/s]
    speed_int_max: float = 0.3  # [m]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict, source: str = "<dict>") -> "BalanceGains":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise GainsFileError(f"{source}: unknown balance gain(s) {', '.join(unknown)}")
        return replace(cls(), **{k: float(v) for k, v in values.items()})

    def with_vector(self, names, x) -> "BalanceGains":
        return replace(self, **{n: float(v) for n, v in zip(names, x)})


def load_gains(path: str | Path | None = None) -> BalanceGains:
    """The shipped tuned gains (``synergait/data/balance_gains.json``) or a user's file; defaults when
    the shipped file is absent."""
    from synergait.paths import DATA_DIR

    p = Path(path) if path is not None else DATA_DIR / "balance_gains.json"
    if not p.is_file():
        if path is not None:
            raise FileNotFoundError(f"balance gains file {str(p)!r} does not exist")
        return BalanceGains()
    doc = json.loads(p.read_text())
    if "gains" not in doc:
        raise GainsFileError(f"{p}: no 'gains' object")
    return BalanceGains.from_dict(doc["gains"], str(p))


def heading_tilt(R: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) [rad] of a rotation matrix (3, 3) with ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    yaw = np.arctan2(R[1, 0], R[0, 0])
    pitch = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    return float(yaw), float(pitch), float(roll)


def wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def torso_torque(g: BalanceGains, yaw, pitch, roll, omega_world, yaw_d, pitch_d, roll_d) -> np.ndarray:
    """World-frame torque (3,) [N m] on the pelvis: PD on roll/pitch (heading frame) and yaw."""
    c, s = np.cos(yaw), np.sin(yaw)
    wx = c * omega_world[0] + s * omega_world[1]  # heading-frame rates
    wy = -s * omega_world[0] + c * omega_world[1]
    tx = g.torso_kp_roll * (roll_d - roll) - g.torso_kd_roll * wx
    ty = g.torso_kp_pitch * (pitch_d - pitch) - g.torso_kd_pitch * wy
    tz = g.torso_kp_yaw * wrap(yaw_d - yaw) - g.torso_kd_yaw * omega_world[2]
    return np.array([c * tx - s * ty, s * tx + c * ty, tz])


def placement_offsets(g: BalanceGains, d_h, v_h, v_des: float, lateral_sign: float,
                      d_nom: float = 0.0) -> tuple[float, float]:
    """Swing-hip (pitch, roll) offsets [rad] from the COM offset ``d_h`` (2,) [m] from the stance
    ankle and its velocity ``v_h`` (2,) [m/s], both in the heading frame (x forward, y left), taken
    relative to the reference's: ``d_nom`` the reference's forward COM offset from the stance ankle
    at this phase, ``v_des`` the desired forward speed, ``lat_offset`` the nominal lateral offset.

    ``lateral_sign``: +1 when the left leg swings (COM nominally left of the right stance ankle),
    -1 when the right leg swings. Positive hip pitch moves the foot back, positive roll moves it
    left, hence the signs.
    """
    pitch = -(g.cd_sag * (d_h[0] - d_nom) + g.cv_sag * (v_h[0] - v_des))
    roll = g.cd_lat * (d_h[1] - lateral_sign * g.lat_offset) + g.cv_lat * v_h[1]
    return pitch, roll


def ip_step(v: float, h: float) -> float:
    """Inverted-pendulum step [m] for speed ``v`` [m/s] at COM height ``h`` [m] (Coros et al. 2010)."""
    return v * math.sqrt(max(h, 0.1) / GRAVITY + v * v / (4.0 * GRAVITY * GRAVITY))


def smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def virtual_force(g: BalanceGains, mass: float, d_h, v_h, v_des: float, lateral_sign: float) -> np.ndarray:
    """Heading-frame force (3,) [N] on the COM (Coros 2010, horizontal parts clamped) plus the
    weight-support share ``weight_support m g`` upward."""
    fx = mass * g.vf_kv_sag * (v_des - v_h[0])
    fy = mass * (g.vf_kd_lat * (lateral_sign * g.lat_offset - d_h[1]) - g.vf_kv_lat * v_h[1])
    return np.array([np.clip(fx, -g.vf_max_sag, g.vf_max_sag), np.clip(fy, -g.vf_max_lat, g.vf_max_lat),
                     g.weight_support * mass * GRAVITY])


def gravity_compensation(axis, anchor, subtree_com, subtree_mass) -> np.ndarray:
    """Hinge torques (n,) [N m] cancelling gravity on each hinge's subtree.

    axis, anchor: (n, 3) world hinge axes and anchors; subtree_com (n, 3), subtree_mass (n,) of the
    hinge's body subtree. Gravity's moment about the anchor is ``r x (0, 0, -M g)``; its component
    along the axis is the gravity torque; the compensation is its negative.
    """
    r = subtree_com - anchor  # (n, 3)
    # r x (0, 0, -Mg) = (-r_y M g, r_x M g, 0)
    mg = subtree_mass * GRAVITY
    return -(axis[:, 0] * (-r[:, 1] * mg) + axis[:, 1] * (r[:, 0] * mg))
