"""Raw servo values <-> SI units, pure functions per servo model (numbers or numpy arrays).

Position: ``ticks = center + zero_offset + direction * rad * ticks_per_rev / (2 pi)``, rounded to
the nearest tick; ``rad = direction * (ticks - center - zero_offset) * 2 pi / ticks_per_rev``.
Velocity: ``rad/s = raw * velocity_unit_rpm * 2 pi / 60`` (times direction). Current: ``A = raw *
current_unit_a`` (times direction). Raw fields read through the SDK arrive unsigned: use
:func:`to_signed` first.
"""

from __future__ import annotations

import numpy as np

from synergait.angles import TWO_PI
from synergait.hardware.control_table import ServoModel



def to_signed(value, size: int):
    """Two's complement of an unsigned ``size``-byte value (int or integer array)."""
    bits = 8 * size
    if isinstance(value, np.ndarray):
        v = value.astype(np.int64)
        return np.where(v >= (1 << (bits - 1)), v - (1 << bits), v)
    value = int(value)
    return value - (1 << bits) if value >= (1 << (bits - 1)) else value


def to_unsigned(value, size: int):
    mask = (1 << (8 * size)) - 1
    if isinstance(value, np.ndarray):
        return value.astype(np.int64) & mask
    return int(value) & mask


def rad_to_ticks(rad, model: ServoModel, zero_offset=0, direction=1):
    """Joint angle [rad] -> goal position [ticks] (int or int64 array)."""
    raw = model.center + zero_offset + direction * np.asarray(rad, dtype=float) * (model.ticks_per_rev / TWO_PI)
    out = np.rint(raw).astype(np.int64)
    return int(out) if out.ndim == 0 else out


def ticks_to_rad(ticks, model: ServoModel, zero_offset=0, direction=1):
    """Present position [ticks] -> joint angle [rad] (float or float array)."""
    out = direction * (np.asarray(ticks, dtype=float) - model.center - zero_offset) * (TWO_PI / model.ticks_per_rev)
    return float(out) if np.ndim(out) == 0 else out


def rad_per_tick(model: ServoModel) -> float:
    return TWO_PI / model.ticks_per_rev


def velocity_to_rad_s(raw, model: ServoModel, direction=1):
    """Present velocity (signed LSB of ``velocity_unit_rpm``) -> [rad/s]."""
    out = direction * np.asarray(raw, dtype=float) * (model.velocity_unit_rpm * TWO_PI / 60.0)
    return float(out) if np.ndim(out) == 0 else out


def rad_s_to_velocity(rad_s, model: ServoModel, direction=1):
    """[rad/s] -> velocity LSB (rounded)."""
    out = np.rint(direction * np.asarray(rad_s, dtype=float) / (model.velocity_unit_rpm * TWO_PI / 60.0)).astype(np.int64)
    return int(out) if out.ndim == 0 else out


def current_to_amps(raw, model: ServoModel, direction=1):
    """Present current (signed LSB) -> [A]; NaN for models without current sensing."""
    unit = model.current_unit_a if model.current_unit_a is not None else float("nan")
    out = direction * np.asarray(raw, dtype=float) * unit
    return float(out) if np.ndim(out) == 0 else out


def amps_to_current(amps, model: ServoModel, direction=1):
    if model.current_unit_a is None:
        raise ValueError(f"servo model {model.name} has no current control")
    out = np.rint(direction * np.asarray(amps, dtype=float) / model.current_unit_a).astype(np.int64)
    return int(out) if out.ndim == 0 else out
