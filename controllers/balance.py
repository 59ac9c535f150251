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
from typing import NamedTuple

import numpy as np

from synergait.angles import smoothstep, wrap  # noqa: F401  (the tick's angle helpers, one definition)

from .errors import ControllerError

GRAVITY = 9.81


class GainsFileError(ControllerError, ValueError):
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
    lean_speed: float = 0.0  # [rad s/m]: added pelvis pitch per unit of (desired - actual) forward speed
    lean_speed_max: float = 0.5  # [m/s] the speed error of lean_speed is clamped to this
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
    swing_pelvis_frame: float = 0.0  # 1: the swing hip's rigid-leg rotation in the pelvis's yaw frame
    # Raibert-style speed regulation by foot placement: the forward step is also shortened by
    # speed_ki x the integral of (desired - actual speed) [m], the integral clamped to +-speed_int_max
    speed_ki: float = 0.0  # [1/s]
    speed_int_max: float = 0.3  # [m]
    # speed commands change the step length with the cadence: the forward step grows by this x
    # (desired - the style's own speed) [s] (feed-forward; v = step length x cadence)
    step_speed_ff: float = 0.0
    # walking a curve at speed v and heading rate w: the swing foot lands this x v w h / g outward, so
    # that the ground force carries the centripetal acceleration (0 off, 1 the pendulum's value)
    turn_placement: float = 0.0
    # 0..1: the swing knee's added lift fades out over the second half of the step (1: none left at the
    # step's end), so the foot comes down on the CPG's time instead of being held up until late
    swing_knee_fade: float = 0.0
    # swing foot height above the stance foot servoed by the swing knee [rad/m] toward a clearance arc
    # that lands on the step's end (then presses down): touch-down on the CPG's time
    swing_height_gain: float = 0.0
    swing_clearance: float = 0.08  # [m] top of the arc, at mid-step
    # 0..1: the stance ankle's roll servo lets go of the reference's roll angle (1: it holds the angle the
    # ankle has, a passive roll joint): a servo held to the clip's ankle roll pushes the COM sideways
    stance_ankle_roll_free: float = 0.0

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


#: Bounds of the gains a file may set (JSON Schema keywords); the others only need to be finite.
_NONNEGATIVE = ("torso_kp_pitch", "torso_kd_pitch", "torso_kp_roll", "torso_kd_roll", "torso_kp_yaw", "torso_kd_yaw",
                "roll_scale", "vf_kv_sag", "vf_kd_lat", "vf_kv_lat", "vf_max_sag", "vf_max_lat", "stance_hip_kv",
                "gravity_comp", "speed_scale", "yaw_scale", "swing_blend_s", "ip_sag", "ip_lat", "step_width",
                "swing_track")
_GAIN_BOUNDS = {**{n: {"minimum": 0} for n in _NONNEGATIVE},
                "weight_support": {"minimum": 0, "maximum": 1}, "swing_foot_flat": {"minimum": 0, "maximum": 1},
                "swing_yaw_world": {"minimum": 0, "maximum": 1}, "ip_placement": {"enum": [0, 1]},
                "swing_knee_fade": {"minimum": 0, "maximum": 1},
                "stance_ankle_roll_free": {"minimum": 0, "maximum": 1}, "swing_clearance": {"minimum": 0, "maximum": 0.3}}


def gains_schema() -> dict:
    """JSON Schema of a balance-gains file: an object with a ``gains`` object naming every field of
    :class:`BalanceGains` once, each a finite number (custom keyword ``finite``) within its bounds."""
    names = [f.name for f in fields(BalanceGains)]
    return {"type": "object", "required": ["gains"],
            "properties": {"gains": {"type": "object", "required": names, "additionalProperties": False,
                                     "properties": {n: {"type": "number", "finite": True, **_GAIN_BOUNDS.get(n, {})}
                                                    for n in names}}}}


