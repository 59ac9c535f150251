"""``synergait bench stop``: walk, stop on a speed-0 command, stand, walk on again (physics walker).

The walker walks ``--walk`` seconds (10), gets ``set_command(speed=0)``, stands ``--stand`` seconds (10)
and gets the style's own speed again for ``--restart`` seconds (10) (controllers/standing.py: the
step in progress ends, a closing step brings the feet side by side, standing balance; gait
initiation by a weight shift onto the first stance foot).

Keys: ``fell``; ``stop_time_s`` from the stop command until both feet are down (touch sensors above the
walker's contact threshold) and the pelvis's horizontal speed is below 0.05 m/s (null if never);
``standing_drift_m`` the pelvis's horizontal path length from then until the restart command;
``restart_distance_m`` the pelvis's horizontal distance from the restart command to the end.
``required`` states the issue's bounds (no fall, stop <= 3 s, drift <= 0.05 m, restart >= 5 m) and
``passed`` whether this run meets them. ``--video FILE.mp4`` renders the run (tracking camera).

``--stop-at T1 T2 ...``: one walk / stop / stand / walk rollout per stop moment ``T`` [s into the walk]
instead of ``--walk`` (a stop must hold wherever in the step cycle it is commanded); ``moments`` holds
each rollout's keys (with ``stop_at_s`` and the gait phase and step progress at the command),
``stayed_up`` how many did not fall, ``passed_moments`` how many meet the bounds, and ``passed``
whether all do.
"""

from __future__ import annotations

import sys


from synergait import cli_types as ct

NAME = "stop"
HELP = "walk 10 s, stop (speed 0), stand 10 s, walk 10 s: stop time, standing drift, restart distance"
REQUIRED = {"stop_time_s": 3.0, "standing_drift_m": 0.05, "restart_distance_m": 5.0}


def add_arguments(p) -> None:
    p.add_argument("--clip", type=ct.clip(), default="walk", help="walking style (a model style or a looping clip file)")
    ct.add_bvh_clip_options(p)
    p.add_argument("--reference", choices=("clip", "cpg"), default="cpg",
                   help="gait targets: the live synergy CPG (default) or the clip spline")
    p.add_argument("--gains", type=ct.input_file("balance gains file", text=True), default=None,
                   help="balance gains JSON (default: shipped)")
    p.add_argument("--walk", type=ct.seconds(0.5), default=10.0, help="walking time before the stop command [s]")
    p.add_argument("--stop-at", type=ct.seconds(0.5), nargs="+", default=None, metavar="T",
                   help="stop moments [s into the walk]: one rollout each (replaces --walk)")
    p.add_argument("--stand", type=ct.seconds(0.5), default=10.0, help="time from the stop to the restart command [s]")
    p.add_argument("--restart", type=ct.seconds(0.5), default=10.0, help="walking time after the restart command [s]")
    p.add_argument("--video", type=ct.output_file(".mp4"), default=None, help="render the run to this MP4 file")
    p.add_argument("--fps", type=ct.integer(5, 240), default=30, help="video frame rate (default %(default)s)")
    p.add_argument("--size", type=ct.size(640, 480), default="480x360", help="video WIDTHxHEIGHT (default %(default)s)")


def check_args(args) -> None:
    """A bad gains file is reported before any rollout; --fps / --size need --video; --mapping / --cycle a BVH
    --clip."""
    from synergait.errors import UsageError

    ct.check_bvh_clip_options(args)

    if args.video is None and (args.fps != 30 or args.size != "480x360"):
        raise UsageError("--fps / --size need --video")
    if args.stop_at and args.video:
        raise UsageError("--video renders one rollout: not with --stop-at")
    if args.gains:
        from synergait.controllers.balance import read_gains_file

        read_gains_file(args.gains)


def stop_and_restart(walker, walk_s: float, stand_s: float, restart_s: float, speed: float | None = None,
                     callback=None) -> dict:
    """:func:`synergait.controllers.standing.stop_and_restart` plus the issue's bounds (``required``) and
    whether this run meets them (``passed``)."""
    from synergait.controllers.standing import stop_and_restart as rollout

    out = rollout(walker, walk_s, stand_s, restart_s, speed=speed, callback=callback)
    fell = out["fell"]
    ok = (not fell and out["stop_time_s"] is not None and out["stop_time_s"] <= REQUIRED["stop_time_s"]
          and out["standing_drift_m"] <= REQUIRED["standing_drift_m"]
          and out["restart_distance_m"] is not None and out["restart_distance_m"] >= REQUIRED["restart_distance_m"])
    out["required"] = {"fell": False, "stop_time_s_max": REQUIRED["stop_time_s"],
                       "standing_drift_m_max": REQUIRED["standing_drift_m"],
                       "restart_distance_m_min": REQUIRED["restart_distance_m"]}
    out["passed"] = bool(ok)
    return out


