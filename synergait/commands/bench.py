"""``synergait bench NAME [--json]``: measured figures of one benchmark."""

from __future__ import annotations

import json

from synergait.benchmarks import discover


def register(sub) -> None:
    parser = sub.add_parser("bench", help="run a benchmark and print what it measured")
    bench_sub = parser.add_subparsers(dest="benchmark", metavar="NAME", required=True)
    for name, module in sorted(discover().items()):
        p = bench_sub.add_parser(name, help=getattr(module, "HELP", ""))
        p.add_argument("--json", action="store_true", help="print the result as JSON")
        module.add_arguments(p)
        p.set_defaults(func=lambda args, module=module: _run(module, args))


def _run(module, args) -> int:
    result = module.run(args)
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=False))
    elif hasattr(module, "format_text"):
        print(module.format_text(result))
    else:
        print(json.dumps(result, indent=2))
    return 0
