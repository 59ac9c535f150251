"""Walking controller for the servo biped (``mjcf/servo_biped.xml``, the OP3-class twin of
``hardware/robots/servo_biped.toml``): an open-loop bent-knee stepping gait by leg IK, gyro balance
feedback, and a headless rollout that returns metrics.

The gait reference is any callable ``phase -> joint targets``: ``phase`` array (...,) in cycles
(1.0 = one gait period) -> array (..., 20) [rad] in :data:`JOINTS` order (the TOML's joint space).
:class:`StepPattern` is the biped's own pattern generator (OP3 style: period 0.6 s, double support,
foot lift, lateral sway, forward step, feet kept parallel to the floor by the IK); the retargeted
humanoid synergy CPG (:mod:`synergait.controllers.retarget`) is another such callable.

Per control tick (8 ms, the OP3's cycle; an integer number of 2 ms physics steps, checked):

1. ``phase += dt / period`` (or the reference's own clock, see :class:`BipedWalker`); targets ``q = stance + ramp(t) * (reference(phase) - stance)``
   (the ramp fades the gait in from the stance over ``ramp_s``).
2. Gyro feedback (the IMU in the torso; ROBOTIS OP3 walking module style): roll rate -> hip and
   ankle roll, pitch rate -> knee and ankle pitch, ``offset = G @ gyro`` with a (20, 3) gain matrix
   built once from :class:`FeedbackGains`; plus torso-tilt terms (roll, pitch from the IMU
   quaternion -> hip and ankle roll / pitch, a (20, 2) matrix).
3. Steering: the hip yaws follow the stride profile (front +1 at touch-down, back -1 at lift-off)
   times ``u = clip(-k (heading - heading_d))``: each stance foot turns from +u to -u under the
   torso, which turns the torso back towards the desired heading (the start heading).
4. Targets clipped to the joint ranges and written to the 20 position servos.

Only the actuators, gravity and the contacts move the robot: nothing is applied to the free joint.
Fall test: torso up-vector z below ``fall_up_z`` (0.85) or torso origin below ``fall_height``
(0.21 m; the bent-knee stance holds it at 0.28 m), as in MuJoCo Playground's OP3 task.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, NamedTuple

import mujoco
import numpy as np

from synergait.angles import TWO_PI, smoothstep, wrap
from synergait.mjcf.servo_gains import OP3_JOINTS

from .errors import ControllerError
from .timing import substeps_per_tick

MODEL_NAME = "servo_biped"

#: Joint order of the model's actuators and of every target array (the TOML's order): the one list,
#: defined in :mod:`synergait.mjcf.servo_gains` (``OP3_JOINTS``) and checked against the TOML by the robot config.
JOINTS: tuple[str, ...] = OP3_JOINTS
J = {name: i for i, name in enumerate(JOINTS)}
SIDES = ("l", "r")
#: Joint-space sign of the pitch joints per side: left +1, right -1 (mirrored axes).
PITCH_SIGN = {"l": 1.0, "r": -1.0}

# Leg geometry [m] (servo_biped.xml): hip roll/pitch point to knee, knee to ankle, ankle to sole.
THIGH = 0.110
SHANK = 0.110
ANKLE_TO_SOLE = 0.0305

Reference = Callable[[np.ndarray], np.ndarray]


class BipedError(ControllerError, ValueError):
    """A biped controller or model set-up is invalid (the message names the parameter or joint)."""


class LegReachError(BipedError):
    """A foot target lies outside the leg's reach."""


def load_model(path: str | Path | None = None) -> mujoco.MjModel:
    """The bundled ``servo_biped.xml`` (or a user's MJCF file with the same names)."""
    from synergait.paths import resolve_model

    return mujoco.MjModel.from_xml_path(str(resolve_model(path if path is not None else MODEL_NAME)))


