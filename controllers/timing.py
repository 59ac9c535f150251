"""The control-period check every walker shares (humanoid and servo biped)."""

from __future__ import annotations

from .errors import ControllerError


class ControlPeriodError(ControllerError, ValueError):
    """The control period is not a positive integer multiple of the physics step."""


def substeps_per_tick(control_period: float, timestep: float) -> int:
    """Physics steps per control tick; raises :class:`ControlPeriodError` unless the control period [s]
    is a positive integer multiple of the physics step [s]."""
    k = control_period / timestep if timestep > 0 else 0.0
    if timestep <= 0 or k < 1 or abs(k - round(k)) > 1e-9:
        raise ControlPeriodError(f"control period {control_period} s is not a positive integer multiple "
                                 f"of the physics step {timestep} s")
    return int(round(k))
