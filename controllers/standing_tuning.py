"""Tune the standing controller's gains (:class:`~synergait.controllers.standing.StandingGains`) on
stops commanded at several moments of a walk, on :func:`synergait.controllers.tuning.tune`'s engine
(pycma, Ray with ``--workers``, evaluations in ``OUT.jsonl``, ``--resume``).

    .venv/bin/python -m synergait.controllers.standing_tuning --evals 120 --out /tmp/tune/stand.json

One part per ``--stops`` time t: walk ``t`` s (the shipped walking gains), command speed 0, stand
``--stand`` s, walk on ``--restart`` s (:func:`standing.stop_and_restart`). Score per part: a fall
costs 10 less the share of the standing time survived x 5; otherwise minus the standing drift / 0.05 m
x ``--drift-weight`` (0.2), minus the stop time beyond 3 s, minus half the restart distance short of ``--restart-m``.
``--pushes J ...``: one more part per impulse J [N s] and direction (forward, backward, left, right): the
humanoid stands 1 s, a 0.2 s pelvis push (``bench push --standing``'s), 4 s to recover; a fall costs
``--push-weight`` (2), scaled by the share of the 4 s survived.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from synergait.controllers import tuning
from synergait.controllers.pushes import DIRECTIONS, PUSH_S, push_rollout
from synergait.controllers.standing import StandingGains, stop_and_restart
from synergait.controllers.sweeps import Outcome, ResultsFile, make_backend

#: Bounds of the tuned standing gains (the search space, mapped to [0, 1]).
SPACE: dict[str, tuple[float, float]] = {
    "ankle_kp_sag": (0.0, 8.0), "ankle_kd_sag": (0.0, 3.0), "ankle_kp_lat": (0.0, 8.0), "ankle_kd_lat": (0.0, 3.0),
    "ankle_max": (0.05, 0.5), "knee": (-0.5, 0.0), "pelvis_pitch": (-0.2, 0.2), "share_gain": (0.0, 2.0),
    "stance_width": (0.15, 0.3), "step_s": (0.3, 0.7), "step_lift": (0.2, 1.0), "step_support_knee": (-0.6, 0.0),
    "step_track": (0.2, 1.0), "capture_ok": (-0.05, 0.1), "step_max": (0.2, 0.7), "stagger_max": (0.05, 0.3),
    "stop_sag": (0.5, 1.6), "stop_speed_scale": (0.0, 1.0), "close_speed": (0.03, 0.4), "shift_s": (0.2, 1.2),
    "hip_gain": (0.0, 2.0), "recover_margin": (0.0, 0.08), "recover_lat_extra": (0.0, 0.1),
    "knee_blend_s": (0.1, 1.0), "recover_step_s": (0.2, 0.6), "recover_lift": (0.2, 1.0),
    "recover_sag_extra": (0.0, 0.12), "recover_reach": (0.4, 1.0), "recover_min_fraction": (0.4, 0.95),
    "recover_width_max": (0.25, 0.5),
}



@dataclass(frozen=True)
class StopSettings:
    stops: tuple = (5.0, 7.3, 10.0)  # stop commands [s into the walk]
    stand: float = 6.0
    restart: float = 4.0
    restart_m: float = 2.0  # restart distance expected within ``restart`` [m]
    drift_weight: float = 0.2  # score lost per 0.05 m of standing drift
    clip: str = "walk"
    seeds: tuple = (0,)  # (the engine's row field; the rollouts are deterministic)
    pushes: tuple = ()  # impulses [N s] pushed from standing, each in the four directions
    push_weight: float = 2.0  # score lost by a fall after a push


@dataclass(frozen=True)
class StopObjective(tuning.Objective):
    """``params`` (standing gain name -> value) over the ``start`` standing gains -> the mean part score."""

    start: dict
    settings: StopSettings = StopSettings()
    space: dict = None

    def gains(self, params: dict) -> StandingGains:
        return replace(StandingGains(**self.start), **{k: float(v) for k, v in params.items()})

    def parts(self, params: dict | None = None) -> list[dict]:
        return ([{"stop": float(t)} for t in self.settings.stops]
                + [{"push": float(j), "direction": d} for j in self.settings.pushes for d in DIRECTIONS])

    def _push_part(self, params: dict, part: dict) -> Outcome:
        from synergait.controllers.cpg_reference import make_reference
        from synergait.controllers.physics import PhysicsWalker

        walker = PhysicsWalker(make_reference("cpg", self.settings.clip), standing_gains=self.gains(params), seed=0,
                               start="standing")
        t0, after = 1.0, 4.0
        r = push_rollout(walker, part["push"], DIRECTIONS[part["direction"]], t0, after)
        fell = bool(r.fell[0])
        survived = (float(r.fall_time[0]) - t0) / (PUSH_S + after) if fell else 1.0
        score = -self.settings.push_weight * (1.0 - 0.5 * survived) if fell else 0.0
        return Outcome(float(score), {"rollouts": [{"push": part["push"], "direction": part["direction"], "fell": fell,
                                                    "recovery_steps": int(walker.standing.recoveries[0])}]})

    def run_part(self, params: dict, part: dict) -> Outcome:
        if "push" in part:
            return self._push_part(params, part)
        from synergait.controllers.cpg_reference import make_reference
        from synergait.controllers.physics import PhysicsWalker

        st = self.settings
        walker = PhysicsWalker(make_reference("cpg", st.clip), standing_gains=self.gains(params), seed=0)
        r = stop_and_restart(walker, part["stop"], st.stand, st.restart)
        if r["fell"]:
            score = -10.0 + (r["fall_time_s"] - part["stop"]) / st.stand * 5.0
        else:
            score = (-st.drift_weight * min(r["standing_drift_m"] if r["standing_drift_m"] is not None else 1.0, 1.0) / 0.05
                     - max((r["stop_time_s"] if r["stop_time_s"] is not None else st.stand) - 3.0, 0.0)
                     - 0.5 * max(st.restart_m - (r["restart_distance_m"] or 0.0), 0.0))
        return Outcome(float(score), {"rollouts": [{"stop": part["stop"], **{k: r[k] for k in (
            "fell", "fall_time_s", "stop_time_s", "standing_drift_m", "restart_distance_m")}}]})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m synergait.controllers.standing_tuning", description=__doc__.split("\n")[0])
    p.add_argument("--evals", type=int, default=120)
    p.add_argument("--stops", nargs="+", type=float, default=list(StopSettings.stops))
    p.add_argument("--stand", type=float, default=StopSettings.stand)
    p.add_argument("--restart", type=float, default=StopSettings.restart)
    p.add_argument("--drift-weight", type=float, default=StopSettings.drift_weight,
                   help="score lost per 0.05 m of standing drift (default %(default)s)")
    p.add_argument("--pushes", nargs="*", type=float, default=[],
                   help="impulses [N s] pushed from standing in four directions, one part each (default none)")
    p.add_argument("--push-weight", type=float, default=StopSettings.push_weight)
    p.add_argument("--sigma", type=float, default=0.1)
    p.add_argument("--popsize", type=int, default=8)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--params", nargs="+", choices=list(SPACE), default=list(SPACE), metavar="NAME",
                   help="standing gains to tune (default: all tunable: %(choices)s)")
    p.add_argument("--workers", type=int, default=0, help="Ray workers (0: every rollout in this process)")
    p.add_argument("--resume", action="store_true", help="continue OUT.jsonl: skip the evaluations it holds")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    for name, values in (("--stops", args.stops), ("--stand", [args.stand]), ("--restart", [args.restart])):
        if not all(np.isfinite(v) and v > 0 for v in values):
            p.error(f"argument {name}: every value must be a finite number of seconds > 0, got {values}")
    if not all(np.isfinite(v) and v > 0 for v in args.pushes):
        p.error(f"argument --pushes: every value must be a finite impulse > 0 [N s], got {args.pushes}")
    if not (np.isfinite(args.push_weight) and args.push_weight >= 0):
        p.error(f"argument --push-weight: must be a finite number >= 0, got {args.push_weight}")
    objective = StopObjective(asdict(StandingGains()), StopSettings(tuple(args.stops), args.stand, args.restart,
                                                                         drift_weight=args.drift_weight,
                                                                         pushes=tuple(args.pushes),
                                                                         push_weight=args.push_weight),
                              space=SPACE)
    results = ResultsFile(args.out + ".jsonl", resume=args.resume)
    try:
        with make_backend(args.workers, None) as backend:
            res = tuning.tune(objective, list(args.params), args.evals, seed=args.seed, sigma0=args.sigma,
                              popsize=args.popsize, backend=backend, results=results, progress=not args.no_progress)
    finally:
        results.close()
    best = res.best
    gains = objective.gains(best["params"])
    doc = {"command": ".venv/bin/python -m synergait.controllers.standing_tuning " + " ".join(
        argv if argv is not None else sys.argv[1:]), "optimiser": tuning.optimiser_name(), "eval": best["eval"],
        "score": best["score"], "rollouts": best["metrics"]["rollouts"],
        "gains": {f.name: getattr(gains, f.name) for f in fields(StandingGains)}}
    Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
