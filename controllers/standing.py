"""Standing balance, gait termination and gait initiation for the physics walker.

The walker (:class:`synergait.controllers.physics.PhysicsWalker`) keeps one mode per character
(:data:`WALKING`, :data:`STOPPING`, :data:`STANDING`, :data:`STARTING`); its walking tick serves
``WALKING`` and ``STOPPING``, this module the other two. The sequence:

* ``set_command(speed=0)`` -> ``STOPPING``: the walking tick walks on unchanged (``stop_speed_scale``
  1, ``stop_sag`` 0: the stopping step is an ordinary walking step, so the closing step starts from the
  gait's own touch-down state whenever the command came: mid-swing, right after a touch-down or in
  double support). Braking the step in progress (desired speed 0, a capture-point landing) made the
  state at the closing step depend on the moment of the command: 5 of 24 stop moments stood.
* At a touch-down whose capture point lies within ``close_xi_max`` ahead of the landed foot's centre
  (that foot can brake the body alone; else one more walking step, at most ``close_wait_steps``) ->
  ``STANDING``, closing step (:data:`CLOSING`): single support on the foot that just landed; the centre
  of mass is braked over it by the ankle strategy, and the rear foot swings to beside it
  (``stance_width`` apart across the heading, ahead by the capture point's lead beyond ``capture_ok``).
  The standing frame's heading is the direction of travel at the stop (:meth:`Standing.observe`: the
  centre-of-mass velocity low-passed over ``travel_tau_s``; under heading commands the walker walks off
  its command by a drift angle), fixed while standing; the pelvis yaw target goes from its yaw at the
  stop to it over ``yaw_blend_s``, the support hips' yaw offset clamped to ``yaw_max`` (a support foot
  twisted off its grip spun on the floor). At its touch-down -> double support (:data:`DOUBLE`): the
  centre-of-mass target moves over ``shift_s`` to the rest point (:meth:`Standing._rest_point`, the
  centre of mass held within the feet), the support knees from ``step_support_knee`` to ``knee`` over
  ``knee_blend_s`` (with the feet more than ``stagger_max`` apart along the heading, onto the front
  foot, and the rear one closes up in a second step).
* Recovery step: in double support, a capture point beyond the feet's support rectangle by
  ``recover_margin`` starts a step of the foot that can catch it (rear foot forward, front foot back,
  outer foot sideways) onto it (:meth:`Standing._recovery_foot`), then double support again.
* Turning on the spot: a standing character with a heading command (``set_command(yaw=...)``, the steering's
  target) more than ``turn_deadband`` off its standing heading turns by pairs of steps, each pair once its centre
  of mass is slower than ``turn_rest_speed`` (with ``close_speed``'s 0.18 m/s 2 of 51 turns commanded within a
  second of a stop fell in the crowd's walker configuration, 1 with it): the standing heading turns by at most
  ``turn_step``, the centre-of-mass target moves onto the foot away from the turn over
  ``turn_shift_s`` (until the capture point is within ``turn_over_m`` of it, at most ``turn_shift_max_s``),
  the foot on the turn's side steps to beside it in the new frame with its toe along the new heading, the
  weight moves onto it the same way and the other foot closes up; the pelvis yaw follows over
  ``turn_yaw_blend_s``, the swing hip's yaw offset clamped to ``turn_swing_yaw_max`` (unclamped, the swing
  foot's turn twisted the support foot on the floor and the character spun). About 0.3 rad in 2.4 s.
  The first pair after any other step (a stop's closing step, a recovery step, a pair cut short) waits until
  ``turn_settle_s`` into the double support; the next pairs of a turn follow at ``shift_s`` as before.
  Without a heading command nothing turns (``bench stop`` is unchanged); ``turn_step`` 0 switches it off.
* ``set_command(speed>0)`` from standing (settled: ``start_settle_s`` into double support and slower
  than ``close_speed``; not within a turning pair; the commanded heading within ``turn_start_max`` of the
  standing heading, else it turns on the spot first) -> ``STARTING`` (:data:`SHIFT`): the centre-of-mass target
  moves over the first stance foot (and ``start_lead_m`` ahead of it) over ``start_shift_s``, the
  weight shift of gait initiation; then the walking tick takes over with that foot in stance, its
  phase at the foot's strike (the first step of the other foot). A stop commanded within ``stop_min_walk_s``
  of that first step is held until that time has passed (the walker walks on in ``WALKING``, with its lateral
  drift correction; ``PhysicsWalker.set_command``).
  Both waits are for commands that come and go, as a crowd or an animator gives them (``bench stop_go``:
  random stop / go schedules with heading changes; without them 20 of 32 fell, with them 6).

Balance law (:func:`stand_control`, array functions over characters ``(n, ...)``):

* ankle strategy -- each support ankle's servo target is its angle plus a PD of the centre-of-mass
  error from its target and of its velocity (heading frame), clamped: through the ankle servo's
  stiffness this is an ankle torque ``kp_servo (k_p e + k_d v)`` (``k_p`` above ``m g / kp_servo``,
  else gravity wins);
* hip strategy -- where the capture point ``xi = e + v / omega0`` (``omega0 = sqrt(g / h)``) leaves
  ``hip_reach`` of the target, the pelvis pitch target bends at the hips by ``hip_gain`` x the excess
  (clamped): the trunk's rotation pushes the legs the other way (``hip_gain`` is 0 in the shipped
  gains: at 2.0 the stop of ``bench stop`` fell);
* lateral, in double support: the hips also take the ankle offset, opposite (``parallel``), so the legs
  lean sideways as a parallelogram with the pelvis level; the vertical weight share moves toward the
  foot the capture point heads for (``share_gain``);
* the support hips hold the pelvis's world attitude (their servo target is their angle plus the
  pelvis's attitude error: a PD at the hip servo's gains), the support knees bent so that both hips
  stand at one height (:func:`support_knees`: ``knee`` for vertical legs, lower for a staggered
  stance), the support feet held level, the swing leg moves its
  foot along a smooth path by rigid rotation about the hip with a knee lift, its foot levelled;
* motors: gravity compensation on every hinge but the support legs', the body weight carried through
  the support legs' Jacobian transpose in proportion to their share.

Why the CPG's amplitude (and not the point attractor or a learned idle style): the thesis' crowd
characters come to rest by fading the synthesis amplitude to zero (``controllers/scenarios/world.py``'s
``fade``), which leaves the style's mean posture and keeps the oscillators running, so a restart is
the same CPG walking on with its amplitude faded back in, at the phase the walking tick resets it to.
The point attractor drives the one-shot arm movement only, and the model has no idle style. The
mean posture is used for the upper body (arms, chest, neck); the legs do not take the CPG's mean
leg pose: it is the average of a stride (knees bent 0.55 rad, feet 0.2 rad toe-down), not a stance,
so the support legs take the symmetric bend ``knee`` with the feet level.

Only actuators, gravity and contacts move the characters: nothing here touches the free joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from .balance import GRAVITY, gravity_compensation, pelvis_angles, smoothstep, to_heading, wrap
from .errors import ControllerError, check_config_numbers

#: per-character modes of the walker
WALKING, STOPPING, STANDING, STARTING = 0, 1, 2, 3
MODE_NAMES = ("walking", "stopping", "standing", "starting")
#: phases of the standing controller (STANDING: CLOSING then DOUBLE; STARTING: SHIFT)
DOUBLE, CLOSING, SHIFT = 0, 1, 2


class StandingGainsError(ControllerError, ValueError):
    """A StandingGains field that cannot be used; the message names it."""


#: StandingGains fields that must not be negative (a negative turn step or deadband turns the wrong way or never
#: ends; a negative wait is no wait and reads as a mistake)
NON_NEGATIVE_GAINS = frozenset({"turn_step", "turn_deadband", "turn_start_max", "turn_yaw_blend_s",
                                "turn_rest_speed", "turn_shift_s", "turn_over_m", "turn_shift_max_s",
                                "turn_swing_yaw_max", "turn_settle_s", "stop_min_walk_s"})


@dataclass(frozen=True)
class StandingGains:
    # values: `python -m synergait.controllers.standing_tuning --evals 120 --stops 5 7.3 10 --workers 2`, then
    # `--evals 80 --drift-weight 2 --sigma 0.05` and `--evals 96 --stops 3 4.5 6 7.3 8.6 10 11.3 12.6
    # --drift-weight 2 --sigma 0.08`, each from the previous best, on the shipped walking gains
    # (docs/tuning/standing-gains-stand3.json, -stand4.json); the rest hand-set (stop_sag, stop_speed_scale and
    # the gains from yaw_blend_s on: by the touch-down scan and the 24 stop moments of the standing branch)
    stop_speed_mps: float = 0.05  # a speed command at or below this stops the walker [m/s]
    knee: float = -0.2949  # support knee angle when standing [rad] (negative is flexion)
    pelvis_pitch: float = -0.2  # pelvis pitch target [rad] (forward positive)
    # ankle strategy: ankle servo target offset per metre of COM error and per m/s of COM velocity
    ankle_kp_sag: float = 6.0  # [rad/m] (4.112 tuned before the standing branch: drift up to 0.09 m)
    ankle_kd_sag: float = 2.0  # [rad s/m] (1.849)
    ankle_kp_lat: float = 3.61
    # 1.029 tuned; 2.5 since the walking stance ankle lets go of the clip's roll (BalanceGains.stance_ankle_roll_free):
    # the closing step then starts with more lateral sway and 1.029 let 3 of 24 stop moments drift 5.3-5.6 cm
    # standing (2.0: 1 of 25, 3.0 / 3.5: 2 of 25)
    ankle_kd_lat: float = 2.5
    ankle_max: float = 0.3287  # clamp of the ankle offset [rad]
    parallel: float = 1.0  # share of the lateral ankle offset also applied (opposite) to the support hips
    # hip strategy: pelvis pitch offset per metre of capture point beyond hip_reach [rad/m]; small: with
    # 2.0 the walker fell in `bench stop` (the pelvis bending forward with a forward capture point carried
    # the COM further forward in double support)
    hip_gain: float = 0.001303
    hip_reach: float = 0.06  # [m]
    hip_max: float = 0.35  # [rad]
    # double support: the weight moves toward the foot the capture point heads for, by this x its
    # offset from the COM target along the line between the feet (in units of that line's length)
    share_gain: float = 1.652
    share_min: float = 0.2  # neither foot carries less than this share in double support (it would lift)
    weight_support: float = 1.0  # body weight carried through the support legs' Jacobian transpose (fraction)
    stance_width: float = 0.2293  # distance of the two feet's centres after a closing step [m] (hip width 0.17)
    # closing step of gait termination
    step_s: float = 0.4765  # duration of the swing [s]
    step_lift: float = 0.8793  # swing knee flexion at mid-swing [rad]
    step_reach_knee: float = 0.0  # swing knee angle at the swing's end [rad]: the foot reaches for the floor
    step_support_knee: float = -0.5738  # support knee during a closing step [rad]
    step_track: float = 0.4759  # fraction of the swing foot's path error corrected per tick
    step_min_fraction: float = 0.6  # its touch-down counts after this fraction of the swing
    shift_s: float = 0.2  # after the closing step the COM target moves to the feet's middle over this [s]
    # the closing step lands ahead of beside-the-stance-foot by the capture point's lead over the stance
    # foot's centre beyond capture_ok (up to step_max): a fast stop brakes with a longer last step; the
    # feet then stand staggered and, beyond stagger_max, the rear foot closes up in a second step
    capture_ok: float = -0.009788  # [m] (negative: past the capture point)
    step_max: float = 0.4944  # [m]
    stagger_max: float = 0.3  # [m]
    # the stopping step (the walking tick's last) lands this x the inverted pendulum's capture step
    # v sqrt(h/g + v^2/(4 g^2)) ahead of the COM (at least where the walking placement puts it); 0: off
    stop_sag: float = 0.0
    # the stopping step's desired speed in the walking tick's feedback, x the walking speed; 1: an ordinary
    # walking step (with 0 and stop_sag 0.96, a braking step, 5 of 24 stop moments stood: its state at the
    # closing step depended on when the command came, mid-swing braking changed the foot's target late)
    stop_speed_scale: float = 1.0
    close_speed: float = 0.1801  # a closing step starts once the COM is slower than this [m/s]
    fade_s: float = 0.6  # the CPG's synthesis amplitude fades out (stop) or in (start) over this [s]
    # gait initiation: the COM target moves over the first stance foot (this share of the way from
    # the middle) and start_lead_m ahead, over start_shift_s, then the walking tick takes over
    start_shift_s: float = 0.6
    start_share: float = 0.8
    start_lead_m: float = 0.03
    start_foot: float = 0.0  # first stance foot: 0 left, 1 right
    travel_tau_s: float = 0.25  # low pass of the direction of travel (Standing.observe) [s]
    start_settle_s: float = 0.4  # a start waits this long into the double support [s] and for close_speed
    # recovery step: in double support, once the capture point leaves the feet's support rectangle (heading
    # frame, the foot boxes' extent) by more than recover_margin, a step of the foot that can catch it (the
    # rear one forward, the front one back, the outer one sideways) to where it lands on the capture point
    # (forward by its lead beyond capture_ok, within step_max; sideways out to recover_width_max from the
    # stance foot); not within recover_wait_s of the double support's start (the landing's transient).
    # A recovery step is quicker and lower than a closing step (recover_step_s, recover_lift), its foot path
    # reaches the target early (recover_reach) and lands late (recover_min_fraction), beyond the capture point
    # (recover_sag_extra): as a closing step it landed halfway to a diverging capture point and 18-20 N s
    # forward fell after 4-5 steps. These nine by `python -m synergait.controllers.standing_tuning --evals 96
    # --popsize 8 --sigma 0.15 --stops 5 7.3 10 --pushes 20 26 32 --drift-weight 2 --params recover_step_s
    # recover_lift recover_sag_extra recover_reach recover_min_fraction recover_width_max recover_margin
    # recover_lat_extra step_track --workers 2` (session 9, evaluation 92, docs/tuning/standing-gains-push1.json)
    # from a hand-set start, step_track kept at 0.4759 (the run's 0.567 let one of 25 stop moments drift 6.6 cm):
    # `bench push --standing` 16.9 / 17.8 / 26.3 / 26.3 N s -> 25.8 / 34.7 / 26.7 / 26.3 (fwd / back / left / right)
    recover_margin: float = 0.0  # [m]
    recover_wait_s: float = 0.05  # [s]
    recover_lat_extra: float = 0.0276  # the sideways step lands this much beyond the capture point [m]
    recover_width_max: float = 0.4414  # [m]
    recover_step_s: float = 0.2759  # duration of a recovery step's swing [s]
    recover_lift: float = 0.6921  # a recovery step's swing knee flexion at mid-swing [rad]
    recover_sag_extra: float = 0.0707  # a recovery step lands this much beyond the capture point, along the heading [m]
    recover_reach: float = 0.595  # a recovery step's foot path reaches its target by this fraction of the swing
    recover_min_fraction: float = 0.8906  # a recovery step's touch-down counts after this fraction of the swing
    # after a closing step the support knees go from step_support_knee to knee over this [s] (a jump
    # straightened the legs at once: the body popped up and unloaded its feet)
    knee_blend_s: float = 0.5
    # the support hips turn the pelvis from its yaw at the stop (the gait's yaw swing: up to 0.3 rad off the
    # heading at a touch-down) to the heading over this [s] (at once: a twist while braking)
    yaw_blend_s: float = 1.0
    # clamp of the support hips' yaw servo offset [rad] (x the hip servo's 500 Nm/rad: 20 Nm): unclamped, a
    # 0.1 rad pelvis yaw error twisted the support foot off its grip (it spun 1.6 rad in a closing step)
    yaw_max: float = 0.04
    # the stop begins (the closing step) at a touch-down where the capture point lies at most close_xi_max
    # ahead of the landed foot's centre (within its toe: that foot can brake the body alone); at another the
    # walker walks one more step, at most close_wait_steps of them (then it closes wherever it is)
    close_xi_max: float = 0.085  # [m]
    close_wait_steps: int = 3
    # turning on the spot: a standing character whose commanded heading (the walker's steering target) lies more
    # than turn_deadband from its standing heading turns by pairs of steps, the foot on the turn's side first,
    # each pair by at most turn_step [rad]; the pelvis yaw follows over turn_yaw_blend_s [s]. 0: never turns
    turn_step: float = 0.3
    turn_deadband: float = 0.15
    # a walk command sets off at once when the commanded heading is within turn_start_max [rad] of the standing
    # heading (the walking gait turns the rest); beyond, the character turns on the spot first
    turn_start_max: float = 0.5
    turn_yaw_blend_s: float = 0.6
    turn_rest_speed: float = 0.06  # a turning pair starts once the centre of mass is slower than this [m/s]
    # before each turning step the centre-of-mass target moves onto the stance foot over turn_shift_s [s]; the foot
    # lifts once the capture point is within turn_over_m [m] of the stance foot's centre (or turn_shift_max_s [s] on)
    turn_shift_s: float = 0.4
    turn_over_m: float = 0.04
    turn_shift_max_s: float = 1.0
    # clamp of a turning step's swing hip yaw servo offset [rad]: unclamped, the swing foot's turn twisted the
    # support foot on the floor
    turn_swing_yaw_max: float = 0.08
    # the first turning pair after any other step (the stop's closing step, a recovery step) waits this long into
    # the double support [s]: a pair begun 0.4 s after a stop landed its first foot short of the floor and the
    # weight moved onto it (`bench stop_go` seeds 0-31, with stop_min_walk_s: 0 s 7 of 32 fell, the crowd's
    # walker 4; 2 s 6 and 2)
    turn_settle_s: float = 2.0
    # a stop commanded within this long of gait initiation's first step [s] is held until it has passed (a stop
    # in the first steps of a walk started from standing fell into recovery steps; `bench stop_go` seeds 0-15,
    # with turn_settle_s: 0 / 1.5 / 2.5 / 3.5 s: 7 / 3 / 4 / 4 of 16 fell, the crowd's walker - / 4 / 1 / -)
    stop_min_walk_s: float = 2.5
    # after the closing step the centre-of-mass target goes to the capture point, held within the feet
    # (Standing._rest_point; 0.5 and 0: the feet's middle)
    rest_share_min: float = 0.25
    rest_lead_max: float = 0.05  # [m]
    rest_capture: float = 0.0  # the rest point: the centre of mass (0) ... its capture point (1)

    def __post_init__(self) -> None:
        """Every number finite, the turning gains and the waits not negative; else StandingGainsError naming the
        field."""
        check_config_numbers(self, NON_NEGATIVE_GAINS, StandingGainsError)


class StandInputs(NamedTuple):
    """What one standing tick reads, per character (n first); world frame unless noted."""

    q: np.ndarray  # (n, H) hinge angles [rad]
    posture: np.ndarray  # (n, H) the CPG's targets (amplitude faded: the mean posture) [rad]
    R: np.ndarray  # (n, 9) pelvis rotation
    com: np.ndarray  # (n, 3)
    comv: np.ndarray  # (n, 3)
    feet: np.ndarray  # (n, 2, 3) foot geom centres, left and right
    feet_R: np.ndarray  # (n, 2, 9) foot rotations
    ankles: np.ndarray  # (n, 2, 3) ankle joint positions (foot bodies)
    hips: np.ndarray  # (n, 2, 3) hip anchors
    heading: np.ndarray  # (n,) the walking heading [rad]
    support: np.ndarray  # (n, 2) share of the body weight each foot carries (0 for a swing foot)
    com_target: np.ndarray  # (n, 2) [m]
    swing: np.ndarray  # (n,) int: the swinging foot, -1 none
    swing_want: np.ndarray  # (n, 2) the swing foot's path point now [m]
    swing_target: np.ndarray  # (n, 2) where the swing foot lands [m]
    swing_progress: np.ndarray  # (n,) fraction of the swing done
    axes: np.ndarray  # (n, H, 3) hinge axes
    anchors: np.ndarray  # (n, H, 3)
    subtree_com: np.ndarray  # (n, H, 3)
    gc_weight: np.ndarray  # (n, H) subtree mass x g per hinge (gravity compensation; masked here)
    jac: np.ndarray  # (n, 2, 3, 7) translational Jacobian of each foot's ankle point, that leg's dofs
    knee: np.ndarray | None = None  # (n,) support knee bend (None: step_support_knee closing, else knee) [rad]
    pelvis_yaw: np.ndarray | None = None  # (n,) the support hips' pelvis yaw target (None: the heading) [rad]
    lift: np.ndarray | None = None  # (n,) the swing knee's flexion at mid-swing (None: step_lift) [rad]
    swing_yaw_max: np.ndarray | None = None  # (n,) clamp of the swing hip's yaw servo offset (None: none) [rad]


def capture_point(e, v, h):
    """Capture point (n, 2) from the target [m]: ``e + v / omega0``, ``omega0 = sqrt(g / h)``."""
    return e + v / np.sqrt(GRAVITY / np.maximum(h, 0.3))[:, None]


def support_knees(hips, ankles, support, thigh: float, shin: float, knee: float):
    """Knee angles (n, 2) [rad] (negative is flexion) that put each support leg's hip at one height
    above its ankle: the height of a vertical leg bent at ``knee``, lowered where a leg's horizontal
    hip-to-ankle offset would need more than its full length (a staggered stance). ``support`` (n, 2)
    > 0 marks support legs; the others get ``knee``."""
    reach = thigh + shin - 0.002  # [m] short of straight (a straight knee has no leverage)
    h0 = np.sqrt(thigh * thigh + shin * shin + 2.0 * thigh * shin * np.cos(knee))  # knee: scalar or (n, 1)
    horiz2 = np.sum((hips[..., :2] - ankles[..., :2]) ** 2, axis=-1)  # (n, 2)
    h_max = np.sqrt(np.maximum(reach * reach - horiz2, 0.01))
    h = np.minimum(np.reshape(h0, (-1,)), np.where(support > 0, h_max, np.inf).min(axis=1))[:, None]  # (n, 1)
    L2 = np.minimum(horiz2 + h * h, reach * reach)
    cos_k = np.clip((L2 - thigh * thigh - shin * shin) / (2.0 * thigh * shin), -1.0, 1.0)
    return np.where(support > 0, -np.arccos(cos_k), knee)


def stand_control(g: StandingGains, x: StandInputs, limbs, mass: float, thigh: float = 0.421, shin: float = 0.41):
    """Servo targets and motor torques (n, H), (n, H) of one standing tick (see the module docstring);
    ``thigh``, ``shin`` [m]: the leg's segment lengths (hip to knee, knee to ankle)."""
    n = x.q.shape[0]
    q = x.q
    tgt = x.posture.copy()
    yaw, pitch, roll = pelvis_angles(x.R)
    e = to_heading(x.heading, x.com[:, :2] - x.com_target)
    v = to_heading(x.heading, x.comv)
    h = x.com[:, 2] - x.feet[:, :, 2].mean(axis=1)
    xi = capture_point(e, v, h)
    excess = np.sign(xi[:, 0]) * np.maximum(np.abs(xi[:, 0]) - g.hip_reach, 0.0)
    pitch_d = g.pelvis_pitch + np.clip(g.hip_gain * excess, -g.hip_max, g.hip_max)
    d_ank_y = np.clip(g.ankle_kp_sag * e[:, 0] + g.ankle_kd_sag * v[:, 0], -g.ankle_max, g.ankle_max)
    d_ank_x = -np.clip(g.ankle_kp_lat * e[:, 1] + g.ankle_kd_lat * v[:, 1], -g.ankle_max, g.ankle_max)
    tau = gravity_compensation(x.axes, x.anchors, x.subtree_com, x.gc_weight)
    closing = x.swing >= 0
    support = x.support.copy()
    u = x.feet[:, 1, :2] - x.feet[:, 0, :2]  # left to right foot
    xi_w = capture_point(x.com[:, :2] - x.com_target, x.comv[:, :2], h)
    p = np.sum(xi_w * u, axis=1) / np.maximum(np.sum(u * u, axis=1), 1e-4)
    a = np.clip(support[:, 1] + g.share_gain * p, g.share_min, 1.0 - g.share_min)
    support[~closing] = np.stack([1.0 - a, a], axis=1)[~closing]
    # the support knees set one hip height for both legs; in a closing step the swing foot's target counts
    # as a support point, so that the support leg crouches enough for the swing leg to reach the floor
    ank = x.ankles.copy()
    ank[closing, x.swing[closing], :2] = x.swing_target[closing]
    bend = np.where(closing, g.step_support_knee, g.knee) if x.knee is None else x.knee
    knees = support_knees(x.hips, ank, np.ones((n, 2)), thigh, shin, bend[:, None])
    for s in (0, 1):
        hy, hx, hz = limbs.hip[s]
        kn, ay = limbs.knee[s], limbs.ankle_y[s]
        ax, az = ay + 1, ay + 2
        swing = x.swing == s
        sup = ~swing
        # support leg: hips hold the pelvis attitude, knee bent, ankles balance the COM
        tgt[sup, hy] = q[sup, hy] + (pitch[sup] - pitch_d[sup])
        # (in double support the lateral ankle offset also rolls the thighs the other way: the legs lean
        # sideways as a parallelogram with the pelvis level, moving the body by the friction at both
        # feet, beyond what the feet's narrow support polygons let an ankle torque do; not sagittally,
        # where the knees break the parallelogram and the pelvis would pitch instead)
        par = np.where(closing, 0.0, g.parallel)[sup]
        tgt[sup, hx] = q[sup, hx] + roll[sup] - par * d_ank_x[sup]
        yaw_d = x.heading if x.pelvis_yaw is None else x.pelvis_yaw
        tgt[sup, hz] = q[sup, hz] + np.clip(wrap(yaw[sup] - yaw_d[sup]), -g.yaw_max, g.yaw_max)
        tgt[sup, kn] = knees[sup, s]
        _, fp_s, fr_s = pelvis_angles(x.feet_R[:, s])  # a support foot is held level on the floor
        tgt[sup, ay] = q[sup, ay] - fp_s[sup] + d_ank_y[sup]
        tgt[sup, ax] = q[sup, ax] - fr_s[sup] + d_ank_x[sup]
        tgt[sup, az] = 0.0
        leg = limbs.leg[s]
        tau[np.ix_(sup, leg)] = 0.0  # no gravity compensation on a support leg: the weight support instead
        f = np.zeros((n, 3))
        f[:, 2] = support[:, s] * g.weight_support * mass * GRAVITY
        tau[:, leg] -= np.einsum("nj,njk->nk", f, x.jac[:, s])
        if swing.any():
            foot, hip = x.feet[swing, s], x.hips[swing, s]
            err = to_heading(yaw[swing], (x.swing_want[swing] - foot[:, :2]) * g.step_track)
            l = to_heading(yaw[swing], foot - hip)
            down = np.maximum(hip[:, 2] - foot[:, 2], 0.2)
            dpitch = np.arctan2(l[:, 0] + err[:, 0], down) - np.arctan2(l[:, 0], down)
            droll = np.arctan2(l[:, 1] + err[:, 1], down) - np.arctan2(l[:, 1], down)
            prog = np.clip(x.swing_progress[swing], 0.0, 1.0)
            tgt[swing, hy] = q[swing, hy] - dpitch
            tgt[swing, hx] = q[swing, hx] + droll
            fyaw, fp, fr = pelvis_angles(x.feet_R[swing, s])
            dyaw = wrap(x.heading[swing] - fyaw)
            if x.swing_yaw_max is not None:
                dyaw = np.clip(dyaw, -x.swing_yaw_max[swing], x.swing_yaw_max[swing])
            tgt[swing, hz] = q[swing, hz] + dyaw
            lift = g.step_lift if x.lift is None else x.lift[swing]
            tgt[swing, kn] = (g.knee + (g.step_reach_knee - g.knee) * smoothstep(2.0 * prog - 1.0)
                              - lift * np.sin(np.pi * prog))
            tgt[swing, ay] = q[swing, ay] - fp
            tgt[swing, ax] = q[swing, ax] - fr
            tgt[swing, az] = 0.0
    return tgt, tau


