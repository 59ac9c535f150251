"""The root of the errors ``synergait.mjcf`` raises (model tables, scene composition).

:class:`MjcfError` derives from :class:`synergait.errors.SynergaitError`, the one module of ours that
``mjcf`` imports (it imports nothing itself).
"""

from __future__ import annotations

from synergait.errors import SynergaitError


class MjcfError(SynergaitError, ValueError):
    """Base class of everything ``synergait.mjcf`` raises for a bad model, table or scene request."""
