"""``synergait bench morph``: the synergy CPG's own parameter morph (eq. 5.4) walked in physics.

For every pair (A, B) of the model's looping styles (default the six shipped ones) and each weight w
(0.25, 0.5, 0.75) the walker starts in style A and the CPG morphs its means, weights and delays to
``(1 - w) A + w B`` from the first tick (``WalkerConfig.cpg_style_blend = "parameters"``); it walks
``--seconds`` (20 s). The heading follows the blend's turn rate. ``falls`` counts the runs that fell.
"""

from __future__ import annotations

import itertools

import numpy as np

NAME = "morph"
HELP = "eq. 5.4 parameter morph between every pair of looping styles at 0.25/0.5/0.75, 20 s each"
STYLES = ("walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1")


def add_arguments(p) -> None:
    from synergait import cli_types as ct

    p.add_argument("--styles", nargs="+", choices=STYLES, default=list(STYLES), metavar="STYLE",
                   help=f"looping styles of the shipped model to morph between ({', '.join(STYLES)}: all by default)")
    p.add_argument("--weights", nargs="+", type=ct.real(0.0, 1.0), default=[0.25, 0.5, 0.75])
    p.add_argument("--seconds", type=ct.seconds(0.5), default=20.0)
    p.add_argument("--gains", type=ct.input_file("balance gains file", text=True), default=None,
                   help="balance gains JSON (default: shipped)")


def check_args(args) -> None:
    """At least two styles to morph; a bad gains file is reported before any rollout."""
    from synergait.errors import UsageError

    if len(set(args.styles)) < 2:
        raise UsageError("--styles: give at least two different styles")
    if args.gains:
        from synergait.controllers.balance import read_gains_file

        read_gains_file(args.gains)


def run(args) -> dict:
    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import CPGReference, load_default_model
    from synergait.controllers.physics import PhysicsWalker, WalkerConfig

    gains = load_gains(args.gains)
    model = load_default_model()
    config = WalkerConfig(cpg_style_blend="parameters")
    refs = {}
    runs = []
    for a, b in itertools.combinations(args.styles, 2):
        ref = refs.get(a)
        if ref is None:
            ref = refs[a] = CPGReference(model=model, style=a)
        for wt in args.weights:
            w = PhysicsWalker(ref, gains, seed=0, config=config)
            wv = np.zeros(len(ref.styles))
            wv[ref.styles.index(a)] = 1.0 - wt
            wv[ref.styles.index(b)] += wt
            w.set_straight_style(wv)
            r = w.run(args.seconds)
            m = r.metrics
            runs.append({"a": a, "b": b, "weight": wt, "fell": bool(m["fell"]), "fall_time_s": m["fall_time_s"],
                         "path_speed_mps": round(m["path_speed_mps"], 3)})
    return {"blend": "parameters", "seconds": args.seconds, "runs": runs,
            "falls": int(sum(r["fell"] for r in runs)), "n_runs": len(runs)}


def format_text(r: dict) -> str:
    lines = [f"eq. 5.4 parameter morph, {r['n_runs']} runs of {r['seconds']:.0f} s: {r['falls']} fell"]
    for x in r["runs"]:
        state = "FELL at %.2f s" % x["fall_time_s"] if x["fell"] else f"up, {x['path_speed_mps']:.2f} m/s"
        lines.append(f"  {x['a']:>12s} -> {x['b']:<12s} w {x['weight']:.2f}  {state}")
    return "\n".join(lines)