def stand_pose(posture, hinge_index: dict, knee: float) -> np.ndarray:
    """A standing pose (H,) [rad]: the posture (the CPG's mean) for the upper body, the legs bent
    symmetrically at ``knee`` (hip and ankle pitch ``knee / 2`` each: hip over ankle, feet level),
    hip and ankle roll and yaw zero (feet side by side at hip width, parallel)."""
    q = np.array(posture, dtype=float)
    for s in ("left", "right"):
        for j in ("hip_x", "hip_z", "ankle_x", "ankle_z"):
            q[hinge_index[f"{s}_{j}"]] = 0.0
        q[hinge_index[f"{s}_knee"]] = knee
        q[hinge_index[f"{s}_hip_y"]] = 0.5 * knee
        q[hinge_index[f"{s}_ankle_y"]] = 0.5 * knee
    return q


def side_by_side(stance_foot, heading, side_sign, width: float):
    """Where the closing step puts the swing foot (n, 2): ``width`` beside the stance foot's centre,
    toward the swing side (``side_sign`` +1 left, -1 right of the heading)."""
    c, s = np.cos(heading), np.sin(heading)
    return stance_foot[:, :2] + (side_sign * width)[:, None] * np.stack([-s, c], axis=1)


def settled(touch, pelvis_speed, max_speed: float = 0.05):
    """(n,) bool: both feet down (touch (n, 2) bool) and the pelvis slower than ``max_speed`` [m/s]."""
    return touch.all(axis=1) & (pelvis_speed < max_speed)


