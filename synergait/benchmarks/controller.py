"""``synergait bench controller``: time per tick and per character of the full synergy CPG tick
(style morph, RK4 step of every oscillator, phase-plane maps, synthesis, one-shot blend) for
several character counts. Target: 1000 characters at 60 Hz in <= 5 us per character per tick.

Every character morphs between two styles with its own eta (changed every tick), a third of them
have a one-shot movement running, and the oscillators are velocity-coupled. The hinge conversion
(axis-angle -> humanoid hinges) is timed separately (``per_character_us_with_hinges``).
Reported figures are the best (minimum) over ``--repeats`` runs of ``--ticks`` ticks of wall-clock
time (the minimum is the least disturbed by other processes on a shared machine); the process CPU
time per tick of the same runs is reported beside it.
"""

from __future__ import annotations

import time

import numpy as np

from synergait import cli_types as ct

from synergait.angles import TWO_PI

NAME = "controller"
HELP = "time per tick and per character of the synergy CPG (oscillators, maps, synthesis, morph)"


def add_arguments(parser) -> None:
    parser.add_argument("--characters", type=ct.integer(1, 100000), nargs="+", default=[1, 10, 100, 1000])
    parser.add_argument("--model", type=ct.input_file("model file"), default=None,
                        help="model artifact (.npz); default: the shipped synergy model "
                             "(synergait/data/synergy_model.npz)")
    parser.add_argument("--ticks", type=ct.integer(1, 10**6), default=200)
    parser.add_argument("--repeats", type=ct.integer(1, 1000), default=5)
    parser.add_argument("--dt", type=ct.real(0.0, 0.1, lo_open=True), default=1.0 / 60.0)
    parser.add_argument("--evaluator", choices=("table", "svr"), default="table")


def _model(path):
    from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps, pca_cpg_model
    from synergait.learning.synergy_model import SynergyModel

    from synergait.paths import DATA_DIR

    shipped = DATA_DIR / "synergy_model.npz"
    if path or shipped.is_file():
        model = SynergyModel.load(path or shipped)
        desc = str(path) if path else "shipped anechoic synergy model (synergait/data/synergy_model.npz)"
    else:
        model = pca_cpg_model(gaits=("walk", "walk_forward"))
        desc = "PCA stand-in (3 periodic + 1 one-shot source, styles walk and walk_forward)"
    if "cpg_params" not in model.extras:
        model = attach_maps(model, fit_primitive_maps(model))
    return model, desc


def time_controller(model, n: int, ticks: int, repeats: int, dt: float, evaluator: str = "table",
                    hinges: bool = False) -> tuple[float, float]:
    """(best wall-clock seconds per tick, CPU seconds per tick of that run) for n characters."""
    from synergait.controllers.cpg import SynergyCPG

    periodic = [s.name for s in model.styles.values() if s.periodic]
    a, b = periodic[0], periodic[min(1, len(periodic) - 1)]
    cpg = SynergyCPG(model, None, n, dt, styles=list(dict.fromkeys([a, b])), evaluator=evaluator,
                     phase0=np.linspace(0.0, TWO_PI, n, endpoint=False))
    if cpg.has_one_shot:
        cpg.trigger_one_shot(np.arange(0, n, 3))
    eta0 = np.linspace(0.0, 1.0, n)
    times = []
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        for t in range(ticks):
            cpg.morph(0.5 + 0.5 * np.sin(eta0 + 0.01 * t), a, b)
            cpg.step()
            if hinges:
                cpg.hinge_targets()
        times.append(((time.perf_counter() - t0) / ticks, (time.process_time() - c0) / ticks))
    return min(times)


def run(args) -> dict:
    model, desc = _model(args.model)
    per_char, per_tick, per_char_h, per_char_cpu = {}, {}, {}, {}
    for n in args.characters:
        ticks = max(10, min(args.ticks, int(20000 / max(n, 1))))
        t, tc = time_controller(model, n, ticks, args.repeats, args.dt, args.evaluator)
        th, _ = time_controller(model, n, ticks, args.repeats, args.dt, args.evaluator, hinges=True)
        per_char_cpu[str(n)] = tc * 1e6 / n
        per_tick[str(n)] = t * 1e6
        per_char[str(n)] = t * 1e6 / n
        per_char_h[str(n)] = th * 1e6 / n
    res = {
        "per_character_us": per_char,
        "per_tick_us": per_tick,
        "per_character_us_with_hinges": per_char_h,
        "per_character_cpu_us": per_char_cpu,
        "target_us_per_character": 5.0,
        "tick_budget_us_at_dt": args.dt * 1e6,
        "evaluator": args.evaluator,
        "model": desc,
        "n_sources": int(model.n_sources),
        "n_channels": int(model.n_channels),
    }
    if "1000" in per_char:
        res["pass"] = bool(per_char["1000"] <= 5.0)
    return res


def format_text(r: dict) -> str:
    lines = [f"model: {r['model']} ({r['evaluator']} maps)"]
    for n, us in r["per_character_us"].items():
        lines.append(f"{n:>6s} characters: {r['per_tick_us'][n]:9.1f} us/tick, {us:8.2f} us/character "
                     f"({r['per_character_us_with_hinges'][n]:.2f} with hinge targets)")
    if "pass" in r:
        lines.append(f"1000 characters <= 5 us/character: {r['pass']}")
    return "\n".join(lines)