def _gains_error(err, where: str, names: list[str]) -> GainsFileError:
    import difflib

    key = ".".join(str(k) for k in err.absolute_path)
    if err.validator == "additionalProperties":
        unknown = sorted(set(err.instance) - set(names))
        hints = [f"{u!r} (did you mean {m[0]!r}?)" if (m := difflib.get_close_matches(u, names, 1)) else repr(u)
                 for u in unknown]
        return GainsFileError(f"{where}: unknown balance gain(s) {', '.join(hints)} in 'gains'")
    if err.validator == "required" and key == "gains":
        missing = [n for n in names if n not in err.instance]
        return GainsFileError(f"{where}: 'gains' lacks {len(missing)} of {len(names)} balance gains: "
                              f"{', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''} (a gains file names "
                              f"every gain; write one with BalanceGains().to_dict())")
    if err.validator == "required":
        return GainsFileError(f"{where}: no 'gains' object")
    if err.validator == "finite":
        return GainsFileError(f"{where}: key {key!r} = {err.instance} is not a finite number")
    return GainsFileError(f"{where}: key {key or '<top level>'!r}: {err.message}")


def read_gains_file(path: str | Path) -> dict[str, float]:
    """The ``gains`` object of a gains JSON file, validated with :func:`gains_schema` (jsonschema);
    GainsFileError names the file and the key (a NaN, a string, a typo, a missing gain)."""
    import jsonschema

    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise GainsFileError(f"{p}: not UTF-8 text (byte {exc.start}); a gains file is JSON") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GainsFileError(f"{p}: not valid JSON ({exc})") from None

    def finite(validator, value, instance, schema):
        if value and isinstance(instance, float) and not math.isfinite(instance):
            yield jsonschema.ValidationError(f"{instance} is not a finite number")

    schema = gains_schema()
    cls = jsonschema.validators.extend(jsonschema.Draft202012Validator, {"finite": finite})
    order = ("additionalProperties", "finite", "type", "enum", "minimum", "maximum", "required")
    errors = sorted(cls(schema).iter_errors(doc), key=lambda e: (len(e.absolute_path) == 0 and e.validator != "type",
                                                                 order.index(e.validator) if e.validator in order
                                                                 else len(order)))
    err = errors[0] if errors else None  # a typo first (it explains the missing gain), then bad values
    if err is not None:
        raise _gains_error(err, str(p), list(schema["properties"]["gains"]["required"]))
    return doc["gains"]


def load_gains(path: str | Path | None = None) -> BalanceGains:
    """The shipped tuned gains (``synergait/data/balance_gains.json``) or a user's file; defaults when
    the shipped file is absent. A user's file is checked by :func:`read_gains_file`."""
    from synergait.paths import DATA_DIR

    p = Path(path) if path is not None else DATA_DIR / "balance_gains.json"
    if not p.is_file():
        if path is not None:
            raise FileNotFoundError(f"balance gains file {str(p)!r} does not exist")
        return BalanceGains()
    return BalanceGains.from_dict(read_gains_file(p), str(p))


def ip_step(v: float, h: float) -> float:
    """Inverted-pendulum step [m] for speed ``v`` [m/s] at COM height ``h`` [m] (Coros et al. 2010);
    scalars or arrays."""
    return v * np.sqrt(np.maximum(h, 0.1) / GRAVITY + v * v / (4.0 * GRAVITY * GRAVITY))


def knee_lift_shape(fade: float, progress):
    """Share of ``swing_knee_lift`` applied at step ``progress``: 1 over the first half, then down to
    ``1 - fade`` by the step's end (smoothstep), ``1 - fade`` after it."""
    p = np.clip((np.asarray(progress, dtype=float) - 0.5) * 2.0, 0.0, 1.0)
    return 1.0 - fade * p * p * (3.0 - 2.0 * p)


#: [m] swing foot height target after the step's end (below the stance foot: press down to land)
PRESS_DOWN_M = -0.03


def swing_height_target(clearance: float, progress):
    """Swing foot height above the stance foot [m] at step ``progress``: ``clearance 4 p (1 - p)``
    over the step, :data:`PRESS_DOWN_M` after its end."""
    p = np.maximum(np.asarray(progress, dtype=float), 0.0)
    return np.where(p < 1.0, clearance * 4.0 * p * (1.0 - p), PRESS_DOWN_M)


