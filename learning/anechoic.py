"""Anechoic demixing (SEED-DIGEST section 2, eq. 4.1): ``x_i(t) = m_i + sum_j w_ij s_j(t - tau_ij)``.

Several clips are fitted at once: the sources ``s_j`` are shared by every clip, the means, weights
and delays belong to the clip (one :class:`~synergait.learning.synergy_model.Style` per clip). The
data matrix is :func:`synergait.learning.datasets.build_matrix` (rows = (clip, channel), columns =
the common grid of N samples, rows centred), the same matrix the PCA/ICA/NMF baselines see.

Algorithm (the "modern route" of SEED-DIGEST section 2), alternating until the relative change of
the residual norm drops below ``tol``:

(a) sources fixed: for every (row, source) the best delay and weight. Back-fitting over the
    sources: for source j the residual without source j is cross-correlated with shifted copies of
    ``s_j`` on a grid of ``oversample`` points per sample (a matrix product), the peak of
    ``corr^2 / energy`` is refined by parabolic interpolation (continuous delays) and the weight is
    the projection at that delay. After the sweeps all weights of a row are re-fitted jointly by
    least squares with the delays fixed. Rows are independent in this step, so on the first
    ``row_restarts`` iterations and every ``row_restarts``-th one after, a second pass starts every
    row afresh (greedy, sources in a seeded random order) and each row keeps the better of the two
    passes: this lets single rows escape local minima of their delays (e.g. a wrong half-period).
(b) weights and delays fixed: the periodic sources by least squares per Fourier bin,
    ``X_i(k) = sum_j w_ij exp(-2 pi i k tau_ij / N) S_j(k)``, keeping only harmonics 1..K
    (band-limited, zero mean); the non-periodic sources by least squares in the time domain on a
    smooth (DCT) basis of the window.

Each source is then scaled to unit RMS (the scale goes into the weights), its sign fixed so its
largest weight is positive and -- for periodic sources -- shifted so that its weighted circular
mean delay over the rows (weights ``w^2``) is zero; periodic delays are wrapped to [-N/2, N/2).
Restarts: harmonic initial sources (cos of harmonics 1..J), PCA time courses and seeded random
band-limited sources; the restart with the smallest residual is kept.

Canonical styles (:func:`canonicalize`, run by ``synergait synergies learn``): a periodic source
whose circular autocorrelation has an extremum of magnitude >= 0.7 at a lag L makes ``(w, tau)`` and
``(sign * w, tau + L)`` (nearly) the same signal (a sinusoid-like source: ``(-w, tau + N/2)``); the
fit picks either per row, and two styles that represent one channel differently blend by eq. 5.4
into less movement than either. :func:`canonical_delays` picks, per (channel, source), one
equivalent pair per looping style (whole periods included: stored delays are not wrapped) so that
the blends lose least, with each candidate's fit cost; weights, delays (locally) and sources are
then re-estimated. A refit of a new clip onto a canonical model is made canonical with respect to
the model's styles. One-shot styles keep their pairs (the CPG plays them on top, not by eq. 5.4).

Options for hard problems (3+ generic sources, delays anywhere in the cycle; all off by default,
the shipped-gait figures are measured without them):

* ``row_polish``: after step (a), every looping row's weights and continuous delays of all sources
  are refined jointly by Levenberg-Marquardt in the Fourier domain (:func:`_lm_rows`); a row keeps
  the result only where it fits better. Back-fitting one source at a time converges slowly where
  shifted sources are correlated and can stop in a per-row local minimum.
* ``beam_width``: on the fresh-pass iterations every looping row is also started from a beam
  search over greedy (source, grid delay) picks with joint least-squares weights
  (:func:`_beam_rows`), each start polished as above. With the true sources given
  (``init_sources``) this recovers 3 random sources with delays anywhere in the cycle exactly,
  where back-fitting alone loses a few rows and then drags the sources away.
* ``spectral``: an extra first restart from the thesis' delay-invariant route (eq. 3.5-3.8,
  :func:`spectral_sources`): NMF of the power spectra for ``|w|^2`` and ``|S|^2``, phases by
  aligning and averaging the rows each source dominates (weighted by its expected power share).
* ``source_moves``: replacement moves on the kept restart (:func:`_source_moves`): one source at a
  time is re-fitted, from the same delay-invariant start, to what the others leave, and the move
  kept if the fit improves.

Known limit (tests/test_anechoic.py, synthetic 3 clips x 8 channels, 3 sources with random flat
spectra over 8 harmonics, weights +-[0.5, 1.5], delays uniform over the cycle): with all four
options the blind fit recovers the sources exactly on some data sets only (2 of data seeds 0-9,
``restarts=0``, fit seed 1000 + data seed; the defaults recover none); elsewhere it ends at
Q ~ 0.74-0.79. With the exact ``|w|^2`` and ``|S|^2`` in
place of the NMF estimates the same phase step and alternation recovered 5 of 5 data sets (seeds
0-4, measured offline): the bottleneck is the power-spectrum NMF (the mixture's cross terms and
NMF's non-uniqueness make ``|w|``, ``|S|`` rough at R = 24 rows). 4 sources are not recovered
(Q ~ 0.88).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple, Sequence

import numpy as np

from .datasets import DEFAULT_N_SAMPLES, DataMatrix, build_matrix, clip_quality, quality
from .errors import ModelArtifactError, ShapeError
from .mocap import Clip
from .synergy_model import Style, SynergyModel

_TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class AnechoicSettings:
    """Fit settings.

    n_harmonics: K, harmonics kept in a periodic source (1..K; must be < N/2).
    restarts: number of restarts (harmonic, PCA, then seeded random ones).
    max_iter / tol: stop when ``|e_prev - e| / e_prev < tol`` (e = residual norm) or after max_iter.
    sweeps: back-fitting sweeps over the sources in step (a).
    oversample: delay-grid points per sample before the parabolic refinement.
    max_nonperiodic_delay: bound on |tau| of a non-periodic source [samples]; None -> N/8.
    ridge: relative Tikhonov term of the least-squares solves (keeps unused weights at 0).
    n_basis_nonperiodic: DCT basis size of a non-periodic source (None -> 2K + 2).
    row_restarts: period of the fresh per-row passes in step (a) (0: never).
    row_restart_passes: fresh greedy passes per such iteration.
    row_polish: Levenberg-Marquardt iterations that refine, jointly per looping row, the weights and
        continuous delays of all (periodic) sources after step (a) (0: off).
    beam_width / beam_peaks: on the fresh-pass iterations, also start every looping row from a beam
        search over (source, delay) picks (:func:`_beam_rows`; 0: off) and keep it where it fits better.
    spectral: try the delay-invariant power-spectrum start (:func:`spectral_sources`) first, as an
        extra restart on top of ``restarts``.
    source_moves / move_iter: rounds of source replacement moves on the kept restart
        (:func:`_source_moves`; 0: off; looping clips and periodic sources only) and the
        alternation iterations of each trial move.
    """

    n_harmonics: int = 10
    restarts: int = 3
    max_iter: int = 150
    tol: float = 1e-4
    sweeps: int = 1
    oversample: int = 4
    max_nonperiodic_delay: float | None = None
    ridge: float = 1e-9
    n_basis_nonperiodic: int | None = None
    row_restarts: int = 3
    row_restart_passes: int = 1
    row_polish: int = 0
    beam_width: int = 0
    beam_peaks: int = 4
    spectral: bool = False
    source_moves: int = 0
    move_iter: int = 15

    def np_delay(self, n: int) -> float:
        return float(n / 8.0 if self.max_nonperiodic_delay is None else self.max_nonperiodic_delay)

    def n_basis(self, n: int) -> int:
        return int(min(n, 2 * self.n_harmonics + 2 if self.n_basis_nonperiodic is None else self.n_basis_nonperiodic))


class AnechoicFit(NamedTuple):
    model: SynergyModel
    q: float
    explained_variance: float
    n_iter: int
    converged: bool
    history: np.ndarray  # residual norm per iteration of the kept restart
    restart_q: tuple[float, ...]


# ---------------------------------------------------------------------------------------------
# shifting


def _keys_weights(f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cubic convolution (Keys, a = -0.5) weights of the taps n-1, n, n+1, n+2 for x = n + f."""
    a = -0.5

    def near(x):  # |x| <= 1
        return (a + 2.0) * x ** 3 - (a + 3.0) * x ** 2 + 1.0

    def far(x):  # 1 < |x| < 2
        return a * x ** 3 - 5.0 * a * x ** 2 + 8.0 * a * x - 4.0 * a

    return far(1.0 + f), near(f), near(1.0 - f), far(2.0 - f)


