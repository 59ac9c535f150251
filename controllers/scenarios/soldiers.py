"""Soldiers forming up (thesis eq. 2.36, ch. 6): a scattered rank forms up on its guide while
marching. Distance-frequency coupling ``w = w0 + m_freq d`` (eq. 2.36, the offset clipped to
``max_freq_change`` w0) and distance-to-step-size coupling ``1 + m_step d`` on the along-track
distance d of the guide ahead; each soldier steers to a goal ``ahead`` metres in front of its own
slot. Metrics: along-track / lateral errors, form-up time (every follower within ``tolerance`` of
its slot, averaged over one gait cycle, to the end), order parameter, collisions, arrival."""

from __future__ import annotations

import numpy as np

from synergait.angles import TWO_PI

from .. import coupling as cpl
from .backend import base_metrics
from .metrics import cycle_mean, order_parameter, settle_time



def layout(rk, rng):
    """start (n, 2) [m] (one uniform draw along, one normal draw across), slot lateral positions
    (n,) [m], the guide's index."""
    n = rk.soldiers
    guide = n // 2
    slot_y = (np.arange(n) - (n - 1) / 2.0) * rk.spacing
    start = np.stack([rng.uniform(-rk.scatter, rk.scatter, n), slot_y + rng.normal(scale=rk.lateral_scatter, size=n)], 1)
    start[guide] = [0.0, slot_y[guide]]
    return start, slot_y, guide


def run(cfg, make, rng, seconds=None):
    rk, cp = cfg.rank, cfg.coupling
    start, slot_y, guide = layout(rk, rng)
    n = rk.soldiers
    phase0 = rng.uniform(0, TWO_PI, n)
    be = make(start, np.zeros(n), phase0, [cfg.model.gaits[0]])
    followers = np.arange(n) != guide
    cert = None
    if cp.alpha != 0:  # optional Osc1 phase coupling to the guide
        K = np.zeros((n, n))
        K[followers, guide] = cp.alpha
        cert = be.set_coupling(cpl.from_adjacency(K, name="guide"), context=f"{cfg.source}: coupling")
    x_end = rk.distance
    rec = {"along": [], "lateral": [], "step": []}

    def tick(b):
        pos = b.positions()
        d = pos[guide, 0] - pos[:, 0]  # along-track distance of the guide ahead [m]
        b.set_following(np.where(followers, d, 0.0), np.where(followers, cp.m_freq, 0.0), cp.max_freq_change)
        step = 1.0 + np.clip(cp.m_step * d * followers, -cp.max_step_change, cp.max_step_change)
        b.set_step(step)
        gx = pos[:, 0] + rk.ahead
        if b.can_stop:  # the rank halts past rank.distance (physics walkers march on)
            gx = np.minimum(gx, x_end + rk.overshoot)
        b.step(np.stack([gx, slot_y], 1))
        rec["along"].append(d.copy())
        rec["lateral"].append(pos[:, 1] - slot_y)
        rec["step"].append(step)

    m = be.run(seconds, tick)
    arr = be.arrays()
    t = arr["t"]
    A, L = np.abs(np.array(rec["along"]))[:, followers], np.abs(np.array(rec["lateral"]))[:, followers]
    m.update(base_metrics(be, arr, cfg, reached=be.positions()[:, 0] >= x_end))
    m_cyc = int(round(TWO_PI / be.gait_frequency() / be.dt))
    Ac, Lc = cycle_mean(A, m_cyc), cycle_mean(L, m_cyc)
    up = arr["standing"][:, followers].all(1)
    ok = (Ac.max(1) < rk.tolerance) & (Lc.max(1) < rk.tolerance) & up
    r = order_parameter(arr["phase"], axis=1)
    last = t >= t[-1] - rk.final_window_s
    m.update({"along_error_initial_m": float(np.sqrt(np.mean(A[0] ** 2))),
              "along_error_final_m": float(np.sqrt(np.mean(Ac[-1] ** 2))),
              "lateral_error_initial_m": float(np.sqrt(np.mean(L[0] ** 2))),
              "lateral_error_final_m": float(np.sqrt(np.mean(Lc[-1] ** 2))),
              "formed_up_time_s": settle_time(t, ok),
              "order_parameter_initial": float(order_parameter(phase0)),
              "order_parameter_final": float(r[last].mean()),
              "certificate": None if cert is None else {"contracting": cert.contracting, "margin": cert.margin},
              "thesis_equation": "2.36"})
    return m, {**arr, **{k: np.array(v) for k, v in rec.items()}, "backend": be}
