"""``synergait bench stop_go``: a physics walker under random stop / go commands, as a crowd or an animator gives them.

One rollout per schedule (``--schedules``, 16; schedule ``k`` draws from a generator seeded ``--seed + k``): the
walker walks 4-5 s, then alternates a stop (``set_command(speed=0)``) held 0.3-3 s and a go held 0.5-4 s; each go
turns the heading by up to +-``--heading-change`` deg (29) from the last and asks for 0.6-1.0 of the style's speed,
for ``--seconds`` s (30) in all. A go can come in the middle of a stop's last steps or of a turn on the spot, a
stop in a gait initiation's first steps: the transitions a lone stop (``bench stop``) never shows.

``--walker crowd`` walks the physics crowd's walker (``PhysicsLimits``: its outer loops, turn styles and stride,
emotion_groups' configuration), ``--styles`` blends straight styles (``walk=0.5 walk_forward=0.5``, crowd walker
only) as the crowd's style contagion does.

Keys per schedule (``rollouts``): ``schedule``, ``fell``, ``fall_time_s``, ``commands`` (stop and go commands
given), ``turn_pairs`` (turning pairs on the spot), ``recovery_steps``, ``last_commands`` (the last four
``[time_s, "stop"|"go"]`` before the end or the fall). ``fallen`` counts the rollouts that fell; ``passed``:
none did. ``realtime_factor``: simulated over wall time, all rollouts. ``--video FILE.mp4`` (with ``--schedules
1``) renders the rollout (tracking camera; 1.5 s on after a fall), to see what a fall looks like: ``--seed K``
picks the schedule.
"""

from __future__ import annotations

import math

from synergait import cli_types as ct

NAME = "stop_go"
HELP = "random stop / go commands with heading changes (16 schedules of 30 s): rollouts that fell"
#: [s] a video goes on this long after a fall
FALL_VIDEO_S = 1.5


def add_arguments(p) -> None:
    p.add_argument("--schedules", type=ct.integer(1, 10000), default=16, help="rollouts (default %(default)s)")
    p.add_argument("--seed", type=ct.integer(0, 2**31 - 1), default=0, help="first schedule's seed (default %(default)s)")
    p.add_argument("--seconds", type=ct.seconds(5.0), default=30.0, help="length of each rollout [s]")
    p.add_argument("--heading-change", type=ct.real(0.0, 90.0), default=29.0,
                   help="largest heading change at a go command [deg] (default %(default)s)")
    p.add_argument("--clip", type=ct.clip(), default="walk", help="walking style (a model style or a looping clip file)")
    ct.add_bvh_clip_options(p)
    p.add_argument("--walker", choices=("shipped", "crowd"), default="shipped",
                   help="the shipped walker or the physics crowd's walker configuration")
    p.add_argument("--styles", type=ct.assignment(), nargs="+", default=None, metavar="STYLE=W",
                   help="straight style weights of the crowd walker, e.g. walk=0.5 walk_forward=0.5")
    p.add_argument("--video", type=ct.output_file(".mp4"), default=None,
                   help="render the rollout to this MP4 file (with --schedules 1)")
    p.add_argument("--fps", type=ct.integer(5, 240), default=30, help="video frame rate (default %(default)s)")
    p.add_argument("--size", type=ct.size(640, 480), default="480x360", help="video WIDTHxHEIGHT (default %(default)s)")


def _style_weights(pairs) -> dict:
    """``--styles`` (``STYLE=W`` strings, numbers checked by the option's type) as {style: weight}."""
    from synergait.errors import UsageError

    out = {}
    for pair in pairs:
        name, _, w = pair.partition("=")
        if float(w) < 0.0:
            raise UsageError(f"--styles {pair}: a weight must not be negative")
        out[name] = out.get(name, 0.0) + float(w)
    if sum(out.values()) <= 0.0:
        raise UsageError(f"--styles {' '.join(pairs)}: the weights sum to 0")
    return out


def check_args(args) -> None:
    from synergait.errors import UsageError

    ct.check_bvh_clip_options(args)

    if args.video is None and (args.fps != 30 or args.size != "480x360"):
        raise UsageError("--fps / --size need --video")
    if args.video and args.schedules != 1:
        raise UsageError("--video renders one rollout: give --schedules 1 (--seed picks it)")
    if args.styles is not None:
        if args.walker != "crowd":
            raise UsageError("--styles blends the crowd walker's straight styles: give --walker crowd")
        _style_weights(args.styles)


