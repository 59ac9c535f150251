"""Metrics computed from a scenario run (both backends): order parameter, settle time, disc
collisions, one-cycle running means."""

from __future__ import annotations

import numpy as np


def order_parameter(phase: np.ndarray, axis: int = -1) -> np.ndarray:
    """Kuramoto order parameter ``|mean exp(i phase)|`` in [0, 1] over ``axis``."""
    return np.abs(np.exp(1j * np.asarray(phase)).mean(axis=axis))


def settle_time(t: np.ndarray, ok: np.ndarray) -> float | None:
    """First time after which ``ok`` (T,) stays true to the end; None if it is false at the end."""
    ok = np.asarray(ok, dtype=bool)
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0]) if len(bad) == 0 else float(t[min(bad[-1] + 1, len(t) - 1)])


def collision_count(pos: np.ndarray, radius: float, present: np.ndarray | None = None,
                    columns: np.ndarray | None = None, column_radius: float = 0.0) -> dict:
    """Disc collisions of a trajectory pos (T, n, 2): onsets of overlaps (centre distance < 2 radius)
    per pair, and of character-column overlaps (distance < radius + column_radius)."""
    T, n, _ = pos.shape
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)  # (T, n, n)
    iu = np.triu_indices(n, 1)
    pair = d[:, iu[0], iu[1]]
    if present is not None:
        pair = np.where(present[:, iu[0]] & present[:, iu[1]], pair, np.inf)
    touch = pair < 2.0 * radius
    on = touch & ~np.vstack([np.zeros((1, touch.shape[1]), bool), touch[:-1]])
    out = {"collisions": int(on.sum()), "min_separation_m": float(pair.min()) if pair.size else None}
    if columns is not None and len(columns):
        dc = np.linalg.norm(pos[:, :, None] - np.asarray(columns)[None, None], axis=-1) - column_radius  # (T, n, m)
        tc = dc < radius
        onc = tc & ~np.concatenate([np.zeros((1,) + tc.shape[1:], bool), tc[:-1]])
        out["column_collisions"] = int(onc.sum())
        out["min_column_clearance_m"] = float(dc.min() - radius)
    return out


def cycle_mean(X: np.ndarray, m: int) -> np.ndarray:
    """Running mean of X (T, k) over the last ``m`` rows (fewer at the start): one gait cycle, so
    that the pelvis' sway within a step does not count as an error."""
    m = max(1, int(m))
    kern = np.ones(m) / m
    norm = m / np.minimum(np.arange(1, len(X) + 1), m)
    return np.stack([np.convolve(X[:, i], kern, mode="full")[:len(X)] * norm for i in range(X.shape[1])], 1)


def zone_mean(val: np.ndarray, zone: np.ndarray, k: int) -> float | None:
    sel = zone == k
    return float(val[sel].mean()) if sel.any() else None