def joint_limits(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) [rad], arrays (20,) in :data:`JOINTS` order, from the model's joint ranges."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINTS]
    missing = [n for n, i in zip(JOINTS, ids) if i < 0]
    if missing:
        raise BipedError(f"model has no joint(s) {', '.join(missing)}")
    rng = model.jnt_range[ids]
    return rng[:, 0].copy(), rng[:, 1].copy()


# ---------------------------------------------------------------------------------------------- IK
def leg_ik(ankle: np.ndarray, thigh: float = THIGH, shank: float = SHANK) -> np.ndarray:
    """Ankle position relative to the hip roll/pitch point, level torso frame, array (..., 3) [m]
    -> leg angles (..., 4) [rad]: (roll, alpha, kappa, foot) with the foot kept parallel to the floor.

    roll: hip roll about +x (ankle roll is ``-roll``); alpha: thigh forward of the (rolled) vertical;
    kappa >= 0: knee flexion; foot = kappa - alpha: ankle pitch, forward-positive (toes up).
    Raises :class:`LegReachError` when the ankle is beyond the stretched leg.
    """
    p = np.asarray(ankle, dtype=float)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    roll = np.arctan2(y, -z)
    h = np.sqrt(y * y + z * z)  # length in the rolled leg plane
    d2 = x * x + h * h
    d = np.sqrt(d2)
    if np.any(d > thigh + shank) or np.any(d < abs(thigh - shank) + 1e-9):
        raise LegReachError(f"ankle target at {np.max(d):.4f} m from the hip is outside the leg's reach "
                            f"({abs(thigh - shank):.3f}..{thigh + shank:.3f} m)")
    cos_knee = np.clip((thigh ** 2 + shank ** 2 - d2) / (2 * thigh * shank), -1.0, 1.0)
    kappa = math.pi - np.arccos(cos_knee)
    cos_a = np.clip((thigh ** 2 + d2 - shank ** 2) / (2 * thigh * d), -1.0, 1.0)
    alpha = np.arctan2(x, h) + np.arccos(cos_a)
    return np.stack([roll, alpha, kappa, kappa - alpha], axis=-1)


def leg_fk(angles: np.ndarray, thigh: float = THIGH, shank: float = SHANK) -> np.ndarray:
    """Inverse of :func:`leg_ik` (the ankle position (..., 3) [m] of leg angles (..., 4))."""
    a = np.asarray(angles, dtype=float)
    roll, alpha, kappa = a[..., 0], a[..., 1], a[..., 2]
    x = thigh * np.sin(alpha) + shank * np.sin(alpha - kappa)
    h = thigh * np.cos(alpha) + shank * np.cos(alpha - kappa)
    return np.stack([x, h * np.sin(roll), -h * np.cos(roll)], axis=-1)


def leg_to_joints(leg: np.ndarray, side: str, lean: float = 0.0) -> dict[str, np.ndarray]:
    """Leg angles (..., 4) of :func:`leg_ik` -> joint-space angles of that side's 5 leg joints.

    lean [rad]: torso pitched forward by this much (added to the hip pitch only: the IK works in the
    level frame, so the foot stays flat)."""
    s = PITCH_SIGN[side]
    roll, alpha, kappa, foot = (leg[..., i] for i in range(4))
    return {f"{side}_hip_roll": roll, f"{side}_hip_pitch": -s * (alpha + lean), f"{side}_knee": s * kappa,
            f"{side}_ankle_pitch": s * foot, f"{side}_ankle_roll": -roll}


