"""Coupling between characters (SEED-DIGEST sec. 8; thesis ch. 2.4, 5.2.2).

Characters are coupled through their slowest oscillator (Osc1) only, by diffusive coupling
(thesis eq. 2.13)::

    x_i' = f(x_i) + sum_j K_ij (x_j - x_i)          i.e.   x' = f(x) - L x

``K[i, j]`` is the gain with which character i is pulled towards character j (row i = what i
receives); the Laplacian is ``L = diag(K.sum(axis=1)) - K``. A leader is a character whose row is
all zero: it receives nothing and feeds unidirectionally into its followers (eq. 2.33).

Graphs: :func:`all_to_all`, :func:`chain` (two-way), :func:`ring` (two-way), :func:`star`,
:func:`leader_group` (a leader feeding a group with gain alpha, group coupled with gain k) and
:func:`from_adjacency` (any weighted user matrix). :func:`make_graph` builds one by name.

The per-tick work is matrix algebra over the node axis: states are arrays whose **first** axis
indexes characters, ``(n_chars, ...)``, e.g. the CPG state ``(n_chars, n_osc, 2)`` or a batch of
simulations ``(n_chars, n_runs, 2)``; the Laplacian may be a dense array or a scipy sparse matrix.
No Python loop runs over characters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from synergait.learning.oscillators import hopf_field

from .errors import ControllerError


GRAPH_NAMES = ("all-to-all", "chain", "ring", "star", "leader")


class CouplingError(ControllerError, ValueError):
    """A coupling graph that cannot be built or used (bad size, matrix, gain)."""


@dataclass(frozen=True, eq=False)
class CouplingGraph:
    """A coupling configuration of ``n`` characters.

    gains: array (n, n), ``gains[i, j]`` = K_ij, the gain of the pull of character i towards j
    (zero diagonal). structure: array (n, n) of 0/1, the unit-gain graph (which links exist).
    name: graph kind ("all-to-all", "chain", "ring", "star", "leader", "user").
    k, alpha: the gains the graph was built with (group gain, leader gain); NaN for user graphs.
    group: for leader graphs the kind of the followers' group graph; leader: its index (0).
    """

    name: str
    gains: np.ndarray
    structure: np.ndarray
    k: float = float("nan")
    alpha: float = 0.0
    group: str | None = None
    leader: int | None = None
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of characters (leader included)."""
        return int(self.gains.shape[0])

    @property
    def leaders(self) -> np.ndarray:
        """Indices of the characters that receive no coupling but feed others (int array); for a
        graph built by :func:`leader_group` its leader, whatever alpha is."""
        if self.leader is not None:
            return np.array([self.leader])
        receives = np.any(self.gains != 0.0, axis=1)
        feeds = np.any(self.gains != 0.0, axis=0)
        return np.flatnonzero(~receives & feeds)

    @property
    def laplacian(self) -> np.ndarray:
        """L = diag(sum_j K_ij) - K, array (n, n)."""
        return laplacian(self.gains)

    @property
    def symmetric(self) -> bool:
        return bool(np.allclose(self.gains, self.gains.T))


# ---------------------------------------------------------------------------------------------
# unit-gain adjacency matrices


def _check_n(n, minimum: int, what: str) -> int:
    if isinstance(n, bool) or int(n) != n or int(n) < minimum:
        raise CouplingError(f"{what}: need an integer number of characters >= {minimum}, got {n!r}")
    return int(n)


def _check_gain(value, what: str) -> float:
    v = float(value)
    if not np.isfinite(v):
        raise CouplingError(f"{what}: gain must be finite, got {value!r}")
    return v


def adjacency(name: str, n: int) -> np.ndarray:
    """Unit-gain symmetric adjacency (n, n) of a named graph: all-to-all, chain, ring or star
    (node 0 is the star's centre)."""
    if name == "all-to-all":
        n = _check_n(n, 2, name)
        return np.ones((n, n)) - np.eye(n)
    if name == "chain":
        n = _check_n(n, 2, name)
        a = np.zeros((n, n))
        i = np.arange(n - 1)
        a[i, i + 1] = a[i + 1, i] = 1.0
        return a
    if name == "ring":
        n = _check_n(n, 3, name)
        a = np.zeros((n, n))
        i = np.arange(n)
        a[i, (i + 1) % n] = a[(i + 1) % n, i] = 1.0
        return a
    if name == "star":
        n = _check_n(n, 2, name)
        a = np.zeros((n, n))
        a[0, 1:] = a[1:, 0] = 1.0
        return a
    raise CouplingError(f"unknown graph {name!r}; known: {', '.join(GRAPH_NAMES)} (or a user adjacency matrix)")


