"""Many-character scenarios from config files, run headless in kinematic mode (SEED-DIGEST sec. 8;
thesis ch. 5.2.2, 6): SynergyCPG (oscillators, maps, synthesis, Osc1 coupling) + KinematicCharacters
(stance-foot propagation) + navigation (heading dynamics eq. 5.7-5.11).

A scenario is a TOML file (``synergait/data/scenarios/<name>.toml`` or a user path) with a ``kind``
and sections per kind; :func:`load_scenario` parses it with :mod:`tomllib` and validates every key
against :data:`SCHEMA` (unknown keys, wrong types and bad values raise :class:`ScenarioError` naming
the file and the key). :func:`run_scenario` runs it and returns a :class:`ScenarioResult` whose
metrics are computed from the run itself.

Kinds:

* ``lockstep``: a leader and a crowd of followers in rows behind it; Osc1 of every follower is
  coupled to the leader (gain alpha) and to the other followers (gain k). Metric: order parameter
  ``r = |mean_i exp(i phase_i)|`` of the gait phases over time, sync time, collisions, arrival;
  optionally the same crowd uncoupled as a baseline.
* ``emotion_groups``: two groups walking head-on through each other past static columns; each
  character's style weight moves towards the styles of the characters near it (contagion by
  proximity). Metrics: collisions (characters and columns), arrival, style change per group.
* ``soldiers``: a rank forming up on its guide: distance-frequency coupling (eq. 2.36,
  ``w = w0 + m d``) and distance-to-step-size coupling (synthesis amplitude ``1 + m_step d``) on the
  along-track distance d to the guide, steering to goals ``ahead`` metres in front of the own slot.
  Metrics: along-track / lateral errors, form-up time, order parameter, collisions, arrival.
* ``folk_dance``: couples in two lines walking through four zones along x: (1) corridor, Osc1 driven
  by a periodic music signal; (2) partners separate onto curved paths with a style change; (3) hurry
  up (eigenfrequency raised); (4) slow down and re-synchronise to the music on the correct leg.
  Metrics: order parameter and music locking in the corridor, separation, speed ratio, correct-leg
  fraction and re-sync times, collisions, arrival.
* ``pca_vs_sources``: a character driven by the 3-source model and one driven by a PCA model with
  one oscillator per component (7), each starting with uncoordinated oscillators and coupled to
  its own leader through Osc1; metric: both convergence times.

Simplifications (documented): steering sets the walking heading directly (the heading's turn is
applied about the pinned contact point, :meth:`KinematicCharacters.update`), the straight / left /
right morph of the curved gaits is used only where the scenario's model has those styles; arrived
characters stop by fading their synthesis amplitude to zero (they stand on the mean posture).
The models are the PCA stand-ins of :func:`pca_cpg_model` (no anechoic artifact ships).
"""

from __future__ import annotations

import functools
import tomllib
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from synergait.paths import DATA_DIR

from . import coupling as cpl
from . import navigation as nav
from .contraction import ContractionWarning
from .cpg import SynergyCPG
from .kinematic import KinematicCharacters
from .errors import ControllerError, ScenarioError
from .scenario_checks import check_values, read_scenario_file

SCENARIO_DIR = DATA_DIR / "scenarios"
TWO_PI = 2.0 * np.pi


# ---------------------------------------------------------------------------------------------
# schema and loading

_R = object()  # required
_NUM = (int, float)


def _pos(v):
    return v > 0


def _nonneg(v):
    return v >= 0


def _pairs(v):
    return all(isinstance(p, list) and len(p) == 2 and all(isinstance(c, _NUM) and not isinstance(c, bool)
                                                           for c in p) for p in v)


_COMMON = {
    "": {"name": (str, _R, None), "kind": (str, _R, None), "description": (str, "", None),
         "seconds": (_NUM, 20.0, _pos), "dt": (_NUM, 1.0 / 60.0, _pos), "seed": (int, 0, None)},
    "model": {"gaits": (list, ["walk", "walk_forward"], lambda v: len(v) > 0 and all(isinstance(g, str) for g in v)),
              "n_periodic": (int, 3, _pos), "intra_k": (_NUM, 1.0, _nonneg)},
    "nav": {"gain_goal": (_NUM, 1.0, _nonneg), "gain_avoid": (_NUM, 1.0, _nonneg), "gain_pcoll": (_NUM, 5.0, _nonneg),
            "max_turn_rate": (_NUM, 1.2, _pos), "body_radius": (_NUM, 0.25, _pos), "slow_radius": (_NUM, 1.2, _pos),
            "stop_radius": (_NUM, 0.6, _pos), "arrive_radius": (_NUM, 0.5, _pos), "turn_away": (bool, True, None),
            "slow_by": (str, "frequency", lambda v: v in ("frequency", "step"))},
}

SCHEMA: dict[str, dict[str, dict[str, tuple]]] = {
    "lockstep": {
        "crowd": {"followers": (int, 8, _pos), "per_row": (int, 3, _pos), "spacing": (_NUM, 1.5, _pos),
                  "phase_spread": (_NUM, np.pi, _nonneg), "distance": (_NUM, 25.0, _pos)},
        "coupling": {"group": (str, "all-to-all", lambda v: v in ("all-to-all", "chain", "ring", "star")),
                     "k": (_NUM, 0.5, None), "alpha": (_NUM, 1.0, None), "baseline": (bool, True, None),
                     "sync_threshold": (_NUM, 0.95, lambda v: 0 < v < 1)},
    },
    "emotion_groups": {
        "groups": {"per_group": (int, 6, _pos), "per_row": (int, 3, _pos), "spacing": (_NUM, 1.5, _pos),
                   "gap": (_NUM, 14.0, _pos), "style_a": (str, "walk", None), "style_b": (str, "walk_forward", None)},
        "contagion": {"rate": (_NUM, 1.0, _nonneg), "range": (_NUM, 3.0, _pos)},
        "columns": {"positions": (list, [], _pairs), "radius": (_NUM, 0.3, _pos)},
    },
    "soldiers": {
        "rank": {"soldiers": (int, 6, lambda v: v >= 2), "spacing": (_NUM, 1.2, _pos), "scatter": (_NUM, 1.5, _nonneg),
                 "lateral_scatter": (_NUM, 0.4, _nonneg), "ahead": (_NUM, 2.3, _pos), "distance": (_NUM, 25.0, _pos),
                 "tolerance": (_NUM, 0.25, _pos)},
        "coupling": {"m_freq": (_NUM, 1.0, None), "m_step": (_NUM, 0.15, None), "alpha": (_NUM, 0.0, None),
                     "max_step_change": (_NUM, 0.3, _nonneg), "max_freq_change": (_NUM, 0.3, _nonneg)},
    },
    "folk_dance": {
        "dance": {"couples": (int, 8, _pos), "partner_gap": (_NUM, 1.4, _pos), "couple_spacing": (_NUM, 2.0, _pos),
                  "zones": (list, [-16.0, 8.0, 22.0, 34.0, 48.0], lambda v: len(v) == 5 and all(
                      isinstance(x, _NUM) for x in v) and all(a < b for a, b in zip(v, v[1:]))),
                  "phase_spread": (_NUM, 1.5, _nonneg), "ahead": (_NUM, 2.3, _pos)},
        "music": {"gain": (_NUM, 1.5, _nonneg), "group_k": (_NUM, 0.0, None), "tempo": (_NUM, 1.0, _pos),
                  "freq_gain": (_NUM, 0.3, _nonneg), "capture": (_NUM, np.pi / 3, _pos)},
        "separate": {"offset": (_NUM, 2.5, _pos), "amplitude": (_NUM, 1.0, _nonneg), "wavelength": (_NUM, 7.0, _pos),
                     "style": (str, "walk_forward", None)},
        "hurry": {"speed": (_NUM, 1.3, _pos)},
        "resync": {"speed": (_NUM, 1.0, _pos), "tolerance": (_NUM, 0.3, _pos)},
    },
    "pca_vs_sources": {
        "models": {"sources": (int, 3, _pos), "pca_components": (int, 7, _pos), "trials": (int, 5, _pos)},
        "coupling": {"alpha": (_NUM, 1.0, None), "tolerance": (_NUM, 0.1, _pos)},
    },
}


