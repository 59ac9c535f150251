"""Fast numpy evaluation of the fitted phase-plane maps (eq. 4.6-4.7).

Two evaluators, both vectorised over any leading shape:

* :func:`svr_predict` -- the SVR itself from its plain arrays (support vectors, dual
  coefficients, gamma, intercept); equals ``sklearn.svm.SVR.predict`` to rounding (tests: 1e-9).
  Cost: one kernel evaluation per support vector per query.
* :class:`PolarTable` -- the periodic maps tabulated once on a polar grid of the scaled phase
  plane (radius x angle) and interpolated bilinearly. The CPG needs ``f_j(Rot(phi_ij) z_j)`` for
  every channel i and source j of every character; a rotation only adds ``phi_ij`` to the angle
  of ``z_j`` and keeps its radius, so each of those D x J evaluations is a table lookup at
  (|z_j|, angle(z_j) + phi_ij) instead of ~100 kernel evaluations. The table is built from
  :func:`svr_predict` (it *is* the SVR, sampled); its interpolation error is pinned by the tests
  (below 1e-3 for unit-RMS sources with the default grid). Beyond ``r_max`` the radius is clamped.
* :class:`LineTable` -- the same for the 1-D one-shot map on y in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergait.angles import TWO_PI
from synergait.learning.primitive_maps import SVRMap



def svr_predict(m: SVRMap, X: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """f(X) for inputs X (..., d) -> (...). Exact kernel expansion, processed in chunks of rows."""
    X = np.asarray(X, dtype=float)
    lead = X.shape[:-1]
    flat = X.reshape(-1, X.shape[-1])
    out = np.empty(flat.shape[0])
    sv = m.support
    for s in range(0, flat.shape[0], chunk):
        x = flat[s:s + chunk]
        # |x - sv|^2 summed per dimension directly (no expansion: keeps exactness near 0)
        d2 = np.zeros((x.shape[0], sv.shape[0]))
        for c in range(sv.shape[1]):
            diff = x[:, c:c + 1] - sv[None, :, c]
            d2 += diff * diff
        out[s:s + chunk] = np.exp(-m.gamma * d2) @ m.dual + m.intercept
    return out.reshape(lead)


@dataclass(frozen=True)
class PolarTable:
    """Periodic maps f_j tabulated at radii ``k r_max / (n_r - 1)`` and angles ``2 pi l / n_theta``.

    values: (J, n_r, n_theta + 1) (last column repeats the first for wrap-around);
    flat: the same raveled (gather source). Angles are counter-clockwise from the +x axis of the
    scaled phase plane.
    """

    values: np.ndarray
    r_max: float
    n_r: int
    n_theta: int

    @property
    def flat(self) -> np.ndarray:
        return self.values.reshape(-1)

    @classmethod
    def from_maps(cls, maps, r_max: float = 2.5, n_r: int = 101, n_theta: int = 512) -> "PolarTable":
        """Tabulate SVRMaps (sequence, each d = 2) with :func:`svr_predict`."""
        r = np.linspace(0.0, r_max, n_r)
        th = np.arange(n_theta + 1) * (TWO_PI / n_theta)
        pts = np.stack([r[:, None] * np.cos(th)[None, :], r[:, None] * np.sin(th)[None, :]], axis=-1)
        vals = np.stack([svr_predict(m, pts) for m in maps])
        vals[:, :, -1] = vals[:, :, 0]
        return cls(np.ascontiguousarray(vals), float(r_max), int(n_r), int(n_theta))

    def offsets(self, n_sources: int) -> np.ndarray:
        """Flat-index offset of each source's block (J,)."""
        return np.arange(n_sources) * (self.n_r * (self.n_theta + 1))

    def lookup(self, src: np.ndarray, radius: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of f_src at (radius, angle); arrays broadcast together.

        src: int source index (0..J-1); radius: clamped to [0, r_max]; angle [rad], any real.
        """
        W = self.n_theta + 1
        rr = np.clip(radius, 0.0, self.r_max) * ((self.n_r - 1) / self.r_max)
        k = np.minimum(rr.astype(np.int64), self.n_r - 2)
        g = rr - k
        u = angle * (self.n_theta / TWO_PI)
        lf = np.floor(u)
        h = u - lf
        l = lf.astype(np.int64) % self.n_theta
        base = src * (self.n_r * W) + k * W + l
        v = self.flat
        lo = v[base] + h * (v[base + 1] - v[base])
        hi = v[base + W] + h * (v[base + W + 1] - v[base + W])
        return lo + g * (hi - lo)


@dataclass(frozen=True)
class LineTable:
    """A 1-D map f(y), y in [0, 1], tabulated at n + 1 equidistant points; linear interpolation."""

    values: np.ndarray
    n: int

    @classmethod
    def from_map(cls, m: SVRMap, n: int = 2048) -> "LineTable":
        y = np.linspace(0.0, 1.0, n + 1)
        return cls(svr_predict(m, y[:, None]), int(n))

    def lookup(self, y: np.ndarray) -> np.ndarray:
        u = np.clip(y, 0.0, 1.0) * self.n
        k = np.minimum(u.astype(np.int64), self.n - 1)
        h = u - k
        return self.values[k] + h * (self.values[k + 1] - self.values[k])