class Standing:
    """The standing controller's per-character state for one walker, and its tick.

    ``walker`` is a :class:`~synergait.controllers.physics.PhysicsWalker` (read duck-typed: its model,
    data, index tables, heading and CPG reference; this module does not import it). The walker calls
    :meth:`begin_stop` when a stopping character's step has ended, :meth:`request` on speed commands
    and :meth:`tick` every control tick for its characters in ``STANDING`` / ``STARTING``; the tick
    hands a character back with ``walker._resume_walking(c, foot)`` after the weight shift."""

    def __init__(self, walker, gains: StandingGains | None = None):
        self.w = walker
        self.g = gains or StandingGains()
        ref = walker.ref
        self.hinge_index = {h: i for i, h in enumerate(ref.hinges)}
        self.live = bool(walker.caps.live)
        # the posture of a reference without a live CPG: its mean over a cycle (the CPG's amplitude-0 pose)
        grid = np.arange(64) / 64.0
        self.mean_posture = np.mean([np.asarray(ref.sample(float(p))[0], dtype=float) for p in grid], axis=0)
        m = walker.model
        self._gc = [ms * GRAVITY for ms in walker.subtree_mass]  # (H,) per character
        self._jac = np.zeros((3, m.nv))
        # segment lengths from the model: hip to knee (shin body's offset), knee to ankle (foot body's)
        body = walker.idx[0].body
        self.thigh = float(np.linalg.norm(m.body_pos[body["left_shin"]]))
        fg = walker.foot_geom[0]["left"]
        self.foot_half = (float(m.geom_size[fg][0]), float(m.geom_size[fg][1]))  # foot box half length, width [m]
        self.shin = float(np.linalg.norm(m.body_pos[body["left_foot"]]))
        self.reset()

    def reset(self) -> None:
        n = self.w.n
        self.kind = np.zeros(n, dtype=int)
        self.t0 = np.zeros(n)
        self.swing = np.full(n, -1)
        self.liftoff = np.zeros((n, 2))
        self.target = np.zeros((n, 2))
        self.share0 = np.full(n, 0.5)  # right foot's share of the COM target, from ...
        self.share1 = np.full(n, 0.5)  # ... to, over shift_s (start_shift_s when starting)
        self.lead0 = np.zeros(n)  # forward lead of the COM target [m], from / to
        self.lead1 = np.zeros(n)
        self.walk = np.zeros(n, dtype=bool)
        self.again = np.zeros(n, dtype=bool)  # a second closing step is due after the weight shift  # a walking speed is commanded
        self.amp = np.ones(n)  # the CPG's synthesis amplitude set by this controller
        self.stopped_at = np.full(n, np.nan)  # time the closing step's foot landed [s]
        self._pelvis = None
        self.recover = np.zeros(n, dtype=bool)  # the present step is a recovery step
        self.knee_from = np.full(n, self.g.knee)  # support knee bend at the double support's start [rad]
        self.recoveries = np.zeros(n, dtype=int)  # recovery steps taken
        self.yaw0 = np.zeros(n)  # pelvis yaw at the stop [rad]
        self.t_stop = np.full(n, -1e9)  # time of the stop (the closing step's start) [s]
        self.waited = np.zeros(n, dtype=int)  # steps a stopping character has walked on (begin_stop)
        self.vel_lp = np.zeros((n, 2))  # centre-of-mass velocity low-passed over travel_tau_s (observe) [m/s]
        self.heading = np.full(n, np.nan)  # the standing frame's heading, fixed at the stop [rad] (nan: walking)
        self.turn_left = np.zeros(n, dtype=int)  # the turning pair's stage: 3 shift, 2 first step, 1 second; 0 none
        self.turns = np.zeros(n, dtype=int)  # turning pairs taken
        self.turn_chain = np.zeros(n, dtype=bool)  # the last step that landed ended a turning pair
        self.walk_since = np.full(n, -np.inf)  # when each character last set off from standing [s]
        self.yaw_blend = np.full(n, self.g.yaw_blend_s)  # [s] the pelvis yaw's blend to the heading now

    # ------------------------------------------------------------------ transitions
    def share(self, c: int) -> tuple[float, float]:
        """(right foot's share of the COM target, its forward lead [m]) of character ``c`` now."""
        g, t = self.g, self.w.t
        span = (g.start_shift_s if self.w.mode[c] == STARTING else
                g.turn_shift_s if self.turn_left[c] in (1, 3) else g.shift_s)
        a = float(smoothstep((t - self.t0[c]) / max(span, 1e-6)))
        return self.share0[c] + (self.share1[c] - self.share0[c]) * a, self.lead0[c] + (self.lead1[c] - self.lead0[c]) * a

    def observe(self, dt: float | None = None) -> None:
        """Every ``dt`` [s] (default one control tick; the walker calls it with its outer loops, every
        ``WalkerConfig.outer_every`` ticks): the low-passed centre-of-mass velocity of every character, whose
        direction is its direction of travel (the gait's sway and yaw swing averaged out; under a heading
        command the walker walks off its commanded heading by a drift angle)."""
        w = self.w
        if self._pelvis is None:
            self._pelvis = np.array([i.body["pelvis"] for i in w.idx])
        a = min(1.0, (w.dt if dt is None else dt) / max(self.g.travel_tau_s, 1e-6))
        self.vel_lp += a * (w.data.subtree_linvel[self._pelvis, :2] - self.vel_lp)

    def heading_of(self, c: int) -> float:
        """The heading [rad] of character ``c``'s standing frame: fixed at its stop (its direction of
        travel then); else its direction of travel now (the pelvis's yaw when slower than 0.2 m/s)."""
        if not np.isnan(self.heading[c]):
            return float(self.heading[c])
        v = self.vel_lp[c]
        if math.hypot(v[0], v[1]) > 0.2:
            return math.atan2(v[1], v[0])
        R = self.w.data.xmat[self.w.idx[c].body["pelvis"]]
        return math.atan2(R[3], R[0])

    def begin_stop(self, c: int) -> None:
        """A step of stopping character ``c`` has landed: the closing step of its rear foot where the capture
        point is within ``close_xi_max`` of the landed foot (else it walks on, at most ``close_wait_steps``)."""
        if self.waited[c] < self.g.close_wait_steps and self._lead_of_capture(c) > self.g.close_xi_max:
            self.waited[c] += 1
            return
        self.waited[c] = 0
        self.heading[c] = self.heading_of(c)
        self.w.mode[c] = STANDING
        self._servos_on(c)
        R = self.w.data.xmat[self.w.idx[c].body["pelvis"]]
        self.yaw0[c] = math.atan2(R[3], R[0])
        self.t_stop[c] = self.w.t
        self.yaw_blend[c] = self.g.yaw_blend_s
        self.turn_left[c] = 0
        self._begin_closing(c, 1 - int(self.w.stance[c]))

    def _begin_closing(self, c: int, sw: int, recover: bool = False) -> None:
        """A closing step of foot ``sw`` (0 left, 1 right) to beside the other foot (:meth:`_aim`);
        ``recover``: a recovery step (to the capture point, any direction)."""
        self.kind[c] = CLOSING
        self.recover[c] = recover
        self.recoveries[c] += int(recover)
        self.swing[c] = sw
        self.t0[c] = self.w.t
        self.liftoff[c] = self._feet(c)[sw, :2]
        self.share0[c] = self.share1[c] = float(1 - sw)
        self.lead0[c] = self.lead1[c] = 0.0
        self._aim(c)

    def _turn_error(self, c: int) -> float:
        """The commanded heading (the walker's steering target, when it has one) less character ``c``'s
        standing heading [rad]; 0 without a heading command."""
        steer = getattr(self.w, "steering", None)
        if steer is None or not steer.commanded:
            return 0.0
        return float(wrap(steer.yaw_target[c] - self.heading[c]))

    def _begin_turn(self, c: int, err: float) -> None:
        """A pair of turning steps of character ``c`` by ``err`` [rad] clamped to ``turn_step``: the standing
        heading turns now, the foot on the turn's side steps first (beside the other in the new frame, its toe
        along the new heading), then the other closes up; the pelvis yaw follows over ``turn_yaw_blend_s``."""
        g = self.g
        R = self.w.data.xmat[self.w.idx[c].body["pelvis"]]
        self.yaw0[c] = math.atan2(R[3], R[0])
        self.heading[c] = float(wrap(self.heading[c] + float(np.clip(err, -g.turn_step, g.turn_step))))
        self.t_stop[c] = self.w.t
        self.yaw_blend[c] = g.turn_yaw_blend_s
        self.turn_left[c] = 3
        self.turns[c] += 1
        a, lead = self.share(c)  # the weight onto the foot away from the turn first
        self.kind[c] = DOUBLE
        self.t0[c] = self.w.t
        self.share0[c], self.lead0[c] = a, lead
        self.share1[c], self.lead1[c] = (1.0 if err > 0.0 else 0.0), 0.0

    def _turn_wait(self, c: int) -> float:
        """How long into the double support character ``c``'s next turning pair waits [s]: ``shift_s`` after the
        last pair's second step, at least ``turn_settle_s`` after any other step."""
        g = self.g
        return g.shift_s if self.turn_chain[c] else max(g.shift_s, g.turn_settle_s)

    def _shifted(self, c: int, foot: int) -> bool:
        """Character ``c``'s weight shift onto ``foot`` (0 left, 1 right) of a turning pair is done: ``turn_shift_s``
        passed and its capture point within ``turn_over_m`` of that foot's centre, or ``turn_shift_max_s`` passed."""
        g, w, d = self.g, self.w, self.w.data
        dt = w.t - self.t0[c]
        if dt < g.turn_shift_s:
            return False
        if dt >= g.turn_shift_max_s:
            return True
        pel = w.idx[c].body["pelvis"]
        f = self._feet(c)[foot]
        com, comv = d.subtree_com[pel], d.subtree_linvel[pel]
        xi = capture_point(com[None, :2], comv[None, :2], np.array([com[2] - f[2]]))[0]
        return float(np.hypot(*(xi - f[:2]))) <= g.turn_over_m

    def _swing_s(self, c: int) -> float:
        """Duration [s] of character ``c``'s present closing or recovery step's swing."""
        return self.g.recover_step_s if self.recover[c] else self.g.step_s

    def _aim(self, c: int) -> None:
        """The closing step's target: beside the stance foot, ahead by the capture point's lead beyond
        ``capture_ok`` (clamped to ``step_max``)."""
        w, g, d = self.w, self.g, self.w.data
        sw = self.swing[c]
        st = 1 - sw
        feet = self._feet(c)
        pel = w.idx[c].body["pelvis"]
        com, comv = d.subtree_com[pel], d.subtree_linvel[pel]
        h = self.heading_of(c)
        fwd = np.array([math.cos(h), math.sin(h)])
        xi = capture_point(com[None, :2], comv[None, :2], np.array([com[2] - feet[st, 2]]))[0]
        rec = bool(self.recover[c])
        ahead = (xi - feet[st, :2]) @ fwd - g.capture_ok
        if rec:  # a recovery step lands beyond the capture point
            ahead += math.copysign(g.recover_sag_extra, ahead)
        lead = float(np.clip(ahead, -g.step_max if rec else 0.0, g.step_max))
        side = 1.0 if sw == 0 else -1.0
        width = g.stance_width
        if rec:  # sideways out to the capture point
            lat = np.array([-fwd[1], fwd[0]])
            width = float(np.clip(side * ((xi - feet[st, :2]) @ lat) + g.recover_lat_extra, g.stance_width,
                                  g.recover_width_max))
        self.target[c] = side_by_side(feet[st][None], np.array([h]), np.array([side]), width)[0] + lead * fwd

    def _rest_point(self, c: int) -> tuple[float, float]:
        """(right foot's share, forward lead [m]) of the centre-of-mass target at character ``c``'s capture
        point, held within the feet: share in ``rest_share_min`` .. 1 - it along the line between the feet,
        lead within +-``rest_lead_max`` (where the body comes to rest by itself: less standing drift
        than moving it on to the feet's middle)."""
        w, g, d = self.w, self.g, self.w.data
        feet = self._feet(c)
        pel = w.idx[c].body["pelvis"]
        com, comv = d.subtree_com[pel], d.subtree_linvel[pel]
        xi = capture_point(com[None, :2], g.rest_capture * comv[None, :2], np.array([com[2] - feet[:, 2].mean()]))[0]
        u = feet[1, :2] - feet[0, :2]
        a = float(np.clip((xi - feet[0, :2]) @ u / max(float(u @ u), 1e-4), g.rest_share_min, 1.0 - g.rest_share_min))
        h = self.heading_of(c)
        lead = float(np.clip((xi - feet[0, :2] - a * u) @ np.array([math.cos(h), math.sin(h)]),
                             -g.rest_lead_max, g.rest_lead_max))
        return a, lead

    def _lead_of_capture(self, c: int) -> float:
        """How far [m] character ``c``'s capture point lies ahead of its stance foot's centre (heading)."""
        w, d = self.w, self.w.data
        st = int(w.stance[c])
        foot = self._feet(c)[st]
        pel = w.idx[c].body["pelvis"]
        com, comv = d.subtree_com[pel], d.subtree_linvel[pel]
        h = self.heading_of(c)
        xi = capture_point(com[None, :2], comv[None, :2], np.array([com[2] - foot[2]]))[0]
        return float((xi - foot[:2]) @ np.array([math.cos(h), math.sin(h)]))

    def _recovery_foot(self, c: int) -> int:
        """The foot (0 left, 1 right) that catches character ``c``'s capture point where it has left the
        feet's support rectangle by more than ``recover_margin``, else -1 (heading frame; the foot boxes'
        half length and width from the model)."""
        w, g, d = self.w, self.g, self.w.data
        feet = self._feet(c)
        pel = w.idx[c].body["pelvis"]
        com, comv = d.subtree_com[pel], d.subtree_linvel[pel]
        h = self.heading_of(c)
        fwd = np.array([math.cos(h), math.sin(h)])
        lat = np.array([-fwd[1], fwd[0]])
        xi = capture_point(com[None, :2], comv[None, :2], np.array([com[2] - feet[:, 2].mean()]))[0]
        f = (feet[:, :2] - xi) @ fwd  # feet from the capture point
        l = (feet[:, :2] - xi) @ lat
        hl, hw = self.foot_half
        ex_f = max(f.min() - hl, 0.0) - max(-f.max() - hl, 0.0)  # > 0: the capture point behind the feet
        ex_l = max(l.min() - hw, 0.0) - max(-l.max() - hw, 0.0)  # > 0: right of the feet
        if max(abs(ex_f), abs(ex_l)) <= g.recover_margin:
            return -1
        if abs(ex_l) > abs(ex_f):
            return 1 if ex_l > 0 else 0  # the outer foot steps out
        return int(np.argmax(f)) if ex_f > 0 else int(np.argmin(f))  # front foot back, rear foot forward

    def begin_standing(self, c: int) -> None:
        """Character ``c`` stands from the start (feet side by side)."""
        self.kind[c] = DOUBLE
        self.swing[c] = -1
        self.t0[c] = self.w.t - self.g.start_settle_s  # at rest already: it may set off at once
        self.share0[c] = self.share1[c] = 0.5
        self.lead0[c] = self.lead1[c] = 0.0
        self.amp[c] = 0.0
        self.knee_from[c] = self.g.knee
        R = self.w.data.xmat[self.w.idx[c].body["pelvis"]]
        self.heading[c] = math.atan2(R[3], R[0])
        self.w.mode[c] = STANDING
        self._servos_on(c)

    def request(self, walk) -> None:
        """Speed commands: ``walk`` (n,) bool, a walking speed is commanded."""
        self.walk[:] = walk
        self.waited[np.asarray(walk, dtype=bool)] = 0

    def _begin_start(self, c: int) -> None:
        g = self.g
        a, lead = self.share(c)
        f = int(g.start_foot)
        self.kind[c] = SHIFT
        self.t0[c] = self.w.t
        self.share0[c], self.lead0[c] = a, lead
        self.share1[c] = 0.5 + (f - 0.5) * g.start_share
        self.lead1[c] = g.start_lead_m
        self.w.mode[c] = STARTING

    def _servos_on(self, c: int) -> None:
        """Every servo of character ``c`` at the gain table's stiffness and damping (the walking
        tick turns the stance hip's stiffness off; it sets them again when it takes over)."""
        w = self.w
        idx, m = w.idx[c], w.model
        m.actuator_gainprm[idx.servo, 0] = w.kp
        m.actuator_biasprm[idx.servo, 1] = -w.kp
        m.actuator_biasprm[idx.servo, 2] = -w.kv
        w._servo_stance[c] = -1

    def _slow(self, c: int, speed: float | None = None) -> bool:
        """The centre of mass of character ``c`` moves slower than ``speed`` [m/s] (default ``close_speed``: a closing
        step may start)."""
        v = self.w.data.subtree_linvel[self.w.idx[c].body["pelvis"]]
        return math.hypot(v[0], v[1]) < (self.g.close_speed if speed is None else speed)

    def _feet(self, c: int) -> np.ndarray:
        d, fg = self.w.data, self.w.foot_geom[c]
        return np.array([d.geom_xpos[fg["left"]], d.geom_xpos[fg["right"]]])

    # ------------------------------------------------------------------ the tick
    def transitions(self, chars) -> None:
        """Mode and phase changes of characters ``chars`` (in STANDING / STARTING) before the tick."""
        w, g, d = self.w, self.g, self.w.data
        t = w.t
        touch_n = w.config.contact_force_N
        for c in chars:  # transitions
            mode, kind = w.mode[c], self.kind[c]
            if kind == CLOSING:
                sw = self.swing[c]
                prog = (t - self.t0[c]) / self._swing_s(c)
                down = d.sensordata[w._touch_adr[c][("left", "right")[sw]]] > touch_n
                if (down and prog > (g.recover_min_fraction if self.recover[c] else g.step_min_fraction)) or prog > 1.5:
                    feet = self._feet(c)
                    h = self.heading_of(c)
                    stagger = (feet[sw, :2] - feet[1 - sw, :2]) @ np.array([math.cos(h), math.sin(h)])
                    self.kind[c] = DOUBLE
                    self.t0[c] = t
                    self.swing[c] = -1
                    was_recovery, self.recover[c] = bool(self.recover[c]), False
                    self.knee_from[c] = g.step_support_knee
                    # staggered: the weight onto the front foot, then the rear foot closes up
                    self.again[c] = abs(stagger) > g.stagger_max
                    front = sw if stagger > 0 else 1 - sw
                    if self.turn_left[c] == 2:  # the first step of a turn: the weight onto it, the other foot follows
                        self.again[c], front = True, sw
                        self.turn_left[c] = 1
                    else:  # a pair's second step lets the next pair follow at once; any other step settles first
                        self.turn_chain[c] = self.turn_left[c] == 1 and not was_recovery
                        self.turn_left[c] = 0
                    self.share0[c], self.share1[c] = float(1 - sw), float(front)
                    self.lead0[c] = self.lead1[c] = 0.0
                    if not self.again[c]:  # the centre of mass comes to rest where its capture point is
                        self.share1[c], self.lead1[c] = self._rest_point(c)
                    self.stopped_at[c] = t
                else:
                    self._aim(c)
            elif kind == DOUBLE and t - self.t0[c] >= g.recover_wait_s and (rf := self._recovery_foot(c)) >= 0:
                self.again[c] = False
                self._begin_closing(c, rf, recover=True)
            elif kind == DOUBLE and self.turn_left[c] == 1 and self.again[c]:
                if self._shifted(c, int(round(self.share1[c]))):  # the turn's second step, once over the first
                    self.again[c] = False
                    self._begin_closing(c, 1 - int(round(self.share1[c])))
            elif kind == DOUBLE and self.turn_left[c] == 3:
                if self._shifted(c, int(round(self.share1[c]))):  # the turn's first step, once over the other foot
                    self.turn_left[c] = 2
                    self._begin_closing(c, 1 - int(round(self.share1[c])))
            elif kind == DOUBLE and self.again[c] and t - self.t0[c] >= g.shift_s and self._slow(c):
                self.again[c] = False
                self._begin_closing(c, 1 - int(round(self.share1[c])))
            elif (mode == STANDING and self.walk[c] and not self.again[c] and not self.turn_left[c]
                  and t - self.t0[c] >= g.start_settle_s and self._slow(c)
                  and abs(self._turn_error(c)) <= g.turn_start_max):
                self._begin_start(c)  # sets off once settled (a start straight out of a closing step fell)
            elif (mode == STANDING and kind == DOUBLE and not self.again[c] and not self.turn_left[c]
                  and g.turn_step > 0.0 and t - self.t0[c] >= self._turn_wait(c) and self._slow(c, g.turn_rest_speed)
                  and abs(err := self._turn_error(c)) > (g.turn_start_max if self.walk[c] else g.turn_deadband)):
                self._begin_turn(c, err)
            elif mode == STARTING and not self.walk[c]:
                a, lead = self.share(c)
                self.kind[c] = DOUBLE
                self.t0[c] = t
                self.share0[c], self.share1[c], self.lead0[c], self.lead1[c] = a, 0.5, lead, 0.0
                w.mode[c] = STANDING
            elif mode == STARTING and t - self.t0[c] >= g.start_shift_s:
                self.amp[c] = 1.0
                if self.live:
                    w.ref.cpg.set_amplitude(w.stride[c], np.array([c]))
                self.heading[c] = np.nan
                self.walk_since[c] = t
                w._resume_walking(c, int(g.start_foot))

    def tick(self, chars, q_live=None) -> np.ndarray:
        """The balance law for characters ``chars`` (int array, in STANDING / STARTING); writes their
        ctrl and returns their reference targets (len(chars), H)."""
        w, g, d = self.w, self.g, self.w.data
        # the CPG's amplitude: out while standing, in while starting
        goal = (w.mode[chars] == STARTING).astype(float)
        step = w.dt / max(g.fade_s, 1e-6)
        amp = self.amp[chars] + np.clip(goal - self.amp[chars], -step, step)
        if self.live and np.any(amp != self.amp[chars]):
            w.ref.cpg.set_amplitude(amp * w.stride[chars], chars)  # faded in to the walker's stride
        self.amp[chars] = amp
        x = self._inputs(chars, q_live)
        tgt, tau = stand_control(g, x, w.limbs, w.mass, self.thigh, self.shin)
        for k, c in enumerate(chars):
            idx = w.idx[c]
            d.ctrl[idx.servo] = tgt[k]
            d.ctrl[idx.motor] = tau[k]
        return x.posture

    def _inputs(self, chars, q_live) -> StandInputs:
        w, g, d, m = self.w, self.g, self.w.data, self.w.model
        n, H = len(chars), w.H
        q = np.empty((n, H))
        posture = np.empty((n, H))
        R = np.empty((n, 9))
        com = np.empty((n, 3))
        comv = np.empty((n, 3))
        feet = np.empty((n, 2, 3))
        feet_R = np.empty((n, 2, 9))
        ankles = np.empty((n, 2, 3))
        hips = np.empty((n, 2, 3))
        support = np.zeros((n, 2))
        com_target = np.empty((n, 2))
        swing = self.swing[chars].copy()
        want = np.zeros((n, 2))
        prog = np.zeros(n)
        axes = np.empty((n, H, 3))
        anchors = np.empty((n, H, 3))
        sub = np.empty((n, H, 3))
        gc = np.empty((n, H))
        jac = np.empty((n, 2, 3, 7))
        knee = np.empty(n)
        lift = np.where(self.recover[chars], g.recover_lift, g.step_lift)
        heading = np.array([self.heading_of(c) for c in chars])
        yaw_d = heading.copy()
        for k, c in enumerate(chars):
            idx, jnt = w.idx[c], w.jnt[c]
            pel = idx.body["pelvis"]
            q[k] = d.qpos[idx.qpos]
            posture[k] = q_live[c] if (self.live and q_live is not None) else self.mean_posture
            R[k] = d.xmat[pel]
            com[k] = d.subtree_com[pel]
            comv[k] = d.subtree_linvel[pel]
            feet[k] = self._feet(c)
            for s, side in enumerate(("left", "right")):
                fb = idx.body[side + "_foot"]
                feet_R[k, s] = d.xmat[fb]
                ankles[k, s] = d.xpos[fb]
                hips[k, s] = d.xanchor[jnt[w.hip[side][0]]]
                mujoco.mj_jac(m, d, self._jac, None, d.xpos[fb], fb)
                jac[k, s] = self._jac[:, idx.qvel[w.leg[side]]]
            axes[k] = d.xaxis[jnt]
            anchors[k] = d.xanchor[jnt]
            sub[k] = d.subtree_com[w.jbody[c]]
            gc[k] = self._gc[c]
            a, lead = self.share(c)
            if swing[k] >= 0:
                st = 1 - swing[k]
                support[k, st] = 1.0
                p = (w.t - self.t0[c]) / self._swing_s(c)
                prog[k] = p
                # a recovery step's foot reaches its target by recover_reach of the swing, before it may land
                # (recover_min_fraction): a path still on its way at touch-down landed short of the capture point
                sm = float(smoothstep(p / g.recover_reach if self.recover[c] else p))
                want[k] = self.liftoff[c] + (self.target[c] - self.liftoff[c]) * sm
                knee[k] = g.step_support_knee
            else:
                support[k] = (1.0 - a, a)
                b = float(smoothstep((w.t - self.t0[c]) / max(g.knee_blend_s, 1e-6)))
                knee[k] = self.knee_from[c] + (g.knee - self.knee_from[c]) * b
            h = heading[k]
            b = float(smoothstep((w.t - self.t_stop[c]) / max(self.yaw_blend[c], 1e-6)))
            yaw_d[k] = self.yaw0[c] + wrap(h - self.yaw0[c]) * b
            com_target[k] = (1.0 - a) * feet[k, 0, :2] + a * feet[k, 1, :2] + lead * np.array([math.cos(h), math.sin(h)])
        return StandInputs(q, posture, R, com, comv, feet, feet_R, ankles, hips, heading, support, com_target,
                           swing, want, self.target[chars].copy(), prog, axes, anchors, sub, gc, jac, knee, yaw_d,
                           lift, np.where(self.turn_left[chars] > 0, g.turn_swing_yaw_max, np.inf))


