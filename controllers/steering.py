"""Steering of the physics walker: the walking heading, its rate, and the style weights that turn.

:class:`Steering` owns, per character, the commanded heading (``yaw_target``), the heading the
balance controller walks in now (``yaw_cmd``, rate-limited toward the command) and the heading rate
(``turn_rate``, for the placement's centripetal term). Without a heading command a turning style walks
its circle: the heading advances at the style blend's own turn rate (each style's clip's turn per
cycle, :meth:`CPGReference.style_yaw_rate`). With a command:

* a :class:`~synergait.controllers.reference.MorphReference` (straight walk + left + right turn clips):
  the turn clips are blended in by character 0's heading error, the heading turns at the blend's rate;
* a live CPG reference whose styles include ``WalkerConfig.cpg_turn_styles``: per character, its style
  weights blend its straight style with the turn style by its own heading error (quantised, sent only
  when they change: ``"parameters"`` to the CPG's eq. 5.4 morph, ``"hinges"`` as a hinge-space blend of
  the other styles' limit cycles added in the tick, :meth:`hinge_delta`);
* any other reference: the heading turns at ``WalkerConfig.max_turn_rate``.

Travel-direction feedback (under a heading command): the body does not walk where its heading frame
points (a steady drift per style and cadence, a lag in turns). :meth:`track` keeps a window of each
character's COM positions; the walking direction (the COM displacement over ``travel_window_cycles``
gait cycles) is compared
with the rate-limited heading at the window's centre, and a PI on that error turns the heading frame
the balance controller walks in (``frame = yaw_cmd + travel_corr``): ``travel_kp``, ``travel_ki``,
clamped to +-``travel_max``. ``yaw_cmd`` stays the rate-limited command, the direction the body is
asked to travel in. The travel speed (``travel_speed``: the displacement over ``speed_window_cycles``
/ its duration) feeds the walker's speed loop.

Lateral drift correction (straight gaits, with or without a command): the capture-point placement with
no step width lets the body settle into a sideways drift. :meth:`touch_down`, called at each touch-down,
measures the COM's mean lateral velocity in the heading frame over the last gait cycle (same foot to
same foot, so the sway cancels at any cadence) and sets ``lateral_bias``, a PI's lateral offset of the next
outward steps (``lat_drift_kp``, ``lat_drift_ki``, clamped to +-``lat_drift_max``).
"""

from __future__ import annotations

import math

import numpy as np

from . import tick_kernel
from .errors import ControllerError

from synergait.angles import wrap
from synergait.controllers.reference import ReferenceCaps


class SteeringError(ControllerError, ValueError):
    """A steering call that the walker's reference or configuration cannot serve."""


