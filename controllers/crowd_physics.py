"""Many-character scenarios with MuJoCo physics humanoids (``synergait crowd SCENARIO --physics``).

The characters are :class:`~synergait.controllers.physics.PhysicsWalker` humanoids in one scene,
driven by the live synergy CPG (:class:`~synergait.controllers.cpg_reference.CPGReference`, the
shipped model, one CPG character per humanoid) and the SIMBICON / Coros balance feedback. They
move only through their actuators: nothing is applied to any free joint, nothing is teleported,
the scene has no equality constraints. The characters' bodies collide with each other (MuJoCo
contacts filtered by contype / conaffinity codes, :mod:`synergait.mjcf.scene`; never within one
character); the metrics say so (``body_contact``) and report the touches (``body_contacts``: pairs
that touched, time in contact, deepest penetration, sampled every navigation tick) and what each fall
followed (``fall_causes``: a touch by a character still up, a fallen body walked into, or no touch). The navigation
still keeps the characters apart and the metrics count body-radius overlaps (``collisions``).
A scenario's columns stand in the scene as cylinders (videos and the viewer show them); with
``PhysicsLimits.column_bodies`` (``crowd --column-bodies``) the characters collide with them and
``body_contacts`` reports who touched one, else they are seen but not felt and ``column_collisions``
counts the walkers that walked through one.

Speed (``stop``): with a walker that can stand (:func:`walker_can_stand`: its ``can_stand``;
``stop = "auto"``, or ``"on"``) the navigation's speed factor s goes to the speed command,
down to 0: walking ``speed = v_ref cadence^2 s_lp`` (cadence from the scenario's pace, s_lp the factor
low-passed over ``cadence_tau_s`` like the cadence), not below the cadence floor's speed
``v_ref cadence_min^2`` (``walk_speed_floor``); speed 0, the heading command held, once s (falling
at once, rising over ``speed_rise_s``) is below ``stop_below``, until it is above ``go_above`` again;
and 0 once arrived (``can_stop``: the soldiers' rank halts); no stop before ``hold_s + stop_after_s``.
With today's walker (no standing) the factor joins the cadence, clipped at the cadence floor below,
as before: the walker fell at every speed command of 0.6 v_ref and lower (held after walking 3 s
at v_ref: 0.6, 0.4, 0.25, 0.1, 0).

The scenario logic is written once (:mod:`synergait.controllers.scenarios`, one module per kind);
:class:`PhysicsCrowd` is its physics backend (:class:`~synergait.controllers.scenarios.backend.Backend`):
the heading dynamics of eq. 5.7 (:class:`PhysicsNav` subclasses the kinematic
:class:`~synergait.controllers.scenarios.world.World` for its neighbour lists, heading rate,
turn-away, speed factor and the heading low pass) run on the pelvis positions of the *physics*
characters every ``nav_every`` control ticks; the walking heading ``theta`` and the pace become
``walker.set_command(yaw=..., speed=...)`` (cadence = sqrt(speed / reference speed), so speed =
v_ref pace^2). Music goes through the CPGReference's SynergyCPG (``ref.cpg.set_drive``), styles
through :meth:`PhysicsWalker.set_straight_style`, coupling through ``ref.cpg.set_coupling`` and the
eigenfrequencies (below), all after ``begin``. The walker steers by its own turn-style morph
(``WalkerConfig.cpg_turn_styles``).

Physics-mode limits (:class:`PhysicsLimits`, reported in the metrics under ``physics_limits``).
The balance gains are tuned on the walk style, walking straight and turning after 3 s; each limit
below was found by a run that fell without it (the numbers are the defaults):

* ``hold_s`` 2 s: walked straight at the nominal pace, no heading command (a turn in the start
  transient fells the walker).
* ``drift_compensation``: the physics walker walks off its commanded heading by a steady drift
  angle; :func:`calibrate` measures it per style at cadence 1 and ``cadence_max`` with a
  short one-character rollout (cached), and the command is ``theta - drift`` (blended by the style
  weights, interpolated in cadence). An online estimate was unstable (it took turn lag for drift).
  With the walker's lateral drift PI kept (``lateral_drift_kinds``) the drifts are small (walk +0.3 /
  +1.3 deg at cadence 1 / 1.1, walk_forward -6.5 / -7.6 deg); without it (lockstep) walk travels 38 deg
  left of its heading with the pelvis turned only 10 deg: a 28 deg crab.
* ``max_turn_rate`` 0.35 rad/s (the files: 1.2), ``heading_limit`` 30 deg off the scenario's
  direction of travel, ``heading_lowpass_cycles`` 0.4 (the kinematic low pass of one step cycle
  plus the walker's own lag overshot lane changes into the partner), ``lookahead_min_m`` 4 m (the
  folk dance's lane goal 2.3 m ahead demanded headings the walker overshoots).
* ``cadence_min`` 0.9 / ``cadence_max`` 1.1 on the eigenfrequency factor (pace x slow-down,
  low-passed over ``cadence_tau_s`` 1.5 s): 0.8 with 35 deg turns fell; walk_forward falls below its
  nominal cadence (``cadence_min_styles``); with the CPG-tuned gains (1.1 m/s at cadence 1) the hurry
  zone's step to 1.2 while the lanes close in felled 1-3 of 16 dancers, 1.1 and the 1.5 s low pass none.
  ``separation_scale`` 0.8 narrows the folk dance's lane swing (fewer sharp turns at the lane change). Slowing behind others (``slow_by = "step"``,
  shorter steps, in the files) is done by cadence: the CPG's step size is not changed.
* ``style_blend`` "hinges" (:class:`~synergait.controllers.physics.WalkerConfig`): the SynergyCPG's
  parameter morph (eq. 5.4) at intermediate weights (about 0.2 .. 0.75) fells the walker (the
  shipped model's styles differ by up to +-3 rad in their delays, so mid-morph poses are far from
  either style), the pure styles walk; in hinge space the blend walks at every weight. The turn
  styles ``turn_styles`` are blended by the heading error, at most ``turn_blend_max``; the folk
  dance's style change follows the scenario's ramp (``separate.style_ramp_s``, the same in both
  backends).
* Music (folk dance): ``music.tempo`` is relative to the *physics* gait's frequency at nominal
  cadence (:func:`calibrate`; the contact resets make the body's cycle slower than the CPG's
  eigenfrequency). The drive on Osc1 (``set_drive``) is capped at ``drive_gain_max`` 0.15 (0.4 and
  more fell walkers with the file's intra_k 1); the eigenfrequency correction of the file (``freq_gain``) does most of the
  locking. ``intra_k_min`` 5: the oscillators of a character follow its Osc1 more tightly
  (``coupling_k`` of the CPG) when music or other characters pull it.
* Coupling (lock-step): the file's Osc1 coupling at full gain (and at 0.2 of it) fells walkers (a
  diffusive pull at large phase errors shrinks the oscillators); physics mode scales it by
  ``coupling_scale`` (0: off) and applies the file's graph to the eigenfrequencies instead:
  ``pace_i = 1 + phase_freq_gain * sum_j K_ij sin(phase_j - phase_i) / sum_j K_ij``. The metrics
  report the file graph's certificate and, under ``physics_coupling``, what acted.
* ``personal_space_m`` 1.2 m: neighbours closer than this push the navigation heading away whatever
  their bearing (eq. 5.9 ignores side-by-side neighbours; physics partners drift into each other).
  ``emotion_cadence_tau_s`` 0.5 s: the head-on groups' slow-down acts faster (1.5 s for the others).
  ``emotion_personal_space_m`` 2.0 m for the head-on groups (most of their falls came within a second of
  a body touch): with the stride below 0 / 0 / 4 of 12 fell over seeds 0-2 (1.2 m: 6 / 4 / 4; 1.6 and
  2.4 m: more). 2.0 m for every kind let 2-4 of the 16 folk dancers fall after 50 s (its hurry and
  re-sync zones).
* Without a standing walker (``stop``) an arrived character walks on along its heading; arrival
  counts within ``nav.arrive_radius`` of the goal or when the goal lies behind it within
  ``arrive_behind_m``. A fallen character stays where it fell, an obstacle.
* Styles (every kind): every walker starts in walk and its own style ramps in from ``style_start_s`` 1 s over
  ``style_start_ramp_s`` 1 s, and the low-passed cadence is kept at the straight styles' minimum
  (``cadence_min_styles``): with the ramp from hold_s on, the walk_forward group's front walker
  (3 m before the middle column) started its first avoidance turn mid-ramp at the low pass's 0.93
  cadence and fell at 4.1 s; both changes together keep it up. The contagion weights go to
  ``set_straight_style`` in steps of ``style_weight_quantum``. Arrival also counts when a character crosses its goal's line (dodges took characters
  past their goals more than arrive_behind_m aside; they turned back towards the goal, the heading
  command flipped at the +-heading_limit clip and three fell). Physics walkers cannot stop in a crowd,
  so the head-on crossing has body-radius overlaps the kinematic run avoids; they slow by stride and
  cadence (``stride_kinds``: the walker's stride on, cadence floor ``stride_cadence_min`` 0.77, about
  0.6 x the style's speed, walk_forward 0.85), which with the 2 m personal space cut the falls over seeds
  0-2 from 14 to 4. A 45 deg heading limit, max_turn_rate 0.5 rad/s, personal_gain 2.5-3 or a faster
  heading low pass did not help (seed 2: 4-6 fell).
* Soldiers: the walker's speed command sets its cadence
  (sqrt(speed / v_ref)) and its desired speed together, so the two couplings become one speed
  command ``v_ref f s`` (cadence sqrt(f s), clipped to cadence_min .. cadence_max); the CPG's
  synthesis amplitude is not changed. ``soldier_personal_space_m`` 0 (off, as in the kinematic
  navigation): personal_space_m 1.2 m pushed slot neighbours (1.2 m apart, 0.25 m lateral scatter)
  apart (lateral errors up to 1.3 m, 7 overlaps, seed 0); 0.8 and 0.6 m still set neighbours pushing
  each other to and fro (seed 1: 13 and 7 overlaps; off: 3). The lookahead is the file's 2.3 m (3 m
  and 4 m gave larger lateral errors). The rank marches on past ``rank.distance`` (no stop; arrival = crossing it).
  The file's Osc1 coupling to the guide (``alpha``, 0 in the file) is certified as given and
  applied times ``coupling_scale``.
* pca_vs_sources has no physics mode: the shipped 4-source model drives every physics body, so a
  3-source and a PCA-driven walker cannot be told apart in physics (:class:`PhysicsCrowdError`).
* The files' ``style_ramp_s`` timed switch of earlier versions is gone (it was off by default);
  the contagion weights (and every scenario's style mixture) go to ``set_straight_style`` in steps
  of ``style_weight_quantum``.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import numpy as np

from synergait.angles import TWO_PI

from . import coupling as cpl
from . import navigation as nav
from . import scenarios as sc
from .contraction import check as _check
from .physics import OUTER_LOOPS_OFF, PhysicsWalker, WalkerConfig
from .errors import ControllerError, check_config_numbers
from .scenarios.world import World

SUPPORTED_KINDS = ("folk_dance", "lockstep", "emotion_groups", "soldiers", "following")


class PhysicsCrowdError(ControllerError, ValueError):
    """A scenario that physics mode cannot run; the message names the scenario, its kind and the
    kinds physics mode supports."""


class PhysicsLimitsError(ControllerError, ValueError):
    """A PhysicsLimits field out of its range; the message names the field and its value."""


class ViewerError(ControllerError, RuntimeError):
    """The interactive viewer cannot open here (no display)."""


@dataclass(frozen=True)
class PhysicsLimits:
    """Command limits of physics mode (see the module docstring for why each is there).
    Angles [rad], rates [rad/s], times [s], distances [m]; cadences are eigenfrequency factors.
    From a command line: ``crowd --physics --limit NAME=VALUE ...`` (:func:`limits_from_text`)."""

    hold_s: float = 2.0
    max_turn_rate: float = 0.35
    heading_lowpass_cycles: float = 0.4  # time constant of the walking heading's low pass [step cycles]
    turn_blend_rad: float = 0.35  # the walker's heading error at which a turn style is fully blended in
    turn_blend_max: float = 0.6  # the walker's largest turn-style weight (WalkerConfig.cpg_turn_blend_max)
    heading_limit: float = 0.52  # |walking heading - start heading| cap [rad] (30 deg)
    cadence_min: float = 0.9
    cadence_max: float = 1.1
    cadence_min_styles: tuple = (("walk_forward", 1.0),)
    cadence_tau_s: float = 1.5
    turn_styles: tuple = ("turn_left0", "turn_right1")
    style_blend: str = "hinges"
    drive_gain_max: float = 0.15
    intra_k_min: float = 5.0
    coupling_scale: float = 0.0  # lockstep: factor on the file's Osc1 coupling gains (k, alpha)
    phase_freq_gain: float = 0.2  # lockstep: eigenfrequency change per unit of mean sin(phase error)
    separation_scale: float = 0.8  # folk dance: factor on the separation's lane offset and amplitude
    lookahead_min_m: float = 4.0  # folk dance: the lane goal at least this far ahead [m]
    personal_space_m: float = 1.2
    personal_gain: float = 1.5
    nav_every: int = 2  # control ticks per navigation update (20 ms at the walker's 10 ms)
    drift_compensation: bool = True
    arrive_behind_m: float = 2.0
    style_start_s: float = 1.0  # emotion groups: the start styles (walk first) ramp in from this time [s]
    style_start_ramp_s: float = 1.0  # ... over this [s] (done by hold_s: before the first turn)
    style_weight_quantum: float = 0.02  # emotion groups: contagion weights are sent in steps of this
    soldier_personal_space_m: float = 0.0  # soldiers: personal_space_m in the rank (0: off; slots 1.2 m apart)
    emotion_personal_space_m: float = 2.0  # emotion groups: personal_space_m of the head-on groups
    # emotion groups: cadence_tau_s of the head-on groups, whose slow-down must act within the second before they
    # meet: over seeds 0-15 (50 s) 18 fell / 55 overlaps against 23 / 69 with 1.5 s (0.75 s: 25 / 60), on seeds 16-31,
    # never used for the choice, 23 / 69 against 36 / 96; paired over the 32 seeds Wilcoxon p 0.15 / 0.19, so the
    # better guess, not a shown gain (docs/tuning/physics-log.md entries 50, 51)
    emotion_cadence_tau_s: float = 0.5
    # an arrived character walking on keeps its personal space (emotion groups seed 2: two arrived walkers
    # walked into each other and fell; with it 2 of 12 fell there instead of 4)
    walk_on_avoid: bool = True
    # [1/s] ... and turns back toward the heading it arrived with at this rate per radian: with the push alone its
    # heading random-walked until walkers converged (emotion_groups seed 0: 4 overlaps 5-10 s after arrival; with
    # 0.5 / 1.0 / 1.5 / 3.0: 2 / 1 / 1 / 1, seeds 1 and 2, folk_dance, lockstep, soldiers, father_son unchanged)
    walk_on_restore: float = 1.5
    # kinds whose navigation slow-down shortens the steps too (the walker's stride, WalkerConfig.stride_*, on:
    # cadence and step length each go with the square root of the speed), with a lower cadence floor; the
    # others slow by cadence alone (lockstep's phase locking runs on the cadence: with the stride its order
    # parameter fell 0.99 -> 0.96 and it no longer synchronised)
    stride_kinds: tuple = ("emotion_groups",)
    stride_cadence_min: float = 0.77  # ~0.6 x the style's speed, which bench speed walks
    stride_cadence_min_styles: tuple = (("walk_forward", 0.85),)
    # speed 0 (stop and stand) where the kinematic characters wait: "auto" when the walker can stand
    # (``PhysicsWalker.can_stand``), "off": never (the cadence floor below), "on": always
    stop: str = "auto"
    stop_below: float = 0.2  # navigation speed factor below which a character stops (speed 0)
    go_above: float = 0.5  # ... above which a stopped character sets off again (hysteresis)
    speed_rise_s: float = 1.0  # the speed factor's low pass when it rises (it falls at once) [s]
    stop_after_s: float = 1.0  # no stop before hold_s + this [s] (the start transient)
    # a character that sets off again keeps the heading it stopped with for this long [s] (gait initiation
    # straight ahead: a turn commanded into the first steps fell restarting walkers)
    restart_hold_s: float = 1.5
    # walking (not stopped) never slower than the cadence floor's speed v_ref cadence_min^2: today's
    # gait fell at every speed command of 0.6 v_ref and below; slower than that means stop
    walk_speed_floor: bool = True
    body_contact: bool = True  # contacts between the characters' bodies in the scene (mjcf.scene)
    # the scenario's columns stand in the scene as cylinders (seen in videos and the viewer); with column_bodies the
    # characters collide with them. Off: emotion_groups seeds 0-2 with it 1 / 2 / 4 of 12 fell (2 / 0 / 0 without),
    # 5 walkers touched a column on each seed (group b's middle rank starts on the middle column's line, 3 m
    # before it, and walks straight for hold_s)
    column_bodies: bool = False
    # BalanceGains.stance_ankle_roll_free in the crowd (None: the shipped gains'): 0, the stance ankle holds the
    # clip's roll as when these limits were set (with the shipped 0.75, emotion_groups seeds 0-2: 1 / 4 / 0 of
    # 12 fell, 9 / 13 / 1 overlaps, against 0 / 0 / 2 and 4 / 0 / 10; folk_dance: 0 fallen, 0 overlaps either way)
    stance_ankle_roll_free: float | None = 0.0
    # kinds whose walkers keep the walker's lateral drift PI (WalkerConfig.lat_drift_*; the crowd's other outer loops
    # stay off): without it the walk style crabs 28 deg (travel 38 deg left of the commanded heading, the pelvis
    # 10 deg), which the drift compensation turned into a heading offset; with it 1-2 deg (a lone walker, 12 s). Over
    # emotion_groups seeds 0-7 (50 s) 13 fell and 36 overlaps against 15 and 56; folk_dance seeds 0-5 0 fallen, 0
    # overlaps either way; soldiers' along-track error 0.18 m against 0.55. Not lockstep: seed 0 lost a walker
    # (order parameter 0.91 against 0.99)
    lateral_drift_kinds: tuple = ("folk_dance", "emotion_groups", "soldiers", "following")

    def __post_init__(self) -> None:
        """Every number finite; the rates, gains, distances and times of :data:`NON_NEGATIVE_LIMITS` not
        negative (a negative gain turns a correction into a push the wrong way); stance_ankle_roll_free in
        [0, 1]. Raises PhysicsLimitsError naming the field."""
        check_config_numbers(self, NON_NEGATIVE_LIMITS, PhysicsLimitsError)
        r = self.stance_ankle_roll_free
        if r is not None and not 0.0 <= r <= 1.0:
            raise PhysicsLimitsError(f"PhysicsLimits.stance_ankle_roll_free = {r!r}: expected a number in [0, 1]")
        for name in ("stride_kinds", "lateral_drift_kinds"):  # a misspelt kind would switch its feature off unseen
            unknown = [k for k in getattr(self, name) if k not in SUPPORTED_KINDS]
            if unknown:
                raise PhysicsLimitsError(f"PhysicsLimits.{name}: unknown scenario kind(s) {', '.join(map(repr, unknown))} "
                                         f"(physics kinds: {', '.join(SUPPORTED_KINDS)})")
        if self.stop not in STOP_MODES:
            raise PhysicsLimitsError(f"PhysicsLimits.stop = {self.stop!r}: expected one of {', '.join(STOP_MODES)}")
        if isinstance(self.nav_every, bool) or not isinstance(self.nav_every, int) or self.nav_every < 1:
            raise PhysicsLimitsError(f"PhysicsLimits.nav_every = {self.nav_every!r}: expected a whole number >= 1 "
                                     f"(control ticks per navigation update)")


#: PhysicsLimits.stop: speed 0 where the kinematic characters wait when the walker can stand / always / never
STOP_MODES = ("auto", "on", "off")

_TRUE, _FALSE = ("true", "on", "yes", "1"), ("false", "off", "no", "0")


def limits_from_text(values: dict, base: PhysicsLimits | None = None, source: str = "--limit") -> PhysicsLimits:
    """``base`` (default: the defaults) with the fields named in ``values`` (NAME -> text, as typed on a
    command line) set, each read by its field's kind: numbers (finite; whole numbers for ``nav_every``),
    booleans (true / false, on / off, yes / no, 1 / 0), text, ``none`` for an optional number, comma-separated
    names for the tuples of names (``turn_styles``, ``stride_kinds``, ``lateral_drift_kinds``), and
    ``STYLE:NUMBER`` items for the per-style cadence floors. Raises PhysicsLimitsError naming ``source``, the
    field and what it expected (unknown fields with the nearest name); the limits' own checks follow."""
    import difflib
    from dataclasses import fields

    base = PhysicsLimits() if base is None else base
    kinds = {f.name: f for f in fields(PhysicsLimits)}
    out = {}
    for name, text in values.items():
        if name not in kinds:
            hint = difflib.get_close_matches(name, kinds, 1)
            raise PhysicsLimitsError(f"{source} {name}: not a physics limit" + (f" (did you mean {hint[0]!r}?)" if hint
                                     else f"; the limits: {', '.join(kinds)}"))
        out[name] = _limit_value(str(text).strip(), getattr(base, name), "None" in str(kinds[name].type),
                                 f"{source} {name}={text}")
    try:
        return replace(base, **out)
    except PhysicsLimitsError as exc:
        raise PhysicsLimitsError(f"{source}: {exc}") from None


