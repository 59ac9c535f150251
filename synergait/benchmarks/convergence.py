"""``synergait bench convergence``: measured vs. theoretical synchronisation rates (thesis ch. 6.1.4, fig. 6.10-6.11),
and the offset times against the coupling strength (fig. 6.10 b, ``offset_times``).

For every graph type, N = n_min..n_max and several coupling strengths k, ``--runs`` seeded random
initial conditions of N coupled Hopf oscillators (thesis normalisation, omega = 2 pi, so one time
unit is one gait cycle) are integrated together -- one block-diagonal sparse Laplacian, one
state array (all nodes, runs, 2). The angular dispersion ``R = (1 - |sum_j exp(i phi_j)| / N)^(1/2)``
is averaged over the runs; log R stays flat for an offset time and then decays linearly. The
rate is minus the slope of a linear fit to the decaying part (R between ``fit_low`` and
``min(fit_high, R(0)/e)``), the offset time is where that line crosses log R(0).

The coupling strengths are chosen per (graph, N) as multiples of the contraction threshold,
``k = f / lambda_L+`` (so every case is certified, the ring's twisted states cannot exist, and
the rates of all cases fall in the same range). The slope d(rate)/dk per N is fitted over
these k and set next to the theoretical slope lambda_L+ (the bound's rate k lambda_L+ - 1 has
slope lambda_L+ in k).

By default every case runs in one state array in this process (vectorised: on one machine nothing
beats it). ``--seeds S1 S2 ...`` or ``--workers W`` / ``--address`` split the sweep into one task per
(graph, N, seed) on Ray (``--workers 0``: the same tasks in this process), one JSON line per task
in ``--out`` (resumable); each task draws its own initial conditions from its seed (so the figures
differ from the one-array run within sampling noise), and the rates are averaged over the seeds.
"""

from __future__ import annotations

import csv
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synergait import cli_types as ct
from synergait.angles import TWO_PI
from synergait.output import write_json

NAME = "convergence"
HELP = "synchronisation rate vs coupling strength for all-to-all / chain / ring / star graphs (thesis fig. 6.11)"

GRAPHS = ("all-to-all", "chain", "ring", "star")
EXPECTED_TREND = {"all-to-all": "rising", "chain": "falling", "ring": "falling", "star": "flat"}


def add_arguments(parser) -> None:
    parser.add_argument("--graphs", type=ct.choice_list(GRAPHS), default=",".join(GRAPHS), help="comma-separated graph types (default: %(default)s)")
    parser.add_argument("--n-min", type=ct.integer(2, 1000), default=3)
    parser.add_argument("--n-max", type=ct.integer(2, 1000), default=10)
    parser.add_argument("--k-factors", type=ct.choice_list(item=ct.positive_float), default="1.25,1.5,2,2.5,3",
                        help="coupling strengths as multiples of the threshold 1/lambda_L+ (default: %(default)s)")
    parser.add_argument("--k-values", type=ct.choice_list(item=ct.positive_float), default=None,
                        help="absolute coupling strengths for every case instead of --k-factors (comma-separated)")
    parser.add_argument("--runs", type=ct.integer(1, 100000), default=100, help="random initial conditions per case (default: %(default)s)")
    parser.add_argument("--seed", type=ct.seed, default=0)
    parser.add_argument("--dt", type=ct.real(0.0, 0.5, lo_open=True), default=0.01, help="RK4 step [gait cycles] (default: %(default)s)")
    parser.add_argument("--t-end", type=ct.real(0.0, 1e5, lo_open=True), default=None, help="simulated time [gait cycles] (default: from the slowest k)")
    parser.add_argument("--quick", action="store_true", help="20 runs, three k factors (a smoke test of the pipeline)")
    parser.add_argument("--out-dir", type=ct.output_dir(), default="./out/convergence", help="where the JSON, CSV and plot go (default: %(default)s)")
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG")
    parser.add_argument("--seeds", type=ct.seed, nargs="+", default=None,
                        help="sweep these seeds as (graph, N, seed) tasks on Ray; rates averaged over seeds")
    from synergait.controllers import sweeps

    sweeps.add_arguments(parser, workers_default=None, out_help="JSON-lines file of the (graph, N, seed) tasks")


