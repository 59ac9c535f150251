"""Two emotion groups (thesis fig. 5.14, ch. 5.2.2): two groups walk head-on through each other
past static columns, avoiding each other and the columns, and change their emotional style.

``contagion.mode = "swap"`` (fig. 5.14): each character's weight of ``style_b`` moves towards the
*other* group's start style at ``rate`` times its exposure to the other group (Gaussian proximity
weights of the other group's characters within ``cutoff * range``, summed, at most 1): group a
(walk -> walk_forward) and group b (walk_forward -> walk) swap styles as they pass.
``"diffuse"``: the weight moves towards the neighbours' mean (both groups end on one mix).
Metrics: collisions (characters and columns), arrival, style weights per group."""

from __future__ import annotations

import numpy as np

from synergait.angles import TWO_PI

from .backend import base_metrics
from .lockstep import grid_behind


#: "styles_swapped": at the end every dancer of group A walks at least this much of style B, and
#: every one of group B at most 1 - this (the weights need not reach 0 / 1 exactly: contagion is
#: a first-order approach)
SWAPPED_WEIGHT = 0.9


def layout(g, rng: np.random.Generator):
    """The two head-on groups from the ``[groups]`` table: start (n, 2) [m] (group b jittered by
    ``jitter`` m, one draw from ``rng``), goals (n, 2) [m] past the other group's start, headings (n,)."""
    na = g.per_group
    block = grid_behind(na, g.per_row, g.spacing, x0=g.spacing)  # x <= 0
    a = block + [-g.gap / 2.0, 0.0]
    b = -block + [g.gap / 2.0, 0.0]
    start = np.vstack([a, b + rng.normal(scale=g.jitter, size=b.shape)])
    span = g.gap + 2 * g.spacing * np.ceil(na / g.per_row)
    goal = np.vstack([a + [span, 0.0], b - [span, 0.0]])
    yaw = np.concatenate([np.zeros(na), np.full(na, np.pi)])
    return start, goal, yaw


def contagion(eta, pos, group, present, cg, dt):
    """One step of the style contagion (module docstring): eta (n,) weight of style_b."""
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    k = np.exp(-0.5 * (d / cg.range) ** 2) * (d < cg.cutoff * cg.range)
    np.fill_diagonal(k, 0.0)
    k = k * present[None]
    if cg.mode == "swap":
        other = group[None, :] != group[:, None]
        exposure = np.minimum(1.0, (k * other).sum(1))
        target = np.where(group == 0, 1.0, 0.0)  # the other group's start style
        return eta + dt * cg.rate * exposure * (target - eta)
    return eta + dt * cg.rate * (k @ eta - k.sum(1) * eta) / np.maximum(1.0, k.sum(1))


def run(cfg, make, rng, seconds=None):
    g, cg, col = cfg.groups, cfg.contagion, cfg.columns
    na = g.per_group
    start, goal, yaw = layout(g, rng)
    n = 2 * na
    phase0 = rng.uniform(0, TWO_PI, n)
    columns = np.asarray(col.positions, dtype=float).reshape(-1, 2)
    names = [g.style_a, g.style_b]
    be = make(start, yaw, phase0, names, columns=columns if len(columns) else None, column_radius=col.radius)
    eta0 = np.concatenate([np.zeros(na), np.ones(na)])  # weight of style_b
    group = np.concatenate([np.zeros(na, int), np.ones(na, int)])
    st = {"eta": eta0.copy()}
    rec = {"eta": []}
    u0 = np.stack([np.cos(yaw), np.sin(yaw)], 1)  # the groups' directions of travel

    def tick(b):
        eta = contagion(st["eta"], b.positions(), group, b.active & b.standing(), cg, b.dt)
        st["eta"] = eta
        b.set_styles(np.stack([1.0 - eta, eta], 1), names)
        rec["eta"].append(eta.copy())
        b.step(goal, arrive_line=u0)

    m = be.run(seconds, tick)
    arr = be.arrays()
    m.update(base_metrics(be, arr, cfg, columns, col.radius))
    E = np.array(rec["eta"]) if rec["eta"] else eta0[None]
    arrived = np.isfinite(be.arrival_time)
    a, bb = group == 0, group == 1
    m.update({"contagion_mode": cg.mode,
              "style_b_weight_group_a": {"initial": float(eta0[a].mean()), "final": float(E[-1, a].mean())},
              "style_b_weight_group_b": {"initial": float(eta0[bb].mean()), "final": float(E[-1, bb].mean())},
              "style_gap_final": float(E[-1, bb].mean() - E[-1, a].mean()),
              "styles_swapped": bool(E[-1, a].min() > SWAPPED_WEIGHT and E[-1, bb].max() < 1.0 - SWAPPED_WEIGHT),
              "mean_arrival_time_s": float(be.arrival_time[arrived].mean()) if arrived.any() else None,
              "straight_distance_m": float(np.hypot(*(goal - start).T).mean()),
              "thesis_figure": "5.14"})
    return m, {**arr, "eta": E, "backend": be}
