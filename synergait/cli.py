"""The ``synergait`` command: a thin front end that dispatches to one module per subcommand.

Each module in :mod:`synergait.commands` exposes ``register(subparsers)`` which adds its
parser(s) and sets ``func`` (taking the parsed ``args``, returning an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Subcommand modules in the order they appear in --help; modules added later to
# synergait/commands/ are found too and listed after these.
COMMAND_ORDER = ("synergies", "play", "crowd", "bench", "contraction", "hardware")


def command_modules() -> list[str]:
    import pkgutil

    from synergait import commands

    found = [info.name for info in pkgutil.iter_modules(commands.__path__)]
    ordered = [n for n in COMMAND_ORDER if n in found] + sorted(n for n in found if n not in COMMAND_ORDER)
    return [f"synergait.commands.{n}" for n in ordered]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="synergait",
        description="Movement synergies from motion capture driving coupled oscillators, "
        "MuJoCo physics characters and Dynamixel servo bipeds.",
    )
    from synergait import __version__

    parser.add_argument("--version", action="version", version=f"synergait {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in command_modules():
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from synergait.learning.errors import LearningError

    try:
        return int(args.func(args) or 0)
    except (LearningError, FileNotFoundError) as exc:
        print(f"synergait: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("synergait: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
