"""synergait: movement synergies -> coupled oscillators -> MuJoCo characters and servo bipeds."""

__version__ = "0.1.0"