# ----------------------------------------------------------------------------------- pattern
@dataclass(frozen=True)
class GaitParams:
    """Stepping pattern (lengths [m], angles [rad], times [s]; fractions of a gait cycle).

    Defaults: the OP3 figures of CONTROL-NOTES (period 0.6 s, double support 0.1-0.2, lift 40-60 mm,
    sway 20 mm), with double support, lift, sway, sway lead and foot offset refined by the same
    search as :class:`FeedbackGains` (kept inside those ranges)."""

    period: float = 0.6  # one cycle: a left and a right step
    double_support: float = 0.10  # fraction of each step with both feet down
    step_length: float = 0.05  # foot travel relative to the hip per stance [m]
    foot_lift: float = 0.04  # swing foot lift [m]
    sway: float = 0.021  # lateral amplitude of the feet relative to the hips [m]
    sway_lead: float = 0.012  # sway phase lead [cycles]
    hip_height: float = 0.1857  # ankle below the hip roll/pitch point in stance [m] (bent knees)
    foot_x: float = 0.00585  # ankle ahead of the hip in stance [m]
    foot_y: float = 0.005  # extra outward foot offset [m]
    lean: float = 0.0  # torso pitched forward [rad]
    arm_swing: float = 0.2  # shoulder pitch amplitude [rad]
    shoulder_roll: float = 0.2  # arms abducted [rad]
    elbow: float = 0.4  # elbow flexion [rad]

    def with_values(self, **kw) -> "GaitParams":
        return replace(self, **kw)


def _smooth(u):
    """0 -> 1 with zero slope at both ends (array)."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(u, 0.0, 1.0))


class StepPattern:
    """The biped's own stepping pattern: ``pattern(phase)`` -> targets (..., 20) [rad].

    The left foot swings in phase (ds/4, 1/2 - ds/4), the right half a cycle later (ds = the
    double-support fraction of a step); the stance foot moves back linearly by ``step_length``, the
    swing foot forward on a smooth curve and up by ``foot_lift sin^2``-like bump; the feet move
    ``+ sway sin(2 pi (phase + lead))`` sideways relative to the hips (the torso towards the stance
    foot). Ankle positions go through :func:`leg_ik`. Arms counter-swing: shoulder pitch
    ``arm_swing sin(2 pi (phase - 1/4))`` on both (mirrored axes), each arm back at its leg's strike.
    """

    def __init__(self, params: GaitParams = GaitParams()):
        self.params = params
        p = params
        self.swing0 = p.double_support * 0.25
        self.swing1 = 0.5 - p.double_support * 0.25
        if not 0.0 <= p.double_support < 1.0:
            raise BipedError(f"double_support {p.double_support} must be in [0, 1)")
        base = np.zeros(len(JOINTS))
        base[J["l_shoulder_roll"]], base[J["r_shoulder_roll"]] = p.shoulder_roll, -p.shoulder_roll
        base[J["l_elbow"]], base[J["r_elbow"]] = p.elbow, -p.elbow
        self.base = base
        self.leg_cols = {s: np.array([J[f"{s}_hip_roll"], J[f"{s}_hip_pitch"], J[f"{s}_knee"],
                                      J[f"{s}_ankle_pitch"], J[f"{s}_ankle_roll"]]) for s in SIDES}
        self.stance = self(np.zeros(()), amplitude=0.0)

    def stride(self, phase: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Per side: the normalised stride profile in [-1, 1] (arrays like ``phase``; +1 = front:
        down at +1, back linearly to -1 over the stance, forward smoothly while swinging) and the
        swing progress (0..1 while the foot is up, else outside (0, 1))."""
        ph = np.mod(np.asarray(phase, dtype=float), 1.0)
        sw = self.swing1 - self.swing0
        prof, prog = {}, {}
        for k, side in enumerate(SIDES):
            local = np.mod(ph - 0.5 * k, 1.0)  # this foot's phase: swing in (swing0, swing1)
            u = (local - self.swing0) / sw
            swinging = (u > 0.0) & (u < 1.0)
            v = np.mod(local - self.swing1, 1.0) / (1.0 - sw)  # stance progress 0..1
            prof[side] = np.where(swinging, 2.0 * _smooth(u) - 1.0, 1.0 - 2.0 * v)
            prog[side] = u
        return prof, prog

    def feet(self, phase: np.ndarray, amplitude: float = 1.0) -> dict[str, np.ndarray]:
        """Ankle targets (..., 3) [m] per side, relative to each hip roll/pitch point, level frame."""
        p = self.params
        ph = np.mod(np.asarray(phase, dtype=float), 1.0)
        sway = amplitude * p.sway * np.sin(TWO_PI * (ph + p.sway_lead))
        out = {}
        prof, prog = self.stride(ph)
        for side in SIDES:
            u = prog[side]
            swinging = (u > 0.0) & (u < 1.0)
            x = amplitude * p.step_length * 0.5 * prof[side] + p.foot_x
            lift = amplitude * p.foot_lift * np.where(swinging, 0.5 - 0.5 * np.cos(TWO_PI * np.clip(u, 0, 1)), 0.0)
            outward = p.foot_y if side == "l" else -p.foot_y
            y = sway + outward
            z = -p.hip_height + lift
            out[side] = np.stack(np.broadcast_arrays(x, y, z), axis=-1)
        return out

    def __call__(self, phase, amplitude: float = 1.0) -> np.ndarray:
        p = self.params
        ph = np.asarray(phase, dtype=float)
        q = np.broadcast_to(self.base, ph.shape + (len(JOINTS),)).copy()
        for side, pos in self.feet(ph, amplitude).items():
            angles = leg_to_joints(leg_ik(pos), side, p.lean)
            for name in ("hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll"):
                q[..., J[f"{side}_{name}"]] = angles[f"{side}_{name}"]
        # each arm furthest back when its own leg is furthest forward (the end of that leg's swing)
        swing = amplitude * p.arm_swing * np.sin(TWO_PI * (ph - 0.25))
        q[..., J["l_shoulder_pitch"]] = swing
        q[..., J["r_shoulder_pitch"]] = swing
        return q


