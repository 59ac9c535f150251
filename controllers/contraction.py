"""Contraction certificates for networks of coupled characters (thesis ch. 2.3-2.4, SEED-DIGEST sec. 8).

For diffusively coupled oscillators ``x' = f(x) - L x`` the synchronised state is reached
exponentially from any initial condition if (partial contraction, eq. 2.15 / 2.28)::

    lambda_min(V L_s V^T) > c := sup_x lambda_max((df/dx + df/dx^T) / 2)

where ``L_s`` is the symmetric part of the Laplacian (gains included) and V an orthonormal basis
of the complement of the synchronisation subspace ``x_1 = ... = x_n``. The guaranteed minimum
convergence rate is the margin ``lambda_min(V L_s V^T) - c``. For a uniform gain k on a symmetric
graph ``lambda_min(V L_s V^T) = k lambda_L+`` with lambda_L+ the smallest non-zero eigenvalue of
the unit-gain graph Laplacian L_G: all-to-all N, two-way chain 2(1 - cos(pi/N)), ring
2(1 - cos(2 pi/N)), star 1.

Leader graphs (one character receiving nothing, eq. 2.33): the leader's trajectory is an input,
the followers' dynamics is ``y' = f(y) - L_FF y + alpha x_0`` with ``L_FF = k L_G + alpha I``.
Two statements are certified separately (the thesis writes both as "lambda_min(k L_G + alpha I)"):

* ``coupling_bound`` = lambda_min of ``L_FF`` on the complement of the followers' consensus
  direction = ``k lambda_L+ + alpha`` (``k N + alpha`` for an all-to-all group, eq. 2.35): above c
  the followers contract onto one common trajectory. This is the thesis' leader condition and the
  one ``contracting`` reports.
* ``leader_bound`` = lambda_min of the whole ``(L_FF)_s`` (= alpha for a connected symmetric
  group, since L_G 1 = 0): above c the followers contract onto the leader itself in the
  Euclidean metric (``tracks_leader``). Below it they still phase-lock to the leader in practice
  (a forced limit-cycle oscillator), but that is not certified by this bound.

The oscillator bound c is computed numerically (grid search plus a local optimiser), never
assumed; for the Andronov-Hopf oscillator in the thesis' normalisation it is 1 (attained at the
origin, eq. 2.20).
"""

from __future__ import annotations

import functools
import warnings
from typing import Callable, NamedTuple

import numpy as np

from synergait.angles import TWO_PI

from .coupling import CouplingGraph, CouplingError, hopf_rhs, laplacian

TOL = 1e-9


class ContractionWarning(UserWarning):
    """A scenario whose coupling does not satisfy its contraction certificate (sync not guaranteed)."""


# ---------------------------------------------------------------------------------------------
# the oscillator's symmetric-Jacobian bound


def hopf_jacobian(x: np.ndarray, omega, zeta=1.0, a=1.0) -> np.ndarray:
    """Analytic Jacobian of the Hopf field at states x (..., 2) -> (..., 2, 2)."""
    px = x[..., 0]
    py = x[..., 1]
    g = zeta * (a - (px * px + py * py))
    w = np.broadcast_to(omega, px.shape)
    j = np.empty(px.shape + (2, 2))
    j[..., 0, 0] = g - 2.0 * zeta * px * px
    j[..., 0, 1] = -2.0 * zeta * px * py - w
    j[..., 1, 0] = -2.0 * zeta * px * py + w
    j[..., 1, 1] = g - 2.0 * zeta * py * py
    return j


