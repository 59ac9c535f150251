"""Phase-plane maps of the online synergy CPG, learned by support vector regression (eq. 4.6-4.7).

For every periodic source j a Gaussian-kernel SVR ``f_j`` maps a point ``z = Sigma y`` of the
(scaled, circular) phase plane of a Van der Pol oscillator onto the source value; for the
non-periodic source a 1-D SVR maps the point-attractor state y in [0, 1] onto it. Delays are not
learned: the controller rotates z by ``phi_ij = -2 pi tau_ij / N`` before evaluating f_j
(``H_ij = Rot(phi_ij) Sigma``).

Conventions (the controller relies on them):

* Oscillator: ``y'' + zeta (y^2 - a) y' + w0^2 y = 0`` with ``zeta = eps w0 / a`` (the shape of the
  limit cycle depends on eps only; time scales with 1/w0). ``w0_ref`` is chosen so that the
  *measured* period of the uncoupled limit cycle equals the reference period ``period_ref_s``.
* ``Sigma = diag(1 / A_y, -1 / A_v)`` with A_y, A_v the limit cycle's amplitudes in y and y' at
  ``w0_ref`` (A_v scales with w0: the controller uses ``A_v w0 / w0_ref``). The minus sign makes
  the scaled cycle run **counter-clockwise** so that ``Rot(phi)`` with the thesis' sign
  ``phi = -2 pi tau / T`` delays the source by tau. Scaled phase angle 0 (the maximum of y) is
  source sample 0.
* Training set of a periodic map: the N equidistant samples of the uncoupled limit cycle (one per
  source sample) at ``radii`` scaled copies (default 0.5 .. 1.5) plus the origin. Off the
  attractor (``radial="scaled"``, the default) the target is the source value **times the radius**:
  ``f(r z(theta)) ~ r s(theta)``, so a resting oscillator (origin) gives the mean posture and an
  oscillator growing onto or decaying from its limit cycle fades the movement in or out smoothly
  (monotone in the radius, bounded). ``radial="held"`` trains the source value unchanged at every
  radius instead (amplitude-independent, but singular at the origin).
* One-shot map: the point attractor is triggered at t = 0 from y = 0 (u -> +u_abs, pulse
  ``pulse_amp`` [1/s] for ``pulse_s``); the map is learned from the states at the N source sample
  times ``k * window_s / (N - 1)`` (the one-shot window of the source) plus the two rest points.

The fitted maps travel with the model artifact as plain arrays in ``SynergyModel.extras`` (keys
``cpg_*``, no pickle); :func:`maps_to_extras` / :func:`maps_from_extras` convert.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from synergait.angles import TWO_PI

from .errors import ModelArtifactError, ShapeError
from .synergy_model import SynergyModel, Style

RADIAL_MODES = ("scaled", "held")


@dataclass(frozen=True)
class SVRMap:
    """A fitted Gaussian-kernel SVR as plain arrays.

    ``f(x) = sum_k dual[k] exp(-gamma |x - support[k]|^2) + intercept``.
    support: (n_sv, d); dual: (n_sv,); gamma [1 / input unit^2]; intercept.
    """

    support: np.ndarray
    dual: np.ndarray
    gamma: float
    intercept: float

    @property
    def n_support(self) -> int:
        return int(self.support.shape[0])

    @property
    def dim(self) -> int:
        return int(self.support.shape[1])

    @classmethod
    def from_sklearn(cls, svr) -> "SVRMap":
        """Copy the arrays out of a fitted ``sklearn.svm.SVR(kernel="rbf")``."""
        if svr.kernel != "rbf":
            raise ShapeError(f"SVRMap.from_sklearn: kernel {svr.kernel!r}, only 'rbf' is supported")
        return cls(np.array(svr.support_vectors_, dtype=float), np.array(svr.dual_coef_[0], dtype=float),
                   float(svr._gamma), float(svr.intercept_[0]))


@dataclass(frozen=True)
class PrimitiveMaps:
    """Everything the online CPG needs besides the SynergyModel.

    periodic: one SVRMap (d = 2) per periodic source, in the order of the model's periodic
        sources; periodic_index (J_p,): the model source index of each.
    one_shot: SVRMap (d = 1) of the non-periodic source or None; one_shot_index: its source
        index (-1 if none).
    eps, a: Van der Pol shape parameters (zeta = eps w0 / a). w0_ref [rad/s] gives the measured
        period period_ref_s [s]. amp_y, amp_v: limit-cycle amplitudes of y and y' at w0_ref.
    u_abs [1/s], pulse_amp [1/s], pulse_s [s], window_s [s]: one-shot point attractor and trigger.
    radial: "scaled" | "held" (see the module docstring). radii: the training radii.
    """

    periodic: tuple[SVRMap, ...]
    periodic_index: np.ndarray
    one_shot: SVRMap | None
    one_shot_index: int
    eps: float
    a: float
    w0_ref: float
    period_ref_s: float
    amp_y: float
    amp_v: float
    u_abs: float = 0.0
    pulse_amp: float = 0.0
    pulse_s: float = 0.0
    window_s: float = 0.0
    radial: str = "scaled"
    radii: tuple[float, ...] = field(default=(0.25, 0.5, 0.75, 1.0, 1.25, 1.5))

    @property
    def sigma(self) -> np.ndarray:
        """(2,) diagonal of Sigma at w0_ref (second entry negative: counter-clockwise cycle)."""
        return np.array([1.0 / self.amp_y, -1.0 / self.amp_v])

    def zeta(self, w0):
        return self.eps * np.asarray(w0, dtype=float) / self.a

    def w0_for_period(self, period_s):
        """Eigenfrequency [rad/s] whose limit cycle has period ``period_s`` [s] (exact: time scaling)."""
        return self.w0_ref * self.period_ref_s / np.asarray(period_s, dtype=float)


# ---------------------------------------------------------------------------------------------
# artifact I/O through SynergyModel.extras


def maps_to_extras(maps: PrimitiveMaps) -> dict[str, np.ndarray]:
    """Plain named arrays (``cpg_*``) for ``SynergyModel.extras``."""
    out: dict[str, np.ndarray] = {
        "cpg_params": np.array([maps.eps, maps.a, maps.w0_ref, maps.period_ref_s, maps.amp_y, maps.amp_v,
                                maps.u_abs, maps.pulse_amp, maps.pulse_s, maps.window_s,
                                float(RADIAL_MODES.index(maps.radial)), float(maps.one_shot_index)]),
        "cpg_radii": np.array(maps.radii, dtype=float),
        "cpg_periodic_index": np.asarray(maps.periodic_index, dtype=np.int64),
    }
    svrs = list(maps.periodic) + ([maps.one_shot] if maps.one_shot is not None else [])
    for k, m in enumerate(svrs):
        out[f"cpg_svr{k}_support"] = m.support
        out[f"cpg_svr{k}_dual"] = m.dual
        out[f"cpg_svr{k}_scalars"] = np.array([m.gamma, m.intercept])
    return out


def maps_from_extras(extras: dict[str, np.ndarray], where: str = "model") -> PrimitiveMaps:
    """Inverse of :func:`maps_to_extras`; ModelArtifactError if the entries are missing or malformed."""
    try:
        p = np.asarray(extras["cpg_params"], dtype=float)
        radii = tuple(float(r) for r in extras["cpg_radii"])
        pidx = np.asarray(extras["cpg_periodic_index"], dtype=np.int64)
    except KeyError as exc:
        raise ModelArtifactError(f"{where}: no fitted CPG maps (missing extras entry {exc.args[0]!r}); "
                                 f"fit them with synergait.learning.primitive_maps.fit_primitive_maps") from None
    if p.shape != (12,):
        raise ModelArtifactError(f"{where}: extras 'cpg_params' has shape {p.shape}, expected (12,)")
    one_idx = int(p[11])
    n = len(pidx) + (1 if one_idx >= 0 else 0)
    svrs = []
    for k in range(n):
        try:
            sup = np.asarray(extras[f"cpg_svr{k}_support"], dtype=float)
            dual = np.asarray(extras[f"cpg_svr{k}_dual"], dtype=float)
            g, b = np.asarray(extras[f"cpg_svr{k}_scalars"], dtype=float)
        except KeyError as exc:
            raise ModelArtifactError(f"{where}: CPG map {k}: missing extras entry {exc.args[0]!r}") from None
        if sup.ndim != 2 or dual.shape != (sup.shape[0],):
            raise ModelArtifactError(f"{where}: CPG map {k}: support {sup.shape} and dual {dual.shape} do not match")
        svrs.append(SVRMap(sup, dual, float(g), float(b)))
    return PrimitiveMaps(
        periodic=tuple(svrs[:len(pidx)]), periodic_index=pidx,
        one_shot=svrs[len(pidx)] if one_idx >= 0 else None, one_shot_index=one_idx,
        eps=float(p[0]), a=float(p[1]), w0_ref=float(p[2]), period_ref_s=float(p[3]), amp_y=float(p[4]),
        amp_v=float(p[5]), u_abs=float(p[6]), pulse_amp=float(p[7]), pulse_s=float(p[8]), window_s=float(p[9]),
        radial=RADIAL_MODES[int(p[10])], radii=radii)


def attach_maps(model: SynergyModel, maps: PrimitiveMaps) -> SynergyModel:
    """A copy of ``model`` whose extras carry ``maps`` (other extras kept, old cpg_* entries replaced)."""
    extras = {k: v for k, v in model.extras.items() if not k.startswith("cpg_")}
    extras.update(maps_to_extras(maps))
    return replace(model, extras=extras)


# ---------------------------------------------------------------------------------------------
# training


def _fit_svr(X: np.ndarray, y: np.ndarray, gamma: float, C: float, epsilon: float) -> SVRMap:
    from sklearn.svm import SVR

    svr = SVR(kernel="rbf", gamma=gamma, C=C, epsilon=epsilon, tol=1e-6)
    svr.fit(X, y)
    return SVRMap.from_sklearn(svr)


def periodic_training_set(cycle_z: np.ndarray, source: np.ndarray, radii, radial: str = "scaled",
                          include_origin: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Training pairs of one periodic map.

    cycle_z: (N, 2) equidistant samples of the scaled limit cycle (sample k <-> source sample k);
    source: (N,). Returns (X (n, 2), y (n,)).
    """
    if radial not in RADIAL_MODES:
        raise ShapeError(f"radial mode {radial!r}: expected one of {RADIAL_MODES}")
    X = [r * cycle_z for r in radii]
    y = [(r if radial == "scaled" else 1.0) * source for r in radii]
    if include_origin and radial == "scaled":
        X.append(np.zeros((1, 2)))
        y.append(np.zeros(1))
    return np.concatenate(X), np.concatenate(y)


