"""``synergait bench reconstruction``: unexplained variance of the offline synergy model and of the
online oscillator + SVR CPG against the shipped neutral walk (thesis ch. 4.3.3: 6.89 % and 8.62 %),
and the propagation speed of the kinematic character driven by the CPG (clip: 0.978 m/s).

Unexplained variance = ||X - O||_F^2 / ||X - mean(X)||_F^2 on the walk resampled to the model's
grid (one cycle, N samples, as every synergy method sees it), X the clip, O the reconstruction.
Online: one character, walk style, coupled oscillators started at phase 0, run for
``--settle-cycles`` cycles at ``--ticks-per-sample`` ticks per grid sample; then one cycle is
read at the times the gait phase passes each grid phase (linear interpolation between ticks).
"""

from __future__ import annotations

import time

import numpy as np

from synergait import cli_types as ct

from synergait.angles import TWO_PI

NAME = "reconstruction"
HELP = "offline vs online (oscillator + SVR) reconstruction error of the neutral walk, propagation speed"


def add_arguments(parser) -> None:
    parser.add_argument("--model", type=ct.input_file("model file"), default=None,
                        help="model artifact (.npz); default: the shipped synergait/data/synergy_model.npz")
    parser.add_argument("--fit", action="store_true",
                        help="fit the anechoic model on the shipped clips instead of loading an artifact")
    parser.add_argument("--style", type=_shipped_style, default="walk", help="style / clip to compare against (default walk)")
    parser.add_argument("--settle-cycles", type=ct.real(0.0, 1000.0), default=8.0)
    parser.add_argument("--ticks-per-sample", type=ct.integer(1, 100), default=4)
    parser.add_argument("--kinematic-cycles", type=ct.integer(2, 1000), default=8)
    parser.add_argument("--seed", type=ct.seed, default=0)
    parser.add_argument("--no-delay-correction", action="store_true",
                        help="with --fit: keep the raw delays (no canonical styles)")


def _shipped_style(name: str) -> str:
    import argparse

    from synergait.learning import mocap

    if name not in mocap.SHIPPED_GAITS:
        raise argparse.ArgumentTypeError(f"{name!r} is not a shipped gait (one of {', '.join(mocap.SHIPPED_GAITS)})")
    return name


def load_or_fit_model(model_path=None, seed: int = 0, correct_delays: bool = True, fit: bool = False):
    """(model with fitted maps, description): the artifact ``model_path``, by default the shipped
    model, or with ``fit`` a fresh anechoic fit of the shipped clips. Fits the maps if it has none."""
    from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps, pca_cpg_model
    from synergait.learning.synergy_model import SynergyModel
    from synergait.paths import DATA_DIR

    desc = {}
    if model_path is None and not fit:
        model_path = DATA_DIR / "synergy_model.npz"
    if model_path:
        model = SynergyModel.load(model_path)
        desc["model"] = str(model_path)
    else:
        model = None
        try:
            from synergait.learning import anechoic  # noqa: F401
        except ImportError:
            anechoic = None
        if anechoic is not None:
            t0 = time.perf_counter()
            model = fit_default_model(seed, correct_delays)
            desc["model"] = ("anechoic fit of the shipped gaits + punch, 4 sources (3 periodic + 1 non-periodic)"
                             + (", canonical styles" if correct_delays else ""))
            desc["model_fit_s"] = round(time.perf_counter() - t0, 2)
        if model is None:
            model = pca_cpg_model()
            desc["model"] = "PCA stand-in (pca_cpg_model: 3 walk PCs + punch arm PC, delays zero)"
    desc["method"] = model.method
    if "cpg_params" not in model.extras:
        t0 = time.perf_counter()
        model = attach_maps(model, fit_primitive_maps(model))
        desc["map_fit_s"] = round(time.perf_counter() - t0, 2)
    return model, desc


def fit_default_model(seed: int = 0, correct_delays: bool = True):
    """The anechoic model of the shipped gaits + punch, 4 sources (3 periodic + 1 non-periodic,
    the fitter's default flags), styles made canonical (delay ambiguities resolved) unless told otherwise."""
    from synergait.learning import anechoic, datasets, mocap

    clips = [mocap.shipped_clip(n) for n in mocap.SHIPPED_GAITS] + [mocap.shipped_clip("punch")]
    data = datasets.build_matrix(clips)
    model = anechoic.fit_anechoic(data, 4, seed=seed).model
    if correct_delays:
        model, _ = anechoic.canonicalize(model, data)
    return model


