"""``synergait mocap inspect FILE.bvh [--json]``: what synergait makes of a BVH file.

Prints the rig family, the joint mapping (their joint -> our joint), frames, fps, the
performer's height [m], the up axis, the gait cycles found (frames, loop residual) and the
range of every hinge angle of our humanoid over the file. ``--mapping FILE.toml`` for rigs
not recognised (format in :mod:`synergait.learning.rigs`), ``--cycle`` to score given windows.
"""

from __future__ import annotations

import json


def register(sub) -> None:
    from synergait import cli_types as ct

    parser = sub.add_parser("mocap", help="inspect motion-capture files (BVH)")
    msub = parser.add_subparsers(dest="mocap_command", metavar="SUBCOMMAND", required=True)
    p = msub.add_parser("inspect", help="rig, mapping, units, up axis, gait cycles and hinge ranges of a BVH file")
    p.add_argument("file", type=ct.input_file("BVH file", text=True), metavar="FILE.bvh")
    p.add_argument("--mapping", type=ct.input_file("mapping file", text=True), default=None, metavar="FILE.toml",
                   help="joint mapping for a rig that is not recognised (default: detect the rig)")
    p.add_argument("--cycle", type=ct.cycle_spec(), default="auto:8", metavar="SPEC",
                   help="cycles to report: auto:N (the N best loops, default auto:8), START:END[,...] in "
                        "frames or seconds (1.2s:2.3s), or none")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_inspect)


def _inspect(args) -> int:
    from synergait.learning.clips import inspect_file

    report = inspect_file(args.file, mapping=args.mapping, cycle=args.cycle)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{report['file']}: rig {report['rig']}, {report['frames']} frames at {report['fps']:.1f} fps, "
          f"height {report['height_m']:.2f} m (unit {report['unit']}), up axis {report['up_axis']}")
    print("mapping (theirs -> ours): " + ", ".join(f"{k} -> {v}" for k, v in report["mapping"].items()))
    if report["cycles"]:
        print("gait cycles (best first):")
        for c in report["cycles"]:
            print(f"  frames {c['start']}:{c['end']} ({c['seconds']:.2f} s), residual {c['residual_rad']:.3f} rad")
    else:
        print("no gait cycle found")
    print("hinges [rad]:           min    mean     max")
    for name, (lo, mean, hi) in report["hinges"].items():
        print(f"  {name:18s} {lo:+7.3f} {mean:+7.3f} {hi:+7.3f}")
    return 0