def one_shot_trajectory(u_abs: float, pulse_amp: float, pulse_s: float, times: np.ndarray,
                        dt: float = 1e-3) -> np.ndarray:
    """Point-attractor state y at ``times`` [s] after a trigger at t = 0 from rest at y = 0 (RK4, clipped)."""
    from .oscillators import point_attractor_field, rk4_step

    t_end = float(np.max(times))
    n = int(np.ceil(t_end / dt)) + 2
    ys = np.empty(n + 1)
    y = np.zeros(1)
    ys[0] = 0.0
    for k in range(n):
        t = k * dt
        p = pulse_amp if t < pulse_s - 1e-12 else 0.0
        y = np.clip(rk4_step(lambda s: point_attractor_field(s, u_abs, p), y, dt), 0.0, 1.0)
        ys[k + 1] = y[0]
    return np.interp(times, np.arange(n + 1) * dt, ys)


def fit_primitive_maps(model: SynergyModel, *, period_s: float | None = None, eps: float = 0.05, a: float = 1.0,
                       radii=(0.25, 0.5, 0.75, 1.0, 1.25, 1.5), radial: str = "scaled", gamma: float = 2.0,
                       C: float = 10.0, epsilon: float = 0.02, one_shot_window_s: float | None = None,
                       one_shot_gamma: float = 100.0, one_shot_epsilon: float = 0.005,
                       pulse_s: float = 0.05, pulse_y: float = 0.02) -> PrimitiveMaps:
    """Learn the phase-plane maps of every source of ``model`` (eq. 4.6-4.7).

    period_s: reference cycle length [s] (default: the first periodic style's period_s).
    eps, a: Van der Pol shape (zeta = eps w0 / a). Small eps keeps the limit cycle circular and its
    angle uniform in time, which the rotation-for-delay approximation needs (the angle deviates
    from uniform by about 0.37 eps rad); larger eps makes the oscillator return to its amplitude
    faster (rate ~ eps w0). radii / radial: off-attractor training (module
    docstring). gamma [1 / unit^2], C, epsilon: SVR hyper-parameters of the periodic maps (the
    inputs are the scaled phase plane, unit radius on the cycle; sources have unit RMS).
    one_shot_window_s [s]: duration of the non-periodic source's window (default: period_s of
    the first non-periodic style). pulse_s [s] and pulse_y: the trigger pulse lasts pulse_s and
    lifts y to about pulse_y; u is chosen so that y reaches 1 - pulse_y at the window's end.
    """
    from .oscillators import vdp_limit_cycle

    model.validate()
    periodic_idx = np.flatnonzero(model.source_periodic)
    one_idx = np.flatnonzero(~model.source_periodic)
    if len(periodic_idx) == 0:
        raise ShapeError("fit_primitive_maps: the model has no periodic source")
    if len(one_idx) > 1:
        raise ShapeError(f"fit_primitive_maps: the model has {len(one_idx)} non-periodic sources; the CPG "
                         f"supports at most one (source indices {one_idx.tolist()})")
    if period_s is None:
        periods = [s.period_s for s in model.styles.values() if s.periodic]
        if not periods:
            raise ShapeError("fit_primitive_maps: no periodic style to take the reference period from")
        period_s = float(periods[0])
    N = model.n_samples
    w_guess = TWO_PI / period_s
    cycle, T = vdp_limit_cycle(eps * w_guess / a, a, w_guess, N)
    # time scaling: with zeta = eps w0 / a, y(t) at w0 is y(t w0 / w_guess) at w_guess, so the period
    # is exactly proportional to 1 / w0 and y' scales with w0
    w0_ref = w_guess * T / period_s
    cycle = cycle * np.array([1.0, w0_ref / w_guess])
    T_ref = float(period_s)
    amp_y = float(np.max(np.abs(cycle[:, 0])))
    amp_v = float(np.max(np.abs(cycle[:, 1])))
    z = cycle * np.array([1.0 / amp_y, -1.0 / amp_v])
    periodic = []
    for j in periodic_idx:
        X, y = periodic_training_set(z, model.sources[j], radii, radial)
        periodic.append(_fit_svr(X, y, gamma, C, epsilon))

    one_shot = None
    u_abs = pulse_amp = window = 0.0
    if len(one_idx):
        j = int(one_idx[0])
        if one_shot_window_s is None:
            wins = [s.period_s for s in model.styles.values() if not s.periodic]
            if not wins:
                raise ShapeError("fit_primitive_maps: a non-periodic source but no non-periodic style to take "
                                 "the one-shot window from; pass one_shot_window_s")
            one_shot_window_s = float(wins[0])
        window = float(one_shot_window_s)
        pulse_amp = pulse_y / pulse_s
        logit = np.log((1.0 - pulse_y) / pulse_y)
        u_abs = 2.0 * logit / max(window - pulse_s, 1e-6)
        times = np.arange(N) * window / (N - 1)
        ys = one_shot_trajectory(u_abs, pulse_amp, pulse_s, times)
        src = model.sources[j]
        X = np.concatenate([[0.0], ys, [1.0]])[:, None]
        yv = np.concatenate([[src[0]], src, [src[-1]]])
        one_shot = _fit_svr(X, yv, one_shot_gamma, C, one_shot_epsilon)

    return PrimitiveMaps(periodic=tuple(periodic), periodic_index=periodic_idx.astype(np.int64),
                         one_shot=one_shot, one_shot_index=int(one_idx[0]) if len(one_idx) else -1,
                         eps=float(eps), a=float(a), w0_ref=float(w0_ref), period_ref_s=float(T_ref),
                         amp_y=amp_y, amp_v=amp_v, u_abs=float(u_abs), pulse_amp=float(pulse_amp),
                         pulse_s=float(pulse_s) if one_shot is not None else 0.0, window_s=window,
                         radial=radial, radii=tuple(float(r) for r in radii))


