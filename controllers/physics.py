"""The physics walker: a gait reference tracked by position servos, with SIMBICON / Coros-style
balance feedback, on MuJoCo humanoids; and a headless rollout API (:meth:`PhysicsWalker.run`,
:func:`rollout`).

Per control tick (an integer number of physics steps, checked), for each character:

1. Gait phase: advanced by ``dt / period``; at touch-down of the swing foot (its touch sensor,
   after a minimum fraction of the step) the stance leg switches and the phase is reset to the
   reference's strike phase of that foot, so the pattern follows the body (held at the end of a
   step until the foot lands).
2. Reference targets ``q_ref(phase)`` to every servo.
3. Swing foot placement in the heading frame. ``ip_placement = 1`` (the shipped gains): a foot
   target relative to the COM from the inverted-pendulum rule ``k v sqrt(h/g + v^2/(4g^2))``
   (sagittal and lateral, plus step width), reached along a smooth path from lift-off, with the
   swing hip's pitch/roll from a rigid rotation of the leg about the hip; ``ip_placement = 0``:
   SIMBICON's ``theta_ref + c_d d + c_v v`` on the swing hip, corrected for the pelvis tilt.
   The new swing leg blends in from its touch-down pose; the swing foot is levelled for landing.
4. Pelvis attitude PD in the world frame; the stance hip supplies it through its torque motor:
   ``tau_stance = -tau_torso - tau_swing - tau_chest`` (the stance hip servo's stiffness is off).
5. Gravity compensation on all hinges but the stance leg's; a virtual force on the COM (speed,
   lateral position, a share of the weight) mapped through the stance leg's Jacobian transpose.

Command layer (outer loops, ``WalkerConfig`` ``travel_*`` / ``turn_blend_travel`` / ``speed_loop_*``): under
a heading command the body's direction of travel (its COM displacement over a gait-cycle window) is fed
back: a PI turns the heading frame the balance tick walks in off the rate-limited heading
(:meth:`Steering.track`), and the same error joins the live CPG's turn blend. Under a speed command a PI
on the travel speed corrects the desired speed sent to the cadence and the balance feedback
(:attr:`PhysicsWalker.speed_des`). Without commands (a plain play, the morph bench) neither acts.

Only actuators, gravity and contacts move the characters: nothing is applied to the free joint
(the push benchmark's disturbance is the one external force, applied by the benchmark).

Many characters (``synergait crowd SCENARIO --physics``, :mod:`synergait.controllers.crowd_physics`):
each character may start at its own gait phase (``phase0``) and steers on its own heading and
speed commands (:meth:`PhysicsWalker.set_command` with (n,) arrays). With the live synergy CPG
(:class:`~synergait.controllers.cpg_reference.CPGReference`) whose styles include the turn styles
``WalkerConfig.cpg_turn_styles``, each character's style weights blend its straight style
(:meth:`PhysicsWalker.set_straight_style`, default the reference's style) with the left or right
turn style by its own heading error, and its heading turns at the blend's yaw rate (the turn
clips' ``cycle_yaw_delta / duration``). ``WalkerConfig.cpg_style_blend`` says how the weights act:
``"hinges"`` (default) -- the CPG keeps walking its own style and each other style's limit cycle
(synthesized by the same CPG, shifted onto its foot strikes by
``CPGReference.style_phase_shift``) is blended in hinge space
on top of the live targets; ``"parameters"`` -- the SynergyCPG's own morph (eq. 5.4,
``set_style_weights``, sent only when the weights change). With the shipped model the parameter
morph at intermediate weights (about 0.2 .. 0.75) makes the walker fall (its styles' delays differ
by up to +-3 rad), the hinge blend walks at every weight.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import mujoco
import numpy as np

from synergait.controllers import balance
from synergait.controllers.balance import BalanceGains
from synergait.controllers.reference import GaitReference, capabilities
from synergait.controllers.standing import STANDING, STOPPING, WALKING, Standing, StandingGains, stand_pose
from synergait.controllers.steering import Steering
from synergait.mjcf import gains as gain_table
from synergait.mjcf.scene import Pose, build_scene, character_indices
from . import tick_kernel as tk
from .errors import ControllerError, check_config_numbers
from .timing import ControlPeriodError, substeps_per_tick  # noqa: F401  (re-exported: the walker's errors)

SIDES = ("left", "right")
GRAVITY = balance.GRAVITY


class WalkerConfigError(ControllerError, ValueError):
    """A WalkerConfig field that cannot be used (not finite, or negative where it must not be)."""


class WalkerCommandError(ControllerError, ValueError):
    """A heading or speed command the walker cannot take (not finite, negative speed, wrong shape)."""


@dataclass(frozen=True)
class WalkerConfig:
    timestep: float = 0.0005  # physics step [s]
    control_period: float = 0.01  # [s], an integer multiple of timestep
    contact_force_N: float = 20.0  # touch-sensor threshold for "in contact"
    min_step_fraction: float = 0.5  # touch-down counts after this fraction of a step
    max_step_fraction: float = 1.15  # phase held here while waiting for touch-down
    fall_height: float = 0.6  # pelvis below this [m]: fallen
    max_turn_rate: float = 0.5  # heading rate for references without turn clips [rad/s]
    turn_blend_rad: float = 0.35  # heading error at which a turn clip is fully blended in [rad]
    # live CPG references: the (left, right) turn styles blended in by the heading error (used when
    # both are among the reference's styles; () turns at max_turn_rate without a style morph)
    cpg_turn_styles: tuple = ("turn_left0", "turn_right1")
    # largest weight of a CPG turn style: full weight of turn_right1 (0.75 rad/s, its strikes 0.06 cycle
    # off walk's after alignment) made the walker fall in bench steer's turns; 0.6 walked all 60 s
    cpg_turn_blend_max: float = 0.6
    style_weight_step: float = 0.02  # CPG style weights are quantised to this step (fewer morph updates)
    # how a live CPG's style weights act: "parameters" -- the SynergyCPG's morph of means, weights
    # and delays (eq. 5.4, set_style_weights); "hinges" -- the CPG keeps its own style and each other
    # style's limit cycle (synthesized by the same CPG) is blended in hinge space, shifted by the
    # CPG's ``style_phase_shift`` (the same alignment as the parameter morph's)
    cpg_style_blend: str = "hinges"
    # start root velocity: 1 the reference's at the start phase (with its sway), 0 the gait's mean
    start_velocity_blend: float = 1.0
    # [1/s]: the walking heading follows the pelvis's yaw at this rate, on top of the style's own turn and
    # the steering: a turning style's body turns by its own dynamics (the stance foot's friction limits
    # the pelvis yaw torque), and a heading frame that runs ahead or behind it misplaces the feet
    # (turn_left0 / turn_left1 fell at 14 / 11 s with 0; with 2 both walk 60 s)
    heading_follow: float = 2.0
    heading_follow_commanded: float = 0.0  # the same under a heading command
    # travel-direction feedback under a heading command (controllers/steering.py, Steering.track): the
    # body walks off its heading frame (a lag in turns, a drift the lateral correction below leaves), so the
    # frame is turned by a PI on (rate-limited heading - COM travel direction over a gait cycle)
    # (bench steer with the session-5 gains: heading_rmse_deg 25.3 -> about 8-10; with the lateral correction,
    # kp 0.5 / ki 0.1 / turn_blend_travel 0.5: 5.9 mean over init-noise seeds 0-3, against 10.4 with kp 0 /
    # ki 0.2 / 1.0 and no lateral correction; kp 0.7 or ki 0.15: 6.4-7.8)
    outer_every: int = 5  # the outer loops (travel, speed) update every this many control ticks (their numpy work)
    travel_kp: float = 0.5  # [rad/rad]
    travel_ki: float = 0.1  # [1/s]
    # [rad] largest turn of the frame off the heading (0.7 saturated at 0.7x speed with the stride:
    # bench steer's body walks 25-40 deg off its frame at 0.7x-1.0x)
    travel_max: float = 1.0
    travel_min_speed: float = 0.2  # [m/s] slower than this over the cycle: no direction (the error holds at 0)
    # [rad] the travel error is clipped to +-this: a stumble swings the direction of travel by 90 deg and more,
    # and a frame turned after it spun the body (two walkers turned +-60 deg on the four-style CPG: 4 of 8
    # fell 3-5 s after the turn without the clip, 1 of 8 with 0.35; 0.6: 4 of 8; bench steer 5.8 deg mean
    # over init-noise seeds 0-3 with 0.35, 6.2 without)
    travel_err_max: float = 0.35
    # the direction window [nominal gait cycles]: half a cycle reacts faster (bench steer's start); the
    # speed window: a whole cycle (no sway in the speed)
    travel_window_cycles: float = 0.5
    speed_window_cycles: float = 1.0
    # live CPG turn blend: its heading error also counts this x the travel error, so the turn styles keep
    # turning a body that lags its heading and turn it back when it overshoots (0: bench steer 10.0 deg)
    turn_blend_travel: float = 0.5
    # [s] the commanded heading's rate builds up with this first-order lag (the body's turn under a turn
    # style's blend starts about a step late); 0: the blend's rate at once
    turn_rate_lag_s: float = 0.0
    # speed loop under a speed command: the walker keeps much of its own pace (step length and touch-down
    # timing barely follow the command), so the desired speed sent to the CPG's cadence and the balance
    # feedback is speed_cmd x (1 + s), s a PI on the relative error (speed_cmd - travel speed over a gait
    # cycle) / speed_cmd, clamped to [speed_loop_min, speed_loop_max] and quantised to speed_loop_step
    # (session-5 gains: bench speed max_ratio_error 0.32 -> 0.16, bench steer speed_ratio_error 0.14 -> 0.09;
    # 1.4x saturates at speed_loop_max: 1.0 gave 0.13 but bench steer fell at 59.8 s with init_noise 0.05
    # seed 1 (0.7 walked it), 1.3 and 1.6 fell at 1.4x after about 9-10 s)
    speed_loop_kp: float = 1.0
    speed_loop_ki: float = 1.0  # [1/s]
    speed_loop_min: float = -0.5
    speed_loop_max: float = 0.7
    speed_loop_step: float = 0.01
    # [1/s] largest rate of change of s (a restart from standing accelerates through the first windows:
    # without a limit s jumped to its maximum and the walker fell 3 s after the restart)
    speed_loop_rate: float = 0.5
    # [s] after a restart's first step the loop waits this long (it holds its correction at 0): the body is
    # still gathering speed when the travel window first fills, the loop read that as a slow walk and drove s
    # to +0.68 (the shipped walk overshot to 1.3 m/s, a refitted Mixamo walk fell 4 s after its restart).
    # bench stop_go, seeds 0 / 16 / 32: 0 s (and 1.25): 4 + 2 + 2 of 48 fell, 2 s: 2 + 0 + 1, 2.5 s: 2 + 1 + 1
    speed_loop_restart_hold_s: float = 2.0
    # share of a negative correction (slowing down) that goes to the cadence, the rest to the balance feedback
    # only (0.6x fell when the whole correction slowed the cadence: at s -0.35 after 9 s); a positive one
    # goes to the cadence in full
    speed_loop_cadence_slow: float = 0.5
    # the speed loop's second actuator, the foot placement: its gain on the speed error (m per m/s) for the
    # characters in the loop, in place of BalanceGains.ip_speed_gain (the tuned 0.03 barely moves the foot, so
    # the loop saturated: bench speed 1.2x / 1.4x at +0.70 walked 1.04 m/s). Only under a speed command:
    # without one there is no speed to track, and 0.10-0.15 for every walk let 2-6 of the 45 style morphs
    # fall in their first 5 s
    speed_loop_placement_gain: float = 0.15
    # [m/s^2] a walking character's speed command ramps to a new value at this rate (0: at once). A step
    # change of stride and cadence swerved the body: bench steer's speed steps turned the walking direction
    # by 22-28 deg for two seconds (heading_rmse_deg 10.3 at once, 8.8 with 0.15; 0.1 fell in bench speed)
    speed_ramp_mps2: float = 0.15
    # stride: under a speed command the CPG's synthesis amplitude (step size) is (v / v_style) ** this, v the
    # speed the cadence is set for, clamped to [stride_min, stride_max]: step length and cadence grow together
    # (each about the square root of the speed, as in human walking); 0 keeps the style's own amplitude.
    # Live CPG references only (a clip table has no amplitude)
    stride_exponent: float = 0.5
    stride_min: float = 0.6
    stride_max: float = 1.4  # 1.5: one of 10 noisy 1.2x / 1.4x runs fell (init_noise 0.05, seeds 0-4)
    # lateral drift correction (controllers/steering.py, Steering.touch_down): with the tuned step_width 0 a
    # sideways drift is an equilibrium of the capture-point placement (the walk style walked 38 deg off its
    # start heading, pelvis 29 deg off its travel). At each touch-down the COM's mean lateral velocity in the
    # heading frame over the last gait cycle, v_lat, sets a lateral offset kp x v_lat + ki x its integral
    # (clamped to +-lat_drift_max [m]) for outward steps; straight gaits only (turn styles pulled onto their
    # frame fell). 0.05 / 0.05: the walk within 2 deg of its start heading, crab 1 deg; 0.1 in either or
    # 0.08 ki: 0.6x fell in bench speed (its lateral velocity wanders +-0.5 m/s). The walk settles at about
    # 0.05 m; a larger clamp lets the first seconds overshoot (0.07 or 0.1: 19-20 of 24 `bench stop --stop-at`
    # moments passed, one fell standing; 0.05: 24)
    lat_drift_kp: float = 0.05  # [s]
    lat_drift_ki: float = 0.05  # [1]
    lat_drift_max: float = 0.05

    def __post_init__(self) -> None:
        """Every number finite; the feedback gains and clamps not negative (a negative clamp or gain turns a
        correction into a push the wrong way). Raises WalkerConfigError naming the field."""
        check_config_numbers(self, NON_NEGATIVE_FIELDS, WalkerConfigError)


#: WalkerConfig fields that must not be negative (checked on construction)
NON_NEGATIVE_FIELDS = frozenset({"travel_kp", "travel_ki", "travel_max", "travel_err_max", "turn_blend_travel",
                                 "lat_drift_kp", "lat_drift_ki", "lat_drift_max", "speed_ramp_mps2",
                                 "speed_loop_placement_gain", "stride_exponent", "heading_follow",
                                 "heading_follow_commanded", "turn_rate_lag_s",
                                 "speed_loop_restart_hold_s"})


#: WalkerConfig fields that switch the command layer off: the outer loops (travel-direction and speed
#: feedback), the stride and the speed ramp, for callers that compensate the walker's drift and set its
#: pace themselves (the physics crowd: a speed command there sets the cadence alone)
OUTER_LOOPS_OFF = {"travel_kp": 0.0, "travel_ki": 0.0, "turn_blend_travel": 0.0, "speed_loop_kp": 0.0,
                   "speed_loop_ki": 0.0, "stride_exponent": 0.0,
                   "speed_ramp_mps2": 0.0, "lat_drift_kp": 0.0, "lat_drift_ki": 0.0}


class RolloutResult(NamedTuple):
    """Arrays sampled every control tick; character axis first where there is one."""

    time: np.ndarray  # (T,) [s]
    pelvis: np.ndarray  # (n, T, 3) [m]
    com: np.ndarray  # (n, T, 3) [m]
    phase: np.ndarray  # (n, T)
    stance: np.ndarray  # (n, T) 0 left, 1 right
    qpos: np.ndarray  # (n, T, H) [rad]
    qref: np.ndarray  # (n, T, H) [rad]
    fell: np.ndarray  # (n,) bool
    fall_time: np.ndarray  # (n,) [s], nan if standing
    metrics: dict
    pelvis_yaw: np.ndarray | None = None  # (n, T) [rad]


def _steps(config: WalkerConfig) -> int:
    return substeps_per_tick(config.control_period, config.timestep)


class PhysicsWalker:
    """N humanoids in one scene, each walking with the same reference and balance gains.

    reference: a :class:`GaitReference`.  gains: :class:`BalanceGains`.  poses: start poses.
    seed: randomness for the initial-state perturbation (``init_noise`` [rad/s] on hinge velocities).
    phase0: start gait phase per character, scalar or array (n,) in [0, 1) (default the reference's
    ``start_phase``, 0 for the shipped styles): the
    pose, joint velocities, pelvis tilt, root velocity, stance foot and step start of each character
    come from its own phase (and a live CPG starts there).
    """

    #: whether crowds send it speed 0 where their kinematic characters wait (crowd_physics.walker_can_stand).
    #: False: a lone walker stops anywhere in the step cycle (bench stop --stop-at: 24 of 24 moments), but in
    #: the crowds stands fell more walkers than the cadence floor (bench crowd_seeds --scenario emotion_groups
    #: --seeds 0 1 2, shipped gains: --stop on 8 / 6 / 9 of 12 fell against 6 / 4 / 4 with auto; the support
    #: foot spins in closing steps near others); PhysicsLimits(stop="on") (crowd_seeds --stop on) runs them
    can_stand = False

    def __init__(self, reference: GaitReference, gains: BalanceGains | None = None, n_characters: int = 1,
                 poses: Sequence[Pose] | None = None, config: WalkerConfig = WalkerConfig(),
                 seed: int | None = 0, init_noise: float = 0.0, phase0=None,
                 standing_gains: StandingGains | None = None, start: str = "walking", columns=None):
        if start not in ("walking", "standing"):
            raise ControllerError(f"PhysicsWalker start={start!r}: expected 'walking' or 'standing'")
        self.start = start
        self.ref = reference
        self.gains = gains or balance.load_gains()
        self.config = config
        self.nsub = _steps(config)
        self.dt = config.control_period
        self.n = n_characters
        if poses is None:
            poses = [Pose(0.0, 1.5 * i, 0.88, 0.0) for i in range(n_characters)]
        self.poses = [Pose(*p) for p in poses]
        self.model, self.prefixes = build_scene(n_characters, self.poses, timestep=config.timestep, columns=columns)
        self.data = mujoco.MjData(self.model)
        self.rng = np.random.default_rng(seed)
        self.init_noise = init_noise
        self.phase0 = self._check_phase0(phase0)
        H = len(reference.hinges)
        self.H = H
        m = self.model
        self.idx = [character_indices(m, p, reference.hinges) for p in self.prefixes]
        hi = {h: i for i, h in enumerate(reference.hinges)}
        self.kp, self.kv, _ = gain_table.gain_arrays()
        # per side: hinge indices (into the H targets) of hip (y, x, z) and of the whole leg
        self.hip = {s: np.array([hi[f"{s}_hip_y"], hi[f"{s}_hip_x"], hi[f"{s}_hip_z"]]) for s in SIDES}
        self.leg = {s: np.array([hi[f"{s}_hip_y"], hi[f"{s}_hip_x"], hi[f"{s}_hip_z"], hi[f"{s}_knee"],
                                 hi[f"{s}_ankle_y"], hi[f"{s}_ankle_x"], hi[f"{s}_ankle_z"]]) for s in SIDES}
        self.knee = {s: hi[f"{s}_knee"] for s in SIDES}
        self.ankle_y = {s: hi[f"{s}_ankle_y"] for s in SIDES}
        self.chest = np.array([hi["chest_y"], hi["chest_x"], hi["chest_z"]])
        self.limbs = balance.Limbs(np.stack([self.hip[s] for s in SIDES]), np.stack([self.leg[s] for s in SIDES]),
                                   np.array([self.knee[s] for s in SIDES]), np.array([self.ankle_y[s] for s in SIDES]),
                                   self.chest)
        self.mass = float(m.body_subtreemass[self.idx[0].body["pelvis"]])
        self._pelvis_ids = np.array([i.body["pelvis"] for i in self.idx])
        # per character: joint ids for axes/anchors, body ids per hinge
        self.jnt = []
        self.jbody = []
        for p in self.prefixes:
            j = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, p + h) for h in reference.hinges])
            self.jnt.append(j)
            self.jbody.append(m.jnt_bodyid[j])
        self.subtree_mass = [m.body_subtreemass[b] for b in self.jbody]
        self.foot_geom = [{s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, p + f"{s}_foot") for s in SIDES}
                          for p in self.prefixes]
        self._touch_adr = [{s: i.sensor_adr[f"{s}_foot_touch"][0] for s in SIDES} for i in self.idx]
        # the compiled tick's tables (controllers/tick_kernel.py); gravity compensation per hinge and
        # stance side: subtree mass x g, zero on the stance leg (the kernel scales it by gravity_comp)
        self._hinge_idx, self._body_idx = tk.pack_indices(self.idx, self.jnt, self.jbody)
        swing_side = np.ones((2, H))
        for k, s in enumerate(SIDES):
            swing_side[k, self.leg[s]] = 0.0
        self._gc_table = balance.GRAVITY * np.array(self.subtree_mass)[:, None, :] * swing_side  # (n, 2, H)
        self._tick = np.zeros((self.n, tk.N_TICK_INPUTS))
        self._jac = np.zeros((self.n, 3, m.nv))
        self._gains_src = None
        tk.warm_up()  # compile (or load the cached machine code) now, not inside the first timed tick
        self._servo_stance = np.full(self.n, -1)
        self.controller_time = 0.0
        self.physics_time = 0.0
        self.caps = capabilities(reference)  # the reference's optional capabilities, checked once
        # the balance feedback's desired speed per m/s of the speed command: 1, but a refitted style's feedback
        # is asked for the clip's own speed (its plain walk was tuned on it: jog 2.8 m/s, walked at 1.1) until a
        # speed loop tracks the travel or a stop brakes, while commands, stride and cadence scale from the speed
        # its blended motion carries (cpg_reference.CPGReference.speed_mps). Asked for 1.3 m/s from the start,
        # the refitted jog and run fell in 0.5 s; asked for 2.8 m/s inside the speed loop (placement gain 5x the
        # plain walk's), every commanded jog and run fell within 1.3 s; braking from 2.8 m/s, 4 of 8 jog stops fell
        self._feedback_speed = float(getattr(reference, "clip_speed_mps", self.caps.speed_mps)) / self.caps.speed_mps
        self.steering = Steering(reference, self.caps, config, self.n, self.dt)
        # per character: WALKING / STOPPING (the walking tick) or STANDING / STARTING (controllers/standing.py)
        self.mode = np.zeros(self.n, dtype=int)
        self.standing = Standing(self, standing_gains)
        self.reset()

    def _check_phase0(self, phase0) -> np.ndarray:
        """Start phases (n,) in [0, 1); ValueError naming the shape or value at fault."""
        if phase0 is None:  # the reference's own start phase (a refitted CPG style's: after a strike)
            return np.full(self.n, float(getattr(self.ref, "start_phase", 0.0)))
        p = np.asarray(phase0, dtype=float)
        if p.ndim == 0:
            p = np.full(self.n, float(p))
        if p.shape != (self.n,):
            raise ValueError(f"phase0 has shape {p.shape}, expected ({self.n},) (one start phase per character)")
        if not np.all(np.isfinite(p)) or np.any(p < 0.0) or np.any(p >= 1.0):
            raise ValueError(f"phase0 must lie in [0, 1), got {p[~((p >= 0) & (p < 1))][:3]}")
        return p.copy()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        ref, caps, cfg = self.ref, self.caps, self.config
        self.t = 0.0
        self.ticks = 0
        p0 = self.phase0
        self.phase = p0.copy()
        # the stance foot is the one whose strike phase most recently passed at the start phase
        sp = ref.strike_phase
        since_l, since_r = (p0 - sp["left"]) % 1.0, (p0 - sp["right"]) % 1.0  # (n,)
        self.stance = np.where(since_l < since_r, 0, 1).astype(int)  # index into SIDES
        sp_st = np.where(self.stance == 0, sp["left"], sp["right"])
        since = np.where(self.stance == 0, since_l, since_r)
        legacy = np.where(sp_st > 0.5, sp_st - 1.0, sp_st)  # phase 0: the rule the walker always had
        self.step_start = np.where(p0 == 0.0, legacy, p0 - since)
        self.heading = np.array([p.yaw for p in self.poses], dtype=float)
        self.steering.reset(self.heading)
        self._tick[:, tk.PELVIS_YAW] = self.heading
        self._tick[:, tk.LAT_BIAS] = 0.0
        self.speed_cmd = np.full(self.n, caps.speed_mps)
        self.speed_target = self.speed_cmd.copy()  # the commanded speed speed_cmd ramps to
        self.speed_corr = np.zeros(self.n)  # the speed loop's s (quantised): desired speed = speed_cmd x (1 + s)
        self._speed_int = np.zeros(self.n)
        self._speed_raw = np.zeros(self.n)  # s before its quantisation
        self._speed_commanded = np.zeros(self.n, dtype=bool)  # set_command gave these a speed
        # a stop commanded within StandingGains.stop_min_walk_s of a restart's first step: taken once it has passed
        self._stop_pending = np.zeros(self.n, dtype=bool)
        self._cadence = None  # from speed_cmd at the first tick
        self.stride = np.ones(self.n)  # factor on the live CPG's amplitude under a speed command (_set_stride)
        self._cadence_sent = False
        same = bool(np.all(p0 == p0[0]))
        if caps.live:  # a running CPG supplies the targets: start it at the start phases
            ref.begin(self.n, self.dt, float(p0[0]) if same else p0)
        v0 = caps.speed_mps
        starts = {}  # start phase -> (q0, qd0, pitch0, roll0, vh): characters on one phase share it
        for ph in np.unique(p0):
            q0, qd0 = ref.sample(float(ph))
            pitch0, roll0 = ref.root_tilt(float(ph))
            vh = ref.root_velocity(float(ph)) if caps.root_velocity else np.array([v0, 0.0, 0.0])
            if cfg.start_velocity_blend < 1.0:  # toward the gait's mean velocity (forward, no sway)
                vh = cfg.start_velocity_blend * np.asarray(vh) + (1.0 - cfg.start_velocity_blend) * np.array([v0, 0.0, 0.0])
            starts[float(ph)] = (q0, qd0, pitch0, roll0, vh)
        for c, (idx, pose) in enumerate(zip(self.idx, self.poses)):
            q0, qd0, pitch0, roll0, vh = starts[float(p0[c])]
            qa, va = idx.qpos_root, idx.qvel_root
            yaw = pose.yaw
            cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
            cp, sp_ = np.cos(float(pitch0) / 2), np.sin(float(pitch0) / 2)
            cr, sr = np.cos(float(roll0) / 2), np.sin(float(roll0) / 2)
            quat = np.array([cy * cp * cr + sy * sp_ * sr, cy * cp * sr - sy * sp_ * cr,
                             cy * sp_ * cr + sy * cp * sr, sy * cp * cr - cy * sp_ * sr])  # ZYX
            d.qpos[qa:qa + 3] = [pose.x, pose.y, pose.z]
            d.qpos[qa + 3:qa + 7] = quat
            d.qpos[idx.qpos] = q0
            d.qvel[va:va + 3] = [vh[0] * np.cos(yaw) - vh[1] * np.sin(yaw), vh[0] * np.sin(yaw) + vh[1] * np.cos(yaw), vh[2]]
            d.qvel[idx.qvel] = qd0 + (self.rng.normal(0.0, self.init_noise, self.H) if self.init_noise else 0.0)
        mujoco.mj_kinematics(m, d)
        for c, idx in enumerate(self.idx):  # put the lowest foot corner on the floor
            low = min(self._foot_low(c, s) for s in SIDES)
            d.qpos[idx.qpos_root + 2] -= low - 0.001
        d.ctrl[:] = 0.0
        for c, idx in enumerate(self.idx):
            d.ctrl[idx.servo] = starts[float(p0[c])][0]
        mujoco.mj_forward(m, d)
        self.v_int = np.zeros(self.n)  # integral of the speed error [m] (speed regulation by placement)
        self.switch_time = np.full(self.n, -1e9)
        self.t_switch_seen = np.full(self.n, np.nan)
        self.liftoff = np.zeros((self.n, 2))
        self.q_switch = np.zeros((self.n, self.H))
        self.fell = np.zeros(self.n, dtype=bool)
        self.fall_time = np.full(self.n, np.nan)
        self._restore_servos()
        self._servo_stance = np.full(self.n, -1)
        self.mode[:] = WALKING
        self._speed_gain = self.placement_speed_gain  # (n,) the kernel's SPEED_GAIN (mode or command changes)
        self.standing.reset()
        if self.start == "standing":
            self._reset_standing()

    def _reset_standing(self) -> None:
        """Every character at rest on both feet, side by side (:func:`standing.stand_pose` of the
        reference's mean posture; the live CPG's amplitude at 0), in the standing controller."""
        m, d, st = self.model, self.data, self.standing
        if self.caps.live:
            self.ref.cpg.set_amplitude(0.0)
        q0 = stand_pose(st.mean_posture, st.hinge_index, st.g.knee)
        for idx, pose in zip(self.idx, self.poses):
            qa = idx.qpos_root
            d.qpos[qa:qa + 3] = [pose.x, pose.y, pose.z]
            d.qpos[qa + 3:qa + 7] = [math.cos(pose.yaw / 2), 0.0, 0.0, math.sin(pose.yaw / 2)]
            d.qpos[idx.qpos] = q0
            d.qvel[idx.qvel_root:idx.qvel_root + 6] = 0.0
            d.qvel[idx.qvel] = 0.0
        hi = st.hinge_index
        lean = np.zeros(self.n)  # whole-body lean about the ankles [rad] that puts the COM over the feet
        for _ in range(3):
            mujoco.mj_forward(m, d)
            for c, (idx, pose) in enumerate(zip(self.idx, self.poses)):
                feet = st._feet(c)
                off = d.subtree_com[idx.body["pelvis"]][:2] - feet[:, :2].mean(axis=0)
                ahead = math.cos(pose.yaw) * off[0] + math.sin(pose.yaw) * off[1]
                lean[c] -= ahead / max(d.subtree_com[idx.body["pelvis"]][2] - feet[0, 2], 0.3)
                for s in SIDES:
                    d.qpos[idx.qpos[hi[f"{s}_hip_y"]]] = q0[hi[f"{s}_hip_y"]] + lean[c]
                    d.qpos[idx.qpos[hi[f"{s}_ankle_y"]]] = q0[hi[f"{s}_ankle_y"]] - lean[c]
            mujoco.mj_kinematics(m, d)
            for c, idx in enumerate(self.idx):
                low = min(self._foot_low(c, s) for s in SIDES)
                d.qpos[idx.qpos_root + 2] -= low - 0.001
        for idx in self.idx:
            d.ctrl[idx.servo] = d.qpos[idx.qpos]
        mujoco.mj_forward(m, d)
        for c in range(self.n):
            st.begin_standing(c)

    def _resume_walking(self, c: int, foot: int) -> None:
        """Character ``c`` walks on from a weight shift onto ``foot`` (0 left, 1 right): that foot in
        stance at its strike phase (the live CPG reset there), the other foot's swing begins now."""
        ref = self.ref
        st = SIDES[foot]
        self.stance[c] = foot
        target = ref.strike_phase[st]
        self.phase[c] = target + round(self.phase[c] - target)
        self.step_start[c] = self.phase[c]
        self.switch_time[c] = self.t
        self.q_switch[c] = self.data.qpos[self.idx[c].qpos]
        self.v_int[c] = 0.0
        if self.caps.live:
            ref.reset_phase(np.array([c]), self.phase[c] % 1.0)
        self.mode[c] = WALKING
        self._servo_stance[c] = -1
        self._speed_gain = self.placement_speed_gain
        self._lateral_bias_by_mode()

    def _lateral_bias_by_mode(self) -> None:
        """The kernel's lateral drift correction: the steering's for walking characters, none for the
        others (a stop's last steps land the feet side by side: with the correction 2 of 24 ``bench stop
        --stop-at`` moments fell standing)."""
        self._tick[:, tk.LAT_BIAS] = np.where(self.mode == WALKING, self.steering.lateral_bias, 0.0)

    def _foot_low(self, c: int, side: str) -> float:
        g = self.foot_geom[c][side]
        R = self.data.geom_xmat[g].reshape(3, 3)
        half = self.model.geom_size[g]
        return float(self.data.geom_xpos[g][2] - np.abs(R[2]) @ half)

    def _restore_servos(self) -> None:
        m = self.model
        for idx in self.idx:
            m.actuator_gainprm[idx.servo, 0] = self.kp
            m.actuator_biasprm[idx.servo, 1] = -self.kp
            m.actuator_biasprm[idx.servo, 2] = -self.kv

    def set_command(self, yaw=None, speed=None) -> None:
        """Heading [rad] and speed [m/s] commands, scalars or (n,) (one per character).

        The walking heading follows the commanded one at a limited rate: with a
        :class:`MorphReference` (straight walk + left turn + right turn clips) the turn clips are blended
        in by the heading error (of character 0) and the heading turns at the blend's rate; with a live
        CPG reference that has the turn styles ``config.cpg_turn_styles``, per character: its style
        weights blend its straight style with the turn style by its own heading error and its heading
        turns at the blend's yaw rate; with any other reference at ``config.max_turn_rate``. A walking
        character's speed ramps to the command (``config.speed_ramp_mps2``); the speed scales the cadence
        by ``sqrt(speed / reference speed)`` (per character), the live CPG's stride (``config.stride_*``) and
        the desired speed of the balance feedback; a speed at or below ``StandingGains.stop_speed_mps``
        stops the character (within ``StandingGains.stop_min_walk_s`` of a restart's first step the stop is
        held, the character walking on, until that time has passed; a speed command before then calls it off).
        WalkerCommandError for a non-finite heading or speed, a negative speed or a wrong shape.
        """
        yaw_a = None if yaw is None else self._command_array("yaw", yaw)
        s = None if speed is None else self._command_array("speed", speed)
        if s is not None and np.any(s < 0.0):
            raise WalkerCommandError(f"speed command {float(s[s < 0.0][0]):g} m/s is negative (0 stops the walker)")
        if yaw_a is not None:
            self.steering.command(yaw_a)
        if s is not None:
            stop = s <= self.standing.g.stop_speed_mps  # these stop (controllers/standing.py); the walking
            self.speed_target[~stop] = s[~stop]  # tick finishes their step at the speed they walked
            # a walking character ramps to the new speed (WalkerConfig.speed_ramp_mps2); the others take it at once
            jump = ~stop & ((self.mode != WALKING) | (self.config.speed_ramp_mps2 <= 0.0))
            self.speed_cmd[jump] = s[jump]
            self._speed_commanded[~stop] = True
            walking = stop & (self.mode == WALKING)
            early = walking & (self.t - self.standing.walk_since < self.standing.g.stop_min_walk_s)
            self._stop_pending = early | (self._stop_pending & stop)  # a go cancels a pending stop
            self.mode[walking & ~early] = STOPPING
            self.mode[~stop & (self.mode == STOPPING)] = WALKING
            self.standing.request(~stop)
            self._cadence = None  # recomputed at the next tick
            self._speed_gain = self.placement_speed_gain
            self._lateral_bias_by_mode()

    @property
    def speed_des(self) -> np.ndarray:
        """(n,) desired speed [m/s] sent to the cadence and the balance feedback: the speed command
        corrected by the speed loop (``WalkerConfig.speed_loop_*``; the command itself without it)."""
        return self.speed_cmd * (1.0 + self.speed_corr)

    @property
    def speed_loop_on(self) -> bool:
        """The speed loop has a gain (``WalkerConfig.speed_loop_kp`` / ``speed_loop_ki``)."""
        return bool(self.config.speed_loop_kp or self.config.speed_loop_ki)

    @property
    def in_speed_loop(self) -> np.ndarray:
        """(n,) bool: walking characters with a speed command whose speed loop is on."""
        return self._speed_commanded & (self.mode == WALKING) & self.speed_loop_on

    @property
    def placement_speed_gain(self) -> np.ndarray:
        """(n,) the foot placement's gain on the speed error [s]: ``WalkerConfig.speed_loop_placement_gain``
        for the characters in the speed loop, ``BalanceGains.ip_speed_gain`` for the others."""
        return np.where(self.in_speed_loop, self.config.speed_loop_placement_gain, self.gains.ip_speed_gain)

    @property
    def lateral_bias(self) -> np.ndarray:
        """(n,) [m] the lateral drift correction the foot placement uses now (left > 0; outward steps only,
        ``WalkerConfig.lat_drift_*``)."""
        return self._tick[:, tk.LAT_BIAS].copy()

    def _set_stride(self, v_cad: np.ndarray) -> None:
        """The stride factor (n,) for the speed ``v_cad`` the cadence is set for
        (``WalkerConfig.stride_*``), sent to the live CPG's amplitude of the walking characters."""
        cfg = self.config
        if not cfg.stride_exponent or not self.caps.live:
            return
        ratio = np.maximum(v_cad, 0.05) / self.caps.speed_mps
        stride = np.where(self._speed_commanded, np.clip(ratio ** cfg.stride_exponent, cfg.stride_min,
                                                         cfg.stride_max), 1.0)
        walking = np.flatnonzero(self.mode == WALKING)
        if len(walking) and (stride[walking] != self.stride[walking]).any():
            self.ref.cpg.set_amplitude(stride[walking], walking)
        self.stride = stride

    def _ramp_speed(self, dt: float) -> None:
        """speed_cmd one outer step (dt [s]) toward speed_target at ``WalkerConfig.speed_ramp_mps2``."""
        if not (self.speed_target != self.speed_cmd).any():  # the usual case: nothing to ramp
            return
        gap = np.where(self.mode == WALKING, self.speed_target - self.speed_cmd, 0.0)  # a stopping one keeps its pace
        if not gap.any():
            return
        step = self.config.speed_ramp_mps2 * dt
        self.speed_cmd = self.speed_cmd + np.clip(gap, -step, step)
        self._cadence = None

    def _speed_loop(self, v_travel: np.ndarray) -> None:
        """One update (every ``outer_every`` ticks) of the speed loop (``WalkerConfig.speed_loop_*``) for the walking characters that
        have a speed command and a travel-speed estimate (n,) [m/s]; the cadence is recomputed when
        the quantised correction changes."""
        cfg = self.config
        walking = self.mode == WALKING
        if not walking.all():  # a stop ends the correction: a restart begins from the command itself
            self._speed_int[~walking] = 0.0
            self._speed_raw[~walking] = 0.0
            if (self.speed_corr[~walking] != 0.0).any():
                self.speed_corr = np.where(walking, self.speed_corr, 0.0)
                self._cadence = None
        on = self._speed_commanded & walking & np.isfinite(v_travel)
        on &= self.t - self.standing.walk_since >= cfg.speed_loop_restart_hold_s
        if not on.any():
            return
        cmd = np.maximum(self.speed_cmd, 0.05)
        e = np.where(on, (cmd - np.nan_to_num(v_travel)) / cmd, 0.0)
        lo, hi = cfg.speed_loop_min, cfg.speed_loop_max
        dt = self.steering.dt_outer
        self._speed_int = np.clip(self._speed_int + cfg.speed_loop_ki * e * dt, lo, hi)
        s = np.clip(cfg.speed_loop_kp * e + self._speed_int, lo, hi)
        if cfg.speed_loop_rate > 0:
            step = cfg.speed_loop_rate * dt
            s = np.clip(s, self._speed_raw - step, self._speed_raw + step)
        self._speed_raw = np.where(on, s, self._speed_raw)  # before the quantisation
        q = cfg.speed_loop_step
        if q > 0:
            s = np.round(s / q) * q
        s = np.where(on, s, self.speed_corr)
        if (s != self.speed_corr).any():
            self.speed_corr = s
            self._cadence = None

    def _command_array(self, name: str, value) -> np.ndarray:
        """A command as (n,) finite floats (a scalar goes to every character)."""
        try:
            a = np.broadcast_to(np.asarray(value, dtype=float), (self.n,))
        except (TypeError, ValueError):
            raise WalkerCommandError(f"{name} command {value!r}: expected a number or one per character "
                                     f"({self.n})") from None
        if not np.all(np.isfinite(a)):
            raise WalkerCommandError(f"{name} command {value!r} is not finite")
        return a

    @property
    def yaw_cmd(self) -> np.ndarray:
        """(n,) heading each character walks in now [rad] (rate-limited toward the command)."""
        return self.steering.yaw_cmd

    @property
    def yaw_target(self) -> np.ndarray:
        """(n,) commanded heading [rad]."""
        return self.steering.yaw_target

    @property
    def turn_yaw_rates(self):
        """[rad/s] of the live CPG's (left, right) turn styles (None without them)."""
        return self.steering.turn_yaw_rates

    @property
    def turn_blend(self) -> np.ndarray:
        return self.steering.turn_blend

    def set_straight_style(self, weights, chars=None) -> None:
        """The style weights (n_sel, K) or (K,) over the live CPG reference's ``styles`` that each
        selected character walks straight ahead in (a scenario's style change); with turn styles the
        turn blend of :meth:`set_command`'s heading error goes on top. Rows: non-negative, sum 1."""
        self.steering.set_straight_style(weights, chars)

    @property
    def straight_style_weights(self) -> np.ndarray | None:
        """(n, K) straight-ahead style weights of each character (None without a live CPG)."""
        return None if self.steering.styles is None else self.steering.straight_w.copy()

    @property
    def style_weights(self) -> np.ndarray | None:
        """(n, K) style weights last sent to the live CPG (None without one)."""
        return None if self.steering.styles is None else self.steering.style_w.copy()

    # ------------------------------------------------------------------ the tick
    def control(self) -> np.ndarray:
        """Compute and write ctrl for every character; returns the reference targets (n, H).

        Scalars are plain floats (``math``), arrays are fancy-indexed with index arrays resolved in
        the constructor; servo gains of the hips change only when the stance leg changes.
        """
        m, d, g, ref = self.model, self.data, self.gains, self.ref
        cfg = self.config
        mujoco.mj_subtreeVel(m, d)
        steer = self.steering
        steer.advance(self._tick[:, tk.PELVIS_YAW])
        if steer.due():  # the outer loops (slow): every config.outer_every ticks
            self.standing.observe(cfg.outer_every * self.dt)  # the direction of travel a stop stands in
            self._ramp_speed(cfg.outer_every * self.dt)
            speed_loop = self.speed_loop_on and self._speed_commanded.any()
            if speed_loop:  # else every character has ip_speed_gain, set by set_command / reset
                self._speed_gain = self.placement_speed_gain
            steer.track(d.subtree_com[self._pelvis_ids, :2], self.mode == WALKING,
                        estimate=steer.commanded or speed_loop)
            if speed_loop:
                self._speed_loop(steer.travel_speed)
        if self._stop_pending.any():  # a stop waiting for a restart's first steps (walked as WALKING: the lateral
            # drift correction stays on; without it the crowd's walker veered at 0.6 m/s and fell)
            due = self._stop_pending & (self.t - self.standing.walk_since >= self.standing.g.stop_min_walk_s)
            if due.any():
                self._stop_pending &= ~due
                self.mode[due & (self.mode == WALKING)] = STOPPING
                self._lateral_bias_by_mode()
        standing = np.count_nonzero(self.mode) > 0  # a character not walking: the standing transitions
        if standing:
            self.standing.transitions(np.flatnonzero(self.mode >= STANDING))
        if self._cadence is None:  # the desired speed changed: cadence = sqrt(speed / reference speed)
            s = self.speed_corr
            v_cad = self.speed_cmd * (1.0 + np.where(s < 0.0, cfg.speed_loop_cadence_slow * s, s))
            self._cadence = np.sqrt(np.maximum(v_cad, 0.05) / self.caps.speed_mps)
            self._cadence_sent = False
            self._set_stride(v_cad)
        if self._gains_src is not g:  # the kernel reads the gains as one array
            self._gains_vec, self._gains_src = tk.gains_vector(g), g
            self._speed_gain = self.placement_speed_gain
        qrefs = np.empty((self.n, self.H))
        tick = self._tick
        period = ref.period_s
        H = self.H
        feat = ref.features if self.caps.features else None
        live = self.caps.live
        hinge_blend = steer.styles is not None and steer.styles["hinges"] and feat is not None
        yaw_cmd, turn_rate = steer.frame, steer.turn_rate  # the heading frame: the command + travel feedback
        v_nom = self.caps.speed_mps * self._feedback_speed * g.speed_scale  # the style's own speed
        if live:  # one CPG tick for every character; its phase is the gait phase, reset at contact
            if not self._cadence_sent:
                ref.set_speed(self._cadence)
                self._cadence_sent = True
            q_live, _, phase_live = ref.advance()
        sensordata, xmat, xpos, qpos, qvel = d.sensordata, d.xmat, d.xpos, d.qpos, d.qvel
        for c in range(self.n):
            if standing and self.mode[c] >= STANDING:
                tick[c, tk.ACTIVE] = 0.0  # controllers/standing.py, after the kernel
                continue
            s_i = int(self.stance[c])
            st, sw = SIDES[s_i], SIDES[1 - s_i]
            # ---- phase: advance, reset at swing-foot touch-down (Python floats: the same IEEE
            # arithmetic as numpy scalars at a fraction of their cost; written back below)
            phase = float(self.phase[c])
            if live:
                phase += (float(phase_live[c]) - phase + 0.5) % 1.0 - 0.5
            else:
                phase += self.dt / period * float(self._cadence[c])
            half = (ref.strike_phase[sw] - ref.strike_phase[st]) % 1.0
            progress = (phase - float(self.step_start[c])) / half
            self.phase[c] = phase
            if sensordata[self._touch_adr[c][sw]] > cfg.contact_force_N and progress > cfg.min_step_fraction:
                s_i = 1 - s_i
                self.stance[c] = s_i
                st, sw = sw, st
                target = ref.strike_phase[st]
                phase = target + round(phase - target)
                self.phase[c] = self.step_start[c] = phase
                if live:
                    ref.reset_phase(np.array([c]), phase % 1.0)
                progress = 0.0
                self.switch_time[c] = self.t
                if steer.lateral_drift_on and self.mode[c] == WALKING:  # a stop's steps: none (see below)
                    bias = steer.touch_down(c, s_i, d.subtree_com[self._pelvis_ids[c], :2], self.t)
                    if bias is not None:
                        tick[c, tk.LAT_BIAS] = bias
                self.q_switch[c] = qpos[self.idx[c].qpos]
            elif progress > cfg.max_step_fraction:
                phase = float(self.step_start[c]) + cfg.max_step_fraction * half
                self.phase[c] = phase
                if live:  # hold the CPG's targets too while waiting for touch-down
                    ref.hold(c)
            phi = phase % 1.0
            if feat is not None:
                row = feat(phi)
                q_ref = row[:H]
                pitch_r, roll_r, yaw_r = row[H], row[H + 1], row[H + 2]
                d_nom = row[H + 3 + 2 * s_i]
            else:
                q_ref = np.asarray(ref.sample(phi)[0], dtype=float)
                pr, rr = ref.root_tilt(phi)
                pitch_r, roll_r, yaw_r = float(pr), float(rr), float(ref.root_yaw(phi))
                d_nom = 0.0
            if live:
                q_ref = q_live[c]
                if hinge_blend and steer.hinge_any[c]:
                    delta = steer.hinge_delta(c, phi, row)
                    q_ref = q_ref + delta[:H]
                    pitch_r, roll_r, yaw_r = pitch_r + delta[H], roll_r + delta[H + 1], yaw_r + delta[H + 2]
                    d_nom = d_nom + delta[H + 3 + 2 * s_i]
            qrefs[c] = q_ref
            tick[c, tk.PITCH_REF], tick[c, tk.ROLL_REF], tick[c, tk.YAW_REF] = pitch_r, roll_r, yaw_r
            tick[c, tk.D_NOM], tick[c, tk.PROGRESS], tick[c, tk.STANCE] = d_nom, progress, s_i
            tick[c, tk.ACTIVE] = 1.0
            foot = int(self._body_idx[c, tk.FOOT_LEFT + s_i])
            mujoco.mj_jac(m, d, self._jac[c], None, xpos[foot], foot)
        tick[:, tk.YAW_CMD] = yaw_cmd
        tick[:, tk.TURN_RATE] = turn_rate
        tick[:, tk.STOP_SAG] = 0.0
        if self._feedback_speed == 1.0:
            tick[:, tk.V_DES] = self.speed_des * g.speed_scale
            tick[:, tk.SPEED_GAIN] = self._speed_gain
        else:  # the speed loop's actuators act once it measures the travel (till then a plain walk's feedback);
            # a stop's steps brake from the speed walked, not the clip's
            tracking = (self.in_speed_loop & np.isfinite(self.steering.travel_speed)) | (self.mode == STOPPING)
            tick[:, tk.V_DES] = self.speed_des * (np.where(tracking, 1.0, self._feedback_speed) * g.speed_scale)
            tick[:, tk.SPEED_GAIN] = np.where(tracking, self._speed_gain, g.ip_speed_gain)
        if standing:  # a stopping character's last step brakes and lands on the capture point
            stopping = self.mode == STOPPING
            tick[stopping, tk.V_DES] *= self.standing.g.stop_speed_scale
            tick[stopping, tk.STOP_SAG] = self.standing.g.stop_sag
        lb = self.limbs
        tk.balance_tick(self._gains_vec, tick, qrefs, self._hinge_idx, self._body_idx, lb.hip, lb.leg, lb.knee,
                        lb.ankle_y, lb.chest, self.kp, self.kv, self._gc_table, self.mass, self.dt, self.t, v_nom,
                        xmat, xpos, qpos, qvel, d.subtree_com, d.subtree_linvel, d.xaxis, d.xanchor, self._jac,
                        d.ctrl, self.v_int, self.liftoff, self.t_switch_seen, self.switch_time, self.q_switch)
        for c in range(self.n):
            if self._servo_stance[c] != self.stance[c] and not (standing and self.mode[c] >= STANDING):
                self._set_hip_servos(c, int(self.stance[c]))
        if standing:
            for c in np.flatnonzero((self.mode == STOPPING) & (self.switch_time == self.t)):
                self.standing.begin_stop(int(c))  # the last walking step landed: the closing step
            chars = np.flatnonzero(self.mode >= STANDING)
            if len(chars):
                qrefs[chars] = self.standing.tick(chars, q_live if live else None)
        return qrefs

    def _set_hip_servos(self, c: int, s_i: int) -> None:
        """Stance hip servo: stiffness off, damping ``stance_hip_kv``; swing hip servo: the table's gains."""
        m, idx = self.model, self.idx[c]
        hst, hsw = self.hip[SIDES[s_i]], self.hip[SIDES[1 - s_i]]
        m.actuator_gainprm[idx.servo[hst], 0] = 0.0
        m.actuator_biasprm[idx.servo[hst], 1] = 0.0
        m.actuator_biasprm[idx.servo[hst], 2] = -self.gains.stance_hip_kv
        if self.gains.stance_yaw_servo:  # the stance hip's yaw servo keeps its stiffness
            m.actuator_gainprm[idx.servo[hst[2]], 0] = self.kp[hst[2]]
            m.actuator_biasprm[idx.servo[hst[2]], 1] = -self.kp[hst[2]]
        m.actuator_gainprm[idx.servo[hsw], 0] = self.kp[hsw]
        m.actuator_biasprm[idx.servo[hsw], 1] = -self.kp[hsw]
        m.actuator_biasprm[idx.servo[hsw], 2] = -self.kv[hsw]
        self._servo_stance[c] = s_i

    def step(self) -> np.ndarray:
        """One control tick: control, then the physics substeps. Returns the reference targets (n, H)."""
        t0 = time.perf_counter()
        qrefs = self.control()
        t1 = time.perf_counter()
        mujoco.mj_step(self.model, self.data, nstep=self.nsub)
        t2 = time.perf_counter()
        self.controller_time += t1 - t0
        self.physics_time += t2 - t1
        self.ticks += 1
        self.t = self.ticks * self.dt  # no drift from summing dt
        for c, idx in enumerate(self.idx):
            if not self.fell[c] and self.data.qpos[idx.qpos_root + 2] < self.config.fall_height:
                self.fell[c] = True
                self.fall_time[c] = self.t
        return qrefs

    def pelvis_pos(self) -> np.ndarray:
        return np.array([self.data.qpos[i.qpos_root:i.qpos_root + 3] for i in self.idx])

    def pelvis_yaw(self) -> np.ndarray:
        """Heading of each character's pelvis (n,) [rad] (yaw of R = Rz Ry Rx)."""
        R = self.data.xmat[[i.body["pelvis"] for i in self.idx]]  # (n, 9)
        return np.arctan2(R[:, 3], R[:, 0])

    def run(self, seconds: float, stop_on_fall: bool = True, callback=None) -> RolloutResult:
        """Roll out ``seconds`` of simulated time headless. ``callback(walker)`` after each tick."""
        n_ticks = int(round(seconds / self.dt))
        d = self.data
        T = []
        pel, com, ph, stn, qp, qr, yw = [], [], [], [], [], [], []
        slip_sum, slip_n = 0.0, 0
        prev_feet = np.array([[d.geom_xpos[self.foot_geom[c][s]] for s in SIDES] for c in range(self.n)])
        self.controller_time = self.physics_time = 0.0
        wall0 = time.perf_counter()
        for k in range(n_ticks):
            qrefs = self.step()
            T.append(self.t)
            pel.append(self.pelvis_pos())
            yw.append(self._tick[:, tk.PELVIS_YAW].copy())  # the kernel's, this tick
            com.append(np.array([d.subtree_com[i.body["pelvis"]] for i in self.idx]))
            ph.append(self.phase.copy())
            stn.append(self.stance.copy())
            qp.append(np.array([d.qpos[i.qpos] for i in self.idx]))
            qr.append(qrefs)
            cur = np.array([[d.geom_xpos[self.foot_geom[c][s]] for s in SIDES] for c in range(self.n)])
            touch = np.array([[d.sensordata[i.sensor_adr[f"{s}_foot_touch"][0]] > self.config.contact_force_N
                               for s in SIDES] for i in self.idx])
            v = np.linalg.norm((cur - prev_feet)[..., :2], axis=-1) / self.dt  # (n, 2)
            v = v[~self.fell]
            tt = touch[~self.fell]
            slip_sum += float(v[tt].sum())
            slip_n += int(tt.sum())
            prev_feet = cur
            if callback is not None:
                callback(self)
            if stop_on_fall and self.fell.all():
                break
        wall = time.perf_counter() - wall0
        pel_a = np.stack(pel, axis=1)
        qp_a = np.stack(qp, axis=1)
        qr_a = np.stack(qr, axis=1)
        start = np.array([[p.x, p.y] for p in self.poses])
        dist = np.linalg.norm(pel_a[:, -1, :2] - start, axis=-1)
        sim_t = T[-1] if T else 0.0
        # pelvis horizontal path length (a turning style walking a circle counts), from the start pose
        track = np.concatenate([start[:, None, :], pel_a[:, :, :2]], axis=1)
        path = np.linalg.norm(np.diff(track, axis=1), axis=-1).sum(axis=1)  # (n,)
        metrics = {
            "seconds": float(sim_t),
            "fell": bool(self.fell.any()),
            "fall_time_s": None if not self.fell.any() else float(np.nanmin(self.fall_time)),
            "distance_m": float(dist.mean()),
            "mean_speed_mps": float(dist.mean() / max(sim_t, 1e-9)),
            "path_length_m": float(path.mean()),
            "path_speed_mps": float(path.mean() / max(sim_t, 1e-9)),
            # like for like with path_speed_mps: the clip root's path per second (a turn's arc)
            "reference_speed_mps": self.caps.path_speed_mps,
            "reference_chord_speed_mps": self.caps.speed_mps,  # its cycle's start-to-end displacement
            "crab_deg": crab_angle_deg(pel_a, np.stack(yw, axis=1), int(round(self.ref.period_s / self.dt))),
            "tracking_rmse_rad": float(np.sqrt(np.mean((qp_a - qr_a) ** 2))),
            "foot_slip_mps": float(slip_sum / max(slip_n, 1)),
            "realtime_factor": float(sim_t / max(wall, 1e-9)),
            "controller_share": float(self.controller_time / max(self.physics_time, 1e-12)),
            "physics_step_s": self.config.timestep,
            "control_period_s": self.dt,
            "n_characters": self.n,
        }
        return RolloutResult(np.array(T), pel_a, np.stack(com, axis=1), np.stack(ph, axis=1),
                             np.stack(stn, axis=1), qp_a, qr_a, self.fell.copy(), self.fall_time.copy(), metrics,
                             np.stack(yw, axis=1))


