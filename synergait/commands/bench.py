"""``synergait bench NAME [--json]``: measured figures of one benchmark.

A benchmark's options are typed with :mod:`synergait.cli_types` in its ``add_arguments``; an
optional ``check_args(args)`` of the module judges options together (UsageError, exit code 2).
"""

from __future__ import annotations

from synergait.benchmarks import discover
from synergait.cli_types import type_sweep_options
from synergait.output import to_json


def register(sub) -> None:
    parser = sub.add_parser("bench", help="run a benchmark and print what it measured")
    bench_sub = parser.add_subparsers(dest="benchmark", metavar="NAME", required=True)
    for name, module in sorted(discover().items()):
        p = bench_sub.add_parser(name, help=getattr(module, "HELP", ""))
        p.add_argument("--json", action="store_true", help="print the result as JSON")
        module.add_arguments(p)
        type_sweep_options(p)
        p.set_defaults(func=lambda args, module=module: _run(module, args),
                       check=getattr(module, "check_args", None))


def _run(module, args) -> int:
    result = module.run(args)
    if args.json or not hasattr(module, "format_text"):
        print(to_json(result, what=f"bench {module.NAME}"))
    else:
        print(module.format_text(result))
    return 0