def _typename(t) -> str:
    if t is _NUM:
        return "a number"
    return {str: "a string", int: "an integer", bool: "true or false", list: "a list"}.get(t, str(t))


def validate(raw: dict, where: str) -> dict:
    """Check a parsed scenario table against :data:`SCHEMA`; returns it with defaults filled in
    (sections as nested dicts, top-level keys at top level). ScenarioError names ``where`` and the key."""
    kind = raw.get("kind")
    if not isinstance(kind, str):
        raise ScenarioError(f"{where}: key 'kind' is required (one of {', '.join(SCHEMA)})")
    if kind not in SCHEMA:
        raise ScenarioError(f"{where}: key 'kind' = {kind!r} is not a scenario kind (one of {', '.join(SCHEMA)})")
    schema = {**_COMMON, **SCHEMA[kind]}
    out: dict[str, Any] = {}
    for key in raw:
        if key in schema[""]:
            continue
        if key not in schema or key == "":
            raise ScenarioError(f"{where}: unknown key {key!r} for kind {kind!r} "
                                f"(known: {', '.join(sorted(set(schema[''] ) | set(schema) - {''}))})")
        if not isinstance(raw[key], dict):
            raise ScenarioError(f"{where}: key {key!r} must be a table ([{key}])")
    for section, keys in schema.items():
        table = raw if section == "" else raw.get(section, {})
        dest = out if section == "" else out.setdefault(section, {})
        for key in table:
            if section != "" and key not in keys:
                raise ScenarioError(f"{where}: unknown key '{section}.{key}' (known: {', '.join(sorted(keys))})")
        for key, (typ, default, check) in keys.items():
            full = key if section == "" else f"{section}.{key}"
            if key not in table:
                if default is _R:
                    raise ScenarioError(f"{where}: key {full!r} is required")
                dest[key] = default
                continue
            v = table[key]
            ok = isinstance(v, typ) and not (typ in (_NUM, int) and isinstance(v, bool))
            if not ok:
                raise ScenarioError(f"{where}: key {full!r} must be {_typename(typ)}, got {type(v).__name__} {v!r}")
            if check is not None and not check(v):
                raise ScenarioError(f"{where}: key {full!r} has an invalid value {v!r}")
            dest[key] = float(v) if typ is _NUM else v
    check_values(out, where)
    out["source"] = where
    return out


def scenario_path(name_or_path: str | Path) -> Path:
    """A shipped scenario name (``"lockstep"``) or a path to a user's TOML file."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    cand = SCENARIO_DIR / f"{name_or_path}.toml"
    if cand.is_file():
        return cand
    raise FileNotFoundError(f"scenario {str(name_or_path)!r}: no such file and no shipped scenario of that name "
                            f"(shipped: {', '.join(list_scenarios())})")


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> dict:
    """Parse (tomllib) and validate a scenario file; returns the validated config."""
    path = scenario_path(name_or_path)
    return validate(read_scenario_file(path), str(path))


def parse_scenario(text: str, where: str = "<string>") -> dict:
    """Validate scenario TOML given as text (tests, user code)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from None
    return validate(raw, where)


# ---------------------------------------------------------------------------------------------
# models (cached per process: fitting the maps takes a second or two)


@functools.lru_cache(maxsize=8)
def scenario_model(gaits: tuple[str, ...], n_periodic: int = 3, one_shot: str | None = None):
    """The PCA stand-in model of ``gaits`` with ``n_periodic`` sources and fitted maps."""
    from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps, pca_cpg_model

    m = pca_cpg_model(n_periodic=n_periodic, gaits=gaits, one_shot=one_shot)
    return attach_maps(m, fit_primitive_maps(m))


# ---------------------------------------------------------------------------------------------
# metrics helpers


def order_parameter(phase: np.ndarray, axis: int = -1) -> np.ndarray:
    """Kuramoto order parameter ``|mean exp(i phase)|`` in [0, 1] over ``axis``."""
    return np.abs(np.exp(1j * np.asarray(phase)).mean(axis=axis))


def settle_time(t: np.ndarray, ok: np.ndarray) -> float | None:
    """First time after which ``ok`` (T,) stays true to the end; None if it is false at the end."""
    ok = np.asarray(ok, dtype=bool)
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0]) if len(bad) == 0 else float(t[min(bad[-1] + 1, len(t) - 1)])


