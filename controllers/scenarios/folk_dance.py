"""Folk dance (thesis ch. 5.2.2): couples in two lines walk through four zones along x:
(1) corridor, Osc1 driven by a periodic music signal; (2) partners separate onto curved paths with
a style change; (3) hurry up (eigenfrequency raised); (4) slow down and re-synchronise to the music
on the correct leg. Metrics: order parameter and music locking in the corridor, separation, speed
ratio, zones reached, correct-leg fraction and re-sync times, collisions, arrival.

Music zones (corridor, re-sync): the eigenfrequency follows the music tempo corrected by the phase
error (ahead: slower, behind: faster; ``freq_gain``, clipped to +-``freq_clip``), and the diffusive
drive of Osc1 engages once the error is within ``capture`` (a large-error diffusive pull drags the
weakly self-restoring Van der Pol state through its origin: the gait fades and the line jams).
"""

from __future__ import annotations

import numpy as np

from .. import coupling as cpl
from .. import navigation as nav
from ..contraction import check as certify
from .backend import base_metrics
from .metrics import order_parameter, settle_time, zone_mean

TWO_PI = 2.0 * np.pi


def layout(dn):
    """side (n,) (+1 partner A on the left, -1 partner B), home lanes (n,) [m], start positions
    (n, 2) [m] (couples one behind the other), zone borders (5,) [m] along x."""
    nc = dn.couples
    side = np.tile([1.0, -1.0], nc)
    lane0 = side * dn.partner_gap / 2.0
    x0 = -dn.couple_spacing * np.repeat(np.arange(nc), 2)
    return side, lane0, np.stack([x0, lane0], 1), np.asarray(dn.zones, dtype=float)


def style_weight(t, entered, sp):
    """Weight (n,) of the separation style at time t [s]: ramps in over ``style_ramp_s`` from the
    time each dancer entered the separation zone (``entered`` (3, n) [s], inf before: zones 1..3),
    out over the same from its entry into the hurry zone. In time, not distance: a dancer slowed
    by a mid-morph pose still passes through the blend."""
    r = sp.style_ramp_s
    up = np.clip((t - entered[0]) / r, 0.0, 1.0)
    down = np.clip((t - entered[1]) / r, 0.0, 1.0)
    return np.where(np.isfinite(entered[0]), up, 0.0) * np.where(np.isfinite(entered[1]), 1.0 - down, 1.0)


def lane_goal(x, lane0, side, z, sp, ahead, x_final, scale=1.0):
    """Goals (n, 2) [m]: ``ahead`` in front on the own lane, swung out by the separation."""
    xa = x + ahead
    sep = scale * (sp.offset + sp.amplitude * np.sin(TWO_PI * (xa - z[1]) / sp.wavelength))
    ramp = np.clip((xa - z[1]) / sp.ramp_in_m, 0, 1) * np.clip((z[2] - xa) / sp.ramp_out_m, 0, 1)
    goal = np.stack([np.minimum(xa, x_final), lane0 + side * ramp * sep], 1)
    goal[:, 1] = np.where(xa >= z[4], lane0, goal[:, 1])
    return goal


