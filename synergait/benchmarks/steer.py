"""``synergait bench steer``: heading and speed commands to the physics walker.

Schedule (default 60 s): straight for 5 s; heading +90 deg (left) at 5 s; back to 0 deg (a 90 deg
right turn) at 25 s; speed 0.7x the clip's at 40 s and 1.3x at 50 s. Turning morphs the straight
walk with the turn clips (``turn_left0``, ``turn_right1``), blended in by the heading error; with
``--reference cpg`` the live synergy CPG morphs its own straight and turn styles (eq. 5.4) per
character instead.

Figures: ``fell``; ``heading_rmse_deg`` -- walking direction (COM displacement over one gait cycle)
against the rate-limited heading command, after the first cycle; ``heading_rmse_vs_target_deg``
-- the same against the raw command; ``speed_ratio_error`` -- mean over the two speed segments of
``|measured / commanded - 1|`` (measured over each segment's last 6 s).
"""

from __future__ import annotations

import numpy as np

from synergait import cli_types as ct

from synergait.angles import wrap

NAME = "steer"
HELP = "heading (90 deg left, then right) and speed (0.7x, 1.3x) commands for 60 s"


def add_arguments(p) -> None:
    p.add_argument("--gains", type=ct.input_file("balance gains file", text=True), default=None, help="balance gains JSON (default: shipped)")
    p.add_argument("--reference", choices=("clip", "cpg"), default="cpg",
                   help="gait targets: the live synergy CPG (default) or the clips' splines")
    p.add_argument("--seconds", type=ct.seconds(0.5), default=60.0)
    p.add_argument("--turn-left", type=ct.clip(), default="turn_left0")
    p.add_argument("--turn-right", type=ct.clip(), default="turn_right1")
    p.add_argument("--no-morph", action="store_true",
                   help="turn by the heading command alone (no turn clips), at the walker's max turn rate")


def check_args(args) -> None:
    """A bad gains file is reported before any rollout (GainsFileError names the file and key)."""
    if args.gains:
        from synergait.controllers.balance import read_gains_file

        read_gains_file(args.gains)


def schedule(t: float, T: float, v0: float):
    """(heading [rad], speed [m/s]) commanded at time t of a run of length T (60 s default layout)."""
    f = T / 60.0
    heading = np.pi / 2 if 5 * f <= t < 25 * f else 0.0
    speed = v0 * (0.7 if 40 * f <= t < 50 * f else 1.3 if t >= 50 * f else 1.0)
    return heading, speed


def run(args) -> dict:
    from synergait.controllers.balance import load_gains
    from synergait.controllers.physics import PhysicsWalker
    from synergait.controllers.reference import ClipReference, MorphReference
    from synergait.learning import mocap

    if getattr(args, "reference", "cpg") == "cpg":
        from synergait.controllers.cpg_reference import make_reference

        ref = make_reference("cpg", "walk")
    else:
        refs = [ClipReference(mocap.load_clip(n)) for n in ("walk", args.turn_left, args.turn_right)]
        ref = refs[0] if getattr(args, "no_morph", False) else MorphReference(refs)
    w = PhysicsWalker(ref, load_gains(args.gains), seed=0)
    v0 = ref.speed_mps
    T = args.seconds
    log = {"t": [], "com": [], "cmd": [], "target": [], "speed": []}
    pel = w.idx[0].body["pelvis"]

    def cb(wk):
        log["t"].append(wk.t)
        log["com"].append(wk.data.subtree_com[pel][:2].copy())
        log["cmd"].append(float(wk.yaw_cmd[0]))
        log["target"].append(float(wk.yaw_target[0]))
        log["speed"].append(float(wk.speed_cmd[0]))
        h, v = schedule(wk.t, T, v0)
        wk.set_command(yaw=h, speed=v)

    w.set_command(yaw=0.0, speed=v0)
    r = w.run(T, callback=cb)
    t = np.array(log["t"])
    com = np.array(log["com"])
    win = max(1, int(round(ref.period_s / w.dt)))
    out = {"fell": bool(r.fell[0]), "fall_time_s": None if not r.fell[0] else float(r.fall_time[0]),
           "seconds": float(t[-1]) if len(t) else 0.0, "reference": getattr(args, "reference", "cpg"),
           "turn_clips": [args.turn_left, args.turn_right]}
    if len(t) > win + 1:
        disp = com[win:] - com[:-win]
        direction = np.arctan2(disp[:, 1], disp[:, 0])  # (T - win,)
        mid = np.arange(win, len(t)) - win // 2  # the window's centre
        cmd = np.array(log["cmd"])[mid]
        tgt = np.array(log["target"])[mid]
        e1 = np.degrees(wrap(direction - cmd))
        e2 = np.degrees(wrap(direction - tgt))
        out["heading_rmse_deg"] = float(np.sqrt(np.mean(e1 ** 2)))
        out["heading_rmse_vs_target_deg"] = float(np.sqrt(np.mean(e2 ** 2)))
        # heading reached after the left turn
        i25 = np.searchsorted(t, 25.0 * T / 60.0) - 1
        out["heading_at_25s_deg"] = float(np.degrees(direction[max(0, min(i25 - win, len(direction) - 1))]))
        errs = []
        f = T / 60.0
        for lo, hi, ratio in ((40 * f, 50 * f, 0.7), (50 * f, 60 * f, 1.3)):
            a, b = np.searchsorted(t, hi - 6 * f), np.searchsorted(t, hi) - 1
            if b > a and t[-1] >= hi - 0.011:
                v = np.linalg.norm(com[b] - com[a]) / (t[b] - t[a])
                out[f"speed_{ratio}x_mps"] = float(v)
                errs.append(abs(v / (ratio * v0) - 1.0))
        out["speed_ratio_error"] = float(np.mean(errs)) if len(errs) == 2 else None
    return out


def format_text(r: dict) -> str:
    lines = [f"steering ({r['seconds']:.1f} s, turn clips {', '.join(r['turn_clips'])}): "
             + ("FELL at %.2f s" % r["fall_time_s"] if r["fell"] else "stayed up")]
    for k in ("heading_rmse_deg", "heading_rmse_vs_target_deg", "heading_at_25s_deg", "speed_0.7x_mps",
              "speed_1.3x_mps", "speed_ratio_error"):
        if r.get(k) is not None:
            lines.append(f"  {k:28s} {r[k]:.3f}")
    return "\n".join(lines)
