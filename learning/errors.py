"""Errors raised by the offline half (mocap ingestion, synergy learning, model artifacts).

Every message names the file and, where it applies, the frame, channel or joint at fault.
"""

from __future__ import annotations

from synergait.errors import SynergaitError


class LearningError(SynergaitError, ValueError):
    """Base class of everything ``synergait.learning`` raises for bad input."""


class MocapError(LearningError):
    """A motion-capture file that cannot be turned into a clip."""


class MalformedClipError(MocapError):
    """Truncated, non-JSON / non-BVH text, or a frame with the wrong number of values."""


class NonFiniteValueError(MocapError):
    """NaN or infinity in a frame."""


class FrameTimeError(MocapError):
    """Zero, negative or non-finite frame time."""


class UnknownJointError(MocapError):
    """A joint name that the skeleton or the channel mapping does not know."""


class EmptyClipError(MocapError):
    """A clip with no frames (or too few to be used)."""


class ModelArtifactError(LearningError):
    """A model file that is corrupt, of the wrong kind or does not match the data."""


class ShapeError(LearningError):
    """Arrays of the wrong shape handed to a learning routine."""