def limit_pairs(pairs, dedicated=(), source: str = "--limit") -> dict:
    """``(NAME, text)`` pairs (a command line's ``--limit NAME=VALUE ...``) as a dict, checked: PhysicsLimitsError for
    a name given twice, one of ``dedicated`` (fields with an option of their own, named in the message) and
    whatever :func:`limits_from_text` refuses."""
    names = [n for n, _ in pairs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise PhysicsLimitsError(f"{source} names {', '.join(twice)} more than once")
    for n in names:
        if n in dedicated:
            raise PhysicsLimitsError(f"{source} {n}: use --{n.replace('_', '-')}")
    values = dict(pairs)
    limits_from_text(values, source=source)
    return values


def limit_options(args, dedicated=()) -> dict:
    """A parsed command line's ``--limit NAME=VALUE ...`` (``args.limit``: pairs, or None) as a dict, checked by
    :func:`limit_pairs` before any run; what it refuses is raised as a UsageError (exit 2)."""
    from synergait.errors import UsageError

    pairs = getattr(args, "limit", None) or []
    try:
        return limit_pairs(pairs, dedicated) if pairs else {}
    except PhysicsLimitsError as exc:
        raise UsageError(str(exc)) from None


def _limit_value(text: str, default, optional: bool, where: str):
    """One field's value read from ``text`` by the kind of its ``default`` (see :func:`limits_from_text`)."""
    low = text.lower()
    if optional and low == "none":
        return None
    if isinstance(default, bool):
        if low in _TRUE or low in _FALSE:
            return low in _TRUE
        raise PhysicsLimitsError(f"{where}: expected true or false")
    if isinstance(default, int):
        try:
            return int(text)
        except ValueError:
            raise PhysicsLimitsError(f"{where}: expected a whole number") from None
    if isinstance(default, float):
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not math.isfinite(v):
            raise PhysicsLimitsError(f"{where}: expected a finite number" + (" or none" if optional else ""))
        return v
    if isinstance(default, tuple):
        items = [t.strip() for t in text.split(",") if t.strip()]
        if default and isinstance(default[0], tuple):  # (style, number) pairs
            pairs = []
            for item in items:
                style, sep, num = item.partition(":")
                try:
                    v = float(num) if sep and style.strip() else math.nan
                except ValueError:
                    v = math.nan
                if not math.isfinite(v):
                    raise PhysicsLimitsError(f"{where}: expected STYLE:NUMBER items separated by commas, got {item!r}")
                pairs.append((style.strip(), v))
            return tuple(pairs)
        return tuple(items)
    return text


#: [s] a fall counts as caused by a touch when the character touched another within this before it fell:
#: in emotion_groups the falls came 1-2.5 s after the first touch (a walker that a body pushes off its gait
#: takes a step or two to go down), and touches longer before were walked off
FALL_TOUCH_WINDOW_S = 2.5

#: PhysicsLimits fields that must not be negative (checked on construction)
NON_NEGATIVE_LIMITS = frozenset({"hold_s", "max_turn_rate", "heading_lowpass_cycles", "turn_blend_rad", "turn_blend_max",
                                 "heading_limit", "cadence_tau_s", "drive_gain_max", "personal_space_m", "personal_gain",
                                 "arrive_behind_m", "walk_on_restore", "emotion_personal_space_m", "emotion_cadence_tau_s",
                                 "speed_rise_s",
                                 "stop_after_s", "restart_hold_s", "style_start_s", "style_start_ramp_s"})


# ---------------------------------------------------------------------------------------------
# navigation on measured positions


class PhysicsNav(World):
    """The kinematic World's navigation on positions measured from physics characters.

    Subclasses :class:`scenarios.world.World` for its navigation methods (neighbour lists, eq. 5.7
    heading rate, speed factor) and sets only the attributes those read: no CPG and no kinematic
    characters are made. pos (n, 2) [m], yaw (n,) [rad]; dt [s] between :meth:`update` calls.
    """

    def __init__(self, cfg: dict, pos, yaw, dt: float, limits: PhysicsLimits, columns=None,
                 column_radius: float = 0.3, max_neighbours: int = 12):
        nv = cfg.nav
        pos = np.array(pos, dtype=float)
        n = len(pos)
        self.cfg, self.dt, self.n = cfg, float(dt), n
        self.turn_rate_cap = min(float(nv.max_turn_rate), limits.max_turn_rate)
        self.navp = replace(nav.NavParams(), gain_goal=nv.gain_goal, gain_avoid=nv.gain_avoid,
                            gain_pcoll=nv.gain_pcoll, max_turn_rate=self.turn_rate_cap)
        self.columns = np.zeros((0, 2)) if columns is None else np.asarray(columns, dtype=float).reshape(-1, 2)
        self.column_radius = float(column_radius)
        self._pos = pos
        self._prev = pos.copy()
        self.phi = np.array(yaw, dtype=float)  # navigation heading (eq. 5.7 state) [rad]
        self.theta = self.phi.copy()  # walking heading (low pass of one step cycle) [rad]
        self.turn_rate = np.zeros(n)
        self.vel = np.zeros((n, 2))
        self.active = np.ones(n, dtype=bool)
        self.up = np.ones(n, dtype=bool)  # not fallen
        self.walk_on_avoid = bool(limits.walk_on_avoid)
        self.arrival_time = np.full(n, np.inf)
        self.avoid_weight = float(nv.avoid_weight)
        self.max_neighbours = int(max_neighbours)
        self._held = np.ones(n)
        self._blocker = self.phi.copy()
        self.neighbour_every = 6
        self._nb = None
        self._tick = 0
        self._diag = np.arange(n)
        self._all_others = np.array([[j for j in range(n) if j != i] for i in range(n)],
                                    dtype=np.int64).reshape(n, n - 1)
        self.arrive_behind = float(limits.arrive_behind_m)
        self.personal_space = float(limits.personal_space_m)
        self.lowpass_cycles = float(limits.heading_lowpass_cycles)
        self.personal_gain = float(limits.personal_gain)
        self.walk_on_restore = float(limits.walk_on_restore)
        self._arrival_heading = self.phi.copy()  # walking heading at arrival (walk_on_restore)
        self.t = 0.0

    @property
    def pos(self) -> np.ndarray:
        return self._pos

    def update(self, pos, goal, period, standing=None) -> np.ndarray:
        """One navigation step on measured positions pos (n, 2) [m] towards goals (n, 2) [m];
        period (n,) [s]: the step cycle of the low pass; standing (n,) bool: characters that have
        not fallen (the others stop navigating; they stay obstacles). Updates ``phi``, ``theta``,
        ``vel``, ``active`` in place; returns the speed factor (n,) in [0, 1]."""
        dt, nv = self.dt, self.cfg.nav
        self._pos = np.asarray(pos, dtype=float)
        v = (self._pos - self._prev) / dt
        self._prev = self._pos.copy()
        a = min(1.0, dt / nv.velocity_tau_s)
        self.vel = (1 - a) * self.vel + a * v  # the kinematic World's 0.5 s velocity low pass
        if standing is not None:
            self.active &= np.asarray(standing, dtype=bool)
            self.up = np.asarray(standing, dtype=bool)
        idx, off, dist = self._neighbours()
        rate = self._heading_rate(goal, idx, off, dist)
        # an arrived character that walks on (no standing walker) still keeps its personal space, by that
        # push alone (no goal: turning back to a goal behind it flipped the heading command and fell walkers)
        repel = bool(self.personal_space > 0 and dist.size)
        walk_on = ~self.active & self.up & (self.walk_on_avoid and repel)
        steer_on = self.active | walk_on
        if repel:  # physics mode: side-by-side neighbours repel too
            bearing = nav.wrap(np.arctan2(off[..., 1], off[..., 0]) - self.phi[:, None])  # (n, K)
            push = np.clip(1.0 - dist / self.personal_space, 0.0, 1.0) * np.where(bearing > 0.0, -1.0, 1.0)
            push_rate = self.personal_gain * push.sum(1)
            if self.walk_on_restore:  # a walker walking on holds the heading it arrived with
                push_rate = np.where(walk_on, push_rate + self.walk_on_restore * nav.wrap(self._arrival_heading
                                                                                         - self.phi), push_rate)
            rate = np.where(self.active, rate + push_rate, np.where(walk_on, push_rate, rate))
        away = nav.wrap(self.phi - self._blocker)
        if nv.turn_away:
            rate = rate + (1.0 - self._held) * self.navp.max_turn_rate * np.where(away > 0.0, 1.0, -1.0) * self.active
        self.phi = nav.wrap(self.phi + dt * rate)
        theta, turn_rate = nav.lowpass_heading(self.theta, self.phi, dt, self.lowpass_cycles * np.asarray(period),
                                               self.turn_rate_cap)
        self.theta = np.where(steer_on, theta, self.theta)
        self.turn_rate = np.where(steer_on, turn_rate, 0.0)
        s = self._speed_factor(nav.heading_vectors(self.theta), idx, off, dist)
        self._held = s
        self._tick += 1
        self.t += dt
        d = np.asarray(goal, dtype=float) - self._pos
        dist_g = np.hypot(d[:, 0], d[:, 1])
        behind = (np.einsum("nk,nk->n", d, nav.heading_vectors(self.theta)) < 0.0) & (dist_g < self.arrive_behind)
        arrived = self.active & ((dist_g < nv.arrive_radius) | behind)
        self._arrival_heading = np.where(arrived, self.theta, self._arrival_heading)
        self.arrival_time = np.where(arrived, self.t, self.arrival_time)
        self.active = self.active & ~arrived
        return s


# ---------------------------------------------------------------------------------------------
# the physics crowd


class Calibration(NamedTuple):
    gait_hz: float  # gait frequency at nominal cadence [Hz]
    drift_rad: float  # walking direction (COM displacement) minus the commanded heading [rad]


def crowd_gains(stance_ankle_roll_free: float | None):
    """The shipped balance gains with the crowd's ``stance_ankle_roll_free`` (``PhysicsLimits``; None: as shipped):
    the crowd's walkers and its drift calibration walk on the same gains."""
    from .balance import load_gains

    gains = load_gains()
    if stance_ankle_roll_free is None:
        return gains
    return replace(gains, stance_ankle_roll_free=float(stance_ankle_roll_free))


def crowd_walker_config(limits: PhysicsLimits, kind: str) -> WalkerConfig:
    """The walker configuration of a physics crowd of scenario kind ``kind``: the limits' turn rate, turn styles
    and blend, and the outer loops of :func:`crowd_loops` (the lateral drift PI for ``lateral_drift_kinds``, the
    stride for ``stride_kinds``)."""
    loops = crowd_loops(kind in limits.lateral_drift_kinds, kind in limits.stride_kinds)
    return WalkerConfig(max_turn_rate=limits.max_turn_rate, cpg_turn_styles=tuple(limits.turn_styles),
                        cpg_style_blend=limits.style_blend, turn_blend_rad=limits.turn_blend_rad,
                        cpg_turn_blend_max=limits.turn_blend_max, **loops)


def crowd_loops(lateral_drift_loop: bool, stride: bool = False) -> dict:
    """The walker's outer loops the crowd switches off (it compensates drift and sets the pace itself):
    :data:`OUTER_LOOPS_OFF` less the lateral drift PI (``lateral_drift_loop``) and the stride (``stride``)."""
    keep = (("lat_drift_kp", "lat_drift_ki") if lateral_drift_loop else ()) + (("stride_exponent",) if stride else ())
    return {k: v for k, v in OUTER_LOOPS_OFF.items() if k not in keep}


@functools.lru_cache(maxsize=16)
def calibrate(style: str = "walk", seconds: float = 10.0, base: str = "walk", switch_s: float = 2.0,
              blend: str = "hinges", cadence: float = 1.0, stance_ankle_roll_free: float | None = None,
              lateral_drift_loop: bool = False) -> Calibration:
    """One physics character walking straight ahead (heading 0) for ``seconds`` on the live CPG,
    starting in ``base`` at nominal cadence and switched to ``style`` and ``cadence`` at
    ``switch_s`` (a start straight into some styles falls); over the second half: the slope of its
    unwrapped gait phase [Hz] and the direction of its pelvis displacement [rad] (the walker walks
    off its heading by a steady drift angle that depends on style and cadence). Cached.
    ``stance_ankle_roll_free``: the crowd's value of that balance gain (:func:`crowd_gains`)."""
    from .cpg_reference import CPGReference

    styles = tuple(dict.fromkeys([base, style]))
    # heading_follow 0: the crowd's characters walk under heading commands (no follow), so their drift is
    # measured the same way
    w = PhysicsWalker(CPGReference(style=base, styles=styles), crowd_gains(stance_ankle_roll_free),
                      config=WalkerConfig(cpg_style_blend=blend, heading_follow=0.0, **crowd_loops(lateral_drift_loop)))
    W = np.zeros(len(styles))
    W[styles.index(style)] = 1.0
    k_switch = int(round(switch_s / w.dt))

    def cb(wk):
        if wk.ticks == k_switch:
            if style != base:
                wk.set_straight_style(W)
            wk.set_command(speed=wk.ref.speed_mps * cadence ** 2)

    r = w.run(seconds, callback=cb)
    if r.fell[0]:
        raise PhysicsCrowdError(f"calibration: the physics walker fell walking {style!r} straight at cadence "
                                f"{cadence:g} after {r.fall_time[0]:.2f} s")
    i = len(r.time) // 2
    d = r.pelvis[0, -1, :2] - r.pelvis[0, i, :2]
    return Calibration(float((r.phase[0, -1] - r.phase[0, i]) / (r.time[-1] - r.time[i])),
                       float(math.atan2(d[1], d[0])))


class PhysicsCrowd:
    """The physics backend of a scenario (:class:`~synergait.controllers.scenarios.backend.Backend`):
    walker, navigation, commands, progress, video/viewer, timing.

    start (n, 2) [m], yaw (n,) [rad], phase0 (n,) [rad]; styles: the scenario's straight styles
    (every walker starts in the first style the balance gains are tuned on, ``base``)."""

    mode = "physics"

    def __init__(self, cfg, start, yaw, phase0, styles, limits: PhysicsLimits, columns=None,
                 column_radius: float = 0.3, label: str = "", base: str = "walk", media: dict | None = None):
        self.cfg, self.limits, self.label = cfg, limits, label
        self.media = media or {}
        self.base = base
        self.straight = list(dict.fromkeys([base] + list(styles)))
        for i, s in enumerate(self.straight):
            _check_style(cfg, s, "model.gaits" if i == 0 else "styles")
        ref_styles = tuple(dict.fromkeys(self.straight + list(limits.turn_styles)))
        # the oscillators of one character follow its Osc1 through the intra-character coupling: a
        # stronger one keeps them together when music or other characters pull Osc1 (physics limit)
        self.intra_k = max(float(cfg.model.intra_k), limits.intra_k_min)
        self.ref_styles = ref_styles
        self.stride = cfg.kind in limits.stride_kinds
        self.lateral_drift = cfg.kind in limits.lateral_drift_kinds
        start = np.asarray(start, dtype=float)
        self.start = start
        self.n = n = len(start)
        self.yaw0 = np.asarray(yaw, dtype=float)
        self.phase0 = np.asarray(phase0, dtype=float)
        from synergait.mjcf import scene as mj_scene

        cols = np.zeros((0, 2)) if columns is None else np.asarray(columns, dtype=float).reshape(-1, 2)
        # the scenario's columns stand in the scene (mjcf.scene); bodies the characters collide with if column_bodies
        self.walker = self.new_walker(np.arange(n), columns=np.c_[cols, np.full(len(cols), float(column_radius))])
        self.ref = self.walker.ref
        if not limits.column_bodies:
            mj_scene.set_column_contact(self.walker.model, False)
        self._mj_scene = mj_scene
        if not limits.body_contact:  # the earlier scene: bodies pass through each other
            mj_scene.set_character_contact(self.walker.model, self.walker.prefixes, False)
        self._owner = mj_scene.character_of_geom(self.walker.model, self.walker.prefixes)
        self._column_geoms = mj_scene.column_geoms(self.walker.model)
        self._column_contact = bool(limits.column_bodies and len(self._column_geoms))
        self.body_contact = bool(limits.body_contact and n > 1 and _characters_collide(self.walker.model, self._owner))
        self.stops = limits.stop == "on" or (limits.stop == "auto" and walker_can_stand(self.walker))
        self.stopped = np.zeros(n, dtype=bool)  # commanded speed 0 now
        self.speed_f = np.ones(n)  # the navigation's speed factor (falls at once, rises low-passed): stop / go
        self._walk_f = np.ones(n)  # ... low-passed over cadence_tau_s: the walking speed's factor
        self._yaw_sent = self.yaw0.copy()  # heading command last sent [rad]
        self._speed_sent = np.full(n, np.nan)  # speed command last sent [m/s] (nan: none yet)
        self._yaw_stop = self.yaw0.copy()  # heading held while stopped [rad]
        self._go_time = np.full(n, -np.inf)  # when each character last set off from a stop [s]
        self._touch = {"ticks": 0, "pairs": set(), "min_dist": np.inf, "checks": 0}
        self._cpg_driven = False  # music or Osc1 coupling acted on the CPG (replay_alone cannot replay it)
        self._touch_log = []  # (t, (k, 2) character pairs touching, (k, 2) fell flags of each) at every touch check
        self.v_ref = float(self.ref.speed_mps)
        self.nav = PhysicsNav(cfg, start, self.yaw0, limits.nav_every * self.walker.dt, limits, columns=columns,
                              column_radius=column_radius)
        if cfg.kind == "soldiers":
            self.nav.personal_space = float(limits.soldier_personal_space_m)
        elif cfg.kind == "emotion_groups":
            self.nav.personal_space = float(limits.emotion_personal_space_m)
        # [s] the low pass of the cadence and the walking speed factor
        self.cadence_tau_s = float(limits.emotion_cadence_tau_s if cfg.kind == "emotion_groups" else limits.cadence_tau_s)
        self.dt = self.nav.dt
        self.rec = {"t": [], "pos": [], "yaw": [], "phase": [], "fell": [], "theta": [], "yaw_cmd": [], "speed_cmd": [],
                    "drift": [], "cadence": [], "styles_sent": [], "stopped": [], "speed_f": [], "touching": [],
                    "yaw_sent": [], "speed_sent": []}
        # walking-direction drift per character [rad]: the calibrated drifts of its straight styles,
        # blended by their weights; the heading command is theta minus it
        # (2, K): drift of each pure style at cadence 1 and at cadence_max [rad] (turn styles: the base's)
        K = len(self.ref.styles)
        self.style_drift = np.zeros((2, K))
        if limits.drift_compensation:
            for j, cad in enumerate((1.0, max(limits.cadence_max, 1.0))):
                d0 = calibrate(base, base=base, blend=limits.style_blend, cadence=cad,
                               stance_ankle_roll_free=limits.stance_ankle_roll_free,
                               lateral_drift_loop=self.lateral_drift).drift_rad
                for k, st in enumerate(self.ref.styles):
                    self.style_drift[j, k] = d0 if (st in limits.turn_styles or st == base) else calibrate(
                        st, base=base, blend=limits.style_blend, cadence=cad,
                        stance_ankle_roll_free=limits.stance_ankle_roll_free,
                        lateral_drift_loop=self.lateral_drift).drift_rad
        # per style minimum cadence (walk_forward falls below its nominal)
        floor = limits.stride_cadence_min if self.stride else limits.cadence_min
        mins = dict(limits.stride_cadence_min_styles if self.stride else limits.cadence_min_styles)
        self.style_cadence_min = np.array([max(floor, mins.get(st, floor)) for st in self.ref.styles])  # (K,)
        self.drift = np.full(n, self.style_drift[0, self.ref.styles.index(base)])
        self.nav_time = 0.0
        self.cadence = np.ones(n)  # eigenfrequency factor last sent
        self.slow = np.ones(n)  # low-passed speed factor of the navigation
        self.cadence_lp = np.ones(n)  # low-passed cadence sent (pace x slow-down)
        self.dance_limits = limits  # lookahead_min_m, separation_scale, drive_gain_max (folk dance)
        self._pace = np.ones(n)
        self._step_f = np.ones(n)
        self._follow = np.ones(n)
        self._freq_graph = None  # (n, n) gains of the coupling graph acting on the eigenfrequencies
        self._coupling_report = None
        self._follow_used = False
        styles = list(styles)
        self._wanted = self._mixture(np.ones((n, 1)), [styles[0] if styles else base])  # straight mixture wanted
        self._sent = None
        self._ramp_sent = -1.0

    def new_walker(self, chars, columns=None) -> PhysicsWalker:
        """A walker of this crowd's configuration, with its own CPG reference (the crowd's styles and
        intra-character coupling, gains, walker configuration, the file's seed) for characters ``chars`` (their start
        poses and phases): the crowd's walker, and :func:`replay_alone`'s lone one."""
        from synergait.mjcf.scene import Pose

        from .cpg_reference import CPGReference

        chars = np.asarray(chars, dtype=np.int64)
        ref = CPGReference(style=self.base, styles=self.ref_styles, coupling_k=self.intra_k)
        poses = [Pose(float(x), float(y), 0.88, float(a)) for (x, y), a in zip(self.start[chars], self.yaw0[chars])]
        return PhysicsWalker(ref, crowd_gains(self.limits.stance_ankle_roll_free), n_characters=len(chars),
                             poses=poses, config=crowd_walker_config(self.limits, self.cfg.kind), seed=int(self.cfg.seed),
                             phase0=np.mod(self.phase0[chars], TWO_PI) / TWO_PI, columns=columns)

    # -- backend protocol ------------------------------------------------------------------------

    @property
    def can_stop(self) -> bool:
        """Whether an arrived character stands still: the walker can stand (``stop``); without it an
        arrived character walks on along its heading."""
        return self.stops

    @property
    def t(self) -> float:
        return self.walker.t

    @property
    def active(self) -> np.ndarray:
        return self.nav.active

    @property
    def arrival_time(self) -> np.ndarray:
        return self.nav.arrival_time

    @property
    def avoid_weight(self) -> float:
        return self.nav.avoid_weight

    @avoid_weight.setter
    def avoid_weight(self, v: float) -> None:
        self.nav.avoid_weight = float(v)

    @property
    def columns(self) -> np.ndarray:
        return self.nav.columns

    def positions(self) -> np.ndarray:
        return self.walker.pelvis_pos()[:, :2]

    def gait_phase(self) -> np.ndarray:
        """Gait phase per character (n,) [rad], wrapped to [0, 2 pi) (the walker's, reset at contact)."""
        return np.mod(TWO_PI * self.walker.phase, TWO_PI)

    def gait_frequency(self) -> float:
        """The physics gait's frequency [rad/s] at nominal cadence (:func:`calibrate`; the contact
        resets make the body's cycle slower than the CPG's eigenfrequency)."""
        return TWO_PI * calibrate(self.base, blend=self.limits.style_blend,
                                  stance_ankle_roll_free=self.limits.stance_ankle_roll_free,
                                  lateral_drift_loop=self.lateral_drift).gait_hz

    def standing(self) -> np.ndarray:
        return ~self.walker.fell

    def period(self) -> np.ndarray:
        """Step cycle per character (n,) [s] of the CPG at its present eigenfrequency."""
        return TWO_PI / np.maximum(np.asarray(self.ref.cpg.w0, dtype=float), 1e-3)

    def set_pace(self, pace) -> None:
        self._pace = np.broadcast_to(np.asarray(pace, dtype=float), (self.n,)).copy()

    def set_step(self, step) -> None:
        """Step size: the walker's speed command sets its cadence (sqrt(speed / v_ref)) and its
        desired speed together, so a step-size factor s joins the pace as ``sqrt(f s)``."""
        self._step_f = np.broadcast_to(np.asarray(step, dtype=float), (self.n,)).copy()

    def set_following(self, distance, m, max_rel: float) -> None:
        """Eq. 2.36 on the eigenfrequency: factor ``1 + clip(m d / w0, +-max_rel)``, w0 the CPG's
        eigenfrequency at nominal cadence (joins the speed command)."""
        w0 = TWO_PI / self.ref.period_s
        self._follow = 1.0 + np.clip(np.asarray(m, dtype=float) * np.asarray(distance, dtype=float) / w0,
                                     -max_rel, max_rel)
        self._follow_used = True

    def _mixture(self, weights, names) -> np.ndarray:
        W = np.zeros((self.n, len(self.ref.styles)))
        w = np.broadcast_to(np.asarray(weights, dtype=float), (self.n, len(names)))
        for j, s in enumerate(names):
            W[:, self.ref.styles.index(s)] += w[:, j]
        return W

    def set_styles(self, weights, names) -> None:
        for s in names:
            if s not in self.ref.styles:
                raise PhysicsCrowdError(f"scenario {self.cfg.name!r}: style {s!r} is not among the physics reference's "
                                        f"styles {self.ref.styles}")
        self._wanted = self._mixture(weights, names)

    def set_drive(self, phase_fn, gain) -> None:
        self._cpg_driven |= phase_fn is not None
        self.ref.cpg.set_drive(phase_fn, gain)

    def set_coupling(self, graph, context: str = "", check: bool = True):
        """Certify the file's graph as given; apply it to Osc1 times ``coupling_scale`` (a strong
        diffusive pull at large phase errors fells walkers) and to the eigenfrequencies:
        ``pace_i *= 1 + phase_freq_gain * sum_j K_ij sin(phase_j - phase_i) / sum_j K_ij``."""
        if graph is None:
            self.ref.cpg.set_coupling(None, check=False)
            self._freq_graph = None
            return None
        cert = _check(graph, context or f"{self.cfg.source}: coupling",
                      jacobian_bound=self.ref.cpg.osc1_jacobian_bound().value) if check else None
        G = np.asarray(graph.gains, dtype=float)
        sc_ = self.limits.coupling_scale
        self.ref.cpg.set_coupling(cpl.from_adjacency(sc_ * G, name=graph.name) if sc_ > 0 and G.any() else None,
                                  check=False)
        self._cpg_driven |= bool(sc_ > 0 and G.any())
        self._freq_graph = G if G.any() else None
        self._coupling_report = {"osc1_scale": sc_, "frequency_gain": self.limits.phase_freq_gain,
                                 "graph": getattr(graph, "name", None)}
        return cert

    def osc1_jacobian_bound(self) -> float:
        return self.ref.cpg.osc1_jacobian_bound().value

    def _send_styles(self) -> None:
        """The scenario's straight mixture to the walker: every walker starts in ``base``; the
        mixture ramps in from style_start_s over style_start_ramp_s, sent quantised."""
        lim, w = self.limits, self.walker
        ramp = 1.0 if lim.style_start_ramp_s <= 0 else float(
            np.clip((w.t - lim.style_start_s) / lim.style_start_ramp_s, 0.0, 1.0))
        q = lim.style_weight_quantum
        W = np.round(self._wanted / q) * q if q > 0 else self._wanted.copy()
        W = W / np.maximum(W.sum(1, keepdims=True), 1e-12)
        W = ramp * W
        W[:, self.ref.styles.index(self.base)] += 1.0 - ramp
        if self._sent is None:
            self._sent = w.straight_style_weights.copy()
        ch = np.flatnonzero(np.any(np.abs(W - self._sent) > 1e-12, axis=1))
        if len(ch):
            w.set_straight_style(W[ch], ch)
            self._sent = W

    def step(self, goal, arrive_line=None) -> None:
        """Navigation on the measured positions and the commands of this scenario tick (the walker
        steps ``nav_every`` control ticks in :meth:`run`)."""
        pos = self.positions()
        w = self.walker
        self._send_styles()
        s = self.nav.update(pos, goal, self.period(), standing=~w.fell)
        if arrive_line is not None:  # arrival also when a character crosses its goal's line
            crossed = self.nav.active & (np.einsum("nk,nk->n", np.asarray(goal) - pos, arrive_line) < 0.0)
            self.nav.arrival_time = np.where(crossed, self.nav.t, self.nav.arrival_time)
            self.nav.active &= ~crossed
        pace = self._pace * np.sqrt(self._follow * self._step_f)
        if self._freq_graph is not None:
            G = self._freq_graph
            ph = self.gait_phase()
            pull = (G * np.sin(ph[None, :] - ph[:, None])).sum(1) / np.maximum(G.sum(1), 1e-12)
            pace = pace * (1.0 + self.limits.phase_freq_gain * pull)
        self.command(pace, s)
        self.record()

    def command(self, pace, slow) -> np.ndarray:
        """Send the navigation's walking heading and the pace to the walker: ``pace`` (n,) the
        scenario's eigenfrequency factor, times ``slow`` (n,) the navigation's speed factor in [0, 1]
        low-passed over ``cadence_tau_s`` (it jumps as others come in and out of range), clipped to
        the physics limits (and never below the straight styles' cadence floor). Straight at the
        nominal pace during ``hold_s``. Returns the cadence factors sent (n,)."""
        w, lim = self.walker, self.limits
        slow = np.asarray(slow, dtype=float)
        self.slow = slow
        W = w.straight_style_weights  # (n, K)
        cmin = W @ self.style_cadence_min  # (n,)
        self.cadence_lp = np.maximum(self.cadence_lp, cmin)
        if self.stops:  # the slow-down goes to the speed command (down to 0), the pace to the cadence
            rise = min(1.0, self.nav.dt / lim.speed_rise_s) if lim.speed_rise_s > 0 else 1.0
            self.speed_f = np.where(slow < self.speed_f, slow, self.speed_f + rise * (slow - self.speed_f))
            stop = np.where(self.stopped, self.speed_f < lim.go_above, self.speed_f < lim.stop_below)
            stop |= ~self.nav.active & ~w.fell  # arrived: stand
            stop &= w.t >= lim.hold_s + lim.stop_after_s  # not in the start transient
            new = stop & ~self.stopped
            self._go_time = np.where(self.stopped & ~stop, w.t, self._go_time)
            self._yaw_stop = np.where(new, self._yaw_sent, self._yaw_stop)  # heading held while stopped
            self.stopped = stop
            slow = np.ones(self.n)
        cad = np.clip(np.asarray(pace, dtype=float) * slow, cmin, lim.cadence_max)
        tau = self.cadence_tau_s
        if tau > 0:  # the zones' pace steps too (hurry: 1 -> 1.3 at once fell walkers mid-turn)
            cad = self.cadence_lp + min(1.0, self.nav.dt / tau) * (cad - self.cadence_lp)
        self.cadence_lp = cad
        self.cadence = cad
        if lim.drift_compensation:  # the styles' drifts, blended by weight, interpolated in cadence above 1
            d1, d2 = W @ self.style_drift[0], W @ self.style_drift[1]
            f = np.clip((cad - 1.0) / max(lim.cadence_max - 1.0, 1e-9), 0.0, 1.0)
            self.drift = d1 + f * (d2 - d1)
        if w.t < lim.hold_s:
            cad = self.cadence = np.ones(self.n)
            self._yaw_sent, self._speed_sent = self.yaw0.copy(), np.full(self.n, self.v_ref)
            w.set_command(yaw=self.yaw0, speed=self.v_ref)  # no turn at all in the start transient
            self.nav.theta = np.where(self.nav.active, self.yaw0, self.nav.theta)
        else:
            off = np.clip(nav.wrap(self.nav.theta - self.yaw0), -lim.heading_limit, lim.heading_limit)
            speed = self.v_ref * cad ** 2  # cadence = sqrt(speed / v_ref)
            yaw = self.yaw0 + off - self.drift
            if self.stops:  # walking: slower by the factor (low-passed over cadence_tau_s, as the cadence),
                # not below the cadence floor's speed (unless kept); stopped: speed 0, the heading held
                floor = self.v_ref * cmin ** 2 if lim.walk_speed_floor else 0.0
                a = min(1.0, self.nav.dt / tau) if tau > 0 else 1.0
                self._walk_f += a * (self.speed_f - self._walk_f)
                self._walk_f = np.where(self.stopped, self.speed_f, self._walk_f)  # sets off again at its factor
                speed = np.where(self.stopped, 0.0, np.maximum(speed * self._walk_f, floor))
                yaw = np.where(self.stopped | (w.t - self._go_time < lim.restart_hold_s), self._yaw_stop, yaw)
            self._yaw_sent = yaw
            self._speed_sent = np.broadcast_to(np.asarray(speed, dtype=float), (self.n,)).copy()
            w.set_command(yaw=yaw, speed=speed)
        return cad

    def check_contacts(self) -> None:
        """Record the contacts between characters now (pairs that touched, deepest penetration)."""
        pairs, dist = self._mj_scene.character_contacts(self.walker.model, self.walker.data, self._owner)
        t = self._touch
        t["checks"] += 1
        touching = np.zeros(self.n, dtype=bool)
        if len(pairs):
            t["ticks"] += 1
            t["pairs"].update(map(tuple, pairs.tolist()))
            self._touch_log.append((self.walker.t, pairs, self.walker.fell[pairs]))
            t["min_dist"] = min(t["min_dist"], float(dist.min()))
            t.setdefault("first_s", self.walker.t)
            touching[pairs.ravel()] = True
            up = ~self.walker.fell[pairs].any(1)  # between two characters still walking
            if up.any():
                t.setdefault("first_standing_s", self.walker.t)
                t["min_dist_standing"] = min(t.get("min_dist_standing", np.inf), float(dist[up].min()))
        self.rec["touching"].append(touching)
        if self._column_contact:
            hit = self._mj_scene.column_contacts(self.walker.data, self._owner, self._column_geoms)
            if len(hit):
                t["column_ticks"] = t.get("column_ticks", 0) + 1
                t.setdefault("column_characters", set()).update(hit.tolist())
                t.setdefault("first_column_s", self.walker.t)

    def record(self) -> None:
        r = self.rec
        r["t"].append(self.walker.t)
        r["pos"].append(self.positions().copy())
        r["yaw"].append(self.walker.pelvis_yaw())
        r["phase"].append(self.gait_phase())
        r["fell"].append(self.walker.fell.copy())
        r["theta"].append(self.nav.theta.copy())
        r["yaw_cmd"].append(self.walker.yaw_cmd.copy())
        r["speed_cmd"].append(self.walker.speed_cmd.copy())
        r["drift"].append(self.drift.copy())
        r["cadence"].append(self.cadence.copy())
        r["styles_sent"].append(self.walker.straight_style_weights.copy())
        r["yaw_sent"].append(np.array(self._yaw_sent, dtype=float))  # the commands as sent (replay_alone)
        r["speed_sent"].append(self._speed_sent.copy())
        r["stopped"].append(self.stopped.copy())
        r["speed_f"].append(self.speed_f.copy())

    # -- the loop ------------------------------------------------------------------------------

    def run(self, seconds: float | None, tick) -> dict:
        """Run ``seconds`` of simulated time (default the file's); ``tick(crowd)`` every
        ``nav_every`` control ticks (the scenario logic: goals, commands, :meth:`step`). Returns the
        physics metrics."""
        w = self.walker
        seconds = float(self.cfg.seconds if seconds is None else seconds)
        media = self.media
        progress = media.get("progress", False)
        n_ticks = int(round(seconds / w.dt))
        every = self.limits.nav_every
        rec = _VideoRecorder(w, media["video"], media.get("fps", 30), media.get("size", (640, 360))) \
            if media.get("video") else None
        view = _open_viewer(w) if media.get("viewer") else None
        w.controller_time = w.physics_time = 0.0
        wall0 = time.perf_counter()
        cpu0 = time.process_time()
        next_pct = 10
        done = False
        try:
            for k in range(n_ticks):
                if k % every == 0:
                    t0 = time.perf_counter()
                    tick(self)
                    if self.body_contact or self._column_contact:
                        self.check_contacts()
                    self.nav_time += time.perf_counter() - t0
                t_tick = time.perf_counter()
                w.step()
                if rec is not None:
                    rec(w)
                if view is not None:
                    if not view.is_running():
                        break
                    view.sync()
                    time.sleep(max(0.0, w.dt - (time.perf_counter() - t_tick)))
                if progress and 100 * (k + 1) >= next_pct * n_ticks:
                    print(f"crowd {self.label} (physics): {next_pct:3d}% ({w.t:.1f}/{seconds:.1f} s simulated, "
                          f"{int(w.fell.sum())} fallen, {time.perf_counter() - wall0:.0f} s wall)",
                          file=sys.stderr, flush=True)
                    next_pct += 10
            done = True
        finally:
            if rec is not None:
                rec.close(ok=done)  # an interrupted run leaves no partial video
            if view is not None:
                view.close()
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        pos = self.positions()
        dist = np.linalg.norm(pos - self.start, axis=1)
        fell = w.fell.copy()
        C = np.array(self.rec["cadence"]) if self.rec["cadence"] else np.ones((1, self.n))
        T = np.array(self.rec["t"]) if self.rec["t"] else np.zeros(1)
        m = {
            "mode": "physics",
            "characters": self.n,
            "duration_s": float(w.t),
            "all_standing": bool(not fell.any()),
            "fallen": int(fell.sum()),
            "fell": [bool(f) for f in fell],
            "fall_time_s": [None if not f else float(t) for f, t in zip(fell, w.fall_time)],
            "fall_causes": self._fall_causes(),
            "distance_m": float(dist.mean()),
            "distance_min_m": float(dist.min()),
            "realtime_factor": float(w.t / max(wall, 1e-9)),
            # simulated time / this process' CPU time: what the wall-clock factor would be on a core of its own
            "cpu_realtime_factor": float(w.t / max(cpu, 1e-9)),
            "controller_share": float(w.controller_time / max(w.physics_time, 1e-12)),
            "navigation_share": float(self.nav_time / max(w.physics_time, 1e-12)),
            "wall_s": float(wall),
            "physics_step_s": w.config.timestep,
            "control_period_s": w.dt,
            "cadence_max_sent": float(C.max()),
            "body_contact": self.body_contact,
            "body_contacts": self._contact_report(),
            "stops": {"speed_zero": self.stops, "why": None if self.stops else
                      "the walker cannot stand (walker_can_stand): the speed command keeps the cadence floor",
                      "stopped_s": self._stopped_time(T)},
            "physics_styles": {"start": self.base, "styles": list(self.straight), "turn_styles": list(self.limits.turn_styles)},
            "physics_limits": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.limits).items()},
        }
        if self._coupling_report is not None:
            m["physics_coupling"] = dict(self._coupling_report)
        if self._follow_used:  # soldiers: what acted, the couplings as one speed command
            after = T >= self.limits.hold_s
            m["physics_coupling"] = {**m.get("physics_coupling", {}),
                                     "speed_command": "v_ref * frequency_factor * step_factor (cadence = its sqrt)",
                                     "cadence_range": [float(C[after].min()), float(C.max())] if after.any() else None}
        if rec is not None:
            m["video"] = rec.info()
        return m

    def _contact_report(self) -> dict:
        t = self._touch
        pen = lambda d: float(max(0.0, -d)) if np.isfinite(d) else 0.0  # noqa: E731
        return {"pairs_touched": len(t["pairs"]),
                "contact_time_s": float(t["ticks"] * self.nav.dt),
                "first_contact_s": t.get("first_s"),
                "first_contact_standing_s": t.get("first_standing_s"),  # both characters still up
                "max_penetration_m": pen(t["min_dist"]),
                "max_penetration_standing_m": pen(t.get("min_dist_standing", np.inf)),
                "checked_every_s": self.nav.dt,
                # the scenario's columns as bodies in the scene (PhysicsLimits.column_bodies)
                "column_bodies": self._column_contact,
                "characters_touching_columns": len(t.get("column_characters", ())),
                "column_contact_time_s": float(t.get("column_ticks", 0) * self.nav.dt),
                "first_column_contact_s": t.get("first_column_s")}

    def _fall_causes(self) -> list[dict]:
        """Per fallen character (by fall time): what touched it in the :data:`FALL_TOUCH_WINDOW_S` before
        its fall, from the contacts checked every navigation tick. ``cause``: ``"touch"`` (a character still
        standing touched it: ``touched_by``), ``"fallen_body"`` (it walked into characters already down
        only: ``fallen_bodies``), ``"no_touch"`` (nothing touched it: its own gait under the crowd's
        commands), or ``None`` without body contact (nothing was checked)."""
        w = self.walker
        out = []
        for c in np.flatnonzero(w.fell)[np.argsort(w.fall_time[w.fell])]:
            tf = float(w.fall_time[c])
            up, down = set(), set()
            for t, pairs, fell in self._touch_log:
                if not tf - FALL_TOUCH_WINDOW_S <= t <= tf:
                    continue
                for (a, b), (fa, fb) in zip(pairs.tolist(), fell.tolist()):
                    if c not in (a, b) or (fa if a == c else fb):  # not c, or c already down
                        continue
                    other, other_down = (b, fb) if a == c else (a, fa)
                    (down if other_down else up).add(int(other))
            cause = None if not self.body_contact else "touch" if up else "fallen_body" if down else "no_touch"
            out.append({"character": int(c), "time_s": tf, "cause": cause, "touched_by": sorted(up),
                        "fallen_bodies": sorted(down - up)})
        return out

    def _stopped_time(self, T) -> float:
        """Mean time per character commanded speed 0 [s]."""
        S = np.array(self.rec["stopped"]) if self.rec["stopped"] else np.zeros((1, self.n), bool)
        return float(S.sum(0).mean() * self.nav.dt)

    def arrays(self) -> dict:
        out = {k: np.array(v) for k, v in self.rec.items()}
        out["standing"] = ~out["fell"] if len(out["fell"]) else np.ones((0, self.n), bool)
        return out


