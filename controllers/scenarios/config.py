"""Scenario files: the TOML schema, its validation and one frozen dataclass per scenario kind.

A scenario is a TOML file (``synergait/data/scenarios/<name>.toml`` or a user path) with a ``kind``
and one table per section of that kind. :func:`load_scenario` parses it with :mod:`tomllib`,
checks every key against :data:`SCHEMA` (unknown keys, wrong types and bad values raise
:class:`ScenarioError` naming the file and the key) and returns the kind's frozen dataclass
(``cfg.nav.gain_goal``, ``cfg.crowd.followers`` ...). The control literals of the scenario logic
(ramp lengths, clips, time constants) are keys here with their defaults, not numbers inline.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from synergait.paths import DATA_DIR

from ..errors import ScenarioError
from ..scenario_checks import check_values, read_scenario_file

SCENARIO_DIR = DATA_DIR / "scenarios"


_R = object()  # required
_NUM = (int, float)


def _pos(v):
    return v > 0


def _nonneg(v):
    return v >= 0


def _unit(v):
    return 0 < v < 1


def _strings(v):
    return all(isinstance(s, str) for s in v)


def _pairs(v):
    return all(isinstance(p, list) and len(p) == 2 and all(isinstance(c, _NUM) and not isinstance(c, bool)
                                                           for c in p) for p in v)


#: section -> key -> (type, default or _R, check or None); "" holds the top-level keys.
_COMMON = {
    "": {"name": (str, _R, None), "kind": (str, _R, None), "description": (str, "", None),
         "seconds": (_NUM, 20.0, _pos), "dt": (_NUM, 1.0 / 60.0, _pos), "seed": (int, 0, None)},
    # the model: the shipped anechoic artifact (file = "shipped"), or one learned by the anechoic
    # method from the clips named in ``learn`` with ``sources`` sources (3 periodic + ...)
    "model": {"gaits": (list, ["walk", "walk_forward"], lambda v: len(v) > 0 and _strings(v)),
              "file": (str, "shipped", None), "learn": (list, [], _strings), "sources": (int, 3, _pos),
              "intra_k": (_NUM, 1.0, _nonneg)},
    "nav": {"gain_goal": (_NUM, 1.0, _nonneg), "gain_avoid": (_NUM, 1.0, _nonneg), "gain_pcoll": (_NUM, 5.0, _nonneg),
            "max_turn_rate": (_NUM, 1.2, _pos), "body_radius": (_NUM, 0.25, _pos), "slow_radius": (_NUM, 1.2, _pos),
            "stop_radius": (_NUM, 0.6, _pos), "arrive_radius": (_NUM, 0.5, _pos), "turn_away": (bool, True, None),
            "slow_by": (str, "frequency", lambda v: v in ("frequency", "step")),
            "avoid_weight": (_NUM, 1.0, _nonneg),  # factor on the other characters' repellers
            "min_frequency": (_NUM, 0.6, _unit),  # slow_by frequency: eigenfrequency floor, shorter steps below
            "ahead_cos": (_NUM, 0.5, lambda v: -1 < v < 1),  # cos of the bearing counted as "ahead" (slowing)
            "fade_in_s": (_NUM, 0.5, _pos), "fade_out_s": (_NUM, 0.8, _pos),  # synthesis amplitude at start / arrival
            "velocity_tau_s": (_NUM, 0.5, _pos),  # low pass of the measured velocities (predictive term)
            # steering: "morph" turns by the eq. 5.12 mixture of the turn styles (heading rate = the
            # blend of their measured yaw rates); "direct" sets the walking heading (no turn styles)
            "steering": (str, "morph", lambda v: v in ("morph", "direct")),
            "turn_styles": (list, ["turn_left1", "turn_right1"], lambda v: len(v) == 2 and _strings(v)),
            "balanced": (bool, True, None),  # eq. 5.12 balanced mixture at zero turn rate
            "align_strikes": (bool, True, None)},  # shift each style's pattern so its foot strikes fall on the first's
}

SCHEMA: dict[str, dict[str, dict[str, tuple]]] = {
    "lockstep": {
        "crowd": {"followers": (int, 8, _pos), "per_row": (int, 3, _pos), "spacing": (_NUM, 1.5, _pos),
                  "phase_spread": (_NUM, np.pi, _nonneg), "distance": (_NUM, 25.0, _pos)},
        "coupling": {"group": (str, "all-to-all", lambda v: v in ("all-to-all", "chain", "ring", "star")),
                     "k": (_NUM, 0.5, None), "alpha": (_NUM, 1.0, None), "baseline": (bool, True, None),
                     "sync_threshold": (_NUM, 0.95, _unit), "final_window_s": (_NUM, 2.0, _pos)},
    },
    "emotion_groups": {
        "groups": {"per_group": (int, 6, _pos), "per_row": (int, 3, _pos), "spacing": (_NUM, 1.5, _pos),
                   "gap": (_NUM, 14.0, _pos), "style_a": (str, "walk", None), "style_b": (str, "walk_forward", None),
                   "jitter": (_NUM, 0.05, _nonneg)},
        # contagion: "diffuse" (weights move towards the neighbours' mean) or "swap" (fig. 5.14: each
        # group takes on the other group's style while they cross: the weight moves towards the
        # mean of the *other* group's neighbours)
        "contagion": {"rate": (_NUM, 1.0, _nonneg), "range": (_NUM, 3.0, _pos), "cutoff": (_NUM, 2.0, _pos),
                      "mode": (str, "diffuse", lambda v: v in ("diffuse", "swap"))},
        "columns": {"positions": (list, [], _pairs), "radius": (_NUM, 0.3, _pos)},
    },
    "soldiers": {
        "rank": {"soldiers": (int, 6, lambda v: v >= 2), "spacing": (_NUM, 1.2, _pos), "scatter": (_NUM, 1.5, _nonneg),
                 "lateral_scatter": (_NUM, 0.4, _nonneg), "ahead": (_NUM, 2.3, _pos), "distance": (_NUM, 25.0, _pos),
                 "tolerance": (_NUM, 0.25, _pos), "overshoot": (_NUM, 5.0, _nonneg),
                 "final_window_s": (_NUM, 2.0, _pos)},  # the final order parameter: mean over the last seconds
        "coupling": {"m_freq": (_NUM, 1.0, None), "m_step": (_NUM, 0.15, None), "alpha": (_NUM, 0.0, None),
                     "max_step_change": (_NUM, 0.3, _nonneg), "max_freq_change": (_NUM, 0.3, _nonneg)},
    },
    "folk_dance": {
        "dance": {"couples": (int, 8, _pos), "partner_gap": (_NUM, 1.4, _pos), "couple_spacing": (_NUM, 2.0, _pos),
                  "zones": (list, [-16.0, 8.0, 22.0, 34.0, 48.0], lambda v: len(v) == 5 and all(
                      isinstance(x, _NUM) for x in v) and all(a < b for a, b in zip(v, v[1:]))),
                  "phase_spread": (_NUM, 1.5, _nonneg), "ahead": (_NUM, 2.3, _pos),
                  "final_gap_m": (_NUM, 1.0, _nonneg),  # the first couple stops this far past the last border
                  # "line": the zones along one line, the couples stop past the last; "return": at the
                  # last border they turn outwards and walk back to the entrance on lanes +-return_lane_m
                  "route": (str, "line", lambda v: v in ("line", "return")), "return_lane_m": (_NUM, 3.0, _pos)},
        # partners: Osc1 coupling between partners (k) and waiting (the partner ahead slows down:
        # pace 1 - clip(wait d, 0, wait_max), d its along-track lead [m]; hurry zone and return)
        "couple": {"k": (_NUM, 0.0, _nonneg), "wait": (_NUM, 0.0, _nonneg), "wait_max": (_NUM, 0.3, _nonneg)},
        "music": {"gain": (_NUM, 1.5, _nonneg), "group_k": (_NUM, 0.0, None), "tempo": (_NUM, 1.0, _pos),
                  "freq_gain": (_NUM, 0.3, _nonneg), "freq_clip": (_NUM, 0.2, _nonneg),
                  "capture": (_NUM, np.pi / 3, _pos)},
        "separate": {"offset": (_NUM, 2.5, _pos), "amplitude": (_NUM, 1.0, _nonneg), "wavelength": (_NUM, 7.0, _pos),
                     "style": (str, "walk_forward", None), "style_ramp_s": (_NUM, 2.0, _pos),
                     "ramp_in_m": (_NUM, 3.0, _pos), "ramp_out_m": (_NUM, 5.0, _pos)},
        "hurry": {"speed": (_NUM, 1.3, _pos)},
        "resync": {"speed": (_NUM, 1.0, _pos), "tolerance": (_NUM, 0.3, _pos)},
    },
    "following": {
        "pair": {"start_gap": (_NUM, 1.5, _pos), "lateral": (_NUM, 1.0, _nonneg), "distance": (_NUM, 80.0, _pos),
                 "father_pace": (_NUM, 1.0, _pos)},
        "follow": {"law": (str, "sigmoid", lambda v: v in ("sigmoid", "linear")), "slow": (_NUM, 0.8, _pos),
                   "fast": (_NUM, 1.25, _pos), "gamma": (_NUM, 2.0, None), "d0": (_NUM, 3.0, None),
                   "m": (_NUM, 1.0, None), "max_rel": (_NUM, 0.3, _nonneg), "tolerance": (_NUM, 0.2, _pos)},
    },
    # thesis fig. 5.6: the arm raised at different gait phases (one-shot weights learned mid-transition, eq. 5.4)
    "arm_raise": {
        "avatars": {"trigger_phases": (list, [0.0, 3.14159], lambda v: len(v) > 0 and all(
                        isinstance(x, _NUM) and not isinstance(x, bool) and 0 <= x < 2 * np.pi for x in v)),
                    "start_phase": (_NUM, 0.0, None), "spacing": (_NUM, 2.0, lambda v: v >= 1.5), "twins": (bool, True, None),
                    "distance": (_NUM, 30.0, _pos)},
        "one_shot": {"style": (str, "punch", None),
                     "weights": (str, "mid_transition", lambda v: v in ("mid_transition", "full_clip")),
                     "half_width": (int, 8, _pos), "start_s": (_NUM, 2.0, _nonneg), "hold_s": (_NUM, 3.0, _pos),
                     "ramp_s": (_NUM, 0.3, _pos)},
    },
    # thesis ch. 6.1: coupled-oscillator topologies on animated characters, sync time vs contraction
    "sync_topologies": {
        "crowd": {"per_group": (int, 6, lambda v: v >= 3), "spacing": (_NUM, 1.5, _pos), "row_gap": (_NUM, 3.0, _pos),
                  "phase_spread": (_NUM, np.pi, _nonneg), "distance": (_NUM, 60.0, _pos)},
        "coupling": {"graphs": (list, ["all-to-all", "chain", "ring", "star", "leader"], lambda v: len(v) > 0 and all(
                         g in ("all-to-all", "chain", "ring", "star", "leader") for g in v) and len(set(v)) == len(v)),
                     "k_factor": (_NUM, 2.5, lambda v: v > 1), "k": (_NUM, 0.0, _nonneg), "alpha": (_NUM, 1.0, _nonneg),
                     "leader_share": (_NUM, 0.5, _unit), "dispersion_tol": (_NUM, 0.05, _unit),
                     "fit_low": (_NUM, 1e-4, _unit), "osc1_only_baseline": (bool, True, None)},
    },
    "pca_vs_sources": {
        "models": {"sources": (int, 3, _pos), "pca_components": (int, 7, _pos), "trials": (int, 5, _pos)},
        "coupling": {"alpha": (_NUM, 1.0, None), "tolerance": (_NUM, 0.1, _pos)},
    },
}

_TOP = tuple(_COMMON[""]) + ("source",)


def _typename(t) -> str:
    if t is _NUM:
        return "a number"
    return {str: "a string", int: "an integer", bool: "true or false", list: "a list"}.get(t, str(t))


class _Config:
    """Methods shared by the scenario dataclasses."""

    def changed(self, **changes):
        """A copy with dotted keys replaced (``cfg.changed(**{"crowd.followers": 4, "seconds": 3})``),
        validated again (ScenarioError names the key)."""
        raw = _listify(self.as_dict())
        for key, value in changes.items():
            section, _, k = key.rpartition(".")
            (raw.setdefault(section, {}) if section else raw)[k] = value
        where = raw.pop("source")
        return validate(raw, where)

    def as_dict(self) -> dict:
        """The validated keys as nested dicts (TOML layout; plus ``source``)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v
        return out