def crab_angle_deg(pelvis: np.ndarray, yaw: np.ndarray, window: int) -> float | None:
    """How far the body walks off where its pelvis points [deg], left positive: over the second half of
    the run, the direction of each ``window``-tick pelvis displacement (one gait cycle) minus the pelvis
    yaw averaged over that window, averaged on the circle over every window and character. pelvis (n, T, 3),
    yaw (n, T) [rad]. None when the second half is shorter than a window."""
    T = yaw.shape[1]
    k0 = T // 2
    if window < 1 or T - k0 <= window:
        return None
    yaw_u = np.unwrap(yaw, axis=1)
    csum = np.cumsum(yaw_u, axis=1)
    mean_yaw = (csum[:, k0 + window:] - csum[:, k0:T - window]) / window  # mean over ticks (k, k + window]
    disp = pelvis[:, k0 + window:, :2] - pelvis[:, k0:T - window, :2]
    off = np.arctan2(disp[..., 1], disp[..., 0]) - mean_yaw
    return float(np.degrees(np.arctan2(np.sin(off).mean(), np.cos(off).mean())))


def rollout(seconds: float = 10.0, clip: str = "walk", gains: BalanceGains | None = None,
            config: WalkerConfig = WalkerConfig(), seed: int | None = 0, init_noise: float = 0.0,
            n_characters: int = 1, stop_on_fall: bool = True, reference: str = "cpg") -> RolloutResult:
    """Headless rollout of the physics walker: ``reference="cpg"`` (the live synergy CPG in the style
    ``clip``, the default) or ``"clip"`` (the clip's spline; a shipped name or a file)."""
    from synergait.controllers.cpg_reference import make_reference

    ref = make_reference(reference, clip)
    walker = PhysicsWalker(ref, gains, n_characters=n_characters, config=config, seed=seed, init_noise=init_noise)
    return walker.run(seconds, stop_on_fall=stop_on_fall)
