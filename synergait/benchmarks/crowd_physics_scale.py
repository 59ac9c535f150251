"""``synergait bench crowd_physics_scale``: how the physics crowd's real-time factor falls with the
number of characters, with contacts between their bodies on (issue 12).

For each N in ``--characters`` (default 1 4 16 32): N physics humanoids
(:class:`~synergait.controllers.crowd_physics.PhysicsCrowd`: live synergy CPG, balance feedback,
navigation on the measured positions, MuJoCo contacts between every two characters' bodies) start
in rows of four abreast (``--lateral`` 1.2 m apart, rows ``--row`` 1.6 m apart, random start
phases from ``--seed``) and walk for ``--seconds`` towards goals far ahead, with the folk dance
file's navigation settings. Reported per N: ``realtime_factor`` (simulated / wall time of the
whole loop), ``controller_share`` (the walkers' control time / MuJoCo's stepping time, as in the
crowd JSON), ``navigation_share``, ``wall_s``, ``fallen``, the contacts between characters
(``body_contacts``) and, with ``--compare-off``, the same run with the contacts switched off
(``realtime_factor_contact_off``), and ``mujoco``: MuJoCo alone, CPU time per physics step of the
N-character scene with the contacts on and off (``step_us_contact_on`` / ``_off``, and the collision
detection's part ``collision_us_contact_*``). Then the 16-character folk dance itself with contacts
on for ``--dance-seconds`` (0: skipped; the target is ``realtime_factor`` >= 1): ``folk_dance``.
Wall-clock factors depend on the machine and its load (shared cores): every run also gives
``cpu_realtime_factor`` (simulated time / the process' CPU time), and the run records
``os.cpu_count()`` and the load average.
"""

from __future__ import annotations

import os

import numpy as np

from synergait import cli_types as ct

NAME = "crowd_physics_scale"
HELP = "real-time factor and controller share of N = 1, 4, 16, 32 physics characters with body contacts"


def add_arguments(p) -> None:
    p.add_argument("--characters", type=ct.integer(1, 256), nargs="+", default=[1, 4, 16, 32],
                   help="crowd sizes (default: %(default)s)")
    p.add_argument("--seconds", type=ct.seconds(0.5), default=8.0, help="simulated time per size [s] (default: %(default)s)")
    p.add_argument("--lateral", type=ct.real(0.5, 10.0), default=1.2, help="spacing across a row [m] (default: %(default)s)")
    p.add_argument("--row", type=ct.real(0.5, 10.0), default=1.6, help="spacing between rows [m] (default: %(default)s)")
    p.add_argument("--seed", type=ct.seed, default=0, help="start phases (default: %(default)s)")
    p.add_argument("--compare-off", action="store_true", help="also run each size with the contacts switched off")
    p.add_argument("--dance-seconds", type=ct.real(0.0, 600.0), default=30.0,
                   help="the 16-character folk dance with contacts on, simulated seconds (0: skip; default: %(default)s)")