class _VideoRecorder:
    """Offscreen frames of the physics scene into an MP4 (:class:`synergait.render.VideoWriter`), a
    :class:`~synergait.render.CrowdCamera` following the crowd's centre and backing off with its spread.
    Called after every control tick."""

    def __init__(self, walker: PhysicsWalker, path, fps: int, size):
        os.environ.setdefault("MUJOCO_GL", "osmesa")
        from synergait.render import CrowdCamera, VideoWriter, offscreen_renderer

        width, height = (int(v) for v in size)
        self.renderer = offscreen_renderer(walker.model, width, height)
        self.walker, self.path, self.size = walker, str(path), (width, height)
        self.pelvis = np.array([i.body["pelvis"] for i in walker.idx])
        self.cam = CrowdCamera(elevation=-25.0, min_distance=3.5, lone_spread=0.0)
        self.every = max(1, int(round(1.0 / (fps * walker.dt))))
        self.fps = 1.0 / (self.every * walker.dt)  # a whole number of control ticks per frame: real time
        self.writer = VideoWriter(self.path, (width, height), self.fps)
        self.k = 0

    @property
    def frames(self) -> int:
        return self.writer.n_frames

    def __call__(self, walker: PhysicsWalker) -> None:
        if self.k % self.every == 0:
            self.renderer.update_scene(walker.data, camera=self.cam.follow(walker.data.xpos[self.pelvis]))
            self.writer.send(np.ascontiguousarray(self.renderer.render()))
        self.k += 1

    def close(self, ok: bool = True) -> None:
        self.renderer.close()
        self.writer.close(ok)

    def info(self) -> dict:
        return {"path": self.path, "frames": self.frames, "fps": self.fps, "width": self.size[0], "height": self.size[1]}