# ---------------------------------------------------------------------------------------------
# the physics tick as array functions over characters (n, ...): the specification that
# PhysicsWalker.control (the fused per-character fast path) is tested against (tests/test_balance.py)


class PhaseUpdate(NamedTuple):
    phase: np.ndarray  # (n,) gait phase (unwrapped)
    step_start: np.ndarray  # (n,) phase at which the present step began
    stance: np.ndarray  # (n,) int, 0 left, 1 right
    progress: np.ndarray  # (n,) fraction of the step done
    switched: np.ndarray  # (n,) bool: the swing foot touched down this tick
    held: np.ndarray  # (n,) bool: the phase is held at the step's end, waiting for touch-down


def phase_update(phase, step_start, stance, advance, touch_swing, strike, contact_N: float, min_fraction: float,
                 max_fraction: float) -> PhaseUpdate:
    """Advance the gait phase by ``advance`` (n,); where the swing foot's touch force ``touch_swing`` (n,)
    exceeds ``contact_N`` after ``min_fraction`` of the step, the stance leg switches and the phase is
    reset to the reference's strike phase ``strike`` (2,) [left, right] of the new stance foot; past
    ``max_fraction`` of the step it is held there."""
    strike = np.asarray(strike, dtype=float)
    stance = np.asarray(stance, dtype=int)
    phase = np.asarray(phase, dtype=float) + advance
    swing = 1 - stance
    half = (strike[swing] - strike[stance]) % 1.0
    progress = (phase - step_start) / half
    switched = (np.asarray(touch_swing) > contact_N) & (progress > min_fraction)
    stance = np.where(switched, swing, stance)
    target = strike[stance]
    phase = np.where(switched, target + np.round(phase - target), phase)
    step_start = np.where(switched, phase, step_start)
    progress = np.where(switched, 0.0, progress)
    held = ~switched & (progress > max_fraction)
    phase = np.where(held, step_start + max_fraction * half, phase)
    return PhaseUpdate(phase, step_start, stance, progress, switched, held)


