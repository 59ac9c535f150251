"""Many-character scenarios with MuJoCo physics humanoids (``synergait crowd SCENARIO --physics``).

The characters are :class:`~synergait.controllers.physics.PhysicsWalker` humanoids in one scene,
driven by the live synergy CPG (:class:`~synergait.controllers.cpg_reference.CPGReference`, the
shipped model, one CPG character per humanoid) and the SIMBICON / Coros balance feedback. They
move only through their actuators: nothing is applied to any free joint, nothing is teleported,
the scene has no equality constraints. Body geoms do not collide with each other (conaffinity 0),
so the navigation keeps the characters apart and the metrics count body-radius overlaps.

The scenario logic is the kinematic one (:mod:`synergait.controllers.scenarios`): the heading
dynamics of eq. 5.7 (:class:`PhysicsNav` subclasses the kinematic :class:`~scenarios.World` and
runs its neighbour lists, heading rate, turn-away, speed factor and the heading low pass), on the
pelvis positions of the *physics* characters every ``nav_every`` control ticks; the walking
heading ``theta`` and the pace become ``walker.set_command(yaw=..., speed=...)`` (cadence =
sqrt(speed / reference speed), so speed = v_ref pace^2). The folk dance's zones, lanes, music
error and style ramp are the kinematic ``_run_folk_dance``'s formulas (written out here: they are
inline there). Music goes through the CPGReference's SynergyCPG (``ref.cpg.set_drive``), styles
through :meth:`PhysicsWalker.set_straight_style`, coupling through ``ref.cpg.set_coupling`` and the
eigenfrequencies (below), all after ``begin``.

Physics-mode limits (:class:`PhysicsLimits`, reported in the metrics under ``physics_limits``).
The balance gains are tuned on the walk style, walking straight and turning after 3 s; each limit
below was found by a run that fell without it (the numbers are the defaults):

* ``hold_s`` 2 s: walked straight at the nominal pace, no heading command (a turn in the start
  transient fells the walker).
* ``drift_compensation``: the physics walker walks off its commanded heading by a steady drift
  angle (left, about 19 deg for walk at nominal cadence, more at higher cadence, about 5 deg for
  walk_forward); :func:`calibrate` measures it per style at cadence 1 and ``cadence_max`` with a
  short one-character rollout (cached), and the command is ``theta - drift`` (blended by the style
  weights, interpolated in cadence). An online estimate was unstable (it took turn lag for drift).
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
  dance's style change follows the kinematic ramp (``style_weight_max``, ``style_ramp_s`` can cap it
  or make it a timed switch).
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
* Physics characters cannot stand still (no standing controller): an arrived character walks on
  along its heading; arrival counts within ``nav.arrive_radius`` of the goal or when the goal lies
  behind it within ``arrive_behind_m``. A fallen character stays where it fell, an obstacle.
* Emotion groups (the kinematic ``_run_emotion_groups``: start, goals, the proximity contagion of
  the style_b weight, columns as navigation obstacles; the file's gaits are the kinematic model's
  PCA stand-ins, physics walks the shipped styles of the same names, reported as ``physics_styles``).
  Every walker starts in walk and its own style ramps in from ``style_start_s`` 1 s over
  ``style_start_ramp_s`` 1 s, and the low-passed cadence is kept at the straight styles' minimum
  (``cadence_min_styles``): with the ramp from hold_s on, the walk_forward group's front walker
  (3 m before the middle column) started its first avoidance turn mid-ramp at the low pass's 0.93
  cadence and fell at 4.1 s; both changes together keep it up. The contagion weights go to
  ``set_straight_style`` in steps of ``style_weight_quantum``. Arrival also counts when a character crosses its goal's line (dodges took characters
  past their goals more than arrive_behind_m aside; they turned back towards the goal, the heading
  command flipped at the +-heading_limit clip and three fell). Physics walkers cannot slow below
  cadence_min nor stop, so the head-on crossing has body-radius overlaps the kinematic run avoids;
  a 45 deg heading limit (30 s: 5 overlaps, 5 column overlaps; defaults 5 / 6) and with it
  max_turn_rate 0.5 rad/s (4 / 4, one walker fell) did not help: the defaults stay.
* Soldiers (the kinematic ``_run_soldiers``: guide, slots, the distance-frequency coupling
  ``w = w0 + m_freq d`` clipped to ``max_freq_change`` and the step-size coupling ``1 + m_step d``
  on the along-track distance d to the guide). The walker's speed command sets its cadence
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
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
import warnings
from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import numpy as np

from . import coupling as cpl
from . import navigation as nav
from . import scenarios as sc
from .contraction import ContractionWarning
from .contraction import check as _check
from .physics import PhysicsWalker, WalkerConfig
from .errors import ControllerError

TWO_PI = 2.0 * np.pi
SUPPORTED_KINDS = ("folk_dance", "lockstep", "emotion_groups", "soldiers")


class PhysicsCrowdError(ControllerError, ValueError):
    """A scenario that physics mode cannot run; the message names the scenario, its kind and the
    kinds physics mode supports."""


class ViewerError(ControllerError, RuntimeError):
    """The interactive viewer cannot open here (no display)."""


@dataclass(frozen=True)
class PhysicsLimits:
    """Command limits of physics mode (see the module docstring for why each is there).
    Angles [rad], rates [rad/s], times [s], distances [m]; cadences are eigenfrequency factors."""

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
    style_weight_max: float = 1.0
    style_ramp_s: float = 0.0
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


# ---------------------------------------------------------------------------------------------
# navigation on measured positions


class PhysicsNav(sc.World):
    """The kinematic World's navigation on positions measured from physics characters.

    Subclasses :class:`scenarios.World` for its navigation methods (neighbour lists, eq. 5.7
    heading rate, speed factor) and sets only the attributes those read: no CPG and no kinematic
    characters are made. pos (n, 2) [m], yaw (n,) [rad]; dt [s] between :meth:`update` calls.
    """

    def __init__(self, cfg: dict, pos, yaw, dt: float, limits: PhysicsLimits, columns=None,
                 column_radius: float = 0.3, max_neighbours: int = 12):
        nv = cfg["nav"]
        pos = np.array(pos, dtype=float)
        n = len(pos)
        self.cfg, self.dt, self.n = cfg, float(dt), n
        self.turn_rate_cap = min(float(nv["max_turn_rate"]), limits.max_turn_rate)
        self.navp = replace(nav.NavParams(), gain_goal=nv["gain_goal"], gain_avoid=nv["gain_avoid"],
                            gain_pcoll=nv["gain_pcoll"], max_turn_rate=self.turn_rate_cap)
        self.columns = np.zeros((0, 2)) if columns is None else np.asarray(columns, dtype=float).reshape(-1, 2)
        self.column_radius = float(column_radius)
        self._pos = pos
        self._prev = pos.copy()
        self.phi = np.array(yaw, dtype=float)  # navigation heading (eq. 5.7 state) [rad]
        self.theta = self.phi.copy()  # walking heading (low pass of one step cycle) [rad]
        self.turn_rate = np.zeros(n)
        self.vel = np.zeros((n, 2))
        self.active = np.ones(n, dtype=bool)
        self.arrival_time = np.full(n, np.inf)
        self.avoid_weight = 1.0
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
        self.t = 0.0

    @property
    def pos(self) -> np.ndarray:
        return self._pos

    def update(self, pos, goal, period, standing=None) -> np.ndarray:
        """One navigation step on measured positions pos (n, 2) [m] towards goals (n, 2) [m];
        period (n,) [s]: the step cycle of the low pass; standing (n,) bool: characters that have
        not fallen (the others stop navigating; they stay obstacles). Updates ``phi``, ``theta``,
        ``vel``, ``active`` in place; returns the speed factor (n,) in [0, 1]."""
        dt, nv = self.dt, self.cfg["nav"]
        self._pos = np.asarray(pos, dtype=float)
        v = (self._pos - self._prev) / dt
        self._prev = self._pos.copy()
        a = min(1.0, dt / 0.5)
        self.vel = (1 - a) * self.vel + a * v  # the kinematic World's 0.5 s velocity low pass
        if standing is not None:
            self.active &= np.asarray(standing, dtype=bool)
        idx, off, dist = self._neighbours()
        rate = self._heading_rate(goal, idx, off, dist)
        if self.personal_space > 0 and dist.size:  # physics mode: side-by-side neighbours repel too
            bearing = nav.wrap(np.arctan2(off[..., 1], off[..., 0]) - self.phi[:, None])  # (n, K)
            push = np.clip(1.0 - dist / self.personal_space, 0.0, 1.0) * np.where(bearing > 0.0, -1.0, 1.0)
            rate = rate + np.where(self.active, self.personal_gain * push.sum(1), 0.0)
        away = nav.wrap(self.phi - self._blocker)
        if nv["turn_away"]:
            rate = rate + (1.0 - self._held) * self.navp.max_turn_rate * np.where(away > 0.0, 1.0, -1.0) * self.active
        self.phi = nav.wrap(self.phi + dt * rate)
        theta, turn_rate = nav.lowpass_heading(self.theta, self.phi, dt, self.lowpass_cycles * np.asarray(period),
                                               self.turn_rate_cap)
        self.theta = np.where(self.active, theta, self.theta)
        self.turn_rate = np.where(self.active, turn_rate, 0.0)
        s = self._speed_factor(nav.heading_vectors(self.theta), idx, off, dist)
        self._held = s
        self._tick += 1
        self.t += dt
        d = np.asarray(goal, dtype=float) - self._pos
        dist_g = np.hypot(d[:, 0], d[:, 1])
        behind = (np.einsum("nk,nk->n", d, nav.heading_vectors(self.theta)) < 0.0) & (dist_g < self.arrive_behind)
        arrived = self.active & ((dist_g < nv["arrive_radius"]) | behind)
        self.arrival_time = np.where(arrived, self.t, self.arrival_time)
        self.active = self.active & ~arrived
        return s


# ---------------------------------------------------------------------------------------------
# the physics crowd


class Calibration(NamedTuple):
    gait_hz: float  # gait frequency at nominal cadence [Hz]
    drift_rad: float  # walking direction (COM displacement) minus the commanded heading [rad]


@functools.lru_cache(maxsize=8)
def calibrate(style: str = "walk", seconds: float = 10.0, base: str = "walk", switch_s: float = 2.0,
              blend: str = "hinges", cadence: float = 1.0) -> Calibration:
    """One physics character walking straight ahead (heading 0) for ``seconds`` on the live CPG,
    starting in ``base`` at nominal cadence and switched to ``style`` and ``cadence`` at
    ``switch_s`` (a start straight into some styles falls); over the second half: the slope of its
    unwrapped gait phase [Hz] and the direction of its pelvis displacement [rad] (the walker walks
    off its heading by a steady drift angle that depends on style and cadence). Cached."""
    from .cpg_reference import CPGReference

    styles = tuple(dict.fromkeys([base, style]))
    w = PhysicsWalker(CPGReference(style=base, styles=styles), config=WalkerConfig(cpg_style_blend=blend))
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


class Crowd:
    """The physics scene of a scenario: walker, navigation, progress, video/viewer, timing.

    start (n, 2) [m], yaw (n,) [rad], phase01 (n,) in [0, 1); styles: the CPG reference's styles
    (its first is the walking style)."""

    def __init__(self, cfg: dict, start, yaw, phase01, styles, limits: PhysicsLimits,
                 columns=None, label: str = ""):
        from synergait.mjcf.scene import Pose

        from .balance import load_gains
        from .cpg_reference import CPGReference

        self.cfg, self.limits, self.label = cfg, limits, label
        styles = tuple(dict.fromkeys(list(styles) + list(limits.turn_styles)))
        # the oscillators of one character follow its Osc1 through the intra-character coupling: a
        # stronger one keeps them together when music or other characters pull Osc1 (physics limit)
        self.intra_k = max(float(cfg["model"]["intra_k"]), limits.intra_k_min)
        self.ref = CPGReference(style=styles[0], styles=styles, coupling_k=self.intra_k)
        wc = WalkerConfig(max_turn_rate=limits.max_turn_rate, cpg_turn_styles=tuple(limits.turn_styles),
                          cpg_style_blend=limits.style_blend, turn_blend_rad=limits.turn_blend_rad,
                          cpg_turn_blend_max=limits.turn_blend_max)
        start = np.asarray(start, dtype=float)
        self.n = len(start)
        self.yaw0 = np.asarray(yaw, dtype=float)
        poses = [Pose(float(x), float(y), 0.88, float(a)) for (x, y), a in zip(start, self.yaw0)]
        self.walker = PhysicsWalker(self.ref, load_gains(), n_characters=self.n, poses=poses, config=wc,
                                    seed=int(cfg["seed"]), phase0=np.mod(np.asarray(phase01, dtype=float), 1.0))
        self.start = start
        self.v_ref = float(self.ref.speed_mps)
        self.nav = PhysicsNav(cfg, start, self.yaw0, limits.nav_every * self.walker.dt, limits, columns=columns)
        self.rec = {"t": [], "pos": [], "yaw": [], "phase": [], "fell": [], "theta": [], "yaw_cmd": [], "speed_cmd": [],
                    "drift": []}
        # walking-direction drift per character [rad]: the calibrated drifts of its straight styles,
        # blended by their weights; the heading command is theta minus it
        # (2, K): drift of each pure style at cadence 1 and at cadence_max [rad] (turn styles: the base's)
        K = len(self.ref.styles)
        self.style_drift = np.zeros((2, K))
        if limits.drift_compensation:
            for j, cad in enumerate((1.0, max(limits.cadence_max, 1.0))):
                d0 = calibrate(styles[0], base=styles[0], blend=limits.style_blend, cadence=cad).drift_rad
                for k, st in enumerate(self.ref.styles):
                    self.style_drift[j, k] = d0 if (st in limits.turn_styles or st == styles[0]) else calibrate(
                        st, base=styles[0], blend=limits.style_blend, cadence=cad).drift_rad
        # per style minimum cadence (walk_forward falls below its nominal cadence)
        mins = dict(limits.cadence_min_styles)
        self.style_cadence_min = np.array([max(limits.cadence_min, mins.get(st, limits.cadence_min))
                                           for st in self.ref.styles])  # (K,)
        self.drift = np.full(self.n, self.style_drift[0, self.ref.styles.index(styles[0])])
        self.nav_time = 0.0
        self.cadence = np.ones(self.n)  # eigenfrequency factor last sent
        self.slow = np.ones(self.n)  # low-passed speed factor of the navigation
        self.cadence_lp = np.ones(self.n)  # low-passed cadence sent (pace x slow-down)

    # -- per navigation update -----------------------------------------------------------------

    def positions(self) -> np.ndarray:
        return self.walker.pelvis_pos()[:, :2]

    def gait_phase(self) -> np.ndarray:
        """Gait phase per character (n,) [rad], wrapped to [0, 2 pi) (the walker's, reset at contact)."""
        return np.mod(TWO_PI * self.walker.phase, TWO_PI)

    def period(self) -> np.ndarray:
        """Step cycle per character (n,) [s] of the CPG at its present eigenfrequency."""
        return TWO_PI / np.maximum(np.asarray(self.ref.cpg.w0, dtype=float), 1e-3)

    def command(self, pace, slow) -> np.ndarray:
        """Send the navigation's walking heading and the pace to the walker: ``pace`` (n,) the
        scenario's eigenfrequency factor, times ``slow`` (n,) the navigation's speed factor in [0, 1]
        low-passed over ``cadence_tau_s`` (it jumps as others come in and out of range), clipped to
        the physics limits. Straight at the nominal pace during ``hold_s``. Returns the cadence
        factors sent (n,)."""
        w, lim = self.walker, self.limits
        slow = np.asarray(slow, dtype=float)
        self.slow = slow
        W = w.straight_style_weights  # (n, K)
        cmin = W @ self.style_cadence_min  # (n,)
        cad = np.clip(np.asarray(pace, dtype=float) * slow, cmin, lim.cadence_max)
        if lim.cadence_tau_s > 0:  # the zones' pace steps too (hurry: 1 -> 1.3 at once fell walkers mid-turn)
            cad = self.cadence_lp + min(1.0, self.nav.dt / lim.cadence_tau_s) * (cad - self.cadence_lp)
        self.cadence_lp = cad
        self.cadence = cad
        if lim.drift_compensation:  # the styles' drifts, blended by weight, interpolated in cadence above 1
            d1, d2 = W @ self.style_drift[0], W @ self.style_drift[1]
            f = np.clip((cad - 1.0) / max(lim.cadence_max - 1.0, 1e-9), 0.0, 1.0)
            self.drift = d1 + f * (d2 - d1)
        if w.t < lim.hold_s:
            cad = self.cadence = np.ones(self.n)
            w.set_command(yaw=self.yaw0, speed=self.v_ref)  # no turn at all in the start transient
            self.nav.theta = np.where(self.nav.active, self.yaw0, self.nav.theta)
        else:
            off = np.clip(nav.wrap(self.nav.theta - self.yaw0), -lim.heading_limit, lim.heading_limit)
            w.set_command(yaw=self.yaw0 + off - self.drift, speed=self.v_ref * cad ** 2)  # cadence = sqrt(speed / v_ref)
        return cad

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

    # -- the loop ------------------------------------------------------------------------------

    def run(self, seconds: float, tick, progress: bool = True, video=None, viewer: bool = False,
            fps: int = 30, size=(640, 360)) -> dict:
        """Run ``seconds`` of simulated time; ``tick(crowd)`` every ``nav_every`` control ticks
        (scenario logic: goals, navigation, commands, records). Returns the physics metrics."""
        w = self.walker
        n_ticks = int(round(seconds / w.dt))
        every = self.limits.nav_every
        rec = _VideoRecorder(w, video, fps, size) if video else None
        view = _open_viewer(w) if viewer else None
        w.controller_time = w.physics_time = 0.0
        wall0 = time.perf_counter()
        next_pct = 10
        try:
            for k in range(n_ticks):
                if k % every == 0:
                    t0 = time.perf_counter()
                    tick(self)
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
        finally:
            if rec is not None:
                rec.close()
            if view is not None:
                view.close()
        wall = time.perf_counter() - wall0
        pos = self.positions()
        dist = np.linalg.norm(pos - self.start, axis=1)
        fell = w.fell.copy()
        m = {
            "mode": "physics",
            "characters": self.n,
            "duration_s": float(w.t),
            "all_standing": bool(not fell.any()),
            "fallen": int(fell.sum()),
            "fell": [bool(f) for f in fell],
            "fall_time_s": [None if not f else float(t) for f, t in zip(fell, w.fall_time)],
            "distance_m": float(dist.mean()),
            "distance_min_m": float(dist.min()),
            "realtime_factor": float(w.t / max(wall, 1e-9)),
            "controller_share": float(w.controller_time / max(w.physics_time, 1e-12)),
            "navigation_share": float(self.nav_time / max(w.physics_time, 1e-12)),
            "wall_s": float(wall),
            "physics_step_s": w.config.timestep,
            "control_period_s": w.dt,
            "physics_limits": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.limits).items()},
        }
        if rec is not None:
            m["video"] = rec.info()
        return m

    def arrays(self) -> dict:
        return {k: np.array(v) for k, v in self.rec.items()}


