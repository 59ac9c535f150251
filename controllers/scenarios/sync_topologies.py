"""The ch. 6.1 coupled-oscillator examples on animated characters: groups of kinematic walkers on the
shipped anechoic model, one group per coupling topology (all-to-all, chain, ring, star, leader; thesis
ch. 2.4 and 6.1.4, fig. 6.10-6.11), each walking in its own row with the same random start phases, Osc1
of the characters coupled inside the group only (one block-diagonal gain matrix).

Gains: ``coupling.k > 0`` gives every symmetric group that gain (the leader group: k among the
followers, ``coupling.alpha`` from the leader); ``k = 0`` (default) chooses them per group as
``k_factor`` times the contraction threshold, ``k = k_factor c / lambda_L+`` (the leader:
``(1 - leader_share)`` of ``k_factor c`` through the followers' all-to-all group and ``leader_share``
of it as alpha), so that every group is certified with the same coupling bound ``k_factor c``, c the
computed bound of the character's Osc1 (:meth:`SynergyCPG.osc1_jacobian_bound`).

Per group: the angular dispersion ``R = (1 - |mean exp(i phase)|)^(1/2)`` of the gait phases (as
``bench convergence``), the measured sync time (R stays below ``dispersion_tol``), the rate of its
exponential decay (log R fitted between ``fit_low`` and ``R(0) / e``), against the contraction
prediction: the guaranteed rate (:func:`guaranteed_rate`: ``margin = coupling_bound - c``; a leader
group's ``alpha - c``, onto the leader) and the sync time it bounds, ``ln(R(0) / dispersion_tol) / rate``; and the bare oscillators' phase rate ``coupling_bound``
(``k lambda_L+ (+ alpha)``, the slope ``bench convergence`` measures on Hopf oscillators).

The certificate covers the Osc1 network; inside a character Osc1 also drives (and is loaded by) the
other periodic oscillators through the velocity coupling of eq. 4.9 (``model.intra_k``), which the
bound leaves out. ``osc1_only_baseline`` runs the same groups again with that coupling off (the
certified system itself; the characters' poses are then incoherent, so it is not rendered) and
reports its figures under ``osc1_only``; ``vdp_amplitude_rate`` is the Van der Pol cycle's own
amplitude relaxation rate ``zeta a``. Kinematic backend only.
"""

from __future__ import annotations

import warnings

import numpy as np

from .. import contraction
from .. import coupling as cpl
from ..contraction import ContractionWarning
from .backend import base_metrics
from .metrics import settle_time


def dispersion(phase: np.ndarray) -> np.ndarray:
    """``(1 - |mean exp(i phase)|)^(1/2)`` over the last axis."""
    return np.sqrt(np.clip(1.0 - np.abs(np.exp(1j * np.asarray(phase)).mean(axis=-1)), 0.0, None))


def decay_rate(t: np.ndarray, r: np.ndarray, low: float) -> float | None:
    """Minus the slope of log R against t over the samples from the first one below R(0)/e on
    whose R is >= ``low`` (None with fewer than 3 such samples)."""
    below = np.flatnonzero(r <= r[0] / np.e)
    if len(below) == 0:
        return None
    sel = np.arange(below[0], len(r))
    sel = sel[(r[sel] >= low) & (r[sel] > 0)]
    if len(sel) < 3:
        return None
    return -float(np.polyfit(t[sel], np.log(r[sel]), 1)[0])


def guaranteed_rate(cert) -> float | None:
    """The rate [1/s] at which the certificate guarantees the whole group's phases to converge: the
    margin of a symmetric graph; for a leader graph the contraction onto the leader itself
    (``leader_bound - c``, the dispersion includes the leader). None when not certified."""
    if cert.leader_bound is not None:
        rate = cert.leader_bound - cert.jacobian_bound
        return float(rate) if cert.tracks_leader else None
    return float(cert.margin) if cert.contracting else None


def group_graph(name: str, n: int, cp, c: float) -> cpl.CouplingGraph:
    """The coupling graph of one group of ``n`` characters (see the module docstring for the gains)."""
    if name == "leader":
        lam = contraction.closed_form_lambda_plus("all-to-all", n - 1) if n - 1 >= 2 else 1.0
        if cp.k > 0:
            return cpl.leader_group(n - 1, cp.k, cp.alpha, "all-to-all")
        total = cp.k_factor * c
        return cpl.leader_group(n - 1, (1.0 - cp.leader_share) * total / lam, cp.leader_share * total, "all-to-all")
    lam = contraction.closed_form_lambda_plus(name, n)
    return cpl.make_graph(name, n, cp.k if cp.k > 0 else cp.k_factor * c / lam)