def time_provider(reference: Reference, period: float = GaitParams.period) -> Callable[[float], np.ndarray]:
    """A phase reference as a provider ``t [s] -> targets (20,) [rad]`` (the hardware control loop's
    target-provider interface; open loop, no feedback): ``reference((t / period) mod 1)``."""
    if period <= 0:
        raise BipedError(f"gait period {period} s must be positive")

    def provider(t: float) -> np.ndarray:
        return np.asarray(reference(np.asarray((t / period) % 1.0)), dtype=float)

    provider.joint_names = JOINTS  # type: ignore[attr-defined]
    return provider


# ---------------------------------------------------------------------------------- feedback
@dataclass(frozen=True)
class FeedbackGains:
    """Gyro (and tilt) feedback onto the joint targets, in leg space [rad per rad/s, rad per rad].

    Signs are the corrective direction (positive gain = oppose the measured motion): roll rate ->
    hip and ankle roll of both legs; pitch rate -> knee flexion and ankle pitch (forward-positive)
    of both legs. :data:`OP3_GYRO_GAINS` are the ROBOTIS values (offset = 0.05 x gain x rate: hip
    roll 0.05 x 0.5, ankle roll 0.05 x 1.0, knee 0.05 x 0.3, ankle pitch 0.05 x 0.9); with them and
    the first pattern (double support 0.15, lift 0.05 m, sway 0.02 m) it walked 30 s (5.0 m) but
    withstood only 0.2 N s backward pushes. The defaults come from a hill-climbing search started
    there (score: the smallest push impulse survived over four directions, then their sum and the
    distance); it switched on the tilt terms and drove the knee term to about zero. With these
    defaults the tilt terms alone keep it walking, the gyro terms alone do not (OP3 gains: falls
    after 2.4 s), none at all or the gyro terms' signs flipped: falls within 2 s.
    """

    hip_roll: float = 0.124
    ankle_roll: float = 0.086
    knee: float = 0.002
    ankle_pitch: float = 0.144
    tilt_hip_pitch: float = -0.283  # torso pitch angle -> hip pitch [rad/rad]
    tilt_ankle_pitch: float = 0.342  # torso pitch angle -> ankle pitch
    tilt_hip_roll: float = 0.099  # torso roll angle -> hip roll
    tilt_ankle_roll: float = -0.341  # torso roll angle -> ankle roll
    heading: float = 0.5  # heading error -> hip yaw stride amplitude [rad/rad] (steering)
    heading_max: float = 0.1  # [rad] clamp of that amplitude

    def with_values(self, **kw) -> "FeedbackGains":
        return replace(self, **kw)


