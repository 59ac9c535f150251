"""The ``synergait`` command: a thin front end that dispatches to one module per subcommand.

Each module in :mod:`synergait.commands` exposes ``register(subparsers)`` which adds its
parser(s) and sets ``func`` (taking the parsed ``args``, returning an exit code) and, optionally,
``check`` (the parsed ``args`` -> None, raising :class:`synergait.errors.UsageError` for options
that cannot go together). Option values are typed with :mod:`synergait.cli_types`.

Exit codes: 0 success; 1 an error (any :class:`synergait.errors.SynergaitError`, a hardware error, a
file that cannot be read or written), printed as one line ``synergait: error: ...``; 2 a usage error
(argparse, or a ``check``); 130 interrupted. ``--debug`` (anywhere on the line, or
``SYNERGAIT_DEBUG=1``) lets the traceback through instead.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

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
        epilog="Exit codes: 0 success, 1 error (bad file, failed run), 2 usage error (bad option), "
        "130 interrupted. Errors are one line; --debug (anywhere on the line) shows the traceback.",
    )
    from synergait import __version__

    parser.add_argument("--version", action="version", version=f"synergait {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of an error (may be given anywhere on the line; "
                             "also SYNERGAIT_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in command_modules():
        importlib.import_module(name).register(sub)
    _remember_parsers(parser)
    return parser


def _remember_parsers(parser: argparse.ArgumentParser) -> None:
    """Let every (sub)parser's ``check`` report a UsageError through that parser's ``error``."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.set_defaults(_parser=sub)
                _remember_parsers(sub)


def _split_debug(argv: list[str]) -> tuple[list[str], bool]:
    """``--debug`` may appear anywhere before a ``--`` separator."""
    if "--" in argv:
        cut = argv.index("--")
        head, tail = argv[:cut], argv[cut:]
    else:
        head, tail = argv, []
    debug = "--debug" in head
    return [a for a in head if a != "--debug"] + tail, debug


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    return f"synergait: warning: {message}\n"


def _message(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0] if text.count("\n") > 3 else " ".join(text.split("\n"))


def main(argv: list[str] | None = None) -> int:
    argv, debug = _split_debug(list(sys.argv[1:] if argv is None else argv))
    debug = debug or os.environ.get("SYNERGAIT_DEBUG", "") not in ("", "0")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error: argparse printed it; --help / --version exit 0 as usual
        if exc.code in (0, None):
            raise
        return int(exc.code) if isinstance(exc.code, int) else 2
    args.debug = debug
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from synergait.errors import SynergaitError, UsageError

    saved = warnings.formatwarning
    if not debug:
        warnings.formatwarning = _one_line_warning
    try:
        check = getattr(args, "check", None)
        if check is not None:
            try:
                check(args)
            except UsageError as exc:  # reported as argparse reports its own errors
                if debug:
                    raise
                sub = getattr(args, "_parser", parser)
                sub.print_usage(sys.stderr)
                print(f"{sub.prog}: error: {exc}", file=sys.stderr)
                return 2
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("synergait: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (| head): not an error of ours
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 1
    except Exception as exc:  # noqa: BLE001 - the one place that turns errors into messages
        if debug:
            raise
        code = 2 if isinstance(exc, UsageError) else int(getattr(exc, "exit_code", 1))
        if isinstance(exc, (SynergaitError, OSError, *_package_roots())):
            print(f"synergait: error: {_message(exc)}", file=sys.stderr)
        else:
            print(f"synergait: error: unexpected {type(exc).__name__}: {_message(exc)} "
                  f"(rerun with --debug for the traceback)", file=sys.stderr)
        return code
    finally:
        warnings.formatwarning = saved


def _package_roots() -> tuple[type, ...]:
    """Roots of packages that do not derive from SynergaitError (the hardware package keeps its own)."""
    roots: list[type] = []
    try:
        from synergait.hardware.errors import HardwareError

        roots.append(HardwareError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(roots)


if __name__ == "__main__":
    sys.exit(main())
