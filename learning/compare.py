"""Q versus the number of sources for anechoic demixing and the PCA / ICA / NMF baselines.

Like-for-like: per block of clips one data matrix (:func:`~synergait.learning.datasets.build_matrix`)
is built and every method, for every J, is fitted to exactly that matrix; Q is computed the same way
for all (:func:`~synergait.learning.anechoic.model_quality`, centred matrix).

Blocks: ``gaits`` (the six shipped looping gaits) and ``with_one_shots`` (the same plus punch and
kick); with user clips, one block ``clips``.
"""

from __future__ import annotations

import sys
from typing import Mapping, Sequence

from . import mocap
from .anechoic import AnechoicSettings, fit_anechoic, model_quality, single_thread
from .baselines import METHODS as BASELINES, fit_baseline
from .datasets import DEFAULT_N_SAMPLES, DataMatrix, build_matrix
from .errors import ShapeError
from .mocap import Clip

ALL_METHODS = ("anechoic",) + BASELINES
COMPARE_SETTINGS = AnechoicSettings(restarts=2)  # harmonic + PCA starts: the random ones never won here


def default_blocks() -> dict[str, list[Clip]]:
    gaits = [mocap.shipped_clip(n) for n in mocap.SHIPPED_GAITS]
    shots = [mocap.shipped_clip(n) for n in mocap.SHIPPED_ONE_SHOTS]
    return {"gaits": gaits, "with_one_shots": gaits + shots}


def _limit_threads():
    return single_thread()  # small matrices: one BLAS thread is faster and shares the cores


def compare_data(data: DataMatrix, max_sources: int = 6, methods: Sequence[str] = ALL_METHODS,
                 settings: AnechoicSettings = COMPARE_SETTINGS, seed: int = 0, progress=None) -> dict:
    """{method: {"1": Q, ..., str(max_sources): Q}} on one data matrix."""
    out: dict[str, dict[str, float]] = {}
    for method in methods:
        row: dict[str, float] = {}
        for J in range(1, max_sources + 1):
            if progress is not None:
                progress.set_description(f"{method} J={J}")
            if method == "anechoic":
                model = fit_anechoic(data, J, settings=settings, seed=seed).model
            else:
                model = fit_baseline(method, data, J, seed=seed)
            row[str(J)] = round(model_quality(model, data)[0], 4)
            if progress is not None:
                progress.update(1)
        out[method] = row
    return out


def compare(blocks: Mapping[str, Sequence[Clip]] | None = None, max_sources: int = 6,
            methods: Sequence[str] = ALL_METHODS, n_samples: int = DEFAULT_N_SAMPLES,
            settings: AnechoicSettings = COMPARE_SETTINGS, seed: int = 0, show_progress: bool = False) -> dict:
    """{block: {method: {str(J): Q}}} for every block of clips (default :func:`default_blocks`)."""
    if max_sources < 1:
        raise ShapeError(f"max_sources must be >= 1, got {max_sources}")
    blocks = default_blocks() if blocks is None else blocks
    bar = None
    if show_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(blocks) * len(methods) * max_sources, file=sys.stderr, leave=False, unit="fit")
    try:
        with _limit_threads():
            return {name: compare_data(build_matrix(list(clips), n_samples), max_sources, methods, settings, seed, bar)
                    for name, clips in blocks.items()}
    finally:
        if bar is not None:
            bar.close()


def format_table(result: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """Readable table(s): one per block, methods as rows, J as columns."""
    lines: list[str] = []
    for block, methods in result.items():
        js = list(next(iter(methods.values())).keys())
        lines.append(f"Q = 1 - ||X - O||_F / ||X||_F  [{block}]")
        lines.append(f"{'sources':>10} " + " ".join(f"{j:>7}" for j in js))
        for method, row in methods.items():
            lines.append(f"{method:>10} " + " ".join(f"{row[j]:7.4f}" for j in js))
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def plot(result: Mapping[str, Mapping[str, Mapping[str, float]]], path) -> None:
    """Q vs number of sources per method, one panel per block (matplotlib Agg) -> ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(result), figsize=(5 * len(result), 4), squeeze=False)
    for ax, (block, methods) in zip(axes[0], result.items()):
        for method, row in methods.items():
            js = [int(j) for j in row]
            ax.plot(js, list(row.values()), marker="o", label=method, linestyle="--" if method == "ica" else "-")
        ax.set_title(block)
        ax.set_xlabel("number of sources J")
        ax.set_ylabel("Q")
        ax.set_ylim(0.0, 1.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