class _VideoRecorder:
    """Offscreen frames of the physics scene into an MP4 (imageio-ffmpeg), the camera set up as
    ``synergait play --physics`` does (:func:`synergait.commands.play._camera`) and following the
    crowd's centre, backing off with its spread. Called after every control tick."""

    def __init__(self, walker: PhysicsWalker, path, fps: int, size):
        os.environ.setdefault("MUJOCO_GL", "osmesa")
        import mujoco

        from synergait.commands.play import _camera

        try:
            import imageio_ffmpeg
        except ImportError:
            raise sc.RenderError("--video needs imageio-ffmpeg (pip install 'synergait[video]')") from None
        width, height = (int(v) // 16 * 16 for v in size)
        m = walker.model
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
        try:
            self.renderer = mujoco.Renderer(m, height=height, width=width)
        except Exception as exc:  # no GL context
            raise sc.RenderError(f"no offscreen GL context for MuJoCo (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): "
                                 f"{exc}; install libosmesa6 (apt-get install -y libosmesa6) or set MUJOCO_GL=egl") from None
        self.walker, self.path, self.size = walker, str(path), (width, height)
        self.pelvis = np.array([i.body["pelvis"] for i in walker.idx])
        self.cam = _camera(m, walker.data, int(self.pelvis[0]))
        self.cam.elevation = -25.0
        self.every = max(1, int(round(1.0 / (fps * walker.dt))))
        self.fps = 1.0 / (self.every * walker.dt)  # a whole number of control ticks per frame: real time
        self.writer = imageio_ffmpeg.write_frames(self.path, (width, height), fps=self.fps, macro_block_size=16,
                                                  quality=7)
        self.writer.send(None)
        self.k = 0
        self.frames = 0
        self.centre = None

    def __call__(self, walker: PhysicsWalker) -> None:
        if self.k % self.every == 0:
            p = walker.data.xpos[self.pelvis]  # (n, 3)
            c = p.mean(0)
            self.centre = c if self.centre is None else 0.9 * self.centre + 0.1 * c
            spread = float(np.max(np.linalg.norm(p[:, :2] - c[:2], axis=1))) if len(p) > 1 else 0.0
            self.cam.lookat[:] = [self.centre[0], self.centre[1], 0.8]
            self.cam.distance = max(3.5, 1.6 * spread + 3.0)
            self.renderer.update_scene(walker.data, camera=self.cam)
            self.writer.send(np.ascontiguousarray(self.renderer.render()))
            self.frames += 1
        self.k += 1

    def close(self) -> None:
        self.renderer.close()
        self.writer.close()

    def info(self) -> dict:
        return {"path": self.path, "frames": self.frames, "fps": self.fps, "width": self.size[0], "height": self.size[1]}


def _open_viewer(walker: PhysicsWalker):
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise ViewerError("--viewer needs a display (DISPLAY is not set); use --video out.mp4 "
                          "(or run under xvfb-run)")
    import mujoco.viewer

    return mujoco.viewer.launch_passive(walker.model, walker.data)


def _zone_mean(val, zone, k):
    sel = zone == k
    return float(val[sel].mean()) if sel.any() else None


# ---------------------------------------------------------------------------------------------
# folk dance


def _run_folk_dance(cfg, seconds, limits, rng, progress, video, viewer, fps, size, trace) -> dict:
    dn, mu, sp, hu, rs = cfg["dance"], cfg["music"], cfg["separate"], cfg["hurry"], cfg["resync"]
    style0 = "walk"  # the shipped model's style the balance gains are tuned on (the files' gaits are PCA stand-ins)
    sep_style = sp["style"]
    _check_style(cfg, sep_style, "separate.style")
    nc = dn["couples"]
    n = 2 * nc
    side, lane0, start, z = sc.folk_dance_layout(dn)  # partner A left (+y), partner B right
    phase0 = rng.uniform(-dn["phase_spread"], dn["phase_spread"], n)  # [rad], as the kinematic scenario
    styles = list(dict.fromkeys([style0, sep_style]))
    crowd = Crowd(cfg, start, np.zeros(n), phase0 / TWO_PI, styles, limits, label=cfg["name"])
    crowd.nav.avoid_weight = 0.3  # as the kinematic scenario
    w, ref = crowd.walker, crowd.ref
    w_music = mu["tempo"] * TWO_PI * calibrate(style0, blend=limits.style_blend).gait_hz
    music = lambda t: w_music * t  # noqa: E731  music beat phase [rad]
    ref.cpg.set_coupling(cpl.all_to_all(n, mu["group_k"]) if mu["group_k"] != 0 else None, check=False)
    ref.cpg.set_drive(music, 0.0)
    from .contraction import check as _check

    cert = _check(cpl.leader_group(n, mu["group_k"], mu["gain"]), f"{cfg['source']}: corridor coupling",
                  jacobian_bound=ref.cpg.osc1_jacobian_bound().value)
    K = len(ref.styles)
    i0, i1 = ref.styles.index(style0), ref.styles.index(sep_style)
    x_final = z[4] + 1.0 + dn["couple_spacing"] * (nc - 1 - np.repeat(np.arange(nc), 2))  # couples keep their order
    st = {"eta": np.zeros(n), "entered4": np.full(n, np.inf)}
    rec = {"zone": [], "speed": [], "err": [], "eta": [], "cadence": []}
    dt_nav = crowd.nav.dt

    def tick(c: Crowd) -> None:
        pos = c.positions()
        x = pos[:, 0]
        t = w.t
        zone = np.clip(np.searchsorted(z, x, side="right") - 1, 0, 3)
        ph = c.gait_phase()
        err = nav.wrap(ph - music(t))
        in_music = (zone == 0) | (zone == 3)
        gain = min(mu["gain"], limits.drive_gain_max)  # physics limit on the music's pull on Osc1
        ref.cpg.set_drive(music, np.where(in_music & (np.abs(err) < mu["capture"]) & ~w.fell, gain, 0.0))
        corr = mu["tempo"] * np.clip(1.0 - mu["freq_gain"] * err / np.pi, 0.8, 1.2)
        pace = np.where(zone == 2, hu["speed"], np.where(zone == 3, rs["speed"] * corr, np.where(zone == 0, corr, 1.0)))
        # the kinematic zone ramp of the style weight, then the physics-mode limit on it
        eta_k = np.where(zone == 1, np.clip((x - z[1]) / 2.0, 0.0, 1.0),
                         np.where(zone == 2, np.clip(1.0 - (x - z[2]) / 2.0, 0, 1), 0.0))
        wmax = limits.style_weight_max
        if limits.style_ramp_s > 0:
            target = np.where(eta_k >= 0.5, wmax, 0.0)
            stepw = wmax * dt_nav / limits.style_ramp_s
            eta = st["eta"] + np.clip(target - st["eta"], -stepw, stepw)
        else:
            eta = np.minimum(eta_k, wmax)
        if sep_style != style0 and np.any(eta != st["eta"]):
            W = np.zeros((n, K))
            W[:, i0] = 1.0 - eta
            W[:, i1] += eta
            ch = np.flatnonzero(eta != st["eta"])
            w.set_straight_style(W[ch], ch)
        st["eta"] = eta
        st["entered4"] = np.where((zone == 3) & ~np.isfinite(st["entered4"]), t, st["entered4"])
        xa = x + max(dn["ahead"], limits.lookahead_min_m)
        sep = limits.separation_scale * (sp["offset"] + sp["amplitude"] * np.sin(TWO_PI * (xa - z[1]) / sp["wavelength"]))
        ramp = np.clip((xa - z[1]) / 3.0, 0, 1) * np.clip((z[2] - xa) / 5.0, 0, 1)  # out and back in, gently
        lane = lane0 + side * ramp * sep
        goal = np.stack([np.minimum(xa, x_final), lane], 1)
        goal[:, 1] = np.where(xa >= z[4], lane0, goal[:, 1])
        s = c.nav.update(pos, goal, c.period(), standing=~w.fell)
        cad = c.command(pace, s)  # slow_by "step" in the file: slowed by cadence in physics
        c.record()
        rec["zone"].append(zone)
        rec["speed"].append(np.hypot(*c.nav.vel.T))
        rec["err"].append(err)
        rec["eta"].append(eta)
        rec["cadence"].append(cad)

    secs = cfg["seconds"] if seconds is None else float(seconds)
    m = crowd.run(secs, tick, progress=progress, video=video, viewer=viewer, fps=fps, size=size)
    arr = crowd.arrays()
    t, pos = arr["t"], arr["pos"]
    Z, S, E = np.array(rec["zone"]), np.array(rec["speed"]), np.array(rec["err"])
    up = ~arr["fell"]  # (T, n) standing
    m.update(sc.collision_count(pos, cfg["nav"]["body_radius"]))
    arrived = np.isfinite(crowd.nav.arrival_time)
    m.update({"arrived": int(arrived.sum()), "arrival_rate": float(arrived.mean())})
    inz = (Z == 0) & up
    cnt = inz.sum(1)
    half = (t > 0.5 * t[inz.any(1)].max()) if inz.any() else np.zeros_like(t, bool)
    use = half & (cnt >= 2)
    ph = np.exp(1j * arr["phase"])
    r_group = np.abs((ph * inz).sum(1)) / np.maximum(cnt, 1)
    r_music = (np.cos(E) * inz).sum(1) / np.maximum(cnt, 1)
    partner_sep = np.abs(pos[:, 0::2, 1] - pos[:, 1::2, 1])  # (T, couples)
    in2 = (Z[:, 0::2] == 1) & (Z[:, 1::2] == 1)
    entered4 = st["entered4"]
    corr_leg = np.abs(E[-1]) < np.pi / 2
    rt = []
    for i in range(n):  # per character, after the run (metrics only)
        if np.isfinite(entered4[i]):
            sel = t >= entered4[i]
            v = sc.settle_time(t[sel], np.abs(E[sel, i]) < rs["tolerance"]) if sel.any() else None
            if v is not None:
                rt.append(v - entered4[i])
    r4 = np.isfinite(entered4)
    m.update({
        "corridor_order_parameter": float(r_group[use].mean()) if use.any() else None,
        "corridor_music_locking": float(r_music[use].mean()) if use.any() else None,
        "corridor_order_parameter_initial": float(sc.order_parameter(np.mod(phase0, TWO_PI))),
        "corridor_certificate": {"contracting": cert.contracting, "margin": cert.margin},
        "music_tempo_hz": float(w_music / TWO_PI),
        "music_drive_gain": float(min(mu["gain"], limits.drive_gain_max)),
        "cpg_nominal_hz": float(1.0 / ref.period_s),
        "separation_partner_gap_m": float(partner_sep[in2].mean()) if in2.any() else None,
        "separation_partner_gap_max_m": float(partner_sep[in2].max()) if in2.any() else None,
        "separation_style": sep_style,
        "separation_style_weight_max": float(np.array(rec["eta"]).max()) if rec["eta"] else 0.0,
        "speed_corridor_mps": _zone_mean(S, Z, 0), "speed_separation_mps": _zone_mean(S, Z, 1),
        "speed_hurry_mps": _zone_mean(S, Z, 2), "speed_resync_mps": _zone_mean(S, Z, 3),
        "cadence_max_sent": float(np.array(rec["cadence"]).max()) if rec["cadence"] else None,
        "zone_reached": [int(v) for v in Z.max(0)] if len(Z) else [],
        "reached_separation_zone": int((Z.max(0) >= 1).sum()) if len(Z) else 0,
        "reached_hurry_zone": int((Z.max(0) >= 2).sum()) if len(Z) else 0,
        "reached_resync_zone": int(r4.sum()),
        "resync_correct_leg_fraction": float(corr_leg[r4].mean()) if r4.any() else None,
        "resync_time_s": {"median": float(np.median(rt)), "max": float(np.max(rt)), "synced": len(rt)} if rt else None,
    })
    if m["speed_corridor_mps"] and m["speed_hurry_mps"]:
        m["hurry_speed_ratio"] = m["speed_hurry_mps"] / m["speed_corridor_mps"]
    _fill_trace(trace, arr, rec, w)
    return m


def _fill_trace(trace: dict | None, arr: dict, rec: dict, walker) -> None:
    """Put a run's recorded arrays and its walker into the caller's ``trace`` dict (if given)."""
    if trace is not None:
        trace.update(arr)
        trace.update({k: np.array(v) for k, v in rec.items()})
        trace["walker"] = walker


# ---------------------------------------------------------------------------------------------
# lockstep


def _run_lockstep(cfg, seconds, limits, rng, progress, video, viewer, fps, size, trace) -> dict:
    c, cp = cfg["crowd"], cfg["coupling"]
    nf = c["followers"]
    start = np.vstack([[0.0, 0.0], sc._grid_behind(nf, c["per_row"], c["spacing"])])
    n = nf + 1
    phase0 = np.concatenate([[0.0], rng.uniform(-c["phase_spread"], c["phase_spread"], nf)])  # [rad]
    goal = start + [c["distance"], 0.0]
    secs = cfg["seconds"] if seconds is None else float(seconds)

    def simulate(k, alpha, with_media):
        crowd = Crowd(cfg, start, np.zeros(n), np.mod(phase0, TWO_PI) / TWO_PI, ["walk"], limits,
                      label=cfg["name"] + ("" if with_media else " (uncoupled baseline)"))
        graph = cpl.leader_group(nf, k, alpha, cp["group"])
        with warnings.catch_warnings():
            if k == 0 and alpha == 0:
                warnings.simplefilter("ignore", ContractionWarning)
            cert = _check(graph, f"{cfg['source']}: coupling",
                                        jacobian_bound=crowd.ref.cpg.osc1_jacobian_bound().value)
        # physics: the file's Osc1 coupling scaled down (a strong diffusive pull at large phase errors
        # fells the walkers), plus the same graph acting on each character's eigenfrequency
        sk, sa = limits.coupling_scale * k, limits.coupling_scale * alpha
        crowd.ref.cpg.set_coupling(cpl.leader_group(nf, sk, sa, cp["group"]) if (sk or sa) else None, check=False)
        G = graph.gains  # (n, n)
        gsum = np.maximum(G.sum(1), 1e-12)

        def tick(cr: Crowd) -> None:
            s = cr.nav.update(cr.positions(), goal, cr.period(), standing=~cr.walker.fell)
            ph = cr.gait_phase()
            pull = (G * np.sin(ph[None, :] - ph[:, None])).sum(1) / gsum  # (n,) in [-1, 1]
            cr.command(1.0 + limits.phase_freq_gain * pull, s)
            cr.record()

        m = crowd.run(secs, tick, progress=progress, video=video if with_media else None,
                      viewer=viewer and with_media, fps=fps, size=size)
        return crowd, m, cert

    crowd, m, cert = simulate(cp["k"], cp["alpha"], True)
    arr = crowd.arrays()
    if trace is not None:
        trace.update(arr)
        trace["walker"] = crowd.walker
    t, P = arr["t"], arr["phase"]
    r = sc.order_parameter(P, axis=1)
    last = t >= t[-1] - 2.0
    err = np.abs(nav.wrap(P[:, 1:] - P[:, :1]))
    m.update(sc.collision_count(arr["pos"], cfg["nav"]["body_radius"]))
    arrived = np.isfinite(crowd.nav.arrival_time)
    m.update({"arrived": int(arrived.sum()), "arrival_rate": float(arrived.mean()),
              "order_parameter_initial": float(sc.order_parameter(np.mod(phase0, TWO_PI))),
              "order_parameter_final": float(r[last].mean()),
              "sync_time_s": sc.settle_time(t, r >= cp["sync_threshold"]),
              "max_phase_error_final_rad": float(err[-1].max()),
              "certificate": {"contracting": cert.contracting, "margin": cert.margin,
                              "coupling_bound": cert.coupling_bound, "osc1_bound": cert.jacobian_bound},
              # what acts in physics: the file's graph on Osc1 scaled by osc1_scale, and on the eigenfrequencies
              "physics_coupling": {"osc1_scale": limits.coupling_scale, "frequency_gain": limits.phase_freq_gain,
                                   "graph": cp["group"], "k": cp["k"], "alpha": cp["alpha"]}})
    if cp["baseline"]:
        cb, mb, _ = simulate(0.0, 0.0, False)
        rb = sc.order_parameter(cb.arrays()["phase"], axis=1)
        m["order_parameter_final_uncoupled"] = float(rb[last].mean())  # same ticks: runs never stop early
        m["uncoupled_baseline"] = {"all_standing": mb["all_standing"], "fallen": mb["fallen"],
                                   "realtime_factor": mb["realtime_factor"]}
    return m


# ---------------------------------------------------------------------------------------------
# emotion groups


def _run_emotion_groups(cfg, seconds, limits, rng, progress, video, viewer, fps, size, trace) -> dict:
    g, cg, col = cfg["groups"], cfg["contagion"], cfg["columns"]
    base = "walk"  # the balance gains' style: every walker starts in it
    for key in ("style_a", "style_b"):
        _check_style(cfg, g[key], f"groups.{key}")
    na = g["per_group"]
    # the kinematic scenario's start, goals and draws (same rng order: jitter of group b, then phases)
    start, goal, yaw = sc.emotion_groups_layout(g, rng)
    n = 2 * na
    phase0 = rng.uniform(0, TWO_PI, n)  # [rad]
    columns = np.asarray(col["positions"], dtype=float).reshape(-1, 2)
    styles = list(dict.fromkeys([base, g["style_a"], g["style_b"]]))
    crowd = Crowd(cfg, start, yaw, phase0 / TWO_PI, styles, limits, columns=columns if len(columns) else None,
                  label=cfg["name"])
    crowd.nav.column_radius = float(col["radius"])
    w, ref = crowd.walker, crowd.ref
    K = len(ref.styles)
    i_base, i_a, i_b = (ref.styles.index(s) for s in (base, g["style_a"], g["style_b"]))
    eta = np.concatenate([np.zeros(na), np.ones(na)])  # weight of style_b (the kinematic contagion state)
    group = np.concatenate([np.zeros(na, int), np.ones(na, int)])
    dt_nav = crowd.nav.dt
    q = limits.style_weight_quantum
    st = {"sent": np.full(n, -1.0), "ramp": -1.0}
    rec = {"eta": [], "eta_sent": [], "cadence": []}
    u0 = nav.heading_vectors(yaw)  # (n, 2) the groups' directions of travel

    def tick(c: Crowd) -> None:
        nonlocal eta
        pos = c.positions()
        t = w.t
        # contagion by proximity (the kinematic formula; arrived and fallen characters no longer spread)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        k = np.exp(-0.5 * (d / cg["range"]) ** 2) * (d < 2.0 * cg["range"])
        np.fill_diagonal(k, 0.0)
        k = k * (c.nav.active & ~w.fell)[None]
        eta = eta + dt_nav * cg["rate"] * (k @ eta - k.sum(1) * eta) / np.maximum(1.0, k.sum(1))
        # physics: everyone starts in walk; the own styles ramp in from style_start_s (done by hold_s), sent quantised
        ramp = 1.0 if limits.style_start_ramp_s <= 0 else float(
            np.clip((t - limits.style_start_s) / limits.style_start_ramp_s, 0.0, 1.0))
        e = np.round(eta / q) * q if q > 0 else eta
        if ramp != st["ramp"] or np.any(e != st["sent"]):
            W = np.zeros((n, K))
            W[:, i_a] += 1.0 - e
            W[:, i_b] += e
            W = ramp * W
            W[:, i_base] += 1.0 - ramp
            ch = np.flatnonzero((e != st["sent"]) | (ramp != st["ramp"]))
            w.set_straight_style(W[ch], ch)
            st["sent"], st["ramp"] = e, ramp
        s = c.nav.update(pos, goal, c.period(), standing=~w.fell)
        # physics: arrival also when a character crosses its goal's line (a dodge can take it past the
        # goal farther than arrive_behind_m aside; it would then turn back towards the goal behind it)
        crossed = c.nav.active & (np.einsum("nk,nk->n", goal - pos, u0) < 0.0)
        c.nav.arrival_time = np.where(crossed, c.nav.t, c.nav.arrival_time)
        c.nav.active &= ~crossed
        # the low-passed cadence may not lag below the style's minimum (walk_forward falls below 1)
        c.cadence_lp = np.maximum(c.cadence_lp, w.straight_style_weights @ c.style_cadence_min)
        cad = c.command(np.ones(n), s)
        c.record()
        rec["eta"].append(eta.copy())
        rec["eta_sent"].append(ramp * e)
        rec["cadence"].append(cad)

    secs = cfg["seconds"] if seconds is None else float(seconds)
    m = crowd.run(secs, tick, progress=progress, video=video, viewer=viewer, fps=fps, size=size)
    arr = crowd.arrays()
    m.update(sc.collision_count(arr["pos"], cfg["nav"]["body_radius"], None, columns if len(columns) else None,
                                float(col["radius"])))
    arrived = np.isfinite(crowd.nav.arrival_time)
    E = np.array(rec["eta"]) if rec["eta"] else eta[None]
    E0 = np.concatenate([np.zeros(na), np.ones(na)])
    straight = np.hypot(*(goal - start).T)
    m.update({"arrived": int(arrived.sum()), "arrival_rate": float(arrived.mean()),
              "style_b_weight_group_a": {"initial": float(E0[group == 0].mean()), "final": float(E[-1, group == 0].mean())},
              "style_b_weight_group_b": {"initial": float(E0[group == 1].mean()), "final": float(E[-1, group == 1].mean())},
              "style_gap_final": float(E[-1, group == 1].mean() - E[-1, group == 0].mean()),
              "mean_arrival_time_s": float(crowd.nav.arrival_time[arrived].mean()) if arrived.any() else None,
              "straight_distance_m": float(straight.mean()),
              "cadence_max_sent": float(np.array(rec["cadence"]).max()) if rec["cadence"] else None,
              # the file's gaits name the kinematic model's PCA stand-ins; physics walks the shipped styles
              "physics_styles": {"style_a": g["style_a"], "style_b": g["style_b"], "start": base,
                                 "model": "shipped synergy model (kinematic mode: PCA stand-ins of these gaits)"},
              "columns": "navigation obstacles only (not bodies in the MuJoCo scene)"})
    _fill_trace(trace, arr, rec, w)
    return m


# ---------------------------------------------------------------------------------------------
# soldiers


def _run_soldiers(cfg, seconds, limits, rng, progress, video, viewer, fps, size, trace) -> dict:
    rk, cp = cfg["rank"], cfg["coupling"]
    gait = cfg["model"]["gaits"][0]
    _check_style(cfg, gait, "model.gaits[0]")
    n = rk["soldiers"]
    guide = n // 2
    slot_y = (np.arange(n) - (n - 1) / 2.0) * rk["spacing"]
    start = np.stack([rng.uniform(-rk["scatter"], rk["scatter"], n),
                      slot_y + rng.normal(scale=rk["lateral_scatter"], size=n)], 1)
    start[guide] = [0.0, slot_y[guide]]
    phase0 = rng.uniform(0, TWO_PI, n)  # [rad], as the kinematic scenario draws them
    styles = list(dict.fromkeys(["walk", gait]))
    crowd = Crowd(cfg, start, np.zeros(n), phase0 / TWO_PI, styles, limits, label=cfg["name"])
    crowd.nav.avoid_weight = 0.3  # as the kinematic scenario
    crowd.nav.personal_space = float(limits.soldier_personal_space_m)
    w, ref = crowd.walker, crowd.ref
    if gait != "walk":  # the gait is switched to after hold_s (a start straight into other styles falls)
        W_gait = np.zeros(len(ref.styles))
        W_gait[ref.styles.index(gait)] = 1.0
    followers = np.arange(n) != guide
    cert = None
    if cp["alpha"] != 0:  # the file's Osc1 coupling to the guide: certified as given, applied scaled
        Kg = np.zeros((n, n))
        Kg[followers, guide] = cp["alpha"]
        cert = _check(cpl.from_adjacency(Kg, name="guide"), f"{cfg['source']}: coupling",
                      jacobian_bound=ref.cpg.osc1_jacobian_bound().value)
        if limits.coupling_scale > 0:
            ref.cpg.set_coupling(cpl.from_adjacency(limits.coupling_scale * Kg, name="guide"), check=False)
    w0 = TWO_PI / ref.period_s  # the CPG's eigenfrequency at nominal cadence [rad/s]
    x_end = rk["distance"]
    ahead = rk["ahead"]  # the file's (the folk dance's lookahead_min_m, 3 m and 4 m here: larger lateral errors)
    rec = {"along": [], "lateral": [], "freq": [], "step": [], "cadence": []}
    st = {"switched": gait == "walk"}

    def tick(c: Crowd) -> None:
        pos = c.positions()
        if not st["switched"] and w.t >= limits.hold_s:
            w.set_straight_style(W_gait)
            st["switched"] = True
        d = pos[guide, 0] - pos[:, 0]  # along-track distance of the guide ahead [m]
        # eq. 2.36 on the eigenfrequency (w = w0 + m d, offset clipped to max_freq_change w0) and the
        # step-size coupling 1 + m_step d: in physics one speed command v_ref f s (cadence sqrt(f s))
        f = 1.0 + np.clip(cp["m_freq"] * d * followers / w0, -cp["max_freq_change"], cp["max_freq_change"])
        sz = 1.0 + np.clip(cp["m_step"] * d * followers, -cp["max_step_change"], cp["max_step_change"])
        goal = np.stack([pos[:, 0] + ahead, slot_y], 1)  # physics: no stop, the rank marches on past x_end
        s = c.nav.update(pos, goal, c.period(), standing=~w.fell)
        cad = c.command(np.sqrt(f * sz), s)
        c.record()
        rec["along"].append(d.copy())
        rec["lateral"].append(pos[:, 1] - slot_y)
        rec["freq"].append(f)
        rec["step"].append(sz)
        rec["cadence"].append(cad)

    secs = cfg["seconds"] if seconds is None else float(seconds)
    m = crowd.run(secs, tick, progress=progress, video=video, viewer=viewer, fps=fps, size=size)
    arr = crowd.arrays()
    t = arr["t"]
    A = np.abs(np.array(rec["along"]))[:, followers]
    L = np.abs(np.array(rec["lateral"]))[:, followers]
    m.update(sc.collision_count(arr["pos"], cfg["nav"]["body_radius"]))
    reached = crowd.positions()[:, 0] >= x_end
    m.update({"arrived": int(reached.sum()), "arrival_rate": float(reached.mean())})
    # formed up: every follower's errors, averaged over one gait cycle (the pelvis sways within a step)
    period = 1.0 / calibrate("walk", blend=limits.style_blend).gait_hz
    m_cyc = max(1, int(round(period / crowd.nav.dt)))
    kern = np.ones(m_cyc) / m_cyc

    def cyc(X):
        norm = m_cyc / np.minimum(np.arange(1, len(X) + 1), m_cyc)
        return np.stack([np.convolve(X[:, i], kern, mode="full")[:len(X)] * norm for i in range(X.shape[1])], 1)

    up = ~arr["fell"][:, followers].any(1)
    ok = (cyc(A).max(1) < rk["tolerance"]) & (cyc(L).max(1) < rk["tolerance"]) & up
    r = sc.order_parameter(arr["phase"], axis=1)
    last = t >= t[-1] - 2.0
    F, S, C = np.array(rec["freq"]), np.array(rec["step"]), np.array(rec["cadence"])
    m.update({"along_error_initial_m": float(np.sqrt(np.mean(A[0] ** 2))),
              "along_error_final_m": float(np.sqrt(np.mean(cyc(A)[-1] ** 2))),
              "lateral_error_initial_m": float(np.sqrt(np.mean(L[0] ** 2))),
              "lateral_error_final_m": float(np.sqrt(np.mean(cyc(L)[-1] ** 2))),
              "formed_up_time_s": sc.settle_time(t, ok),
              "order_parameter_initial": float(sc.order_parameter(np.mod(phase0, TWO_PI))),
              "order_parameter_final": float(r[last].mean()),
              "certificate": None if cert is None else {"contracting": cert.contracting, "margin": cert.margin},
              # what acted: the two couplings as one speed command, cadence clipped to the physics limits
              "physics_coupling": {"frequency_factor_range": [float(F.min()), float(F.max())],
                                   "step_factor_range": [float(S.min()), float(S.max())],
                                   "cadence_range": [float(C[t >= limits.hold_s].min()), float(C.max())]
                                   if (t >= limits.hold_s).any() else None,
                                   "speed_command": "v_ref * frequency_factor * step_factor (cadence = its sqrt)",
                                   "osc1_scale": limits.coupling_scale if cp["alpha"] != 0 else None},
              "physics_styles": {"gait": gait, "start": "walk",
                                 "model": "shipped synergy model (kinematic mode: PCA stand-in of this gait)"}})
    _fill_trace(trace, arr, rec, w)
    return m


# ---------------------------------------------------------------------------------------------


def _check_style(cfg, style, key):
    from .cpg_reference import load_default_model
    from synergait.learning import mocap

    model = load_default_model()
    if style not in model.styles or not model.styles[style].periodic or style not in mocap.SHIPPED_GAITS:
        ok = [s for s in mocap.SHIPPED_GAITS if s in model.styles]
        raise sc.ScenarioError(f"{cfg['source']}: key {key!r} = {style!r} is not a periodic style of the shipped "
                               f"synergy model that physics mode can walk (styles: {', '.join(ok)})")


_NO_PHYSICS = {"pca_vs_sources": ("; the shipped 4-source synergy model drives every physics body, so a 3-source "
                                   "and a PCA-driven walker cannot be compared in physics")}
_RUNNERS = {"folk_dance": _run_folk_dance, "lockstep": _run_lockstep, "emotion_groups": _run_emotion_groups,
            "soldiers": _run_soldiers}


def run_crowd(cfg, seconds: float | None = None, viewer: bool = False, video=None, progress: bool = True,
              limits: PhysicsLimits | None = None, rng: np.random.Generator | None = None,
              fps: int = 30, size=(640, 360), trace: dict | None = None) -> dict:
    """Run a scenario (name, path or validated config dict) with MuJoCo physics characters.

    seconds: override the file's duration [s]; viewer: show it in the interactive MuJoCo viewer
    (:class:`ViewerError` without a display); video: write an MP4 (offscreen, MUJOCO_GL=osmesa by
    default) of ``fps`` frames/s and ``size`` (w, h); progress: a percentage line on stderr every
    10 %; limits: :class:`PhysicsLimits`; rng: randomness (default ``default_rng(seed)`` of the file,
    drawn as the kinematic scenario draws it); trace: a dict filled in place with the recorded arrays
    per navigation update (``t`` (T,), ``pos`` (T, n, 2), ``phase`` (T, n) [rad], ``fell``, ``theta``,
    ``yaw`` ...) and the ``walker``. Returns a JSON-ready dict of metrics.
    Raises :class:`PhysicsCrowdError` for kinds physics mode does not run."""
    cfg = cfg if isinstance(cfg, dict) else sc.load_scenario(cfg)
    kind = cfg["kind"]
    if kind not in _RUNNERS:
        why = _NO_PHYSICS.get(kind, "")
        raise PhysicsCrowdError(f"scenario {cfg['name']!r} ({cfg['source']}): kind {kind!r} has no physics mode; "
                                f"physics mode runs the kinds {', '.join(SUPPORTED_KINDS)}{why} "
                                f"(run it without --physics)")
    if viewer and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise ViewerError("--viewer needs a display (DISPLAY is not set); use --video out.mp4 (or run under xvfb-run)")
    limits = PhysicsLimits() if limits is None else limits
    rng = np.random.default_rng(cfg["seed"]) if rng is None else rng
    m = _RUNNERS[kind](cfg, seconds, limits, rng, progress, video, viewer, fps, size, trace)
    m["scenario"] = cfg["name"]
    m["kind"] = kind
    return m
