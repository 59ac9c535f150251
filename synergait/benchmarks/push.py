"""``synergait bench push``: the largest pelvis push the physics walker recovers from, by direction.

The character walks ``--before`` seconds, then a constant horizontal force acts on the pelvis for
0.2 s (the benchmark's disturbance, applied through ``xfrc_applied``; the controller itself never
touches the root), then it must stay up for ``--after`` seconds. The impulse [N s] is searched by
bisection per direction (forward, backward, left, right in the heading frame).
"""

from __future__ import annotations

import numpy as np

from synergait import cli_types as ct

NAME = "push"
HELP = "largest recovered pelvis impulse (0.2 s push) per direction"
DIRECTIONS = {"forward": (1.0, 0.0), "backward": (-1.0, 0.0), "left": (0.0, 1.0), "right": (0.0, -1.0)}
PUSH_S = 0.2


def add_arguments(p) -> None:
    p.add_argument("--clip", type=ct.clip(), default="walk")
    p.add_argument("--reference", choices=("clip", "cpg"), default="cpg",
                   help="gait targets: the live synergy CPG (default) or the clip spline")
    p.add_argument("--gains", type=ct.input_file("balance gains file", text=True), default=None, help="balance gains JSON (default: shipped)")
    p.add_argument("--before", type=ct.seconds(0.5), default=4.0, help="walking time before the push [s]")
    p.add_argument("--after", type=ct.seconds(0.5), default=4.0, help="time it must stay up after the push [s]")
    p.add_argument("--max-impulse", type=ct.real(0.0, 10000.0, lo_open=True), default=100.0, help="search ceiling [N s]")
    p.add_argument("--iterations", type=ct.integer(1, 30), default=6, help="bisection steps per direction")
    p.add_argument("--directions", nargs="+", default=list(DIRECTIONS), choices=list(DIRECTIONS))


def check_args(args) -> None:
    """A bad gains file is reported before any rollout (GainsFileError names the file and key)."""
    if args.gains:
        from synergait.controllers.balance import read_gains_file

        read_gains_file(args.gains)


def survives(ref, gains, impulse: float, direction, before: float, after: float) -> bool:
    from synergait.controllers.physics import PhysicsWalker

    w = PhysicsWalker(ref, gains, seed=0)
    pel = w.idx[0].body["pelvis"]
    force = impulse / PUSH_S
    ux, uy = direction
    c, s = np.cos(w.yaw_cmd[0]), np.sin(w.yaw_cmd[0])
    f_world = force * np.array([c * ux - s * uy, s * ux + c * uy, 0.0])
    t0, t1 = before, before + PUSH_S

    def push(wk):
        # force for the ticks whose start lies in [t0, t1)
        nxt = wk.t
        wk.data.xfrc_applied[pel, :3] = f_world if t0 - 1e-9 <= nxt < t1 - 1e-9 else 0.0

    r = w.run(before + PUSH_S + after, callback=push)
    return not bool(r.fell[0])


def run(args) -> dict:
    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import make_reference

    ref = make_reference(args.reference, args.clip)
    gains = load_gains(args.gains)
    out = {"clip": args.clip, "reference": args.reference, "push_s": PUSH_S, "before_s": args.before, "after_s": args.after,
           "walks_unpushed": survives(ref, gains, 0.0, (1.0, 0.0), args.before, args.after),
           "max_impulse_Ns": {}}
    for name in args.directions:
        d = DIRECTIONS[name]
        if not out["walks_unpushed"]:
            out["max_impulse_Ns"][name] = 0.0
            continue
        if survives(ref, gains, args.max_impulse, d, args.before, args.after):
            out["max_impulse_Ns"][name] = args.max_impulse
            continue
        lo, hi = 0.0, args.max_impulse
        for _ in range(args.iterations):
            mid = 0.5 * (lo + hi)
            if survives(ref, gains, mid, d, args.before, args.after):
                lo = mid
            else:
                hi = mid
        out["max_impulse_Ns"][name] = round(lo, 2)
    out["min_over_directions_Ns"] = min(out["max_impulse_Ns"].values()) if out["max_impulse_Ns"] else 0.0
    return out


def format_text(r: dict) -> str:
    lines = [f"push recovery ({r['clip']}; {r['push_s']} s push after {r['before_s']} s walking, "
             f"{r['after_s']} s to recover)"]
    if not r["walks_unpushed"]:
        lines.append("  the walker falls even without a push")
    for k, v in r["max_impulse_Ns"].items():
        lines.append(f"  {k:9s} {v:6.1f} N s")
    return "\n".join(lines)
