"""Many-character scenarios from config files (SEED-DIGEST sec. 8; thesis ch. 5.2.2, 6), each
written once and run on either backend (:mod:`.backend`): the kinematic :class:`World`
(SynergyCPG on the shipped anechoic model, stance-foot propagation, heading dynamics eq. 5.7-5.11,
steering by style morph eq. 5.12) or the physics crowd (:mod:`synergait.controllers.crowd_physics`,
``synergait crowd NAME --physics``).

Modules: :mod:`.config` (TOML schema, validation, one frozen dataclass per kind), :mod:`.models`
(the shipped or a learned anechoic model; the PCA model of pca_vs_sources), :mod:`.metrics`,
:mod:`.world` (kinematic backend; videos and the viewer of its runs: :mod:`synergait.render`), and one
module per kind: :mod:`.lockstep`, :mod:`.emotion_groups`, :mod:`.soldiers`, :mod:`.folk_dance`,
:mod:`.pca_vs_sources`, :mod:`.following` (father and son, fig. 5.8), :mod:`.arm_raise` (fig. 5.6) and
:mod:`.sync_topologies` (ch. 6.1 on animated characters; both kinematic only, :data:`KINEMATIC_KINDS`). A new kind: a module with ``run(cfg, make, rng, seconds) -> (metrics,
trace)``, its schema section in :data:`SCHEMA`, an entry in :data:`KINDS`, a TOML file.

:func:`run_scenario` runs a scenario kinematically and returns a :class:`ScenarioResult` whose
metrics are computed from the run itself; every result reports ``"model": {"method", "sources",
"file"}``.
"""

from __future__ import annotations

import numpy as np

from . import arm_raise, emotion_groups, folk_dance, following, lockstep, pca_vs_sources, soldiers, sync_topologies
from .backend import Backend, ScenarioResult, base_metrics, ticks
from .config import (CONFIG_CLASSES, SCENARIO_DIR, SCHEMA, ScenarioError, list_scenarios, load_scenario,
                     parse_scenario, scenario_path, validate)
from .metrics import collision_count, cycle_mean, order_parameter, settle_time
from .models import learned_model, model_file, model_info, pca_model, scenario_model
from .world import World, turn_yaw_rates

emotion_groups_layout = emotion_groups.layout
folk_dance_layout = folk_dance.layout
grid_behind = lockstep.grid_behind

#: kind -> the module whose ``run(cfg, make, rng, seconds)`` runs it on a backend
KINDS = {"lockstep": lockstep, "emotion_groups": emotion_groups, "soldiers": soldiers, "folk_dance": folk_dance,
         "following": following}
#: kinds that run on the kinematic backend only (they drive the CPG itself: one-shot, block coupling)
KINEMATIC_KINDS = {"arm_raise": arm_raise, "sync_topologies": sync_topologies}

__all__ = ["Backend", "CONFIG_CLASSES", "KINDS", "KINEMATIC_KINDS", "SCENARIO_DIR", "SCHEMA", "ScenarioError",
           "ScenarioResult", "World", "base_metrics", "collision_count", "cycle_mean", "emotion_groups_layout",
           "folk_dance_layout", "grid_behind", "learned_model", "list_scenarios", "load_scenario", "model_file",
           "model_info", "order_parameter", "parse_scenario", "pca_model",
           "run_scenario", "scenario_model", "scenario_path", "settle_time", "ticks",
           "turn_yaw_rates", "validate"]


def kinematic_backend(cfg, record: bool = False):
    """The factory ``make(start, yaw, phase0, styles, columns=None, column_radius=0.3, media=True,
    label="")`` of kinematic worlds on the scenario's model."""
    model = scenario_model(cfg)

    def make(start, yaw, phase0, styles, columns=None, column_radius=0.3, media=True, label=""):
        return World(model, start, yaw, cfg, styles=styles, phase0=phase0, columns=columns,
                     column_radius=column_radius, record_points=record and media)

    return make, model


def run_scenario(scenario, seconds: float | None = None, record: bool = False,
                 rng: np.random.Generator | None = None) -> ScenarioResult:
    """Run a scenario (name, path or validated config) headless in kinematic mode.

    seconds: override the file's duration; record: keep the world skeletons (T, n, P, 3) for
    rendering; rng: randomness (default: ``np.random.default_rng(seed)`` of the file)."""
    cfg = load_scenario(scenario) if isinstance(scenario, (str, bytes)) or hasattr(scenario, "__fspath__") else scenario
    rng = np.random.default_rng(cfg.seed) if rng is None else rng
    if cfg.kind == "pca_vs_sources":
        m, points, times = pca_vs_sources.run(cfg, rng, seconds, record)
        m.update({"scenario": cfg.name, "kind": cfg.kind, "mode": "kinematic",
                  "model": m["three_source"]["model"]})
        return ScenarioResult(cfg.name, cfg.kind, m, times, points, np.zeros((0, 2)), cfg.dt, {})
    make, model = kinematic_backend(cfg, record)
    m, trace = {**KINDS, **KINEMATIC_KINDS}[cfg.kind].run(cfg, make, rng, seconds)
    be = trace["backend"]
    m.update({"scenario": cfg.name, "kind": cfg.kind, "model": model_info(model, model_file(cfg))})
    if be.morph_steering:
        m["steering"] = {"mode": "morph", "turn_styles": list(cfg.nav.turn_styles),
                         "turn_yaw_rates_rad_s": list(be.turn_rates), "balanced": cfg.nav.balanced,
                         "beta": float(be.beta),
                         "turn_rate_max_rad_s": float(np.abs(trace["turn_rate"]).max()) if "turn_rate" in trace else 0.0}
    return ScenarioResult(cfg.name, cfg.kind, m, trace["t"], trace.get("points"), be.columns, be.dt, trace)