def collision_count(pos: np.ndarray, radius: float, present: np.ndarray | None = None,
                    columns: np.ndarray | None = None, column_radius: float = 0.0) -> dict:
    """Disc collisions of a trajectory pos (T, n, 2): onsets of overlaps (centre distance < 2 radius)
    per pair, and of character-column overlaps (distance < radius + column_radius)."""
    T, n, _ = pos.shape
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)  # (T, n, n)
    iu = np.triu_indices(n, 1)
    pair = d[:, iu[0], iu[1]]
    if present is not None:
        pair = np.where(present[:, iu[0]] & present[:, iu[1]], pair, np.inf)
    touch = pair < 2.0 * radius
    on = touch & ~np.vstack([np.zeros((1, touch.shape[1]), bool), touch[:-1]])
    out = {"collisions": int(on.sum()), "min_separation_m": float(pair.min()) if pair.size else None}
    if columns is not None and len(columns):
        dc = np.linalg.norm(pos[:, :, None] - np.asarray(columns)[None, None], axis=-1) - column_radius  # (T, n, m)
        tc = dc < radius
        onc = tc & ~np.concatenate([np.zeros((1,) + tc.shape[1:], bool), tc[:-1]])
        out["column_collisions"] = int(onc.sum())
        out["min_column_clearance_m"] = float(dc.min() - radius)
    return out


# ---------------------------------------------------------------------------------------------
# the kinematic world


class World:
    """n kinematic characters driven by one SynergyCPG and steered by the heading dynamics.

    start (n, 2) [m], yaw (n,) [rad]; styles: morphable styles; phase0 (n,) [rad]. Each
    :meth:`step` takes the goals (n, 2) [m]: heading rate (eq. 5.7), low-pass of one step cycle,
    speed modulation (slow down behind close neighbours), CPG tick, propagation with the turn
    applied about the contact point. Records pelvis positions, phases and (optionally) skeletons.
    """

    def __init__(self, model, start, yaw, cfg: dict, styles=None, phase0=None, columns=None,
                 column_radius: float = 0.3, record_points: bool = False, max_neighbours: int = 12):
        self.cfg = cfg
        self.dt = float(cfg["dt"])
        n = len(start)
        self.n = n
        self.cpg = SynergyCPG(model, None, n, self.dt, styles=styles, phase0=phase0,
                              coupling_k=cfg["model"]["intra_k"])
        self.kc = KinematicCharacters(n, np.asarray(start, dtype=float), np.asarray(yaw, dtype=float))
        self.phi = np.array(yaw, dtype=float)
        self.theta = self.phi.copy()
        nv = cfg["nav"]
        self.navp = replace(nav.NavParams(), gain_goal=nv["gain_goal"], gain_avoid=nv["gain_avoid"],
                            gain_pcoll=nv["gain_pcoll"], max_turn_rate=nv["max_turn_rate"])
        self.columns = np.zeros((0, 2)) if columns is None else np.asarray(columns, dtype=float).reshape(-1, 2)
        self.column_radius = float(column_radius)
        self.vel = np.zeros((n, 2))
        self.active = np.ones(n, dtype=bool)
        self.arrival_time = np.full(n, np.inf)
        self.fade = np.ones(n)  # amplitude envelope (1 walking, -> 0 after arrival)
        self.speed_cmd = np.ones(n)  # scenario's eigenfrequency factor
        self.step_cmd = np.ones(n)  # scenario's step-size factor
        self.avoid_weight = 1.0
        self.max_neighbours = int(max_neighbours)
        self._held = np.ones(n)
        self._blocker = self.phi.copy()
        self.neighbour_every = 6  # ticks between neighbour-list refreshes (large crowds only)
        self._nb = None
        self._tick = 0
        self._diag = np.arange(n)
        self._all_others = np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=np.int64).reshape(n, n - 1)
        self.t = 0.0
        self.kc.update(self.cpg.angles)
        self._prev = self.kc.root_pos[:, :2].copy()
        self.record_points = record_points
        self.rec: dict[str, list] = {"t": [], "pos": [], "phase": [], "yaw": [], "active": [], "points": []}
        self._record()

    @property
    def pos(self) -> np.ndarray:
        return self.kc.root_pos[:, :2]

    def _record(self):
        r = self.rec
        r["t"].append(self.t)
        r["pos"].append(self.pos.copy())
        r["phase"].append(self.cpg.phase.copy())
        r["yaw"].append(self.kc.yaw.copy())
        r["active"].append(self.active.copy())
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
        act = np.ones(idx.shape, bool)  # arrived characters stand where they stopped: still obstacles
        rate = p.gain_goal * nav.h_goal(phi, self.pos, goal)
        others = p.gain_avoid * (act * nav.repeller(phi, np.arctan2(off[..., 1], off[..., 0]), dist,
                                                    p.avoid_range, p)).sum(1)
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
            keep = appr & (np.hypot(rel[..., 0], rel[..., 1]) < p.pcoll_miss) & moving & act
            others = others + p.gain_pcoll * np.where(keep, term, 0.0).sum(1)
        rate = rate + self.avoid_weight * others
        if len(self.columns):
            rate = rate + p.gain_avoid * nav.h_avoid(phi, self.pos, self.columns, self.column_radius, p=p).sum(1)
        return np.where(self.active, np.clip(rate, -p.max_nav_rate, p.max_nav_rate), 0.0)

    def _speed_factor(self, u: np.ndarray, idx, off, dist) -> np.ndarray:
        """Fraction (n,) of the pace kept: slows down behind close characters / columns ahead."""
        nv = self.cfg["nav"]
        if len(self.columns):
            oc = self.columns[None] - self.pos[:, None]
            off = np.concatenate([off, oc], axis=1)
            dc = np.hypot(oc[..., 0], oc[..., 1])
            surf = np.concatenate([dist, dc - self.column_radius], axis=1)
            dist = np.concatenate([dist, dc], axis=1)
            present = np.ones(surf.shape, bool)
        else:
            surf, present = dist, np.ones(dist.shape, bool)
        cosb = np.einsum("nmk,nk->nm", off, u) / np.maximum(dist, 1e-9)
        ahead = (cosb > 0.5) & present
        ramp = np.where(ahead, np.clip((surf - nv["stop_radius"]) / (nv["slow_radius"] - nv["stop_radius"]), 0.0, 1.0), 1.0)
        worst = np.argmin(ramp, axis=1)
        rows = np.arange(self.n)
        self._blocker = np.arctan2(off[rows, worst, 1], off[rows, worst, 0])  # direction of what holds us up
        return ramp[rows, worst]

    def step(self, goal: np.ndarray) -> None:
        """One tick towards goals (n, 2) [m] (in place)."""
        dt, nv = self.dt, self.cfg["nav"]
        idx, off, dist = self._neighbours()
        rate = self._heading_rate(goal, idx, off, dist)
        # a held-up character turns away from what holds it up (right if it is dead ahead)
        away = nav.wrap(self.phi - self._blocker)
        if nv["turn_away"]:
            rate = rate + (1.0 - self._held) * self.navp.max_turn_rate * np.where(away > 0.0, 1.0, -1.0) * self.active
        self.phi = nav.wrap(self.phi + dt * rate)
        period = TWO_PI / self.cpg.w0
        theta, turn_rate = nav.lowpass_heading(self.theta, self.phi, dt, period, nv["max_turn_rate"])
        self.theta = np.where(self.active, theta, self.theta)
        self.turn_rate = np.where(self.active, turn_rate, 0.0)
        s = self._speed_factor(nav.heading_vectors(self.theta), idx, off, dist)
        self._held = s
        # slowing: eigenfrequency down to 0.6 of the pace, then shorter steps (amplitude) below that
        # written straight into the CPG's parameter arrays (the tick's morph update reads them)
        # slow_by "frequency": eigenfrequency down to 0.6 of the pace, then shorter steps below that;
        # "step": shorter steps only (the gait keeps its rhythm: formations, dancing to music)
        by_step = nv["slow_by"] == "step"
        self.cpg.speed[:] = np.maximum(self.speed_cmd * (1.0 if by_step else np.maximum(s, 0.6)), 1e-3)
        self.fade = np.where(self.active, np.minimum(1.0, self.fade + dt / 0.5), np.maximum(0.0, self.fade - dt / 0.8))
        self.cpg.amplitude[:] = self.fade * self.step_cmd * (s if by_step else np.clip(s / 0.6, 0.0, 1.0))
        angles = self.cpg.step()
        self._tick += 1
        turn = np.clip(nav.wrap(self.theta - self.kc.yaw), -nv["max_turn_rate"] * dt, nv["max_turn_rate"] * dt)
        self.kc.update(angles, turn=np.where(self.active, turn, 0.0))
        self.t += dt
        v = (self.pos - self._prev) / dt
        self._prev = self.pos.copy()
        a = min(1.0, dt / 0.5)
        self.vel = (1 - a) * self.vel + a * v
        arrived = self.active & (np.hypot(*(goal - self.pos).T) < nv["arrive_radius"])
        self.arrival_time = np.where(arrived, self.t, self.arrival_time)
        self.active = self.active & ~arrived
        self._record()

    def arrays(self) -> dict:
        out = {k: np.array(v) for k, v in self.rec.items() if v}
        return out


