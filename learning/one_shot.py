"""One-shot (non-periodic) weights learned mid-transition, and the transition style they make
(thesis ch. 5.1.1, fig. 5.6).

The thesis learned "the superposition weights from periodic and the non-periodic sources ... during
the middle of the transition of the arm movement", because the one-shot source does not allow
shifts and leads to jumps, and blended the gait with the steps containing the transition by eq. 5.4.
Here the weights of the non-periodic source are re-estimated by least squares on the samples of a
one-shot style's clip around the source's steepest change (the middle of the transition), after the
style's periodic part is taken out; :func:`transition_style` puts them into a copy of a gait style
(the gait's means and periodic pairs, the one-shot source's delays from the one-shot style), which
eq. 5.4 blends with the gait (:meth:`synergait.controllers.cpg.SynergyCPG.set_one_shot_blend`).

Measured on the shipped model's punch (a standing punch, DeepMimic): the clip itself moves the
arms with 0.80 of its energy in the middle of the punch; the weights learned on a window of
+-N/8 samples put 0.74 of their energy on the 8 arm channels (the whole-clip fit's weights 0.75);
the rest is the right knee and the hips, the punch's weight shift.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .anechoic import shift_sources
from .errors import ShapeError
from .synergy_model import Style, SynergyModel


def arm_channels(channels) -> np.ndarray:
    """Bool mask of the arm channels (shoulders and elbows) of a channel list."""
    return np.array([("shoulder" in c or "elbow" in c) for c in channels])


def arm_share(weights: np.ndarray, channels) -> float:
    """Share of ``sum w^2`` of a weight vector (D,) on the arm channels."""
    w = np.asarray(weights, dtype=float)
    total = float(np.sum(w ** 2))
    return float(np.sum(w[arm_channels(channels)] ** 2) / total) if total > 0 else 0.0


def _one_shot_index(model: SynergyModel) -> int:
    idx = np.flatnonzero(~np.asarray(model.source_periodic, dtype=bool))
    if len(idx) == 0:
        raise ShapeError("mid_transition_weights: the model has no non-periodic source")
    return int(idx[0])


def mid_transition_weights(model: SynergyModel, data, style: str, half_width: int | None = None) -> dict:
    """Weights (D,) of the non-periodic source learned in the middle of ``style``'s transition.

    data: the :class:`~synergait.learning.datasets.DataMatrix` of the style's clip alone (on the
    model's grid). The style's periodic part (its own periodic weights and delays) is subtracted
    from the centred clip; on the samples within ``half_width`` (default N/8) of the steepest change
    of the non-periodic source, each channel's weight is the least-squares slope of that residual
    on the channel's shifted source (both with their window means removed: the means of the
    transition are the source's business, not a constant's). Returns {"weights" (D,), "window"
    (first, last sample), "centre", "arm_share", "arm_share_full_fit" (the style's own weights),
    "clip_arm_share" (the clip's own movement over the window, centred)}."""
    N = model.n_samples
    if data.n_samples != N or tuple(data.channels) != tuple(model.channels):
        raise ShapeError(f"mid_transition_weights: data ({data.n_channels} channels x {data.n_samples} samples) "
                         f"does not match the model ({model.n_channels} x {N})")
    j = _one_shot_index(model)
    st = model.style(style)
    per = np.asarray(model.source_periodic, dtype=bool)
    hw = N // 8 if half_width is None else int(half_width)
    if hw < 1:
        raise ShapeError(f"mid_transition_weights: half_width must be >= 1, got {half_width}")
    X = data.centred
    A = shift_sources(model.sources, per, st.delays)  # (D, J, N)
    R = X - np.einsum("dj,djn->dn", st.weights * per[None], A)
    centre = int(np.argmax(np.abs(np.gradient(model.sources[j]))))
    win = np.arange(max(0, centre - hw), min(N, centre + hw + 1))
    S = A[:, j, win]
    S = S - S.mean(axis=1, keepdims=True)
    Rw = R[:, win] - R[:, win].mean(axis=1, keepdims=True)
    ss = np.sum(S * S, axis=1)
    w = np.where(ss > 0, np.sum(S * Rw, axis=1) / np.where(ss > 0, ss, 1.0), 0.0)
    Xw = X[:, win] - X[:, win].mean(axis=1, keepdims=True)
    arms = arm_channels(model.channels)
    return {"weights": w, "window": (int(win[0]), int(win[-1])), "centre": centre,
            "arm_share": arm_share(w, model.channels), "arm_share_full_fit": arm_share(st.weights[:, j], model.channels),
            "clip_arm_share": float(np.sum(Xw[arms] ** 2) / np.sum(Xw ** 2))}


def transition_style(model: SynergyModel, base: str, one_shot: str, weights: np.ndarray,
                     name: str | None = None) -> Style:
    """The gait style ``base`` with the steps containing the transition: its means, periodic
    weights and delays, and on the non-periodic source the given ``weights`` (D,) (e.g. from
    :func:`mid_transition_weights`) with ``one_shot``'s delays. Eq. 5.4 between ``base`` and this
    style blends only the non-periodic source's weights (the rest is the same)."""
    j = _one_shot_index(model)
    b, o = model.style(base), model.style(one_shot)
    w = np.asarray(weights, dtype=float)
    if w.shape != (model.n_channels,):
        raise ShapeError(f"transition_style: weights have shape {w.shape}, expected ({model.n_channels},)")
    W, T = b.weights.copy(), b.delays.copy()
    W[:, j], T[:, j] = w, o.delays[:, j]
    return replace(b, name=name or f"{base}+{one_shot}", weights=W, delays=T)
