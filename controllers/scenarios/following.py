"""Father and son (thesis fig. 5.8, eq. 5.5 / 5.6 and 2.36 / 2.46): the son follows his father
with a slower walking speed; when the distance exceeds a threshold he accelerates by changing his
eigenfrequency to catch up. The son's pace factor is the sigmoid morph of eq. 5.5 / 5.6 between
``slow`` and ``fast`` on the along-track distance d of the father ahead,
``eta = 1 / (1 + exp(-gamma (d - d0)))`` (``law = "sigmoid"``), or the linear distance-frequency
coupling of eq. 2.36, ``1 + clip(m d / w0)`` (``law = "linear"``, d minus ``d0``). The father walks
at pace 1, the son starts ``start_gap`` behind him. Contraction (eq. 2.46): the follower's
dynamics contract for a coupling with positive slope (gamma > 0 and fast > slow, or m > 0), so
it settles at the distance where its pace equals the father's,
``d* = d0 + ln(eta* / (1 - eta*)) / gamma``, ``eta* = (1 - slow) / (fast - slow)``.
Metrics: distance over time and at the end against d*, the son's pace against the distance
(fig. 5.8 b), the time the distance settles within ``tolerance`` of d*, collisions."""

from __future__ import annotations

import numpy as np

from synergait.angles import TWO_PI

from .. import navigation as nav
from .backend import base_metrics
from .metrics import cycle_mean, settle_time



def equilibrium(fl) -> float | None:
    """The distance d* [m] at which the son walks at the father's pace (None if none exists)."""
    if fl.law == "linear":
        return fl.d0
    eta = (1.0 - fl.slow) / (fl.fast - fl.slow)
    if not 0.0 < eta < 1.0:
        return None
    return float(nav.sigmoid_equilibrium(1.0, fl.slow, fl.fast, fl.gamma, fl.d0))


def run(cfg, make, rng, seconds=None):
    pr, fl = cfg.pair, cfg.follow
    start = np.array([[0.0, 0.0], [-pr.start_gap, -pr.lateral]])
    phase0 = rng.uniform(0, TWO_PI, 2)
    be = make(start, np.zeros(2), phase0, [cfg.model.gaits[0]])
    goal = np.array([[pr.distance, 0.0], [pr.distance, -pr.lateral]])
    w0 = be.gait_frequency()
    rec = {"distance": [], "pace": []}

    def tick(b):
        pos = b.positions()
        d = float(nav.along_track_distance(pos[0], pos[1:], np.zeros(1))[0])  # father ahead of the son [m]
        if fl.law == "sigmoid":
            f = fl.slow + (fl.fast - fl.slow) * float(nav.sigmoid_morph(d, fl.gamma, fl.d0))
        else:
            f = 1.0 + float(np.clip(fl.m * (d - fl.d0) / w0, -fl.max_rel, fl.max_rel))
        b.set_pace(np.array([pr.father_pace, f]))
        rec["distance"].append(d)
        rec["pace"].append(f)
        b.step(goal)

    m = be.run(seconds, tick)
    arr = be.arrays()
    t = arr["t"]
    D, F = np.array(rec["distance"]), np.array(rec["pace"])
    m_cyc = int(round(TWO_PI / w0 / be.dt))
    Dc = cycle_mean(D[:, None], m_cyc)[:, 0]  # the pelvis sways within a step
    d_star = equilibrium(fl)
    m.update(base_metrics(be, arr, cfg))
    above = D > (d_star if d_star is not None else fl.d0)
    m.update({"thesis_figure": "5.8", "law": fl.law,
              "distance_initial_m": float(D[0]), "distance_max_m": float(D.max()),
              "distance_final_m": float(Dc[-1]), "equilibrium_distance_m": d_star,
              "settle_time_s": None if d_star is None else settle_time(t, np.abs(Dc - d_star) < cfg.follow.tolerance),
              "son_pace_range": [float(F.min()), float(F.max())],
              "son_pace_final": float(F[-1]),
              "son_accelerated": bool((F[above] > 1.0).all() and above.any()),
              "contracting": bool((fl.gamma > 0 and fl.fast > fl.slow) if fl.law == "sigmoid" else fl.m > 0)})
    return m, {**arr, **{k: np.array(v) for k, v in rec.items()}, "backend": be}
