"""One gain set for every gait: tune the balance gains on an objective that spans all shipped looping
styles as starting styles, commanded speeds, the CPG's parameter morph and pushes (pycma's CMA-ES).

    .venv/bin/python -m synergait.controllers.walker_tuning --evals 150 --out /tmp/tune/all1.json

Per candidate (each rollout on the live synergy CPG, ``--seconds`` long):

* every style of ``--styles`` as the starting style: time upright - w |path speed / reference - 1|;
* walk at each ``--speeds`` ratio (commanded from the start): time upright - w |v / v_cmd - 1|, v the
  pelvis path speed over the second half;
* walk pushed at ``--push-at`` by ``--push`` N s forward, backward, left, right (0.2 s): time upright;
* each ``--morph A:B:W`` (the CPG's eq. 5.4 parameter morph at weight W of B): time upright.

The score is the mean; the best candidate is written with the command that made it. Clips outside the
shipped set (the DeepMimic motions of ``tests/data``) are never rolled out here: they check that the
gains generalise.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from synergait.controllers import tuning
from synergait.controllers.balance import BalanceGains, load_gains

STYLES = ("walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1")
PUSH_DIRECTIONS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))

# the gains the all-gaits objective tunes; their bounds are the one table, tuning.SPACE
PARAMS: tuple[str, ...] = (
    "torso_kp_pitch",
    "torso_kd_pitch",
    "torso_kp_roll",
    "torso_kd_roll",
    "torso_kp_yaw",
    "torso_kd_yaw",
    "torso_yaw_max",
    "lean",
    "lat_offset",
    "vf_kv_sag",
    "vf_kd_lat",
    "vf_kv_lat",
    "stance_hip_kv",
    "weight_support",
    "swing_foot_flat",
    "swing_blend_s",
    "stance_ankle_pitch",
    "swing_knee_lift",
    "ip_sag",
    "ip_lat",
    "sag_offset",
    "step_width",
    "swing_track",
    "swing_yaw_world",
    "ip_speed_gain",
    "speed_ki",
    "stance_yaw_servo",
    "turn_placement",
    "lean_speed",
    "step_speed_ff",
    "swing_knee_fade",
    "swing_height_gain",
    "swing_clearance",
)
SPACE: dict[str, tuple[float, float]] = {k: tuning.SPACE[k] for k in PARAMS}


def _path_speed(pelvis: np.ndarray, dt: float, k0: int) -> float:
    """Pelvis horizontal path speed [m/s] from tick k0 on (pelvis (T, 3))."""
    seg = np.diff(pelvis[k0:, :2], axis=0)
    return float(np.linalg.norm(seg, axis=1).sum() / max((len(seg)) * dt, 1e-9))


class AllGaitsObjective:
    """The rollouts of one candidate; references are built once."""

    def __init__(self, styles=STYLES, seconds=10.0, speeds=(0.6, 1.4), push=40.0, push_at=4.0, morphs=(),
                 speed_weight=4.0):
        from synergait.controllers.cpg_reference import make_reference

        self.styles, self.seconds, self.speeds = tuple(styles), float(seconds), tuple(speeds)
        self.push, self.push_at, self.morphs, self.w = float(push), float(push_at), tuple(morphs), float(speed_weight)
        self.refs = {s: make_reference("cpg", s) for s in self.styles}
        if "walk" not in self.refs:
            self.refs["walk"] = make_reference("cpg", "walk")

    def __call__(self, gains: BalanceGains) -> tuple[float, list]:
        from synergait.controllers.physics import PhysicsWalker, WalkerConfig

        scores, rows = [], []
        T = self.seconds
        for s in self.styles:
            ref = self.refs[s]
            r = PhysicsWalker(ref, gains, seed=0).run(T)
            m = r.metrics
            err = 1.0 if m["fell"] else abs(m["path_speed_mps"] / ref.speed_mps - 1.0)
            scores.append(m["seconds"] - self.w * err)
            rows.append({"style": s, "seconds": round(m["seconds"], 2), "path_speed": round(m["path_speed_mps"], 3)})
        walk = self.refs["walk"]
        for ratio in self.speeds:
            w = PhysicsWalker(walk, gains, seed=0)
            w.set_command(speed=ratio * walk.speed_mps)
            r = w.run(T)
            m = r.metrics
            v = _path_speed(r.pelvis[0], w.dt, len(r.time) // 2)
            err = 1.0 if m["fell"] else abs(v / (ratio * walk.speed_mps) - 1.0)
            scores.append(m["seconds"] - self.w * err)
            rows.append({"speed": ratio, "seconds": round(m["seconds"], 2), "v": round(v, 3)})
        if self.push > 0:
            for ux, uy in PUSH_DIRECTIONS:
                w = PhysicsWalker(walk, gains, seed=0)
                pel = w.idx[0].body["pelvis"]
                f = self.push / 0.2 * np.array([ux, uy, 0.0])
                t0 = self.push_at

                def cb(wk, f=f, pel=pel, t0=t0):
                    wk.data.xfrc_applied[pel, :3] = f if t0 - 1e-9 <= wk.t < t0 + 0.2 - 1e-9 else 0.0

                m = w.run(T, callback=cb).metrics
                scores.append(m["seconds"])
                rows.append({"push": [ux * self.push, uy * self.push], "seconds": round(m["seconds"], 2)})
        for a, b, wt in self.morphs:
            from synergait.controllers.cpg_reference import CPGReference

            key = ("morph", a)
            ref = self.refs.get(key)
            if ref is None:
                ref = self.refs[key] = CPGReference(style=a)
            w = PhysicsWalker(ref, gains, seed=0, config=WalkerConfig(cpg_style_blend="parameters"))
            wv = np.zeros(len(ref.styles))
            wv[ref.styles.index(a)] = 1.0 - wt
            wv[ref.styles.index(b)] += wt
            w.set_straight_style(wv)
            m = w.run(T).metrics
            scores.append(m["seconds"])
            rows.append({"morph": [a, b, wt], "seconds": round(m["seconds"], 2)})
        return float(np.mean(scores)), rows


def main(argv=None) -> int:
    import cma

    p = argparse.ArgumentParser(prog="python -m synergait.controllers.walker_tuning", description=__doc__.split("\n")[0])
    p.add_argument("--evals", type=int, default=150)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--styles", nargs="+", default=list(STYLES))
    p.add_argument("--speeds", nargs="*", type=float, default=[0.6, 1.4])
    p.add_argument("--push", type=float, default=40.0, help="push impulse [N s], 0: no push rollouts")
    p.add_argument("--push-at", type=float, default=4.0)
    p.add_argument("--morph", nargs="*", default=[], metavar="A:B:W")
    p.add_argument("--speed-weight", type=float, default=4.0)
    p.add_argument("--sigma", type=float, default=0.1)
    p.add_argument("--popsize", type=int, default=10)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--start", default=None, help="gains JSON to start from (default: shipped)")
    p.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE", help="start overrides")
    p.add_argument("--params", nargs="+", default=list(SPACE))
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    start = load_gains(args.start)
    if args.set:
        start = BalanceGains.from_dict({**start.to_dict(), **dict(kv.split("=", 1) for kv in args.set)}, "--set")
    morphs = [(m.split(":")[0], m.split(":")[1], float(m.split(":")[2])) for m in args.morph]
    obj = AllGaitsObjective(args.styles, args.seconds, args.speeds, args.push, args.push_at, morphs, args.speed_weight)
    names = list(args.params)
    lo = np.array([SPACE[k][0] for k in names])
    hi = np.array([SPACE[k][1] for k in names])
    x0 = np.clip((np.array([getattr(start, k) for k in names]) - lo) / (hi - lo), 0.0, 1.0)
    es = cma.CMAEvolutionStrategy(x0, args.sigma, {"bounds": [0.0, 1.0], "popsize": args.popsize,
                                                   "seed": args.seed, "maxfevals": args.evals, "verbose": -9})
    best = (-np.inf, start, None)
    t0 = time.time()
    s0, rows0 = obj(start)
    best = (s0, start, rows0)
    print(f"start score {s0:.3f}", flush=True)
    while not es.stop():
        xs = es.ask()
        fs = []
        for x in xs:
            g = start.with_vector(names, lo + np.asarray(x) * (hi - lo))
            s, rows = obj(g)
            fs.append(-s)
            if s > best[0]:
                best = (s, g, rows)
        es.tell(xs, fs)
        print(f"evals {es.countevals:4d} best-of-gen {-min(fs):7.3f} best {best[0]:7.3f} [{time.time() - t0:6.0f} s]",
              flush=True)
        Path(args.out + ".partial").write_text(json.dumps({"score": best[0], "rollouts": best[2],
                                                           "gains": best[1].to_dict()}, indent=2))
    doc = {"command": ".venv/bin/python -m synergait.controllers.walker_tuning " + " ".join(
        argv if argv is not None else sys.argv[1:]), "score": best[0], "rollouts": best[2], "tuned": names,
        "gains": best[1].to_dict()}
    Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
