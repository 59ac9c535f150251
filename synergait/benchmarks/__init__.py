"""Benchmarks behind ``synergait bench NAME``: one module each.

A benchmark module defines ``NAME`` (str), ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> dict`` (the measured figures; ``--json`` prints that dict as is) and optionally
``format_text(result) -> str`` for the human-readable summary, and ``check_args(args)`` for checks
of several options together (raise :class:`synergait.errors.UsageError`). Options are typed with
:mod:`synergait.cli_types` (ranges, finite numbers, files), so bad values stop at parse time.
"""

import importlib
import pkgutil


def discover() -> dict:
    """Benchmark modules by NAME."""
    found = {}
    for info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(module, "NAME") and hasattr(module, "run"):
            found[module.NAME] = module
    return found