def laplacian(gains: np.ndarray) -> np.ndarray:
    """Graph Laplacian of a gain matrix (n, n): ``diag(gains.sum(1)) - gains`` (rows sum to 0)."""
    g = np.asarray(gains, dtype=float)
    return np.diag(g.sum(axis=1)) - g


def _symmetric_graph(name: str, n: int, k: float) -> CouplingGraph:
    k = _check_gain(k, name)
    a = adjacency(name, n)
    return CouplingGraph(name=name, gains=k * a, structure=a, k=k)


def all_to_all(n: int, k: float = 1.0) -> CouplingGraph:
    """Every character coupled to every other with gain k (lambda_L+ = N, eq. 2.25)."""
    return _symmetric_graph("all-to-all", n, k)


def chain(n: int, k: float = 1.0) -> CouplingGraph:
    """Two-way chain 0-1-...-(n-1) with gain k (lambda_L+ = 2(1 - cos(pi/N)))."""
    return _symmetric_graph("chain", n, k)


def ring(n: int, k: float = 1.0) -> CouplingGraph:
    """Two-way ring with gain k (lambda_L+ = 2(1 - cos(2 pi/N)), eq. 2.30)."""
    return _symmetric_graph("ring", n, k)


def star(n: int, k: float = 1.0) -> CouplingGraph:
    """Star with centre 0 and n-1 leaves, gain k (lambda_L+ = 1, eq. 2.31)."""
    return _symmetric_graph("star", n, k)


def leader_group(n_followers: int, k: float, alpha: float, group: str = "all-to-all") -> CouplingGraph:
    """A leader (character 0) feeding ``n_followers`` characters (1..n) unidirectionally with gain
    alpha; the followers are coupled among themselves by the symmetric ``group`` graph with gain k
    (thesis ch. 2.4.3, eq. 2.33). Shape of gains: (n_followers + 1, n_followers + 1)."""
    n_followers = _check_n(n_followers, 1, "leader")
    k = _check_gain(k, "leader (group gain k)")
    alpha = _check_gain(alpha, "leader (leader gain alpha)")
    n = n_followers + 1
    a = np.zeros((n, n))
    if n_followers >= 2:
        a[1:, 1:] = adjacency(group, n_followers)
    gains = k * a
    a[1:, 0] = 1.0
    gains[1:, 0] = alpha
    return CouplingGraph(name="leader", gains=gains, structure=a, k=k, alpha=alpha, group=group, leader=0)


def from_adjacency(matrix, name: str = "user", source: str = "adjacency matrix") -> CouplingGraph:
    """Any coupling as a weighted adjacency matrix (n, n): ``matrix[i, j]`` = K_ij, the gain of
    the pull of i towards j. The diagonal must be zero; negative gains are allowed (repulsive
    coupling) and show up in the certificate. ``source`` names the matrix in error messages."""
    m = np.asarray(matrix, dtype=float)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise CouplingError(f"{source}: need a square (n, n) matrix, got shape {m.shape}")
    if m.shape[0] < 2:
        raise CouplingError(f"{source}: need at least 2 characters, got {m.shape[0]}")
    bad = np.argwhere(~np.isfinite(m))
    if len(bad):
        i, j = bad[0]
        raise CouplingError(f"{source}: entry [{i}, {j}] is not finite ({float(m[i, j])})")
    diag = np.flatnonzero(np.diag(m) != 0.0)
    if len(diag):
        i = diag[0]
        raise CouplingError(f"{source}: diagonal entry [{i}, {i}] = {float(m[i, i])}; a character does not couple to itself")
    return CouplingGraph(name=name, gains=m.copy(), structure=(m != 0.0).astype(float))


