"""The kinematic backend: n characters driven by one SynergyCPG on the scenario's model, moved by
stance-foot propagation (:class:`~synergait.controllers.kinematic.KinematicCharacters`) and steered
by the heading dynamics (eq. 5.7-5.11) and by style morph (ch. 5.2.1.2, eq. 5.12).

Steering by morph (``nav.steering = "morph"``, the default): the low pass of one step cycle turns
the navigation heading into a desired turn rate; the eq. 5.12 mixture of the scenario's straight
style mixture and the two turn styles ``nav.turn_styles`` (balanced at zero turn rate when
``nav.balanced``, morphing to pure left / right curved walking at their measured yaw rates) goes
to the CPG's style weights, and the character turns at the blend's heading rate
``w_left r_left - w_right r_right``, r the turn clips' measured yaw rates (``cycle_yaw_delta /
duration``, as the physics walker's turn styles), applied about the pinned contact point.
``"direct"`` sets the walking heading without turn styles.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from synergait.angles import TWO_PI, wrap
from synergait.learning import mocap

from .. import navigation as nav
from ..cpg import SynergyCPG
from ..kinematic import KinematicCharacters
from ..reference import ClipReference, strike_alignment
from .config import ScenarioError
from .models import require_style


NEIGHBOUR_REFRESH_TICKS = 6  # ticks between neighbour-list refreshes (crowds larger than max_neighbours)
#: floor of the CPG's eigenfrequency factor: a held-up character's oscillators keep running
MIN_SPEED_FACTOR = 1e-3


def turn_yaw_rates(names) -> tuple[float, float]:
    """Measured yaw rates [rad/s] (both > 0) of the (left, right) turn styles: the shipped clips'
    ``|cycle_yaw_delta| / duration``."""
    out = []
    for name in names:
        clip = mocap.shipped_clip(name)
        out.append(abs(float(clip.cycle_yaw_delta)) / float(clip.duration))
    return out[0], out[1]


def shipped_strike_alignment(base: str, styles) -> dict:
    """:func:`reference.strike_alignment` of ``styles`` to the shipped clip of ``base`` (none when
    ``base`` has no shipped clip), as the physics reference aligns its styles."""
    if base not in mocap.SHIPPED_GAITS:
        return {}
    return strike_alignment(ClipReference(mocap.shipped_clip(base)).strike_phase, base, styles)


class World:
    """The kinematic backend (:class:`~.backend.Backend`).

    model: the scenario's synergy model; start (n, 2) [m], yaw (n,) [rad]; cfg: the scenario
    dataclass; styles: the straight styles the scenario mixes (default its first gait);
    phase0 (n,) [rad]. Each :meth:`step` takes the goals (n, 2) [m]: heading rate (eq. 5.7), low
    pass of one step cycle, turn by morph, speed modulation (slow down behind close neighbours),
    CPG tick, propagation. Records (at the start of each tick) pelvis positions, phases and,
    optionally, skeletons.
    """

    mode = "kinematic"
    can_stop = True

    def __init__(self, model, start, yaw, cfg, styles=None, phase0=None, columns=None,
                 column_radius: float = 0.3, record_points: bool = False, max_neighbours: int = 12):
        self.cfg = cfg
        nv = cfg.nav
        self.dt = float(cfg.dt)
        n = len(start)
        self.n = n
        straight = list(dict.fromkeys(list(styles) if styles else [cfg.model.gaits[0]]))
        self.morph_steering = nv.steering == "morph"
        turn = list(nv.turn_styles) if self.morph_steering else []
        for s in straight:
            require_style(cfg, model, s, "model.gaits")
        for s in turn:
            if s not in model.styles or not model.styles[s].periodic:
                raise ScenarioError(f"{cfg.source}: key 'nav.turn_styles' names {s!r}, not a periodic style of the "
                                    f"model (styles: {', '.join(model.styles)}); or set nav.steering = \"direct\"")
        names = list(dict.fromkeys(straight + turn))
        self.style_names = tuple(names)
        self.style_phase_shift = shipped_strike_alignment(names[0], names) if nv.align_strikes else {}
        self.cpg = SynergyCPG(model, None, n, self.dt, styles=names, phase0=phase0, coupling_k=cfg.model.intra_k,
                              style_phase_shift=self.style_phase_shift or None)
        K = len(names)
        self._straight = np.zeros((n, K))
        self._straight[:, names.index(straight[0])] = 1.0
        if self.morph_steering:
            self.turn_index = (names.index(turn[0]), names.index(turn[1]))
            self.turn_rates = turn_yaw_rates(turn)  # (left, right) [rad/s]
            rl, rr = self.turn_rates
            self.beta = (rr - rl) / (rr + rl)  # eq. 5.12: the balanced mixture does not turn
        self.turn_rate = np.zeros(n)
        self._apply_styles()
        self._w_gait = float(self.cpg.w0[0])
        self.kc = KinematicCharacters(n, np.asarray(start, dtype=float), np.asarray(yaw, dtype=float))
        self.phi = np.array(yaw, dtype=float)
        self.theta = self.phi.copy()
        self.navp = replace(nav.NavParams(), gain_goal=nv.gain_goal, gain_avoid=nv.gain_avoid,
                            gain_pcoll=nv.gain_pcoll, max_turn_rate=nv.max_turn_rate)
        self.columns = np.zeros((0, 2)) if columns is None else np.asarray(columns, dtype=float).reshape(-1, 2)
        self.column_radius = float(column_radius)
        self.vel = np.zeros((n, 2))
        self.active = np.ones(n, dtype=bool)
        self.arrival_time = np.full(n, np.inf)
        self.fade = np.ones(n)  # amplitude envelope (1 walking, -> 0 after arrival)
        self.speed_cmd = np.ones(n)  # scenario's eigenfrequency factor
        self.step_cmd = np.ones(n)  # scenario's step-size factor
        self.avoid_weight = float(nv.avoid_weight)
        self.max_neighbours = int(max_neighbours)
        self._held = np.ones(n)
        self._blocker = self.phi.copy()
        self.neighbour_every = NEIGHBOUR_REFRESH_TICKS
        self._nb = None
        self._tick = 0
        self._diag = np.arange(n)
        self._all_others = np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=np.int64).reshape(n, n - 1)
        self.t = 0.0
        self.kc.update(self.cpg.angles)
        self._prev = self.kc.root_pos[:, :2].copy()
        self.record_points = record_points
        self.rec: dict[str, list] = {"t": [], "pos": [], "phase": [], "yaw": [], "active": [], "turn_rate": [],
                                     "points": []}

    # -- backend protocol ------------------------------------------------------------------------

    @property
    def pos(self) -> np.ndarray:
        return self.kc.root_pos[:, :2]

    def positions(self) -> np.ndarray:
        return self.kc.root_pos[:, :2]

    def gait_phase(self) -> np.ndarray:
        return self.cpg.phase

    def gait_frequency(self) -> float:
        """The CPG's eigenfrequency [rad/s] of the first character at the start (its straight
        mixture, nominal pace)."""
        return self._w_gait

    def standing(self) -> np.ndarray:
        return np.ones(self.n, dtype=bool)

    def set_pace(self, pace) -> None:
        self.speed_cmd = np.broadcast_to(np.asarray(pace, dtype=float), (self.n,)).copy()

    def set_step(self, step) -> None:
        self.step_cmd = np.broadcast_to(np.asarray(step, dtype=float), (self.n,)).copy()

    def set_following(self, distance, m, max_rel: float) -> None:
        self.cpg.set_following(distance, m, max_rel=max_rel)

    def set_styles(self, weights, names) -> None:
        """Straight style mixture (n, S) over ``names`` (rows sum to 1); the turn styles are
        blended on top of it by the steering."""
        W = np.zeros((self.n, len(self.style_names)))
        w = np.broadcast_to(np.asarray(weights, dtype=float), (self.n, len(names)))
        for j, s in enumerate(names):
            if s not in self.style_names:
                raise ScenarioError(f"{self.cfg.source}: style {s!r} is not among the world's styles {self.style_names}")
            W[:, self.style_names.index(s)] += w[:, j]
        self._straight = W

    def set_drive(self, phase_fn, gain) -> None:
        self.cpg.set_drive(phase_fn, gain)

    def set_coupling(self, graph, context: str = "", check: bool = True):
        return self.cpg.set_coupling(graph, context=context or f"{self.cfg.source}: coupling", check=check)

    def osc1_jacobian_bound(self) -> float:
        return self.cpg.osc1_jacobian_bound().value

    def run(self, seconds: float | None, tick) -> dict:
        from .backend import ticks

        for _ in range(ticks(self.cfg, seconds, self.dt)):
            tick(self)
        return {"mode": "kinematic", "steering": self.cfg.nav.steering}

    def arrays(self) -> dict:
        out = {k: np.array(v) for k, v in self.rec.items() if v}
        out["standing"] = np.ones(out["active"].shape, dtype=bool)
        return out

    # -- navigation ------------------------------------------------------------------------------

    def _record(self):
        r = self.rec
        r["t"].append(self.t)
        r["pos"].append(self.pos.copy())
        r["phase"].append(self.cpg.phase.copy())
        r["yaw"].append(self.kc.yaw.copy())
        r["active"].append(self.active.copy())
        r["turn_rate"].append(self.turn_rate.copy())
        if self.record_points:
            r["points"].append(self.kc.points.astype(np.float32))

    def _neighbours(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The ``max_neighbours`` nearest other characters of each character: indices (n, K),
        offsets (n, K, 2) [m] and centre distances (n, K) [m]. All others when n - 1 <= K (exact);
        beyond, the navigation terms of farther characters are dropped (they vanish beyond 4 m /
        8 m anyway unless the crowd is denser than K characters within that range)."""
        pos = self.pos
        n, K = self.n, min(self.n - 1, self.max_neighbours)
        if n - 1 <= self.max_neighbours:
            idx = self._all_others
        elif self._nb is None or self._tick % self.neighbour_every == 0:  # refresh the lists
            x, y = pos[:, 0], pos[:, 1]
            dx, dy = x[:, None] - x[None, :], y[:, None] - y[None, :]
            d2 = dx * dx + dy * dy  # (n, n)
            d2[self._diag, self._diag] = np.inf
            idx = self._nb = np.argpartition(d2, K - 1, axis=1)[:, :K]
        else:
            idx = self._nb
        off = pos[idx] - pos[:, None, :]  # (n, K, 2)
        return idx, off, np.hypot(off[..., 0], off[..., 1])

    def _heading_rate(self, goal, idx, off, dist) -> np.ndarray:
        """Eq. 5.7 over the neighbour lists (same terms as :func:`navigation.heading_rate`)."""
        p, phi = self.navp, self.phi
        rate = p.gain_goal * nav.h_goal(phi, self.pos, goal)
        others = p.gain_avoid * nav.repeller(phi, np.arctan2(off[..., 1], off[..., 0]), dist, p.avoid_range, p).sum(1)
        if p.gain_pcoll > 0:
            vo = self.vel[idx]  # (n, K, 2)
            v = vo - self.vel[:, None, :]
            vd = np.einsum("nmk,nmk->nm", v, off)
            vv = np.einsum("nmk,nmk->nm", v, v)
            appr = (vd < 0.0) & (vv > 1e-12)
            tau = np.where(appr, -vd / np.where(vv > 1e-12, vv, 1.0), 0.0)
            rel = off + v * tau[..., None]
            fut = off + vo * tau[..., None]
            term = nav.repeller(phi, np.arctan2(fut[..., 1], fut[..., 0]), np.hypot(fut[..., 0], fut[..., 1]),
                                p.pcoll_range, p)
            moving = np.hypot(vo[..., 0], vo[..., 1]) > p.moving_speed
            keep = appr & (np.hypot(rel[..., 0], rel[..., 1]) < p.pcoll_miss) & moving
            others = others + p.gain_pcoll * np.where(keep, term, 0.0).sum(1)
        rate = rate + self.avoid_weight * others
        if len(self.columns):
            rate = rate + p.gain_avoid * nav.h_avoid(phi, self.pos, self.columns, self.column_radius, p=p).sum(1)
        return np.where(self.active, np.clip(rate, -p.max_nav_rate, p.max_nav_rate), 0.0)

    def _speed_factor(self, u: np.ndarray, idx, off, dist) -> np.ndarray:
        """Fraction (n,) of the pace kept: slows down behind close characters / columns ahead."""
        nv = self.cfg.nav
        if len(self.columns):
            oc = self.columns[None] - self.pos[:, None]
            off = np.concatenate([off, oc], axis=1)
            dc = np.hypot(oc[..., 0], oc[..., 1])
            surf = np.concatenate([dist, dc - self.column_radius], axis=1)
            dist = np.concatenate([dist, dc], axis=1)
        else:
            surf = dist
        cosb = np.einsum("nmk,nk->nm", off, u) / np.maximum(dist, 1e-9)
        ahead = cosb > nv.ahead_cos
        ramp = np.where(ahead, np.clip((surf - nv.stop_radius) / (nv.slow_radius - nv.stop_radius), 0.0, 1.0), 1.0)
        if ramp.shape[1] == 0:  # a lone character
            return np.ones(self.n)
        worst = np.argmin(ramp, axis=1)
        rows = np.arange(self.n)
        self._blocker = np.arctan2(off[rows, worst, 1], off[rows, worst, 0])  # direction of what holds us up
        return ramp[rows, worst]

    def _apply_styles(self) -> None:
        """CPG style weights: the straight mixture, and with morph steering the eq. 5.12 mixture
        with the turn styles for the present turn rate (``self.turn_rate`` desired -> achieved)."""
        if not self.morph_steering:
            self.cpg.style_weights[:] = self._straight
            return
        rl, rr = self.turn_rates
        r = np.clip(self.turn_rate, -rr, rl)
        cap = np.where(r > 0.0, rl, rr)
        if self.cfg.nav.balanced:
            w = nav.balanced_turn_weights(r, cap, self.beta)  # (n, 3) straight, left, right
        else:
            w = nav.turn_weights(r, cap)
        W = w[:, :1] * self._straight
        W[:, self.turn_index[0]] += w[:, 1]
        W[:, self.turn_index[1]] += w[:, 2]
        self.cpg.style_weights[:] = W
        self.turn_rate = w[:, 1] * rl - w[:, 2] * rr  # the blend's heading rate [rad/s]

    def step(self, goal: np.ndarray, arrive_line=None) -> None:
        """One tick towards goals (n, 2) [m] (in place). arrive_line (n, 2): directions of travel;
        a character also arrives when it crosses the line through its goal normal to it."""
        self._record()
        dt, nv = self.dt, self.cfg.nav
        idx, off, dist = self._neighbours()
        rate = self._heading_rate(goal, idx, off, dist)
        away = wrap(self.phi - self._blocker)  # a held-up character turns away from what holds it up
        if nv.turn_away:
            rate = rate + (1.0 - self._held) * self.navp.max_turn_rate * np.where(away > 0.0, 1.0, -1.0) * self.active
        self.phi = wrap(self.phi + dt * rate)
        period = TWO_PI / self.cpg.w0
        if self.morph_steering:  # desired turn rate of the one-cycle low pass, achieved by the turn styles' blend
            desired = np.clip(wrap(self.phi - self.kc.yaw) / period, -nv.max_turn_rate, nv.max_turn_rate)
            self.turn_rate = np.where(self.active, desired, 0.0)
        else:
            theta, turn_rate = nav.lowpass_heading(self.theta, self.phi, dt, period, nv.max_turn_rate)
            self.theta = np.where(self.active, theta, self.theta)
            self.turn_rate = np.where(self.active, turn_rate, 0.0)
        self._apply_styles()
        s = self._speed_factor(nav.heading_vectors(self.theta), idx, off, dist)
        self._held = s
        # slow_by "frequency": eigenfrequency down to min_frequency of the pace, then shorter steps;
        # "step": shorter steps only (the gait keeps its rhythm: formations, dancing to music)
        by_step = nv.slow_by == "step"
        fmin = nv.min_frequency
        self.cpg.speed[:] = np.maximum(self.speed_cmd * (1.0 if by_step else np.maximum(s, fmin)), MIN_SPEED_FACTOR)
        self.fade = np.where(self.active, np.minimum(1.0, self.fade + dt / nv.fade_in_s),
                             np.maximum(0.0, self.fade - dt / nv.fade_out_s))
        self.cpg.amplitude[:] = self.fade * self.step_cmd * (s if by_step else np.clip(s / fmin, 0.0, 1.0))
        angles = self.cpg.step()
        self._tick += 1
        if self.morph_steering:
            turn = self.turn_rate * dt
        else:
            turn = np.clip(wrap(self.theta - self.kc.yaw), -nv.max_turn_rate * dt, nv.max_turn_rate * dt)
        self.kc.update(angles, turn=np.where(self.active, turn, 0.0))
        if self.morph_steering:
            self.theta = self.kc.yaw.copy()  # the walking heading is where the character turned
        self.t += dt
        v = (self.pos - self._prev) / dt
        self._prev = self.pos.copy()
        a = min(1.0, dt / nv.velocity_tau_s)
        self.vel = (1 - a) * self.vel + a * v
        d = goal - self.pos
        arrived = self.active & (np.hypot(d[:, 0], d[:, 1]) < nv.arrive_radius)
        if arrive_line is not None:
            arrived |= self.active & (np.einsum("nk,nk->n", d, arrive_line) < 0.0)
        self.arrival_time = np.where(arrived, self.t, self.arrival_time)
        self.active = self.active & ~arrived