def shift_nonperiodic(s: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``s(t - tau)`` for a one-shot signal, zero outside its window, Keys cubic interpolation.

    s: array (..., N); tau: array broadcastable to s.shape[:-1] [samples]. Returns (..., N).
    Exact (identity) for integer tau inside the window.
    """
    s = np.asarray(s, dtype=float)
    tau = np.asarray(tau, dtype=float)
    N = s.shape[-1]
    x = np.arange(N) - tau[..., None]
    n = np.floor(x)
    f = x - n
    n = n.astype(np.int64)
    shape = np.broadcast_shapes(s.shape, x.shape)
    sb = np.broadcast_to(s, shape)
    out = np.zeros(shape)
    for off, w in zip((-1, 0, 1, 2), _keys_weights(f)):
        idx = n + off
        valid = (idx >= 0) & (idx < N)
        vals = np.take_along_axis(sb, np.broadcast_to(np.clip(idx, 0, N - 1), shape), axis=-1)
        out += np.where(valid, np.broadcast_to(w, shape) * vals, 0.0)
    return out


def shift_periodic(s: np.ndarray, tau: np.ndarray, n_bins: int | None = None) -> np.ndarray:
    """``s(t - tau)`` for one cycle of a periodic signal (circular, band-limited Fourier shift).

    s: array (..., N); tau broadcastable to s.shape[:-1] [samples]. Exact for integer tau; for
    fractional tau the Nyquist bin (if any) is dropped. n_bins: use only Fourier bins 0..n_bins-1
    (for sources known to be band-limited; faster).
    """
    s = np.asarray(s, dtype=float)
    N = s.shape[-1]
    F = np.fft.rfft(s, axis=-1)
    if n_bins is not None:
        F = F[..., :n_bins]
    tau = np.asarray(tau, dtype=float)
    z = np.exp(-1j * _TWO_PI * tau / N)[..., None]
    phase = np.cumprod(np.broadcast_to(z, tau.shape + (F.shape[-1] - 1,)), axis=-1)
    phase = np.concatenate([np.ones(tau.shape + (1,)), phase], axis=-1)
    return np.fft.irfft(F * phase, n=N, axis=-1)


def _periodic_grid(s: np.ndarray, oversample: int, n_bins: int) -> np.ndarray:
    """``s(n - g / oversample)`` for every grid delay g = 0..oversample*N-1, array (G, N), from one
    band-limited upsampling of s (periodic, bins < n_bins)."""
    N = len(s)
    M = N * oversample
    F = np.fft.rfft(s)[:n_bins]
    up = np.fft.irfft(F, n=M) * oversample
    idx = (oversample * np.arange(N)[None, :] - np.arange(M)[:, None]) % M
    return up[idx]


def shift_sources(S: np.ndarray, periodic: np.ndarray, tau: np.ndarray, n_bins: int | None = None) -> np.ndarray:
    """Every source shifted by every row's delay: S (J, N), periodic (J,), tau (R, J) -> (R, J, N).

    n_bins: see :func:`shift_periodic` (periodic sources only)."""
    S = np.asarray(S, dtype=float)
    periodic = np.asarray(periodic, dtype=bool)
    tau = np.asarray(tau, dtype=float)
    out = np.empty(tau.shape + (S.shape[1],))
    if periodic.any():
        out[:, periodic] = shift_periodic(S[periodic][None], tau[:, periodic], n_bins)
    if (~periodic).any():
        out[:, ~periodic] = shift_nonperiodic(S[~periodic][None], tau[:, ~periodic])
    return out


# ---------------------------------------------------------------------------------------------
# the fit


@dataclass
class _State:
    S: np.ndarray  # (J, N)
    W: np.ndarray  # (R, J)
    T: np.ndarray  # (R, J)


def _wrap(tau: np.ndarray, period: float) -> np.ndarray:
    return (tau + period / 2.0) % period - period / 2.0


def _delay_search(Y: np.ndarray, s: np.ndarray, periodic: bool, rows: np.ndarray, st: AnechoicSettings,
                  max_np: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best delay and weight of one source for each row of the residual Y (R, N).

    Returns (tau (R,), w (R,), shifted source (R, N)); rows where ``rows`` is False get w = 0, tau = 0.
    """
    R, N = Y.shape
    step = 1.0 / st.oversample
    nb = st.n_harmonics + 1
    if periodic:
        B = _periodic_grid(s, st.oversample, nb)  # (G, N)
        grid = np.arange(len(B)) * step
    else:
        half = int(np.floor(max_np / step))
        grid = np.arange(-half, half + 1) * step
        B = shift_nonperiodic(s[None], grid)
    energy = np.einsum("gn,gn->g", B, B)
    energy = np.maximum(energy, 1e-300)
    Yr = Y[rows]
    C = Yr @ B.T  # (Rr, G)
    # exact ties (a source of period N/n has n equally good delays) go to the smallest |tau|
    gain = C * C / energy * (1.0 - 1e-9 * (_wrap(grid, N) / N) ** 2 if periodic else 1.0)
    g0 = np.argmax(gain, axis=1)
    G = len(grid)
    if periodic:
        gm, gp = (g0 - 1) % G, (g0 + 1) % G
        ok = np.ones(len(g0), dtype=bool)
    else:
        ok = (g0 > 0) & (g0 < G - 1)
        gm, gp = np.clip(g0 - 1, 0, G - 1), np.clip(g0 + 1, 0, G - 1)
    r_idx = np.arange(len(g0))
    a, b, c = gain[r_idx, gm], gain[r_idx, g0], gain[r_idx, gp]
    denom = a - 2.0 * b + c
    delta = np.where(ok & (denom < 0), 0.5 * (a - c) / np.where(denom < 0, denom, -1.0), 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    tau_rows = grid[g0] + delta * step
    if periodic:
        tau_rows = _wrap(tau_rows, N)
        sh_rows = shift_periodic(s[None], tau_rows, nb)
    else:
        tau_rows = np.clip(tau_rows, -max_np, max_np)
        sh_rows = shift_nonperiodic(s[None], tau_rows)
    e = np.maximum(np.einsum("rn,rn->r", sh_rows, sh_rows), 1e-300)
    w_rows = np.einsum("rn,rn->r", Yr, sh_rows) / e
    tau = np.zeros(R)
    w = np.zeros(R)
    shifted = np.zeros((R, N))
    tau[rows] = tau_rows
    w[rows] = w_rows
    shifted[rows] = sh_rows
    return tau, w, shifted


def _refit_weights(X: np.ndarray, A: np.ndarray, use: np.ndarray, ridge: float) -> np.ndarray:
    """Least-squares weights per row with the shifted sources A (R, J, N) fixed; unused -> 0."""
    A = A * use[:, :, None]
    G = np.einsum("rjn,rkn->rjk", A, A)
    b = np.einsum("rjn,rn->rj", A, X)
    scale = np.maximum(np.trace(G, axis1=1, axis2=2) / max(G.shape[1], 1), 1e-300)
    G = G + (ridge * scale + 1e-300)[:, None, None] * np.eye(G.shape[1])
    W = np.linalg.solve(G, b[..., None])[..., 0]
    return W * use


def _dct_basis(N: int, P: int) -> np.ndarray:
    t = np.arange(N) + 0.5
    B = np.cos(np.pi * np.arange(P)[:, None] * t[None, :] / N)
    return B / np.sqrt((B * B).mean(axis=1, keepdims=True))


def _update_sources(X: np.ndarray, state: _State, periodic: np.ndarray, use: np.ndarray,
                    st: AnechoicSettings) -> None:
    """Step (b): sources by least squares given weights and delays (state.S modified in place)."""
    R, N = X.shape
    K = st.n_harmonics
    W = state.W * use
    per, non = np.flatnonzero(periodic), np.flatnonzero(~periodic)
    if len(per):
        Y = X
        if len(non):
            Y = X - np.einsum("rj,rjn->rn", W[:, non], shift_nonperiodic(state.S[non][None], state.T[:, non]))
        Yf = np.fft.rfft(Y, axis=1)[:, 1:K + 1]  # (R, K)
        k = np.arange(1, K + 1)
        M = W[:, per][:, :, None] * np.exp(-1j * _TWO_PI * k[None, None, :] * state.T[:, per][:, :, None] / N)
        M = np.moveaxis(M, 2, 0)  # (K, R, Jp)
        G = np.einsum("krj,krl->kjl", M.conj(), M)
        b = np.einsum("krj,rk->kj", M.conj(), Yf)
        scale = np.maximum(np.real(np.trace(G, axis1=1, axis2=2)) / len(per), 1e-300)
        G = G + (st.ridge * scale + 1e-300)[:, None, None] * np.eye(len(per))
        Sk = np.linalg.solve(G, b[..., None])[..., 0]  # (K, Jp)
        F = np.zeros((len(per), N // 2 + 1), dtype=complex)
        F[:, 1:K + 1] = Sk.T
        state.S[per] = np.fft.irfft(F, n=N, axis=1)
    if len(non):
        rows = use[:, non].any(axis=1)
        Y = X[rows]
        if len(per):
            Y = Y - np.einsum("rj,rjn->rn", W[rows][:, per],
                              shift_periodic(state.S[per][None], state.T[rows][:, per], K + 1))
        P = st.n_basis(N)
        B = _dct_basis(N, P)  # (P, N)
        TB = shift_nonperiodic(B[None, None], state.T[rows][:, non][:, :, None])  # (Rr, Jn, P, N)
        Z = (W[rows][:, non][:, :, None, None] * TB).reshape(Y.shape[0], len(non) * P, N)
        G = np.einsum("rpn,rqn->pq", Z, Z)
        b = np.einsum("rpn,rn->p", Z, Y)
        G = G + (st.ridge * max(np.trace(G) / len(G), 1e-300) + 1e-300) * np.eye(len(G))
        c = np.linalg.solve(G, b).reshape(len(non), P)
        state.S[non] = c @ B


def _normalise(state: _State, periodic: np.ndarray) -> None:
    """Unit-RMS sources, sign (largest |weight| positive), zero mean delay of periodic sources."""
    N = state.S.shape[1]
    for j in range(state.S.shape[0]):
        rms = float(np.sqrt(np.mean(state.S[j] ** 2)))
        if rms < 1e-300:
            continue
        state.S[j] /= rms
        state.W[:, j] *= rms
        big = int(np.argmax(np.abs(state.W[:, j])))
        if state.W[big, j] < 0:
            state.S[j] *= -1.0
            state.W[:, j] *= -1.0
        if periodic[j]:
            w2 = state.W[:, j] ** 2
            if w2.sum() > 0:
                z = np.sum(w2 * np.exp(1j * _TWO_PI * state.T[:, j] / N))
                c = float(np.angle(z) * N / _TWO_PI) if abs(z) > 1e-12 * w2.sum() else 0.0
                state.S[j] = shift_periodic(state.S[j], c)
                state.T[:, j] = _wrap(state.T[:, j] - c, N)
            state.T[:, j] = np.where(state.W[:, j] != 0, state.T[:, j], 0.0)


def _step_a(X: np.ndarray, state: _State, periodic: np.ndarray, use: np.ndarray, st: AnechoicSettings,
            sweeps: int, rng: np.random.Generator | None = None, beam: bool | None = None) -> np.ndarray:
    """Delays and weights given the sources (state modified in place). Returns the reconstruction.

    With ``rng``, a second pass starts each row afresh (greedy, sources in a random order) and
    every row keeps whichever of the two passes fits it better (rows are independent here).
    """
    O = _step_a_pass(X, state, periodic, use, st, sweeps, None)
    if rng is not None and state.S.shape[0] >= 2:
        for _ in range(st.row_restart_passes):
            fresh = _State(state.S, np.zeros_like(state.W), np.zeros_like(state.T))
            O2 = _step_a_pass(X, fresh, periodic, use, st, sweeps + 1, rng.permutation(state.S.shape[0]))
            better = np.einsum("rn,rn->r", X - O2, X - O2) < np.einsum("rn,rn->r", X - O, X - O)
            state.W[better], state.T[better], O[better] = fresh.W[better], fresh.T[better], O2[better]
    rows = _polish_rows(X, state, periodic, use, st, beam=rng is not None if beam is None else beam)
    if rows is not None:
        O[rows] = np.einsum("rj,rjn->rn", state.W[rows], shift_sources(state.S, periodic, state.T[rows], st.n_harmonics + 1))
    return O


def _step_a_pass(X, state, periodic, use, st, sweeps, order):
    N = X.shape[1]
    max_np = st.np_delay(N)
    J = state.S.shape[0]
    A = shift_sources(state.S, periodic, state.T, st.n_harmonics + 1)  # (R, J, N)
    parts = (state.W * use)[:, :, None] * A
    total = parts.sum(axis=1)
    for _ in range(sweeps):
        for j in (range(J) if order is None else order):
            if not use[:, j].any() or not np.any(state.S[j]):
                continue
            Y = X - (total - parts[:, j])
            tau, w, sh = _delay_search(Y, state.S[j], bool(periodic[j]), use[:, j], st, max_np)
            state.T[:, j], state.W[:, j], A[:, j] = tau, w, sh
            new = w[:, None] * sh
            total = total - parts[:, j] + new
            parts[:, j] = new
    state.W = _refit_weights(X, A, use, st.ridge)
    return np.einsum("rj,rjn->rn", state.W, A)


# ---------------------------------------------------------------------------------------------
# per-row joint refinement (looping rows, periodic sources): Levenberg-Marquardt and beam search


def _lm_rows(Xf: np.ndarray, Sf: np.ndarray, W: np.ndarray, T: np.ndarray, N: int,
             iters: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint Levenberg-Marquardt on the weights and continuous delays of every row, sources fixed.

    Frequency domain, bins 1..K: ``Xf`` (R, K) of the rows, ``Sf`` (J, K) of the sources, start
    ``W``, ``T`` (R, J). Minimises ``sum_k |X_k - sum_j w_j exp(-2 pi i k tau_j / N) S_jk|^2`` per
    row (equal to N/2 times the time-domain residual energy in those bins). A step is kept only
    where it lowers a row's cost, so no row gets worse. Returns (W, T wrapped, cost (R,)).
    """
    R, K = Xf.shape
    J = Sf.shape[0]
    om = _TWO_PI * np.arange(1, K + 1) / N
    W = np.array(W, dtype=float)
    T = np.array(T, dtype=float)

    def model(W, T):
        E = np.exp(-1j * om[None, None, :] * T[:, :, None]) * Sf[None]  # (R, J, K)
        res = Xf - np.einsum("rj,rjk->rk", W, E)
        return E, res, np.einsum("rk,rk->r", res.real, res.real) + np.einsum("rk,rk->r", res.imag, res.imag)

    E, res, cost = model(W, T)
    lam = np.full(R, 1e-3)
    eye = np.eye(2 * J)
    for _ in range(iters):
        # derivatives of the model (the residual's are their negatives)
        Jc = np.concatenate([E, W[:, :, None] * (-1j * om[None, None, :]) * E], axis=1)  # (R, 2J, K)
        Jr = np.concatenate([Jc.real, Jc.imag], axis=2)  # (R, 2J, 2K)
        rr = np.concatenate([res.real, res.imag], axis=1)  # (R, 2K)
        H = np.einsum("rpk,rqk->rpq", Jr, Jr)
        g = np.einsum("rpk,rk->rp", Jr, rr)
        d = np.einsum("rpp->rp", H)
        d = d + 1e-12 * d.mean(axis=1, keepdims=True) + 1e-300
        step = np.linalg.solve(H + (lam[:, None] * d)[:, :, None] * eye, g[..., None])[..., 0]
        W2, T2 = W + step[:, :J], T + step[:, J:]
        E2, res2, c2 = model(W2, T2)
        ok = c2 < cost
        W[ok], T[ok], E[ok], res[ok], cost[ok] = W2[ok], T2[ok], E2[ok], res2[ok], c2[ok]
        lam = np.where(ok, np.maximum(lam * 0.3, 1e-9), np.minimum(lam * 10.0, 1e9))
    return W, _wrap(T, N), cost


def _top_peaks(gain: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices and values of the P largest circular local maxima along the last axis (-inf pads)."""
    loc = (gain >= np.roll(gain, 1, axis=-1)) & (gain > np.roll(gain, -1, axis=-1))
    g2 = np.where(loc, gain, -np.inf)
    P = min(P, g2.shape[-1])
    idx = np.argpartition(-g2, P - 1, axis=-1)[..., :P] if P < g2.shape[-1] else np.argsort(-g2, axis=-1)
    val = np.take_along_axis(g2, idx, axis=-1)
    order = np.argsort(-val, axis=-1, kind="stable")
    return np.take_along_axis(idx, order, axis=-1), np.take_along_axis(val, order, axis=-1)


def _beam_rows(Y: np.ndarray, S: np.ndarray, st: AnechoicSettings) -> tuple[np.ndarray, np.ndarray]:
    """Starting delays and weights of the periodic sources ``S`` (J, N) for every row of ``Y`` (R, N).

    Beam search over greedy picks: a partial solution is a set of (source, grid delay) pairs with
    least-squares weights; it is extended by each unused source at each of the ``beam_peaks``
    highest local maxima of that source's correlation with the partial residual, and the
    ``beam_width`` extensions with the smallest residual are kept. Correlations with shifted
    sources and between shifted sources are read from tables on the delay grid (step
    1/oversample). Returns T, W, arrays (R, B, J) (the final beam, best first).
    """
    R, N = Y.shape
    J = S.shape[0]
    nb = st.n_harmonics + 1
    Bs = np.stack([_periodic_grid(s, st.oversample, nb) for s in S])  # (J, G, N)
    G = Bs.shape[1]
    C = np.einsum("rn,jgn->rjg", Y, Bs)  # <y, s_j(. - g)>
    E = np.maximum(np.einsum("jn,jn->j", Bs[:, 0], Bs[:, 0]), 1e-300)
    M = np.einsum("jn,lgn->jlg", Bs[:, 0], Bs)  # M[j, l, d] = <s_j, s_l(. - d)>
    yy = np.einsum("rn,rn->r", Y, Y)
    ridge = 1e-9 * E.mean()
    chosen = np.zeros((R, 1, J), dtype=bool)
    g = np.zeros((R, 1, J), dtype=np.int64)
    w = np.zeros((R, 1, J))
    grid = np.arange(G)
    src = np.arange(J)
    for _ in range(J):
        nbm = chosen.shape[1]
        rc = np.broadcast_to(C[:, None], (R, nbm, J, G)).copy()
        for l in range(J):
            d = (grid[None, None, :] - g[:, :, l, None]) % G  # (R, b, G)
            rc -= w[:, :, l, None, None] * np.moveaxis(M[l][:, d], 0, 2)  # <s_l(. - g_l), s_j(. - x)>
        gain = np.where(chosen[..., None], -np.inf, rc * rc / E[None, None, :, None])
        pk, pv = _top_peaks(gain, st.beam_peaks)  # (R, b, J, P)
        P = pk.shape[-1]
        cb = np.repeat(np.arange(nbm), J * P)
        cj = np.tile(np.repeat(src, P), nbm)
        n_child = len(cb)
        ch = chosen[:, cb].copy()
        ch[:, np.arange(n_child), cj] = True
        cg = g[:, cb].copy()
        cg[:, np.arange(n_child), cj] = pk.reshape(R, -1)
        b = np.take_along_axis(np.broadcast_to(C[:, None], (R, n_child, J, G)), cg[..., None], axis=-1)[..., 0] * ch
        both = ch[..., :, None] & ch[..., None, :]
        Gm = M[src[:, None], src[None, :], (cg[..., None, :] - cg[..., :, None]) % G] * both
        Gm = Gm + np.where(both, 0.0, 1.0) * np.eye(J) + ridge * np.eye(J)
        wc = np.linalg.solve(Gm, b[..., None])[..., 0] * ch
        res = np.where(np.isfinite(pv.reshape(R, -1)), yy[:, None] - np.einsum("rcj,rcj->rc", wc, b), np.inf)
        order = np.argsort(res, axis=1, kind="stable")
        rs = np.take_along_axis(res, order, axis=1)
        dup = np.zeros(rs.shape, dtype=bool)  # the same set reached in another order
        dup[:, 1:] = np.isclose(rs[:, 1:], rs[:, :-1], rtol=1e-10, atol=0.0)
        rank = np.where(dup, np.inf, np.arange(rs.shape[1])[None, :])
        sel = np.take_along_axis(order, np.argsort(rank, axis=1, kind="stable")[:, :max(st.beam_width, 1)], axis=1)
        chosen = np.take_along_axis(ch, sel[..., None], axis=1)
        g = np.take_along_axis(cg, sel[..., None], axis=1)
        w = np.take_along_axis(wc, sel[..., None], axis=1)
    return _wrap(g / st.oversample, N), w


def _polish_rows(X: np.ndarray, state: _State, periodic: np.ndarray, use: np.ndarray, st: AnechoicSettings,
                 beam: bool) -> np.ndarray | None:
    """Refine the looping rows (only periodic sources in use) of ``state`` jointly per row.

    Candidates per row: the current weights and delays and, with ``beam``, the beam-search starts
    (:func:`_beam_rows`); each is refined by :func:`_lm_rows` and the best kept (never worse than
    the current one). Returns the row indices changed in place, or None if there are no such rows.
    """
    J = state.S.shape[0]
    K = st.n_harmonics
    rows = np.flatnonzero(np.all(use == periodic[None, :], axis=1)) if (~periodic).any() else np.arange(X.shape[0])
    if not len(rows) or st.row_polish <= 0:
        return None
    per = np.flatnonzero(periodic)
    Xr = X[rows]
    Xf = np.fft.rfft(Xr, axis=1)[:, 1:K + 1]
    Sf = np.fft.rfft(state.S[per], axis=1)[:, 1:K + 1]
    W0 = state.W[rows][:, per][:, None]
    T0 = state.T[rows][:, per][:, None]
    if beam and st.beam_width > 0 and len(per) > 1:
        Tb, Wb = _beam_rows(Xr, state.S[per], st)
        W0 = np.concatenate([W0, Wb], axis=1)
        T0 = np.concatenate([T0, Tb], axis=1)
    n, b, Jp = W0.shape
    W1, T1, cost = _lm_rows(np.repeat(Xf, b, axis=0), Sf, W0.reshape(n * b, Jp), T0.reshape(n * b, Jp),
                            X.shape[1], st.row_polish)
    k = np.argmin(cost.reshape(n, b), axis=1)
    pick = np.arange(n) * b + k
    Wn = np.zeros((n, J))
    Tn = np.zeros((n, J))
    Wn[:, per] = W1[pick]
    Tn[:, per] = T1[pick]
    state.W[rows] = Wn
    state.T[rows] = Tn
    return rows


def _band_limit(s: np.ndarray, K: int) -> np.ndarray:
    F = np.fft.rfft(s, axis=-1)
    F[..., 0] = 0.0
    F[..., K + 1:] = 0.0
    return np.fft.irfft(F, n=s.shape[-1], axis=-1)


# ---------------------------------------------------------------------------------------------
# delay-invariant start (eq. 3.5-3.8): power-spectrum NMF, then phases by aligning dominant rows


def _nmf(P: np.ndarray, J: int, rng: np.random.Generator, n_init: int = 4, iters: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Non-negative ``P (R, K) ~ A (R, J) @ H (J, K)`` by multiplicative updates (Frobenius), the best
    of ``n_init`` seeded random starts."""
    R, K = P.shape
    best = None
    scale = max(float(P.mean()), 1e-300)
    for _ in range(n_init):
        A = rng.uniform(0.1, 1.0, (R, J)) * scale
        H = rng.uniform(0.1, 1.0, (J, K))
        for _ in range(iters):
            H *= (A.T @ P) / np.maximum(A.T @ A @ H, 1e-300)
            A *= (P @ H.T) / np.maximum(A @ H @ H.T, 1e-300)
        e = float(np.linalg.norm(P - A @ H))
        if best is None or e < best[0]:
            best = (e, A, H)
    return best[1], best[2]


def spectral_sources(X: np.ndarray, n_sources: int, n_harmonics: int, rng: np.random.Generator,
                     rounds: int = 3) -> np.ndarray:
    """Delay-invariant initial periodic sources (J, N) of the rows X (R, N), unit RMS.

    Thesis eq. 3.5/3.7: the power spectra obey the non-negative instantaneous mixture
    ``|X_i(k)|^2 = sum_j |w_ij|^2 |S_j(k)|^2`` whatever the delays, solved by NMF on harmonics
    1..K for ``A = |w|^2`` and ``H = |S|^2``. Phases (the role of the first-moment equation 3.8):
    for each source the rows where it carries most of the power (the top R/J by ``A_ij sum_k H_jk``
    share) are aligned to a template by the circular delay and sign of the best weighted
    cross-correlation, each bin weighted by the source's expected share of that row's power
    ``A_ij H_jk / sum_l A_il H_lk``, and averaged (``rounds`` times); the source is then
    ``sqrt(H_j) exp(i arg template)``. The cross terms the power-spectrum mixture leaves out make
    A and H approximate (and NMF is not unique), so this is a start for the alternation, not a fit.
    """
    R, N = X.shape
    J, K = n_sources, n_harmonics
    Xf = np.fft.rfft(X, axis=1)[:, 1:K + 1]
    A, H = _nmf(np.abs(Xf) ** 2, J, rng)
    contrib = A[:, :, None] * H[None]  # (R, J, K)
    share = contrib / np.maximum(contrib.sum(axis=1, keepdims=True), 1e-300)
    dom = contrib.sum(axis=2) / np.maximum(contrib.sum(axis=(1, 2))[:, None], 1e-300)  # (R, J)
    k = np.arange(1, K + 1)
    os_ = 4
    taus = np.arange(os_ * N) / os_
    adv = np.exp(1j * _TWO_PI * k[None, :] * taus[:, None] / N)  # (G, K): advance by tau
    m = max(2, min(R, -(-R // J)))
    S = np.zeros((J, N))
    for j in range(J):
        rows = np.argsort(-dom[:, j], kind="stable")[:m]
        Y = Xf[rows] * share[rows, j] / np.sqrt(np.maximum(A[rows, j], 1e-300))[:, None]
        wt = share[rows, j] * dom[rows, j][:, None]
        tmpl = Y[0]
        for _ in range(rounds):
            c = np.einsum("mk,k,gk->mg", Y, tmpl.conj(), adv).real
            g = np.argmax(np.abs(c), axis=1)
            sgn = np.where(c[np.arange(m), g] < 0, -1.0, 1.0)
            tmpl = (Y * adv[g] * sgn[:, None] * dom[rows, j][:, None]).sum(axis=0) / np.maximum(wt.sum(axis=0), 1e-300)
        F = np.zeros(N // 2 + 1, dtype=complex)
        F[1:K + 1] = np.sqrt(H[j]) * np.exp(1j * np.angle(tmpl))
        S[j] = np.fft.irfft(F, n=N)
    rms = np.sqrt(np.mean(S ** 2, axis=1, keepdims=True))
    return S / np.where(rms > 0, rms, 1.0)


def _initial_sources(kind: str, X: np.ndarray, periodic: np.ndarray, use: np.ndarray, st: AnechoicSettings,
                     rng: np.random.Generator) -> np.ndarray:
    R, N = X.shape
    J = len(periodic)
    K = st.n_harmonics
    t = np.arange(N)
    S = np.zeros((J, N))
    per, non = np.flatnonzero(periodic), np.flatnonzero(~periodic)
    np_rows = use[:, non].any(axis=1) if len(non) else np.zeros(R, dtype=bool)
    if kind == "spectral":
        if len(per):
            rows = ~np_rows if (~np_rows).any() else np.ones(R, dtype=bool)
            S[per] = spectral_sources(X[rows], len(per), K, rng)
    elif kind == "harmonic":
        for i, j in enumerate(per):
            S[j] = np.cos(_TWO_PI * (1 + i % K) * t / N)
    elif kind == "pca":
        _, _, Vt = np.linalg.svd(X, full_matrices=False)
        for i, j in enumerate(per):
            S[j] = _band_limit(Vt[i % len(Vt)], K)
    else:
        k = np.arange(N // 2 + 1)
        for j in per:
            F = np.zeros(N // 2 + 1, dtype=complex)
            F[1:K + 1] = (rng.standard_normal(K) + 1j * rng.standard_normal(K)) / k[1:K + 1]
            S[j] = np.fft.irfft(F, n=N)
    if len(non):
        Xn = X[np_rows]
        if kind == "random":
            B = _dct_basis(N, st.n_basis(N))
            for j in non:
                S[j] = rng.standard_normal(len(B)) / (1.0 + np.arange(len(B))) @ B
        else:
            _, _, Vt = np.linalg.svd(Xn, full_matrices=False)
            for i, j in enumerate(non):
                S[j] = Vt[i % len(Vt)]
    rms = np.sqrt(np.mean(S ** 2, axis=1, keepdims=True))
    return S / np.where(rms > 0, rms, 1.0)


def _run(X: np.ndarray, S0: np.ndarray, periodic: np.ndarray, use: np.ndarray, st: AnechoicSettings,
         rng: np.random.Generator | None = None, start: _State | None = None):
    R, N = X.shape
    J = len(periodic)
    if start is not None:  # warm start: sources, weights and delays
        state = _State(start.S.copy(), start.W.copy(), start.T.copy())
    else:
        state = _State(S=S0.copy(), W=np.zeros((R, J)), T=np.zeros((R, J)))
        # start from the least-squares weights at zero delays (exact for instantaneous data and a PCA start)
        state.W = _refit_weights(X, shift_sources(state.S, periodic, state.T, st.n_harmonics + 1), use, st.ridge)
    history: list[float] = []
    converged = False
    nx = np.linalg.norm(X)
    prev = np.inf
    it = 0
    best = None
    for it in range(1, st.max_iter + 1):
        fresh = rng is not None and st.row_restarts > 0 and (it <= st.row_restarts or it % st.row_restarts == 0)
        beam = fresh and (it <= st.row_restarts or it % (3 * st.row_restarts) == 0)
        O = _step_a(X, state, periodic, use, st, st.sweeps, rng if fresh else None, beam)
        err = float(np.linalg.norm(X - O))
        if best is None or err < best[0]:
            best = (err, _State(state.S.copy(), state.W.copy(), state.T.copy()))
        history.append(err)
        if np.isfinite(prev) and abs(prev - err) <= st.tol * max(prev, 1e-300 * nx):
            converged = True
            break
        prev = err
        _update_sources(X, state, periodic, use, st)
        _normalise(state, periodic)
    err, state = best
    _normalise(state, periodic)
    return state, err, np.array(history), it, converged


def _source_moves(X: np.ndarray, state: _State, err: float, periodic: np.ndarray, use: np.ndarray,
                  st: AnechoicSettings, rng: np.random.Generator) -> tuple[_State, float, list[float]]:
    """Replacement moves on a fitted state (periodic sources, looping rows).

    For each source j in turn: one source is fitted to what the other J-1 leave -- first the
    partial residual at the current weights and delays, if that move fails the residual after
    re-fitting the rows with the J-1 sources alone (step (a), sources fixed) -- from the
    delay-invariant start (:func:`spectral_sources` with J = 1) and the alternation; it replaces
    source j and the J sources are refined together (``move_iter`` iterations). A move is kept
    when it lowers the residual norm by more than 1e-4 (relative). Rounds over all j until a round
    brings no gain, Q reaches 0.999 or ``source_moves`` rounds. Rationale: the wrong local optima
    seen on 3-source data have some sources right and others blended; with the right ones fixed,
    the one-source problem on the residual is easy, so a move escapes where the alternation
    stalls. Returns (state, residual norm, Q after each kept move)."""
    R, N = X.shape
    J = state.S.shape[0]
    nx = max(np.linalg.norm(X), 1e-300)
    sub = replace(st, max_iter=st.move_iter, tol=max(st.tol, 1e-5))
    one = np.ones(1, dtype=bool)
    kept: list[float] = []
    for _ in range(st.source_moves):
        improved = False
        for j in range(J):
            if err <= 1e-3 * nx:  # Q >= 0.999: nothing left for a move to find
                return state, err, kept
            rest = np.delete(np.arange(J), j)
            for target in ("partial", "refit"):
                # what source j has to explain: the partial residual at the current weights and
                # delays, else the residual after re-fitting the rows with the other sources alone
                if target == "partial":
                    A = shift_sources(state.S[rest], periodic[rest], state.T[:, rest], st.n_harmonics + 1)
                    Y = X - np.einsum("rj,rjn->rn", state.W[:, rest], A)
                else:
                    part = _State(state.S[rest].copy(), np.zeros((R, J - 1)), np.zeros((R, J - 1)))
                    for _ in range(3):
                        O = _step_a(X, part, periodic[rest], use[:, rest], st, st.sweeps, rng)
                    Y = X - O
                s1 = spectral_sources(Y, 1, st.n_harmonics, rng)
                s1 = _run(Y, s1, one, np.ones((R, 1), dtype=bool), sub, rng)[0].S
                S0 = state.S.copy()
                S0[j] = s1[0]
                cand, e, *_ = _run(X, S0, periodic, use, sub, rng)
                if e < err * (1.0 - 1e-4):
                    state, err, improved = cand, e, True
                    kept.append(float(1.0 - e / nx))
                    break
        if not improved:
            break
    return state, err, kept


MIN_SOURCES_FOR_NONPERIODIC = 4


def default_periodic_flags(n_sources: int, data: DataMatrix) -> np.ndarray:
    """J periodic sources for looping clips only; J-1 periodic + 1 non-periodic when the data has
    one-shot clips and J >= 4 (thesis: 3 periodic + 1 non-periodic). With fewer sources every
    source is periodic: the gait rows need them all, and on the shipped clips a non-periodic source
    at J = 2 or 3 costs more Q on the gaits than it gains on the one-shots."""
    flags = np.ones(n_sources, dtype=bool)
    if n_sources >= MIN_SOURCES_FOR_NONPERIODIC and not np.all(data.clip_periodic):
        flags[-1] = False
    return flags


def _usage(data: DataMatrix, periodic: np.ndarray) -> np.ndarray:
    row_oneshot = ~data.row_periodic
    return np.where(periodic[None, :], True, row_oneshot[:, None])


def single_thread():
    """Context manager: one BLAS thread. The matrices here are small; several BLAS threads on a
    shared machine only spin (measured: a 3-source fit 18 s with them vs 2 s without)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover
        from contextlib import nullcontext

        return nullcontext()
    return threadpool_limits(1)


def fit_anechoic(data: DataMatrix, n_sources: int, *, periodic: Sequence[bool] | None = None,
                 settings: AnechoicSettings = AnechoicSettings(), seed: int | np.random.Generator = 0,
                 init_sources: Sequence[np.ndarray] = (), progress=None) -> AnechoicFit:
    """Fit shared sources and per-clip means, weights and delays to ``data``.

    n_sources: J. periodic: (J,) flags (default :func:`default_periodic_flags`). seed: int or
    numpy Generator for the random restarts. init_sources: extra initial source arrays (J, N) tried
    before the built-in restarts. Returns an :class:`AnechoicFit` whose model has one style per clip.
    Runs with one BLAS thread (:func:`single_thread`).
    """
    with single_thread():
        return _fit_anechoic(data, n_sources, periodic, settings, seed, init_sources, progress)


def _fit_anechoic(data, n_sources, periodic, settings, seed, init_sources, progress) -> AnechoicFit:
    if n_sources < 1:
        raise ShapeError(f"n_sources must be >= 1, got {n_sources}")
    X = data.centred
    R, N = X.shape
    st = settings
    if not 1 <= st.n_harmonics < N / 2:
        raise ShapeError(f"n_harmonics must be in 1..{(N - 1) // 2} for a grid of {N} samples, got {st.n_harmonics}")
    per = default_periodic_flags(n_sources, data) if periodic is None else np.asarray(periodic, dtype=bool)
    if per.shape != (n_sources,):
        raise ShapeError(f"periodic flags have shape {per.shape}, expected ({n_sources},)")
    if (~per).any() and np.all(data.clip_periodic):
        raise ShapeError("non-periodic sources need at least one one-shot clip in the data")
    use = _usage(data, per)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    inits: list[tuple[str, np.ndarray]] = [(f"given{k}", np.array(s, dtype=float)) for k, s in enumerate(init_sources)]
    kinds = ["harmonic", "pca"] + ["random"] * max(0, st.restarts - 2)
    kinds = (["spectral"] if st.spectral else []) + kinds[:max(st.restarts, 0 if st.spectral else 1)]
    for kind in kinds:
        inits.append((kind, _initial_sources(kind, X, per, use, st, rng)))
    best = None
    restart_q = []
    nx = max(np.linalg.norm(X), 1e-300)
    row_rng = rng if st.row_restarts else None
    for name, S0 in inits:
        if S0.shape != (n_sources, N):
            raise ShapeError(f"initial sources {name} have shape {S0.shape}, expected ({n_sources}, {N})")
        S0 = S0.copy()
        S0[per] = _band_limit(S0[per], st.n_harmonics)
        state, err, hist, it, conv = _run(X, S0, per, use, st, row_rng)
        restart_q.append(1.0 - err / nx)
        if best is None or err < best[1]:
            best = (state, err, hist, it, conv, name)
        if progress is not None:
            progress.update(1)
    state, err, hist, it, conv, name = best
    move_q: list[float] = []
    if st.source_moves > 0 and n_sources > 1 and per.all() and np.all(data.clip_periodic) and err > 1e-3 * nx:
        moved, e, move_q = _source_moves(X, state, err, per, use, st, rng)
        if move_q:  # converge the moved state with the full settings; keep it if better
            s2, e2, h2, it2, c2 = _run(X, moved.S, per, use, st, row_rng, start=moved)
            if e2 < err:
                state, err, hist, it, conv, name = s2, e2, h2, it2, c2, name + "+moves"
    O = np.einsum("rj,rjn->rn", state.W, shift_sources(state.S, per, state.T))
    q, ev = quality(X, O)
    info = {"q": q, "explained_variance": ev, "n_iter": it, "converged": conv, "init": name,
            "restart_q": restart_q, "n_harmonics": st.n_harmonics, "tol": st.tol,
            "max_nonperiodic_delay": st.np_delay(N), "n_samples": N,
            "seed": seed if isinstance(seed, int) else None, "clips": list(data.clip_names),
            "clip_q": clip_quality(data, X, O), "move_q": move_q}
    model = _model_from_state(data, state, per, "anechoic", info)
    return AnechoicFit(model, q, ev, it, conv, hist, tuple(restart_q))


def _model_from_state(data: DataMatrix, state: _State, periodic: np.ndarray, method: str, info: dict,
                      means: np.ndarray | None = None) -> SynergyModel:
    means = data.means if means is None else means
    styles = {}
    for k, name in enumerate(data.clip_names):
        rows = data.clip_rows(k)
        styles[name] = Style(name, means[rows].copy(), state.W[rows].copy(), state.T[rows].copy(),
                             float(data.clip_periods_s[k]), bool(data.clip_periodic[k]))
    return SynergyModel(sources=state.S.copy(), source_periodic=np.asarray(periodic, dtype=bool).copy(),
                        channels=data.channels, styles=styles, method=method, info=info)


def fit_clips(clips: Sequence[Clip], n_sources: int, *, n_samples: int = DEFAULT_N_SAMPLES, **kwargs) -> AnechoicFit:
    """:func:`fit_anechoic` on :func:`~synergait.learning.datasets.build_matrix` of ``clips``."""
    return fit_anechoic(build_matrix(clips, n_samples), n_sources, **kwargs)


# ---------------------------------------------------------------------------------------------
# reconstruction, refit, delay ambiguity


def reconstruct(model: SynergyModel, style: Style | str, centred: bool = False) -> np.ndarray:
    """The style's channels on the model's grid, array (D, N) [rad]: ``m + sum_j w s_j(t - tau)``.

    centred=True leaves out the means. Works for every method (baselines have zero delays).
    """
    if isinstance(style, str):
        style = model.style(style)
    A = shift_sources(model.sources, model.source_periodic, style.delays)
    O = np.einsum("rj,rjn->rn", style.weights, A)
    return O if centred else O + style.means[:, None]


def model_quality(model: SynergyModel, data: DataMatrix) -> tuple[float, float]:
    """(Q, EV) of the model's styles (one per clip of ``data``, by name) on the centred data."""
    X = data.centred
    O = np.vstack([reconstruct(model, name) for name in data.clip_names]) - data.means[:, None]
    return quality(X, O)


def _check_compatible(model: SynergyModel, data: DataMatrix, what: str) -> None:
    if tuple(data.channels) != tuple(model.channels):
        raise ModelArtifactError(f"{what}: channels ({len(data.channels)}: {', '.join(data.channels[:3])}, ...) do "
                                 f"not match the model's ({model.n_channels}: {', '.join(model.channels[:3])}, ...)")


def refit(model: SynergyModel, clip: Clip, *, settings: AnechoicSettings | None = None,
          max_iter: int = 40, seed: int = 0) -> tuple[Style, float, float]:
    """Fit only means, weights and delays of a new clip to the model's fixed sources.

    The clip is put on the model's grid (:func:`build_matrix` with N = model.n_samples); a looping
    clip uses the periodic sources only, a one-shot clip all of them. Step (a) of the fit is
    iterated with the sources fixed (rows are independent; fresh greedy starts per row in a random
    order, ``seed``, are kept where they fit better). For a model with canonical styles
    (:func:`canonicalize`) the style is then made canonical with respect to the model's styles
    (:func:`canonical_delays` with the model as reference; weights and delays re-estimated on their
    branch), so that it morphs with them by eq. 5.4. Returns (Style, Q, EV).
    """
    with single_thread():
        return _refit(model, clip, settings, max_iter, seed)


def _refit(model, clip, settings, max_iter, seed):
    N = model.n_samples
    data = build_matrix([clip], N)
    _check_compatible(model, data, f"clip {clip.name!r} ({clip.source or 'no file'})")
    # an anechoic model's sources are band-limited to K harmonics; a baseline's are not (all bins)
    K = int(model.info["n_harmonics"]) if model.method == "anechoic" and "n_harmonics" in model.info else (N - 1) // 2
    st = settings or AnechoicSettings(n_harmonics=K, max_nonperiodic_delay=model.info.get("max_nonperiodic_delay"))
    X = data.centred
    per = np.asarray(model.source_periodic, dtype=bool)
    use = _usage(data, per)
    state = _State(S=np.array(model.sources, dtype=float), W=np.zeros((X.shape[0], model.n_sources)),
                   T=np.zeros((X.shape[0], model.n_sources)))
    prev = np.inf
    best = None
    rng = np.random.default_rng(seed)
    for it in range(1, max_iter + 1):
        fresh = it <= 10 or it % 3 == 0  # fresh greedy starts per row, kept where they fit better
        O = _step_a(X, state, per, use, st, st.sweeps, rng if fresh else None)
        err = float(np.linalg.norm(X - O))
        if best is None or err < best[0]:
            best = (err, state.W.copy(), state.T.copy(), O)
        if it > 10 and np.isfinite(prev) and abs(prev - err) <= st.tol * prev:
            break
        prev = err
    _, W, T, O = best
    T = np.where(per[None, :], _wrap(T, N), T) * (W != 0)
    style = Style(clip.name, data.means, W, T, float(clip.duration), bool(clip.loops))
    if model.info.get("canonical_styles") and per.any():
        style, O = _canonical_refit(model, style, data, X, per, use, st)
    q, ev = quality(X, O)
    return style, q, ev


#: A refit row keeps its own (non-canonical) pairs only where they leave less residual than every
#: canonical choice by this fraction of the row's energy (see :func:`_canonical_refit`).
RAW_PAIR_MARGIN = 0.01
#: A canonical model's looping row goes back to the raw fit's pairs where those leave less residual
#: by this fraction of the row's energy (:func:`canonicalize`, :func:`_keep_raw_rows`) ...
CANONICAL_RAW_MARGIN = 0.01
#: ... and by more than this factor times the energy the eq. 5.4 blends of its channel lose (:func:`_raw_morph_cost`).
CANONICAL_RAW_MORPH_WEIGHT = 0.004


def _canonical_refit(model: SynergyModel, style: Style, data: DataMatrix, X: np.ndarray, per: np.ndarray,
                     use: np.ndarray, st: AnechoicSettings) -> tuple[Style, np.ndarray]:
    """A refit style made canonical with respect to the model's styles (:func:`canonical_delays` with
    the model as reference, each candidate's fit cost included), weights and delays then re-estimated
    on their branch (least squares, then Levenberg-Marquardt on a looping clip's rows). A looping
    clip's rows are also started from every model style's pairs of that channel (canonical already)
    and from the plain refit's own pairs, and polished; per row the best canonical fit is kept, or the
    plain refit's pairs where they fit clearly better (:data:`RAW_PAIR_MARGIN`). Measured on whole BVH
    walks (tests/data/bvh) on the shipped model: canonical only, Q 0.81 (CMU) and 0.85 (Mixamo); with
    the margin 0.01, 0.86 and 0.87, while a shipped clip's refit stays canonical (midpoints >= 0.92).
    A foreign rig's style still morphs with the model's styles at midpoint amplitude 0.54-0.66 only."""
    R, N = X.shape
    K = st.n_harmonics
    pidx = np.flatnonzero(per)
    refs = [s for s in model.styles.values() if s.periodic]
    looping = style.periodic and len(refs) > 0 and len(pidx) > 0
    if looping:
        starts_w = np.stack([style.weights[:, pidx]] + [s.weights[:, pidx] for s in refs], axis=1)  # (R, B, Jp)
        starts_t = np.stack([style.delays[:, pidx]] + [s.delays[:, pidx] for s in refs], axis=1)
        B = starts_w.shape[1]
        Xf = np.fft.rfft(X, axis=1)[:, 1:K + 1]
        Sf = np.fft.rfft(model.sources[pidx], axis=1)[:, 1:K + 1]
        T0 = starts_t.reshape(R * B, -1)
        W1, T1, cost = _lm_rows(np.repeat(Xf, B, axis=0), Sf, starts_w.reshape(R * B, -1), T0, N, 30)
        T1 = (T0 + _wrap(T1 - T0, N)).reshape(R, B, -1)
        W1, cost = W1.reshape(R, B, -1), cost.reshape(R, B)
        k = np.argmin(cost, axis=1)
        W, T = np.zeros_like(style.weights), np.zeros_like(style.delays)
        W[:, pidx], T[:, pidx] = W1[np.arange(R), k], T1[np.arange(R), k]
        style = replace(style, weights=W, delays=T)
    one = SynergyModel(model.sources, model.source_periodic, model.channels, {style.name: style},
                       model.method, info={"n_harmonics": st.n_harmonics})
    unary = _fit_cost(one, data, X, per, st, 30)
    Wd, Td = canonical_delays(one, float(model.info.get("canonical_threshold", 0.7)), styles=[style.name],
                              reference=model, unary=unary)
    u = use & (Wd[style.name] != 0)
    state = _State(np.array(model.sources, dtype=float), Wd[style.name], Td[style.name])
    state.W = _refit_weights(X, shift_sources(state.S, per, state.T), u, st.ridge)
    if looping:
        _polish_fixed_branch(X, state, per, u, st, np.arange(R), 30)
        O = np.einsum("rj,rjn->rn", state.W, shift_sources(state.S, per, state.T))
        res = np.einsum("rn,rn->r", X - O, X - O)
        outside = np.einsum("rn,rn->r", X, X) - 2.0 / N * np.sum(np.abs(Xf) ** 2, axis=1)  # beyond bins 1..K
        ref_res = 2.0 / N * cost + outside[:, None]
        kb = 1 + np.argmin(ref_res[:, 1:], axis=1)  # best start from a model style's (canonical) pairs
        best_canonical = np.minimum(res, ref_res[np.arange(R), kb])
        # the plain refit's own pairs only where they fit the row clearly better than every canonical choice
        raw = ref_res[:, 0] < best_canonical - RAW_PAIR_MARGIN * np.einsum("rn,rn->r", X, X)
        kb = np.where(raw, 0, kb)
        rows = np.flatnonzero(raw | (ref_res[np.arange(R), kb] < res))
        state.W[np.ix_(rows, pidx)] = W1[rows, kb[rows]]
        state.T[np.ix_(rows, pidx)] = T1[rows, kb[rows]]
    O = np.einsum("rj,rjn->rn", state.W, shift_sources(state.S, per, state.T))
    return replace(style, weights=state.W, delays=state.T), O


def _source_step(X, state, per, use, st) -> None:
    """One source update with the delays fixed: sources re-estimated and scaled to unit RMS, weights
    refitted by least squares (``state`` modified in place)."""
    _update_sources(X, state, per, use, st)
    rms = np.sqrt(np.mean(state.S ** 2, axis=1))
    state.S /= np.where(rms > 0, rms, 1.0)[:, None]
    state.W = _refit_weights(X, shift_sources(state.S, per, state.T), use, st.ridge)


def _better(best, X, state, per):
    """``best`` = (Q, state copy), replaced by ``state`` where it reconstructs X better."""
    q = quality(X, np.einsum("rj,rjn->rn", state.W, shift_sources(state.S, per, state.T)))[0]
    return (q, _State(state.S.copy(), state.W.copy(), state.T.copy())) if q > best[0] else best


def near_period_order(source: np.ndarray, threshold: float = 0.7) -> int:
    """n such that a periodic source (N,) has near-period N/n (1 if none), from its circular
    autocorrelation: the highest local maximum at a lag 0 < L <= N/2 that reaches ``threshold``
    of the zero-lag value gives n = round(N / L)."""
    s = np.asarray(source, dtype=float)
    N = len(s)
    F = np.fft.rfft(s - s.mean())
    ac = np.fft.irfft(np.abs(F) ** 2, n=N)
    if ac[0] <= 0:
        return 1
    ac = ac / ac[0]
    lags = np.arange(1, N // 2 + 1)
    prev, nxt = ac[(lags - 1) % N], ac[(lags + 1) % N]
    peaks = lags[(ac[lags] >= prev) & (ac[lags] >= nxt) & (ac[lags] >= threshold)]
    if len(peaks) == 0:
        return 1
    L = int(peaks[np.argmax(ac[peaks])])
    # refine the peak lag parabolically before rounding N / L
    a, b, c = ac[(L - 1) % N], ac[L], ac[(L + 1) % N]
    d = a - 2 * b + c
    Lf = L + (0.5 * (a - c) / d if d < 0 else 0.0)
    return max(1, int(round(N / Lf)))


def _refit_setup(model: SynergyModel, data, what: str, settings) -> tuple:
    """(settings, periodic-source mask) for re-fitting ``model`` on ``data``: the data must match the model's
    channels and grid (ShapeError naming ``what``); settings default to the model's own harmonics and delays."""
    _check_compatible(model, data, f"{what}: data")
    if data.n_samples != model.n_samples:
        raise ShapeError(f"{what}: data has {data.n_samples} samples, the model {model.n_samples}")
    st = settings or AnechoicSettings(n_harmonics=int(model.info.get("n_harmonics", 10)),
                                      max_nonperiodic_delay=model.info.get("max_nonperiodic_delay"))
    return st, np.asarray(model.source_periodic, dtype=bool)


def correct_delay_ambiguity(model: SynergyModel, data: DataMatrix, threshold: float = 0.7,
                            refine_iter: int = 20, settings: AnechoicSettings | None = None) -> tuple[SynergyModel, dict]:
    """Eq. 5.3: for each periodic source of near-period N/n (:func:`near_period_order` with
    ``threshold``), ``tau <- tau - q N/n`` with q minimising |tau| (so tau in [-N/2n, N/2n]); then the
    weights are re-estimated by least squares with the delays fixed. With ``refine_iter > 0`` the
    sources and weights are then re-fitted alternately for that many rounds, delays still fixed
    (this lets the source lose the part that is not N/n-periodic, which the shift cannot carry).

    Returns (new model, report): ``q_before``, ``q_weights`` (after the weight re-fit),
    ``q_after`` (after the refinement) and the explained variances, and n per source.
    """
    st, per = _refit_setup(model, data, "correct_delay_ambiguity", settings)
    N = model.n_samples
    orders = [near_period_order(s, threshold) if p else 1 for s, p in zip(model.sources, per)]
    q0, ev0 = model_quality(model, data)
    X = data.centred
    W = np.vstack([model.style(n).weights for n in data.clip_names])
    T = np.vstack([model.style(n).delays for n in data.clip_names])
    use = _usage(data, per) & (W != 0)
    for j, n in enumerate(orders):
        if per[j]:
            p = N / n
            T[:, j] = T[:, j] - np.round(T[:, j] / p) * p
    W = _refit_weights(X, shift_sources(model.sources, per, T), use, st.ridge)
    state = _State(np.array(model.sources, dtype=float), W, T)
    O = np.einsum("rj,rjn->rn", W, shift_sources(state.S, per, T))
    q_w, ev_w = quality(X, O)
    best = (q_w, _State(state.S.copy(), state.W.copy(), state.T.copy()))
    for _ in range(refine_iter):
        _source_step(X, state, per, use, st)
        best = _better(best, X, state, per)
    state = best[1]
    info = dict(model.info)
    new = _model_from_state(data, state, per, model.method, info)
    q1, ev1 = model_quality(new, data)
    report = {"near_period_order": orders, "q_before": q0, "q_weights": q_w, "q_after": q1,
              "explained_variance_before": ev0, "explained_variance_weights": ev_w, "explained_variance_after": ev1}
    info.update({"delay_ambiguity_corrected": True, "q_before_correction": q0, "q": q1, "explained_variance": ev1,
                 "near_period_order": orders, "clip_q": clip_quality(data, X, np.vstack(
                     [reconstruct(new, n, centred=True) for n in data.clip_names]))})
    return replace(new, info=info), report


# ---------------------------------------------------------------------------------------------
# canonical styles: one representation of every (channel, source) pair across a model's styles


def ambiguity_lags(source: np.ndarray, threshold: float = 0.7) -> tuple[np.ndarray, np.ndarray]:
    """The lags at which a periodic source (N,) nearly repeats itself, up to sign.

    Circular autocorrelation ``ac(L)`` (normalised, ``ac(0) = 1``); every local extremum at a lag
    0 < L < N with ``|ac(L)| >= threshold`` makes ``w s(t - tau)`` and ``sign(ac(L)) w s(t - tau - L)``
    (nearly) the same signal: a positive peak is the near-period of eq. 5.3, a negative one a
    near-anti-period (a sinusoid's half period: ``(w, tau) == (-w, tau + N/2)``). Returns
    (lags (L,) [samples], signs (L,)), lag 0 with sign +1 first.
    """
    s = np.asarray(source, dtype=float)
    N = len(s)
    F = np.fft.rfft(s - s.mean())
    ac = np.fft.irfft(np.abs(F) ** 2, n=N)
    lags, signs = [0.0], [1.0]
    if ac[0] <= 0:
        return np.array(lags), np.array(signs)
    ac = ac / ac[0]
    for L in range(1, N):
        a, b, c = ac[L - 1], ac[L], ac[(L + 1) % N]
        is_max, is_min = b >= a and b >= c, b <= a and b <= c
        if (is_max or is_min) and abs(b) >= threshold:
            d = a - 2.0 * b + c
            lags.append(L + (0.5 * (a - c) / d if d != 0 else 0.0))
            signs.append(1.0 if is_max else -1.0)
    return np.array(lags), np.array(signs)


MORPH_ETAS = tuple((2 * k + 1) / 16 for k in range(8))  # 1/16 .. 15/16: no aliasing of delay offsets


def _midpoint_cost(P: np.ndarray, om: np.ndarray, wa, ta, wb, tb) -> np.ndarray:
    """Energy lost by eq. 5.4 blends of two (weight, delay) pairs of one source: summed over
    ``eta`` in :data:`MORPH_ETAS`, the squared distance between ``w_eta s(t - tau_eta)`` (blended
    weight and delay) and the blend of the two signals, per harmonic (P: the source's power per
    harmonic (K,), om: 2 pi k / N). More than the midpoint alone: delays 2N apart have the same
    midpoint signal, and for a source dominated by harmonic k delays 4N/k apart have the same
    signal at eta = 1/4, 1/2, 3/4. Arrays broadcast."""
    wa, ta, wb, tb = (np.asarray(v, dtype=float)[..., None] for v in (wa, ta, wb, tb))
    total = 0.0
    for eta in MORPH_ETAS:
        mix = (eta * wa + (1 - eta) * wb) * np.exp(-1j * om * (eta * ta + (1 - eta) * tb))
        avg = eta * wa * np.exp(-1j * om * ta) + (1 - eta) * wb * np.exp(-1j * om * tb)
        d = mix - avg
        total = total + np.sum(P * (d.real ** 2 + d.imag ** 2), axis=-1)
    return total


def _choose_equivalents(cw: np.ndarray, ct: np.ndarray, P: np.ndarray, om: np.ndarray, anchors: np.ndarray,
                        unary: np.ndarray | None = None, rounds: int = 20) -> np.ndarray:
    """One candidate per style (candidates cw, ct: (S, C)) minimising the summed midpoint cost over
    all pairs of styles plus ``unary`` (S, C) (each candidate's own cost). Coordinate descent,
    seeded by each style's own pair in turn (``anchors`` (S,): index of the unshifted candidate) and
    a greedy placement of the others; the best end is returned, array (S,) of candidate indices."""
    S, C = cw.shape
    # cost[a, b, ca, cb] between candidate ca of style a and cb of style b
    cost = _midpoint_cost(P, om, cw[:, None, :, None], ct[:, None, :, None], cw[None, :, None, :], ct[None, :, None, :])
    base = np.zeros((S, C)) if unary is None else np.asarray(unary, dtype=float)
    idx = np.arange(S)
    best, best_cost = None, np.inf
    for seed in range(S) if S > 1 else [0]:
        pick = np.full(S, -1)
        pick[seed] = anchors[seed]
        order = [seed] + [k for k in range(S) if k != seed]
        for k in order[1:]:  # greedy: nearest to the styles already placed
            placed = pick >= 0
            pick[k] = int(np.argmin(base[k] + cost[k, idx[placed], :, pick[placed]].sum(axis=0)))
        if S == 1:
            pick[0] = int(np.argmin(base[0]))
        for _ in range(rounds):
            changed = False
            for k in range(S):
                others = idx != k
                c = base[k] + cost[k, idx[others], :, pick[others]].sum(axis=0)
                new = int(np.argmin(c))
                if c[new] < c[pick[k]] - 1e-15:
                    pick[k], changed = new, True
            if not changed:
                break
        total = base[idx, pick].sum() + 0.5 * cost[idx[:, None], idx[None, :], pick[:, None], pick[None, :]].sum()
        if total < best_cost - 1e-15:
            best, best_cost = pick.copy(), total
    return best


def _candidates(w: np.ndarray, t: np.ndarray, lags: np.ndarray, signs: np.ndarray, N: int):
    """All equivalent pairs of (w, t) (S,): lags (+ whole periods -N, 0, N). Returns cw, ct (S, C) and
    the index of the unshifted candidate."""
    shifts = np.concatenate([lags + m * N for m in (0, -1, 1)])
    sg = np.concatenate([signs] * 3)
    return w[:, None] * sg[None], t[:, None] + shifts[None], 0


def canonical_delays(model: SynergyModel, threshold: float = 0.7, styles: Sequence[str] | None = None,
                     reference: SynergyModel | None = None, unary=None,
                     morph_weight: float = 1.0) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per style, the weights and delays (D, J) of the equivalent pairs (:func:`ambiguity_lags`) that make
    every channel's representation of every periodic source consistent across the styles.

    For each (channel, source) one equivalent pair per style is chosen so that ``morph_weight`` times
    the summed :func:`_midpoint_cost` over all pairs of looping styles (the energy the eq. 5.4 midpoint
    of two styles loses against the average of their signals), plus ``unary(j, i, names, cw, ct)``
    (an array (S, C): the fit cost of each candidate of each style, None: 0) is smallest. One-shot
    styles keep their pairs (they are not blended by eq. 5.4: the CPG adds them on top). Whole
    periods are allowed (delays are not wrapped, so that eq. 5.4's linear blend of two delays is the
    blend of the two signals); each group is then moved by whole periods so its |w|-weighted mean
    delay lies in [-N/2, N/2). With ``reference`` (a model with the same sources), the looping
    styles of ``model`` listed in ``styles`` are instead placed against all of the reference's
    looping styles, which stay as they are (a refit made canonical with respect to a model).
    Returns ({name: W}, {name: T}) (copies; the model is not changed).
    """
    N = model.n_samples
    per = np.flatnonzero(model.source_periodic)
    names = list(styles) if styles is not None else list(model.styles)
    W = {n: np.array(model.style(n).weights, dtype=float) for n in names}
    T = {n: np.array(model.style(n).delays, dtype=float) for n in names}
    info = (model if reference is None else reference).info
    K = int(info.get("n_harmonics", (N - 1) // 2))
    om = _TWO_PI * np.arange(1, K + 1) / N
    ref_styles = [] if reference is None else [s for s in reference.styles.values() if s.periodic]
    loop = [n for n in names if model.style(n).periodic] if reference is None else []
    # one-shot styles are not morphed (the CPG plays them on top): they keep their best pairs
    shot = [n for n in names if n not in loop and model.style(n).periodic]
    scale = 2.0 / N * morph_weight  # harmonic power -> time-domain energy
    for j in per:
        src = model.sources[j]
        P = scale * np.abs(np.fft.rfft(src)[1:K + 1]) ** 2
        lags, signs = ambiguity_lags(src, threshold)
        for i in range(model.n_channels):
            if loop:
                w = np.array([W[n][i, j] for n in loop])
                t = _wrap(np.array([T[n][i, j] for n in loop]), N)
                cw, ct, a0 = _candidates(w, t, lags, signs, N)
                u = None if unary is None else unary(j, i, loop, cw, ct)
                pick = _choose_equivalents(cw, ct, P, om, np.full(len(loop), a0), unary=u)
                w, t = cw[np.arange(len(loop)), pick], ct[np.arange(len(loop)), pick]
                wt = np.abs(w)
                mean = float(np.sum(wt * t) / wt.sum()) if wt.sum() > 0 else 0.0
                t = t - np.round(mean / N) * N
                for k, n in enumerate(loop):
                    W[n][i, j], T[n][i, j] = w[k], t[k]
                fw, ft = w, t
            else:
                fw = np.array([s.weights[i, j] for s in ref_styles])
                ft = np.array([s.delays[i, j] for s in ref_styles])
            for n in shot:
                cw, ct, a0 = _candidates(np.array([W[n][i, j]]), _wrap(np.array([T[n][i, j]]), N), lags, signs, N)
                c = _midpoint_cost(P, om, cw[0][:, None], ct[0][:, None], fw[None], ft[None]).sum(axis=1)
                if unary is not None:
                    c = c + unary(j, i, [n], cw, ct)[0]
                k = int(np.argmin(c))
                W[n][i, j], T[n][i, j] = cw[0, k], ct[0, k]
    return W, T


def _polish_fixed_branch(X: np.ndarray, state: _State, per: np.ndarray, use: np.ndarray, st: AnechoicSettings,
                         looping_rows: np.ndarray, iters: int) -> None:
    """Levenberg-Marquardt on the weights and delays of the looping rows (periodic sources), sources
    fixed, keeping every delay on its branch (the result is unwrapped back next to the start)."""
    if iters <= 0 or not len(looping_rows):
        return
    K = st.n_harmonics
    N = X.shape[1]
    pidx = np.flatnonzero(per)
    Xf = np.fft.rfft(X[looping_rows], axis=1)[:, 1:K + 1]
    Sf = np.fft.rfft(state.S[pidx], axis=1)[:, 1:K + 1]
    T0 = state.T[np.ix_(looping_rows, pidx)]
    W1, T1, _ = _lm_rows(Xf, Sf, state.W[np.ix_(looping_rows, pidx)], T0, N, iters)
    state.W[np.ix_(looping_rows, pidx)] = W1
    state.T[np.ix_(looping_rows, pidx)] = T0 + _wrap(T1 - T0, N)


def _fit_cost(model: SynergyModel, data: DataMatrix, X: np.ndarray, per: np.ndarray, st: AnechoicSettings,
              polish_iter: int):
    """The ``unary`` of :func:`canonical_delays` for a model fitted to ``data``: the residual energy of a
    style's row of channel i when source j takes a candidate pair, the other sources' pairs of the row
    re-estimated locally (looping rows: Levenberg-Marquardt on the periodic sources' weights and delays;
    one-shot rows: least-squares weights)."""
    N = X.shape[1]
    K = st.n_harmonics
    D = data.n_channels
    pidx = np.flatnonzero(per)
    Sf = np.fft.rfft(model.sources[pidx], axis=1)[:, 1:K + 1]
    W = np.vstack([model.style(n).weights for n in data.clip_names])
    T = np.vstack([model.style(n).delays for n in data.clip_names])
    use = _usage(data, per) & (W != 0)
    rowp = data.row_periodic
    names = list(data.clip_names)
    Xf = np.fft.rfft(X, axis=1)[:, 1:K + 1]
    outside = np.einsum("rn,rn->r", X, X) - 2.0 / N * np.sum(np.abs(Xf) ** 2, axis=1)  # energy beyond bins 1..K

    def unary(j, i, styles, cw, ct):
        S_, C = cw.shape
        rows = np.array([names.index(n) * D + i for n in styles])
        out = np.empty((S_, C))
        for k, r in enumerate(rows):
            Wr = np.repeat(W[r][None], C, axis=0)
            Tr = np.repeat(T[r][None], C, axis=0)
            Wr[:, j], Tr[:, j] = cw[k], ct[k]
            if rowp[r] and polish_iter > 0:
                _, _, cost = _lm_rows(np.repeat(Xf[r][None], C, axis=0), Sf, Wr[:, pidx], Tr[:, pidx], N, polish_iter)
                out[k] = 2.0 / N * cost + outside[r]
            else:
                A = shift_sources(model.sources, per, Tr)  # (C, J, N)
                Wc = _refit_weights(np.repeat(X[r][None], C, axis=0), A, np.repeat(use[r][None], C, axis=0), st.ridge)
                res = X[r][None] - np.einsum("cj,cjn->cn", Wc, A)
                out[k] = np.einsum("cn,cn->c", res, res)
        return out

    return unary


def canonicalize(model: SynergyModel, data: DataMatrix, threshold: float = 0.7, refine_iter: int = 20,
                 polish_iter: int = 30, fit_weight: float = 1.0, rounds: int = 15,
                 settings: AnechoicSettings | None = None, seed: int | None = None,
                 round_refine: int = 5, raw_margin: float | None = None,
                 final_refine: int = 0, raw_morph_weight: float | None = None) -> tuple[SynergyModel, dict]:
    """Canonical styles: resolve the (weight, delay) ambiguities of every periodic source
    (:func:`ambiguity_lags`, positive and negative extrema of its autocorrelation) consistently
    across the model's styles (:func:`canonical_delays`), then re-estimate: weights by least squares
    with the delays fixed, then ``refine_iter`` rounds of sources (Fourier least squares), weights and
    a local Levenberg-Marquardt polish of the looping rows' weights and delays (``polish_iter``
    iterations, delays kept on their branch). The round with the best Q is kept.

    Replaces eq. 5.3's ``tau in [-N/2n, N/2n]`` (which puts equivalent delays of two styles on either
    side of the interval's edge, so their eq. 5.4 blend cancels).

    Then ``rounds`` rounds of the alternation with canonical styles: step (a) of the fit (delays and
    weights from the sources, one back-fitting sweep), step (b) (sources), and the canonical choice
    and re-estimation above (``round_refine`` rounds of its refinement) again; the round with the
    best Q is kept (the sources learn to make the consistent representation cheap; on the shipped clips Q goes from 0.876 after
    the first choice to 0.883 after 10 rounds, then stays). ``fit_weight`` scales each candidate's fit
    cost against the midpoint cost (:func:`canonical_delays`'s ``unary``; 10 instead of 1 changed Q by
    1e-4). ``seed``: fresh greedy per-row passes in step (a) (as the fit's), None: none (they did
    not raise Q on the shipped clips).

    Last, with ``raw_margin`` (default :data:`CANONICAL_RAW_MARGIN`; 0 or less: off), a looping row
    (style, channel) goes back to the input model's own pairs where they, re-estimated on the final
    sources, leave less residual than the canonical pairs by ``raw_margin`` of the row's energy and by
    more than ``raw_morph_weight`` (default :data:`CANONICAL_RAW_MORPH_WEIGHT`) times the energy the
    eq. 5.4 blends of its channel with the other styles lose (:func:`_keep_raw_rows`; the canonical
    choice moves one source's pair at a time, so it misses rows whose pairs differ in several sources
    at once), followed by ``final_refine`` rounds of the refinement (default 0: the sources stay those
    of the canonical rounds, so every other row is unchanged; 10 rounds raised Q by 5e-5 only).
    Measured on the shipped clips (4 sources, 15 rounds): 10 of 168 looping rows, Q 0.8831 -> 0.8839
    (raw fit 0.8889, drop 0.0050), morph_pose minimum 0.949 -> 0.948. Without the blend term the rows
    cost the walkers: margin 0.02 (19 rows, drop 0.0045) turns a physics walker's 60 deg left command
    into 33 deg of walking direction (44 deg before; tests/test_crowd_physics.py), margin 0.01 (39 rows,
    drop 0.0034) keeps the soldiers scenario from forming up; weight 0.002 (17 rows, drop 0.0043):
    38 deg, soldiers formed up only at 27.5 s. At weight 1 (the canonical choice's own trade-off) no
    row qualifies (the blends lose 20-500 times the fit gain).
    Returns (model, report) with ``q_before``, ``q_weights`` (after the first weight re-fit),
    ``q_canonical`` (before the raw rows), ``q_after``, ``q_rounds``, ``raw_rows`` (their number; the
    model's info lists them as "style/channel" under ``raw_pair_rows``) and the lags per source.
    """
    new, report = _canonical_once(model, data, threshold, refine_iter, polish_iter, fit_weight, settings)
    q_rounds = [report["q_after"]]
    best = (report["q_after"], new)
    st = settings or AnechoicSettings(n_harmonics=int(model.info.get("n_harmonics", 10)),
                                      max_nonperiodic_delay=model.info.get("max_nonperiodic_delay"))
    X = data.centred
    per = np.asarray(model.source_periodic, dtype=bool)
    use = _usage(data, per)
    rng = None if seed is None else np.random.default_rng(seed)
    cur = new
    for _ in range(rounds):
        W = np.vstack([cur.style(n).weights for n in data.clip_names])
        T = np.vstack([cur.style(n).delays for n in data.clip_names])
        state = _State(np.array(cur.sources, dtype=float), W, T)
        _step_a(X, state, per, use, st, st.sweeps, rng)
        _update_sources(X, state, per, use, st)
        rms = np.sqrt(np.mean(state.S ** 2, axis=1))
        state.S /= np.where(rms > 0, rms, 1.0)[:, None]
        cur, rep = _canonical_once(_model_from_state(data, state, per, model.method, dict(cur.info)), data,
                                   threshold, round_refine, polish_iter, fit_weight, settings)
        q_rounds.append(rep["q_after"])
        if rep["q_after"] > best[0]:
            best = (rep["q_after"], cur)
    new = best[1]
    q_canonical = best[0]
    raw_rows: list[str] = []
    raw_margin = CANONICAL_RAW_MARGIN if raw_margin is None else float(raw_margin)
    if raw_margin > 0:
        mw = CANONICAL_RAW_MORPH_WEIGHT if raw_morph_weight is None else float(raw_morph_weight)
        new, raw_rows = _keep_raw_rows(new, model, data, st, raw_margin, polish_iter, final_refine, mw)
    # whole periods only (exact: Q unchanged): undo the drift of poorly determined delays (small
    # weights) during the re-estimation, each group again next to its weighted mean
    Wd, Td = canonical_delays(new, np.inf, styles=data.clip_names)
    new = replace(new, styles={n: replace(s, weights=Wd[n], delays=Td[n]) for n, s in new.styles.items()})
    q1, ev1 = model_quality(new, data)
    report.update({"q_before": model_quality(model, data)[0], "q_after": q1, "explained_variance_after": ev1,
                   "q_rounds": q_rounds, "ambiguity_lags": new.info["ambiguity_lags"],
                   "q_canonical": q_canonical, "raw_rows": len(raw_rows)})
    info = dict(new.info)
    info.update({"q_before_canonical": report["q_before"], "q": q1, "explained_variance": ev1,
                 "canonical_rounds": rounds, "raw_pair_margin": raw_margin, "raw_rows": len(raw_rows),
                 "raw_pair_rows": raw_rows,
                 "clip_q": clip_quality(data, X, np.vstack([reconstruct(new, n, centred=True)
                                                            for n in data.clip_names]))})
    return replace(new, info=info), report


def _raw_morph_cost(data: DataMatrix, model: SynergyModel, W: np.ndarray, T: np.ndarray, rows: np.ndarray,
                    W1: np.ndarray, T1: np.ndarray, K: int) -> np.ndarray:
    """Per looping row (``rows``), how much more energy the eq. 5.4 blends (:func:`_midpoint_cost`) of its
    style with every other looping style lose on that channel when the row takes the pairs (W1, T1)
    (R, Jp) instead of its present ones (W, T (all rows, J)); each raw delay moved by the whole period
    that blends best."""
    N = model.n_samples
    D = data.n_channels
    pidx = np.flatnonzero(model.source_periodic)
    om = _TWO_PI * np.arange(1, K + 1) / N
    loop = np.flatnonzero(data.clip_periodic)
    out = np.zeros(len(rows))
    for jj, j in enumerate(pidx):
        P = 2.0 / N * np.abs(np.fft.rfft(model.sources[j])[1:K + 1]) ** 2
        for k, r in enumerate(rows):
            a, i = divmod(int(r), D)
            others = [b * D + i for b in loop if b != a]
            if not others:
                continue
            wb, tb = W[others, j], T[others, j]
            now = _midpoint_cost(P, om, W[r, j], T[r, j], wb, tb).sum()
            new = min(_midpoint_cost(P, om, W1[k, jj], T1[k, jj] + m * N, wb, tb).sum() for m in (-1, 0, 1))
            out[k] += new - now
    return out


def _keep_raw_rows(model: SynergyModel, raw: SynergyModel, data: DataMatrix, st: AnechoicSettings, margin: float,
                   polish_iter: int, refine: int, morph_weight: float = 0.0) -> tuple[SynergyModel, list[str]]:
    """``model`` (canonical) with its looping rows' periodic pairs replaced by ``raw``'s (the model before
    canonical styles; same clips and sources count) where those, polished on ``model``'s sources
    (Levenberg-Marquardt, ``polish_iter`` iterations), leave less residual than the row's canonical pairs
    by ``margin`` of the row's energy and by more than ``morph_weight`` times the energy the eq. 5.4
    blends of the row's style with the other looping styles would lose on that channel
    (:func:`_raw_morph_cost`, the canonical choice's own trade-off: a big channel keeps its canonical
    pairs); then ``refine`` rounds of branch-fixed polish, weights and sources
    (the best Q kept, never below ``model``'s). Returns (model, the replaced rows as "style/channel")."""
    X = data.centred
    N = X.shape[1]
    K = st.n_harmonics
    per = np.asarray(model.source_periodic, dtype=bool)
    pidx = np.flatnonzero(per)
    rows = np.flatnonzero(data.row_periodic)
    W = np.vstack([model.style(n).weights for n in data.clip_names])
    T = np.vstack([model.style(n).delays for n in data.clip_names])
    if not len(rows) or not len(pidx):
        return model, []
    T0 = np.vstack([raw.style(n).delays for n in data.clip_names])[np.ix_(rows, pidx)]
    W0 = np.vstack([raw.style(n).weights for n in data.clip_names])[np.ix_(rows, pidx)]
    Xf = np.fft.rfft(X[rows], axis=1)[:, 1:K + 1]
    W1, T1, cost = _lm_rows(Xf, np.fft.rfft(model.sources[pidx], axis=1)[:, 1:K + 1], W0, T0, N, polish_iter)
    T1 = T0 + _wrap(T1 - T0, N)
    energy = np.einsum("rn,rn->r", X[rows], X[rows])
    outside = energy - 2.0 / N * np.sum(np.abs(Xf) ** 2, axis=1)  # energy beyond bins 1..K
    O = np.einsum("rj,rjn->rn", W[rows], shift_sources(model.sources, per, T[rows]))
    res = np.einsum("rn,rn->r", X[rows] - O, X[rows] - O)
    gain = res - (2.0 / N * cost + outside)
    keep = gain > margin * energy
    if morph_weight > 0 and keep.any():  # and more than the eq. 5.4 blends with the other styles lose
        keep &= gain > morph_weight * _raw_morph_cost(data, model, W, T, rows, W1, T1, K)
    if not keep.any():
        return model, []
    W[np.ix_(rows[keep], pidx)], T[np.ix_(rows[keep], pidx)] = W1[keep], T1[keep]
    use = _usage(data, per) & (W != 0)
    state = _State(np.array(model.sources, dtype=float), W, T)
    best = _better((-np.inf, None), X, state, per)
    best = _refine_rounds(X, state, per, use, st, rows, polish_iter, refine, best)
    D = data.n_channels
    names = [f"{data.clip_names[r // D]}/{data.channels[r % D]}" for r in rows[keep]]
    return _model_from_state(data, best[1], per, model.method, dict(model.info)), names


def _refine_rounds(X, state, per, use, st, rows, polish_iter: int, rounds: int, best):
    """``rounds`` times: the delays of ``rows`` polished on their fixed branch, weights refitted, a source
    step; the best state (by Q) after each half-step is kept and returned as ``(q, state)``."""
    for _ in range(rounds):
        _polish_fixed_branch(X, state, per, use, st, rows, polish_iter)
        state.W = _refit_weights(X, shift_sources(state.S, per, state.T), use, st.ridge)
        best = _better(best, X, state, per)
        _source_step(X, state, per, use, st)
        best = _better(best, X, state, per)
    return best


def _canonical_once(model, data, threshold, refine_iter, polish_iter, fit_weight, settings):
    st, per = _refit_setup(model, data, "canonicalize", settings)
    q0, ev0 = model_quality(model, data)
    X = data.centred
    unary = _fit_cost(model, data, X, per, st, polish_iter) if fit_weight > 0 else None
    Wd, Td = canonical_delays(model, threshold, styles=data.clip_names, unary=unary,
                              morph_weight=1.0 / fit_weight if fit_weight > 0 else 1.0)
    W = np.vstack([Wd[n] for n in data.clip_names])
    T = np.vstack([Td[n] for n in data.clip_names])
    use = _usage(data, per) & (W != 0)
    state = _State(np.array(model.sources, dtype=float), W, T)
    state.W = _refit_weights(X, shift_sources(state.S, per, state.T), use, st.ridge)
    q_w, ev_w = quality(X, np.einsum("rj,rjn->rn", state.W, shift_sources(state.S, per, state.T)))
    looping = np.flatnonzero(data.row_periodic)
    best = (q_w, _State(state.S.copy(), state.W.copy(), state.T.copy()))
    best = _refine_rounds(X, state, per, use, st, looping, polish_iter, refine_iter, best)
    state = best[1]
    info = dict(model.info)
    new = _model_from_state(data, state, per, model.method, info)
    q1, ev1 = model_quality(new, data)
    lags = [ambiguity_lags(s, threshold)[0][1:].round(3).tolist() if p else [] for s, p in zip(state.S, per)]
    report = {"ambiguity_lags": lags, "q_before": q0, "q_weights": q_w, "q_after": q1,
              "explained_variance_before": ev0, "explained_variance_weights": ev_w, "explained_variance_after": ev1}
    info.update({"canonical_styles": True, "canonical_threshold": threshold, "q_before_canonical": q0, "q": q1,
                 "explained_variance": ev1, "ambiguity_lags": lags, "clip_q": clip_quality(data, X, np.vstack(
                     [reconstruct(new, n, centred=True) for n in data.clip_names]))})
    return replace(new, info=info), report
