"""``synergait bench speed``: commanded walking speeds on the physics walker.

For each ratio of the style's reference speed (default 0.6, 0.8, 1.0, 1.2, 1.4) the walker starts in
``--clip``'s style with the speed command ``ratio x reference speed`` (cadence and stride, the CPG's amplitude, each x sqrt(ratio),
the foot placement's speed feedback, all corrected by the walker's speed loop, ``WalkerConfig.speed_loop_*`` /
``stride_*``) and walks ``--seconds`` (20 s); the measured speed
is the pelvis's horizontal path length over the last ``--window`` seconds (10 s) divided by that time.
``max_ratio_error`` is the largest ``|measured / commanded - 1|`` (1.0 for a run that fell).
"""

from __future__ import annotations

import numpy as np

NAME = "speed"
HELP = "commanded speed ratios 0.6-1.4: measured pelvis path speed over the last 10 s"
RATIOS = (0.6, 0.8, 1.0, 1.2, 1.4)


def add_arguments(p) -> None:
    from synergait import cli_types as ct

    p.add_argument("--clip", type=ct.clip(), default="walk", help="starting style (a model style or a looping clip file)")
    ct.add_bvh_clip_options(p)
    p.add_argument("--reference", choices=("clip", "cpg"), default="cpg")
    p.add_argument("--gains", type=ct.input_file("balance gains file", text=True), default=None,
                   help="balance gains JSON (default: shipped)")
    p.add_argument("--ratios", nargs="+", type=ct.real(0.0, 3.0, lo_open=True), default=list(RATIOS))
    p.add_argument("--seconds", type=ct.seconds(0.5), default=20.0)
    p.add_argument("--window", type=ct.seconds(0.1), default=10.0, help="measurement window at the end [s]")


def check_args(args) -> None:
    """The window lies inside the run; a bad gains file is reported before any rollout; --mapping / --cycle
    need a BVH --clip."""
    from synergait import cli_types as ct
    from synergait.errors import UsageError

    ct.check_bvh_clip_options(args)
    if args.window > args.seconds:
        raise UsageError(f"--window {args.window} s is longer than --seconds {args.seconds} s")
    if args.gains:
        from synergait.controllers.balance import read_gains_file

        read_gains_file(args.gains)


def path_speed(pelvis: np.ndarray, dt: float, window: float) -> float:
    """Horizontal path speed [m/s] of a pelvis track (T, 3) sampled every dt over its last ``window`` s."""
    k = min(len(pelvis) - 1, int(round(window / dt)))
    seg = np.diff(pelvis[-k - 1:, :2], axis=0)
    return float(np.linalg.norm(seg, axis=1).sum() / max(k * dt, 1e-9))


def run(args) -> dict:
    from synergait import cli_types as ct
    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import PhysicsWalker

    ref = make_reference(args.reference, args.clip, **ct.bvh_clip_options(args))
    gains = load_gains(args.gains)
    out = {"clip": args.clip, "reference": args.reference, "reference_speed_mps": float(ref.speed_mps),
           "seconds": args.seconds, "window_s": args.window, "ratios": {}}
    errors = []
    for ratio in args.ratios:
        w = PhysicsWalker(ref, gains, seed=0)
        cmd = ratio * ref.speed_mps
        w.set_command(speed=cmd)
        r = w.run(args.seconds)
        fell = bool(r.fell[0])
        v = path_speed(r.pelvis[0], w.dt, args.window) if not fell else float("nan")
        err = 1.0 if fell else abs(v / cmd - 1.0)
        errors.append(err)
        out["ratios"][f"{ratio:g}"] = {"fell": fell, "fall_time_s": None if not fell else float(r.fall_time[0]),
                                       "commanded_mps": round(cmd, 4),
                                       "measured_mps": None if fell else round(v, 4),
                                       "ratio_error": round(err, 4)}
    out["max_ratio_error"] = float(max(errors)) if errors else None
    out["falls"] = int(sum(v["fell"] for v in out["ratios"].values()))
    return out


def format_text(r: dict) -> str:
    lines = [f"commanded speeds ({r['clip']}, reference {r['reference_speed_mps']:.3f} m/s, {r['seconds']:.0f} s, "
             f"measured over the last {r['window_s']:.0f} s)"]
    for k, v in r["ratios"].items():
        meas = "FELL at %.2f s" % v["fall_time_s"] if v["fell"] else f"{v['measured_mps']:.3f} m/s"
        lines.append(f"  {k:>4}x  commanded {v['commanded_mps']:.3f} m/s  measured {meas}")
    lines.append(f"  max ratio error {r['max_ratio_error']:.3f}")
    return "\n".join(lines)