class Steering:
    def __init__(self, ref, caps: ReferenceCaps, config, n: int, dt: float):
        self.ref, self.caps, self.config, self.n, self.dt = ref, caps, config, int(n), float(dt)
        self.styles = None  # the live CPG's style resolution (None without one)
        self.turn_yaw_rates = None  # [rad/s] of the (left, right) turn styles
        if caps.styles:
            self._init_styles()

    def _init_styles(self) -> None:
        ref, cfg = self.ref, self.config
        styles = tuple(ref.styles)
        K = len(styles)
        base = np.zeros(K)
        base[styles.index(ref.style)] = 1.0
        if cfg.cpg_style_blend not in ("parameters", "hinges"):
            raise SteeringError(f"WalkerConfig.cpg_style_blend = {cfg.cpg_style_blend!r}: expected 'parameters' or 'hinges'")
        cs = {"K": K, "styles": styles, "base": base, "left": None, "right": None,
              "hinges": cfg.cpg_style_blend == "hinges", "k0": styles.index(ref.style), "tables": {},
              "rates": np.array([ref.style_yaw_rate(k) for k in styles])}
        turn = tuple(cfg.cpg_turn_styles or ())
        if len(turn) == 2 and all(t in styles for t in turn):
            rates = [abs(float(ref.style_yaw_rate(name))) for name in turn]
            cs.update(left=styles.index(turn[0]), right=styles.index(turn[1]), rate_left=rates[0], rate_right=rates[1])
            self.turn_yaw_rates = (rates[0], rates[1])
        self.styles = cs

    # ------------------------------------------------------------------ state
    def reset(self, headings) -> None:
        n = self.n
        self.yaw_cmd = np.array(headings, dtype=float)  # the heading the controller walks in now
        self.yaw_target = self.yaw_cmd.copy()  # the commanded heading
        self.commanded = False
        if self.caps.clip_morph:  # a morph starts on its base reference
            base = np.zeros(len(self.ref.weights))
            base[0] = 1.0
            self.ref.set_weights(base)
        rate = float(self.caps.yaw_rate)
        self._style_rate = np.full(n, rate)
        self._follow_of = None  # the style rates _follow_step was computed for
        self._turning = rate != 0.0 or (self.styles is not None and bool(self.styles["rates"].any()))
        self._rate_stale = self.styles is not None  # the style blend's turn rate is due
        self._still = rate == 0.0
        self.turn_rate = self._style_rate.copy()
        if self.styles is not None:
            self.straight_w = np.tile(self.styles["base"], (n, 1))  # (n, K) straight style weights
            self.style_w = self.straight_w.copy()  # (n, K) weights last sent to the CPG
            self.turn_blend = np.zeros(n)  # u in [-1, 1]: left > 0, right < 0
            self.hinge_extra = np.zeros_like(self.style_w)
            self.hinge_any = np.zeros(n, dtype=bool)
        # travel-direction feedback: one gait cycle of COM positions and rate-limited headings per character
        self._every = max(1, int(self.config.outer_every))
        self._due = 0
        self.dt_outer = self.dt * self._every  # [s] between two updates of the outer loops
        cyc = float(self.ref.period_s) / self.dt_outer  # samples per nominal gait cycle
        self._w_dir = max(4, int(round(self.config.travel_window_cycles * cyc)))
        self._w_speed = max(4, int(round(self.config.speed_window_cycles * cyc)))
        W = max(self._w_dir, self._w_speed)
        self._hist_com = np.zeros((W, n, 2))
        self._hist_cmd = np.zeros((W, n))
        self._hist_k = 0
        self._walk_n = np.zeros(n, dtype=int)
        self.travel_dir = np.full(n, np.nan)  # [rad] direction of the COM displacement over the last cycle
        self.travel_speed = np.full(n, np.nan)  # [m/s] the COM displacement over the speed window / its length
        self.travel_err = np.zeros(n)  # [rad] rate-limited heading at the window's centre - travel_dir
        self._travel_int = np.zeros(n)  # [rad s] integral of travel_err
        self.travel_corr = np.zeros(n)  # [rad] the heading frame's turn off yaw_cmd
        self.frame = self.yaw_cmd.copy()  # [rad] the heading frame the balance controller walks in
        self._corr_any = False  # some travel_corr is not 0
        self._rate_f = np.zeros(n)  # [rad/s] the heading's rate under a command, lagged by turn_rate_lag_s
        # lateral drift correction (WalkerConfig.lat_drift_*): the foot's lateral offset [m], its integral
        self.lateral_drift_on = bool(self.config.lat_drift_kp or self.config.lat_drift_ki)
        self.lateral_bias = np.zeros(n)
        self.lateral_velocity = np.zeros(n)  # [m/s] mean over the last gait cycle, heading frame, left > 0
        self._lat_int = np.zeros(n)  # [m] integral of lateral_velocity
        self._touchdown = np.full((n, 2, 4), np.nan)  # per foot: the COM x, y, time and frame at its last touch-down

    def command(self, yaw) -> None:
        self.yaw_target[:] = yaw
        self.commanded = True

    def due(self) -> bool:
        """True every ``WalkerConfig.outer_every`` ticks: the walker then calls :meth:`track` (and its
        speed loop); the loops are slow, their numpy work per tick would cost a share of the physics."""
        self._due += 1
        if self._due >= self._every:
            self._due = 0
            return True
        return False

    def advance(self, body_yaw=None) -> None:
        self._advance(body_yaw)
        self.frame = self.yaw_cmd + self.travel_corr if self._corr_any else self.yaw_cmd

    def _advance(self, body_yaw=None) -> None:
        """One tick: the walking heading toward the command (and the turn blend), or along the style's
        own turn when there is no command; then, for characters walking a turning style without a
        command, toward the pelvis's yaw ``body_yaw`` (n,) [rad] at ``config.heading_follow`` [1/s] (the
        heading frame stays with the body; under a command at ``heading_follow_commanded``)."""
        if self.commanded:
            self._steer()
            follow = self.config.heading_follow_commanded
            if body_yaw is not None and follow:
                self.yaw_cmd += follow * self.dt * wrap(body_yaw - self.yaw_cmd)  # the target stays the command
            return
        if not self._turning:  # a straight style keeps its direction
            return
        if self._rate_stale:  # the straight styles changed: their blend's turn rate
            self._style_rate = self.straight_w @ self.styles["rates"]
            self._rate_stale = False
            self.turn_rate = self._style_rate
            self._still = not self._style_rate.any()
        if self._still:
            return
        if body_yaw is None or not self.config.heading_follow:
            self.yaw_cmd += self._style_rate * self.dt
            self.yaw_target[:] = self.yaw_cmd
            return
        if self._follow_of is not self._style_rate:  # heading_follow x dt, 0 for a straight style (the rate
            self._follow_step = self.config.heading_follow * (self._style_rate != 0.0) * self.dt  # array is
            self._follow_of = self._style_rate  # replaced, never written in place)
        # along the style's turn, then toward the body (compiled: the numpy path cost ~14 calls a tick)
        tick_kernel.turning_heading_step(self.yaw_cmd, self.yaw_target, self._style_rate, self.dt, self._follow_step,
                                         body_yaw)

    def track(self, com_xy: np.ndarray, walking: np.ndarray, estimate: bool = True) -> None:
        """One update (every ``outer_every`` ticks) of the travel estimate and (under a heading command) its PI on the heading frame.
        com_xy (n, 2) [m]: each character's COM now; walking (n,) bool: characters in the walking tick
        (the others' integrals hold; the estimate needs a whole window walked since the last break). Sets ``frame = yaw_cmd + travel_corr``.
        estimate False (no heading or speed command has been given): only the history is kept."""
        cfg = self.config
        W, Wd, Ws = len(self._hist_com), self._w_dir, self._w_speed
        k = self._hist_k
        old_d = self._hist_com[(k - Wd) % W].copy()  # Wd updates ago
        old_s = self._hist_com[(k - Ws) % W].copy()
        self._hist_com[k] = com_xy
        self._hist_cmd[k] = self.yaw_cmd
        self._hist_k = (k + 1) % W
        self._walk_n = np.where(walking, self._walk_n + 1, 0)  # updates walked without a break
        if not estimate:  # no command reads the estimates yet (a plain walk): the history is enough
            return
        full = self._walk_n > W  # a whole window of walking (not a start from standing)
        if not full.all():  # no estimate without a whole window walked (none kept from before a stop)
            self.travel_speed = np.where(full, self.travel_speed, np.nan)
            self.travel_dir = np.where(full, self.travel_dir, np.nan)
        if full.any():
            ds = com_xy - old_s
            self.travel_speed = np.where(full, np.hypot(ds[:, 0], ds[:, 1]) / (Ws * self.dt_outer), np.nan)
            disp = com_xy - old_d
            self.travel_dir = np.where(full, np.arctan2(disp[:, 1], disp[:, 0]), np.nan)
            if self.commanded and (cfg.travel_kp or cfg.travel_ki or cfg.turn_blend_travel):
                mid = self._hist_cmd[(k - Wd // 2) % W]  # the heading commanded at the window's centre
                on = full & (np.hypot(disp[:, 0], disp[:, 1]) > cfg.travel_min_speed * Wd * self.dt_outer)
                # clipped: a stumble swings the direction of travel by 90 deg and more, which the PI must not
                # follow (a frame turned by kp x 180 deg fells the body)
                err = np.where(on, np.clip(wrap(mid - self.travel_dir), -cfg.travel_err_max, cfg.travel_err_max), 0.0)
                self.travel_err = err
                lim = cfg.travel_max
                if cfg.travel_ki:
                    self._travel_int = np.clip(self._travel_int + err * self.dt_outer, -lim / cfg.travel_ki,
                                               lim / cfg.travel_ki)
                corr = np.clip(cfg.travel_kp * err + cfg.travel_ki * self._travel_int, -lim, lim)
                self.travel_corr = np.where(walking, corr, self.travel_corr)
                self._corr_any = bool(self.travel_corr.any())
        self.frame = self.yaw_cmd + self.travel_corr if self._corr_any else self.yaw_cmd

    def touch_down(self, c: int, side: int, com_xy, t: float) -> float | None:
        """A touch-down of character ``c``'s foot ``side`` (0 left, 1 right) with its COM at ``com_xy`` [m] at
        time ``t`` [s]: the lateral drift correction's update. The COM displacement since the same foot's
        last touch-down (a whole gait cycle at whatever cadence: the sway cancels) gives the mean lateral
        velocity in the heading frame (left > 0); a PI on it (``lat_drift_kp``, ``lat_drift_ki``, scaled by
        :meth:`straightness`) sets ``lateral_bias[c]``, the swing foot's lateral offset [m], so the body walks
        where its frame points instead of drifting off it. Returns the new bias (None: no update)."""
        cfg = self.config
        prev = self._touchdown[c, side].copy()
        frame = float(self.frame[c])
        self._touchdown[c, side] = (com_xy[0], com_xy[1], t, frame)
        span = t - prev[2]
        period = float(self.ref.period_s)
        if not self.lateral_drift_on or not (0.4 * period < span < 2.5 * period):  # none yet, or a stop in between
            return None
        heading = prev[3] + 0.5 * float(wrap(frame - prev[3]))
        v_lat = (math.cos(heading) * (com_xy[1] - prev[1]) - math.sin(heading) * (com_xy[0] - prev[0])) / span
        self.lateral_velocity[c] = v_lat
        straight = float(self.straightness()[c])
        lim = cfg.lat_drift_max
        if cfg.lat_drift_ki:
            k = lim / cfg.lat_drift_ki
            self._lat_int[c] = min(max(self._lat_int[c] + straight * v_lat * 0.5 * span, -k), k)
        bias = straight * min(max(cfg.lat_drift_kp * v_lat + cfg.lat_drift_ki * self._lat_int[c], -lim), lim)
        self.lateral_bias[c] = bias
        return bias

    def straightness(self) -> np.ndarray:
        """(n,) in [0, 1]: how much of each character's gait walks straight (1 - its turn blend under a
        heading command; 0 for a turning style): a turning gait's body walks off its frame by its own
        dynamics, and pulling it onto the frame felled turn_right0 / turn_right1."""
        if self.styles is None:
            return np.full(self.n, float(self.caps.yaw_rate == 0.0 and not self.caps.clip_morph))
        straight = (np.abs(self.straight_w @ self.styles["rates"]) < 1e-9).astype(float)
        if self.commanded:
            straight = straight * (1.0 - np.abs(self.turn_blend))
        return straight

    def _steer(self) -> None:
        err = wrap(self.yaw_target - self.yaw_cmd)  # (n,)
        ref = self.ref
        if self.caps.clip_morph and len(ref.refs) == 3:
            u = float(np.clip(err[0] / self.config.turn_blend_rad, -1.0, 1.0))
            ref.set_weights([1.0 - abs(u), max(u, 0.0), max(-u, 0.0)])
            rate = abs(ref.yaw_rate - ref.weights[0] * ref.clip_yaw_rates[0])
        elif self.styles is not None and self.styles["left"] is not None:
            rate = self._steer_cpg(err + self.config.turn_blend_travel * self.travel_err)
        else:
            rate = self.config.max_turn_rate
        lag = self.config.turn_rate_lag_s
        if lag > 0.0:  # the body's turn builds up over about a step: so does the heading's rate
            self._rate_f = self._rate_f + (rate - self._rate_f) * min(self.dt / lag, 1.0)
            rate = self._rate_f
        step = rate * self.dt
        turn = np.clip(err, -step, step)
        self.yaw_cmd += turn
        self.turn_rate = turn / self.dt

    def _steer_cpg(self, err: np.ndarray) -> np.ndarray:
        """Per-character turn blend of the live CPG: u = err / turn_blend_rad clipped to
        +-``cpg_turn_blend_max`` and quantised to ``style_weight_step``; weights ``(1 - |u|) straight
        + max(u, 0) left + max(-u, 0) right`` (applied only when they change). Returns the heading
        rates (n,) [rad/s]: ``max(u, 0) rate_left + max(-u, 0) rate_right``."""
        cs, cfg = self.styles, self.config
        q = cfg.style_weight_step
        u = np.clip(err / cfg.turn_blend_rad, -cfg.cpg_turn_blend_max, cfg.cpg_turn_blend_max)  # (n,)
        if q > 0:
            u = np.round(u / q) * q
        if (u != self.turn_blend).any():  # the blend moves in steps of style_weight_step: rarely
            self.turn_blend = u
            self._send_style_weights(np.arange(self.n))
        return np.maximum(u, 0.0) * cs["rate_left"] + np.maximum(-u, 0.0) * cs["rate_right"]

    def _send_style_weights(self, idx: np.ndarray) -> None:
        """Compose the selected characters' weights (straight style + turn blend); the rows that
        changed go to the CPG's morph (``"parameters"``: each call re-morphs its parameters) or to
        the hinge-space blend of the tick (``"hinges"``: the other styles' tables are built on first use)."""
        cs = self.styles
        u = self.turn_blend[idx]
        if cs["left"] is None:
            W = self.straight_w[idx].copy()
        else:
            W = (1.0 - np.abs(u))[:, None] * self.straight_w[idx]  # (n_sel, K)
            W[:, cs["left"]] += np.maximum(u, 0.0)
            W[:, cs["right"]] += np.maximum(-u, 0.0)
        changed = np.any(np.abs(W - self.style_w[idx]) > 1e-12, axis=1)
        if changed.any():
            rows = idx[changed]
            if cs["hinges"]:  # the CPG keeps its style; the tick blends the other styles' cycles
                for k in np.flatnonzero(W[changed].max(0) > 0.0):
                    self._style_table(int(k))
                self.style_w[rows] = W[changed]
                extra = self.style_w.copy()
                extra[:, cs["k0"]] = 0.0
                self.hinge_extra = extra  # (n, K) weights of the styles other than the CPG's own
                self.hinge_any = extra.max(1) > 0.0  # (n,)
            else:
                self.ref.set_style_weights(W[changed], rows)
                self.style_w[rows] = W[changed]

    def _style_table(self, k: int):
        """(features function, phase shift) of style k's CPG limit cycle (built once, on first use)."""
        cs = self.styles
        tab = cs["tables"].get(k)
        if tab is None:
            ref = self.ref
            other = ref if k == cs["k0"] else ref.style_reference(cs["styles"][k])
            # the CPG's own time shift of that style onto this style's foot strikes (one alignment
            # for both blends): style k plays at phase p what its clip plays at p - shift_k
            shift = -ref.style_phase_shift.get(cs["styles"][k], 0.0)
            tab = cs["tables"][k] = (other.features, float(shift))
        return tab

    def hinge_delta(self, c: int, phi: float, row0: np.ndarray) -> np.ndarray:
        """Sum over the other styles k of w_ck (row_k(phi + shift_k) - row0): the hinge-space style
        blend of character c added to the live CPG's targets and the pelvis-attitude row."""
        tables = self.styles["tables"]
        wrow = self.hinge_extra[c]
        delta = np.zeros_like(row0)
        for k in np.flatnonzero(wrow):
            f, shift = tables[int(k)]
            delta += wrow[k] * (f((phi + shift) % 1.0) - row0)
        return delta

    def set_straight_style(self, weights, chars=None) -> None:
        if self.styles is None:
            raise SteeringError("set_straight_style needs a live CPG reference (CPGReference) whose styles include "
                                "its own style")
        idx = np.arange(self.n) if chars is None else np.arange(self.n)[chars]
        w = np.broadcast_to(np.asarray(weights, dtype=float), (len(idx), self.styles["K"]))
        if np.any(w < -1e-12) or np.any(np.abs(w.sum(1) - 1.0) > 1e-9):
            raise SteeringError(f"straight style weights must be non-negative and sum to 1, got {w[:1]}")
        self.straight_w[idx] = w
        self._rate_stale = True
        self._send_style_weights(idx)