def to_heading(yaw, v):
    """World horizontal vectors v (n, >=2) in the heading frames of ``yaw`` (n,): (forward, left) (n, 2)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=1)


def pelvis_angles(R):
    """(yaw, pitch, roll) (n,) of pelvis rotation matrices R (n, 9) with ``R = Rz Ry Rx``."""
    yaw = np.arctan2(R[:, 3], R[:, 0])
    pitch = -np.arcsin(np.clip(R[:, 6], -1.0, 1.0))
    roll = np.arctan2(R[:, 7], R[:, 8])
    return yaw, pitch, roll


class SwingState(NamedTuple):
    liftoff: np.ndarray  # (n, 2) swing foot at lift-off, from the COM, heading frame [m]
    v_int: np.ndarray  # (n,) integral of the speed error [m]


def placement_target(g: BalanceGains, v_h, h, v_des, lateral_sign, v_int, dt: float, turn_rate=0.0, v_nom=None,
                     speed_gain=None, lateral_bias=0.0):
    """Swing-foot target (n, 2) from the COM in the heading frame [m]: the inverted-pendulum step of the
    COM velocity ``v_h`` (n, 2) at height ``h`` (n,), plus the forward offset, step width and the speed
    regulation (``ip_speed_gain`` x error + ``speed_ki`` x its clamped integral) and, walking a curve at
    ``turn_rate`` (n,) [rad/s], ``turn_placement`` x the pendulum's outward offset ``v w h / g``.
    ``speed_gain`` (n,) replaces ``ip_speed_gain`` where given (the walker's speed loop). ``lateral_bias``
    (n,) [m] (the steering's lateral drift correction) moves the foot outward only: a step that would
    cross the stance foot's line is not asked for. Returns (target, v_int)."""
    e_v = v_des - v_h[:, 0]
    v_int = np.clip(v_int + e_v * dt, -g.speed_int_max, g.speed_int_max)
    k_v = g.ip_speed_gain if speed_gain is None else speed_gain
    tx = g.ip_sag * ip_step(v_h[:, 0], h) + g.sag_offset - k_v * e_v - g.speed_ki * v_int
    if v_nom is not None:  # a commanded speed other than the style's own: steps longer or shorter by
        tx = tx + g.step_speed_ff * (v_des - v_nom)  # step_speed_ff x the difference
    ty = (g.ip_lat * ip_step(v_h[:, 1], h) + lateral_sign * g.step_width
          - g.turn_placement * v_h[:, 0] * turn_rate * h / GRAVITY
          + np.maximum(lateral_sign * lateral_bias, 0.0) * lateral_sign)
    return np.stack([tx, ty], axis=1), v_int


def swing_hip_offsets(g: BalanceGains, foot_h, liftoff, target, progress, leg_h, leg_down, frame_yaw=None):
    """Swing-hip (pitch, roll) changes (n,), (n,) [rad] that move the swing foot toward its path point:
    the path runs from the lift-off point to ``target`` (both (n, 2) from the COM, heading frame) by a
    smoothstep of the step's ``progress``; the foot ``foot_h`` (n, 2) from the COM; the leg by rigid
    rotation about the hip (``leg_h`` (n, 2) hip-to-foot horizontal, ``leg_down`` (n,) its height);
    ``frame_yaw`` (n,): ``leg_h`` is given in the pelvis's frame, turned by this from the heading's."""
    sm = smoothstep(progress)[:, None]
    want = liftoff + (target - liftoff) * sm
    down = np.maximum(leg_down, 0.2)
    e = g.swing_track * (want - foot_h)
    if frame_yaw is not None:  # leg_h is in a frame turned by frame_yaw from the heading's: so is the error
        e = to_heading(frame_yaw, e)
    dpitch = np.arctan2(leg_h[:, 0] + e[:, 0], down) - np.arctan2(leg_h[:, 0], down)
    droll = np.arctan2(leg_h[:, 1] + e[:, 1], down) - np.arctan2(leg_h[:, 1], down)
    return dpitch, droll


def simbicon_offsets(g: BalanceGains, d_h, v_h, v_des, lateral_sign, d_nom):
    """SIMBICON swing-hip (pitch, roll) offsets (n,) [rad] (``ip_placement = 0``): ``c_d d + c_v v`` of
    the COM offset ``d_h`` (n, 2) from the stance ankle and velocity ``v_h`` (n, 2), heading frame,
    relative to the reference's forward offset ``d_nom`` (n,), the desired speed and ``lat_offset``."""
    pitch = -(g.cd_sag * (d_h[:, 0] - d_nom) + g.cv_sag * (v_h[:, 0] - v_des))
    roll = g.cd_lat * (d_h[:, 1] - lateral_sign * g.lat_offset) + g.cv_lat * v_h[:, 1]
    return pitch, roll


def torso_torque(g: BalanceGains, yaw, pitch, roll, omega_world, yaw_d, pitch_d, roll_d) -> np.ndarray:
    """World-frame torque (n, 3) [N m] on the pelvis: PD on roll/pitch (heading frame) and yaw, the yaw
    torque clamped to ``torso_yaw_max``."""
    c, s = np.cos(yaw), np.sin(yaw)
    wx = c * omega_world[:, 0] + s * omega_world[:, 1]  # heading-frame rates
    wy = -s * omega_world[:, 0] + c * omega_world[:, 1]
    tx = g.torso_kp_roll * (roll_d - roll) - g.torso_kd_roll * wx
    ty = g.torso_kp_pitch * (pitch_d - pitch) - g.torso_kd_pitch * wy
    tz = np.clip(g.torso_kp_yaw * wrap(yaw_d - yaw) - g.torso_kd_yaw * omega_world[:, 2],
                 -g.torso_yaw_max, g.torso_yaw_max)
    return np.stack([c * tx - s * ty, s * tx + c * ty, tz], axis=1)


def virtual_force(g: BalanceGains, mass: float, yaw, d_lat, v_h, v_des, lateral_sign) -> np.ndarray:
    """World force (n, 3) [N] on the COM (Coros 2010): forward ``m kv (v_d - v)`` and lateral
    ``m (kd (lat_offset - d) - kv v)`` in the heading frame of ``yaw``, clamped, plus the weight-support
    share ``weight_support m g`` upward."""
    fx = np.clip(mass * g.vf_kv_sag * (v_des - v_h[:, 0]), -g.vf_max_sag, g.vf_max_sag)
    fy = np.clip(mass * (g.vf_kd_lat * (lateral_sign * g.lat_offset - d_lat) - g.vf_kv_lat * v_h[:, 1]),
                 -g.vf_max_lat, g.vf_max_lat)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * fx - s * fy, s * fx + c * fy, np.full_like(fx, g.weight_support * mass * GRAVITY)], axis=1)