def check_args(args) -> None:
    """--n-min <= --n-max; --k-values replaces --k-factors; the time step below the run length."""
    ct.require_order(args, "n_min", "n_max")
    if args.t_end is not None and args.dt >= args.t_end:
        raise ct.UsageError(f"--dt {args.dt:g} must be < --t-end {args.t_end:g}")


def measure(graphs=GRAPHS, ns=range(3, 11), k_factors=(1.25, 1.5, 2.0, 2.5, 3.0), runs: int = 100, seed: int = 0,
            dt: float = 0.01, t_end: float | None = None, record_every: int = 5, fit_low: float = 1e-6,
            fit_high: float = 1e-2, k_values=None) -> dict:
    """Run every case at once and fit rates and slopes; returns the result dict (see module doc).

    k_values: absolute coupling strengths used for every (graph, N) instead of the threshold
    multiples ``k_factors`` (cases that never decay below the fit window get rate None)."""
    from scipy import sparse

    from synergait.controllers import contraction, coupling
    from synergait.controllers.crowd import random_states

    graphs = tuple(graphs)
    ns = tuple(int(n) for n in ns)
    k_factors = tuple(float(f) for f in k_factors)
    c = contraction.hopf_symmetric_bound().value
    cases = []  # (graph, N, f, k, lambda_plus)
    blocks = []
    for g in graphs:
        for n in ns:
            lam = contraction.certify(coupling.make_graph(g, n, 1.0)).lambda_plus
            for f in (k_values if k_values is not None else k_factors):
                k = float(f) if k_values is not None else f * c / lam
                cases.append((g, n, k * lam / c, k, lam))
                blocks.append(k * coupling.laplacian(coupling.adjacency(g, n)))
    lap = sparse.block_diag(blocks, format="csr")  # (n_nodes, n_nodes)
    sizes = np.array([b.shape[0] for b in blocks])
    owner = np.repeat(np.arange(len(blocks)), sizes)  # node -> case
    n_nodes = int(sizes.sum())
    member = sparse.csr_matrix((1.0 / sizes[owner], (owner, np.arange(n_nodes))), shape=(len(blocks), n_nodes))
    rng = np.random.default_rng(seed)
    x = random_states(n_nodes, rng, batch=(runs,))  # (n_nodes, runs, 2)
    if t_end is None:
        slowest = min(cs[2] for cs in cases)
        t_end = min(14.0 / max(slowest, 0.05) + 4.0, 200.0)
    omega = TWO_PI
    wfn = lambda t: omega  # noqa: E731
    n_steps = int(round(t_end / dt))
    rec_t, rec_r = [], []

    def record(t, x):
        z = np.exp(1j * coupling.phases(x))  # (n_nodes, runs)
        mean = member @ z  # (n_cases, runs) complex
        r = np.sqrt(np.clip(1.0 - np.abs(mean), 0.0, None)).mean(axis=1)  # (n_cases,)
        rec_t.append(t)
        rec_r.append(r)

    t0 = time.perf_counter()
    for step in range(n_steps + 1):
        if step % record_every == 0:
            record(step * dt, x)
        if step < n_steps:
            x = coupling.rk4(lap, x, step * dt, dt, wfn)
    wall = time.perf_counter() - t0
    times = np.array(rec_t)
    rbar = np.array(rec_r)  # (T, n_cases)

    per_case = []
    for i, (g, n, f, k, lam) in enumerate(cases):
        fit = fit_decay(times, rbar[:, i], fit_low, fit_high)
        per_case.append({"graph": g, "N": n, "k_factor": f, "k": k, "lambda_plus": lam,
                         "rate": fit["rate"], "offset_time": fit["offset"], "fit_points": fit["points"],
                         "theory_phase_rate": k * lam, "bound_rate": k * lam - c, "R0": float(rbar[0, i]),
                         "R_end": float(rbar[-1, i])})
    slopes, trends, offsets = summarise(graphs, ns, per_case)
    return {
        "oscillator": "Andronov-Hopf, zeta = a = 1, omega = 2 pi (time in gait cycles)",
        "jacobian_bound": c,
        "runs": runs, "seed": seed, "dt": dt, "t_end": t_end, "N": list(ns), "k_factors": None if k_values is not None else list(k_factors),
        "k_values": None if k_values is None else [float(k) for k in k_values],
        "fit_window_R": [fit_low, fit_high],
        "cases": per_case,
        "slopes": slopes,
        "trends": trends,
        "offset_times": offsets,  # thesis fig. 6.10 b
        "offset_times_falling_with_k": _all_falling(offsets),
        "all_within_25pct": all(v["within_25pct"] for g in slopes.values() for v in g.values()),
        "simulation_wall_s": wall,
        "nodes": n_nodes,
    }


