"""Kinematic multi-agent simulation: oscillator networks of many characters and crowds that
navigate (thesis ch. 5.2, 6.1; SEED-DIGEST sec. 7-8).

* :func:`run_sync` integrates the Osc1 Hopf oscillators of all characters coupled by a
  :class:`~synergait.controllers.coupling.CouplingGraph` (the thesis' examples of ch. 6.1); it
  certifies the graph first and warns (:class:`~synergait.controllers.contraction.ContractionWarning`)
  when the coupling violates its certificate.
* :class:`Crowd` walks agents -- discs of radius ``body_radius`` with a heading, a speed and a
  step cycle -- to their goals with the heading dynamics of :mod:`.navigation` (eq. 5.7-5.11), the
  heading low-pass of one step cycle and the straight/left/right morph weights. Speed follows
  the step frequency (eq. 5.5: the oscillator eigenfrequency sets the pace, stride fixed).

Speed modulation (an addition to the thesis, whose avatars only steered): an agent slows its
step frequency when a disc collision is predicted ahead within ``ttc_horizon`` seconds and when a
neighbour ahead is closer than ``slow_radius``; the approach speed towards a neighbour ahead goes
to zero at ``stop_radius`` (> 2 body radii), so discs never overlap while the heading dynamics
keeps steering them round each other. Agents slow down over the last ``goal_slow_radius``
before their goals and stop when within ``arrive_radius``; arrived agents leave the scene
(``arrived_leave``, the default) or stay as obstacles. While an agent is held up by others (speed
fraction ``held`` < 1) its goal term is weighted by ``held`` and it turns away from what holds it
up at ``(1 - held) * max_turn_rate``, so it attends to avoidance first and slides round. The
navigation heading is kept within ``max_goal_deviation`` (120 deg) of the goal direction (no loops);
within ``goal_turn_radius`` (4 m) of its goal an agent that does not face it slows down (to
``min_turn_speed`` when facing away) and turns, and within ``goal_focus_radius`` (2 m) it steers round others less.

Every tick is array algebra over all agents ((n, n) pairwise arrays); no Python loop over agents.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, NamedTuple

import numpy as np

from synergait.angles import TWO_PI, wrap

from . import navigation as nav
from .contraction import Certificate, check
from .coupling import CouplingGraph, phases, rk4


# ---------------------------------------------------------------------------------------------
# oscillator networks


class SyncRun(NamedTuple):
    times: np.ndarray  # (T,) [s]
    phases: np.ndarray  # (T, n_chars, ...) [rad]
    radii: np.ndarray  # (T, n_chars, ...) oscillator amplitudes
    state: np.ndarray  # (n_chars, ..., 2) final state
    certificate: Certificate


def random_states(n: int, rng: np.random.Generator, batch: tuple = (), r_range=(0.5, 1.5)) -> np.ndarray:
    """Random Hopf states (n, *batch, 2): uniform phase, radius uniform in r_range."""
    shape = (n,) + tuple(batch)
    phi = rng.uniform(-np.pi, np.pi, shape)
    r = rng.uniform(r_range[0], r_range[1], shape)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def run_sync(graph: CouplingGraph, x0: np.ndarray, t_end: float, dt: float = 0.01, omega=TWO_PI,
             omega_fn: Callable[[float], np.ndarray] | None = None, couple_from: float = 0.0,
             record_every: int = 5, zeta: float = 1.0, a: float = 1.0, context: str | None = None) -> SyncRun:
    """Integrate the coupled Osc1 Hopf oscillators of all characters (RK4, step dt [s]).

    x0: array (n_chars, ..., 2) (extra axes = independent runs). omega [rad/s]: scalar or array
    broadcastable to x0[..., 0]; omega_fn(t) overrides it (frequency perturbations).
    couple_from [s]: the coupling is switched on at this time (uncoupled before).
    Warns with ContractionWarning before running if the graph violates its certificate.
    """
    cert = check(graph, context or f"run_sync({graph.name}, n={graph.n})", stacklevel=3)
    lap = graph.laplacian
    zero = np.zeros_like(lap)
    x = np.array(x0, dtype=float)
    if x.shape[0] != graph.n or x.shape[-1] != 2:
        raise ValueError(f"run_sync: state of shape {x.shape} does not fit {graph.n} characters (n, ..., 2)")
    wfn = omega_fn if omega_fn is not None else (lambda t, w=np.asarray(omega, dtype=float): w)
    n_steps = int(round(t_end / dt))
    times, ph, rr = [], [], []
    for step in range(n_steps + 1):
        t = step * dt
        if step % record_every == 0:
            times.append(t)
            ph.append(phases(x))
            rr.append(np.hypot(x[..., 0], x[..., 1]))
        if step == n_steps:
            break
        x = rk4(lap if t + 1e-12 >= couple_from else zero, x, t, dt, wfn, zeta, a)
    return SyncRun(times=np.array(times), phases=np.array(ph), radii=np.array(rr), state=x, certificate=cert)


def max_phase_spread(phi: np.ndarray, axis: int = -1) -> np.ndarray:
    """Largest circular distance [rad] of any phase from the circular mean, over ``axis``."""
    z = np.exp(1j * phi)
    mean = np.angle(z.mean(axis=axis, keepdims=True))
    return np.abs(wrap(phi - mean)).max(axis=axis)


# ---------------------------------------------------------------------------------------------
# crowds


@dataclass(frozen=True)
class CrowdParams:
    """Kinematic agents. Distances [m], times [s], speeds [m/s]."""

    body_radius: float = 0.25  # collision = two discs overlap (centre distance < 2 body radii)
    stride: float = 1.4  # metres per gait cycle
    cycle: float = 1.08  # gait cycle period at nominal pace [s] (1.3 m/s); heading low-pass constant
    dt: float = 0.02
    arrive_radius: float = 0.5
    goal_slow_radius: float = 1.0
    min_goal_speed: float = 0.4  # fraction of the nominal pace kept near the goal
    ttc_horizon: float = 1.0  # predicted disc collision within this time slows the agent
    ttc_margin: float = 0.1  # extra clearance added to 2 body radii for the prediction
    min_ttc_speed: float = 0.5  # a predicted collision alone slows an agent to this fraction at most
    stop_radius: float = 0.55  # centre distance at which the approach speed to a neighbour ahead is 0
    column_stop_margin: float = 0.1  # clearance [m] between the body and a column at which the approach stops
    slow_radius: float = 1.0  # centre distance below which the approach speed is reduced
    min_turn_speed: float = 0.2  # speed fraction kept while turning towards a goal behind
    goal_turn_radius: float = 4.0  # within this distance an agent not facing its goal slows down to turn
    goal_focus_radius: float = 2.0  # within this distance of its goal an agent steers round others less
    relative_approach: bool = True  # approach-speed limit counts the neighbour's own speed away from us
    arrived_leave: bool = True  # arrived agents leave the scene (else they stay as obstacles)
    max_goal_deviation: float = np.deg2rad(120.0)  # navigation heading kept this close to the goal direction
    min_goal_weight: float = 0.0  # goal term x speed fraction (held-up agents attend to avoidance first)
    nav: nav.NavParams = field(default_factory=nav.NavParams)

    @property
    def speed(self) -> float:
        return self.stride / self.cycle

    @property
    def omega0(self) -> float:
        return TWO_PI / self.cycle


class CrowdRun(NamedTuple):
    times: np.ndarray  # (T,) [s]
    pos: np.ndarray  # (T, n, 2) [m]
    heading: np.ndarray  # (T, n) walking heading theta [rad]
    speed: np.ndarray  # (T, n) [m/s]
    weights: np.ndarray  # (T, n, 3) morph weights straight / left / right
    present: np.ndarray  # (T, n) bool, agent in the scene
    arrival_time: np.ndarray  # (n,) [s], inf if not arrived
    goal: np.ndarray  # (n, 2)
    start: np.ndarray  # (n, 2)


class Crowd:
    """Agents walking to goals around static columns. start, goal (n, 2); columns (m, 2) with
    radii (m,) or scalar. All state arrays are (n, ...) and are updated in place by :meth:`step`."""

    def __init__(self, start, goal, params: CrowdParams = CrowdParams(), columns=None, column_radius=0.3):
        self.p = params
        self.start = np.array(start, dtype=float)
        self.goal = np.array(goal, dtype=float)
        n = len(self.start)
        self.columns = np.zeros((0, 2)) if columns is None else np.asarray(columns, dtype=float).reshape(-1, 2)
        self.column_radius = np.broadcast_to(np.asarray(column_radius, dtype=float), (len(self.columns),)).copy()
        self.pos = self.start.copy()  # (n, 2)
        d = self.goal - self.pos
        self.phi = np.arctan2(d[:, 1], d[:, 0])  # (n,) navigation heading
        self.theta = self.phi.copy()  # (n,) walking heading (low-pass of phi)
        self.step_phase = np.zeros(n)  # (n,) gait phase [rad]
        self.omega = np.full(n, params.omega0)  # (n,) step frequency [rad/s]
        self.turn_rate = np.zeros(n)
        self.held = np.ones(n)  # (n,) speed fraction imposed by others (1 = free)
        self.blocker_bearing = self.phi.copy()  # (n,) direction of what holds each agent up most [rad]
        self.active = np.ones(n, dtype=bool)
        self.t = 0.0
        self.arrival_time = np.full(n, np.inf)

    @property
    def n(self) -> int:
        return len(self.pos)

    @property
    def present(self) -> np.ndarray:
        """(n,) bool: agents in the scene (arrived agents leave it when ``arrived_leave``)."""
        return self.active if self.p.arrived_leave else np.ones(self.n, dtype=bool)

    @property
    def velocity(self) -> np.ndarray:
        """(n, 2) [m/s] walking velocities."""
        v = self.p.stride * self.omega / TWO_PI
        return (v * self.active)[:, None] * nav.heading_vectors(self.theta)

    def speed_factor(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fraction (n,) of the nominal step frequency: predicted collisions ahead, close
        neighbours ahead and the goal approach slow an agent down. u: (n, 2) intended directions.

        The approach speed towards anything ahead is at most ``v0 (d - stop) / (slow - stop)``
        (zero at ``stop_radius``; per tick an agent closes at most a few percent of its remaining
        gap, so two present agents never come closer than ``stop_radius`` > 2 body radii).
        Returns (fraction, the part of it due to other agents and columns only, direction [rad]
        of what holds each agent up most)."""
        p = self.p
        others = np.vstack([self.pos, self.columns])  # (n + m, 2)
        o_rad = np.concatenate([np.zeros(self.n), self.column_radius])
        d = others[None, :, :] - self.pos[:, None, :]  # (n, n+m, 2)
        dist = np.hypot(d[..., 0], d[..., 1])
        surf = dist - o_rad[None, :]  # centre distance to agents, surface distance to columns
        not_self = np.ones_like(dist, dtype=bool)
        not_self[np.arange(self.n), np.arange(self.n)] = False
        cosb = np.einsum("nmk,nk->nm", d, u) / np.maximum(dist, 1e-9)  # (n, n+m) cos of bearing
        present = np.concatenate([self.present, np.ones(len(self.columns), bool)])
        ahead = (cosb > 0.0) & not_self & present[None, :]
        # (1) approach speed towards a neighbour ahead: v cos(b) <= v0 * ramp(distance)
        stop = np.where(np.arange(len(others)) < self.n, p.stop_radius, p.body_radius + p.column_stop_margin)[None, :]
        ramp = np.clip((surf - stop) / (p.slow_radius - p.stop_radius), 0.0, 1.0)
        vel_o = np.vstack([self.velocity, np.zeros_like(self.columns)])  # (n+m, 2) last tick's velocities
        if p.relative_approach:  # a neighbour walking away ahead allows its own speed component
            away = np.maximum(np.einsum("nmk,mk->nm", d, vel_o) / np.maximum(dist, 1e-9), 0.0) / p.speed
            ramp = np.where(ramp > 0.0, ramp + away, 0.0)
        limit = np.where(ahead, ramp / np.maximum(cosb, 1e-6), np.inf)  # (n, n+m)
        # (2) predicted disc collision (centre distance 2 r + margin) within the horizon
        vel_self = p.speed * u  # intended velocity at full pace
        v = vel_o[None, :, :] - vel_self[:, None, :]
        rc = np.where(np.arange(len(others)) < self.n, 2.0 * p.body_radius, p.body_radius)[None, :] + p.ttc_margin
        rc = rc + np.concatenate([np.zeros(self.n), self.column_radius])[None, :]
        vv = np.einsum("nmk,nmk->nm", v, v)
        vd = np.einsum("nmk,nmk->nm", v, d)
        dd = dist ** 2 - rc ** 2
        disc = vd ** 2 - vv * dd
        with np.errstate(invalid="ignore", divide="ignore"):
            ttc = np.where((vd < 0) & (disc > 0) & (vv > 1e-12), (-vd - np.sqrt(np.maximum(disc, 0.0))) / vv, np.inf)
        ttc = np.where(ahead, np.maximum(ttc, 0.0), np.inf)
        limit = np.minimum(limit, np.maximum(ttc / p.ttc_horizon, p.min_ttc_speed))
        worst = np.argmin(limit, axis=1)  # (n,) what holds each agent up most
        s = np.minimum(1.0, limit[np.arange(self.n), worst])
        bearing = np.arctan2(d[np.arange(self.n), worst, 1], d[np.arange(self.n), worst, 0])
        # (3) goal approach: slow down over the last metre, and more while not facing the goal
        g = self.goal - self.pos
        dg = np.hypot(g[:, 0], g[:, 1])
        facing = np.einsum("nk,nk->n", g, u) / np.maximum(dg, 1e-9)
        near = dg < p.goal_turn_radius
        s_goal = np.clip(dg / p.goal_slow_radius, p.min_goal_speed, 1.0)
        s_goal = np.where(near, s_goal * np.clip(facing, p.min_turn_speed, 1.0), s_goal)  # facing away: turn, slowly
        return np.minimum(s, s_goal), s, bearing

    def step(self) -> None:
        """Advance every agent by one tick dt (in place)."""
        p = self.p
        dt = p.dt
        vel = self.velocity
        held_up = np.clip(self.held, p.min_goal_weight, 1.0)  # slow-down by others in the last tick
        dg = np.hypot(*(self.goal - self.pos).T)
        focus = np.clip(dg / p.goal_focus_radius, 0.0, 1.0) if p.goal_focus_radius > 0 else 1.0
        rate = nav.heading_rate(self.phi, self.pos, vel, self.goal, self.columns, self.column_radius, p.nav,
                                active=self.active, goal_weight=held_up, present=self.present, avoid_weight=focus)
        # a held-up agent also turns away from what holds it up (right if it is dead ahead)
        away = wrap(self.phi - self.blocker_bearing)
        rate = rate + (1.0 - self.held) * p.nav.max_turn_rate * np.where(away > 0.0, 1.0, -1.0) * self.active
        self.phi = wrap(self.phi + dt * rate)
        if p.max_goal_deviation < np.pi:  # no loops: stay within +-max_goal_deviation of the goal direction
            g = self.goal - self.pos
            phi_g = np.arctan2(g[:, 1], g[:, 0])
            dev = np.clip(wrap(self.phi - phi_g), -p.max_goal_deviation, p.max_goal_deviation)
            self.phi = np.where(self.active, wrap(phi_g + dev), self.phi)
        # low-pass time constant: one step cycle at the nominal pace
        theta, self.turn_rate = nav.lowpass_heading(self.theta, self.phi, dt, p.cycle, p.nav.max_turn_rate)
        self.theta = np.where(self.active, theta, self.theta)
        self.turn_rate = np.where(self.active, self.turn_rate, 0.0)
        u = nav.heading_vectors(self.theta)
        s, self.held, self.blocker_bearing = self.speed_factor(u)
        self.omega = np.where(self.active, p.omega0 * s, 0.0)
        self.step_phase = self.step_phase + dt * self.omega
        self.pos = self.pos + dt * self.velocity
        self.t += dt
        arrived = self.active & (np.hypot(*(self.goal - self.pos).T) < p.arrive_radius)
        self.arrival_time = np.where(arrived, self.t, self.arrival_time)
        self.active = self.active & ~arrived

    def morph_weights(self) -> np.ndarray:
        """(n, 3) straight / left / right weights of the current turn rates."""
        return nav.turn_weights(self.turn_rate, self.p.nav.max_turn_rate)

    def run(self, t_end: float, record_every: int = 5) -> CrowdRun:
        """Step until every agent arrived or t_end [s]; records every ``record_every`` ticks."""
        n_steps = int(round(t_end / self.p.dt))
        rec = {"t": [], "pos": [], "th": [], "v": [], "w": [], "in": []}
        for i in range(n_steps + 1):
            if i % record_every == 0 or not self.active.any():
                rec["t"].append(self.t)
                rec["pos"].append(self.pos.copy())
                rec["th"].append(self.theta.copy())
                rec["v"].append(np.hypot(*self.velocity.T))
                rec["w"].append(self.morph_weights())
                rec["in"].append(self.present.copy())
            if not self.active.any() or i == n_steps:
                break
            self.step()
        return CrowdRun(times=np.array(rec["t"]), pos=np.array(rec["pos"]), heading=np.array(rec["th"]),
                        speed=np.array(rec["v"]), weights=np.array(rec["w"]), present=np.array(rec["in"]),
                        arrival_time=self.arrival_time.copy(),
                        goal=self.goal.copy(), start=self.start.copy())