class ScenarioResult(NamedTuple):
    name: str
    kind: str
    metrics: dict  # JSON-ready figures computed from the run
    times: np.ndarray  # (T,) [s]
    points: np.ndarray | None  # (T, n, P, 3) world skeletons [m] when recorded (float32)
    columns: np.ndarray  # (m, 2) static columns [m]
    dt: float


def _ticks(cfg, seconds):
    return int(round((cfg["seconds"] if seconds is None else seconds) / cfg["dt"]))


def _base_metrics(world: World, arr: dict, goal_reached: np.ndarray | None = None) -> dict:
    nv = world.cfg["nav"]
    m = collision_count(arr["pos"], nv["body_radius"], None, world.columns, world.column_radius)
    reached = np.isfinite(world.arrival_time) if goal_reached is None else goal_reached
    m.update({"characters": world.n, "arrived": int(reached.sum()), "arrival_rate": float(reached.mean()),
              "duration_s": float(world.t)})
    return m


# ---------------------------------------------------------------------------------------------
# lockstep


def _grid_behind(n, per_row, spacing, x0=0.0):
    i = np.arange(n)
    x = x0 - spacing * (i // per_row + 1)
    y = ((i % per_row) - (min(per_row, n) - 1) / 2.0) * spacing
    return np.stack([x, y], axis=-1)


def _run_lockstep(cfg, seconds, record, rng) -> ScenarioResult:
    c, cp = cfg["crowd"], cfg["coupling"]
    model = scenario_model(tuple(cfg["model"]["gaits"]), cfg["model"]["n_periodic"])
    nf = c["followers"]
    start = np.vstack([[0.0, 0.0], _grid_behind(nf, c["per_row"], c["spacing"])])
    n = nf + 1
    phase0 = np.concatenate([[0.0], rng.uniform(-c["phase_spread"], c["phase_spread"], nf)])
    goal = start + [c["distance"], 0.0]
    ticks = _ticks(cfg, seconds)

    def simulate(k, alpha, rec_pts):
        w = World(model, start, np.zeros(n), cfg, styles=[cfg["model"]["gaits"][0]], phase0=phase0,
                  record_points=rec_pts)
        graph = cpl.leader_group(nf, k, alpha, cp["group"])
        with warnings.catch_warnings():
            if k == 0 and alpha == 0:
                warnings.simplefilter("ignore", ContractionWarning)
            cert = w.cpg.set_coupling(graph, context=f"{cfg['source']}: coupling")
        for _ in range(ticks):
            w.step(goal)
        return w, cert

    w, cert = simulate(cp["k"], cp["alpha"], record)
    arr = w.arrays()
    t = arr["t"]
    r = order_parameter(arr["phase"], axis=1)
    last = t >= t[-1] - 2.0
    err = np.abs(nav.wrap(arr["phase"][:, 1:] - arr["phase"][:, :1]))
    m = _base_metrics(w, arr)
    m.update({"order_parameter_initial": float(r[0]), "order_parameter_final": float(r[last].mean()),
              "sync_time_s": settle_time(t, r >= cp["sync_threshold"]),
              "max_phase_error_final_rad": float(err[-1].max()),
              "certificate": {"contracting": cert.contracting, "margin": cert.margin,
                              "coupling_bound": cert.coupling_bound, "osc1_bound": cert.jacobian_bound}})
    if cp["baseline"]:
        wb, _ = simulate(0.0, 0.0, False)
        rb = order_parameter(wb.arrays()["phase"], axis=1)
        m["order_parameter_final_uncoupled"] = float(rb[last].mean())
    return ScenarioResult(cfg["name"], cfg["kind"], m, t, arr.get("points"), w.columns, w.dt)


# ---------------------------------------------------------------------------------------------
# emotion groups


def emotion_groups_layout(g: dict, rng: np.random.Generator):
    """The two head-on groups of the emotion scenario from its ``[groups]`` table: start (n, 2) [m]
    (group b jittered by 5 cm, one draw from ``rng``), goals (n, 2) [m] past the other group's start,
    headings (n,) [rad]."""
    na = g["per_group"]
    block = _grid_behind(na, g["per_row"], g["spacing"], x0=g["spacing"])  # x <= 0
    a = block + [-g["gap"] / 2.0, 0.0]
    b = -block + [g["gap"] / 2.0, 0.0]
    start = np.vstack([a, b + rng.normal(scale=0.05, size=b.shape)])
    span = g["gap"] + 2 * g["spacing"] * np.ceil(na / g["per_row"])
    goal = np.vstack([a + [span, 0.0], b - [span, 0.0]])
    yaw = np.concatenate([np.zeros(na), np.full(na, np.pi)])
    return start, goal, yaw


def _run_emotion_groups(cfg, seconds, record, rng) -> ScenarioResult:
    g, cg, col = cfg["groups"], cfg["contagion"], cfg["columns"]
    model = scenario_model(tuple(cfg["model"]["gaits"]), cfg["model"]["n_periodic"])
    for key in ("style_a", "style_b"):
        if g[key] not in model.styles:
            raise ScenarioError(f"{cfg['source']}: key 'groups.{key}' = {g[key]!r} is not a style of the model "
                                f"(model.gaits: {', '.join(cfg['model']['gaits'])})")
    na = g["per_group"]
    start, goal, yaw = emotion_groups_layout(g, rng)
    n = 2 * na
    styles = [g["style_a"], g["style_b"]]
    w = World(model, start, yaw, cfg, styles=styles, phase0=rng.uniform(0, TWO_PI, n),
              columns=col["positions"] or None, column_radius=col["radius"], record_points=record)
    eta = np.concatenate([np.zeros(na), np.ones(na)])  # weight of style_b
    group = np.concatenate([np.zeros(na, int), np.ones(na, int)])
    rec_eta = [eta.copy()]
    for _ in range(_ticks(cfg, seconds)):
        d = np.linalg.norm(w.pos[:, None] - w.pos[None], axis=-1)
        k = np.exp(-0.5 * (d / cg["range"]) ** 2) * (d < 2.0 * cg["range"])
        np.fill_diagonal(k, 0.0)
        k = k * w.active[None]
        eta = eta + w.dt * cg["rate"] * (k @ eta - k.sum(1) * eta) / np.maximum(1.0, k.sum(1))
        w.cpg.morph(eta, g["style_b"], g["style_a"])
        w.step(goal)
        rec_eta.append(eta.copy())
    arr = w.arrays()
    m = _base_metrics(w, arr)
    E = np.array(rec_eta)
    arrived = np.isfinite(w.arrival_time)
    straight = np.hypot(*(goal - start).T)
    m.update({"style_b_weight_group_a": {"initial": float(E[0, group == 0].mean()), "final": float(E[-1, group == 0].mean())},
              "style_b_weight_group_b": {"initial": float(E[0, group == 1].mean()), "final": float(E[-1, group == 1].mean())},
              "style_gap_final": float(E[-1, group == 1].mean() - E[-1, group == 0].mean()),
              "mean_arrival_time_s": float(w.arrival_time[arrived].mean()) if arrived.any() else None,
              "straight_distance_m": float(straight.mean())})
    return ScenarioResult(cfg["name"], cfg["kind"], m, arr["t"], arr.get("points"), w.columns, w.dt)


# ---------------------------------------------------------------------------------------------
# soldiers


def _run_soldiers(cfg, seconds, record, rng) -> ScenarioResult:
    rk, cp = cfg["rank"], cfg["coupling"]
    model = scenario_model(tuple(cfg["model"]["gaits"]), cfg["model"]["n_periodic"])
    n = rk["soldiers"]
    guide = n // 2
    slot_y = (np.arange(n) - (n - 1) / 2.0) * rk["spacing"]
    start = np.stack([rng.uniform(-rk["scatter"], rk["scatter"], n), slot_y + rng.normal(scale=rk["lateral_scatter"], size=n)], 1)
    start[guide] = [0.0, slot_y[guide]]
    w = World(model, start, np.zeros(n), cfg, styles=[cfg["model"]["gaits"][0]], phase0=rng.uniform(0, TWO_PI, n),
              record_points=record)
    w.avoid_weight = 0.3
    K = np.zeros((n, n))
    K[np.arange(n) != guide, guide] = cp["alpha"]
    # optional Osc1 phase coupling to the guide (alpha); strong phase coupling fights the frequency
    # offsets of the distance coupling (large mismatch + diffusive coupling quenches the oscillator)
    cert = w.cpg.set_coupling(cpl.from_adjacency(K, name="guide"), context=f"{cfg['source']}: coupling") \
        if cp["alpha"] != 0 else None
    followers = np.arange(n) != guide
    x_end = rk["distance"]
    along, lateral = [], []
    for _ in range(_ticks(cfg, seconds)):
        xg = w.pos[guide, 0]
        d = xg - w.pos[:, 0]  # along-track distance of the guide ahead [m]
        w.cpg.set_following(np.where(followers, d, 0.0), np.where(followers, cp["m_freq"], 0.0),
                            max_rel=cp["max_freq_change"])
        w.step_cmd = 1.0 + np.clip(cp["m_step"] * d * followers, -cp["max_step_change"], cp["max_step_change"])
        goal = np.stack([np.minimum(w.pos[:, 0] + rk["ahead"], x_end + 5.0), slot_y], 1)  # 2.3 m ahead, own slot
        w.step(goal)
        along.append(d.copy())
        lateral.append(w.pos[:, 1] - slot_y)
    A, L = np.abs(np.array(along))[:, followers], np.abs(np.array(lateral))[:, followers]
    arr = w.arrays()
    t = arr["t"][1:]
    r = order_parameter(arr["phase"], axis=1)
    m = _base_metrics(w, arr, goal_reached=w.pos[:, 0] >= x_end)
    # formed up: every soldier's error, averaged over one gait cycle (the pelvis swings within a step)
    m_cyc = max(1, int(round(TWO_PI / float(w.cpg.w0_nominal[guide]) / w.dt)))
    kern = np.ones(m_cyc) / m_cyc

    def cyc(X):
        return np.stack([np.convolve(X[:, i], kern, mode="full")[:len(X)] * m_cyc / np.minimum(np.arange(1, len(X) + 1), m_cyc)
                         for i in range(X.shape[1])], 1)

    ok = (cyc(A).max(1) < rk["tolerance"]) & (cyc(L).max(1) < rk["tolerance"])
    m.update({"along_error_initial_m": float(np.sqrt(np.mean(A[0] ** 2))),
              "along_error_final_m": float(np.sqrt(np.mean(A[-1] ** 2))),
              "lateral_error_initial_m": float(np.sqrt(np.mean(L[0] ** 2))),
              "lateral_error_final_m": float(np.sqrt(np.mean(L[-1] ** 2))),
              "formed_up_time_s": settle_time(t, ok),
              "order_parameter_initial": float(r[0]), "order_parameter_final": float(r[-1]),
              "certificate": None if cert is None else {"contracting": cert.contracting, "margin": cert.margin}})
    return ScenarioResult(cfg["name"], cfg["kind"], m, arr["t"], arr.get("points"), w.columns, w.dt)


# ---------------------------------------------------------------------------------------------
# folk dance


def folk_dance_layout(dn: dict):
    """The couples of the folk dance from its ``[dance]`` table: side (n,) (+1 partner A on the left,
    -1 partner B), home lanes (n,) [m], start positions (n, 2) [m] (couples one behind the other),
    zone borders (5,) [m] along x."""
    nc = dn["couples"]
    side = np.tile([1.0, -1.0], nc)
    lane0 = side * dn["partner_gap"] / 2.0
    x0 = -dn["couple_spacing"] * np.repeat(np.arange(nc), 2)
    return side, lane0, np.stack([x0, lane0], 1), np.asarray(dn["zones"], dtype=float)


def _run_folk_dance(cfg, seconds, record, rng) -> ScenarioResult:
    dn, mu, sp, hu, rs = cfg["dance"], cfg["music"], cfg["separate"], cfg["hurry"], cfg["resync"]
    gaits = tuple(cfg["model"]["gaits"])
    model = scenario_model(gaits, cfg["model"]["n_periodic"])
    style0 = gaits[0]
    if sp["style"] not in model.styles:
        raise ScenarioError(f"{cfg['source']}: key 'separate.style' = {sp['style']!r} is not a style of the model "
                            f"(model.gaits: {', '.join(gaits)})")
    nc = dn["couples"]
    n = 2 * nc
    side, lane0, start, z = folk_dance_layout(dn)
    w = World(model, start, np.zeros(n), cfg, styles=list(dict.fromkeys([style0, sp["style"]])),
              phase0=rng.uniform(-dn["phase_spread"], dn["phase_spread"], n), record_points=record)
    w.avoid_weight = 0.3
    w0 = float(w.cpg.w0[0])
    w_music = mu["tempo"] * w0
    music = lambda t: w_music * t  # noqa: E731  music beat phase [rad]
    w.cpg.set_coupling(cpl.all_to_all(n, mu["group_k"]) if mu["group_k"] != 0 else None, check=False)
    w.cpg.set_drive(music, 0.0)
    # the certificate of the corridor: music as a leader (gain alpha) feeding an all-to-all group
    from .contraction import check as _check

    cert = _check(cpl.leader_group(n, mu["group_k"], mu["gain"]), f"{cfg['source']}: corridor coupling",
                  jacobian_bound=w.cpg.osc1_jacobian_bound().value)
    rec = {"zone": [], "speed": [], "err": [], "eta": []}
    entered4 = np.full(n, np.inf)
    x_final = z[4] + 1.0 + dn["couple_spacing"] * (nc - 1 - np.repeat(np.arange(nc), 2))  # couples keep their order
    for _ in range(_ticks(cfg, seconds)):
        x = w.pos[:, 0]
        zone = np.clip(np.searchsorted(z, x, side="right") - 1, 0, 3)  # 0..3 (before / after clamp)
        # music zones (corridor, re-sync): the eigenfrequency follows the music tempo, corrected by
        # the phase error (ahead: slower, behind: faster), and the diffusive drive of Osc1 engages
        # once the error is within the capture range (a large-error diffusive pull drags the weakly
        # self-restoring Van der Pol state through its origin: the gait fades and the line jams)
        err = nav.wrap(w.cpg.phase - music(w.t))
        in_music = (zone == 0) | (zone == 3)
        w.cpg.drive_gain[:] = np.where(in_music & (np.abs(err) < mu["capture"]), mu["gain"], 0.0)
        corr = mu["tempo"] * np.clip(1.0 - mu["freq_gain"] * err / np.pi, 0.8, 1.2)
        w.speed_cmd = np.where(zone == 2, hu["speed"], np.where(zone == 3, rs["speed"] * corr, np.where(zone == 0, corr, 1.0)))
        eta = np.where(zone == 1, np.clip((x - z[1]) / 2.0, 0.0, 1.0), np.where(zone == 2, np.clip(1.0 - (x - z[2]) / 2.0, 0, 1), 0.0))
        if sp["style"] != style0:
            w.cpg.morph(eta, sp["style"], style0)
        entered4 = np.where((zone == 3) & ~np.isfinite(entered4), w.t, entered4)
        xa = x + dn["ahead"]
        sep = sp["offset"] + sp["amplitude"] * np.sin(TWO_PI * (xa - z[1]) / sp["wavelength"])
        ramp = np.clip((xa - z[1]) / 3.0, 0, 1) * np.clip((z[2] - xa) / 5.0, 0, 1)  # out and back in, gently
        lane = lane0 + side * ramp * sep
        goal = np.stack([np.minimum(xa, x_final), lane], 1)
        goal[:, 1] = np.where(xa >= z[4], lane0, goal[:, 1])
        w.step(goal)
        rec["zone"].append(zone)
        rec["speed"].append(np.hypot(*w.vel.T))
        rec["err"].append(nav.wrap(w.cpg.phase - music(w.t)))
        rec["eta"].append(eta)
    arr = w.arrays()
    t = arr["t"][1:]
    Z, S, E = np.array(rec["zone"]), np.array(rec["speed"]), np.array(rec["err"])
    pos = arr["pos"][1:]
    m = _base_metrics(w, arr)

    def zone_mean(val, k):
        sel = Z == k
        return float(val[sel].mean()) if sel.any() else None

    # corridor: order parameter of the dancers in zone 0, over its second half
    inz = Z == 0
    cnt = inz.sum(1)
    half = (t > 0.5 * t[inz.any(1)].max()) if inz.any() else np.zeros_like(t, bool)
    use = half & (cnt >= 2)
    ph = np.exp(1j * arr["phase"][1:])
    r_group = np.abs((ph * inz).sum(1)) / np.maximum(cnt, 1)
    r_music = (np.cos(E) * inz).sum(1) / np.maximum(cnt, 1)  # mean cos of the phase error to the beat
    partner_sep = np.abs(pos[:, 0::2, 1] - pos[:, 1::2, 1])  # (T, couples)
    in2 = (Z[:, 0::2] == 1) & (Z[:, 1::2] == 1)
    corr = np.abs(E[-1]) < np.pi / 2
    resync = []
    for i in range(n):  # per character, after the run (metrics only)
        sel = t >= entered4[i]
        if sel.any():
            resync.append(settle_time(t[sel], np.abs(E[sel, i]) < rs["tolerance"]))
    rt = [v - e for v, e in zip(resync, entered4[np.isfinite(entered4)]) if v is not None]
    m.update({
        "corridor_order_parameter": float(r_group[use].mean()) if use.any() else None,
        "corridor_music_locking": float(r_music[use].mean()) if use.any() else None,
        "corridor_order_parameter_initial": float(order_parameter(arr["phase"][0])),
        "corridor_certificate": {"contracting": cert.contracting, "margin": cert.margin},
        "separation_partner_gap_m": float(partner_sep[in2].mean()) if in2.any() else None,
        "separation_partner_gap_max_m": float(partner_sep[in2].max()) if in2.any() else None,
        "separation_style_weight_max": float(np.array(rec["eta"]).max()),
        "speed_corridor_mps": zone_mean(S, 0), "speed_hurry_mps": zone_mean(S, 2),
        "speed_resync_mps": zone_mean(S, 3),
        "reached_resync_zone": int(np.isfinite(entered4).sum()),
        "resync_correct_leg_fraction": float(corr[np.isfinite(entered4)].mean()) if np.isfinite(entered4).any() else None,
        "resync_time_s": {"median": float(np.median(rt)), "max": float(np.max(rt)), "synced": len(rt)} if rt else None,
    })
    if m["speed_corridor_mps"] and m["speed_hurry_mps"]:
        m["hurry_speed_ratio"] = m["speed_hurry_mps"] / m["speed_corridor_mps"]
    return ScenarioResult(cfg["name"], cfg["kind"], m, arr["t"], arr.get("points"), w.columns, w.dt)


# ---------------------------------------------------------------------------------------------
# 3-source vs PCA-driven character


def _convergence(cfg, model, phases, ticks, record):
    """Leader (character 0) and follower (1) of one model; the follower's oscillators start at the
    given independent phases (uncoordinated, (J_p,) [rad]), the leader's on one phase. Osc1 of the
    follower is coupled to the leader's with gain alpha. Returns (times (T,), max phase error of any
    follower oscillator to the leader's Osc1 (T,), pose RMS difference (T,) [rad], certificate,
    skeletons (T, 2, P, 3) or None)."""
    cpg = SynergyCPG(model, None, 2, cfg["dt"], styles=[cfg["model"]["gaits"][0]], coupling_k=cfg["model"]["intra_k"])
    mp = cpg.maps
    ph = np.asarray(phases, dtype=float)[:cpg.Jp]
    cpg.state[1, :cpg.Jp, 0] = mp.amp_y * np.cos(ph)
    cpg.state[1, :cpg.Jp, 1] = -(mp.amp_v * cpg.w0[1] / mp.w0_ref) * np.sin(ph)
    cert = cpg.set_coupling(np.array([[0.0, 0.0], [cfg["coupling"]["alpha"], 0.0]]),
                            context=f"{cfg['source']}: {cpg.Jp}-oscillator follower")
    kc = KinematicCharacters(2, np.array([[0.0, 1.0], [0.0, -1.0]])) if record else None
    err, pose, pts = np.empty(ticks), np.empty(ticks), []
    for k in range(ticks):
        cpg.step()
        p = cpg.oscillator_phases
        err[k] = np.abs(nav.wrap(p[1] - p[0, 0])).max()
        pose[k] = np.sqrt(np.mean((cpg.angles[1] - cpg.angles[0]) ** 2))
        if record:
            pts.append(kc.update(cpg.angles).astype(np.float32))
    t = (np.arange(ticks) + 1) * cfg["dt"]
    return t, err, pose, cert, (np.array(pts) if record else None)


def _run_pca_vs_sources(cfg, seconds, record, rng) -> ScenarioResult:
    md, cp = cfg["models"], cfg["coupling"]
    gaits = tuple(cfg["model"]["gaits"])
    ticks = _ticks(cfg, seconds)
    J = max(md["sources"], md["pca_components"])
    trials = rng.uniform(0, TWO_PI, (md["trials"], J))  # the same initial phases for both models
    out, pts = {}, []
    for label, nj in (("three_source", md["sources"]), ("pca", md["pca_components"])):
        model = scenario_model(gaits, nj)
        times, final, cert = [], [], None
        for k, ph in enumerate(trials):
            t, err, pose, cert, p = _convergence(cfg, model, ph, ticks, record and k == 0)
            times.append(settle_time(t, err < cp["tolerance"]))
            final.append(float(err[-1]))
            if p is not None:
                pts.append(p)
        ok = [v for v in times if v is not None]
        out[label] = {"oscillators": nj, "convergence_time_s": float(np.mean(ok)) if len(ok) == len(times) else None,
                      "convergence_time_s_trials": times, "converged_trials": len(ok),
                      "phase_error_final_rad_max": float(max(final)),
                      "certificate": {"contracting": cert.contracting, "margin": cert.margin}}
    m = {"characters": 4, "trials": md["trials"], "tolerance_rad": cp["tolerance"], **out,
         "duration_s": float(ticks * cfg["dt"])}
    ts, tp = out["three_source"]["convergence_time_s"], out["pca"]["convergence_time_s"]
    m["faster"] = None if ts is None or tp is None else ("three_source" if ts < tp else "pca")
    points = None
    if record:
        b = pts[1].copy()
        b[..., 0] += 3.0
        points = np.concatenate([pts[0], b], axis=1)
    return ScenarioResult(cfg["name"], cfg["kind"], m, (np.arange(ticks) + 1) * cfg["dt"], points, np.zeros((0, 2)),
                          cfg["dt"])


_RUNNERS = {"lockstep": _run_lockstep, "emotion_groups": _run_emotion_groups, "soldiers": _run_soldiers,
            "folk_dance": _run_folk_dance, "pca_vs_sources": _run_pca_vs_sources}


def run_scenario(scenario, seconds: float | None = None, record: bool = False,
                 rng: np.random.Generator | None = None) -> ScenarioResult:
    """Run a scenario (name, path or validated config dict) headless in kinematic mode.

    seconds: override the file's duration; record: keep the world skeletons (T, n, P, 3) for
    rendering; rng: randomness (default: ``np.random.default_rng(seed)`` of the file)."""
    cfg = scenario if isinstance(scenario, dict) else load_scenario(scenario)
    rng = np.random.default_rng(cfg["seed"]) if rng is None else rng
    res = _RUNNERS[cfg["kind"]](cfg, seconds, record, rng)
    res.metrics["scenario"] = cfg["name"]
    res.metrics["kind"] = cfg["kind"]
    return res


# ---------------------------------------------------------------------------------------------
# rendering (optional: --video / --viewer of ``synergait crowd``)

#: Bones of the capsule skeleton, as pairs of :data:`kinematic.POINTS` names.
BONES = (("pelvis", "chest"), ("chest", "neck"), ("neck", "head"),
         ("pelvis", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"),
         ("right_ankle", "right_toe"), ("right_heel", "right_toe"),
         ("pelvis", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
         ("left_ankle", "left_toe"), ("left_heel", "left_toe"),
         ("chest", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_hand"),
         ("chest", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"))


class RenderError(ControllerError, RuntimeError):
    """Rendering is not possible here (no GL context, no ffmpeg); the message says what is missing."""


def _scene_model(columns: np.ndarray, column_radius: float = 0.3):
    """A MuJoCo model built with MjSpec: floor, light and the static columns (no characters: their
    capsule skeletons are drawn as scene geoms each frame, so no physics is stepped)."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = 1920
    spec.visual.global_.offheight = 1080
    wb = spec.worldbody
    floor = wb.add_geom()
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [200.0, 200.0, 0.1]
    floor.rgba = [0.55, 0.6, 0.55, 1.0]
    light = wb.add_light()
    light.pos = [0.0, 0.0, 30.0]
    light.dir = [0.0, 0.3, -1.0]
    if hasattr(mujoco, "mjtLightType"):  # MuJoCo >= 3.3: light type enum
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    else:
        light.directional = True
    for k, (x, y) in enumerate(np.asarray(columns).reshape(-1, 2)):
        g = wb.add_geom()
        g.name = f"column{k}"
        g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        g.size = [column_radius, 1.5, 0.0]
        g.pos = [float(x), float(y), 1.5]
        g.rgba = [0.8, 0.75, 0.65, 1.0]
    return spec.compile()


def render_frames(result: ScenarioResult, fps: int = 30, width: int = 640, height: int = 360):
    """Yield RGB frames (height, width, 3) uint8 of a recorded run (``run_scenario(record=True)``):
    capsule skeletons of every character over the floor, camera following the crowd's centre.
    Uses MUJOCO_GL (osmesa by default when unset: headless)."""
    import os

    os.environ.setdefault("MUJOCO_GL", "osmesa")
    import mujoco

    if result.points is None:
        raise RenderError("the run has no recorded skeletons: run_scenario(..., record=True)")
    from .kinematic import POINTS

    pts = result.points  # (T, n, P, 3)
    ia = np.array([POINTS.index(a) for a, _ in BONES])
    ib = np.array([POINTS.index(b) for _, b in BONES])
    model = _scene_model(result.columns)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = pts.shape[1]
    nbones = len(BONES) + 1
    try:
        renderer = mujoco.Renderer(model, height=height, width=width, max_geom=model.ngeom + n * nbones + 16)
    except Exception as exc:  # no GL context
        raise RenderError(f"no offscreen GL context for MuJoCo (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}; "
                          f"install libosmesa6 (apt-get install -y libosmesa6) or set MUJOCO_GL=egl") from None
    hue = np.arange(n) / max(n, 1)
    rgba = np.stack([0.5 + 0.4 * np.cos(TWO_PI * hue), 0.5 + 0.4 * np.cos(TWO_PI * (hue - 1 / 3)),
                     0.5 + 0.4 * np.cos(TWO_PI * (hue - 2 / 3)), np.ones(n)], 1).astype(np.float32)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.elevation = -30.0
    cam.azimuth = 120.0
    step = max(1, int(round(1.0 / (fps * result.dt))))
    centre = None
    try:
        for k in range(0, len(pts), step):
            p = pts[k].astype(float)  # (n, P, 3)
            c = p[:, 0].mean(0)
            centre = c if centre is None else 0.9 * centre + 0.1 * c
            spread = float(np.max(np.linalg.norm(p[:, 0, :2] - c[:2], axis=1))) if n > 1 else 1.0
            cam.lookat[:] = [centre[0], centre[1], 0.8]
            cam.distance = max(4.0, 1.6 * spread + 3.0)
            renderer.update_scene(data, camera=cam)
            scn = renderer.scene
            for i in range(n):
                for a, b in zip(p[i, ia], p[i, ib]):
                    if scn.ngeom >= scn.maxgeom:
                        break
                    g = scn.geoms[scn.ngeom]
                    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9), rgba[i])
                    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.045, a, b)
                    scn.ngeom += 1
                if scn.ngeom < scn.maxgeom:
                    g = scn.geoms[scn.ngeom]
                    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.1, 0.0, 0.0]), p[i, 3],
                                        np.eye(3).ravel(), rgba[i])
                    scn.ngeom += 1
            yield renderer.render()
    finally:
        renderer.close()


def render_video(result: ScenarioResult, path, fps: int = 30, width: int = 640, height: int = 360) -> dict:
    """Write a recorded run to an MP4 file (imageio-ffmpeg, tqdm progress bar). Returns
    {"path", "frames", "fps", "width", "height"}."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RenderError("--video needs imageio-ffmpeg (pip install 'synergait[video]')") from None
    from tqdm import tqdm

    width, height = int(width) // 16 * 16, int(height) // 16 * 16  # macroblock-aligned sizes
    step = max(1, int(round(1.0 / (fps * result.dt))))
    total = (len(result.points) + step - 1) // step if result.points is not None else 0
    writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, quality=7, macro_block_size=16)
    writer.send(None)
    frames = 0
    try:
        for frame in tqdm(render_frames(result, fps, width, height), total=total, desc=f"video {Path(path).name}",
                          unit="frame"):
            writer.send(np.ascontiguousarray(frame))
            frames += 1
    finally:
        writer.close()
    return {"path": str(path), "frames": frames, "fps": fps, "width": width, "height": height}


def show_viewer(result: ScenarioResult) -> None:
    """Replay a recorded run in the interactive MuJoCo viewer (needs a display)."""
    import time

    import mujoco
    import mujoco.viewer

    from .kinematic import POINTS

    pts = result.points
    ia = np.array([POINTS.index(a) for a, _ in BONES])
    ib = np.array([POINTS.index(b) for _, b in BONES])
    model = _scene_model(result.columns)
    data = mujoco.MjData(model)
    with mujoco.viewer.launch_passive(model, data) as v:
        for k in range(len(pts)):
            if not v.is_running():
                break
            scn = v.user_scn
            scn.ngeom = 0
            for i in range(pts.shape[1]):
                for a, b in zip(pts[k, i, ia].astype(float), pts[k, i, ib].astype(float)):
                    if scn.ngeom >= scn.maxgeom:
                        break
                    g = scn.geoms[scn.ngeom]
                    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9),
                                        np.array([0.3, 0.5, 0.8, 1.0], np.float32))
                    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.045, a, b)
                    scn.ngeom += 1
            v.sync()
            time.sleep(result.dt)
