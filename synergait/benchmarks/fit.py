"""``synergait bench fit``: time and peak memory of one anechoic fit on the shipped gaits."""

from __future__ import annotations

import resource
import sys
import time
import tracemalloc

from synergait import cli_types as ct

NAME = "fit"
HELP = "anechoic fit time and peak memory (default: 3 sources, shipped gaits)"


def add_arguments(parser) -> None:
    parser.add_argument("--sources", type=ct.integer(1, 20), default=3, help="number of sources (default 3)")
    parser.add_argument("--restarts", type=ct.integer(1, 100), default=3, help="restarts of the fit (default 3, as `learn`)")
    parser.add_argument("--samples", type=ct.integer(8, 4096), default=64, help="common grid length N (default 64)")
    parser.add_argument("--seed", type=ct.seed, default=0)


def _maxrss_mb() -> float:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0  # bytes on macOS, KiB on Linux


def run(args) -> dict:
    from synergait.learning import mocap
    from synergait.learning.anechoic import AnechoicSettings, fit_anechoic
    from synergait.learning.datasets import build_matrix

    clips = [mocap.shipped_clip(n) for n in mocap.SHIPPED_GAITS]
    t0 = time.perf_counter()
    data = build_matrix(clips, args.samples)
    t_data = time.perf_counter() - t0
    settings = AnechoicSettings(restarts=args.restarts)
    rss_before = _maxrss_mb()
    tracemalloc.start()
    t0 = time.perf_counter()
    fit = fit_anechoic(data, args.sources, settings=settings, seed=args.seed)
    t_fit = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # a second, untraced run gives the time without tracemalloc's overhead
    t0 = time.perf_counter()
    fit_anechoic(data, args.sources, settings=settings, seed=args.seed)
    t_fit_untraced = time.perf_counter() - t0
    return {
        "sources": args.sources,
        "clips": list(data.clip_names),
        "rows": int(data.values.shape[0]),
        "samples": data.n_samples,
        "restarts": args.restarts,
        "data_seconds": round(t_data, 4),
        "fit_seconds": round(t_fit_untraced, 4),
        "fit_seconds_traced": round(t_fit, 4),
        "peak_memory_mb": round(peak / 2 ** 20, 3),
        "maxrss_mb": round(_maxrss_mb(), 1),
        "maxrss_before_fit_mb": round(rss_before, 1),
        "n_iter": fit.n_iter,
        "converged": bool(fit.converged),
        "q": round(fit.q, 4),
        "explained_variance": round(fit.explained_variance, 4),
    }


def format_text(result: dict) -> str:
    return (f"anechoic fit, {result['sources']} sources, {result['rows']} rows x {result['samples']} samples, "
            f"{result['restarts']} restarts: {result['fit_seconds']:.2f} s, peak traced memory "
            f"{result['peak_memory_mb']:.1f} MB (max RSS {result['maxrss_mb']:.0f} MB), Q = {result['q']:.4f}")