def summarise(graphs, ns, per_case) -> tuple[dict, dict, dict]:
    """Slopes d(rate)/dk per (graph, N) against lambda_L+, the trend over N per graph, and the offset
    times against k per (graph, N) (thesis fig. 6.10 b)."""
    from synergait.controllers import contraction

    slopes: dict = {}
    for g in graphs:
        slopes[g] = {}
        for n in ns:
            rows = [r for r in per_case if r["graph"] == g and r["N"] == n and r["rate"] is not None]
            theory = rows[0]["lambda_plus"] if rows else contraction.closed_form_lambda_plus(g, n)
            if len(rows) >= 2:
                kk = np.array([r["k"] for r in rows])
                rr = np.array([r["rate"] for r in rows])
                slope = float(np.polyfit(kk, rr, 1)[0])
            else:
                slope = None
            rel = None if slope is None else abs(slope - theory) / theory
            slopes[g][str(n)] = {"measured": slope, "theory": float(theory), "rel_error": rel,
                                 "within_25pct": bool(rel is not None and rel <= 0.25)}
    # fig. 6.10 b: the offset time (in gait cycles) against the coupling strength, per graph and N
    offsets: dict = {}
    for g in graphs:
        offsets[g] = {}
        for n in ns:
            rows = sorted((r for r in per_case if r["graph"] == g and r["N"] == n and r["offset_time"] is not None),
                          key=lambda r: r["k"])
            vals = [r["offset_time"] for r in rows]
            offsets[g][str(n)] = {"k": [r["k"] for r in rows], "offset_time": vals,
                                  "trend": _trend(vals) if len(vals) >= 2 else "undetermined"}
    trends = {}
    for g in graphs:
        meas = [slopes[g][str(n)]["measured"] for n in ns]
        theo = [slopes[g][str(n)]["theory"] for n in ns]
        trends[g] = {"expected": EXPECTED_TREND.get(g, "?"), "measured": _trend(meas), "theory": _trend(theo),
                     "follows_theory": _trend(meas) == _trend(theo)}
    return slopes, trends, offsets


def _all_falling(offsets: dict) -> bool:
    return all(v["trend"] == "falling" for g in offsets.values() for v in g.values())


def _trend(values) -> str:
    v = np.array([np.nan if x is None else x for x in values], dtype=float)
    if np.any(~np.isfinite(v)):
        return "undetermined"
    d = np.diff(v)
    scale = max(float(np.abs(v).max()), 1e-12)
    if np.all(np.abs(d) <= 0.02 * scale):
        return "flat"
    if np.all(d > -0.02 * scale) and d.sum() > 0:
        return "rising"
    if np.all(d < 0.02 * scale) and d.sum() < 0:
        return "falling"
    return "mixed"


