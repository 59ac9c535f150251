"""Folk dance (thesis ch. 5.2.2): couples in two lines walk through four zones along x:
(1) corridor, Osc1 driven by a periodic music signal; (2) partners separate onto curved paths with
a style change; (3) hurry up (eigenfrequency raised); (4) slow down and re-synchronise to the music
on the correct leg. Metrics: order parameter and music locking in the corridor, separation, speed
ratio, zones reached, correct-leg fraction and re-sync times, collisions, arrival.

``dance.route = "return"`` (the thesis' dance comes back to the entrance): at the last border each
partner turns outwards and walks back on its return lane (``+-return_lane_m``) to the entrance,
the couples stopping one behind the other. ``[couple]``: partners are coupled (Osc1 gain ``k``
between partners, on top of ``music.group_k`` all-to-all) and wait for each other (``wait``: the
partner ahead slows down, by ``wait`` per metre of its lead, at most ``wait_max``, where partners
re-join: in the hurry zone after the separation and on the way back). Metrics add the dancers back at the entrance, the
partners' along-track gap and phase difference.

Music zones (corridor, re-sync): the eigenfrequency follows the music tempo corrected by the phase
error (ahead: slower, behind: faster; ``freq_gain``, clipped to +-``freq_clip``), and the diffusive
drive of Osc1 engages once the error is within ``capture`` (a large-error diffusive pull drags the
weakly self-restoring Van der Pol state through its origin: the gait fades and the line jams).
"""

from __future__ import annotations

import numpy as np

from synergait.angles import TWO_PI
from synergait.angles import wrap

from .. import coupling as cpl
from ..contraction import check as certify
from .backend import base_metrics
from .metrics import order_parameter, settle_time, zone_mean