def walker_can_stand(walker) -> bool:
    """Whether the physics walker says it stops and stands on a speed-0 command in a crowd
    (``PhysicsWalker.can_stand``, absent: False). Explicit, not "has a standing controller": with
    the standing branch at 6b6f143 merged, stop = "on" felled 12 of 12 emotion-group walkers and 16 of 16
    folk dancers (stops early in a walk fell: a stop 4 s after the start fell at 6.2 s, at 10 s it
    stood), against 5 and 7 with the cadence floor. With the stops of the standing branch (24 of 24
    stop moments of a lone walker stand) stop = "on" felled 5 / 8 / 7 of 12 emotion-group walkers over start
    seeds 0 / 1 / 2 (0 / 1 / 6 with the cadence floor) and 14 / 8 / 13 of 16 folk dancers (11 / 7 / 11):
    bench crowd_seeds --seeds 0 1 2 --stop on / auto, the full scenario durations."""
    return bool(getattr(walker, "can_stand", False))


def _characters_collide(model, owner) -> bool:
    """Whether MuJoCo's contype / conaffinity filter lets two characters' geoms collide."""
    ct, ca = model.geom_contype, model.geom_conaffinity
    a, b = owner == 0, owner == 1
    if not a.any() or not b.any():
        return False
    return bool(np.any(ct[a][:, None] & ca[b][None, :]) or np.any(ct[b][:, None] & ca[a][None, :]))