def run(cfg, make, rng, seconds=None):
    dn, mu, sp, hu, rs = cfg.dance, cfg.music, cfg.separate, cfg.hurry, cfg.resync
    style0 = cfg.model.gaits[0]
    nc = dn.couples
    n = 2 * nc
    side, lane0, start, z = layout(dn)
    phase0 = rng.uniform(-dn.phase_spread, dn.phase_spread, n)
    names = list(dict.fromkeys([style0, sp.style]))
    be = make(start, np.zeros(n), phase0, names)
    w_music = mu.tempo * be.gait_frequency()
    music = lambda t: w_music * t  # noqa: E731  music beat phase [rad]
    be.set_coupling(cpl.all_to_all(n, mu.group_k) if mu.group_k != 0 else None, context="", check=False)
    be.set_drive(music, 0.0)
    # the certificate of the corridor: music as a leader (gain alpha) feeding an all-to-all group
    cert = certify(cpl.leader_group(n, mu.group_k, mu.gain), f"{cfg.source}: corridor coupling",
                   jacobian_bound=be.osc1_jacobian_bound())
    x_final = z[4] + dn.final_gap_m + dn.couple_spacing * (nc - 1 - np.repeat(np.arange(nc), 2))  # couples keep their order
    lim = getattr(be, "dance_limits", None)  # a backend's own limits (physics: see crowd_physics)
    ahead = max(dn.ahead, lim.lookahead_min_m) if lim else dn.ahead
    scale = lim.separation_scale if lim else 1.0
    gain = min(mu.gain, lim.drive_gain_max) if lim else mu.gain
    st = {"entered": np.full((3, n), np.inf)}  # entry times of zones 1, 2, 3 [s]
    rec = {"zone": [], "speed": [], "err": [], "eta": []}
    prev = {"pos": start.copy()}

    def tick(b):
        pos = b.positions()
        x = pos[:, 0]
        zone = np.clip(np.searchsorted(z, x, side="right") - 1, 0, 3)
        err = nav.wrap(b.gait_phase() - music(b.t))
        in_music = (zone == 0) | (zone == 3)
        b.set_drive(music, np.where(in_music & (np.abs(err) < mu.capture) & b.standing(), gain, 0.0))
        corr = mu.tempo * np.clip(1.0 - mu.freq_gain * err / np.pi, 1.0 - mu.freq_clip, 1.0 + mu.freq_clip)
        b.set_pace(np.where(zone == 2, hu.speed, np.where(zone == 3, rs.speed * corr, np.where(zone == 0, corr, 1.0))))
        for k in range(3):
            st["entered"][k] = np.where((zone >= k + 1) & ~np.isfinite(st["entered"][k]), b.t, st["entered"][k])
        eta = style_weight(b.t, st["entered"], sp)
        if sp.style != style0:
            b.set_styles(np.stack([1.0 - eta, eta], 1), names)
        rec["zone"].append(zone)
        rec["speed"].append(np.hypot(*((pos - prev["pos"]) / b.dt).T))
        prev["pos"] = pos.copy()
        rec["err"].append(err)
        rec["eta"].append(eta)
        b.step(lane_goal(x, lane0, side, z, sp, ahead, x_final, scale))

    m = be.run(seconds, tick)
    arr = be.arrays()
    t, pos = arr["t"], arr["pos"]
    Z, S, E = np.array(rec["zone"]), np.array(rec["speed"]), np.array(rec["err"])
    S[0] = S[min(1, len(S) - 1)]
    up = arr["standing"]
    m.update(base_metrics(be, arr, cfg))
    inz = (Z == 0) & up
    cnt = inz.sum(1)
    half = (t > 0.5 * t[inz.any(1)].max()) if inz.any() else np.zeros_like(t, bool)
    use = half & (cnt >= 2)
    ph = np.exp(1j * arr["phase"])
    r_group = np.abs((ph * inz).sum(1)) / np.maximum(cnt, 1)
    r_music = (np.cos(E) * inz).sum(1) / np.maximum(cnt, 1)  # mean cos of the phase error to the beat
    partner_sep = np.abs(pos[:, 0::2, 1] - pos[:, 1::2, 1])  # (T, couples)
    in2 = (Z[:, 0::2] == 1) & (Z[:, 1::2] == 1)
    entered4 = st["entered"][2]
    r4 = np.isfinite(entered4)
    corr_leg = np.abs(E[-1]) < np.pi / 2
    rt = []
    for i in np.flatnonzero(r4):  # per character, after the run (metrics only)
        sel = t >= entered4[i]
        v = settle_time(t[sel], np.abs(E[sel, i]) < rs.tolerance) if sel.any() else None
        if v is not None:
            rt.append(v - entered4[i])
    m.update({
        "corridor_order_parameter": float(r_group[use].mean()) if use.any() else None,
        "corridor_music_locking": float(r_music[use].mean()) if use.any() else None,
        "corridor_order_parameter_initial": float(order_parameter(phase0)),
        "corridor_certificate": {"contracting": cert.contracting, "margin": cert.margin},
        "music_tempo_hz": float(w_music / TWO_PI),
        "music_drive_gain": float(gain),
        "separation_partner_gap_m": float(partner_sep[in2].mean()) if in2.any() else None,
        "separation_partner_gap_max_m": float(partner_sep[in2].max()) if in2.any() else None,
        "separation_style": sp.style,
        "separation_style_weight_max": float(np.array(rec["eta"]).max()) if rec["eta"] else 0.0,
        "speed_corridor_mps": zone_mean(S, Z, 0), "speed_separation_mps": zone_mean(S, Z, 1),
        "speed_hurry_mps": zone_mean(S, Z, 2), "speed_resync_mps": zone_mean(S, Z, 3),
        "zone_reached": [int(v) for v in Z.max(0)] if len(Z) else [],
        "reached_separation_zone": int((Z.max(0) >= 1).sum()) if len(Z) else 0,
        "reached_hurry_zone": int((Z.max(0) >= 2).sum()) if len(Z) else 0,
        "reached_resync_zone": int(r4.sum()),
        "resync_correct_leg_fraction": float(corr_leg[r4].mean()) if r4.any() else None,
        "resync_time_s": {"median": float(np.median(rt)), "max": float(np.max(rt)), "synced": len(rt)} if rt else None,
    })
    if m["speed_corridor_mps"] and m["speed_hurry_mps"]:
        m["hurry_speed_ratio"] = m["speed_hurry_mps"] / m["speed_corridor_mps"]
    return m, {**arr, **{k: np.array(v) for k, v in rec.items()}, "backend": be}
