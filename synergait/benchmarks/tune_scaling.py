"""``synergait bench tune_scaling``: the same seeded CMA-ES evaluations on Ray with 1 and 2 workers.

A gain tune (:func:`synergait.controllers.tuning.tune`, the shipped gains as start, ``--evals``
evaluations of one ``--seconds`` rollout each on the live CPG, CMA-ES seed ``--rng``) runs twice on
a Ray instance started on this machine, once with ``num_cpus=1`` and once with ``num_cpus=2``. The
wall time of each tune is measured from the first submitted task to the last result (Ray's start,
``startup_s``, is reported apart; the workers' first import of MuJoCo and their gait reference build
fall inside the timed part). ``speedup = wall_s["1"] / wall_s["2"]``; ``same_results`` says whether
both runs gave identical rows (they must: one seeded sequence). The rollouts are long enough that
Ray's per-task overhead (milliseconds) does not matter; ``task_s`` is the mean compute time of one
evaluation as measured in the workers (``task_cpu_s`` its CPU time: below ``task_s`` when the
worker waited for a core). ``load_avg`` is the machine's 1-minute load when each run started: on a
busy machine (Linux shares the CPU between sessions, not processes) a second worker adds little.
"""

from __future__ import annotations

import os
import time

from synergait import cli_types as ct

NAME = "tune_scaling"
HELP = "wall time of the same seeded CMA-ES evaluations on Ray with 1 and 2 workers (speedup)"


def add_arguments(p) -> None:
    p.add_argument("--evals", type=ct.integer(1, 100000), default=37, help="evaluations per run (default: %(default)s: the start "
                   "point and three generations of 12)")
    p.add_argument("--seconds", type=ct.seconds(0.5), default=10.0, help="rollout length [s] (default: %(default)s)")
    p.add_argument("--popsize", type=ct.integer(2, 10000), default=12)
    p.add_argument("--sigma", type=ct.real(0.0, 10.0, lo_open=True), default=0.05, help="CMA-ES step size (default: %(default)s)")
    p.add_argument("--rng", type=ct.seed, default=1, help="CMA-ES seed")
    p.add_argument("--reference", choices=("clip", "cpg"), default="cpg")
    p.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")


def run(args) -> dict:
    import ray

    from synergait.controllers import balance, sweeps, tuning

    if ray.is_initialized():
        raise sweeps.BackendError("bench tune_scaling starts its own Ray instances (num_cpus 1, then 2): "
                                  "run it in a process without Ray initialised")
    start = balance.load_gains()
    objective = tuning.Objective(start.to_dict(), tuning.RolloutSettings(seconds=args.seconds,
                                                                         reference=args.reference))
    names = tuning.default_names(start)
    wall, startup, load, task_s, task_cpu_s, rows = {}, {}, {}, {}, {}, {}
    for workers in (1, 2):
        load[str(workers)] = round(os.getloadavg()[0], 2)
        t0 = time.perf_counter()
        with sweeps.RayBackend(workers=workers) as backend:
            startup[str(workers)] = round(time.perf_counter() - t0, 3)
            t1 = time.perf_counter()
            res = tuning.tune(objective, names, args.evals, seed=args.rng, sigma0=args.sigma, popsize=args.popsize,
                              backend=backend, progress=not args.no_progress)
            wall[str(workers)] = round(time.perf_counter() - t1, 3)
        rows[str(workers)] = [{k: v for k, v in r.items() if k not in ("wall_s", "cpu_s", "worker")} for r in res.rows]
        task_s[str(workers)] = round(sum(r["wall_s"] for r in res.rows) / len(res.rows), 4)
        task_cpu_s[str(workers)] = round(sum(r["cpu_s"] for r in res.rows) / len(res.rows), 4)
    return {"backend": "ray", "optimiser": tuning.optimiser_name(), "evals": args.evals, "rollout_s": args.seconds,
            "popsize": args.popsize, "cpus": os.cpu_count(), "wall_s": wall,
            "speedup": round(wall["1"] / wall["2"], 3), "same_results": rows["1"] == rows["2"],
            "startup_s": startup, "task_s": task_s, "task_cpu_s": task_cpu_s, "load_avg": load,
            "best_score": max(r["score"] for r in rows["1"] if r["score"] is not None)}


def format_text(r: dict) -> str:
    return (f"tune scaling on {r['backend']} ({r['evals']} evaluations of one {r['rollout_s']} s rollout, "
            f"{r['optimiser']}): 1 worker {r['wall_s']['1']:.1f} s, 2 workers {r['wall_s']['2']:.1f} s, "
            f"speedup {r['speedup']:.2f} (same results: {r['same_results']}; mean task {r['task_s']['1']:.2f} s; "
            f"load {r['load_avg']['1']} / {r['load_avg']['2']})")
