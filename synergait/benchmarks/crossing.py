"""``synergait bench crossing``: collision-free crossing of kinematic crowds (thesis ch. 5.2.1 navigation).

Two scenarios, kinematic mode (agents are discs with a heading, a speed and a step cycle; see
:mod:`synergait.controllers.crowd`):

* ``circle``: N agents evenly on a circle of radius 6 m, each walking to the antipodal point.
* ``groups``: two groups of N/2 in rows (1.5 m apart) 12 m apart, walking head-on through each
  other and re-forming on the far side.

Reported per scenario: collisions (disc overlaps, body radius 0.25 m: centre distance below
0.5 m, counted once per pair and contact episode), minimum centre separation, agents arrived
(within 0.5 m of the goal; arrived agents leave the scene), the largest time ratio (arrival time
over the straight-line time at the nominal 1.3 m/s) and path-length ratios. The run stops when all
have arrived or after 3x the straight-line time.
"""

from __future__ import annotations

import time

from synergait import cli_types as ct

NAME = "crossing"
HELP = "antipodal-circle and head-on-groups crossing of N kinematic agents (collisions, arrivals, time ratio)"


def add_arguments(parser) -> None:
    parser.add_argument("--agents", type=ct.integer(2, 1000), default=16, help="number of agents N (default: %(default)s)")
    parser.add_argument("--scenarios", type=ct.choice_list(("circle", "groups")), default="circle,groups", help="comma-separated (default: %(default)s)")
    parser.add_argument("--time-factor", type=ct.real(1.0, 100.0), default=3.0,
                        help="stop after this multiple of the straight-line time (default: %(default)s)")


def run(args) -> dict:
    from synergait.controllers.crowd import CrowdParams, simulate_crossing

    params = CrowdParams()
    out = {"agents": args.agents, "body_radius_m": params.body_radius, "nominal_speed_mps": params.speed,
           "dt_s": params.dt, "speed_modulation": True}
    ok = True
    for sc in [s.strip() for s in args.scenarios.split(",") if s.strip()]:
        t0 = time.perf_counter()
        crowd_run, m = simulate_crossing(sc, args.agents, params, time_factor=args.time_factor, record_every=1)
        m["wall_s"] = time.perf_counter() - t0
        m["ticks"] = int(round(m["duration_s"] / params.dt))
        m["passed"] = bool(m["collisions"] == 0 and m["arrived"] == m["agents"] and m["time_ratio"] is not None
                           and m["time_ratio"] <= 2.0)
        ok = ok and m["passed"]
        out[sc] = m
    out["passed"] = ok
    return out


def format_text(r: dict) -> str:
    lines = [f"crossing, {r['agents']} agents, body radius {r['body_radius_m']} m, nominal {r['nominal_speed_mps']:.2f} m/s"]
    for sc in ("circle", "groups"):
        if sc in r:
            m = r[sc]
            lines.append(f"  {sc}: collisions {m['collisions']}, min separation {m['min_separation_m']:.2f} m, "
                         f"arrived {m['arrived']}/{m['agents']}, time ratio max {m['time_ratio'] or float('inf'):.2f} "
                         f"(mean {m['mean_time_ratio'] or float('nan'):.2f}), path ratio max {m['path_ratio']:.2f}, "
                         f"{m['wall_s']:.2f} s wall")
    lines.append("  passed (no collision, all arrived within 2x straight time): " + str(r["passed"]))
    return "\n".join(lines)