#: The zones between the five borders ``dance.zones`` along x, and the state past the last border
#: on the way back (route "return": no music, no zone commands).
CORRIDOR, SEPARATION, HURRY, RESYNC, RETURNING = range(5)
LAST_BORDER = 4  # index of the last of the five borders
MUSIC_ZONES = (CORRIDOR, RESYNC)  # the zones whose pace follows the music
SETTLED_HALF = 0.5  # corridor metrics over its second half (the first is the lock-in transient)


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
    goal[:, 1] = np.where(xa >= z[LAST_BORDER], lane0, goal[:, 1])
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
    K = np.zeros((n, n))
    if mu.group_k != 0:
        K += mu.group_k * (1.0 - np.eye(n))
    pair = np.arange(n) ^ 1  # partner index
    K[np.arange(n), pair] += cfg.couple.k
    be.set_coupling(cpl.from_adjacency(K, name="couples") if K.any() else None, context="", check=False)
    be.set_drive(music, 0.0)
    # the certificate of the corridor: music as a leader (gain alpha) feeding an all-to-all group
    L = np.zeros((n + 1, n + 1))
    L[1:, 0] = mu.gain
    L[1:, 1:] = K
    cert = certify(cpl.from_adjacency(L, name="music + dancers"), f"{cfg.source}: corridor coupling",
                   jacobian_bound=be.osc1_jacobian_bound())
    x_final = z[LAST_BORDER] + dn.final_gap_m + dn.couple_spacing * (nc - 1 - np.repeat(np.arange(nc), 2))  # couples keep their order
    lim = getattr(be, "dance_limits", None)  # a backend's own limits (physics: see crowd_physics)
    ahead = max(dn.ahead, lim.lookahead_min_m) if lim else dn.ahead
    scale = lim.separation_scale if lim else 1.0
    gain = min(mu.gain, lim.drive_gain_max) if lim else mu.gain
    back = cfg.dance.route == "return"
    if back:
        x_final = np.full(n, np.inf)
        couple_i = np.repeat(np.arange(nc), 2)
        x_home = z[0] - dn.couple_spacing * (nc - 1 - couple_i)  # the first couple back walks farthest
        y_back = side * dn.return_lane_m
    st = {"entered": np.full((RESYNC, n), np.inf), "back": np.zeros(n, bool), "turned": np.full(n, np.inf),
          "err_turn": np.full(n, np.pi)}
    rec = {"zone": [], "speed": [], "err": [], "eta": [], "back": []}
    prev = {"pos": start.copy()}

    def tick(b):
        pos = b.positions()
        x = pos[:, 0]
        zone = np.clip(np.searchsorted(z, x, side="right") - 1, CORRIDOR, RESYNC)
        if back:
            turn = ~st["back"] & (x >= z[LAST_BORDER])
            st["turned"] = np.where(turn, b.t, st["turned"])
            st["err_turn"] = np.where(turn, wrap(b.gait_phase() - music(b.t)), st["err_turn"])
            st["back"] |= turn
            zone = np.where(st["back"], RETURNING, zone)  # on the way back: no music, no zone commands
        err = wrap(b.gait_phase() - music(b.t))
        in_music = np.isin(zone, MUSIC_ZONES)
        b.set_drive(music, np.where(in_music & (np.abs(err) < mu.capture) & b.standing(), gain, 0.0))
        corr = mu.tempo * np.clip(1.0 - mu.freq_gain * err / np.pi, 1.0 - mu.freq_clip, 1.0 + mu.freq_clip)
        pace = np.where(zone == HURRY, hu.speed,
                        np.where(zone == RESYNC, rs.speed * corr, np.where(zone == CORRIDOR, corr, 1.0)))
        if cfg.couple.wait > 0:  # partners wait for each other: after the separation and on the way back
            lead = np.where(st["back"], -1.0, 1.0) * (x[pair] - x)
            f = 1.0 - np.clip(cfg.couple.wait * -lead, 0.0, cfg.couple.wait_max)  # the partner ahead waits
            pace = np.where((zone == HURRY) | (zone == RETURNING), pace * f, pace)
        b.set_pace(pace)
        for k in range(RESYNC):  # entry times into zones SEPARATION..RESYNC
            st["entered"][k] = np.where((zone >= k + 1) & ~np.isfinite(st["entered"][k]), b.t, st["entered"][k])
        eta = style_weight(b.t, st["entered"], sp)
        if sp.style != style0:
            b.set_styles(np.stack([1.0 - eta, eta], 1), names)
        rec["zone"].append(zone)
        rec["speed"].append(np.hypot(*((pos - prev["pos"]) / b.dt).T))
        prev["pos"] = pos.copy()
        rec["err"].append(err)
        rec["eta"].append(eta)
        goal = lane_goal(x, lane0, side, z, sp, ahead, x_final, scale)
        if back:
            gb = np.stack([np.maximum(x - ahead, x_home), y_back], 1)
            goal = np.where(st["back"][:, None], gb, goal)
        rec["back"].append(st["back"].copy())
        b.step(goal)

    m = be.run(seconds, tick)
    arr = be.arrays()
    t, pos = arr["t"], arr["pos"]
    Z, S, E = np.array(rec["zone"]), np.array(rec["speed"]), np.array(rec["err"])
    S[0] = S[min(1, len(S) - 1)]
    up = arr["standing"]
    m.update(base_metrics(be, arr, cfg))
    inz = (Z == CORRIDOR) & up
    cnt = inz.sum(1)
    half = (t > SETTLED_HALF * t[inz.any(1)].max()) if inz.any() else np.zeros_like(t, bool)
    use = half & (cnt >= 2)  # an order parameter needs two dancers
    ph = np.exp(1j * arr["phase"])
    r_group = np.abs((ph * inz).sum(1)) / np.maximum(cnt, 1)
    r_music = (np.cos(E) * inz).sum(1) / np.maximum(cnt, 1)  # mean cos of the phase error to the beat
    partner_sep = np.abs(pos[:, 0::2, 1] - pos[:, 1::2, 1])  # (T, couples)
    in2 = (Z[:, 0::2] == SEPARATION) & (Z[:, 1::2] == SEPARATION)
    entered4 = st["entered"][RESYNC - 1]
    r4 = np.isfinite(entered4)
    corr_leg = np.abs(st["err_turn"] if back else E[-1]) < np.pi / 2  # on the beat's leg (at the turn, returning)
    rt = []
    for i in np.flatnonzero(r4):  # per character, after the run (metrics only)
        sel = t >= entered4[i]
        if back:  # the re-sync zone ends at the turn
            sel &= t < st["turned"][i]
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
        "speed_corridor_mps": zone_mean(S, Z, CORRIDOR), "speed_separation_mps": zone_mean(S, Z, SEPARATION),
        "speed_hurry_mps": zone_mean(S, Z, HURRY), "speed_resync_mps": zone_mean(S, Z, RESYNC),
        "zone_reached": [int(v) for v in Z.max(0)] if len(Z) else [],
        "reached_separation_zone": int((Z.max(0) >= SEPARATION).sum()) if len(Z) else 0,
        "reached_hurry_zone": int((Z.max(0) >= HURRY).sum()) if len(Z) else 0,
        "reached_resync_zone": int(r4.sum()),
        "resync_correct_leg_fraction": float(corr_leg[r4].mean()) if r4.any() else None,
        "resync_time_s": {"median": float(np.median(rt)), "max": float(np.max(rt)), "synced": len(rt)} if rt else None,
    })
    gap = np.abs(pos[:, 0::2, 0] - pos[:, 1::2, 0])  # partners' along-track gap (T, couples) [m]
    dphi = np.abs(wrap(arr["phase"][:, 0::2] - arr["phase"][:, 1::2]))
    m.update({"route": dn.route, "couple_k": cfg.couple.k, "couple_wait": cfg.couple.wait,
              "partner_gap_along_mean_m": float(gap.mean()), "partner_gap_along_max_m": float(gap.max()),
              "partner_gap_along_final_m": float(gap[-1].max()),
              "partner_phase_difference_final_rad": float(dphi[-1].mean()),
              "thesis_section": "5.2.2 (fig. 5.7)"})
    if back:
        home = np.isfinite(be.arrival_time) & st["back"]
        m.update({"turned_back": int(st["back"].sum()), "returned_to_entrance": int(home.sum()),
                  "return_time_s": {"median": float(np.median(be.arrival_time[home] - st["turned"][home])),
                                    "max": float(np.max(be.arrival_time[home] - st["turned"][home]))}
                  if home.any() else None})
    if m["speed_corridor_mps"] and m["speed_hurry_mps"]:
        m["hurry_speed_ratio"] = m["speed_hurry_mps"] / m["speed_corridor_mps"]
    return m, {**arr, **{k: np.array(v) for k, v in rec.items()}, "backend": be}