def antipodal_circle(n: int, radius: float = 6.0) -> tuple[np.ndarray, np.ndarray]:
    """n agents evenly on a circle, each heading for the opposite point: (start, goal) (n, 2)."""
    a = TWO_PI * np.arange(n) / n
    start = radius * np.stack([np.cos(a), np.sin(a)], axis=-1)
    return start, -start


def head_on_groups(n: int, gap: float = 12.0, lateral: float = 1.5, depth: float = 1.5,
                   per_row: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Two groups of n // 2 and n - n // 2 agents in rows facing each other ``gap`` metres apart
    along x; each group walks through the other and re-forms on the far side in the same
    formation (translated, so no row has to pass through an arrived one). (start, goal) (n, 2)."""
    na = n // 2
    nb = n - na

    def block(m, sign):
        rows = per_row or int(np.ceil(np.sqrt(m)))
        i = np.arange(m)
        x = -sign * (gap / 2.0 + (i // rows) * depth)
        y = ((i % rows) - (min(rows, m) - 1) / 2.0) * lateral
        return np.stack([x, y], axis=-1)

    a, b = block(na, +1), block(nb, -1)
    span = gap + (np.ceil(na / (per_row or int(np.ceil(np.sqrt(na))))) - 1) * depth
    start = np.vstack([a, b])
    goal = np.vstack([a + [span, 0.0], b - [gap + (np.ceil(nb / (per_row or int(np.ceil(np.sqrt(nb))))) - 1) * depth, 0.0]])
    return start, goal


def crossing_metrics(run: CrowdRun, params: CrowdParams) -> dict:
    """Collisions (disc overlaps, counted once per pair and contact episode), minimum centre
    separation, arrivals and time / path-length ratios against walking straight at nominal pace."""
    pos = run.pos  # (T, n, 2)
    n = pos.shape[1]
    d = np.hypot(*(pos[:, :, None, :] - pos[:, None, :, :]).transpose(3, 0, 1, 2))  # (T, n, n)
    iu = np.triu_indices(n, 1)
    both = run.present[:, iu[0]] & run.present[:, iu[1]]  # (T, n_pairs): pairs in the scene
    pair = np.where(both, d[:, iu[0], iu[1]], np.inf)  # (T, n_pairs)
    touching = pair < 2.0 * params.body_radius
    onsets = touching & ~np.vstack([np.zeros((1, pair.shape[1]), bool), touching[:-1]])
    straight = np.hypot(*(run.goal - run.start).T)
    t_straight = straight / params.speed
    path = np.hypot(*np.diff(pos, axis=0).transpose(2, 0, 1)).sum(axis=0)
    arrived = np.isfinite(run.arrival_time)
    ratio = run.arrival_time / t_straight
    return {
        "agents": int(n),
        "collisions": int(onsets.sum()),
        "colliding_pairs": int(touching.any(axis=0).sum()),
        "min_separation_m": float(pair.min()),
        "body_radius_m": params.body_radius,
        "arrived": int(arrived.sum()),
        "arrival_rate": float(arrived.mean()),
        "within_2x_time": int((ratio <= 2.0).sum()),
        "time_ratio": float(ratio.max()) if arrived.all() else None,  # None: someone did not arrive
        "mean_time_ratio": float(ratio[arrived].mean()) if arrived.any() else None,
        "path_ratio": float((path / straight).max()),
        "mean_path_ratio": float((path / straight).mean()),
        "duration_s": float(run.times[-1]),
    }


def simulate_crossing(scenario: str, n: int, params: CrowdParams = CrowdParams(), time_factor: float = 3.0,
                      record_every: int = 1, jitter: float = 0.0, rng: np.random.Generator | None = None
                      ) -> tuple[CrowdRun, dict]:
    """Run ``"circle"`` (antipodal, radius 6 m) or ``"groups"`` (two groups head-on) for up to
    ``time_factor`` times the straight-line time; returns the run and its metrics.
    jitter [m]: standard deviation of a random offset of every start (and goal) position, drawn
    from ``rng`` (robustness checks; 0 = the exact symmetric layout)."""
    if scenario == "circle":
        start, goal = antipodal_circle(n)
    elif scenario == "groups":
        start, goal = head_on_groups(n)
    else:
        raise ValueError(f"unknown crossing scenario {scenario!r} (circle, groups)")
    if jitter > 0.0:
        rng = np.random.default_rng(0) if rng is None else rng
        start = start + rng.normal(scale=jitter, size=start.shape)
        goal = goal + rng.normal(scale=jitter, size=goal.shape)
    crowd = Crowd(start, goal, params)
    t_straight = float(np.hypot(*(goal - start).T).max() / params.speed)
    run = crowd.run(time_factor * t_straight, record_every=record_every)
    return run, crossing_metrics(run, params)


def with_nav(params: CrowdParams, **nav_changes) -> CrowdParams:
    """A copy of params with some navigation constants changed."""
    return replace(params, nav=replace(params.nav, **nav_changes))
