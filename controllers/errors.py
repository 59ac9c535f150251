"""The root of the errors ``synergait.controllers`` raises for bad input.

Every exception class of this package derives from :class:`ControllerError` (itself a
:class:`synergait.errors.SynergaitError`), so callers and the command line catch one root. The
classes are defined beside the code that raises them; :class:`ScenarioError` lives here because
both the scenario schema and :mod:`.scenario_checks` raise it.
"""

from __future__ import annotations

import math
from dataclasses import fields

from synergait.errors import SynergaitError


class ControllerError(SynergaitError):
    """Base class of everything ``synergait.controllers`` raises for bad input or a bad run."""


class ScenarioError(ControllerError, ValueError):
    """A scenario file that cannot be used; the message names the file and the key at fault."""


def check_config_numbers(config, non_negative, error: type[ControllerError]) -> None:
    """Every int / float field of dataclass ``config`` finite, those named in ``non_negative`` not negative;
    else raises ``error`` naming the class, the field and its value (WalkerConfig, PhysicsLimits)."""
    name = type(config).__name__
    for f in fields(config):
        v = getattr(config, f.name)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not math.isfinite(v):
                raise error(f"{name}.{f.name} = {v!r}: must be finite")
            if f.name in non_negative and v < 0:
                raise error(f"{name}.{f.name} = {v!r}: must not be negative")