def _open_viewer(walker: PhysicsWalker):
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise ViewerError("--viewer needs a display (DISPLAY is not set); use --video out.mp4 "
                          "(or run under xvfb-run)")
    import mujoco.viewer

    return mujoco.viewer.launch_passive(walker.model, walker.data)


def _check_style(cfg, style, key):
    from synergait.learning import mocap

    from .cpg_reference import load_default_model

    model = load_default_model()
    if style not in model.styles or not model.styles[style].periodic or style not in mocap.SHIPPED_GAITS:
        ok = [s for s in mocap.SHIPPED_GAITS if s in model.styles]
        raise sc.ScenarioError(f"{cfg.source}: key {key!r} = {style!r} is not a periodic style of the shipped "
                               f"synergy model that physics mode can walk (styles: {', '.join(ok)})")


_NO_PHYSICS = {"pca_vs_sources": ("; the shipped 4-source synergy model drives every physics body, so a 3-source "
                                   "and a PCA-driven walker cannot be compared in physics"),
               "arm_raise": ("; its one-shot arm movement is learned with the weight shift of a standing punch, "
                             "which the balance controller does not compensate"),
               "sync_topologies": ("; it compares coupling graphs of 30 walkers against their contraction bound, "
                                   "a kinematic measurement")}


def replay_alone(crowd: PhysicsCrowd, character: int) -> dict:
    """Walk one character of a finished physics crowd run alone: a lone walker of the crowd's configuration
    (reference styles, intra-character coupling, gains, walker configuration, start pose, phase and seed) given
    the heading, speed and straight-style commands that character was sent, at the times it was sent them.
    Whether a crowd character's fall is its own gait's under those commands or the crowd's doing (a touch, a
    body walked into): up to its first touch the lone walker walks the crowd character's path (MuJoCo steps
    every character on its own while none touch), so ``alone_fall_s`` equal to ``crowd_fall_s`` with no touch
    before it is the walker's fall. Scenarios that drive the CPG itself (the folk dance's music, Osc1 coupling)
    and felt columns are not replayed: :class:`PhysicsCrowdError`. Returns ``character``, ``crowd_fall_s``,
    ``alone_fall_s`` (None: stayed up), ``first_touch_s`` (its first contact with another character, None:
    none), ``seconds`` and ``path_deviation_m`` (largest pelvis distance between the two up to the first touch,
    its fall or the end)."""
    cfg = crowd.cfg
    if not 0 <= int(character) < crowd.n:
        raise PhysicsCrowdError(f"replay_alone: character {character!r}: the crowd has characters 0..{crowd.n - 1}")
    c = int(character)
    if crowd._cpg_driven:
        raise PhysicsCrowdError(f"replay_alone: scenario {cfg.name!r} drives the CPG itself (music or Osc1 coupling): "
                                f"its commands alone do not replay it")
    if crowd._column_contact:
        raise PhysicsCrowdError(f"replay_alone: scenario {cfg.name!r} ran with felt columns (column_bodies)")
    r = crowd.rec
    T, yaw, speed, styles = (np.array(r[k]) for k in ("t", "yaw_sent", "speed_sent", "styles_sent"))
    pos = np.array(r["pos"])[:, c]
    walker = crowd.new_walker([c])
    k = 0
    sent = walker.straight_style_weights[0].copy()
    alone = np.zeros((len(T), 2))

    def send(wk):  # the commands recorded at this time (before the crowd stepped from it)
        nonlocal k, sent
        while k < len(T) and T[k] <= wk.t + 1e-9:
            if np.any(np.abs(styles[k, c] - sent) > 1e-12):
                sent = styles[k, c].copy()
                wk.set_straight_style(sent[None], np.array([0]))
            wk.set_command(yaw=float(yaw[k, c]), speed=None if np.isnan(speed[k, c]) else float(speed[k, c]))
            alone[k] = wk.pelvis_pos()[0, :2]
            k += 1

    send(walker)
    walker.run(float(crowd.walker.t), stop_on_fall=False, callback=send)
    touch = np.array(r["touching"])[:, c] if r["touching"] else np.zeros(len(T), bool)
    first = int(np.argmax(touch)) if touch.any() else len(T)
    cf = crowd.walker.fall_time[c]
    upto = min(first, int(np.searchsorted(T, cf, side="right")))  # a fallen body is touched unchecked
    dev = np.hypot(*(alone[:upto] - pos[:upto]).T) if upto else np.zeros(1)
    return {"character": c, "crowd_fall_s": float(cf) if crowd.walker.fell[c] else None,
            "alone_fall_s": float(walker.fall_time[0]) if walker.fell[0] else None,
            "first_touch_s": float(T[first]) if first < len(T) else None, "seconds": float(crowd.walker.t),
            "path_deviation_m": float(dev.max())}