def stop_moments(make_walker, moments, stand_s: float, restart_s: float) -> dict:
    """:func:`stop_and_restart` once per stop moment (``make_walker()`` a fresh walker each): ``moments``
    (per rollout: ``stop_at_s``, the gait phase and step progress at the command, and its keys),
    ``stayed_up``, ``passed_moments`` and ``passed`` (every moment meets the bounds)."""
    rows = []
    for t in moments:
        walker = make_walker()
        at = {}

        def note(wk, k_cmd=int(round(float(t) / walker.dt))):
            if wk.ticks == k_cmd:  # the tick before the command's: the state it is commanded in
                sp, st = wk.ref.strike_phase, ("left", "right")[int(wk.stance[0])]
                half = (sp[("right", "left")[int(wk.stance[0])]] - sp[st]) % 1.0
                at["phase"] = round(float(wk.phase[0] % 1.0), 3)
                at["step_progress"] = round(float((wk.phase[0] - wk.step_start[0]) / half), 3)

        r = stop_and_restart(walker, float(t), stand_s, restart_s, callback=note)
        rows.append({"stop_at_s": float(t), "phase_at_command": at.get("phase"),
                     "step_progress_at_command": at.get("step_progress"),
                     **{k: r[k] for k in ("fell", "fall_time_s", "stop_time_s", "standing_drift_m",
                                          "restart_distance_m", "mode_at_end", "passed")}})
    return {"moments": rows, "stayed_up": sum(not r["fell"] for r in rows),
            "passed_moments": sum(r["passed"] for r in rows), "n_moments": len(rows),
            "passed": all(r["passed"] for r in rows)}


def run(args) -> dict:
    import time

    if args.video:  # before mujoco is imported: the GL backend is chosen at import
        from synergait.render import ensure_backend, ensure_ffmpeg

        ensure_backend()
        ensure_ffmpeg()
    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import PhysicsWalker

    ref, gains = make_reference(args.reference, args.clip, **ct.bvh_clip_options(args)), load_gains(args.gains)
    if args.stop_at:
        t0 = time.perf_counter()
        walkers = []

        def make():
            walkers.append(PhysicsWalker(ref, gains, seed=0))
            return walkers[-1]

        out = stop_moments(make, args.stop_at, args.stand, args.restart)
        wall = time.perf_counter() - t0
        return {"clip": args.clip, "reference": args.reference, "stand_s": args.stand, "restart_s": args.restart,
                "required": {"fell": False, "stop_time_s_max": REQUIRED["stop_time_s"],
                             "standing_drift_m_max": REQUIRED["standing_drift_m"],
                             "restart_distance_m_min": REQUIRED["restart_distance_m"]}, **out,
                "realtime_factor": round(sum(w.t for w in walkers) / max(wall, 1e-9), 2)}
    walker = PhysicsWalker(ref, gains, seed=0)
    t0 = time.perf_counter()
    if args.video:
        from synergait.render import walker_video

        with walker_video(walker, args.video, args.size, args.fps) as frame:
            out = stop_and_restart(walker, args.walk, args.stand, args.restart, callback=frame)
        print(f"wrote {args.video}", file=sys.stderr)
        out["video"] = args.video
    else:
        out = stop_and_restart(walker, args.walk, args.stand, args.restart)
    wall = time.perf_counter() - t0
    out = {"clip": args.clip, "reference": args.reference, **out,
           "realtime_factor": round(walker.t / max(wall, 1e-9), 2)}
    return out


def format_text(r: dict) -> str:
    def num(v, fmt, unit):
        return "never" if v is None else format(v, fmt) + " " + unit

    if "moments" in r:
        lines = [f"stops at {r['n_moments']} moments ({r['clip']}; stand {r['stand_s']:g} s, walk {r['restart_s']:g} s): "
                 f"{r['stayed_up']} stayed up, {r['passed_moments']} met the bounds: {'PASSED' if r['passed'] else 'FAILED'}"]
        for m in r["moments"]:
            state = f"FELL at {m['fall_time_s']:.2f} s" if m["fell"] else "stayed up"
            lines.append(f"  stop at {m['stop_at_s']:6.2f} s (step {m['step_progress_at_command'] or 0:4.2f}): {state}, "
                         f"stop {num(m['stop_time_s'], '.2f', 's')}, drift {num(m['standing_drift_m'], '.3f', 'm')}, "
                         f"restart {num(m['restart_distance_m'], '.2f', 'm')}")
        return "\n".join(lines)
    state = f"FELL at {r['fall_time_s']:.2f} s" if r["fell"] else "stayed up"
    return "\n".join([
        f"stop and restart ({r['clip']}; walk {r['walk_s']:g} s, stand {r['stand_s']:g} s, walk {r['restart_s']:g} s): "
        f"{state}, {'PASSED' if r['passed'] else 'FAILED'}",
        f"  stop time        {num(r['stop_time_s'], '.2f', 's')} (required <= {REQUIRED['stop_time_s']:g} s)",
        f"  standing drift   {num(r['standing_drift_m'], '.3f', 'm')} (required <= {REQUIRED['standing_drift_m']:g} m)",
        f"  restart distance {num(r['restart_distance_m'], '.2f', 'm')} in {r['restart_s']:g} s "
        f"(required >= {REQUIRED['restart_distance_m']:g} m)",
    ])
