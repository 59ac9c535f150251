"""Instantaneous baselines (no delays) behind the same model interface: PCA, FastICA, NMF.

Every method sees the matrix of :func:`synergait.learning.datasets.build_matrix` (rows = (clip,
channel), columns = the common grid) and returns a :class:`SynergyModel` (``method`` set, all
delays zero) whose styles reconstruct ``X ~ m + W S``: W (rows x J) the weights, S (J x N) time
courses shared by all rows, scaled to unit RMS (scale in W). Q is computed on the centred matrix
(:func:`synergait.learning.anechoic.model_quality`), like the anechoic model's.

* PCA: truncated SVD of the row-centred matrix, done as scikit-learn ``PCA`` fitted on ``X.T``
  (time samples are the observations, rows the features, so PCA's centring is the row mean):
  ``components_`` (J x rows) are the weights, ``transform(X.T)`` (N x J) the time courses.
* ICA: ``FastICA`` on ``X.T`` likewise (time samples as observations): ``mixing_`` are the
  weights, the estimated sources the time courses. FastICA whitens to J components first, so its
  reconstruction spans the same subspace as PCA's and its Q equals PCA's at the same J.
* NMF: needs a non-negative matrix, so each row is shifted by its minimum (``X - min_row >= 0``);
  ``NMF`` factorises the shifted matrix into W >= 0 (rows x J) and H >= 0 (J x N, time courses).
  The shift is part of the means; since the means are free parameters of every model they are
  then set to the least-squares offset ``m = rowmean(X - W H)``, and Q is taken on the centred
  matrix as for every method.
"""

from __future__ import annotations

import warnings

import numpy as np

from .datasets import DataMatrix, clip_quality, quality
from .errors import ShapeError
from .synergy_model import Style, SynergyModel

METHODS = ("pca", "ica", "nmf")


def _model(data: DataMatrix, W: np.ndarray, S: np.ndarray, means: np.ndarray, method: str,
           info: dict) -> SynergyModel:
    rms = np.sqrt(np.mean(S ** 2, axis=1))
    rms = np.where(rms > 1e-300, rms, 1.0)
    S = S / rms[:, None]
    W = W * rms[None, :]
    for j in range(S.shape[0]):  # sign: largest |weight| positive (NMF stays non-negative)
        big = int(np.argmax(np.abs(W[:, j])))
        if W[big, j] < 0:
            W[:, j] *= -1.0
            S[j] *= -1.0
    styles = {}
    for k, name in enumerate(data.clip_names):
        rows = data.clip_rows(k)
        styles[name] = Style(name, means[rows].copy(), W[rows].copy(), np.zeros_like(W[rows]),
                             float(data.clip_periods_s[k]), bool(data.clip_periodic[k]))
    X = data.centred
    O = W @ S + (means - data.means)[:, None]
    q, ev = quality(X, O)
    info = dict(info, q=q, explained_variance=ev, n_samples=data.n_samples, clips=list(data.clip_names),
                clip_q=clip_quality(data, X, O))
    return SynergyModel(sources=S, source_periodic=np.full(S.shape[0], bool(np.all(data.clip_periodic))),
                        channels=data.channels, styles=styles, method=method, info=info)


def _check(data: DataMatrix, n_sources: int) -> None:
    limit = min(data.values.shape)
    if not 1 <= n_sources <= limit:
        raise ShapeError(f"n_sources must be in 1..{limit} for a {data.values.shape[0]} x {data.n_samples} "
                         f"matrix, got {n_sources}")


def fit_pca(data: DataMatrix, n_sources: int, seed: int = 0) -> SynergyModel:
    from sklearn.decomposition import PCA

    _check(data, n_sources)
    pca = PCA(n_components=n_sources, svd_solver="full", random_state=seed)
    S = pca.fit_transform(data.values.T).T  # (J, N) time courses
    W = pca.components_.T  # (R, J)
    return _model(data, W, S, pca.mean_, "pca", {"seed": seed})


def fit_ica(data: DataMatrix, n_sources: int, seed: int = 0, max_iter: int = 1000) -> SynergyModel:
    from sklearn.decomposition import FastICA
    from sklearn.exceptions import ConvergenceWarning

    _check(data, n_sources)
    ica = FastICA(n_components=n_sources, whiten="unit-variance", random_state=seed, max_iter=max_iter, tol=1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        S = ica.fit_transform(data.values.T).T
    W = ica.mixing_
    return _model(data, W, S, ica.mean_, "ica", {"seed": seed, "n_iter": int(ica.n_iter_)})


def fit_nmf(data: DataMatrix, n_sources: int, seed: int = 0, max_iter: int = 1000) -> SynergyModel:
    from sklearn.decomposition import NMF
    from sklearn.exceptions import ConvergenceWarning

    _check(data, n_sources)
    shift = data.values.min(axis=1)
    Xp = data.values - shift[:, None]
    nmf = NMF(n_components=n_sources, init="nndsvda", random_state=seed, max_iter=max_iter, tol=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        W = nmf.fit_transform(Xp)
    H = nmf.components_
    means = (data.values - W @ H).mean(axis=1)  # least-squares offset (includes the shift)
    return _model(data, W, H, means, "nmf", {"seed": seed, "n_iter": int(nmf.n_iter_),
                                            "row_shift": "row minimum"})


def fit_baseline(method: str, data: DataMatrix, n_sources: int, seed: int = 0) -> SynergyModel:
    """``method`` in :data:`METHODS`."""
    try:
        fn = {"pca": fit_pca, "ica": fit_ica, "nmf": fit_nmf}[method]
    except KeyError:
        raise ShapeError(f"unknown baseline {method!r} (known: {', '.join(METHODS)})") from None
    return fn(data, n_sources, seed=seed)