def make_walker(args):
    """The walker of one rollout (one character, walking)."""
    import numpy as np

    from synergait.controllers.cpg_reference import CPGReference, make_reference
    from synergait.controllers.physics import PhysicsWalker

    if args.walker == "shipped":
        from synergait.controllers.balance import load_gains

        return PhysicsWalker(make_reference("cpg", args.clip, **ct.bvh_clip_options(args)), load_gains(), seed=0)
    from synergait.controllers.cpg import CPGError
    from synergait.controllers.crowd_physics import PhysicsLimits, crowd_gains, crowd_walker_config
    from synergait.errors import UsageError

    lim = PhysicsLimits()
    weights = _style_weights(args.styles) if args.styles else {args.clip: 1.0}
    straight = list(dict.fromkeys([args.clip] + list(weights)))
    try:
        ref = CPGReference(style=args.clip, styles=tuple(dict.fromkeys(straight + list(lim.turn_styles))),
                           coupling_k=lim.intra_k_min)
    except CPGError as exc:  # a style name of --styles (or --clip) the model does not have
        option = f"--styles {' '.join(args.styles)}" if args.styles else f"--clip {args.clip}"
        raise UsageError(f"{option}: {exc}") from None
    w = PhysicsWalker(ref, crowd_gains(lim.stance_ankle_roll_free), seed=0,
                      config=crowd_walker_config(lim, "emotion_groups"))
    if args.styles:
        total = sum(weights.values())
        w.set_straight_style(np.array([weights.get(s, 0.0) / total for s in ref.styles]))
    return w


def stop_go(walker, seconds: float, rng, heading_change_rad: float, callback=None) -> dict:
    """One rollout of the module docstring on ``walker`` (one character, walking); ``rng`` draws the schedule;
    ``callback(walker)`` after every tick."""
    speed = float(walker.caps.speed_mps)
    yaw = float(walker.pelvis_yaw()[0])
    t_next = 4.0 + float(rng.uniform(0.0, 1.0))
    stopped = False
    commands = []
    while walker.t < seconds and not walker.fell[0]:
        if walker.t >= t_next:
            stopped = not stopped
            if stopped:
                walker.set_command(speed=0.0)
                t_next = walker.t + float(rng.uniform(0.3, 3.0))
            else:
                yaw += float(rng.uniform(-heading_change_rad, heading_change_rad))
                walker.set_command(yaw=yaw, speed=speed * float(rng.uniform(0.6, 1.0)))
                t_next = walker.t + float(rng.uniform(0.5, 4.0))
            commands.append([round(walker.t, 2), "stop" if stopped else "go"])
        walker.step()
        if callback is not None:
            callback(walker)
    fell = bool(walker.fell[0])
    out = {"fell": fell, "fall_time_s": round(float(walker.fall_time[0]), 2) if fell else None,
           "commands": len(commands), "turn_pairs": int(walker.standing.turns[0]),
           "recovery_steps": int(walker.standing.recoveries[0]), "last_commands": commands[-4:]}
    if fell and callback is not None:  # a video shows the fall to its end (the keys are those at the fall)
        for _ in range(int(round(FALL_VIDEO_S / walker.dt))):
            walker.step()
            callback(walker)
    return out


def run(args) -> dict:
    import sys
    import time

    import numpy as np

    if args.video:  # before mujoco is imported: the GL backend is chosen at import
        from synergait.render import ensure_backend, ensure_ffmpeg

        ensure_backend()
        ensure_ffmpeg()
    rows, sim = [], 0.0
    t0 = time.perf_counter()
    for k in range(args.schedules):
        w = make_walker(args)
        row = {"schedule": args.seed + k}
        draw = (args.seconds, np.random.default_rng(args.seed + k), math.radians(args.heading_change))
        if args.video:
            from synergait.render import walker_video

            with walker_video(w, args.video, args.size, args.fps) as frame:
                row.update(stop_go(w, *draw, callback=frame))
            print(f"wrote {args.video}", file=sys.stderr)
        else:
            row.update(stop_go(w, *draw))
        rows.append(row)
        sim += w.t
        state = f"FELL at {row['fall_time_s']:.2f} s" if row["fell"] else "up"
        print(f"[stop_go] schedule {k + 1}/{args.schedules}: {state}", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    fallen = sum(r["fell"] for r in rows)
    styles = None if args.styles is None else _style_weights(args.styles)
    return {"clip": args.clip, "walker": args.walker, "styles": styles, "seconds": args.seconds,
            "heading_change_deg": args.heading_change, "seed": args.seed, "rollouts": rows,
            "n_rollouts": len(rows), "fallen": fallen, "passed": fallen == 0,
            "realtime_factor": round(sim / max(wall, 1e-9), 2), **({"video": args.video} if args.video else {})}


def format_text(r: dict) -> str:
    blend = "" if not r["styles"] else ", styles " + " ".join(f"{k}={v:g}" for k, v in r["styles"].items())
    lines = [f"stop / go ({r['clip']}, {r['walker']} walker{blend}; "
             f"{r['n_rollouts']} schedules of {r['seconds']:g} s): {r['fallen']} fell: "
             f"{'PASSED' if r['passed'] else 'FAILED'}"]
    for row in r["rollouts"]:
        state = f"FELL at {row['fall_time_s']:.2f} s" if row["fell"] else "up"
        lines.append(f"  schedule {row['schedule']}: {state} ({row['commands']} commands, {row['turn_pairs']} "
                     f"turning pairs, {row['recovery_steps']} recovery steps)")
    return "\n".join(lines)
