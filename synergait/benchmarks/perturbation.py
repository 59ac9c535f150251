"""``synergait bench perturbation``: fig. 4.12 -- dynamic noise (eq. 4.8) on one oscillator of a
character whose three periodic oscillators are velocity-coupled (eq. 4.9, gain k) and of one whose
oscillators are not coupled.

Both characters run in one CPG (walk style, all oscillators in phase at the start, which is the
nominal coordination: every map was learned on the same phase reference). After ``--settle-cycles``
gait cycles, the same seeded white noise v (standard deviation ``--noise-rel * w0^2 * A_y``, new
value every tick) drives periodic oscillator ``--oscillator`` of both for ``--noise-cycles`` cycles.
The phase error is the largest |wrapped phase difference| between a character's oscillators;
"recovered" means it is below 0.05 rad three gait cycles after the noise ends.
"""

from __future__ import annotations

import time

import numpy as np

from synergait import cli_types as ct

from synergait.angles import wrap

NAME = "perturbation"
HELP = "fig. 4.12: dynamic noise on one oscillator, coupled vs uncoupled character"

TOLERANCE_RAD = 0.05


def add_arguments(parser) -> None:
    parser.add_argument("--model", type=ct.input_file("model file"), default=None, help="model artifact (.npz); default: the shipped synergait/data/synergy_model.npz")
    parser.add_argument("--fit", action="store_true", help="fit the anechoic model as bench reconstruction --fit")
    parser.add_argument("--k", type=ct.real(0.0, 1000.0), default=1.0, help="velocity-coupling gain of the coupled character [1/s]")
    parser.add_argument("--noise-rel", type=ct.real(0.0, 1000.0), default=1.0, help="noise std relative to w0^2 A_y")
    parser.add_argument("--noise-cycles", type=ct.real(0.0, 1000.0, lo_open=True), default=1.0)
    parser.add_argument("--settle-cycles", type=ct.real(0.0, 1000.0), default=2.0)
    parser.add_argument("--after-cycles", type=ct.real(0.0, 1000.0, lo_open=True), default=3.0)
    parser.add_argument("--oscillator", type=ct.integer(0, 63), default=1, help="which periodic oscillator gets the noise")
    parser.add_argument("--dt", type=ct.real(0.0, 0.1, lo_open=True), default=1.0 / 60.0)
    parser.add_argument("--seed", type=ct.seed, default=0)


def phase_error(cpg) -> np.ndarray:
    """Largest |wrapped phase difference| among each character's periodic oscillators (n_chars,) [rad]."""
    ph = cpg.oscillator_phases
    d = ph[:, :, None] - ph[:, None, :]
    return np.abs(wrap(d)).max(axis=(1, 2))


def simulate(model, k: float, noise_rel: float, noise_cycles: float, settle_cycles: float, after_cycles: float,
             oscillator: int, dt: float, rng: np.random.Generator, style: str = "walk") -> dict:
    """Run the experiment; returns the phase-error traces (T, 2) and summary numbers."""
    from synergait.controllers.cpg import SynergyCPG

    cpg = SynergyCPG(model, None, 2, dt, style=style, coupling_k=np.array([k, 0.0]))
    if not 0 <= oscillator < cpg.Jp:
        raise ct.UsageError(f"--oscillator {oscillator}: the model has {cpg.Jp} periodic oscillators (0 .. {cpg.Jp - 1})")
    period = model.style(style).period_s
    n_settle = int(round(settle_cycles * period / dt))
    n_noise = int(round(noise_cycles * period / dt))
    n_after = int(round(after_cycles * period / dt))
    sigma = noise_rel * float(cpg.w0[0]) ** 2 * cpg.maps.amp_y
    trace = []
    for _ in range(n_settle):
        cpg.step()
        trace.append(phase_error(cpg))
    v = np.zeros((2, cpg.n_osc))
    for _ in range(n_noise):
        v[:, oscillator] = sigma * rng.standard_normal()  # the same noise for both characters
        cpg.set_noise(v)
        cpg.step()
        trace.append(phase_error(cpg))
    at_noise_end = phase_error(cpg)
    cpg.set_noise(0.0)
    for _ in range(n_after):
        cpg.step()
        trace.append(phase_error(cpg))
    trace = np.array(trace)
    after = trace[n_settle + n_noise:]
    below = after < TOLERANCE_RAD
    # first tick after which the error stays below the tolerance
    rec_time = []
    for c in range(2):
        bad = np.flatnonzero(~below[:, c])
        rec_time.append(None if bad.size and bad[-1] == len(after) - 1 else
                        float(((bad[-1] + 1) if bad.size else 0) * dt / period))
    return {"trace": trace, "at_noise_end": at_noise_end, "final": trace[-1], "recovery_cycles": rec_time,
            "sigma": sigma}


def run(args) -> dict:
    from synergait.benchmarks.reconstruction import load_or_fit_model

    t0 = time.perf_counter()
    model, desc = load_or_fit_model(args.model, args.seed, fit=args.fit)
    rng = np.random.default_rng(args.seed)
    r = simulate(model, args.k, args.noise_rel, args.noise_cycles, args.settle_cycles, args.after_cycles,
                 args.oscillator, args.dt, rng)
    out = {}
    for c, name in enumerate(("coupled", "uncoupled")):
        out[name] = {
            "recovered": bool(r["final"][c] < TOLERANCE_RAD),
            "phase_error_after_3_cycles_rad": float(r["final"][c]),
            "phase_error_at_noise_end_rad": float(r["at_noise_end"][c]),
            "cycles_to_recover": r["recovery_cycles"][c],
            "k": args.k if c == 0 else 0.0,
        }
    out.update({"tolerance_rad": TOLERANCE_RAD, "after_cycles": args.after_cycles,
                "noise_std": r["sigma"], "noise_cycles": args.noise_cycles, "oscillator": args.oscillator,
                "dt": args.dt, "seed": args.seed, **desc, "wall_s": round(time.perf_counter() - t0, 2)})
    out["pass"] = bool(out["coupled"]["recovered"] and not out["uncoupled"]["recovered"])
    return out


def format_text(r: dict) -> str:
    lines = [f"model: {r['model']}"]
    for name in ("coupled", "uncoupled"):
        c = r[name]
        lines.append(f"{name:9s} (k={c['k']}): phase error {c['phase_error_at_noise_end_rad']:.3f} rad at the end of "
                     f"the noise, {c['phase_error_after_3_cycles_rad']:.4f} rad {r['after_cycles']} cycles later "
                     f"-> {'recovered' if c['recovered'] else 'not recovered'}")
    lines.append(f"pass: {r['pass']}")
    return "\n".join(lines)