def layout(cfg, rng):
    """Start positions (G * n, 2) [m] (one row per group), start phases (one draw, the same in every
    group), goals."""
    c = cfg.crowd
    G, n = len(cfg.coupling.graphs), c.per_group
    phases = rng.uniform(-c.phase_spread, c.phase_spread, n)
    y = (np.arange(n) - (n - 1) / 2.0) * c.spacing
    start = np.vstack([np.column_stack([np.full(n, -g * c.row_gap), y]) for g in range(G)])
    return start, np.tile(phases, G), start + [c.distance, 0.0]


def _measure(t, P, blocks, cp) -> list[dict]:
    rows = []
    for name, s, graph, cert in blocks:
        r = dispersion(P[:, s])
        ts = settle_time(t, r <= cp.dispersion_tol)
        rate = decay_rate(t, r, cp.fit_low)
        g = guaranteed_rate(cert)
        pred = float(np.log(r[0] / cp.dispersion_tol) / g) if g is not None and r[0] > cp.dispersion_tol else None
        rows.append({"graph": name, "R0": float(r[0]), "R_final": float(r[-1]), "sync_time_s": ts,
                     "predicted_sync_time_s": pred,
                     "within_prediction": bool(ts is not None and pred is not None and ts <= pred),
                     "guaranteed_rate": g, "measured_rate": rate,
                     "rate_over_guaranteed": None if rate is None or g is None else rate / g,
                     "rate_over_coupling_bound": None if rate is None else rate / cert.coupling_bound})
    return rows


def _simulate(cfg, make, start, phase0, goal, seconds, intra_k=None, media=True):
    c, cp = cfg.crowd, cfg.coupling
    graphs = list(cp.graphs)
    G, n = len(graphs), c.per_group
    be = make(start, np.zeros(G * n), phase0, [cfg.model.gaits[0]], media=media,
              label=cfg.name + ("" if media else " (Osc1 only)"))
    if intra_k is not None:
        be.cpg.coupling_k[:] = intra_k
    cbound = be.osc1_jacobian_bound()
    gains = np.zeros((G * n, G * n))
    blocks = []
    for g, name in enumerate(graphs):
        graph = group_graph(name, n, cp, cbound)
        s = slice(g * n, (g + 1) * n)
        gains[s, s] = graph.gains
        blocks.append((name, s, graph, contraction.certify(graph, jacobian_bound=cbound)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContractionWarning)  # the groups are certified one by one below
        be.set_coupling(gains, context=f"{cfg.source}: coupling", check=False)
    m = be.run(seconds, lambda b: b.step(goal))
    arr = be.arrays()
    return be, m, arr, blocks, cbound


def run(cfg, make, rng, seconds=None):
    c, cp = cfg.crowd, cfg.coupling
    n = c.per_group
    start, phase0, goal = layout(cfg, rng)
    be, m, arr, blocks, cbound = _simulate(cfg, make, start, phase0, goal, seconds)
    rows = _measure(arr["t"], arr["phase"], blocks, cp)
    for row, (name, s, graph, cert) in zip(rows, blocks):
        row.update({"characters": n, "k": float(graph.k), "alpha": float(graph.alpha),
                    "lambda_plus": float(cert.lambda_plus), "coupling_bound": float(cert.coupling_bound),
                    "jacobian_bound": float(cert.jacobian_bound), "margin": float(cert.margin),
                    "contracting": bool(cert.contracting)})
    if cp.osc1_only_baseline:  # the certified system itself: Osc1 without the character's other oscillators
        _, _, arr0, blocks0, _ = _simulate(cfg, make, start, phase0, goal, seconds, intra_k=0.0, media=False)
        for row, r0 in zip(rows, _measure(arr0["t"], arr0["phase"], blocks0, cp)):
            row["osc1_only"] = {k: r0[k] for k in ("sync_time_s", "predicted_sync_time_s", "within_prediction",
                                                   "measured_rate", "rate_over_guaranteed")}
    m.update(base_metrics(be, arr, cfg))
    timed = [row for row in rows if row["sync_time_s"] is not None]
    m.update({"figure": "thesis ch. 6.1 (fig. 6.10-6.11) on animated characters", "topologies": rows,
              "osc1_jacobian_bound": float(cbound), "intra_k": float(cfg.model.intra_k),
              "vdp_amplitude_rate": float(be.cpg.zeta[0] * be.cpg.maps.a),
              "all_synchronised": len(timed) == len(rows),
              "all_within_prediction": all(row["within_prediction"] for row in rows),
              "fastest": min(timed, key=lambda row: row["sync_time_s"])["graph"] if timed else None,
              "slowest": max(timed, key=lambda row: row["sync_time_s"])["graph"] if timed else None})
    return m, {**arr, "backend": be}
