"""Angles in one place: the full turn, wrapping to [-pi, pi), the smoothstep ramp, the circular mean.

This module imports nothing of ours (only ``math`` and ``numpy``), so every layer may use it,
``mjcf`` included (``.importlinter`` checks that it stays so). Floats in give floats out (the
per-tick scalar paths of the biped and the servo loop); anything else is taken as an array.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi  # one full turn [rad]


def wrap(a):
    """Angle(s) [rad] wrapped to [-pi, pi).

    ``(a + pi) % 2pi - pi``, with the one rounding case mended: for ``a + pi`` a hair below a
    multiple of the full turn the float remainder rounds up to the full turn itself, which would give
    ``+pi``; that case is mapped to ``-pi``, so the result always lies in the half-open interval."""
    if isinstance(a, (float, int)):
        r = (a + math.pi) % TWO_PI - math.pi
        return r - TWO_PI if r >= math.pi else r
    r = (np.asarray(a, dtype=float) + np.pi) % TWO_PI - np.pi
    return np.where(r >= np.pi, r - TWO_PI, r)


def smoothstep(s):
    """The cubic ramp ``3 s^2 - 2 s^3`` of ``s`` clipped to [0, 1]: 0 at and below 0, 1 at and above 1,
    with zero slope at both ends."""
    if isinstance(s, (float, int)):
        s = min(1.0, max(0.0, float(s)))
        return s * s * (3.0 - 2.0 * s)
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def circular_mean(a, axis=None):
    """The circular mean [rad] of angles ``a`` over ``axis``, in (-pi, pi] (the angle of the mean unit
    vector)."""
    return np.angle(np.exp(1j * np.asarray(a, dtype=float)).mean(axis=axis))