def gravity_compensation(axis, anchor, subtree_com, weight) -> np.ndarray:
    """Hinge torques (..., H) [N m] cancelling gravity on each hinge's subtree: axis, anchor,
    subtree_com (..., H, 3) world; ``weight`` (..., H) = share x subtree mass x g (0 where off).
    Gravity's moment about the anchor is ``r x (0, 0, -M g)``; its negative along the axis."""
    r = subtree_com - anchor
    return weight * (axis[..., 0] * r[..., 1] - axis[..., 1] * r[..., 0])


def stance_hip_torque(axes_hip, tau_torso, tau_other) -> np.ndarray:
    """Stance-hip torques (n, 3) [N m] on its three hinges (axes (n, 3, 3) world) that supply the pelvis
    torque: ``tau_stance = -tau_torso - tau_other`` (the swing hip's and chest's torques on the pelvis)."""
    return np.einsum("nij,nj->ni", axes_hip, -tau_torso - tau_other)


class Limbs(NamedTuple):
    """Hinge indices (into the H targets), row 0 the left side, row 1 the right."""

    hip: np.ndarray  # (2, 3) hip y, x, z
    leg: np.ndarray  # (2, 7) hip (3), knee, ankle (3)
    knee: np.ndarray  # (2,)
    ankle_y: np.ndarray  # (2,)
    chest: np.ndarray  # (3,)


class TickInputs(NamedTuple):
    """What one control tick reads, per character (n first), after the phase update and the reference
    lookup. World frame unless noted."""

    q: np.ndarray  # (n, H) hinge angles [rad]
    qd: np.ndarray  # (n, H) hinge rates [rad/s]
    q_ref: np.ndarray  # (n, H) reference targets [rad]
    tilt_ref: np.ndarray  # (n, 3) reference pelvis pitch, roll, yaw about the heading [rad]
    d_nom: np.ndarray  # (n,) reference forward COM offset from the stance ankle [m]
    stance: np.ndarray  # (n,) int 0 left, 1 right (after the update)
    progress: np.ndarray  # (n,) fraction of the step done
    R: np.ndarray  # (n, 9) pelvis rotation
    omega_local: np.ndarray  # (n, 3) pelvis angular velocity, pelvis frame
    com: np.ndarray  # (n, 3)
    comv: np.ndarray  # (n, 3)
    ankle: np.ndarray  # (n, 3) stance foot body position
    swing_foot: np.ndarray  # (n, 3) swing foot body position
    swing_hip: np.ndarray  # (n, 3) swing hip's anchor
    swing_foot_R: np.ndarray  # (n, 9) swing foot rotation
    yaw_cmd: np.ndarray  # (n,) walking heading [rad]
    v_des: np.ndarray  # (n,) desired forward speed [m/s]
    turn_rate: np.ndarray  # (n,) heading rate [rad/s]
    v_nom: np.ndarray  # (n,) the style's own speed x speed_scale [m/s]
    speed_gain: np.ndarray  # (n,) the placement's gain on the speed error [s] (ip_speed_gain or the speed loop's)
    lateral_bias: np.ndarray  # (n,) the lateral drift correction [m] (controllers/steering.py, Steering.touch_down)
    liftoff: np.ndarray  # (n, 2) the stored lift-off point (heading frame, from the COM) [m]
    new_step: np.ndarray  # (n,) bool: a step began since the lift-off point was stored
    v_int: np.ndarray  # (n,) speed-error integral [m]
    q_switch: np.ndarray  # (n, H) hinge angles at the last touch-down
    since_switch: np.ndarray  # (n,) time since the last touch-down [s]
    axes: np.ndarray  # (n, H, 3) hinge axes
    anchors: np.ndarray  # (n, H, 3) hinge anchors
    subtree_com: np.ndarray  # (n, H, 3) COM of each hinge's body subtree
    gc_weight: np.ndarray  # (n, H) gravity_comp x subtree mass x g, 0 on the stance leg
    jac_leg: np.ndarray  # (n, 3, 7) translational Jacobian of the stance foot's point at the ankle, leg dofs