def fit_decay(times: np.ndarray, r: np.ndarray, low: float, high: float) -> dict:
    """Rate and offset of a flat-then-exponential decay of R(t) (arrays (T,)).

    The fit uses the samples with ``low <= R <= min(high, R(0)/e)`` from the first one below the
    upper level on; rate = minus the slope of log R, offset = time where the fitted line meets log R(0).
    """
    r = np.asarray(r, dtype=float)
    top = min(high, r[0] / np.e)
    below = np.flatnonzero(r <= top)
    if len(below) == 0:
        return {"rate": None, "offset": None, "points": 0}
    sel = np.arange(below[0], len(r))
    sel = sel[(r[sel] >= low) & (r[sel] > 0)]
    if len(sel) < 3:
        return {"rate": None, "offset": None, "points": int(len(sel))}
    slope, icpt = np.polyfit(times[sel], np.log(r[sel]), 1)
    rate = -float(slope)
    offset = float((np.log(r[0]) - icpt) / slope) if slope != 0 else None
    return {"rate": rate, "offset": offset, "points": int(len(sel))}


@dataclass(frozen=True)
class Case:
    """Sweep task: :func:`measure` of one (``params["graph"]``, ``params["N"]``) with its ``seed``."""

    k_factors: tuple
    k_values: tuple | None
    runs: int
    dt: float
    t_end: float

    def __call__(self, params, seed):
        r = measure((params["graph"],), (int(params["N"]),), self.k_factors, runs=self.runs, seed=int(seed), dt=self.dt,
                    t_end=self.t_end, k_values=self.k_values)
        return None, {"cases": r["cases"], "simulation_wall_s": r["simulation_wall_s"], "nodes": r["nodes"]}


def measure_sweep(graphs, ns, k_factors, runs: int, seeds, dt: float, t_end: float | None, k_values, args) -> dict:
    """:func:`measure` as one task per (graph, N, seed) on the sweep engine that ``args`` names
    (--workers, --address, --out, --resume); per-case rates, offsets and R averaged over the seeds."""
    from synergait.controllers import contraction, coupling, sweeps

    ns = tuple(int(n) for n in ns)
    if t_end is None:  # as measure() would choose it for all cases at once
        c = contraction.hopf_symmetric_bound().value
        slowest = min(float(f) for f in k_factors) if k_values is None else min(
            float(k) * contraction.certify(coupling.make_graph(g, n, 1.0)).lambda_plus / c
            for g in graphs for n in ns for k in k_values)
        t_end = min(14.0 / max(slowest, 0.05) + 4.0, 200.0)
    task = Case(tuple(float(f) for f in k_factors), None if k_values is None else tuple(float(k) for k in k_values),
                int(runs), float(dt), float(t_end))
    tasks = [sweeps.Task(f"{g}/{n}/{s}", {"graph": g, "N": n}, int(s)) for g in graphs for n in ns for s in seeds]
    rows, info = sweeps.run_tasks(task, tasks, args, desc="convergence")
    per_case = []
    for g in graphs:
        for n in ns:
            runs_of = [rows[f"{g}/{n}/{s}"]["metrics"]["cases"] for s in seeds]
            for i, first in enumerate(runs_of[0]):
                same = [cases[i] for cases in runs_of]
                row = dict(first)
                for key in ("rate", "offset_time", "R0", "R_end"):
                    vals = [r[key] for r in same]
                    row[key] = None if any(v is None for v in vals) else float(np.mean(vals))
                row["fit_points"] = min(r["fit_points"] for r in same)
                per_case.append(row)
    slopes, trends, offsets = summarise(graphs, ns, per_case)
    return {"oscillator": "Andronov-Hopf, zeta = a = 1, omega = 2 pi (time in gait cycles)",
            "jacobian_bound": contraction.hopf_symmetric_bound().value, "runs": runs, "seed": None,
            "seeds": [int(s) for s in seeds], "dt": dt, "t_end": t_end, "N": list(ns),
            "k_factors": None if k_values is not None else list(task.k_factors), "k_values": task.k_values and list(task.k_values),
            "cases": per_case, "slopes": slopes, "trends": trends,
            "offset_times": offsets, "offset_times_falling_with_k": _all_falling(offsets),
            "all_within_25pct": all(v["within_25pct"] for g in slopes.values() for v in g.values()),
            "simulation_wall_s": sum(r["metrics"]["simulation_wall_s"] for r in rows.values()),
            "nodes": sum(r["metrics"]["nodes"] for r in rows.values()), "sweep": info}


