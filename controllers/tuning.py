"""Offline tuning of the balance gains over headless rollouts (CMA-ES, written here).

    nice -n 10 .venv/bin/python -m synergait.controllers.tuning --evals 400 --seconds 12 \\
        --out synergait/data/balance_gains.json

Each candidate is a :class:`BalanceGains` (the parameters in :data:`SPACE`, searched in
bound-normalised coordinates, starting from ``--start`` or the shipped file); its score is the mean
over ``--seeds`` rollouts (init noise on hinge velocities) of

    time upright [s] + 0.5 x distance walked along the heading [m]
    - w x |mean speed / reference speed - 1| (rollouts that did not fall; w = --speed-weight, 4)

plus one rollout per ``--push`` (a pelvis push), ``--turn`` (heading commands; + 2 x the fraction of
the last turn achieved) and ``--speed`` (a speed command; time upright - w x the relative speed
error over the last 4 s), and the best candidate is written with the command that produced it and
its score. ``--reference cpg`` (default) rolls out on the live synergy CPG, ``clip`` on the clip spline.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from synergait.controllers.balance import BalanceGains, load_gains

# name: (low, high)
SPACE: dict[str, tuple[float, float]] = {
    "torso_kp_pitch": (200.0, 2500.0),
    "torso_kd_pitch": (10.0, 250.0),
    "torso_kp_roll": (200.0, 2500.0),
    "torso_kd_roll": (10.0, 250.0),
    "torso_kp_yaw": (50.0, 1200.0),
    "torso_kd_yaw": (5.0, 120.0),
    "lean": (-0.15, 0.25),
    "cd_sag": (0.0, 1.5),
    "cv_sag": (0.0, 1.0),
    "cd_lat": (0.0, 2.0),
    "cv_lat": (0.0, 1.5),
    "lat_offset": (-0.05, 0.12),
    "vf_kv_sag": (0.0, 60.0),
    "vf_kd_lat": (0.0, 60.0),
    "vf_kv_lat": (0.0, 30.0),
    "stance_hip_kv": (0.0, 60.0),
    "weight_support": (0.0, 1.0),
    "swing_foot_flat": (0.0, 1.0),
    "swing_blend_s": (0.01, 0.3),
    "stance_ankle_pitch": (-0.2, 0.2),
    "swing_knee_lift": (-0.4, 0.1),
    "ip_sag": (0.3, 1.6),
    "ip_lat": (0.3, 2.5),
    "sag_offset": (-0.2, 0.2),
    "step_width": (-0.02, 0.15),
    "swing_track": (0.2, 1.5),
    "swing_yaw_world": (0.0, 1.0),
    "ip_speed_gain": (0.0, 0.3),
}
IP_PARAMS = [k for k in SPACE if k not in ("cd_sag", "cv_sag", "cd_lat", "cv_lat")]


def _pusher(walker, t0: float, impulse_xy, duration: float = 0.2):
    """Callback applying a horizontal pelvis push (heading frame, [N s] over ``duration``) from t0."""
    pel = walker.idx[0].body["pelvis"]
    c, s = np.cos(walker.yaw_cmd[0]), np.sin(walker.yaw_cmd[0])
    fx, fy = impulse_xy[0] / duration, impulse_xy[1] / duration
    f = np.array([c * fx - s * fy, s * fx + c * fy, 0.0])

    def cb(w):
        w.data.xfrc_applied[pel, :3] = f if t0 - 1e-9 <= w.t < t0 + duration - 1e-9 else 0.0

    return cb


def _turner(schedule):
    """Callback commanding the headings of ``schedule`` [(t [s], heading [rad]), ...] from each time on."""
    def cb(w):
        due = [h for t0, h in schedule if w.t >= t0 - 1e-9]
        if due and w.yaw_target[0] != due[-1]:
            w.set_command(yaw=due[-1])

    return cb


def _speeder(t0: float, speed: float):
    """Callback commanding the speed [m/s] from t0 [s] on."""
    def cb(w):
        if w.t >= t0 - 1e-9 and w.speed_cmd[0] != speed:
            w.set_command(speed=speed)

    return cb


def evaluate(gains: BalanceGains, seconds: float, seeds, init_noise: float, clip: str = "walk",
             pushes=(), turns=(), speed_weight: float = 4.0, reference: str = "clip",
             speeds=()) -> tuple[float, list]:
    """Mean score over the seeded rollouts, one rollout per push ``(t0, jx, jy)`` [s, N s, N s] and
    one per turn ``(t0, heading_deg)`` (heading command from t0, morphing with the turn clips or,
    with ``reference="cpg"``, the CPG's turn styles; scored by time upright and the distance walked,
    plus 2 x the fraction of the turn achieved)."""
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import PhysicsWalker
    from synergait.controllers.reference import ClipReference
    from synergait.learning import mocap

    ref = _ref_cache.get((reference, clip))
    if ref is None:
        ref = _ref_cache[(reference, clip)] = make_reference(reference, clip)
    scores, metrics = [], []
    runs = [(int(seed), None, None) for seed in seeds] + [(0, tuple(p), None) for p in pushes] + \
        [(0, None, tuple(t)) for t in turns]
    for t0, ratio in speeds:  # speed command from t0: upright time minus the speed error over the last 4 s
        w = PhysicsWalker(ref, gains, seed=0)
        r = w.run(seconds, callback=_speeder(t0, ratio * ref.speed_mps))
        m = r.metrics
        err = 1.0
        if not m["fell"] and seconds - t0 > 5.0:
            k = int(round(4.0 / w.dt))
            v = float(np.linalg.norm(r.com[0, -1, :2] - r.com[0, -k, :2]) / ((k - 1) * w.dt))
            err = abs(v / (ratio * ref.speed_mps) - 1.0)
        scores.append(m["seconds"] - speed_weight * err)
        metrics.append({"speed": [t0, ratio], "seconds": round(m["seconds"], 3), "fell": m["fell"],
                        "speed_error": round(err, 3)})
    for seed, push, turn in runs:
        if turn and reference == "cpg":  # the live CPG morphs its own turn styles
            w = PhysicsWalker(ref, gains, seed=0)
        elif turn:
            from synergait.controllers.reference import MorphReference

            morph = _ref_cache.get("morph")
            if morph is None:
                morph = _ref_cache["morph"] = MorphReference(
                    [ref] + [ClipReference(mocap.load_clip(n)) for n in ("turn_left0", "turn_right1")])
            w = PhysicsWalker(morph, gains, seed=0)
        if turn:
            sched = [(turn[i], np.radians(turn[i + 1])) for i in range(0, len(turn) - 1, 2)]
            r = w.run(seconds, callback=_turner(sched))
            m = r.metrics
            R = w.data.xmat[w.idx[0].body["pelvis"]]
            yaw_walked = float(np.arctan2(R[3], R[0]))  # pelvis heading at the end
            final, prev = sched[-1][1], (sched[-2][1] if len(sched) > 1 else 0.0)
            achieved = 0.0 if m["fell"] else max(0.0, 1.0 - abs((yaw_walked - final + np.pi) % (2 * np.pi) - np.pi)
                                                 / max(abs(final - prev), 1e-9))
            s = m["seconds"] + 0.25 * m["distance_m"] + 2.0 * achieved
            scores.append(s)
            metrics.append({"turn": turn, "seconds": round(m["seconds"], 3), "fell": m["fell"],
                            "heading_deg": round(float(np.degrees(yaw_walked)), 1)})
            continue
        w = PhysicsWalker(ref, gains, seed=seed, init_noise=init_noise if seed else 0.0)
        r = w.run(seconds, callback=_pusher(w, push[0], push[1:]) if push else None)
        m = r.metrics
        forward = float(r.pelvis[0, -1, 0] - r.pelvis[0, 0, 0])
        s = m["seconds"] + 0.5 * max(forward, 0.0)
        if not m["fell"]:
            s -= speed_weight * abs(m["mean_speed_mps"] / ref.speed_mps - 1.0)
        scores.append(s)
        metrics.append({"seed": seed, "push": push, "seconds": round(m["seconds"], 3), "fell": m["fell"], "distance_m": round(m["distance_m"], 3),
                        "mean_speed_mps": round(m["mean_speed_mps"], 3)})
    return float(np.mean(scores)), metrics


_ref_cache: dict = {}


def cma_es(f, x0, sigma0, evals, rng, lam=None, log=None):
    """Minimise f over R^n by CMA-ES (Hansen's standard parameter setting), clipped to [0, 1]^n."""
    n = len(x0)
    lam = lam or 4 + int(3 * np.log(n))
    mu = lam // 2
    w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mueff = 1.0 / np.sum(w ** 2)
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    cs = (mueff + 2) / (n + mueff + 5)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    damps = 1 + 2 * max(0, np.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    chin = np.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    mean = np.array(x0, float)
    sigma = sigma0
    C = np.eye(n)
    pc = np.zeros(n)
    ps = np.zeros(n)
    best_x, best_f = mean.copy(), f(np.clip(mean, 0, 1))
    used = 1
    gen = 0
    while used + lam <= evals:
        gen += 1
        eigval, B = np.linalg.eigh(C)
        D = np.sqrt(np.maximum(eigval, 1e-20))
        z = rng.standard_normal((lam, n))
        y = z * D @ B.T
        xs = mean + sigma * y
        fs = np.array([f(np.clip(x, 0, 1)) for x in xs])
        used += lam
        order = np.argsort(fs)
        if fs[order[0]] < best_f:
            best_f, best_x = float(fs[order[0]]), np.clip(xs[order[0]], 0, 1)
        ysel = y[order[:mu]]
        yw = w @ ysel
        mean = mean + sigma * yw
        invsqrtC = B @ np.diag(1 / D) @ B.T
        ps = (1 - cs) * ps + np.sqrt(cs * (2 - cs) * mueff) * invsqrtC @ yw
        hsig = np.linalg.norm(ps) / np.sqrt(1 - (1 - cs) ** (2 * gen)) / chin < 1.4 + 2 / (n + 1)
        pc = (1 - cc) * pc + hsig * np.sqrt(cc * (2 - cc) * mueff) * yw
        C = (1 - c1 - cmu) * C + c1 * (np.outer(pc, pc) + (1 - hsig) * cc * (2 - cc) * C) \
            + cmu * (ysel.T * w) @ ysel
        sigma *= np.exp((cs / damps) * (np.linalg.norm(ps) / chin - 1))
        if log:
            log(gen, used, float(fs[order[0]]), best_f, sigma, best_x)
    return best_x, best_f


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m synergait.controllers.tuning", description=__doc__.split("\n")[0])
    p.add_argument("--evals", type=int, default=300)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--init-noise", type=float, default=0.3)
    p.add_argument("--sigma", type=float, default=0.15)
    p.add_argument("--popsize", type=int, default=12)
    p.add_argument("--rng", type=int, default=1)
    p.add_argument("--clip", default="walk")
    p.add_argument("--reference", choices=("clip", "cpg"), default="cpg",
                   help="gait reference of the rollouts: the clip's spline or the live synergy CPG")
    p.add_argument("--start", default=None, help="JSON gains file to start from (default: the shipped one)")
    p.add_argument("--params", nargs="+", default=None, help="parameters to tune (default: all that the "
                   "start's placement mode uses)")
    p.add_argument("--push", nargs="+", default=[], metavar="T:JX:JY",
                   help="extra rollouts with a 0.2 s pelvis push at T [s] of impulse (JX, JY) [N s], heading frame")
    p.add_argument("--turn", nargs="+", default=[], metavar="T:DEG",
                   help="extra rollouts with a heading command of DEG degrees from T [s]; T1:DEG1:T2:DEG2... "
                        "for a sequence of commands")
    p.add_argument("--speed", nargs="+", default=[], metavar="T:RATIO",
                   help="extra rollouts with a speed command of RATIO x the reference speed from T [s], scored "
                        "by upright time minus --speed-weight x the relative speed error over the last 4 s")
    p.add_argument("--speed-weight", type=float, default=4.0,
                   help="score penalty per unit of |mean speed / reference speed - 1|")
    p.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE",
                   help="override start gains (applied after --start)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    start = load_gains(args.start)
    if args.set:
        start = BalanceGains.from_dict({**start.to_dict(), **dict(kv.split("=", 1) for kv in args.set)}, "--set")
    history = []
    if args.start:
        prev = json.loads(Path(args.start).read_text())
        history = list(prev.get("history", [])) + ([prev["command"]] if "command" in prev else [])
    names = list(args.params) if args.params else (IP_PARAMS if start.ip_placement else
                                                    [k for k in SPACE if k not in IP_PARAMS or k in
                                                     ("cd_sag",)] + [k for k in SPACE if k in IP_PARAMS
                                                                     and k not in ("ip_sag", "ip_lat", "sag_offset",
                                                                                   "step_width", "swing_track")])
    names = list(dict.fromkeys(names))
    lo = np.array([SPACE[k][0] for k in names])
    hi = np.array([SPACE[k][1] for k in names])
    x0 = np.clip((np.array([getattr(start, k) for k in names]) - lo) / (hi - lo), 0, 1)
    cache = {}
    pushes = [tuple(float(v) for v in p.split(":")) for p in args.push]
    turns = [tuple(float(v) for v in t.split(":")) for t in args.turn]
    speeds = [tuple(float(v) for v in t.split(":")) for t in args.speed]

    def f(x):
        g = start.with_vector(names, lo + x * (hi - lo))
        s, m = evaluate(g, args.seconds, args.seeds, args.init_noise, args.clip, pushes, turns, args.speed_weight,
                        args.reference, speeds)
        cache[tuple(np.round(x, 12))] = (s, m)
        return -s

    t0 = time.time()

    def log(gen, used, fbest_gen, fbest, sigma, best_x):
        print(f"gen {gen:3d} evals {used:4d} best-of-gen {-fbest_gen:7.3f} best {-fbest:7.3f} sigma {sigma:.3f} "
              f"[{time.time() - t0:6.0f} s]", flush=True)
        if args.out:  # checkpoint: the best so far (no final re-evaluation yet)
            g = start.with_vector(names, lo + best_x * (hi - lo))
            Path(str(args.out) + ".partial").write_text(json.dumps({"gen": gen, "evals": used, "score": -fbest,
                                                                      "gains": g.to_dict()}, indent=2))

    xb, fb = cma_es(f, x0, args.sigma, args.evals, np.random.default_rng(args.rng), lam=args.popsize, log=log)
    best = start.with_vector(names, lo + xb * (hi - lo))
    score, metrics = evaluate(best, args.seconds, args.seeds, args.init_noise, args.clip, pushes, turns, args.speed_weight,
                              args.reference, speeds)
    doc = {
        "command": "nice -n 10 .venv/bin/python -m synergait.controllers.tuning " + " ".join(
            a if " " not in a else repr(a) for a in (argv if argv is not None else sys.argv[1:])),
        "history": history,
        "score": score,
        "rollouts": metrics,
        "clip": args.clip,
        "reference": args.reference,
        "seconds": args.seconds,
        "tuned": names,
        "gains": best.to_dict(),
    }
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