# ---------------------------------------------------------------------------------------------
# a stand-in model for development and tests (no delays): PCA sources of the shipped gaits


def pca_cpg_model(n_periodic: int = 3, gaits=("walk",), one_shot: str | None = "punch",
                  n_samples: int = 64) -> SynergyModel:
    """A small SynergyModel built without the anechoic fit (all delays zero).

    Periodic sources: the first ``n_periodic`` principal components of the centred, resampled
    gaits (unit RMS); each gait is a style (means = its channel means, weights by least squares).
    One-shot (optional): the first principal component of the one-shot clip's shoulder and
    elbow channels relative to its first frame (unit RMS); its style has weights on those
    channels only (periodic weights zero) and means = the clip's first frame.
    Meant for tests and benchmarks when no anechoic model is available; ``method="pca"``.
    """
    from . import mocap

    clips = [mocap.resample(mocap.shipped_clip(g), n_samples) for g in gaits]
    X = np.concatenate([c.angles - c.angles.mean(axis=0) for c in clips], axis=0)  # (sum T, D)
    U, S, Vt = np.linalg.svd(X, full_matrices=False)
    # sources: time courses of the walk (first gait) projected on the leading axes
    X0 = clips[0].angles - clips[0].angles.mean(axis=0)
    src = (X0 @ Vt[:n_periodic].T).T  # (J_p, N)
    rms = np.sqrt(np.mean(src ** 2, axis=1, keepdims=True))
    src = src / rms
    sources = [src]
    periodic = [True] * n_periodic
    D = X.shape[1]
    J = n_periodic + (1 if one_shot else 0)
    styles: dict[str, Style] = {}
    for g, c in zip(gaits, clips):
        Xc = c.angles - c.angles.mean(axis=0)
        W, *_ = np.linalg.lstsq(src.T, Xc, rcond=None)  # (J_p, D)
        weights = np.zeros((D, J))
        weights[:, :n_periodic] = W.T
        period = c.n_frames * c.dt
        styles[g] = Style(g, c.angles.mean(axis=0), weights, np.zeros((D, J)), float(period), True)
    if one_shot:
        oc = mocap.resample(mocap.shipped_clip(one_shot), n_samples)
        arm = np.array([("shoulder" in ch or "elbow" in ch) for ch in mocap.CHANNELS])
        rel = oc.angles - oc.angles[:1]
        u, s, vt = np.linalg.svd(rel[:, arm], full_matrices=False)
        s1 = rel[:, arm] @ vt[0]
        if s1[np.argmax(np.abs(s1))] < 0:
            s1 = -s1
        r1 = np.sqrt(np.mean(s1 ** 2))
        s1 = s1 / r1
        w = np.zeros((D, J))
        w[arm, n_periodic] = vt[0] * r1
        sources.append(s1[None, :])
        periodic.append(False)
        styles[one_shot] = Style(one_shot, oc.angles[0].copy(), w, np.zeros((D, J)), float(oc.duration), False)
    return SynergyModel(np.concatenate(sources), np.array(periodic), tuple(mocap.CHANNELS), styles, method="pca",
                        info={"built_by": "synergait.learning.primitive_maps.pca_cpg_model"})


