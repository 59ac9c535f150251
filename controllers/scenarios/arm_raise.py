"""Arm raised at different phases of walking (thesis fig. 5.6, ch. 5.1.1 and 5.1.1.1): walking avatars
raise and lower the arm on an external trigger, each at its own gait phase, by recombining the learned
synergies with dynamically changing morph weights.

The one-shot movement's weights are learned in the middle of the one-shot clip's transition
(:func:`synergait.learning.one_shot.mid_transition_weights`, ``one_shot.style``, +-``half_width``
samples around the non-periodic source's steepest change) and played without any channel mask; the
eq. 5.4 weight of the transition style against the gait ramps 0 -> 1 over ``ramp_s`` at the trigger
(:meth:`SynergyCPG.set_one_shot_blend`) and back to 0 once the arm is down. Trigger (green line of the
figure): at the first crossing of the avatar's ``trigger_phases`` entry after ``start_s`` the point
attractor's u flips (arm up); ``hold_s`` later, at the next crossing of the same phase, it flips back
(arm down). Every triggered avatar has an untriggered twin at the same gait phase (``twins``; all in one
rank ``spacing`` apart, so that nobody walks behind anybody and slows down): the
difference of their poses is the one-shot movement as played, whose share on the arm channels is the
localisation measure (the thesis: weights "significantly different from zero only for the angles of
the shoulder and elbow joint"). Kinematic backend only (it plays the one-shot on the CPG).
"""

from __future__ import annotations

import numpy as np

from synergait.learning import mocap
from synergait.learning.datasets import build_matrix
from synergait.learning.one_shot import arm_channels, arm_share, mid_transition_weights

from .. import navigation as nav
from ..kinematic import POINTS
from .backend import base_metrics
from .config import ScenarioError

TWO_PI = 2.0 * np.pi


def learned_weights(model, oc) -> dict:
    """The one-shot weights the scenario plays: learned mid-transition, or the style's whole-clip fit."""
    if oc.style not in model.styles or model.styles[oc.style].periodic:
        raise ScenarioError(f"key 'one_shot.style' = {oc.style!r} is not a one-shot style of the model "
                            f"(styles: {', '.join(model.styles)})")
    data = build_matrix([mocap.shipped_clip(oc.style)], model.n_samples)
    mt = mid_transition_weights(model, data, oc.style, int(oc.half_width))
    if oc.weights == "full_clip":
        j = int(np.flatnonzero(~np.asarray(model.source_periodic))[0])
        mt = {**mt, "weights": model.style(oc.style).weights[:, j].copy()}
        mt["arm_share"] = arm_share(mt["weights"], model.channels)
    return mt