class TickOutputs(NamedTuple):
    servo: np.ndarray  # (n, H) servo targets [rad]
    motor: np.ndarray  # (n, H) motor torques [N m]
    liftoff: np.ndarray  # (n, 2)
    v_int: np.ndarray  # (n,)


def control_arrays(g: BalanceGains, x: TickInputs, limbs: Limbs, kp, kv, mass: float, dt: float) -> TickOutputs:
    """Servo targets and motor torques of one tick for every character (the specification of
    :meth:`synergait.controllers.physics.PhysicsWalker.control`'s fused loop).

    Swing hip: Cartesian placement (``ip_placement = 1``; :func:`placement_target`,
    :func:`swing_hip_offsets`) or SIMBICON offsets (:func:`simbicon_offsets`) with the pelvis tilt
    corrected; swing knee lift, swing yaw toward the heading, the new swing leg blended in from its
    touch-down pose, stance ankle pitch, swing foot levelled. Torques: gravity compensation, pelvis PD
    through the stance hip (:func:`stance_hip_torque`), virtual force through the stance leg's
    Jacobian transpose. The stance hip's servo target is its present angle (its stiffness is off)."""
    n = x.q.shape[0]
    rows = np.arange(n)
    st = x.stance
    sw = 1 - st
    lat_sign = np.where(sw == 0, 1.0, -1.0)
    yaw, pitch, roll = pelvis_angles(x.R)
    omega = np.einsum("nij,nj->ni", x.R.reshape(n, 3, 3), x.omega_local)
    pitch_d = x.tilt_ref[:, 0] + g.lean + g.lean_speed * np.clip(x.v_des - to_heading(x.yaw_cmd, x.comv)[:, 0],
                                                                 -g.lean_speed_max, g.lean_speed_max)
    roll_d = x.tilt_ref[:, 1] * g.roll_scale
    hy = x.yaw_cmd + g.yaw_scale * x.tilt_ref[:, 2]
    d_h = to_heading(x.yaw_cmd, x.com - x.ankle)
    v_h = to_heading(x.yaw_cmd, x.comv)
    tgt = x.q_ref.copy()
    hs = limbs.hip[sw]  # (n, 3)
    liftoff, v_int = x.liftoff, x.v_int
    if g.ip_placement:
        h = np.maximum(x.com[:, 2] - x.ankle[:, 2], 0.3)
        target, v_int = placement_target(g, v_h, h, x.v_des, lat_sign, x.v_int, dt, x.turn_rate, x.v_nom,
                                          x.speed_gain, x.lateral_bias)
        foot_h = to_heading(x.yaw_cmd, x.swing_foot - x.com)
        liftoff = np.where(x.new_step[:, None], foot_h, x.liftoff)
        leg = x.swing_foot - x.swing_hip
        if g.swing_pelvis_frame:  # the hip moves the foot in the pelvis's frame
            dpitch, droll = swing_hip_offsets(g, foot_h, liftoff, target, x.progress, to_heading(yaw, leg), -leg[:, 2],
                                              frame_yaw=yaw - x.yaw_cmd)
        else:
            dpitch, droll = swing_hip_offsets(g, foot_h, liftoff, target, x.progress, to_heading(x.yaw_cmd, leg),
                                              -leg[:, 2])
        tgt[rows, hs[:, 0]] = x.q[rows, hs[:, 0]] - dpitch
        tgt[rows, hs[:, 1]] = x.q[rows, hs[:, 1]] + droll
    else:
        dp, dr = simbicon_offsets(g, d_h, v_h, x.v_des, lat_sign, x.d_nom)
        tgt[rows, hs[:, 0]] += (pitch_d - pitch) + dp
        tgt[rows, hs[:, 1]] += (roll_d - roll) + dr
    tgt[rows, limbs.knee[sw]] += g.swing_knee_lift * knee_lift_shape(g.swing_knee_fade, x.progress)
    if g.swing_height_gain:
        tgt[rows, limbs.knee[sw]] += g.swing_height_gain * (x.swing_foot[:, 2] - x.ankle[:, 2]
                                                            - swing_height_target(g.swing_clearance, x.progress))
    if g.swing_yaw_world:
        tgt[rows, hs[:, 2]] += g.swing_yaw_world * wrap(hy - yaw)
    beta = x.since_switch / max(g.swing_blend_s, 1e-6)
    lsw = limbs.leg[sw]  # (n, 7)
    b = np.minimum(beta, 1.0)[:, None]
    tgt[rows[:, None], lsw] = np.where(b < 1.0, (1.0 - b) * x.q_switch[rows[:, None], lsw] + b * tgt[rows[:, None], lsw],
                                       tgt[rows[:, None], lsw])
    tgt[rows, limbs.ankle_y[st]] += g.stance_ankle_pitch
    if g.stance_ankle_roll_free:
        a_x = limbs.ankle_y[st] + 1
        tgt[rows, a_x] += g.stance_ankle_roll_free * (x.q[rows, a_x] - tgt[rows, a_x])
    if g.swing_foot_flat:
        _, fp, fr = pelvis_angles(x.swing_foot_R)
        w_flat = g.swing_foot_flat * np.clip(x.progress, 0.0, 1.0)
        a_y = limbs.ankle_y[sw]
        tgt[rows, a_y] -= w_flat * fp
        tgt[rows, a_y + 1] -= w_flat * fr
    # torques
    tau = gravity_compensation(x.axes, x.anchors, x.subtree_com, x.gc_weight) if g.gravity_comp else np.zeros_like(tgt)
    tau_torso = torso_torque(g, yaw, pitch, roll, omega, hy, pitch_d, roll_d)
    both = np.concatenate([hs, np.broadcast_to(limbs.chest, (n, 3))], axis=1)  # (n, 6) swing hip + chest
    r2 = rows[:, None]
    servo_tau = kp[both] * (tgt[r2, both] - x.q[r2, both]) - kv[both] * x.qd[r2, both]
    tau_other = np.einsum("nk,nkj->nj", servo_tau + tau[r2, both], x.axes[r2, both])
    hst = limbs.hip[st]
    t_st = stance_hip_torque(x.axes[r2, hst], tau_torso, tau_other)
    if g.stance_yaw_servo:
        t_st[:, 2] *= 1.0 - g.stance_yaw_servo
    tau[r2, hst] = t_st
    fw = virtual_force(g, mass, x.yaw_cmd, d_h[:, 1], v_h, x.v_des, lat_sign)
    tau[r2, limbs.leg[st]] -= np.einsum("nj,njk->nk", fw, x.jac_leg)
    servo = tgt.copy()
    servo[r2, hst] = x.q[r2, hst]
    if g.stance_yaw_servo:
        servo[rows, hst[:, 2]] = x.q[rows, hst[:, 2]] + g.stance_yaw_servo * (tgt[rows, hst[:, 2]] - x.q[rows, hst[:, 2]])
    return TickOutputs(servo, tau, liftoff, v_int)