def make_graph(name: str, n: int, k: float = 1.0, alpha: float = 0.0, group: str = "all-to-all") -> CouplingGraph:
    """Build a named graph. For ``"leader"``, ``n`` is the number of followers (n + 1 characters)."""
    if name == "leader":
        return leader_group(n, k, alpha, group)
    if name not in GRAPH_NAMES:
        raise CouplingError(f"unknown graph {name!r}; known: {', '.join(GRAPH_NAMES)}")
    return _symmetric_graph(name, n, k)


def block_diagonal(graphs) -> "scipy.sparse.csr_matrix":  # noqa: F821
    """Sparse block-diagonal Laplacian of several independent graphs (batched simulations)."""
    from scipy import sparse

    return sparse.block_diag([g.laplacian if isinstance(g, CouplingGraph) else laplacian(g) for g in graphs],
                             format="csr")


# ---------------------------------------------------------------------------------------------
# diffusive coupling, vectorised over characters


def diffusive_coupling(lap, x: np.ndarray) -> np.ndarray:
    """``sum_j K_ij (x_j - x_i) = -(L x)_i`` for states x (n_chars, ...) -> same shape.

    lap: Laplacian (n_chars, n_chars), dense array or scipy sparse matrix. Pure (x is not modified).
    """
    n = x.shape[0]
    if lap.shape != (n, n):
        raise CouplingError(f"Laplacian of shape {lap.shape} does not match {n} characters in the state")
    return -np.asarray(lap @ x.reshape(n, -1)).reshape(x.shape)


def couple_osc1(lap, state: np.ndarray, osc: int = 0) -> np.ndarray:
    """Diffusive coupling term on one oscillator (Osc1, index 0 by default) of each character.

    state: array (n_chars, n_osc, 2); returns an array of the same shape, zero except at
    ``[:, osc, :]`` where it holds ``sum_j K_ij (state[j, osc] - state[i, osc])``.
    """
    out = np.zeros_like(state, dtype=float)  # (n_chars, n_osc, 2)
    out[:, osc, :] = diffusive_coupling(lap, state[:, osc, :])
    return out


def hopf_rhs(x: np.ndarray, omega, zeta=1.0, a=1.0) -> np.ndarray:
    """Andronov-Hopf field (eq. 2.16 for zeta = a = 1): x (..., 2) -> (..., 2); omega [rad/s]
    broadcasts against x[..., 0]."""
    return hopf_field(x, zeta, a, omega)


def network_rhs(lap, x: np.ndarray, omega, zeta=1.0, a=1.0) -> np.ndarray:
    """``x' = f(x) - L x`` for Hopf characters x (n_chars, ..., 2)."""
    return hopf_rhs(x, omega, zeta, a) + diffusive_coupling(lap, x)


def rk4(lap, x: np.ndarray, t: float, dt: float, omega_fn, zeta=1.0, a=1.0) -> np.ndarray:
    """One RK4 step of the coupled Hopf network; omega_fn(t) gives omega broadcastable to x[..., 0]."""
    w0 = omega_fn(t)
    wh = omega_fn(t + 0.5 * dt)
    w1 = omega_fn(t + dt)
    k1 = network_rhs(lap, x, w0, zeta, a)
    k2 = network_rhs(lap, x + 0.5 * dt * k1, wh, zeta, a)
    k3 = network_rhs(lap, x + 0.5 * dt * k2, wh, zeta, a)
    k4 = network_rhs(lap, x + dt * k3, w1, zeta, a)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def phases(x: np.ndarray) -> np.ndarray:
    """Oscillator phases atan2(y, x) [rad] of states (..., 2) -> (...)."""
    return np.arctan2(x[..., 1], x[..., 0])


def dispersion(phi: np.ndarray, axis: int = 0) -> np.ndarray:
    """Angular dispersion ``R = (1 - |sum_j exp(i phi_j)| / N)^(1/2)`` over ``axis`` (thesis ch. 6.1.4)."""
    z = np.exp(1j * np.asarray(phi)).mean(axis=axis)
    return np.sqrt(np.clip(1.0 - np.abs(z), 0.0, None))
