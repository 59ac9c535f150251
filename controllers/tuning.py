"""Offline tuning of the balance gains over headless rollouts: CMA-ES (pycma) with the rollouts on Ray.

    synergait tune --evals 400 --seconds 12 --out tune.jsonl --gains-out synergait/data/balance_gains.json
    nice -n 10 .venv/bin/python -m synergait.controllers.tuning --evals 400 --seconds 12 \\
        --out synergait/data/balance_gains.json   # the same, --out naming the gains file

Each candidate is a :class:`BalanceGains` (the parameters in :data:`SPACE`, searched in
bound-normalised coordinates, starting from ``--start`` or the shipped file); its score is the mean
over ``--seeds`` rollouts (init noise on hinge velocities) of

    time upright [s] + 0.5 x distance walked along the heading [m]
    - w x |mean speed / reference speed - 1| (rollouts that did not fall; w = --speed-weight, 4)

plus one rollout per ``--push`` (a pelvis push), ``--turn`` (heading commands; + 2 x the fraction of
the last turn achieved) and ``--speed`` (a speed command; time upright - w x the relative speed
error over the last 4 s). ``--reference cpg`` (default) rolls out on the live synergy CPG, ``clip`` on
the clip spline. :class:`Objective` is the one adapter from parameters to :func:`evaluate`;
:func:`tune` runs pycma's ask/tell over it, one Ray task per candidate (:mod:`.sweeps`), each
evaluation a JSON line of the results file as it finishes, resumable with ``--resume``; the best
candidate is written with the command that produced it and its score (``--gains-out``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from synergait.angles import wrap
from synergait.controllers import sweeps
from synergait.controllers.balance import BalanceGains, load_gains
from synergait.controllers.sweeps import LocalBackend, Outcome, ResultsFile, ResultsFileError, Sweep, Task, make_backend

# name: (low, high): the one search-space table, for `synergait tune` and the all-gaits tuner (walker_tuning)
SPACE: dict[str, tuple[float, float]] = {
    "torso_kp_pitch": (150.0, 2500.0),
    "torso_kd_pitch": (10.0, 250.0),
    "torso_kp_roll": (200.0, 2500.0),
    "torso_kd_roll": (10.0, 250.0),
    "torso_kp_yaw": (50.0, 1200.0),
    "torso_kd_yaw": (5.0, 120.0),
    "torso_yaw_max": (8.0, 80.0),
    "lean": (-0.2, 0.25),
    "lat_offset": (-0.05, 0.12),
    "vf_kv_sag": (0.0, 30.0),
    "vf_kd_lat": (0.0, 60.0),
    "vf_kv_lat": (0.0, 30.0),
    "stance_hip_kv": (0.0, 60.0),
    "weight_support": (0.0, 1.0),
    "swing_foot_flat": (0.0, 1.0),
    "swing_blend_s": (0.01, 0.3),
    "stance_ankle_pitch": (-0.2, 0.2),
    "swing_knee_lift": (-0.45, 0.1),
    "ip_sag": (0.3, 1.6),
    "ip_lat": (0.3, 2.5),
    "sag_offset": (-0.2, 0.2),
    "step_width": (0.0, 0.15),  # a gains file holds step_width >= 0 (its schema)
    "swing_track": (0.2, 1.6),
    "swing_yaw_world": (0.0, 1.0),
    "ip_speed_gain": (-0.4, 0.4),
    "speed_ki": (-1.0, 1.0),
    "stance_yaw_servo": (0.0, 1.0),
    "turn_placement": (0.0, 2.0),
    "step_speed_ff": (-0.3, 0.3),
    "swing_knee_fade": (0.0, 1.0),
    "swing_height_gain": (0.0, 10.0),
    "swing_clearance": (0.03, 0.15),
    "lean_speed": (0.0, 0.4),
    # the SIMBICON-mode (joint-space placement) gains, searched only by the older rounds
    "cd_sag": (0.0, 1.5),
    "cv_sag": (0.0, 1.0),
    "cd_lat": (0.0, 2.0),
    "cv_lat": (0.0, 1.5),
}
IP_PARAMS = [k for k in SPACE if k not in ("cd_sag", "cv_sag", "cd_lat", "cv_lat")]


def pusher(walker, t0: float, impulse_xy, duration: float = 0.2):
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
            achieved = 0.0 if m["fell"] else max(0.0, 1.0 - abs(wrap(yaw_walked - final))
                                                 / max(abs(final - prev), 1e-9))
            s = m["seconds"] + 0.25 * m["distance_m"] + 2.0 * achieved
            scores.append(s)
            metrics.append({"turn": turn, "seconds": round(m["seconds"], 3), "fell": m["fell"],
                            "heading_deg": round(float(np.degrees(yaw_walked)), 1)})
            continue
        w = PhysicsWalker(ref, gains, seed=seed, init_noise=init_noise if seed else 0.0)
        r = w.run(seconds, callback=pusher(w, push[0], push[1:]) if push else None)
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


@dataclass(frozen=True)
class RolloutSettings:
    """How one candidate is rolled out and scored (the arguments of :func:`evaluate` besides the gains)."""

    seconds: float = 10.0
    seeds: tuple = (0,)
    init_noise: float = 0.3
    clip: str = "walk"
    reference: str = "cpg"
    pushes: tuple = ()
    turns: tuple = ()
    speeds: tuple = ()
    speed_weight: float = 4.0


@dataclass(frozen=True)
class Objective:
    """The adapter between the optimiser and the rollouts: ``params`` (gain name -> value, the tuned
    subset) over the ``start`` gains (a :meth:`BalanceGains.to_dict`) -> ``(score, metrics)``.

    One evaluation is :meth:`parts` rollouts (speed commands, seeds, pushes, turns: the order of
    :func:`evaluate`), each run by :meth:`run_part` (one Ray task per rollout) and combined by
    :meth:`combine` into exactly what :func:`evaluate` returns for all of them at once (the mean score,
    the rollouts' metrics in order). Picklable (it travels to the Ray workers); each worker process
    keeps its gait references cached."""

    start: dict
    settings: RolloutSettings = RolloutSettings()

    def gains(self, params: dict) -> BalanceGains:
        return BalanceGains.from_dict({**self.start, **params}, "tuning parameters")

    def parts(self, params: dict | None = None) -> list[dict]:
        st = self.settings
        parts = [{"speed": list(v)} for v in st.speeds] + [{"seed": int(v)} for v in st.seeds] + \
            [{"push": list(v)} for v in st.pushes] + [{"turn": list(v)} for v in st.turns]
        if not parts:
            raise ValueError("the objective has no rollouts: give --seeds (or --push / --turn / --speed)")
        return parts

    def run_part(self, params: dict, part: dict) -> Outcome:
        st = self.settings
        one = lambda key: [tuple(part[key])] if key in part else []  # noqa: E731
        score, rollouts = evaluate(self.gains(params), st.seconds, [part["seed"]] if "seed" in part else [],
                                   st.init_noise, clip=st.clip, pushes=one("push"), turns=one("turn"),
                                   speed_weight=st.speed_weight, reference=st.reference, speeds=one("speed"))
        return Outcome(score, {"rollouts": rollouts})

    @staticmethod
    def combine(outcomes) -> Outcome:
        return Outcome(float(np.mean([o.score for o in outcomes])),
                       {"rollouts": [r for o in outcomes for r in o.metrics["rollouts"]]})

    def __call__(self, params: dict, seed=None) -> Outcome:
        return self.combine([self.run_part(params, part) for part in self.parts(params)])


class TuneResult(NamedTuple):
    best: dict  # the best row (eval, params, seed, score, metrics, ...)
    rows: list  # every row, in eval order
    evaluated: int  # evaluations run by this call
    resumed: int  # evaluations read back from the results file


def default_names(start: BalanceGains) -> list[str]:
    """The parameters tuned when ``--params`` is not given: those the start's placement mode uses."""
    if start.ip_placement:
        names = IP_PARAMS
    else:
        names = [k for k in SPACE if k not in IP_PARAMS or k in ("cd_sag",)] + \
            [k for k in SPACE if k in IP_PARAMS and k not in ("ip_sag", "ip_lat", "sag_offset", "step_width",
                                                              "swing_track")]
    return list(dict.fromkeys(names))


def optimiser_name() -> str:
    import cma

    return f"pycma {cma.__version__}"


def tune(objective: Objective, names, evals: int, seed: int = 1, sigma0: float = 0.15, popsize: int = 12,
         backend=None, results: ResultsFile | None = None, progress: bool = True) -> TuneResult:
    """Maximise ``objective`` over the gains ``names`` by CMA-ES (pycma), ``evals`` evaluations in all.

    Search space: each gain's :data:`SPACE` bounds mapped to [0, 1]; the optimiser samples freely,
    every candidate is clipped to [0, 1] before it is rolled out and the unclipped sample is what the
    optimiser is told (the bounds handling of the hand-written CMA-ES this replaces). Eval 0 is the
    start point; generation g's candidate i is eval ``1 + g * popsize + i``; a generation is
    evaluated in parallel on ``backend`` (default: this process) and told once all of it is in; a last
    partial generation is evaluated but not told. Randomness: ``numpy.random.default_rng(seed)``
    feeds pycma's sampler (pycma's own seeding of ``numpy.random`` is off), so the run depends on
    ``seed`` and the scores only. With ``results`` resumed, recorded evaluations are replayed into
    the optimiser's ask/tell instead of being run again: the resumed run continues the same sequence.
    """
    import cma

    names = list(names)
    if evals < 1:
        raise ValueError(f"--evals {evals}: at least 1 evaluation (the start point)")
    space = getattr(objective, "space", None) or SPACE  # an objective over other gains brings its bounds
    unknown = [n for n in names if n not in space]
    if unknown:
        raise ValueError(f"--params: {', '.join(unknown)} not tunable (tunable: {', '.join(space)})")
    lo = np.array([space[k][0] for k in names])
    hi = np.array([space[k][1] for k in names])
    x0 = np.clip((np.array([objective.start[k] for k in names]) - lo) / (hi - lo), 0.0, 1.0)
    rng = np.random.default_rng(seed)
    es = cma.CMAEvolutionStrategy(x0, sigma0, {
        "seed": np.nan, "randn": lambda *shape: rng.standard_normal(shape), "popsize": int(popsize),
        "bounds": [None, None], "verbose": -9, "verb_log": 0, "verb_disp": 0, "maxfevals": np.inf})
    lam = es.popsize
    config = {"objective": objective, "names": names, "seed": seed, "sigma0": sigma0, "popsize": lam,
              "optimiser": "pycma"}

    def task(eid: int, x) -> Task:
        xc = np.clip(x, 0.0, 1.0)
        params = {k: float(v) for k, v in zip(names, lo + xc * (hi - lo))}
        return Task(eid, params, list(objective.settings.seeds), {"x": [float(v) for v in x]})

    backend = backend if backend is not None else LocalBackend()
    with Sweep(objective, backend, results, config=config, total=evals, progress=progress, desc="tune") as sweep:
        pending = [task(0, x0)]  # the start point rides along with the first generation
        next_id = 1
        while next_id < evals or pending:
            X = es.ask() if next_id < evals else []
            k = min(lam, evals - next_id) if next_id < evals else 0
            gen = [task(next_id + i, X[i]) for i in range(k)]
            rows = sweep.run(pending + gen)
            pending = []
            next_id += k
            if k == lam:
                es.tell(X, [-rows[t.eval]["score"] if rows[t.eval]["score"] is not None else 1e12 for t in gen])
        rows = [sweep.rows[i] for i in range(evals)]
        evaluated, resumed = sweep.evaluated, sweep.resumed
    best = max(rows, key=lambda r: (r["score"] if r["score"] is not None else -np.inf, -r["eval"]))
    return TuneResult(best, rows, evaluated, resumed)


def add_arguments(p, out_is_results: bool = True) -> None:
    """Options of ``synergait tune`` (and, with ``out_is_results=False``, of ``python -m ...tuning``,
    whose ``--out`` is the best-gains file and ``--results`` the evaluations)."""
    from synergait import cli_types as ct

    p.add_argument("--evals", type=ct.integer(1, 10 ** 7), default=300,
                   help="evaluations in all, the start point included (default: %(default)s)")
    p.add_argument("--seconds", type=ct.seconds(0.1), default=10.0, help="length of each rollout [s] (default: %(default)s)")
    p.add_argument("--seeds", type=ct.seed, nargs="+", default=[0], help="rollout seeds (init noise) per candidate")
    p.add_argument("--init-noise", type=ct.nonneg_float, default=0.3)
    p.add_argument("--sigma", type=ct.positive_float, default=0.15,
                   help="CMA-ES step size in bound-normalised coordinates (default: %(default)s)")
    p.add_argument("--popsize", type=ct.integer(2, 100000), default=12)
    p.add_argument("--rng", type=ct.seed, default=1, help="CMA-ES seed")
    p.add_argument("--clip", type=ct.clip(), default="walk")
    p.add_argument("--reference", choices=("clip", "cpg"), default="cpg",
                   help="gait reference of the rollouts: the clip's spline or the live synergy CPG")
    p.add_argument("--start", type=ct.input_file("balance gains file", text=True), default=None,
                   help="JSON gains file to start from (default: the shipped one)")
    p.add_argument("--params", nargs="+", choices=list(SPACE), default=None, metavar="NAME",
                   help="parameters to tune (default: all that the start's placement mode uses)")
    p.add_argument("--push", type=_numbers("push", 3), nargs="+", default=[], metavar="T:JX:JY",
                   help="extra rollouts with a 0.2 s pelvis push at T [s] of impulse (JX, JY) [N s], heading frame")
    p.add_argument("--turn", type=_numbers("turn", 2, pairs=True), nargs="+", default=[], metavar="T:DEG",
                   help="extra rollouts with a heading command of DEG degrees from T [s]; T1:DEG1:T2:DEG2... "
                        "for a sequence of commands")
    p.add_argument("--speed", type=_numbers("speed", 2), nargs="+", default=[], metavar="T:RATIO",
                   help="extra rollouts with a speed command of RATIO x the reference speed from T [s], scored "
                        "by upright time minus --speed-weight x the relative speed error over the last 4 s")
    p.add_argument("--speed-weight", type=ct.nonneg_float, default=4.0,
                   help="score penalty per unit of |mean speed / reference speed - 1|")
    p.add_argument("--set", type=_assignment, nargs="+", default=[], metavar="NAME=VALUE",
                   help="override start gains (applied after --start)")
    sweeps.add_arguments(p, out_help="JSON-lines file of the evaluations" if out_is_results else
                         "best gains JSON file")
    if out_is_results:
        p.add_argument("--gains-out", type=ct.output_file(".json"), default=None, metavar="GAINS.json",
                       help="also write the best gains, with the command and its rollouts (loadable by --gains)")
    else:
        p.add_argument("--results", type=ct.output_file(), default=None, metavar="FILE.jsonl",
                       help="JSON-lines file of the evaluations")


def _numbers(what: str, count: int, pairs: bool = False):
    """Argument type: ``count`` finite numbers joined by ':' (with ``pairs``, any even number >= 2)."""
    import argparse

    def parse(text: str) -> str:
        parts = text.split(":")
        ok = (len(parts) >= 2 and len(parts) % 2 == 0) if pairs else len(parts) == count
        if not ok or not all(_is_float(v) for v in parts):
            want = "T:DEG pairs of finite numbers" if pairs else f"{count} finite numbers"
            raise argparse.ArgumentTypeError(f"must be {want} separated by ':', got {text!r}")
        return text

    parse.__name__ = what
    return parse


def _assignment(text: str) -> str:
    """Argument type of --set: ``NAME=VALUE``, a balance gain and a finite number."""
    import argparse
    from dataclasses import fields

    name, eq, value = text.partition("=")
    known = [f.name for f in fields(BalanceGains)]
    if not eq or name not in known or not _is_float(value):
        raise argparse.ArgumentTypeError(f"must be NAME=VALUE with a balance gain NAME and a finite VALUE, got {text!r}")
    return text


def check_arguments(args) -> None:
    """UsageError for --resume without a results file; a bad --start gains file (GainsFileError)
    is reported before any rollout."""
    from synergait import cli_types as ct

    ct.requires(args, "resume", "out" if hasattr(args, "gains_out") else "results", "the results file to continue")
    if args.start:
        from synergait.controllers.balance import read_gains_file

        read_gains_file(args.start)


def _is_float(text: str) -> bool:
    try:
        return bool(np.isfinite(float(text)))
    except ValueError:
        return False


def _floats(items) -> tuple:
    return tuple(tuple(float(v) for v in s.split(":")) for s in items)


def run_args(args, command: str) -> dict:
    """Run the tune the parsed ``args`` describe; returns the JSON-ready summary (see ``synergait tune``)."""
    start = load_gains(args.start)
    if args.set:
        start = BalanceGains.from_dict({**start.to_dict(), **dict(kv.split("=", 1) for kv in args.set)}, "--set")
    names = list(dict.fromkeys(args.params)) if args.params else default_names(start)
    settings = RolloutSettings(seconds=float(args.seconds), seeds=tuple(int(s) for s in args.seeds),
                               init_noise=float(args.init_noise), clip=args.clip, reference=args.reference,
                               pushes=_floats(args.push), turns=_floats(args.turn), speeds=_floats(args.speed),
                               speed_weight=float(args.speed_weight))
    objective = Objective(start.to_dict(), settings)
    if hasattr(args, "gains_out"):  # synergait tune: --out is the evaluations
        results_path, gains_out = args.out, args.gains_out
    else:  # python -m synergait.controllers.tuning: --out is the gains file
        results_path, gains_out = args.results, args.out
    if args.resume and not results_path:
        raise ResultsFileError("--resume needs the results file to continue (synergait tune: --out FILE.jsonl; "
                               "python -m synergait.controllers.tuning: --results FILE.jsonl)")
    results = ResultsFile(results_path, resume=args.resume) if results_path else None
    t0 = time.perf_counter()
    try:
        with make_backend(args.workers, args.address) as backend:
            res = tune(objective, names, args.evals, seed=args.rng, sigma0=args.sigma, popsize=args.popsize,
                       backend=backend, results=results, progress=not args.no_progress)
            info = {"backend": backend.name, "workers": backend.workers, "address": backend.address}
    finally:
        if results is not None:
            results.close()
    best = res.best
    summary = {**info, "optimiser": optimiser_name(), "evals": len(res.rows), "evaluated": res.evaluated,
               "resumed": res.resumed, "seconds": settings.seconds, "wall_s": round(time.perf_counter() - t0, 3),
               "out": None if results_path is None else str(results_path), "tuned": names,
               "best": {"eval": best["eval"], "score": best["score"], "params": best["params"]}}
    if gains_out:
        history = []
        if args.start:
            prev = json.loads(Path(args.start).read_text())
            history = list(prev.get("history", [])) + ([prev["command"]] if "command" in prev else [])
        doc = {"command": command, "history": history, "optimiser": summary["optimiser"],
               "results": None if results_path is None else str(results_path),
               "eval": best["eval"], "score": best["score"], "rollouts": best["metrics"]["rollouts"],
               "clip": settings.clip, "reference": settings.reference, "seconds": settings.seconds, "tuned": names,
               "gains": objective.gains(best["params"]).to_dict()}
        from synergait.output import write_json

        write_json(gains_out, doc)
        summary["gains_out"] = str(gains_out)
    return summary


def main(argv=None) -> int:
    """``python -m synergait.controllers.tuning``: ``synergait tune`` with ``--out`` naming the best-gains file."""
    from synergait.errors import UsageError
    from synergait.output import to_json

    p = argparse.ArgumentParser(prog="python -m synergait.controllers.tuning", description=__doc__.split("\n")[0])
    add_arguments(p, out_is_results=False)
    args = p.parse_args(argv)
    try:
        check_arguments(args)
    except UsageError as exc:
        p.error(str(exc))
    argv = argv if argv is not None else sys.argv[1:]
    command = "nice -n 10 .venv/bin/python -m synergait.controllers.tuning " + " ".join(
        a if " " not in a else repr(a) for a in argv)
    print(to_json(run_args(args, command), what="tune summary"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
