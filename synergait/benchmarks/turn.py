"""``synergait bench turn``: a standing physics walker turns on the spot to commanded headings, then walks off.

One rollout per turn angle (``--turns``, degrees, left > 0): the walker starts standing, settles
``--settle`` s, gets ``set_command(yaw=standing heading + angle)`` and has ``--turn-time`` s to turn by pairs
of steps (controllers/standing.py, "Turning on the spot"), then gets its style's speed and walks
``--walk`` s.

Keys per turn (``turns``): ``fell``, ``fall_time_s``; ``turn_time_s`` from the heading command until the pelvis
yaw is within ``--tolerance`` deg of the commanded heading and stays there until the walk command (null if never);
``yaw_error_deg`` at the walk command; ``step_pairs`` turning pairs taken and ``recovery_steps``;
``turn_travel_m`` the pelvis's horizontal distance from the heading command to the walk command (on the
spot: small); ``walk_direction_error_deg`` the direction of the pelvis displacement over the walk's last
half less the commanded heading and ``walk_distance_m`` over the whole walk. ``stayed_up`` and ``turned``
(within the tolerance by the walk command) count the rollouts; ``passed``: every rollout stayed up and
turned. ``realtime_factor``: simulated over wall time, all rollouts.
"""

from __future__ import annotations

import math

from synergait import cli_types as ct
from synergait.angles import wrap

NAME = "turn"
HELP = "stand, turn on the spot to commanded headings (+-45, +-90, 180 deg), walk off: turn time and error"


def add_arguments(p) -> None:
    p.add_argument("--turns", type=ct.real(-180.0, 180.0), nargs="+", default=[45.0, -45.0, 90.0, -90.0, 180.0],
                   metavar="DEG", help="heading changes [deg], left > 0 (default %(default)s)")
    p.add_argument("--clip", type=ct.clip(), default="walk", help="walking style (a model style or a looping clip file)")
    ct.add_bvh_clip_options(p)
    p.add_argument("--settle", type=ct.seconds(0.0), default=1.0, help="standing time before the heading command [s]")
    p.add_argument("--turn-time", type=ct.seconds(1.0), default=30.0, help="time to turn before the walk command [s]")
    p.add_argument("--walk", type=ct.seconds(1.0), default=6.0, help="walking time after the turn [s]")
    p.add_argument("--tolerance", type=ct.real(0.5, 90.0), default=10.0, help="yaw error that counts as turned [deg]")


def check_args(args) -> None:
    """--mapping / --cycle need a BVH --clip."""
    ct.check_bvh_clip_options(args)


def _angle_deg(a: float) -> float:
    return math.degrees(wrap(float(a)))


def turn_and_walk(walker, turn_deg: float, settle_s: float, turn_s: float, walk_s: float, tolerance_deg: float) -> dict:
    """One rollout of the module docstring on ``walker`` (one character, started standing)."""
    import numpy as np

    if settle_s > 0:
        walker.run(settle_s)
    target = float(walker.standing.heading[0]) + math.radians(turn_deg)
    p0 = walker.pelvis_pos()[0, :2].copy()
    t_cmd = walker.t
    walker.set_command(yaw=target)
    within_since = None
    for _ in range(int(round(turn_s / walker.dt))):
        walker.step()
        if walker.fell[0]:
            break
        if abs(_angle_deg(float(walker.pelvis_yaw()[0]) - target)) <= tolerance_deg:
            within_since = walker.t if within_since is None else within_since
        else:
            within_since = None
    out = {"turn_deg": turn_deg, "fell": bool(walker.fell[0]), "fall_time_s": None,
           "turn_time_s": None if within_since is None else round(within_since - t_cmd, 2),
           "yaw_error_deg": round(_angle_deg(float(walker.pelvis_yaw()[0]) - target), 2),
           "step_pairs": int(walker.standing.turns[0]), "recovery_steps": int(walker.standing.recoveries[0]),
           "turn_travel_m": round(float(np.hypot(*(walker.pelvis_pos()[0, :2] - p0))), 3),
           "walk_direction_error_deg": None, "walk_distance_m": None}
    if not out["fell"]:
        walker.set_command(yaw=target, speed=walker.caps.speed_mps)
        start = walker.pelvis_pos()[0, :2].copy()
        r = walker.run(walk_s)
        if r.fell[0]:
            out["fell"] = True
        else:
            half = r.pelvis[0, -1, :2] - r.pelvis[0, len(r.time) // 2, :2]
            out["walk_direction_error_deg"] = round(_angle_deg(math.atan2(half[1], half[0]) - target), 2)
            out["walk_distance_m"] = round(float(np.hypot(*(r.pelvis[0, -1, :2] - start))), 3)
    if out["fell"]:
        out["fall_time_s"] = round(float(walker.fall_time[0]), 2)
    return out


def run(args) -> dict:
    import time

    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import PhysicsWalker

    ref, gains = make_reference("cpg", args.clip, **ct.bvh_clip_options(args)), load_gains()
    rows, sim = [], 0.0
    t0 = time.perf_counter()
    for deg in args.turns:
        w = PhysicsWalker(ref, gains, start="standing", seed=0)
        rows.append(turn_and_walk(w, float(deg), args.settle, args.turn_time, args.walk, args.tolerance))
        sim += w.t
    wall = time.perf_counter() - t0
    stayed = sum(not r["fell"] for r in rows)
    turned = sum(not r["fell"] and abs(r["yaw_error_deg"]) <= args.tolerance for r in rows)
    return {"clip": args.clip, "settle_s": args.settle, "turn_time_s": args.turn_time, "walk_s": args.walk,
            "tolerance_deg": args.tolerance, "turns": rows, "n_turns": len(rows), "stayed_up": stayed,
            "turned": turned, "passed": stayed == turned == len(rows),
            "realtime_factor": round(sim / max(wall, 1e-9), 2)}


def format_text(r: dict) -> str:
    lines = [f"turning on the spot ({r['clip']}; {r['turn_time_s']:g} s to turn, then walk {r['walk_s']:g} s): "
             f"{r['stayed_up']} of {r['n_turns']} stayed up, {r['turned']} turned within {r['tolerance_deg']:g} deg: "
             f"{'PASSED' if r['passed'] else 'FAILED'}"]
    for t in r["turns"]:
        if t["fell"]:
            lines.append(f"  {t['turn_deg']:+7.1f} deg: FELL at {t['fall_time_s']:.2f} s")
            continue
        tt = "never" if t["turn_time_s"] is None else f"{t['turn_time_s']:.2f} s"
        lines.append(f"  {t['turn_deg']:+7.1f} deg: turned in {tt} ({t['step_pairs']} step pairs, "
                     f"{t['recovery_steps']} recovery steps, error {t['yaw_error_deg']:+.1f} deg, moved "
                     f"{t['turn_travel_m']:.2f} m), walked {t['walk_distance_m']:.2f} m at "
                     f"{t['walk_direction_error_deg']:+.1f} deg off the heading")
    return "\n".join(lines)
