"""One gain set for every gait: tune the balance gains on an objective that spans all shipped looping
styles as starting styles, commanded speeds, the CPG's parameter morph and pushes (pycma's CMA-ES).

    .venv/bin/python -m synergait.controllers.walker_tuning --evals 150 --out /tmp/tune/all1.json

Per candidate (each rollout on the live synergy CPG, ``--seconds`` long):

* every style of ``--styles`` as the starting style: time upright - w |path speed / reference - 1|
  - ``--crab-weight`` x |crab| [rad] (the walking direction off the pelvis's, ``crab_deg``: a gain set can
  walk a style 30 deg sideways of where its pelvis points and still score well on speed and time);
* walk at each ``--speeds`` ratio (commanded from the start): time upright - w |v / v_cmd - 1|, v the
  pelvis path speed over the second half;
* walk pushed at ``--push-at`` by ``--push`` N s forward, backward, left, right (0.2 s): time upright;
* each ``--morph A:B:W`` (the CPG's eq. 5.4 parameter morph at weight W of B): time upright.

The score is the mean; the best candidate is written with the command that made it. Clips outside the
shipped set (the DeepMimic motions of ``tests/data``) are never rolled out here: they check that the
gains generalise.

The optimiser is :func:`synergait.controllers.tuning.tune` (pycma's ask/tell, the search space
:data:`tuning.SPACE`, one backend task per rollout: ``--workers N`` runs them on Ray); every
evaluation goes to ``OUT.jsonl`` as it finishes (``--resume`` continues it).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synergait.controllers import tuning
from synergait.controllers.balance import BalanceGains, load_gains
from synergait.controllers.sweeps import Outcome, ResultsFile, make_backend

STYLES = ("walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1")
PUSH_DIRECTIONS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
PUSH_S = 0.2  # duration of a push [s]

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


@dataclass(frozen=True)
class AllGaitsSettings:
    """The rollouts of one candidate (see the module docstring)."""

    styles: tuple = STYLES
    seconds: float = 10.0
    speeds: tuple = (0.6, 1.4)
    push: float = 40.0  # impulse [N s]; 0: no push rollouts
    push_at: float = 4.0  # [s]
    morphs: tuple = ()  # (style A, style B, weight of B)
    speed_weight: float = 4.0
    seeds: tuple = (0,)  # the walker's seed in every rollout (no init noise)
    crab_weight: float = 0.0  # [1/rad] on the style rollouts' |crab|  # the walker's seed in every rollout (no init noise)


_refs: dict = {}  # per process (each Ray worker builds its own): gait references by style / morph


def _reference(key):
    from synergait.controllers.cpg_reference import CPGReference, make_reference

    if key not in _refs:
        _refs[key] = CPGReference(style=key[1]) if isinstance(key, tuple) else make_reference("cpg", key)
    return _refs[key]


@dataclass(frozen=True)
class AllGaitsObjective(tuning.Objective):
    """The all-gaits score as a :func:`tuning.tune` objective (a :class:`tuning.Objective` with other
    rollouts): ``params`` (the tuned gains) over the ``start`` gains -> the mean over :meth:`parts`
    (one rollout each) of :meth:`run_part`."""

    start: dict
    settings: AllGaitsSettings = AllGaitsSettings()

    def parts(self, params: dict | None = None) -> list[dict]:
        st = self.settings
        return [{"style": s} for s in st.styles] + [{"speed": float(r)} for r in st.speeds] + \
            ([{"push": [ux, uy]} for ux, uy in PUSH_DIRECTIONS] if st.push > 0 else []) + \
            [{"morph": [a, b, float(wt)]} for a, b, wt in st.morphs]

    def run_part(self, params: dict, part: dict) -> Outcome:
        from synergait.controllers.physics import PhysicsWalker, WalkerConfig

        st, gains, T = self.settings, self.gains(params), self.settings.seconds
        if "style" in part:
            ref = _reference(part["style"])
            m = PhysicsWalker(ref, gains, seed=0).run(T).metrics
            err = 1.0 if m["fell"] else abs(m["path_speed_mps"] / ref.speed_mps - 1.0)
            crab = m["crab_deg"]
            crab_cost = st.crab_weight * (np.pi / 2 if m["fell"] or crab is None else abs(np.radians(crab)))
            score, row = m["seconds"] - st.speed_weight * err - crab_cost, {
                "style": part["style"], "seconds": round(m["seconds"], 2), "path_speed": round(m["path_speed_mps"], 3),
                "crab_deg": None if crab is None else round(crab, 1)}
        elif "speed" in part:
            walk, ratio = _reference("walk"), part["speed"]
            w = PhysicsWalker(walk, gains, seed=0)
            w.set_command(speed=ratio * walk.speed_mps)
            r = w.run(T)
            m = r.metrics
            v = _path_speed(r.pelvis[0], w.dt, len(r.time) // 2)
            err = 1.0 if m["fell"] else abs(v / (ratio * walk.speed_mps) - 1.0)
            score, row = m["seconds"] - st.speed_weight * err, {"speed": ratio, "seconds": round(m["seconds"], 2),
                                                                 "v": round(v, 3)}
        elif "push" in part:
            ux, uy = part["push"]
            w = PhysicsWalker(_reference("walk"), gains, seed=0)
            m = w.run(T, callback=tuning.pusher(w, st.push_at, (ux * st.push, uy * st.push), PUSH_S)).metrics
            score, row = m["seconds"], {"push": [ux * st.push, uy * st.push], "seconds": round(m["seconds"], 2)}
        else:
            a, b, wt = part["morph"]
            ref = _reference(("morph", a))
            w = PhysicsWalker(ref, gains, seed=0, config=WalkerConfig(cpg_style_blend="parameters"))
            wv = np.zeros(len(ref.styles))
            wv[ref.styles.index(a)] = 1.0 - wt
            wv[ref.styles.index(b)] += wt
            w.set_straight_style(wv)
            m = w.run(T).metrics
            score, row = m["seconds"], {"morph": [a, b, wt], "seconds": round(m["seconds"], 2)}
        return Outcome(float(score), {"rollouts": [row]})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m synergait.controllers.walker_tuning", description=__doc__.split("\n")[0])
    p.add_argument("--evals", type=int, default=150, help="evaluations in all, the start point included")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--styles", nargs="+", default=list(STYLES))
    p.add_argument("--speeds", nargs="*", type=float, default=[0.6, 1.4])
    p.add_argument("--push", type=float, default=40.0, help="push impulse [N s], 0: no push rollouts")
    p.add_argument("--push-at", type=float, default=4.0)
    p.add_argument("--morph", nargs="*", default=[], metavar="A:B:W")
    p.add_argument("--speed-weight", type=float, default=4.0)
    p.add_argument("--crab-weight", type=float, default=0.0,
                   help="cost per rad of a style's walking direction off its pelvis's (crab_deg); 0: not scored")
    p.add_argument("--sigma", type=float, default=0.1)
    p.add_argument("--popsize", type=int, default=10)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--start", default=None, help="gains JSON to start from (default: shipped)")
    p.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE", help="start overrides")
    p.add_argument("--params", nargs="+", choices=list(SPACE), default=list(SPACE), metavar="NAME",
                   help="balance gains to tune (default: all tunable: %(choices)s)")
    p.add_argument("--workers", type=int, default=0, help="Ray workers (0: every rollout in this process)")
    p.add_argument("--address", default=None, help="join a running Ray cluster instead of starting one")
    p.add_argument("--resume", action="store_true", help="continue OUT.jsonl: skip the evaluations it holds")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    if not np.isfinite(args.crab_weight) or args.crab_weight < 0:
        p.error(f"--crab-weight {args.crab_weight:g}: expected a finite number >= 0 (a negative weight rewards the crab)")
    start = load_gains(args.start)
    if args.set:
        start = BalanceGains.from_dict({**start.to_dict(), **dict(kv.split("=", 1) for kv in args.set)}, "--set")
    morphs = tuple((m.split(":")[0], m.split(":")[1], float(m.split(":")[2])) for m in args.morph)
    settings = AllGaitsSettings(tuple(args.styles), float(args.seconds), tuple(args.speeds), float(args.push),
                                float(args.push_at), morphs, float(args.speed_weight),
                                crab_weight=float(args.crab_weight))
    objective = AllGaitsObjective(start.to_dict(), settings)
    names = list(args.params)
    results = ResultsFile(args.out + ".jsonl", resume=args.resume)
    try:
        with make_backend(args.workers, args.address) as backend:
            res = tuning.tune(objective, names, args.evals, seed=args.seed, sigma0=args.sigma, popsize=args.popsize,
                              backend=backend, results=results, progress=not args.no_progress)
    finally:
        results.close()
    best = res.best
    doc = {"command": ".venv/bin/python -m synergait.controllers.walker_tuning " + " ".join(
        argv if argv is not None else sys.argv[1:]), "optimiser": tuning.optimiser_name(),
        "results": args.out + ".jsonl", "eval": best["eval"], "score": best["score"],
        "rollouts": best["metrics"]["rollouts"], "tuned": names, "gains": objective.gains(best["params"]).to_dict()}
    Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