def run(cfg, make, rng, seconds=None):
    av, oc = cfg.avatars, cfg.one_shot
    phases = np.asarray(av.trigger_phases, dtype=float)
    m_trig = len(phases)
    n = 2 * m_trig if av.twins else m_trig
    y = (np.arange(n) - (n - 1) / 2.0) * av.spacing  # one rank: the triggered avatars, then their twins
    start = np.column_stack([np.zeros(n), y])
    phase0 = np.full(n, float(av.start_phase))
    be = make(start, np.zeros(n), phase0, [cfg.model.gaits[0]])
    cpg = be.cpg
    if not cpg.has_one_shot:
        raise ScenarioError(f"{cfg.source}: the scenario's model has no non-periodic source (no one-shot movement)")
    mt = learned_weights(cpg.model, oc)
    cpg.set_one_shot_weights(mt["weights"])  # no channel mask
    cpg.set_one_shot_blend(0.0)
    goal = start + [av.distance, 0.0]
    window = float(cpg.maps.window_s)
    t_up = np.full(m_trig, np.inf)
    t_down = np.full(m_trig, np.inf)
    ph_up = np.full(m_trig, np.nan)
    ph_down = np.full(m_trig, np.nan)
    rec = {"angles": [], "trigger": [], "eta": [], "ankle_z": [], "y_os": []}
    ia = [POINTS.index("left_ankle"), POINTS.index("right_ankle")]
    prev = cpg.phase[:m_trig].copy()

    def tick(b):
        t = b.t
        ph = cpg.phase[:m_trig]
        crossed = (nav.wrap(prev - phases) < 0.0) & (nav.wrap(ph - phases) >= 0.0) & \
                  (np.abs(nav.wrap(ph - phases)) < 1.0)
        up = crossed & (t >= oc.start_s) & ~np.isfinite(t_up)
        down = crossed & np.isfinite(t_up) & (t >= t_up + oc.hold_s) & ~np.isfinite(t_down)
        for sel, times, ph_at in ((up, t_up, ph_up), (down, t_down, ph_down)):
            if sel.any():
                idx = np.flatnonzero(sel)
                cpg.trigger_one_shot(idx)
                times[idx] = t
                ph_at[idx] = ph[idx]
        eta = np.clip((t - t_up) / oc.ramp_s, 0.0, 1.0)  # ramps in at the trigger
        eta = np.where(t > t_down + window, np.clip(1.0 - (t - t_down - window) / oc.ramp_s, 0.0, 1.0), eta)
        cpg.set_one_shot_blend(eta, np.arange(m_trig))
        prev[:] = ph
        b.step(goal)
        rec["angles"].append(cpg.angles.copy())
        yo = cpg.one_shot_state
        rec["y_os"].append(yo.copy())
        rec["trigger"].append((np.isfinite(t_up) & (t >= t_up) & ~(t >= t_down)).astype(float))
        rec["eta"].append(cpg.one_shot_eta.copy())
        rec["ankle_z"].append(b.kc.points[:, ia, 2].copy())

    m = be.run(seconds, tick)
    arr = be.arrays()
    X = np.array(rec["angles"])  # (T, n, D)
    arms = arm_channels(cpg.model.channels)
    legs = np.array([any(k in c for k in ("hip", "knee", "ankle")) for c in cpg.model.channels])
    avatars = []
    e_arm = e_all = 0.0
    for i in range(m_trig):
        entry = {"trigger_phase_rad": float(phases[i]), "t_up_s": _finite(t_up[i]), "t_down_s": _finite(t_down[i]),
                 "phase_at_up_rad": _finite(ph_up[i]), "phase_at_down_rad": _finite(ph_down[i])}
        if av.twins:
            d = X[:, i] - X[:, m_trig + i]  # the one-shot movement as played
            ea, et = float(np.sum(d[:, arms] ** 2)), float(np.sum(d ** 2))
            e_arm, e_all = e_arm + ea, e_all + et
            entry.update({"arm_share": ea / et if et > 0 else None,
                          "peak_arm_deviation_rad": float(np.abs(d[:, arms]).max()),
                          "peak_leg_deviation_rad": float(np.abs(d[:, legs]).max()),
                          "gait_phase_difference_to_twin_rad": float(np.abs(nav.wrap(
                              arr["phase"][:, i] - arr["phase"][:, m_trig + i])).max())})
        avatars.append(entry)
    m.update(base_metrics(be, arr, cfg))
    m.update({"figure": "thesis fig. 5.6", "mask": "none",
              "one_shot": {"style": oc.style, "weights": oc.weights, "window_samples": list(mt["window"]),
                           "weights_arm_share": mt["arm_share"], "full_fit_arm_share": mt["arm_share_full_fit"],
                           "clip_arm_share_mid_transition": mt["clip_arm_share"], "movement_s": window},
              "avatars": avatars, "all_raised_and_lowered": bool(np.all(np.isfinite(t_down))),
              "localisation_arm_share": e_arm / e_all if e_all > 0 else None})
    trace = {**arr, "backend": be, "angles": X, "y_os": np.array(rec["y_os"]), "trigger": np.array(rec["trigger"]),
             "eta": np.array(rec["eta"]), "ankle_z": np.array(rec["ankle_z"])}
    return m, trace


def _finite(v):
    return float(v) if np.isfinite(v) else None
