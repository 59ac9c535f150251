"""Lock-step crowd (thesis ch. 6.1; SEED-DIGEST sec. 8): a leader and followers in rows behind it;
Osc1 of every follower is coupled to the leader (gain alpha) and to the other followers (gain k,
graph ``coupling.group``). Metrics: order parameter ``r = |mean_i exp(i phase_i)|`` of the gait
phases over time, sync time, collisions, arrival; optionally the same crowd uncoupled as a
baseline."""

from __future__ import annotations

import warnings

import numpy as np

from synergait.angles import wrap

from .. import coupling as cpl
from ..contraction import ContractionWarning
from .backend import base_metrics
from .metrics import order_parameter, settle_time


def grid_behind(n, per_row, spacing, x0=0.0):
    """n positions (n, 2) [m] in rows of ``per_row`` behind x0, ``spacing`` apart."""
    i = np.arange(n)
    x = x0 - spacing * (i // per_row + 1)
    y = ((i % per_row) - (min(per_row, n) - 1) / 2.0) * spacing
    return np.stack([x, y], axis=-1)


def layout(cfg, rng):
    """start (n, 2) [m], start phases (n,) [rad] (one draw from rng), goals (n, 2) [m]."""
    c = cfg.crowd
    nf = c.followers
    start = np.vstack([[0.0, 0.0], grid_behind(nf, c.per_row, c.spacing)])
    phase0 = np.concatenate([[0.0], rng.uniform(-c.phase_spread, c.phase_spread, nf)])
    return start, phase0, start + [c.distance, 0.0]


def run(cfg, make, rng, seconds=None):
    c, cp = cfg.crowd, cfg.coupling
    nf = c.followers
    start, phase0, goal = layout(cfg, rng)
    n = nf + 1

    def simulate(k, alpha, media):
        be = make(start, np.zeros(n), phase0, [cfg.model.gaits[0]], media=media,
                  label=cfg.name + ("" if media else " (uncoupled baseline)"))
        graph = cpl.leader_group(nf, k, alpha, cp.group)
        with warnings.catch_warnings():
            if k == 0 and alpha == 0:
                warnings.simplefilter("ignore", ContractionWarning)
            cert = be.set_coupling(graph, context=f"{cfg.source}: coupling")
        m = be.run(seconds, lambda b: b.step(goal))
        return be, m, cert

    be, m, cert = simulate(cp.k, cp.alpha, True)
    arr = be.arrays()
    t, P = arr["t"], arr["phase"]
    r = order_parameter(P, axis=1)
    last = t >= t[-1] - cp.final_window_s
    err = np.abs(wrap(P[:, 1:] - P[:, :1]))
    m.update(base_metrics(be, arr, cfg))
    m.update({"order_parameter_initial": float(order_parameter(phase0)),
              "order_parameter_final": float(r[last].mean()),
              "sync_time_s": settle_time(t, r >= cp.sync_threshold),
              "max_phase_error_final_rad": float(err[-1].max()),
              "certificate": {"contracting": cert.contracting, "margin": cert.margin,
                              "coupling_bound": cert.coupling_bound, "osc1_bound": cert.jacobian_bound}})
    if cp.baseline:
        bb, mb, _ = simulate(0.0, 0.0, False)
        rb = order_parameter(bb.arrays()["phase"], axis=1)
        m["order_parameter_final_uncoupled"] = float(rb[last[:len(rb)]].mean())
        if be.mode == "physics":
            m["uncoupled_baseline"] = {"all_standing": mb["all_standing"], "fallen": mb["fallen"],
                                       "realtime_factor": mb["realtime_factor"]}
    return m, {**arr, "backend": be}