def synthetic_model(seed: int | np.random.Generator = 0, n_samples: int = 64, n_periodic: int = 3,
                    one_shot: bool = True, styles: Sequence[str] = ("a", "b")) -> SynergyModel:
    """A small random SynergyModel on the shipped channel layout, for tests (fast, no mocap fit).

    Periodic sources: random band-limited cycles (harmonics 1..4, unit RMS); one-shot source: a
    smooth bump on its window (zero at both ends). Each named style gets random means (+-0.2 rad),
    weights (+-0.15 rad) on the periodic sources, delays in [-N/8, N/8] samples and a period near
    1.25 s; a non-periodic style ``"oneshot"`` (window 2 s) weights the one-shot source on the arm
    channels only.
    """
    from . import mocap

    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    N, D = int(n_samples), len(mocap.CHANNELS)
    t = np.arange(N) / N
    src = []
    for _ in range(n_periodic):
        s = np.zeros(N)
        for h in range(1, 5):
            s += rng.normal() / h * np.cos(TWO_PI * h * t + rng.uniform(0, TWO_PI))
        src.append(s / np.sqrt(np.mean(s ** 2)))
    J = n_periodic + (1 if one_shot else 0)
    periodic = [True] * n_periodic
    if one_shot:
        tw = np.arange(N) / (N - 1)
        bump = np.sin(np.pi * tw) ** 2 * (1.0 + 0.5 * np.sin(TWO_PI * tw))
        src.append(bump / np.sqrt(np.mean(bump ** 2)))
        periodic.append(False)
    out: dict[str, Style] = {}
    for k, name in enumerate(styles):
        w = np.zeros((D, J))
        w[:, :n_periodic] = rng.uniform(-0.15, 0.15, (D, n_periodic))
        tau = np.zeros((D, J))
        tau[:, :n_periodic] = rng.uniform(-N / 8, N / 8, (D, n_periodic))
        out[name] = Style(name, rng.uniform(-0.2, 0.2, D), w, tau, float(1.25 + 0.05 * k), True)
    if one_shot:
        arm = np.array([("shoulder" in c or "elbow" in c) for c in mocap.CHANNELS])
        w = np.zeros((D, J))
        w[arm, n_periodic] = rng.uniform(0.1, 0.3, int(arm.sum()))
        out["oneshot"] = Style("oneshot", np.zeros(D), w, np.zeros((D, J)), 2.0, False)
    return SynergyModel(np.array(src), np.array(periodic), tuple(mocap.CHANNELS), out, method="synthetic",
                        info={"built_by": "synergait.learning.primitive_maps.synthetic_model"})
