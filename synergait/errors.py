"""The root of every error synergait raises on purpose (bad input, bad file, bad option).

Each package derives its own root from :class:`SynergaitError` (``LearningError`` in
:mod:`synergait.learning.errors`, ``ControllerError`` in :mod:`synergait.controllers.errors`,
``MjcfError`` in :mod:`synergait.mjcf.errors`); the command line turns any of them into a one-line
``synergait: error: ...`` with exit code 1, tracebacks only with ``--debug``. This module imports
nothing, so every layer may use it.
"""

from __future__ import annotations


class SynergaitError(Exception):
    """Base class of the errors synergait raises for bad input; the message names the file, key,
    option, joint or servo at fault."""


class UsageError(SynergaitError):
    """Options that are each valid but cannot be used together, or an option value that only the
    parsed whole can judge (the command line exits with code 2, like argparse)."""


class OutputPathError(SynergaitError):
    """An output file or folder that cannot be written (missing folder, a folder where a file is
    expected, no write permission)."""