#: The ROBOTIS OP3 walking module's gyro gains in this parameterisation (no tilt terms).
OP3_GYRO_GAINS = FeedbackGains(hip_roll=0.025, ankle_roll=0.05, knee=0.015, ankle_pitch=0.045, tilt_hip_pitch=0.0,
                               tilt_ankle_pitch=0.0, tilt_hip_roll=0.0, tilt_ankle_roll=0.0)


def gyro_matrix(g: FeedbackGains) -> np.ndarray:
    """(20, 3) matrix: joint offsets [rad] = M @ (torso angular velocity [rad/s] in the torso frame).

    Roll rate w_x > 0 tips the torso to its right: increasing hip and ankle roll (axes +x, the foot
    on the floor) turns the torso back about -x. Pitch rate w_y > 0 pitches it forward: lowering the
    forward-positive ankle pitch (toes down, pressing the toes) and flexing the knee turns it back.
    """
    M = np.zeros((len(JOINTS), 3))
    for side in SIDES:
        s = PITCH_SIGN[side]
        M[J[f"{side}_hip_roll"], 0] = g.hip_roll
        M[J[f"{side}_ankle_roll"], 0] = g.ankle_roll
        M[J[f"{side}_knee"], 1] = s * g.knee
        M[J[f"{side}_ankle_pitch"], 1] = -s * g.ankle_pitch
    return M


def tilt_matrix(g: FeedbackGains) -> np.ndarray:
    """(20, 2) matrix: joint offsets [rad] = M @ (torso roll, pitch) [rad] (pitch > 0: leaning forward)."""
    M = np.zeros((len(JOINTS), 2))
    for side in SIDES:
        s = PITCH_SIGN[side]
        M[J[f"{side}_hip_roll"], 0] = g.tilt_hip_roll
        M[J[f"{side}_ankle_roll"], 0] = g.tilt_ankle_roll
        # leaning forward: swing the thighs forward relative to the torso (hip pitch forward = -s)
        M[J[f"{side}_hip_pitch"], 1] = -s * g.tilt_hip_pitch
        M[J[f"{side}_ankle_pitch"], 1] = -s * g.tilt_ankle_pitch
    return M


def torso_roll_pitch(quat_wxyz: np.ndarray) -> tuple[float, float]:
    """Torso roll (about x, > 0: tipping to the right) and pitch (about y, > 0: leaning forward) [rad]."""
    w, x, y, z = quat_wxyz
    # body z axis in the world
    zx = 2 * (x * z + w * y)
    zy = 2 * (y * z - w * x)
    zz = 1 - 2 * (x * x + y * y)
    return float(math.atan2(-zy, zz)), float(math.atan2(zx, zz))


class BalanceFeedback:
    """The walker's sensor feedback on the joint targets -- one implementation for the MuJoCo walk
    (:class:`BipedWalker`) and the deploy loop on the servo bus (``synergait.hardware.targets``, fed
    from the OP3 sub-controller's IMU).

    ``feedback(q, phase, gyro, quat, heading_d, ramp)``: targets (20,) [rad] ``q`` (the reference
    faded in from the stance), the gait phase [cycles], torso angular velocity [rad/s] (3,) in the
    torso frame, torso orientation w x y z (4,), the desired heading [rad] and the fade-in ramp 0..1
    -> ``q + G @ gyro + Gt @ (roll, pitch) + ramp * u * stride(phase)`` on the hip yaws, clipped to
    ``(lo, hi)`` (20,) each.
    """

    def __init__(self, gains: FeedbackGains, params: GaitParams, lo: np.ndarray, hi: np.ndarray):
        self.gains = gains
        self.G = gyro_matrix(gains)  # (20, 3)
        self.Gt = tilt_matrix(gains)  # (20, 2)
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self._stride = StepPattern(params).stride
        self._yaw = np.array([J["l_hip_yaw"], J["r_hip_yaw"]])

    def __call__(self, q: np.ndarray, phase: float, gyro: np.ndarray, quat: np.ndarray, heading_d: float,
                 ramp: float) -> np.ndarray:
        q = np.asarray(q, dtype=float) + self.G @ np.asarray(gyro, dtype=float)
        if self.Gt.any():
            q = q + self.Gt @ np.array(torso_roll_pitch(quat))
        if self.gains.heading:
            # each stance foot turns from +u to -u under the torso: the torso yaws by +2u per step
            u = float(np.clip(-self.gains.heading * wrap(quat_heading(quat) - heading_d),
                              -self.gains.heading_max, self.gains.heading_max))
            prof, _ = self._stride(np.asarray(phase))
            q[self._yaw] += ramp * u * np.array([prof["l"], prof["r"]])
        return np.clip(q, self.lo, self.hi)