def run(args) -> dict:
    graphs = [g.strip() for g in args.graphs.split(",") if g.strip()]
    factors = [float(f) for f in args.k_factors.split(",")]
    runs = args.runs
    if args.quick:
        runs = min(runs, 20)
        factors = [factors[0], factors[len(factors) // 2], factors[-1]]
    k_values = [float(k) for k in args.k_values.split(",")] if args.k_values else None
    if args.seeds or args.workers is not None or args.address:
        result = measure_sweep(graphs, range(args.n_min, args.n_max + 1), factors, runs, args.seeds or [args.seed],
                               args.dt, args.t_end, k_values, args)
    else:
        result = measure(graphs, range(args.n_min, args.n_max + 1), factors, runs=runs, seed=args.seed, dt=args.dt,
                         t_end=args.t_end, k_values=k_values)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "convergence.json", result)
    with open(out / "cases.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(result["cases"][0].keys()))
        w.writeheader()
        w.writerows(result["cases"])
    with open(out / "slopes.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["graph", "N", "measured_slope", "theory_slope", "rel_error"])
        for g, per_n in result["slopes"].items():
            for n, v in per_n.items():
                w.writerow([g, n, v["measured"], v["theory"], v["rel_error"]])
    files = [str(out / "convergence.json"), str(out / "cases.csv"), str(out / "slopes.csv")]
    if not args.no_plot:
        files.append(str(plot(result, out / "convergence.png")))
    result["files"] = files
    return result


def plot(result: dict, path) -> Path:
    """Two panels: rate vs k (measured dots, theory k lambda_L+ dashed) and slope vs N."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    colors = dict(zip(result["slopes"].keys(), plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    ns = result["N"]
    show = sorted({ns[0], ns[len(ns) // 2], ns[-1]})
    for g in result["slopes"]:
        for n, marker in zip(show, "o^s"):
            rows = [r for r in result["cases"] if r["graph"] == g and r["N"] == n and r["rate"] is not None]
            if not rows:
                continue
            k = np.array([r["k"] for r in rows])
            ax1.plot(k, [r["rate"] for r in rows], marker, color=colors[g], label=f"{g} N={n}")
            kk = np.geomspace(k.min() / 1.5, k.max() * 1.2, 20)
            ax1.plot(kk, kk * rows[0]["lambda_plus"], "--", color=colors[g], lw=0.8)
        meas = [result["slopes"][g][str(n)]["measured"] for n in ns]
        theo = [result["slopes"][g][str(n)]["theory"] for n in ns]
        ax2.plot(ns, theo, "--", color=colors[g], label=f"{g} theory")
        ax2.plot(ns, [np.nan if m is None else m for m in meas], "*", ms=9, color=colors[g], label=f"{g} measured")
    ax1.set_xscale("log")
    ax1.set_yscale("log")
    ax1.set_xlabel("coupling strength k")
    ax1.set_ylabel("convergence rate [1/cycle]")
    ax1.set_title("rate vs k (dashed: k lambda_L+)")
    ax1.legend(fontsize=6, ncol=2)
    ax2.set_yscale("log")
    ax2.set_xlabel("number of oscillators N")
    ax2.set_ylabel("d rate / dk")
    ax2.set_title("slope vs N (stars: simulation, dashed: theory)")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_text(result: dict) -> str:
    lines = [f"convergence rates, {result['runs']} runs per case, oscillator bound c = {result['jacobian_bound']:.6f}"]
    for g, per_n in result["slopes"].items():
        t = result["trends"][g]
        lines.append(f"{g}: slope d(rate)/dk per N (measured / theory), trend {t['measured']} (theory {t['theory']})")
        lines.append("  " + "  ".join(
            f"N={n}: {v['measured']:.3g}/{v['theory']:.3g}" if v["measured"] is not None else f"N={n}: -/{v['theory']:.3g}"
            for n, v in per_n.items()))
    lines.append(f"all within 25 %: {result['all_within_25pct']}; simulation {result['simulation_wall_s']:.1f} s")
    if result.get("files"):
        lines.append("wrote " + ", ".join(result["files"]))
    return "\n".join(lines)
