"""``synergait bench clips PATH ...``: looping clip files from outside the shipped set walked in physics.

Each file (DeepMimic JSON ``.txt`` or BVH) is refitted into the shipped model's sources and walked as a
CPG style exactly as ``synergait play --physics --clip PATH`` does (controllers/cpg_reference.py
``walker_reference``: cycle clamped to ``REFIT_PERIOD_S``, hinge-space blend with the shipped walk, start
after the right foot's strike) for ``--seconds`` (30). Keys: ``runs`` (list of {"clip", "fell",
"fall_time_s", "path_speed_mps", "clip_speed_mps", "reference_speed_mps" (the refitted blend's path speed,
which speed commands scale from), "clip_period_s", "period_s", "home_weight"}), ``falls``.
"""

from __future__ import annotations

NAME = "clips"
HELP = "refitted looping clip files (DeepMimic .txt, BVH) walked in physics: falls, speeds"


def add_arguments(p) -> None:
    from synergait import cli_types as ct

    p.add_argument("clips", nargs="+", type=ct.clip(), metavar="PATH", help="looping clip files (.txt, .bvh)")
    p.add_argument("--seconds", type=ct.seconds(0.5), default=30.0, help="simulated time per clip [s]")
    p.add_argument("--gains", type=ct.input_file("balance gains file", text=True), default=None,
                   help="balance gains JSON (default: shipped)")


def run(args) -> dict:
    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import PhysicsWalker

    gains = load_gains(args.gains)
    runs = []
    for path in args.clips:
        ref = make_reference("cpg", str(path))
        m = PhysicsWalker(ref, gains, seed=0).run(args.seconds).metrics
        runs.append({"clip": str(path), "fell": m["fell"], "fall_time_s": m["fall_time_s"],
                     "path_speed_mps": m["path_speed_mps"],
                     "clip_speed_mps": getattr(ref, "clip_path_speed_mps", m["reference_speed_mps"]),
                     "reference_speed_mps": m["reference_speed_mps"],
                     "clip_period_s": getattr(ref, "clip_period_s", ref.period_s), "period_s": ref.period_s,
                     "home_weight": getattr(ref, "home_weight", 0.0)})
    return {"seconds": args.seconds, "runs": runs, "falls": sum(r["fell"] for r in runs)}


def format_text(r: dict) -> str:
    lines = [f"refitted clips walked {r['seconds']:.0f} s: {r['falls']} of {len(r['runs'])} fell"]
    for x in r["runs"]:
        state = f"FELL at {x['fall_time_s']:.2f} s" if x["fell"] else "stayed up"
        lines.append(f"  {x['clip']}: {state}, path {x['path_speed_mps']:.2f} m/s (clip {x['clip_speed_mps']:.2f}), "
                     f"cycle {x['clip_period_s']:.2f} -> {x['period_s']:.2f} s, home weight {x['home_weight']:.2f}")
    return "\n".join(lines)