def quat_heading(quat_wxyz: np.ndarray) -> float:
    """Torso heading [rad]: yaw of the torso's x axis in the world, from a w x y z quaternion."""
    w, x, y, z = quat_wxyz
    return float(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def fade_in(t: float, ramp_s: float) -> float:
    """The gait's fade-in 0..1 at time ``t`` [s] (smoothstep over ``ramp_s``; 1 when ``ramp_s`` is 0)."""
    return smoothstep(t / ramp_s) if ramp_s > 0 else 1.0


# ------------------------------------------------------------------------------------ walker
@dataclass(frozen=True)
class BipedConfig:
    timestep: float = 0.002  # physics step [s]
    control_period: float = 0.008  # [s], the OP3's 8 ms cycle; an integer multiple of timestep
    ramp_s: float = 1.2  # gait faded in from the stance over this time [s]
    fall_up_z: float = 0.85  # torso up-vector z below this: fallen
    fall_height: float = 0.21  # torso origin below this [m]: fallen
    contact_force_N: float = 3.0  # touch sensor above this: foot in contact
    gyro_noise: float = 0.01  # gyro noise std [rad/s] (seeded)
    init_noise: float = 0.01  # initial joint angle perturbation std [rad] (seeded)


class Push(NamedTuple):
    """A test disturbance (not control): force [N] (world frame) on the torso's centre of mass from
    ``start_s`` for ``duration_s``; impulse = force x duration [N s]."""

    start_s: float
    force: tuple[float, float, float]
    duration_s: float = 0.1


class BipedRollout(NamedTuple):
    """Arrays sampled every control tick."""

    time: np.ndarray  # (T,) [s]
    torso: np.ndarray  # (T, 3) [m] torso origin
    up_z: np.ndarray  # (T,) torso up-vector z
    qpos: np.ndarray  # (T, 20) [rad] joint angles
    target: np.ndarray  # (T, 20) [rad] servo targets written
    touch: np.ndarray  # (T, 2) [N] left, right
    fell: bool
    fall_time: float  # [s], nan when standing
    metrics: dict


def _substeps(config: BipedConfig) -> int:
    return substeps_per_tick(config.control_period, config.timestep)


class BipedWalker:
    """The servo biped in MuJoCo, tracking ``reference(phase)`` with gyro feedback.

    reference: callable phase (...,) -> (..., 20) [rad]; default :class:`StepPattern` of ``params``.
        A reference with an ``advance(dt) -> phase`` method owns the clock (the synergy CPG,
        :class:`synergait.controllers.retarget.BipedCPGReference`): the walker calls it once per tick.
    stance: (20,) [rad] pose faded from (default: ``reference.stance`` or the reference at phase 0).
    period: gait period [s] (default ``params.period``).  seed: noise on the initial pose and gyro.
    """

    def __init__(self, reference: Reference | None = None, params: GaitParams = GaitParams(),
                 gains: FeedbackGains = FeedbackGains(), config: BipedConfig = BipedConfig(),
                 seed: int | None = 0, model_path: str | Path | None = None, period: float | None = None,
                 stance: np.ndarray | None = None):
        self.params = params
        self.reference = reference if reference is not None else StepPattern(params)
        self.gains = gains
        self.config = config
        self.nsub = _substeps(config)
        self.dt = config.control_period
        self.period = float(period if period is not None else params.period)
        if self.period <= 0:
            raise BipedError(f"gait period {self.period} s must be positive")
        self.model = load_model(model_path)
        self.model.opt.timestep = config.timestep
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.lo, self.hi = joint_limits(m)
        jids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINTS])
        self.qadr = m.jnt_qposadr[jids]
        self.vadr = m.jnt_dofadr[jids]
        acts = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in JOINTS])
        if np.any(acts < 0):
            raise BipedError(f"model has no actuator {JOINTS[int(np.argmin(acts))]!r}")
        self.act = acts
        self.torso = m.body("torso").id
        self._yaw = np.array([J["l_hip_yaw"], J["r_hip_yaw"]])

        def sensor(name):
            s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if s < 0:
                raise BipedError(f"model has no sensor {name!r}")
            return slice(int(m.sensor_adr[s]), int(m.sensor_adr[s] + m.sensor_dim[s]))

        self.s_gyro = sensor("imu_gyro")
        self.s_quat = sensor("imu_quat")
        self.s_touch = np.array([sensor("l_foot_touch").start, sensor("r_foot_touch").start])
        self.feedback = BalanceFeedback(gains, params, self.lo, self.hi)
        self.G, self.Gt = self.feedback.G, self.feedback.Gt
        st = getattr(self.reference, "stance", None) if stance is None else stance
        self.stance = np.asarray(st if st is not None else self.reference(np.zeros(())), dtype=float)
        self._advance = getattr(self.reference, "advance", None)
        self.heading_d = 0.0
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q0 = np.clip(self.stance + self.config.init_noise * self.rng.standard_normal(len(JOINTS)), self.lo, self.hi)
        d.qpos[self.qadr] = q0
        mujoco.mj_kinematics(m, d)
        # put the lower sole on the floor
        low = min(d.geom_xpos[m.geom(f"{s}_foot").id][2] - m.geom_size[m.geom(f"{s}_foot").id][2] for s in SIDES)
        d.qpos[2] -= low
        d.ctrl[self.act] = q0
        mujoco.mj_forward(m, d)
        self.heading_d = self.heading()
        self.t = 0.0
        self.ticks = 0
        self.phase = 0.0
        self.fell = False
        self.fall_time = float("nan")
        self.target = q0.copy()

    def up_z(self) -> float:
        return float(self.data.xmat[self.torso][8])

    def set_heading(self, yaw: float) -> None:
        """Desired torso heading [rad] (world yaw; the start heading after :meth:`reset`)."""
        self.heading_d = float(yaw)

    def heading(self) -> float:
        """Torso heading [rad] from the IMU quaternion: yaw of the torso's x axis in the world."""
        return quat_heading(self.data.sensordata[self.s_quat])

    def control(self) -> np.ndarray:
        """Targets (20,) [rad] for this tick (written to ``data.ctrl``)."""
        d, c = self.data, self.config
        ramp = fade_in(self.t, c.ramp_s)
        ref = np.asarray(self.reference(np.asarray(self.phase)), dtype=float)  # (20,)
        q = self.stance + ramp * (ref - self.stance)
        gyro = d.sensordata[self.s_gyro] + c.gyro_noise * self.rng.standard_normal(3)
        q = self.feedback(q, self.phase, gyro, d.sensordata[self.s_quat], self.heading_d, ramp)
        d.ctrl[self.act] = q
        self.target = q
        return q

    def step(self) -> np.ndarray:
        """One control tick: targets, physics substeps, phase. Returns the targets (20,) [rad]."""
        q = self.control()
        mujoco.mj_step(self.model, self.data, nstep=self.nsub)
        self.ticks += 1
        self.t = self.ticks * self.dt
        if self._advance is not None:  # a reference with its own clock (the synergy CPG)
            self.phase = float(self._advance(self.dt))
        else:
            self.phase = (self.phase + self.dt / self.period) % 1.0
        if not self.fell:
            if self.up_z() < self.config.fall_up_z or self.data.xpos[self.torso][2] < self.config.fall_height:
                self.fell = True
                self.fall_time = self.t
        return q

    def run(self, seconds: float, stop_on_fall: bool = True, push: Push | None = None) -> BipedRollout:
        """Roll out ``seconds`` of simulated time headless (optionally with a :class:`Push`)."""
        n = int(round(seconds / self.dt))
        d = self.data
        T = np.empty(n)
        torso = np.empty((n, 3))
        up = np.empty(n)
        qp = np.empty((n, len(JOINTS)))
        tg = np.empty((n, len(JOINTS)))
        touch = np.empty((n, 2))
        start = d.xpos[self.torso].copy()
        feet = [self.model.geom(f"{s}_foot").id for s in SIDES]
        prev_feet = d.geom_xpos[feet, :2].copy()
        slip_sum, slip_n = 0.0, 0
        sat_n, tau_max = 0, 0.0
        limit = self.model.actuator_forcerange[self.act, 1]  # (20,)
        wall0 = time.perf_counter()
        k = 0
        for k in range(n):
            if push is not None:
                on = push.start_s <= self.t < push.start_s + push.duration_s - 1e-9
                d.xfrc_applied[self.torso, :3] = push.force if on else 0.0
            tg[k] = self.step()
            T[k] = self.t
            torso[k] = d.xpos[self.torso]
            up[k] = self.up_z()
            qp[k] = d.qpos[self.qadr]
            touch[k] = d.sensordata[self.s_touch]
            cur = d.geom_xpos[feet, :2]
            if not self.fell:
                v = np.linalg.norm(cur - prev_feet, axis=1) / self.dt
                on = touch[k] > self.config.contact_force_N
                slip_sum += float(v[on].sum())
                slip_n += int(on.sum())
            prev_feet = cur.copy()
            tau = np.abs(d.actuator_force[self.act])
            sat_n += int(np.count_nonzero(tau >= 0.99 * limit))
            tau_max = max(tau_max, float(tau.max()))
            if stop_on_fall and self.fell:
                break
        k += 1
        wall = time.perf_counter() - wall0
        d.xfrc_applied[self.torso] = 0.0
        T, torso, up, qp, tg, touch = T[:k], torso[:k], up[:k], qp[:k], tg[:k], touch[:k]
        sim_t = float(T[-1]) if k else 0.0
        delta = torso[-1, :2] - start[:2] if k else np.zeros(2)
        # heading from the torso's x axis
        xm = d.xmat[self.torso].reshape(3, 3)
        metrics = {
            "seconds": sim_t,
            "fell": bool(self.fell),
            "fall_time_s": None if not self.fell else float(self.fall_time),
            "distance_m": float(np.linalg.norm(delta)),
            "forward_m": float(delta[0]),
            "lateral_m": float(delta[1]),
            "mean_speed_mps": float(np.linalg.norm(delta) / max(sim_t, 1e-9)),
            "heading_rad": float(math.atan2(xm[1, 0], xm[0, 0])),
            "min_up_z": float(up.min()) if k else float("nan"),
            "min_torso_height_m": float(torso[:, 2].min()) if k else float("nan"),
            "tracking_rmse_rad": float(np.sqrt(np.mean((qp - tg) ** 2))) if k else float("nan"),
            "foot_slip_mps": float(slip_sum / max(slip_n, 1)),
            "torque_saturated_fraction": float(sat_n / max(k * len(JOINTS), 1)),
            "max_torque_nm": tau_max,
            "period_s": self.period,
            "physics_step_s": self.config.timestep,
            "control_period_s": self.dt,
            "realtime_factor": float(sim_t / max(wall, 1e-9)),
        }
        return BipedRollout(T, torso, up, qp, tg, touch, bool(self.fell), float(self.fall_time), metrics)
