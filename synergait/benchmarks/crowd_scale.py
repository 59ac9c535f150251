"""``synergait bench crowd_scale``: real-time factor of a kinematic crowd (thesis ch. 6 scale).

N characters (default 200) in a lock-step crowd behind one leader, kinematic mode at 60 Hz: per
tick the full scenario loop runs -- neighbour lists, heading dynamics (eq. 5.7-5.11, predictive
term on), speed modulation, style morph, the synergy CPG (RK4 of every oscillator, Osc1 coupling
through the leader graph, phase-plane maps, synthesis) and the stance-foot propagation with
forward kinematics. Reported: the best (minimum over ``--repeats``) wall-clock time per tick and
the real-time factor ``dt / tick`` (target >= 1 on one core); the process CPU time per tick of
the same run beside it.
"""

from __future__ import annotations

import os
import time

import numpy as np

from synergait import cli_types as ct

NAME = "crowd_scale"
HELP = "real-time factor of N kinematic characters (CPG + navigation + propagation) at 60 Hz"


def add_arguments(parser) -> None:
    parser.add_argument("--characters", type=ct.integer(1, 100000), default=200)
    parser.add_argument("--ticks", type=ct.integer(1, 10**6), default=120)
    parser.add_argument("--repeats", type=ct.integer(1, 1000), default=3)
    parser.add_argument("--dt", type=ct.real(0.0, 0.1, lo_open=True), default=1.0 / 60.0)


def run(args) -> dict:
    import warnings

    from synergait.controllers import coupling as cpl
    from synergait.controllers.scenarios import World, load_scenario, scenario_model

    # the full heading dynamics; steering by morph on the shipped anechoic model
    cfg = load_scenario("lockstep").changed(**{"dt": float(args.dt), "nav.gain_pcoll": 5.0, "nav.gain_avoid": 1.0,
                                               "nav.avoid_weight": 1.0})
    n = int(args.characters)
    per_row = int(np.ceil(np.sqrt(n)))
    i = np.arange(n)
    start = np.stack([-1.5 * (i // per_row), 1.5 * (i % per_row - (per_row - 1) / 2.0)], 1)
    model = scenario_model(cfg)
    rng = np.random.default_rng(0)
    w = World(model, start, np.zeros(n), cfg, styles=[cfg.model.gaits[0]],
              phase0=rng.uniform(-np.pi, np.pi, n))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w.cpg.set_coupling(cpl.leader_group(n - 1, 0.05, 1.0, "ring"))
    goal = start + [1000.0, 0.0]
    for _ in range(10):
        w.step(goal)
    best = None
    for _ in range(args.repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(args.ticks):
            w.step(goal)
        r = ((time.perf_counter() - t0) / args.ticks, (time.process_time() - c0) / args.ticks)
        best = r if best is None or r[0] < best[0] else best
    tick, cpu = best
    return {"characters": n, "tick_us": tick * 1e6, "cpu_tick_us": cpu * 1e6, "dt_s": args.dt,
            "realtime_factor": args.dt / tick, "target_realtime_factor": 1.0,
            "passed": bool(args.dt / tick >= 1.0), "ticks": args.ticks, "repeats": args.repeats,
            "model": {"method": model.method, "sources": int(model.source_periodic.sum())},
            "steering": cfg.nav.steering,
            "threads_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")
                            if os.environ.get(k)}}


def format_text(r: dict) -> str:
    return (f"{r['characters']} kinematic characters at {1 / r['dt_s']:.0f} Hz: {r['tick_us']:.0f} us/tick "
            f"(CPU {r['cpu_tick_us']:.0f} us), real-time factor {r['realtime_factor']:.2f} "
            f"(target >= 1: {r['passed']})")