__all__ = ["WALKING", "STOPPING", "STANDING", "STARTING", "MODE_NAMES", "DOUBLE", "CLOSING", "SHIFT",
           "StandingGains", "StandingGainsError", "StandInputs", "capture_point", "stand_control", "stand_pose",
           "side_by_side", "settled", "Standing"]


#: [m/s] pelvis speed below which a stopped walker counts as at rest
SETTLE_SPEED = 0.05


def stop_and_restart(walker, walk_s: float, stand_s: float, restart_s: float, speed: float | None = None,
                     callback=None) -> dict:
    """Roll ``walker`` (one character, walking) through walk ``walk_s`` / speed 0 / stand ``stand_s`` /
    walk again ``restart_s`` and measure it: ``fell``, ``fall_time_s``, ``stop_time_s`` (from the stop
    command until both feet are down and the pelvis is slower than :data:`SETTLE_SPEED`), ``standing_drift_m``
    (pelvis path from then to the restart), ``restart_distance_m`` and the mode at the end. ``speed``: the
    restart command (default the reference's speed). ``callback(walker)`` after every tick."""
    dt = walker.dt
    k_stop = int(round(walk_s / dt))
    k_go = k_stop + int(round(stand_s / dt))
    k_end = k_go + int(round(restart_s / dt))
    speed = float(walker.caps.speed_mps if speed is None else speed)
    d, idx = walker.data, walker.idx[0]
    touch = [walker.idx[0].sensor_adr[f"{s}_foot_touch"][0] for s in ("left", "right")]
    prev = d.qpos[idx.qpos_root:idx.qpos_root + 2].copy()
    settled_k, drift, at_go = None, 0.0, None
    for k in range(k_end):
        if k == k_stop:
            walker.set_command(speed=0.0)
        if k == k_go:
            walker.set_command(speed=speed)
            at_go = d.qpos[idx.qpos_root:idx.qpos_root + 2].copy()
        walker.step()
        if callback is not None:
            callback(walker)
        xy = d.qpos[idx.qpos_root:idx.qpos_root + 2].copy()
        step = float(np.hypot(*(xy - prev)))
        prev = xy
        if k_stop <= k < k_go:
            if settled_k is None:
                down = all(d.sensordata[a] > walker.config.contact_force_N for a in touch)
                if down and step / dt < SETTLE_SPEED:
                    settled_k = k
            else:
                drift += step
        if walker.fell[0]:
            break
    fell = bool(walker.fell[0])
    end = d.qpos[idx.qpos_root:idx.qpos_root + 2]
    out = {"fell": fell, "fall_time_s": None if not fell else float(walker.fall_time[0]),
           "stop_time_s": None if settled_k is None else round((settled_k + 1 - k_stop) * dt, 3),
           "standing_drift_m": None if settled_k is None else round(drift, 4),
           "restart_distance_m": None if (fell or at_go is None) else round(float(np.hypot(*(end - at_go))), 3),
           "walk_s": walk_s, "stand_s": stand_s, "restart_s": restart_s, "restart_speed_mps": round(speed, 4),
           "mode_at_end": ("walking", "stopping", "standing", "starting")[int(walker.mode[0])]}
    return out
