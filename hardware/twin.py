"""The MuJoCo twin behind the emulated servo bus: each emulated servo follows its joint in
``mjcf/servo_biped.xml`` (``synergait emulate --twin``).

:class:`ServoTwin` owns one ``MjModel`` / ``MjData`` and is the emulator's twin hook
(:data:`synergait.hardware.emulator.TwinFn`): ``twin(dt, goals, torque) -> {id: TwinReading}``.

Per call (in the emulator thread, under the emulator's lock and the twin's own lock):

1. goal positions [ticks] -> joint angles [rad] through the robot config (servo ID, direction, zero
   offset: :func:`synergait.hardware.conversions.ticks_to_rad`) -> the position actuators' ``ctrl``
   (held over the interval that just passed: the goals the servos had during it);
2. torque enable per servo: a servo with torque off has its actuator's gain set to zero (the
   joint keeps its damping, armature and friction: the gearbox);
3. physics advanced by ``dt`` in whole steps of the model's timestep (the remainder carried over):
   **lock-step with the bus clock** -- the emulator calls the hook with the time since the last
   call on *its* clock, every packet and every ``poll_s`` (10 ms) when idle. With the emulator's
   default clock (``time.monotonic``) that is real time; with an injected clock (tests) it is that
   clock, deterministic. A call covering more than ``max_catch_up_s`` steps only that much (the rest
   is counted as ``skipped_s``: the host process was stalled, not the robot);
4. present position [ticks], velocity [0.229 rpm LSB] and current [2.69 mA LSB] of every servo from
   the joint's ``qpos`` / ``qvel`` and the motor torque (below), through the config's direction.

Current (an approximation): the servo's motor torque is taken as the actuator's force plus the
joint's damping force (the damping stands for the motor's back-EMF, see ``mjcf/servo_gains.py``),
``I = tau_motor / K_t`` with one torque constant at the output shaft, ``K_t = stall torque / stall
current`` (XM430-W350 at 12 V: 4.1 N m / 2.3 A = 1.78 N m/A). It ignores the no-load current, the
gearbox efficiency and its dependence on direction, and the winding's inductance; 0 with torque off.

IMU: :meth:`ServoTwin.imu_reading` (the MJCF's ``imu_gyro``, ``imu_accel``, ``imu_quat`` on the torso
site) feeds the emulated OpenCR sub-controller's registers after every hook call.

Only the actuators, gravity and the contacts move the twin: nothing is welded, nothing is applied
to the free joint. Before the host first switches torque on, the robot is *held* in its start pose
(the keyframe ``stand``, soles on the floor; physics not stepped -- as a real robot on its stand
while the host boots); from the first torque-on it is free. Falls (torso up-vector z below
``fall_up_z`` or torso origin below ``fall_height``, as in ``controllers/biped.py``) and the walked
distance are tracked while any servo is torqued; :meth:`ServoTwin.report` returns them.

The twin has no thread of its own; :meth:`report` and :meth:`snapshot` may be called from any
thread while the emulator runs.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import mujoco
import numpy as np

from synergait.angles import TWO_PI
from synergait.hardware.emulator import TwinReading
from synergait.hardware.errors import HardwareError
from synergait.hardware.robot_config import RobotConfig



class TwinError(HardwareError):
    """The twin's model does not fit the robot config (the message names the joint / servo)."""


def torque_constant(model) -> float | None:
    """Output-shaft torque constant [N m / A] of a servo model (None: no current sensing): stall torque /
    stall current (XM430-W350 at 12 V: 4.1 N m / 2.3 A = 1.78 N m/A), ``ServoModel.torque_constant``."""
    return model.torque_constant


