"""``synergait bench biped``: the servo biped (mjcf/servo_biped.xml) walking in MuJoCo.

For each reference (the biped's own stepping pattern, the humanoid ``walk`` clip retargeted onto
the biped, and the online synergy CPG of the PCA stand-in model, retargeted) and each seed (noise on the initial pose and on the gyro): a ``--seconds`` rollout,
reporting time before a fall, distance, mean speed, lateral drift, heading, foot slip, tracking error
and the real-time factor. Then push recovery on the pattern gait: a force on the torso for 0.1 s at
``--push-at`` s, for each direction, at increasing impulses ``--impulses`` [N s]; the figure is the
largest impulse survived (``--push-seconds`` rollout) below the first one that knocks it over.
"""

from __future__ import annotations

import time

from synergait import cli_types as ct

NAME = "biped"
HELP = "servo biped: 30 s walks (own pattern, retargeted humanoid clip and synergy CPG), push recovery"

DIRECTIONS = {"forward": (1.0, 0.0), "backward": (-1.0, 0.0), "left": (0.0, 1.0), "right": (0.0, -1.0)}


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=ct.seconds(0.5), default=30.0, help="simulated time per walk [s]")
    parser.add_argument("--seeds", type=ct.integer(1, 100), default=3, help="seeds 0..N-1 per reference")
    parser.add_argument("--references", type=ct.choice_list(item=_reference_item), default="pattern,walk,cpg", help="comma-separated: pattern, clip names, cpg (the online synergy CPG, PCA stand-in model)")
    parser.add_argument("--impulses", type=ct.choice_list(item=ct.positive_float), default="0.1,0.2,0.3,0.4,0.6,0.8,1.0,1.5",
                        help="push impulses to try, ascending [N s] (force x 0.1 s)")
    parser.add_argument("--push-at", type=ct.nonneg_float, default=4.0, help="push start [s]")
    parser.add_argument("--push-seconds", type=ct.seconds(0.5), default=8.0, help="rollout length of a push trial [s]")
    parser.add_argument("--no-push", action="store_true", help="skip the push trials")


def _reference_item(text: str) -> str:
    if text in ("pattern", "cpg"):
        return text
    return ct.clip()(text)


def check_args(args) -> None:
    """The push must start within its trial (UsageError names the options)."""
    if not args.no_push and args.push_at >= args.push_seconds:
        raise ct.UsageError(f"--push-at {args.push_at:g} must be < --push-seconds {args.push_seconds:g}")


def run(args) -> dict:
    from synergait.controllers import biped, biped_rollout

    t0 = time.perf_counter()
    walks = {}
    for ref in [r.strip() for r in args.references.split(",") if r.strip()]:
        rows = [biped_rollout.rollout(seconds=args.seconds, seed=s, reference=ref) for s in range(args.seeds)]
        keys = ("seconds", "fell", "distance_m", "forward_m", "lateral_m", "mean_speed_mps", "heading_rad",
                "foot_slip_mps", "tracking_rmse_rad", "realtime_factor")
        walks[ref] = {
            "runs": [{k: r[k] for k in keys} for r in rows],
            "all_stayed_up": all(not r["fell"] for r in rows),
            "min_seconds": min(r["seconds"] for r in rows),
            "mean_distance_m": sum(r["distance_m"] for r in rows) / len(rows),
            "mean_speed_mps": sum(r["mean_speed_mps"] for r in rows) / len(rows),
        }
    pushes = {}
    if not args.no_push:
        levels = [float(x) for x in args.impulses.split(",")]
        duration = 0.1
        for name, (ux, uy) in DIRECTIONS.items():
            survived = 0.0
            first_fall = None
            for imp in levels:
                f = imp / duration
                r = biped_rollout.rollout(seconds=args.push_seconds, seed=0,
                                  push=biped.Push(args.push_at, (f * ux, f * uy, 0.0), duration))
                if r["fell"]:
                    first_fall = imp
                    break
                survived = imp
            pushes[name] = {"survived_N_s": survived, "first_fall_N_s": first_fall}
    return {
        "walks": walks,
        "push_recovery": pushes,
        "seconds": args.seconds,
        "seeds": args.seeds,
        "mass_kg": 3.03,
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def format_text(r: dict) -> str:
    lines = []
    for ref, w in r["walks"].items():
        lines.append(f"{ref}: {'all stayed up' if w['all_stayed_up'] else 'FELL'} ({r['seeds']} seeds, "
                     f"min {w['min_seconds']:.1f} s of {r['seconds']:.0f} s), mean distance "
                     f"{w['mean_distance_m']:.2f} m, mean speed {w['mean_speed_mps']:.3f} m/s")
        for i, run in enumerate(w["runs"]):
            lines.append(f"  seed {i}: {run['seconds']:.1f} s, {run['distance_m']:.2f} m, lateral {run['lateral_m']:+.2f} m, "
                         f"heading {run['heading_rad']:+.2f} rad, slip {run['foot_slip_mps']:.3f} m/s, "
                         f"tracking {run['tracking_rmse_rad']:.3f} rad, x{run['realtime_factor']:.0f} real time")
    for name, p in r["push_recovery"].items():
        lines.append(f"push {name:8s}: survived {p['survived_N_s']:.2f} N s"
                     + (f", fell at {p['first_fall_N_s']:.2f} N s" if p["first_fall_N_s"] is not None else ""))
    lines.append(f"wall {r['wall_s']} s")
    return "\n".join(lines)