def layout(n: int, lateral: float, row: float, per_row: int = 4) -> np.ndarray:
    """Start positions (n, 2) [m]: rows of ``per_row`` abreast along y, rows behind each other along -x."""
    i = np.arange(n)
    k = min(per_row, n)
    return np.stack([-row * (i // k), lateral * (i % k - (k - 1) / 2.0)], 1)


def walk(n: int, seconds: float, lateral: float, row: float, seed: int, contact: bool = True) -> dict:
    """One crowd of ``n`` walking ahead; returns its timing and contact figures."""
    from dataclasses import replace

    from synergait.controllers import crowd_physics as cp
    from synergait.controllers import scenarios as sc

    cfg = sc.load_scenario("folk_dance")
    start = layout(n, lateral, row)
    rng = np.random.default_rng(seed)
    phase0 = rng.uniform(0.0, 2.0 * np.pi, n)
    limits = replace(cp.PhysicsLimits(), body_contact=contact)
    crowd = cp.PhysicsCrowd(cfg, start, np.zeros(n), phase0, ["walk"], limits, label=f"scale{n}")
    goal = start + [1000.0, 0.0]
    m = crowd.run(seconds, lambda b: b.step(goal))
    return {k: m[k] for k in ("realtime_factor", "cpu_realtime_factor", "controller_share", "navigation_share", "wall_s",
                              "fallen", "body_contact", "body_contacts", "duration_s")}


def step_cost(n: int, lateral: float, row: float, steps: int = 400, repeats: int = 3) -> dict:
    """MuJoCo alone: CPU time per physics step [us] of the n-character scene (servos at rest, the
    characters settling where they stand) with the contacts between characters on and off (best of
    ``repeats``), and the collision detection's share of it (``mj_collision``)."""
    import time

    import mujoco

    from synergait.mjcf import scene

    out = {}
    for contact in (True, False):
        m, _ = scene.build_scene(n, [scene.Pose(float(x), float(y)) for x, y in layout(n, lateral, row)],
                                 timestep=0.0005, contact=contact)
        d = mujoco.MjData(m)
        mujoco.mj_step(m, d, 200)
        best = col = np.inf
        for _ in range(repeats):
            c = time.process_time()
            mujoco.mj_step(m, d, steps)
            best = min(best, (time.process_time() - c) / steps)
            c = time.process_time()
            for _ in range(steps):
                mujoco.mj_collision(m, d)
            col = min(col, (time.process_time() - c) / steps)
        key = "on" if contact else "off"
        out[f"step_us_contact_{key}"] = best * 1e6
        out[f"collision_us_contact_{key}"] = col * 1e6
    return out


def run(args) -> dict:
    rows = []
    for n in args.characters:
        r = {"characters": int(n), **walk(int(n), args.seconds, args.lateral, args.row, args.seed, True),
             "mujoco": step_cost(int(n), args.lateral, args.row)}
        if args.compare_off:
            off = walk(int(n), args.seconds, args.lateral, args.row, args.seed, False)
            r["realtime_factor_contact_off"] = off["realtime_factor"]
            r["cpu_realtime_factor_contact_off"] = off["cpu_realtime_factor"]
            r["controller_share_contact_off"] = off["controller_share"]
            r["fallen_contact_off"] = off["fallen"]
        rows.append(r)
    out = {"seconds": args.seconds, "layout": {"per_row": 4, "lateral_m": args.lateral, "row_m": args.row},
           "seed": args.seed, "sizes": rows, "cpu_count": os.cpu_count(),
           "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
    if args.dance_seconds > 0:
        from synergait.controllers import crowd_physics as cp

        m = cp.run_crowd("folk_dance", seconds=args.dance_seconds, progress=False)
        out["folk_dance"] = {k: m.get(k) for k in ("characters", "duration_s", "realtime_factor", "cpu_realtime_factor",
                                                   "controller_share",
                                                   "fallen", "collisions", "min_separation_m", "body_contact",
                                                   "body_contacts")}
        out["folk_dance"]["target_realtime_factor"] = 1.0
        out["folk_dance"]["passed"] = bool(m["realtime_factor"] >= 1.0 and m["body_contact"])
    return out


def format_text(r: dict) -> str:
    lines = [f"physics crowd walking ahead, contacts between bodies on, {r['seconds']:g} s per size "
             f"({r['cpu_count']} CPUs, load {r['load_average'][0]:.1f}):" if r["load_average"] else ""]
    for s in r["sizes"]:
        extra = (f" (contacts off {s['realtime_factor_contact_off']:.2f} / CPU {s['cpu_realtime_factor_contact_off']:.2f})"
                 if "realtime_factor_contact_off" in s else "")
        mj = s["mujoco"]
        lines.append(f"  N={s['characters']:>3}: real-time factor {s['realtime_factor']:.2f} (CPU {s['cpu_realtime_factor']:.2f})"
                     f"{extra}, controller share {s['controller_share']:.2f}, {s['fallen']} fell, "
                     f"{s['body_contacts']['pairs_touched']} pairs touched; MuJoCo step {mj['step_us_contact_on']:.0f} us "
                     f"(contacts off {mj['step_us_contact_off']:.0f} us)")
    if "folk_dance" in r:
        f = r["folk_dance"]
        lines.append(f"  folk dance ({f['characters']} characters, {f['duration_s']:g} s): real-time factor "
                     f"{f['realtime_factor']:.2f} (CPU {f['cpu_realtime_factor']:.2f}; target >= 1: {f['passed']}), {f['fallen']} fell, "
                     f"{f['collisions']} body overlaps")
    return "\n".join(lines)