def fd_jacobian(field: Callable[[np.ndarray], np.ndarray], x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of a vector field at states x (..., d) -> (..., d, d)
    (``[..., i, j] = d f_i / d x_j``)."""
    x = np.asarray(x, dtype=float)
    d = x.shape[-1]
    cols = []
    for j in range(d):
        e = np.zeros(d)
        e[j] = eps
        cols.append((field(x + e) - field(x - e)) / (2.0 * eps))
    return np.stack(cols, axis=-1)


def sym_lambda_max(jac: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of the symmetric part of Jacobians (..., d, d) -> (...)."""
    s = 0.5 * (jac + np.swapaxes(jac, -1, -2))
    return np.linalg.eigvalsh(s)[..., -1]


class JacobianBound(NamedTuple):
    value: float  # sup_x lambda_max((J + J^T)/2)
    argmax: np.ndarray  # (d,) state where it is attained
    grid_max: float  # best value on the grid alone (before the optimiser)


def symmetric_jacobian_bound(jacobian: Callable[[np.ndarray], np.ndarray], lo, hi, n_grid: int = 81,
                             n_starts: int = 5) -> JacobianBound:
    """sup of lambda_max((J + J^T)/2) over the box [lo, hi]^d (grid) refined by Nelder-Mead from the
    ``n_starts`` best grid points (unconstrained, so a supremum on the box edge can move outward).

    jacobian: states (..., d) -> Jacobians (..., d, d). lo, hi: arrays (d,).
    """
    from scipy.optimize import minimize

    lo = np.atleast_1d(np.asarray(lo, dtype=float))
    hi = np.atleast_1d(np.asarray(hi, dtype=float))
    axes = [np.linspace(l, h, n_grid) for l, h in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(lo))  # (n_grid^d, d)
    vals = sym_lambda_max(jacobian(grid))
    order = np.argsort(vals)[::-1][:n_starts]
    best_v, best_x = float(vals[order[0]]), grid[order[0]]

    def neg(p):
        return -float(sym_lambda_max(jacobian(p[None, :]))[0])

    for idx in order:
        res = minimize(neg, grid[idx], method="Nelder-Mead",
                       options={"xatol": 1e-10, "fatol": 1e-13, "maxiter": 2000})
        if -res.fun > best_v:
            best_v, best_x = float(-res.fun), np.asarray(res.x)
    return JacobianBound(value=best_v, argmax=best_x, grid_max=float(vals[order[0]]))


@functools.lru_cache(maxsize=32)
def _hopf_bound_cached(zeta: float, a: float, omega: float, use_fd: bool) -> JacobianBound:
    if use_fd:
        jac = lambda x: fd_jacobian(lambda s: hopf_rhs(s, omega, zeta, a), x)  # noqa: E731
    else:
        jac = lambda x: hopf_jacobian(x, omega, zeta, a)  # noqa: E731
    r = 2.0 * np.sqrt(abs(a)) + 1.0  # the box holds the limit cycle and the origin with room to spare
    return symmetric_jacobian_bound(jac, [-r, -r], [r, r])


def hopf_symmetric_bound(zeta: float = 1.0, a: float = 1.0, omega: float = TWO_PI,
                         use_fd: bool = False) -> JacobianBound:
    """Numerically computed ``sup_x lambda_max((J + J^T)/2)`` of the Hopf oscillator
    ``x' = zeta (a - r^2) x - omega y, y' = zeta (a - r^2) y + omega x`` (cached).

    ``use_fd=True`` uses finite-difference Jacobians of the vector field instead of the analytic
    ones (a cross-check). Thesis normalisation zeta = a = 1: the value is 1 at the origin.
    """
    return _hopf_bound_cached(float(zeta), float(a), float(omega), bool(use_fd))


# ---------------------------------------------------------------------------------------------
# certificates


class Certificate(NamedTuple):
    """Contraction certificate of one coupling configuration.

    lambda_plus: smallest non-zero eigenvalue of the unit-gain graph Laplacian L_G (of the
        followers' group for a leader graph; NaN when it has a single follower).
    coupling_bound: lambda_min(V L_s V^T) with the gains (k lambda_plus; k lambda_plus + alpha
        for a leader graph).
    jacobian_bound: c = sup lambda_max of the oscillator's symmetric Jacobian (computed).
    margin = min_rate = coupling_bound - c: guaranteed minimum convergence rate [1/s] when > 0.
    contracting: margin > TOL. violated: margin < -TOL (a strict violation; margin within TOL of 0
        is the marginal case k lambda_plus = c, e.g. the thesis' chain N=3, k=1).
    leader_bound / tracks_leader: leader graphs only (see module docstring), else None.
    eigenvalues: sorted eigenvalues of the symmetrised Laplacian with gains (followers' block for
        leader graphs). scale_needed: factor on all gains that makes coupling_bound = c (inf when
        the coupling is not positive).
    """

    graph: str
    n: int
    k: float
    alpha: float
    lambda_plus: float
    coupling_bound: float
    jacobian_bound: float
    margin: float
    min_rate: float
    contracting: bool
    violated: bool
    connected: bool
    leader_bound: float | None
    tracks_leader: bool | None
    eigenvalues: np.ndarray
    scale_needed: float
    note: str

    def as_dict(self) -> dict:
        d = self._asdict()
        d["eigenvalues"] = [float(v) for v in self.eigenvalues]
        for key in ("k", "alpha", "lambda_plus", "coupling_bound", "jacobian_bound", "margin", "min_rate",
                    "scale_needed", "leader_bound"):
            v = d[key]
            if v is not None:
                v = float(v)
                d[key] = v if np.isfinite(v) else None
        return d


def _complement_basis(n: int) -> np.ndarray:
    """Orthonormal rows (n-1, n) spanning the complement of the all-ones vector."""
    q, _ = np.linalg.qr(np.column_stack([np.ones(n), np.eye(n)[:, : n - 1]]))
    return q[:, 1:].T


def _sym(m: np.ndarray) -> np.ndarray:
    return 0.5 * (m + m.T)


def _smallest_nonzero(eigs: np.ndarray, tol: float = 1e-9) -> float:
    nz = eigs[np.abs(eigs) > tol * max(1.0, float(np.max(np.abs(eigs))))]
    return float(nz.min()) if len(nz) else float("nan")


def _transverse_min(ls: np.ndarray) -> float:
    n = ls.shape[0]
    if n < 2:
        return float("inf")
    v = _complement_basis(n)
    return float(np.linalg.eigvalsh(v @ ls @ v.T)[0])


def certify(graph: CouplingGraph, jacobian_bound: float | None = None) -> Certificate:
    """The contraction certificate of ``graph`` for oscillators whose symmetric Jacobian is bounded
    by ``jacobian_bound`` (default: the numerically computed Hopf bound, thesis normalisation)."""
    if not isinstance(graph, CouplingGraph):
        raise CouplingError(f"certify: need a CouplingGraph, got {type(graph).__name__}")
    c = hopf_symmetric_bound().value if jacobian_bound is None else float(jacobian_bound)
    gains = graph.gains
    n = graph.n
    lap = laplacian(gains)
    leaders = graph.leaders
    leader_bound = None
    tracks = None
    note = ""
    if len(leaders) == 0:
        ls = _sym(lap)
        eigs = np.linalg.eigvalsh(ls)
        bound = _transverse_min(ls)
        s_eigs = np.linalg.eigvalsh(_sym(laplacian(graph.structure)))
        lam_plus = _smallest_nonzero(s_eigs)
        n_zero = int(np.sum(np.abs(s_eigs) <= 1e-9 * max(1.0, float(np.abs(s_eigs).max()))))
        connected = n_zero == 1
        if not graph.symmetric:
            note = "directed graph: bound uses the symmetric part of the Laplacian (sufficient condition)"
    elif len(leaders) == 1:
        lead = int(leaders[0])
        f = np.setdiff1d(np.arange(n), [lead])
        lff = lap[np.ix_(f, f)]
        ls = _sym(lff)
        eigs = np.linalg.eigvalsh(ls)
        leader_bound = float(eigs[0])
        b = gains[f, lead]
        s_ff = laplacian(graph.structure[np.ix_(f, f)])
        s_eigs = np.linalg.eigvalsh(_sym(s_ff))
        lam_plus = _smallest_nonzero(s_eigs) if len(f) >= 2 else float("nan")
        connected = leader_bound > TOL  # every follower is reached from the leader
        if len(f) >= 2 and np.allclose(b, b[0]):
            bound = _transverse_min(ls)  # = k lambda_plus + alpha
            note = ("leader graph: contracting = followers converge onto one common trajectory "
                    "(k lambda_plus + alpha > c); tracks_leader = contraction onto the leader itself "
                    "(lambda_min(k L_G + alpha I) > c)")
        else:
            bound = leader_bound
            note = "leader graph with unequal leader gains: bound = lambda_min((L_FF)_s)"
        tracks = bool(leader_bound - c > TOL)
    else:
        ls = _sym(lap)
        eigs = np.linalg.eigvalsh(ls)
        bound = float("-inf")
        lam_plus = float("nan")
        connected = False
        note = f"characters {', '.join(map(str, leaders))} are independent leaders: no common solution to converge to"
    margin = bound - c
    scale = c / bound if np.isfinite(bound) and bound > 0 else float("inf")
    return Certificate(graph=graph.name, n=n, k=float(graph.k), alpha=float(graph.alpha),
                       lambda_plus=float(lam_plus), coupling_bound=float(bound), jacobian_bound=float(c),
                       margin=float(margin), min_rate=float(margin), contracting=bool(margin > TOL),
                       violated=bool(margin < -TOL), connected=bool(connected), leader_bound=leader_bound,
                       tracks_leader=tracks, eigenvalues=eigs, scale_needed=float(scale), note=note)


def closed_form_lambda_plus(name: str, n: int) -> float:
    """The thesis' closed forms of lambda_L+ (ch. 2.4.1.3-2.4.2)."""
    if name == "all-to-all":
        return float(n)
    if name == "chain":
        return 2.0 * (1.0 - np.cos(np.pi / n))
    if name == "ring":
        return 2.0 * (1.0 - np.cos(TWO_PI / n))
    if name == "star":
        return 1.0 if n > 2 else 2.0
    raise CouplingError(f"no closed form of lambda_L+ for graph {name!r}")


def closed_form_bound(graph: CouplingGraph) -> float:
    """Closed form of the coupling bound: k lambda_L+ for symmetric named graphs, k lambda_L+(group)
    + alpha for leader graphs (k N + alpha for an all-to-all group, eq. 2.35)."""
    if graph.name == "leader":
        nf = graph.n - 1
        lam = closed_form_lambda_plus(graph.group, nf) if nf >= 2 else 0.0
        return graph.k * lam + graph.alpha
    return graph.k * closed_form_lambda_plus(graph.name, graph.n)


def k_threshold(name: str, n: int, alpha: float = 0.0, group: str = "all-to-all", c: float | None = None) -> float:
    """Smallest group gain k for which a named configuration is certified: (c - alpha) / lambda_L+."""
    c = hopf_symmetric_bound().value if c is None else c
    lam = closed_form_lambda_plus(group if name == "leader" else name, n)
    return (c - (alpha if name == "leader" else 0.0)) / lam


def check(graph: CouplingGraph, context: str = "scenario", jacobian_bound: float | None = None,
          stacklevel: int = 2) -> Certificate:
    """Certify ``graph`` and warn (:class:`ContractionWarning`) when its coupling violates the
    certificate. Call this before a scenario runs."""
    cert = certify(graph, jacobian_bound)
    if cert.violated:
        what = f"{graph.name} graph of {graph.n} characters (k={graph.k:g}"
        what += f", alpha={graph.alpha:g})" if graph.name == "leader" else ")"
        msg = (f"{context}: {what} violates its contraction certificate: coupling bound "
               f"{cert.coupling_bound:.4g} <= oscillator bound {cert.jacobian_bound:.4g}; synchronisation "
               f"is not guaranteed (gains x{cert.scale_needed:.3g} needed)")
        warnings.warn(ContractionWarning(msg), stacklevel=stacklevel)
    return cert
