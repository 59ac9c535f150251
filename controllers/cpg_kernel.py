"""The CPG's table lookup and synthesis, compiled (numba): ``x = m + sum_j w_j f_j(Rot(phi_j) z_j)``
for every character from the oscillators' scaled states, in one call.

Why compiled: the lookup is ~20 numpy calls on (n, J_p, D) arrays of a few dozen elements, so one
character's CPG step paid mostly call overhead (about a tenth of the physics walker's control time).
Only + - * /, truncation and gathers run here, in the numpy path's order, so the results are
bit-identical to it (IEEE arithmetic; no fused multiply-add without fastmath); the transcendental
parts (the oscillators' angles and radii, arctan2 / sqrt) stay numpy calls, whose SIMD
implementations a compiled libm call would not match in the last bit. ``tests/test_cpg.py`` checks
equality with the numpy path. ``NUMBA_DISABLE_JIT=1`` runs this module as plain Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def lookup_synthesize(radius, angle_units, phi_units, cells, n_theta, n_r, r_max, radial_scale, weights,
                      means):
    """x (n, D) = means + sum over j of weights[:, j] * the polar table's bilinear value.

    radius (n, Jp): |z|; angle_units (n, Jp): atan2(z_y, z_x) in table units plus the positive angle
    offset; phi_units (n, Jp, D): the delay rotations in table units; cells: the table's flat complex
    cells (value + i * angular increment), source j's block at j * n_r * n_theta; radial_scale:
    (n_r - 1) / r_max; weights (n, Jp, D), means (n, D)."""
    n, jp, d = phi_units.shape
    mask = n_theta - 1
    out = np.empty((n, d))
    for c in range(n):
        for i in range(d):
            out[c, i] = 0.0
        for j in range(jp):
            rr = min(radius[c, j], r_max) * radial_scale
            kr = min(np.int64(rr), n_r - 2)
            g = rr - kr
            base = j * (n_r * n_theta) + kr * n_theta
            for i in range(d):
                u = angle_units[c, j] + phi_units[c, j, i]
                iu = np.int64(u)  # truncation = floor (u > 0)
                h = u - iu
                k = (iu & mask) + base
                a = cells[k]
                b = cells[k + n_theta]
                lo = h * a.imag + a.real
                hi = h * b.imag + b.real
                f = (hi - lo) * g + lo
                wf = weights[c, j, i] * f
                out[c, i] = wf if j == 0 else out[c, i] + wf
        for i in range(d):
            out[c, i] = means[c, i] + out[c, i]
    return out


# -- axis-angle channels -> hinge angles (kinematic.channels_to_hinges_fast) ------------------------
# kinematic.rotvec_to_euler_yxz in three compiled pieces around its numpy sin / arcsin / arctan2 calls
# (same expressions, same order; batched: one sin and one arctan2 call for both of their uses).

@njit(cache=True)
def rotvec_angles(angles, sph_cols):
    """(2, m) the rotation angles t = max(|v|, 1e-12) and t / 2 of the m = n * n_sph axis-angle vectors
    angles[c, sph_cols[s]] (angles (n, D))."""
    n, ns = angles.shape[0], sph_cols.shape[0]
    out = np.empty((2, n * ns))
    for c in range(n):
        for s in range(ns):
            x, y, z = angles[c, sph_cols[s, 0]], angles[c, sph_cols[s, 1]], angles[c, sph_cols[s, 2]]
            t = np.sqrt(x * x + y * y + z * z)
            t = 1e-12 if t < 1e-12 else t  # np.maximum (NaN passes)
            out[0, c * ns + s] = t
            out[1, c * ns + s] = 0.5 * t
    return out


@njit(cache=True)
def rotvec_euler_arguments(angles, sph_cols, t, sin_t):
    """From the angles t (2, m) and their sines: the arcsin argument (m,) of the x hinge and the
    arctan2 arguments (2, m), (2, m) of the y and z hinges (rows: y, z)."""
    n, ns = angles.shape[0], sph_cols.shape[0]
    m = n * ns
    arg = np.empty(m)
    num = np.empty((2, m))
    den = np.empty((2, m))
    for c in range(n):
        for s in range(ns):
            k = c * ns + s
            x, y, z = angles[c, sph_cols[s, 0]], angles[c, sph_cols[s, 1]], angles[c, sph_cols[s, 2]]
            xx, yy, zz = x * x, y * y, z * z
            a = sin_t[0, k] / t[0, k]
            h = sin_t[1, k] / t[0, k]
            b = 2.0 * h * h
            q = a * x - b * (y * z)
            q = -1.0 if q < -1.0 else q  # np.minimum(np.maximum(q, -1), 1) (NaN passes)
            q = 1.0 if q > 1.0 else q
            arg[k] = q
            num[0, k] = a * y + b * (x * z)
            den[0, k] = 1.0 - b * (xx + yy)
            num[1, k] = a * z + b * (x * y)
            den[1, k] = 1.0 - b * (xx + zz)
    return arg, num, den


@njit(cache=True)
def hinges_from_euler(angles, x_hinge, yz_hinge, sph_out, rev_cols, rev_out, n_hinges):
    """The hinge row (n, H): each spherical joint's (y, x, z) angles at sph_out, each revolute
    channel copied to its hinge."""
    n, ns = angles.shape[0], sph_out.shape[0]
    out = np.empty((n, n_hinges))
    for c in range(n):
        for s in range(ns):
            k = c * ns + s
            out[c, sph_out[s, 0]] = yz_hinge[0, k]
            out[c, sph_out[s, 1]] = x_hinge[k]
            out[c, sph_out[s, 2]] = yz_hinge[1, k]
        for r in range(rev_cols.shape[0]):
            out[c, rev_out[r]] = angles[c, rev_cols[r]]
    return out