class ServoTwin:
    """The MuJoCo twin of a servo robot, as the emulator's twin hook.

    config: the robot config (joints matched to the model's joints and actuators by name).
    model_path: MJCF (default: the bundled ``servo_biped``).  keyframe: start pose (``stand``).
    """

    def __init__(self, config: RobotConfig, model_path: str | Path | None = None, *, keyframe: str | None = "stand",
                 fall_up_z: float = 0.85, fall_height: float = 0.21, max_catch_up_s: float = 0.5,
                 torso: str = "torso"):
        from synergait.paths import resolve_model

        self.config = config
        self.model = mujoco.MjModel.from_xml_path(str(resolve_model(model_path or "servo_biped")))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.fall_up_z, self.fall_height, self.max_catch_up_s = fall_up_z, fall_height, max_catch_up_s
        jids, aids = [], []
        for j in config.joints:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name)
            aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, j.name)
            if jid < 0 or aid < 0:
                raise TwinError(f"twin model {Path(str(model_path or 'servo_biped')).stem}: no "
                                f"{'joint' if jid < 0 else 'actuator'} {j.name!r} for "
                                f"{config.describe_servo(j.servo_id)}")
            if m.actuator_trnid[aid, 0] != jid or m.actuator_biastype[aid] != mujoco.mjtBias.mjBIAS_AFFINE:
                raise TwinError(f"twin actuator {j.name!r} ({config.describe_servo(j.servo_id)}) is not a position "
                                f"servo on joint {j.name!r}")
            jids.append(jid)
            aids.append(aid)
        self.ids = np.array(config.ids)  # (n,)
        self.index = {sid: k for k, sid in enumerate(config.ids)}
        self.act = np.array(aids)
        self.qadr = m.jnt_qposadr[jids]
        self.vadr = m.jnt_dofadr[jids]
        self.kp = m.actuator_gainprm[self.act, 0].copy()  # (n,) [N m / rad]
        self.damping = m.dof_damping[self.vadr].copy()  # (n,) [N m s / rad]
        self.base = np.array([j.model.center + j.zero_offset for j in config.joints], dtype=float)
        self.direction = np.array([j.direction for j in config.joints], dtype=float)
        self.per_rad = np.array([j.model.ticks_per_rev / TWO_PI for j in config.joints])
        self.vel_unit = np.array([j.model.velocity_unit_rpm * TWO_PI / 60.0 for j in config.joints])
        kt = [torque_constant(j.model) for j in config.joints]
        self.has_current = np.array([k is not None for k in kt])
        self.amp_unit = np.array([j.model.current_unit_a or 1.0 for j in config.joints])
        self.kt = np.array([k if k is not None else 1.0 for k in kt])
        self.torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, torso)
        if self.torso < 0:
            raise TwinError(f"twin model has no body {torso!r}")
        def sensor(name):
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if sid < 0:
                raise TwinError(f"twin model has no sensor {name!r} (the sub-controller's IMU reads it)")
            return slice(int(m.sensor_adr[sid]), int(m.sensor_adr[sid] + m.sensor_dim[sid]))

        self.s_gyro, self.s_acc, self.s_quat = sensor("imu_gyro"), sensor("imu_accel"), sensor("imu_quat")
        self._lock = threading.Lock()
        self._keyframe = keyframe
        self.reset()

    # -- state ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start pose, held, torque off everywhere."""
        m, d = self.model, self.data
        with self._lock:
            mujoco.mj_resetData(m, d)
            if self._keyframe is not None:
                key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, self._keyframe)
                if key < 0:
                    raise TwinError(f"twin model has no keyframe {self._keyframe!r}")
                mujoco.mj_resetDataKeyframe(m, d, key)
            mujoco.mj_kinematics(m, d)
            if m.njnt and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE:
                # the lowest geom of the robot (a sole) on the floor
                low = min(d.geom_xpos[g][2] - self._half_height(g) for g in range(m.ngeom) if m.geom_bodyid[g] != 0)
                d.qpos[2] -= low
            d.ctrl[self.act] = d.qpos[self.qadr]
            self.torque = np.zeros(len(self.ids), dtype=bool)
            self._set_gains()
            mujoco.mj_forward(m, d)
            self.held = True
            self._carry = 0.0
            self.steps = 0
            self.calls = 0
            self.skipped_s = 0.0
            self.compute_s = 0.0
            self.max_call_ms = 0.0
            self.start_xy = d.xpos[self.torso][:2].copy()
            self.fell = False
            self.fell_event = threading.Event()  # set at the first fall (wait on it instead of polling)
            self.fall_time: float | None = None
            self.driven_s = 0.0
            self.min_up_z = float(self.up_z())
            self.min_height = float(d.xpos[self.torso][2])
            self._last_driven: dict | None = None
            self._last_out: dict | None = None
            self.torque_on_at: float | None = None
            self.torque_off_at: float | None = None

    def _half_height(self, g: int) -> float:
        """Half the vertical extent of geom ``g`` (boxes and capsules, world frame)."""
        m, d = self.model, self.data
        t = m.geom_type[g]
        size = m.geom_size[g]
        R = d.geom_xmat[g].reshape(3, 3)
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            return float(np.abs(R[2]) @ size)
        if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            return float(abs(R[2, 2]) * size[1] + size[0])
        return float(size[0])

    def up_z(self) -> float:
        return float(self.data.xmat[self.torso][8])

    def joint_angles(self) -> np.ndarray:
        """(n,) [rad] in the config's joint order."""
        return self.data.qpos[self.qadr].copy()

    def present_ticks(self) -> dict[int, int]:
        """servo ID -> present position [ticks] of the current pose (the emulator's start pose)."""
        q = self.data.qpos[self.qadr]
        ticks = np.rint(self.base + self.direction * q * self.per_rad).astype(int)
        return {int(s): int(t) for s, t in zip(self.ids, ticks)}

    def start_pose(self) -> dict[str, float]:
        """joint name -> [rad] of the current pose (for ``emulator_for_config(pose=...)``)."""
        return {j.name: float(q) for j, q in zip(self.config.joints, self.data.qpos[self.qadr])}

    def _set_gains(self) -> None:
        on = self.torque.astype(float)
        self.model.actuator_gainprm[self.act, 0] = self.kp * on
        self.model.actuator_biasprm[self.act, 1] = -self.kp * on

    # -- the emulator hook ------------------------------------------------------------------------
    def __call__(self, dt: float, goals: dict[int, int], torque: dict[int, bool]) -> dict[int, TwinReading]:
        """The emulator's twin hook: apply goals / torque, advance ``dt`` [s], report every servo."""
        with self._lock:
            t0 = time.perf_counter()
            m, d = self.model, self.data
            self.calls += 1
            idx = [self.index[s] for s in goals if s in self.index]
            if idx:
                ticks = np.array([goals[s] for s in goals if s in self.index], dtype=float)
                k = np.array(idx)
                d.ctrl[self.act[k]] = self.direction[k] * (ticks - self.base[k]) / self.per_rad[k]
            new_torque = self.torque.copy()
            for s, on in torque.items():
                if s in self.index:
                    new_torque[self.index[s]] = bool(on)
            changed = not np.array_equal(new_torque, self.torque)
            stepped = False
            if changed:
                was_on = bool(self.torque.any())
                self.torque = new_torque
                self._set_gains()
                if self.held and self.torque.any():
                    self.held = False  # released from the stand: free from now on
                    self.start_xy = d.xpos[self.torso][:2].copy()
                    self.torque_on_at = float(d.time)
                if was_on and not self.torque.any():
                    self.torque_off_at = float(d.time)
            if not self.held and dt > 0:
                span = dt + self._carry
                if span > self.max_catch_up_s:
                    self.skipped_s += span - self.max_catch_up_s
                    span = self.max_catch_up_s
                n = int(math.floor(span / m.opt.timestep + 1e-9))
                stepped = n > 0
                self._carry = span - n * m.opt.timestep
                driven = bool(self.torque.any())
                for _ in range(n):  # one step at a time: the fall check sees every state
                    mujoco.mj_step(m, d)
                    if driven:
                        self._track(m.opt.timestep)
                if driven and n:
                    self._last_driven = self._pose_metrics()
                self.steps += n
            if stepped or changed or self._last_out is None:
                self._last_out = self._readings()
            out = self._last_out  # no physics step, no torque change: the same readings (the same object)
            ms = (time.perf_counter() - t0) * 1e3
            self.compute_s += ms * 1e-3
            self.max_call_ms = max(self.max_call_ms, ms)
        return out

    def _track(self, h: float) -> None:
        d = self.data
        self.driven_s += h
        up, z = self.up_z(), float(d.xpos[self.torso][2])
        self.min_up_z = min(self.min_up_z, up)
        self.min_height = min(self.min_height, z)
        if not self.fell and (up < self.fall_up_z or z < self.fall_height):
            self.fell = True
            self.fell_event.set()
            self.fall_time = float(d.time - (self.torque_on_at or 0.0))

    def _pose_metrics(self) -> dict:
        d = self.data
        xy = d.xpos[self.torso][:2] - self.start_xy
        xm = d.xmat[self.torso].reshape(3, 3)
        return {"forward_m": float(xy[0]), "lateral_m": float(xy[1]), "distance_m": float(np.hypot(*xy)),
                "heading_rad": float(math.atan2(xm[1, 0], xm[0, 0])), "up_z": self.up_z(),
                "torso_height_m": float(d.xpos[self.torso][2])}

    def _readings(self) -> dict[int, TwinReading]:
        d = self.data
        q = d.qpos[self.qadr]  # (n,)
        v = d.qvel[self.vadr]
        pos = self.base + self.direction * q * self.per_rad  # ticks, continuous
        vel = self.direction * v / self.vel_unit
        tau = d.actuator_force[self.act] - self.damping * v  # motor torque incl. the back-EMF share
        cur = np.where(self.torque & self.has_current, self.direction * tau / self.kt / self.amp_unit, 0.0)
        return {int(s): TwinReading(float(p), float(w), float(c) if h else None)
                for s, p, w, c, h in zip(self.ids, pos, vel, cur, self.has_current)}

    def imu_reading(self):
        """The torso IMU now (the emulated sub-controller's input): gyro [rad/s], specific force
        [m/s^2] in the IMU site's frame, orientation w x y z (sensors ``imu_gyro``, ``imu_accel``,
        ``imu_quat`` of the MJCF). Called by the emulator right after the hook, in its thread."""
        from synergait.hardware.emulator import ImuReading

        sd = self.data.sensordata
        return ImuReading(sd[self.s_gyro].copy(), sd[self.s_acc].copy(), sd[self.s_quat].copy())

    # -- figures ----------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The current state (thread-safe): sim time, held / torque, pose metrics, joint angles."""
        with self._lock:
            return {"sim_time_s": float(self.data.time), "held": self.held, "torque_on": int(self.torque.sum()),
                    **self._pose_metrics(), "joint_angles": self.joint_angles().round(4).tolist()}

    def report(self) -> dict:
        """Figures of the run so far (thread-safe), times on the twin's clock (0 = first torque-on).
        ``driven_s``: physics time with at least one servo torqued; ``walked``: the torso's
        displacement from its start, heading and height at the last such step (before a final
        torque-off lets the robot sink); ``fell``: a fall while driven (``fall_time_s`` after the
        first torque-on); ``final``: the pose now; ``realtime_factor``: simulated time / compute time
        of the hook; ``skipped_s``: bus time not simulated (calls beyond ``max_catch_up_s``)."""
        with self._lock:
            sim = float(self.data.time)
            walked = dict(self._last_driven) if self._last_driven is not None else None
            out = {
                "model": "servo_biped", "mode": "lock-step with the bus clock",
                "physics_step_s": float(self.model.opt.timestep), "sim_time_s": round(sim, 4),
                "steps": self.steps, "calls": self.calls, "skipped_s": round(self.skipped_s, 4),
                "held": self.held, "driven_s": round(self.driven_s, 4),
                "torque_on_at_s": None if self.torque_on_at is None else round(self.torque_on_at, 4),
                "torque_off_at_s": None if self.torque_off_at is None else round(self.torque_off_at, 4),
                "fell": self.fell, "fall_time_s": None if self.fall_time is None else round(self.fall_time, 4),
                "stayed_up": bool(self.driven_s > 0 and not self.fell),
                "min_up_z": round(self.min_up_z, 4), "min_torso_height_m": round(self.min_height, 4),
                "walked": None if walked is None else {k: round(v, 4) for k, v in walked.items()},
                "final": {k: round(v, 4) for k, v in self._pose_metrics().items()},
                "compute_s": round(self.compute_s, 4), "max_call_ms": round(self.max_call_ms, 3),
                "realtime_factor": round(sim / self.compute_s, 2) if self.compute_s > 0 else None,
            }
        return out


def twin_emulator(config: RobotConfig, *, model_path: str | Path | None = None, **emulator_kw):
    """An emulator of ``config`` whose servos follow a fresh :class:`ServoTwin`, starting in the twin's
    start pose. Returns ``(emulator, twin)``; ``emulator_kw`` go to ``emulator_for_config``."""
    from synergait.hardware.emulator import emulator_for_config

    twin = ServoTwin(config, model_path)
    emu = emulator_for_config(config, twin=twin, pose=twin.start_pose(), **emulator_kw)
    return emu, twin
