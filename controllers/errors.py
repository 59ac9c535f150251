"""The root of the errors ``synergait.controllers`` raises for bad input.

Every exception class of this package derives from :class:`ControllerError` (itself a
:class:`synergait.errors.SynergaitError`), so callers and the command line catch one root. The
classes are defined beside the code that raises them; :class:`ScenarioError` lives here because
both the scenario schema and :mod:`.scenario_checks` raise it.
"""

from __future__ import annotations

from synergait.errors import SynergaitError


class ControllerError(SynergaitError):
    """Base class of everything ``synergait.controllers`` raises for bad input or a bad run."""


class ScenarioError(ControllerError, ValueError):
    """A scenario file that cannot be used; the message names the file and the key at fault."""
