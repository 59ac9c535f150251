"""The common data matrix every synergy method is fitted on (anechoic and the PCA/ICA/NMF baselines).

Like-for-like rules (issue 2, SEED-DIGEST section 2):

* one row per (clip, channel); the columns are time on **one common grid of** ``n_samples`` points;
* a looping clip is resampled (:func:`synergait.learning.mocap.resample`, periodic spline) so its one
  cycle spans the ``n_samples`` columns (sample k at phase ``k / n_samples``);
* a one-shot clip is resampled over its whole duration, first frame to last frame (sample k at time
  ``k * duration / (n_samples - 1)``); it is *not* detrended or padded here -- padding is the
  anechoic model's business (non-circular shifts of its non-periodic sources), so every method sees
  exactly the same numbers;
* rows are centred: the row means are part of every model (``Style.means``) and the quality
  ``Q = 1 - ||X - O||_F / ||X||_F`` is computed on the centred matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import clips as clip_files
from . import mocap
from .errors import ShapeError
from .mocap import Clip

DEFAULT_N_SAMPLES = 64


@dataclass(frozen=True)
class DataMatrix:
    """Clips stacked as rows on a common time grid.

    values: array (R, N) [rad], R = n_clips * D rows (clip-major: rows ``c*D .. c*D+D-1`` are clip c's
        channels in ``channels`` order), N = n_samples columns; *not* centred.
    clip_names, clip_periodic (n_clips,) bool, clip_periods_s (n_clips,) [s]: one-cycle duration of a
        looping clip, the whole duration of a one-shot clip.
    """

    values: np.ndarray
    channels: tuple[str, ...]
    clip_names: tuple[str, ...]
    clip_periodic: np.ndarray
    clip_periods_s: np.ndarray

    @property
    def n_samples(self) -> int:
        return int(self.values.shape[1])

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    @property
    def n_clips(self) -> int:
        return len(self.clip_names)

    @property
    def means(self) -> np.ndarray:
        """Row means (R,) [rad]."""
        return self.values.mean(axis=1)

    @property
    def centred(self) -> np.ndarray:
        """Rows minus their means (R, N) [rad]: the matrix Q is computed on."""
        return self.values - self.means[:, None]

    @property
    def row_clip(self) -> np.ndarray:
        """Clip index of each row (R,)."""
        return np.repeat(np.arange(self.n_clips), self.n_channels)

    @property
    def row_periodic(self) -> np.ndarray:
        """Whether each row comes from a looping clip (R,) bool."""
        return np.repeat(np.asarray(self.clip_periodic, dtype=bool), self.n_channels)

    def clip_rows(self, k: int) -> slice:
        D = self.n_channels
        return slice(k * D, (k + 1) * D)


def build_matrix(clips: Sequence[Clip], n_samples: int = DEFAULT_N_SAMPLES) -> DataMatrix:
    """Resample every clip onto the common grid and stack them (see the module docstring).

    Raises ShapeError (naming the clip) if the clips' channel layouts differ or a name repeats.
    """
    clips = list(clips)
    if not clips:
        raise ShapeError("no clips given: the data matrix needs at least one clip")
    if n_samples < 8:
        raise ShapeError(f"n_samples must be at least 8, got {n_samples}")
    channels = clips[0].channels
    names: list[str] = []
    rows: list[np.ndarray] = []
    for clip in clips:
        if clip.channels != channels:
            raise ShapeError(f"clip {clip.name!r} ({clip.source or 'no file'}): channel layout "
                             f"({len(clip.channels)} channels) differs from clip {clips[0].name!r} "
                             f"({len(channels)} channels)")
        if clip.name in names:
            raise ShapeError(f"clip name {clip.name!r} appears twice; styles are keyed by clip name")
        names.append(clip.name)
        rows.append(mocap.resample(clip, n_samples).angles.T)
    return DataMatrix(
        values=np.vstack(rows),
        channels=tuple(channels),
        clip_names=tuple(names),
        clip_periodic=np.array([c.loops for c in clips], dtype=bool),
        clip_periods_s=np.array([c.duration for c in clips], dtype=float),
    )


def load_clips(names_or_paths: Sequence[str], *, mapping=None, cycle: str | None = None) -> list[Clip]:
    """Shipped clip names or clip files -> clips (:func:`clips.resolve_clip`; a BVH file is
    used as a gait: its best cycle unless ``cycle`` says otherwise)."""
    return clip_files.resolve_clips(names_or_paths, mapping=mapping, cycle=cycle, gait=True)


def quality(X: np.ndarray, O: np.ndarray) -> tuple[float, float]:
    """(Q, explained variance) of a reconstruction O of the centred matrix X (same shape).

    ``Q = 1 - ||X - O||_F / ||X||_F`` and ``EV = 1 - (||X - O||_F / ||X||_F)^2`` (ch. 4.2.2.1).
    """
    X = np.asarray(X, dtype=float)
    O = np.asarray(O, dtype=float)
    if X.shape != O.shape:
        raise ShapeError(f"quality: data {X.shape} and reconstruction {O.shape} differ in shape")
    nx = np.linalg.norm(X)
    if nx == 0:
        return 1.0, 1.0
    r = np.linalg.norm(X - O) / nx
    return float(1.0 - r), float(1.0 - r * r)


def clip_quality(data: DataMatrix, X: np.ndarray, O: np.ndarray) -> dict[str, float]:
    """Q of each clip's rows: {clip name: Q} for the centred matrix X and its reconstruction O."""
    return {name: quality(X[data.clip_rows(k)], O[data.clip_rows(k)])[0] for k, name in enumerate(data.clip_names)}
