"""Target providers for the control loop: callables ``t [s] -> joint angles`` (dict name -> rad, or an
array (n_joints,) in the robot config's joint order).

* :class:`ClosedLoopCPGGait` -- the humanoid synergy CPG retargeted to the biped
  (:class:`synergait.controllers.retarget.BipedCPGReference`, the reference the MuJoCo walker runs in
  ``controllers/biped.py``), stepped once per control cycle, with the walker's own gyro / tilt
  feedback and heading steering (:class:`synergait.controllers.biped.BalanceFeedback`) fed from the
  IMU the loop bulk-reads from the OP3 sub-controller each cycle: ``synergait deploy --gait cpg``
  (the default).
* :func:`synergy_cpg_gait` -- the same CPG open loop (no IMU): ``--gait cpg-open``.
* :func:`op3_stepping_gait` -- a smooth sinusoidal stepping pattern in the OP3 style (period 600 ms,
  bent-knee stance, alternating foot lift that keeps the foot parallel to the ground, lateral sway
  on hip and ankle roll, counter-swinging arms): ``--gait stepping``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping, Union

import numpy as np

from synergait.angles import TWO_PI
from synergait.hardware.errors import DeployError
from synergait.hardware.robot_config import RobotConfig

Targets = Union[Mapping[str, float], np.ndarray]
TargetProvider = Callable[[float], Targets]

#: OP3 bent-knee stance [rad] (mujoco_menagerie keyframe; left / right mirrored).
OP3_STANCE = MappingProxyType({
    "l_hip_pitch": -0.597, "r_hip_pitch": 0.597,
    "l_knee": 1.131, "r_knee": -1.131,
    "l_ankle_pitch": 0.534, "r_ankle_pitch": -0.534,
})


@dataclass(frozen=True)
class SteppingGait:
    """Parameters of :func:`op3_stepping_gait` (angles [rad], times [s])."""

    period: float = 0.6
    knee_lift: float = 0.30  # extra knee flexion at the top of a step
    sway: float = 0.05  # hip / ankle roll amplitude
    arm_swing: float = 0.20  # shoulder pitch amplitude


def op3_stepping_gait(config: RobotConfig, params: SteppingGait = SteppingGait()) -> TargetProvider:
    """A provider of the stepping pattern for the joints of ``config`` (array in joint order).

    Lift of the left leg ``(max(0, sin phi))^2`` and of the right leg ``(max(0, -sin phi))^2`` (C1,
    one leg at a time); a lift ``a`` flexes the knee by ``a``, the hip by ``a/2`` and the ankle by
    ``a/2`` so the sole stays parallel (hip - knee + ankle sums stay as in the stance).
    """
    names = config.names
    n = len(names)
    idx = {name: i for i, name in enumerate(names)}
    stance = np.zeros(n)
    for name, value in OP3_STANCE.items():
        if name in idx:
            stance[idx[name]] = value
    # per-joint gains of the three signals (lift_l, lift_r, sin phi); shape (n, 3)
    gains = np.zeros((n, 3))
    a = params.knee_lift

    def put(name, col, value):
        if name in idx:
            gains[idx[name], col] = value

    put("l_knee", 0, a)
    put("l_hip_pitch", 0, -a / 2)
    put("l_ankle_pitch", 0, a / 2)
    put("r_knee", 1, -a)
    put("r_hip_pitch", 1, a / 2)
    put("r_ankle_pitch", 1, -a / 2)
    for side in ("l", "r"):
        put(f"{side}_hip_roll", 2, params.sway)
        put(f"{side}_ankle_roll", 2, -params.sway)
    put("l_shoulder_pitch", 2, params.arm_swing)
    put("r_shoulder_pitch", 2, params.arm_swing)
    omega = TWO_PI / params.period

    def provider(t: float) -> np.ndarray:
        s = math.sin(omega * t)
        signals = np.array([max(0.0, s) ** 2, max(0.0, -s) ** 2, s])  # (3,)
        return stance + gains @ signals  # (n,)

    provider.joint_names = names  # type: ignore[attr-defined]
    return provider


def hold_pose(config: RobotConfig, pose: Mapping[str, float] | None = None) -> TargetProvider:
    """A constant pose (default: all joints 0 rad, clipped by the loop to the limits)."""
    q = config.vector(dict(pose or {}), default=np.zeros(len(config.joints)))
    return lambda t: q


def synergy_cpg_gait(config: RobotConfig, rate_hz: float = 100.0, *, reference=None) -> TargetProvider:
    """The retargeted synergy CPG as a provider (array in the joint order of ``config``).

    reference: a :class:`~synergait.controllers.retarget.BipedCPGReference` ticking every ``1 / rate_hz``
    seconds (default: ``pca_cpg_reference`` -- the PCA stand-in synergy model of the shipped walk with
    fitted primitive maps; about 2 s to build). ``provider(t)`` advances the CPG to tick
    ``round(t * rate_hz)`` (one tick per control cycle: the loop asks ``t = k / rate_hz``) and returns
    its retargeted targets; asking an earlier time than the last raises :class:`DeployError`.
    The provider is stateful: one per run.
    """
    from synergait.controllers.biped import JOINTS

    if rate_hz <= 0:
        raise DeployError(f"synergy CPG gait: rate {rate_hz} Hz must be positive")
    dt = 1.0 / rate_hz
    missing = [n for n in config.names if n not in JOINTS]
    if missing:
        raise DeployError(f"{config.source}: the synergy CPG gait drives the servo biped's joints; no retargeted "
                          f"target for joint(s) {', '.join(missing)}")
    if reference is None:
        from synergait.controllers.retarget import pca_cpg_reference

        reference = pca_cpg_reference(dt=dt)
    if abs(reference.dt - dt) > 1e-12:
        raise DeployError(f"synergy CPG gait: the CPG ticks every {reference.dt} s, the loop every {dt} s")
    order = np.array([JOINTS.index(n) for n in config.names])  # config order -> biped.JOINTS columns
    state = {"tick": 0, "phase": 0.0}

    def provider(t: float) -> np.ndarray:
        n = int(round(t * rate_hz))
        if n < state["tick"]:
            raise DeployError(f"synergy CPG gait: asked for t = {t:.4f} s after t = {state['tick'] * dt:.4f} s "
                              "(the CPG cannot run backwards)")
        while state["tick"] < n:
            state["phase"] = reference.advance(dt)
            state["tick"] += 1
        return np.asarray(reference(np.asarray(state["phase"])), dtype=float)[order]  # (n_joints,)

    provider.joint_names = config.names  # type: ignore[attr-defined]
    provider.reference = reference  # type: ignore[attr-defined]
    return provider


class ClosedLoopCPGGait:
    """The retargeted synergy CPG with the twin walk's balance feedback, as a control-loop provider that
    takes the IMU: ``provider(t, imu) -> (n_joints,)`` [rad] in the config's joint order.

    Per call (cycle ``k``, ``t = k / rate_hz``): the CPG advances to tick ``k``; ``q = stance +
    fade_in(t) (reference - stance)``; then :class:`~synergait.controllers.biped.BalanceFeedback` adds
    ``G @ gyro + Gt @ (roll, pitch)`` and the heading steering on the hip yaws -- exactly what
    :class:`~synergait.controllers.biped.BipedWalker` does in MuJoCo, with the gyro and orientation
    from the bus (:class:`~synergait.hardware.driver.ImuState`: the sub-controller's registers) instead
    of the simulator's sensors. The desired heading is the first reading's yaw. ``imu`` None (a bus
    without the sub-controller) raises :class:`DeployError`. Stateful: one per run.

    reference: a :class:`~synergait.controllers.retarget.BipedCPGReference` ticking every ``1 / rate_hz``
    (default: :func:`~synergait.controllers.retarget.synergy_cpg_reference`, the shipped synergy model,
    as ``play --robot servo_biped --physics``).
    """

    uses_imu = True

    def __init__(self, config: RobotConfig, rate_hz: float, *, reference=None, gains=None, params=None,
                 ramp_s: float | None = None):
        from synergait.controllers.biped import (
            JOINTS, BalanceFeedback, BipedConfig, FeedbackGains, GaitParams, fade_in, joint_limits, load_model,
        )

        if rate_hz <= 0:
            raise DeployError(f"closed-loop CPG gait: rate {rate_hz} Hz must be positive")
        missing = [n for n in config.names if n not in JOINTS]
        if missing:
            raise DeployError(f"{config.source}: the synergy CPG gait drives the servo biped's joints; no retargeted "
                              f"target for joint(s) {', '.join(missing)}")
        self.dt = 1.0 / rate_hz
        self.rate_hz = float(rate_hz)
        params = params or GaitParams()
        if reference is None:
            from synergait.controllers.retarget import synergy_cpg_reference

            reference = synergy_cpg_reference(params, self.dt)
        if abs(reference.dt - self.dt) > 1e-12:
            raise DeployError(f"closed-loop CPG gait: the CPG ticks every {reference.dt} s, the loop every {self.dt} s")
        self.reference = reference
        lo, hi = joint_limits(load_model())
        self.feedback = BalanceFeedback(gains or FeedbackGains(), params, lo, hi)
        self.ramp_s = BipedConfig.ramp_s if ramp_s is None else float(ramp_s)
        self._fade = fade_in
        self.stance = np.asarray(reference.stance, dtype=float)
        self.order = np.array([JOINTS.index(n) for n in config.names])  # config order -> JOINTS columns
        self.tick = 0
        self.phase = 0.0
        self.heading_d: float | None = None
        self.joint_names = config.names

    def __call__(self, t: float, imu=None) -> np.ndarray:
        if imu is None:
            raise DeployError("closed-loop CPG gait: no IMU reading (the robot config has no [subcontroller], or "
                              "the bus read did not include it); use --gait cpg-open for the open-loop CPG")
        n = int(round(t * self.rate_hz))
        if n < self.tick:
            raise DeployError(f"closed-loop CPG gait: asked for t = {t:.4f} s after t = {self.tick * self.dt:.4f} s "
                              "(the CPG cannot run backwards)")
        while self.tick < n:
            self.phase = float(self.reference.advance(self.dt))
            self.tick += 1
        quat = imu.quat
        if self.heading_d is None:
            from synergait.controllers.biped import quat_heading

            self.heading_d = quat_heading(quat)
        ramp = self._fade(t, self.ramp_s)
        ref = np.asarray(self.reference(np.asarray(self.phase)), dtype=float)
        q = self.stance + ramp * (ref - self.stance)
        q = self.feedback(q, self.phase, imu.gyro, quat, self.heading_d, ramp)
        return q[self.order]