def _listify(v):
    if isinstance(v, dict):
        return {k: _listify(x) for k, x in v.items()}
    if isinstance(v, tuple):
        return [_listify(x) for x in v]
    return v


def _camel(s: str) -> str:
    return "".join(p.capitalize() for p in s.split("_"))


def _make_classes() -> dict[str, type]:
    classes = {}
    for kind, sections in SCHEMA.items():
        schema = {**_COMMON, **sections}
        fields: list[tuple[str, Any]] = [(k, Any) for k in _TOP]
        sec_cls = {}
        for section, keys in schema.items():
            if section == "":
                continue
            sec_cls[section] = dataclasses.make_dataclass(f"{_camel(kind)}{_camel(section)}", [(k, Any) for k in keys],
                                                          frozen=True)
            fields.append((section, sec_cls[section]))
        cls = dataclasses.make_dataclass(f"{_camel(kind)}Scenario", fields, bases=(_Config,), frozen=True,
                                         namespace={"__doc__": f"A validated ``{kind}`` scenario file."})
        cls.sections = sec_cls
        classes[kind] = cls
    return classes


#: kind -> its frozen dataclass (built from :data:`SCHEMA`).
CONFIG_CLASSES = _make_classes()


def validate(raw: dict, where: str):
    """Check a parsed scenario table against :data:`SCHEMA`; returns the kind's frozen dataclass
    with defaults filled in. ScenarioError names ``where`` and the key."""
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
                                f"(known: {', '.join(sorted(set(schema['']) | set(schema) - {''}))})")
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
                dest[key] = tuple(default) if isinstance(default, list) else default
                continue
            v = table[key]
            ok = isinstance(v, typ) and not (typ in (_NUM, int) and isinstance(v, bool))
            if not ok:
                raise ScenarioError(f"{where}: key {full!r} must be {_typename(typ)}, got {type(v).__name__} {v!r}")
            if check is not None and not check(v):
                raise ScenarioError(f"{where}: key {full!r} has an invalid value {v!r}")
            dest[key] = float(v) if typ is _NUM else (tuple(tuple(x) if isinstance(x, list) else x for x in v)
                                                       if isinstance(v, (list, tuple)) else v)
    check_values(out, where)
    cls = CONFIG_CLASSES[kind]
    secs = {s: cls.sections[s](**out.pop(s)) for s in cls.sections}
    return cls(source=where, **out, **secs)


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


def load_scenario(name_or_path: str | Path):
    """Parse (tomllib) and validate a scenario file; returns its frozen dataclass."""
    path = scenario_path(name_or_path)
    return validate(read_scenario_file(path), str(path))


def parse_scenario(text: str, where: str = "<string>"):
    """Validate scenario TOML given as text (tests, user code)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from None
    return validate(raw, where)