def online_cycle(model, style: str, ticks_per_sample: int = 4, settle_cycles: float = 8.0, coupling_k: float = 1.0):
    """One settled cycle of the CPG's output on the model grid (N, D) [rad] plus the CPG."""
    from synergait.controllers.cpg import SynergyCPG

    N = model.n_samples
    period = model.style(style).period_s
    dt = period / (N * ticks_per_sample)
    cpg = SynergyCPG(model, None, 1, dt, style=style, coupling_k=coupling_k)
    n_settle = int(settle_cycles * N * ticks_per_sample)
    for _ in range(n_settle):
        cpg.step()
    n_rec = int(2.2 * N * ticks_per_sample)
    ph = np.empty(n_rec)
    out = np.empty((n_rec, model.n_channels))
    for t in range(n_rec):
        out[t] = cpg.step()[0]
        ph[t] = cpg.phase[0]
    un = np.unwrap(ph)
    # first crossing of a multiple of 2 pi
    start = np.ceil(un[0] / TWO_PI) * TWO_PI
    targets = start + np.arange(N) * (TWO_PI / N)
    res = np.stack([np.interp(targets, un, out[:, d]) for d in range(out.shape[1])], axis=1)
    return res, cpg


def unexplained(X: np.ndarray, O: np.ndarray) -> float:
    Xc = X - X.mean(axis=0)
    return float(np.sum((X - O) ** 2) / np.sum(Xc ** 2))


def kinematic_speed(model, style: str, cycles: int = 8, dt: float = 1.0 / 60.0, settle_cycles: float = 4.0):
    """Propagation speed [m/s] and foot skate of a kinematic character driven by the CPG at dt."""
    from synergait.controllers.cpg import SynergyCPG
    from synergait.controllers.kinematic import KinematicCharacters, foot_skate, propagation_speed

    period = model.style(style).period_s
    cpg = SynergyCPG(model, None, 1, dt, style=style)
    for _ in range(int(settle_cycles * period / dt)):
        cpg.step()
    kc = KinematicCharacters(1)
    n = int(round(cycles * period / dt))
    roots, pts = [], []
    for _ in range(n):
        pts.append(kc.update(cpg.step()))
        roots.append(kc.root_pos[0].copy())
    return float(propagation_speed(np.array(roots), dt, period)), foot_skate(np.array(pts), dt)


def clip_kinematic_speed(clip, cycles: int = 8):
    """The same propagation applied to the clip's own angles (reference for the method's bias)."""
    from synergait.controllers.kinematic import KinematicCharacters, foot_skate, propagation_speed

    kc = KinematicCharacters(1)
    A = np.tile(clip.angles, (cycles, 1))
    roots, pts = [], []
    for t in range(len(A)):
        pts.append(kc.update(A[t:t + 1]))
        roots.append(kc.root_pos[0].copy())
    return float(propagation_speed(np.array(roots), clip.dt, clip.n_frames * clip.dt)), foot_skate(np.array(pts), clip.dt)


def run(args) -> dict:
    from synergait.controllers.cpg import offline_reconstruction
    from synergait.learning import mocap

    t0 = time.perf_counter()
    model, desc = load_or_fit_model(args.model, args.seed, not args.no_delay_correction, args.fit)
    clip = mocap.shipped_clip(args.style)
    X = mocap.resample(clip, model.n_samples).angles
    off = offline_reconstruction(model, args.style)
    on, _ = online_cycle(model, args.style, args.ticks_per_sample, args.settle_cycles)
    speed, skate = kinematic_speed(model, args.style, args.kinematic_cycles)
    clip_speed, clip_skate = clip_kinematic_speed(clip, args.kinematic_cycles)
    ref = clip.mean_speed
    res = {
        "offline_unexplained": unexplained(X, off),
        "online_unexplained": unexplained(X, on),
        "online_vs_offline_unexplained": unexplained(X, on) / max(unexplained(X, off), 1e-12),
        "online_vs_offline_model": float(np.sum((on - off) ** 2) / np.sum((X - X.mean(axis=0)) ** 2)),
        "speed_error": abs(speed - ref) / ref,
        "propagation_speed_m_s": speed,
        "clip_speed_m_s": ref,
        "clip_angles_propagation_speed_m_s": clip_speed,
        "foot_skate_mean_m_s": skate["mean_m_s"],
        "foot_skate_max_m_s": skate["max_m_s"],
        "clip_angles_foot_skate_mean_m_s": clip_skate["mean_m_s"],
        "thesis": {"offline_unexplained": 0.0689, "online_unexplained": 0.0862},
        "pass": None,
        **desc,
        "wall_s": None,
    }
    res["pass"] = bool(res["online_unexplained"] <= 0.0862 and
                       res["online_unexplained"] <= 1.5 * res["offline_unexplained"])
    res["wall_s"] = round(time.perf_counter() - t0, 2)
    return res


def format_text(r: dict) -> str:
    return (f"model: {r['model']}\n"
            f"offline unexplained variance {100 * r['offline_unexplained']:.2f} % (thesis 6.89 %)\n"
            f"online  unexplained variance {100 * r['online_unexplained']:.2f} % (thesis 8.62 %)\n"
            f"kinematic propagation {r['propagation_speed_m_s']:.3f} m/s vs clip {r['clip_speed_m_s']:.3f} m/s "
            f"(error {100 * r['speed_error']:.1f} %), foot skate mean {r['foot_skate_mean_m_s']:.3f} m/s\n"
            f"pass: {r['pass']}")