def physics_backend(cfg, limits: PhysicsLimits, progress=False, video=None, viewer=False, fps=30, size=(640, 360)):
    """The factory ``make(start, yaw, phase0, styles, columns=None, column_radius=0.3, media=True,
    label="")`` of physics crowds (:class:`PhysicsCrowd`); ``media`` False: no video / viewer / progress."""

    def make(start, yaw, phase0, styles, columns=None, column_radius=0.3, media=True, label=""):
        md = {"progress": progress, "video": video, "viewer": viewer, "fps": fps, "size": size} if media else {}
        return PhysicsCrowd(cfg, start, yaw, phase0, styles, limits, columns=columns, column_radius=column_radius,
                     label=label or cfg.name, media=md)

    return make


def run_crowd(cfg, seconds: float | None = None, viewer: bool = False, video=None, progress: bool = True,
              limits: PhysicsLimits | None = None, rng: np.random.Generator | None = None,
              fps: int = 30, size=(640, 360), trace: dict | None = None, replay: int | None = None) -> dict:
    """Run a scenario (name, path or validated config) with MuJoCo physics characters: the
    scenario module of its kind (:data:`synergait.controllers.scenarios.KINDS`) on :class:`PhysicsCrowd`.

    seconds: override the file's duration [s]; viewer: show it in the interactive MuJoCo viewer
    (:class:`ViewerError` without a display); video: write an MP4 (offscreen, MUJOCO_GL=osmesa by
    default) of ``fps`` frames/s and ``size`` (w, h); progress: a percentage line on stderr every
    10 %; limits: :class:`PhysicsLimits`; rng: randomness (default ``default_rng(seed)`` of the file,
    drawn as the kinematic scenario draws it); trace: a dict filled in place with the recorded arrays
    per navigation update (``t`` (T,), ``pos`` (T, n, 2), ``phase`` (T, n) [rad], ``fell``, ``theta``,
    ``cadence``, ``styles_sent`` ..., the scenario's own records), the ``walker`` and the ``crowd``; replay:
    a character walked alone afterwards on its recorded commands (:func:`replay_alone`, under ``replay_alone``
    in the metrics; a scenario it cannot replay gives ``{"character", "error"}`` there, the run's metrics kept;
    a character the scenario does not have is refused before the run). Returns a
    JSON-ready dict of metrics. Raises :class:`PhysicsCrowdError` for kinds physics mode does not run."""
    cfg = sc.load_scenario(cfg) if isinstance(cfg, (str, os.PathLike)) else cfg
    kind = cfg.kind
    if kind not in sc.KINDS:
        why = _NO_PHYSICS.get(kind, "")
        raise PhysicsCrowdError(f"scenario {cfg.name!r} ({cfg.source}): kind {kind!r} has no physics mode; "
                                f"physics mode runs the kinds {', '.join(SUPPORTED_KINDS)}{why} "
                                f"(run it without --physics)")
    if kind == "folk_dance" and cfg.dance.route == "return":
        raise PhysicsCrowdError(f"scenario {cfg.name!r} ({cfg.source}): key 'dance.route' = 'return' has no physics "
                                f"mode: the physics walker's heading is held within heading_limit of its start heading "
                                f"(no turning back); run it without --physics, or with route = \"line\"")
    if viewer and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise ViewerError("--viewer needs a display (DISPLAY is not set); use --video out.mp4 (or run under xvfb-run)")
    limits = PhysicsLimits() if limits is None else limits
    rng = np.random.default_rng(cfg.seed) if rng is None else rng
    make = physics_backend(cfg, limits, progress, video, viewer, fps, size)
    if replay is not None:
        make_crowd = make

        def make(start, *a, **k):
            if not 0 <= int(replay) < len(start):
                raise PhysicsCrowdError(f"scenario {cfg.name!r}: replay character {replay}: it has characters "
                                        f"0..{len(start) - 1}")
            return make_crowd(start, *a, **k)
    m, tr = sc.KINDS[kind].run(cfg, make, rng, seconds)
    be = tr.pop("backend")
    if replay is not None:
        try:
            m["replay_alone"] = replay_alone(be, int(replay))
        except PhysicsCrowdError as exc:
            m["replay_alone"] = {"character": int(replay), "error": str(exc)}
    from .cpg_reference import load_default_model

    m["scenario"] = cfg.name
    m["kind"] = kind
    from .cpg_reference import default_model_path

    m["model"] = sc.model_info(load_default_model(), str(default_model_path()))  # physics walks the shipped model
    if trace is not None:
        trace.update(tr)
        trace["walker"] = be.walker
        trace["crowd"] = be
    return m
