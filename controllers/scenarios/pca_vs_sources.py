"""An anechoic 3-source character against a PCA-driven one (thesis ch. 6.2): a character driven
by the anechoic model (``models.sources`` periodic sources: the scenario's model when it has that
many, else one learned from ``model.gaits`` with the anechoic method) and one driven by the PCA
model of the same gaits with one oscillator per component (``models.pca_components``, 7), each
starting with uncoordinated oscillators (the same random phases for both) and coupled to its own
leader through Osc1 (gain alpha). Metrics: convergence times (every follower oscillator within
``tolerance`` of the leader's Osc1), which synchronises faster, both models. Kinematic only."""

from __future__ import annotations

import numpy as np

from synergait.angles import TWO_PI
from synergait.angles import wrap

from ..cpg import SynergyCPG
from ..kinematic import KinematicCharacters
from .backend import ticks
from .metrics import settle_time
from .models import learned_model, model_file, model_info, pca_model, scenario_model

#: the recorded skeletons: leader and follower side by side at y = +-PAIR_Y [m]; the PCA pair
#: PCA_PAIR_X [m] beside the anechoic one (one video shows both)
PAIR_Y = 1.0
PCA_PAIR_X = 3.0


def _convergence(cfg, model, phases, n_ticks, record):
    """Leader (character 0) and follower (1) of one model; the follower's oscillators start at the
    given independent phases (uncoordinated, (J_p,) [rad]), the leader's on one phase. Osc1 of the
    follower is coupled to the leader's with gain alpha. Returns (times (T,), max phase error of any
    follower oscillator to the leader's Osc1 (T,), certificate, skeletons (T, 2, P, 3) or None)."""
    cpg = SynergyCPG(model, None, 2, cfg.dt, styles=[cfg.model.gaits[0]], coupling_k=cfg.model.intra_k)
    mp = cpg.maps
    ph = np.asarray(phases, dtype=float)[:cpg.Jp]
    cpg.state[1, :cpg.Jp, 0] = mp.amp_y * np.cos(ph)
    cpg.state[1, :cpg.Jp, 1] = -(mp.amp_v * cpg.w0[1] / mp.w0_ref) * np.sin(ph)
    cert = cpg.set_coupling(np.array([[0.0, 0.0], [cfg.coupling.alpha, 0.0]]),
                            context=f"{cfg.source}: {cpg.Jp}-oscillator follower")
    kc = KinematicCharacters(2, np.array([[0.0, PAIR_Y], [0.0, -PAIR_Y]])) if record else None
    err, pts = np.empty(n_ticks), []
    for k in range(n_ticks):
        cpg.step()
        p = cpg.oscillator_phases
        err[k] = np.abs(wrap(p[1] - p[0, 0])).max()
        if record:
            pts.append(kc.update(cpg.angles).astype(np.float32))
    t = (np.arange(n_ticks) + 1) * cfg.dt
    return t, err, cert, (np.array(pts) if record else None)


def models(cfg):
    """(label, model, model_info) of the anechoic and the PCA character."""
    md = cfg.models
    gaits = tuple(cfg.model.gaits)
    base = scenario_model(cfg)
    if int(base.source_periodic.sum()) == md.sources:
        ane, ane_file = base, model_file(cfg)
    else:
        ane = learned_model(gaits, md.sources, int(cfg.seed))
        ane_file = f"learned from clips {', '.join(gaits)} ({md.sources} sources, anechoic)"
    pca = pca_model(md.pca_components, gaits)
    return [("three_source", ane, model_info(ane, ane_file)),
            ("pca", pca, model_info(pca, f"PCA of clips {', '.join(gaits)} ({md.pca_components} components, built "
                                         f"in memory by primitive_maps.pca_cpg_model)"))]


def run(cfg, rng, seconds=None, record=False):
    md, cp = cfg.models, cfg.coupling
    n_ticks = ticks(cfg, seconds)
    mods = models(cfg)
    J = max(int(m.source_periodic.sum()) for _, m, _ in mods)
    trials = rng.uniform(0, TWO_PI, (md.trials, J))  # the same initial phases for both models
    out, pts = {}, []
    for label, model, info in mods:
        times, final, cert = [], [], None
        for k, ph in enumerate(trials):
            t, err, cert, p = _convergence(cfg, model, ph, n_ticks, record and k == 0)
            times.append(settle_time(t, err < cp.tolerance))
            final.append(float(err[-1]))
            if p is not None:
                pts.append(p)
        ok = [v for v in times if v is not None]
        out[label] = {"model": info, "oscillators": int(model.source_periodic.sum()),
                      "convergence_time_s": float(np.mean(ok)) if len(ok) == len(times) else None,
                      "convergence_time_s_trials": times, "converged_trials": len(ok),
                      "phase_error_final_rad_max": float(max(final)),
                      "certificate": {"contracting": cert.contracting, "margin": cert.margin}}
    m = {"characters": 2 * len(mods), "trials": md.trials, "tolerance_rad": cp.tolerance, **out, "duration_s": float(n_ticks * cfg.dt)}
    ts, tp = out["three_source"]["convergence_time_s"], out["pca"]["convergence_time_s"]
    m["faster"] = None if ts is None or tp is None else ("three_source" if ts < tp else "pca")
    m["speedup"] = None if ts is None or tp is None else float(tp / ts)
    points = None
    if record:
        b = pts[1].copy()
        b[..., 0] += PCA_PAIR_X
        points = np.concatenate([pts[0], b], axis=1)
    return m, points, (np.arange(n_ticks) + 1) * cfg.dt
