"""``synergait bench crowd_seeds``: a physics crowd scenario over several start seeds, one Ray task per seed.

Each task runs :func:`synergait.controllers.crowd_physics.run_crowd` on the scenario with its
``seed`` replaced (the start positions, phases and whatever else the scenario draws), headless and
for ``--seconds``; its score is the fraction of characters still standing at the end, its metrics
the run's metrics less the timing ones (wall time, real-time factor, shares), so the rest of a
seed's row is the same wherever it ran; the timing ones go under ``metrics["timing"]`` (the one
part of a row that depends on the machine and its load). The summary gives, over the seeds, how
many runs kept everybody up, the mean and worst standing fraction, and the issue-12 figures:
``fallen_max``, ``collisions_max`` (body-radius overlaps), ``column_collisions_max`` (scenarios
with columns, else None), ``min_separation_m`` (smallest over the seeds), ``body_contact_all``
(every run had contacts between the characters' bodies), ``body_pairs_touched_max``,
``fall_causes`` (how many falls over the seeds came after a touch by a standing character, after
walking into a fallen one, or without any touch; per seed too), ``realtime_factor_min`` (worst seed; run
``--workers 0`` for timings that are not shared with other seeds' runs on the same cores) and ``passed`` (fallen 0,
collisions 0, no walker through a column in scenarios with columns, body contact, real-time factor >= 1 on every
seed); ``fallen_total``, ``collisions_total`` and ``column_collisions_total`` sum them over the seeds; ``per_seed``
holds each seed's figures. ``--compare-to EARLIER.json`` (an earlier ``bench crowd_seeds --json`` of the same
scenario and duration, other limits) adds ``comparison``: per figure, the totals of both over the seeds they share,
on how many of those seeds this run had fewer / more, and a two-sided Wilcoxon signed-rank p-value of the
per-seed differences (:func:`compare`); the file is checked before the runs, and one that no longer fits once they
are done gives ``comparison`` ``{file, error}``, the runs' figures kept. A crowd run is chaotic: changing any limit reshuffles which walkers meet, so
per-seed figures vary widely, and a difference of a few falls over a few seeds is mostly noise; the p-value says how
often a difference this size would come from changes that make no difference. ``--stop`` sets the physics limit
``PhysicsLimits.stop`` (``auto``: speed 0 where the kinematic characters wait when the walker can stand;
``on``: always; ``off``: never), reported as ``stop``; ``--column-bodies`` makes the scenario's columns
bodies the characters collide with (``PhysicsLimits.column_bodies``; default: in the scene, seen but not
felt), reported as ``column_bodies`` and per seed as ``characters_touching_columns``; ``--limit NAME=VALUE ...`` sets
any other physics limit (:func:`~synergait.controllers.crowd_physics.limits_from_text`), reported as ``limits`` (the
fields set, as read) and part of each task's parameters (a resumed file must have run with the same).
Engine options as for every sweep: ``--workers`` (Ray, default this machine's CPUs; 0 in this
process), ``--address``, ``--out FILE.jsonl`` and ``--resume``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergait.controllers import sweeps

from synergait import cli_types as ct

NAME = "crowd_seeds"
HELP = "a physics crowd scenario over several start seeds (one Ray task per seed): who stays standing"
#: the causes run_crowd gives a fall (``fall_causes``), counted per seed and over the seeds
FALL_CAUSES = ("touch", "fallen_body", "no_touch")
#: physics limits with options of their own (refused in --limit)
DEDICATED_LIMITS = ("stop", "column_bodies")
TIMING_KEYS = ("wall_s", "realtime_factor", "cpu_realtime_factor", "controller_share", "navigation_share")


def add_arguments(p) -> None:
    p.add_argument("--scenario", type=ct.named_or_file(_scenario_path, "scenario"), default="lockstep", help="shipped scenario name or .toml path (default: %(default)s)")
    p.add_argument("--seeds", type=ct.seed, nargs="+", default=[0, 1, 2, 3], help="start seeds (default: %(default)s)")
    p.add_argument("--seconds", type=ct.seconds(0.5), default=10.0, help="duration of each run [s] (default: %(default)s)")
    p.add_argument("--stop", choices=("auto", "on", "off"), default="auto",
                   help="physics limit stop: speed 0 where the kinematic characters wait (default: %(default)s)")
    p.add_argument("--column-bodies", action="store_true",
                   help="the scenario's columns are bodies the characters collide with (default: seen, not felt)")
    p.add_argument("--limit", type=ct.name_value(), nargs="+", default=None, metavar="NAME=VALUE",
                   help="set physics limits (PhysicsLimits fields, e.g. heading_limit=0.6); reported as limits")
    p.add_argument("--compare-to", type=ct.input_file("crowd_seeds result", text=True), default=None,
                   metavar="EARLIER.json", help="an earlier bench crowd_seeds --json result of the same scenario and "
                   "--seconds: its figures compared seed by seed with this run's (reported as comparison)")
    sweeps.add_arguments(p, out_help="JSON-lines file of the per-seed runs")


def _scenario_path(name):
    from synergait.paths import DATA_DIR, resolve_bundled

    return resolve_bundled(name, DATA_DIR / "scenarios", ".toml", "scenario")


def check_args(args) -> None:
    """--resume needs --out; duplicate seeds are refused (one row per seed); --limit is checked; --compare-to must
    be an earlier result of the same scenario and duration sharing a seed with this run."""
    from synergait.errors import UsageError

    sweeps.check_arguments(args)
    if len(set(args.seeds)) != len(args.seeds):
        raise UsageError(f"--seeds {' '.join(map(str, args.seeds))}: each seed once")
    if getattr(args, "limit", None):
        from synergait.controllers.crowd_physics import limit_options

        limit_options(args, dedicated=DEDICATED_LIMITS)
    if getattr(args, "compare_to", None):
        from synergait.controllers import scenarios as sc

        load_earlier(args.compare_to, sc.load_scenario(args.scenario).name, float(args.seconds), args.seeds)


#: figures --compare-to compares seed by seed (fewer is better for each)
COMPARED = ("fallen", "collisions", "column_collisions")


def load_earlier(path, scenario: str, seconds: float, seeds) -> dict:
    """The earlier result ``path`` (``bench crowd_seeds --json``), checked: the same scenario and duration, per-seed
    figures, and at least one of ``seeds``. Raises UsageError naming the file and what does not fit."""
    import json

    from synergait.errors import UsageError

    where = f"--compare-to {path}"
    try:
        with open(path, encoding="utf-8") as fh:
            r = json.load(fh)
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{where}: cannot read it ({exc})") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{where}: not JSON ({exc}); expected the output of bench crowd_seeds --json") from None
    per = r.get("per_seed") if isinstance(r, dict) else None
    if not isinstance(per, dict) or not per or not all(isinstance(v, dict) for v in per.values()):
        raise UsageError(f"{where}: no per_seed figures; expected the output of bench crowd_seeds --json")
    if r.get("scenario") != scenario:
        raise UsageError(f"{where}: scenario {r.get('scenario')!r}, this run {scenario!r}")
    if r.get("seconds") != seconds:
        raise UsageError(f"{where}: ran {r.get('seconds')!r} s, this run {seconds:g} s (--seconds)")
    shared = [s for s in seeds if str(s) in per]
    if not shared:
        raise UsageError(f"{where}: seeds {', '.join(per)}, none of this run's --seeds {' '.join(map(str, seeds))}")
    for s in shared:
        for k in COMPARED:
            v = per[str(s)].get(k)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                raise UsageError(f"{where}: seed {s}: {k} = {v!r}, expected a count")
    return r


def compare(this: dict, earlier: dict, path: str) -> dict:
    """This run's per-seed figures against ``earlier``'s on the seeds both ran: per figure of :data:`COMPARED`
    (both had it) the totals (``this``, ``earlier``), the seeds where this run had fewer / more, and ``p_value``: two-sided
    Wilcoxon signed-rank test of the per-seed differences (scipy; 1.0 when every seed ties)."""
    from scipy.stats import wilcoxon

    seeds = [s for s in this["per_seed"] if s in earlier["per_seed"]]
    out = {"file": str(path), "seeds": [int(s) for s in seeds], "limits": earlier.get("limits", {}),
           "stop": earlier.get("stop"), "column_bodies": earlier.get("column_bodies")}
    for k in COMPARED:
        a = [this["per_seed"][s].get(k) for s in seeds]
        b = [earlier["per_seed"][s].get(k) for s in seeds]
        if any(v is None for v in a + b):
            continue
        d = np.subtract(a, b)
        p = 1.0 if not d.any() else float(wilcoxon(a, b, zero_method="zsplit").pvalue)
        out[k] = {"this": int(sum(a)), "earlier": int(sum(b)), "fewer_seeds": int((d < 0).sum()),
                  "more_seeds": int((d > 0).sum()), "p_value": p}
    return out


@dataclass(frozen=True)
class CrowdRun:
    """Sweep task: the scenario ``scenario`` (a shipped name or a file) run with ``seed`` for ``seconds``;
    each task loads and validates the file itself, so only two plain values travel to the workers."""

    scenario: str
    seconds: float
    stop: str = "auto"
    column_bodies: bool = False
    limits: tuple = ()  # (name, text) pairs of --limit

    def __call__(self, params, seed):
        from synergait.controllers import crowd_physics
        from synergait.controllers import scenarios as sc

        from dataclasses import replace

        cfg = sc.load_scenario(self.scenario).changed(seed=int(seed))
        limits = crowd_physics.limits_from_text(dict(self.limits), replace(
            crowd_physics.PhysicsLimits(), stop=self.stop, column_bodies=self.column_bodies))
        m = crowd_physics.run_crowd(cfg, seconds=self.seconds, progress=False, limits=limits)
        standing = 1.0 - m["fallen"] / max(m["characters"], 1)
        out = _untimed(m)
        out["timing"] = {k: m[k] for k in TIMING_KEYS if k in m}
        return standing, out


def _untimed(m):
    """``m`` without its timing fields (at any depth)."""
    if isinstance(m, dict):
        return {k: _untimed(v) for k, v in m.items() if k not in TIMING_KEYS}
    return m


def run(args) -> dict:
    from synergait.controllers import scenarios as sc

    from dataclasses import asdict

    from synergait.controllers import crowd_physics

    cfg = sc.load_scenario(args.scenario)
    column_bodies = bool(getattr(args, "column_bodies", False))
    texts = crowd_physics.limit_options(args, dedicated=DEDICATED_LIMITS)
    params = {"scenario": cfg.name, "seconds": args.seconds, "stop": args.stop, "column_bodies": column_bodies}
    if texts:  # only then: rows of files written before --limit existed still resume
        params["limits"] = texts
    tasks = [sweeps.Task(int(s), dict(params), int(s)) for s in args.seeds]
    task_fn = CrowdRun(str(args.scenario), float(args.seconds), args.stop, column_bodies, tuple(texts.items()))
    rows, info = sweeps.run_tasks(task_fn, tasks, args, desc=f"crowd {cfg.name}")
    limits = asdict(crowd_physics.limits_from_text(texts))
    limits = {k: (list(limits[k]) if isinstance(limits[k], tuple) else limits[k]) for k in texts}
    per_seed = {}
    for s, r in zip(args.seeds, rows.values()):
        m = r["metrics"]
        timing = m.get("timing", {})
        per_seed[str(s)] = {"standing_fraction": r["score"], "fallen": m["fallen"], "distance_m": m["distance_m"],
                            "collisions": m.get("collisions"), "min_separation_m": m.get("min_separation_m"),
                            "column_collisions": m.get("column_collisions"), "body_contact": m.get("body_contact"),
                            "body_pairs_touched": (m.get("body_contacts") or {}).get("pairs_touched"),
                            "characters_touching_columns": (m.get("body_contacts") or {}).get("characters_touching_columns"),
                            "fall_causes": _cause_counts(m.get("fall_causes") or []),
                            "realtime_factor": timing.get("realtime_factor"),
                            "cpu_realtime_factor": timing.get("cpu_realtime_factor"),
                            "controller_share": timing.get("controller_share"), "wall_s": r["wall_s"]}
    scores = np.array([r["score"] for r in rows.values()], dtype=float)
    P = list(per_seed.values())

    def over_seeds(key, f):  # f of the seeds' values of key (None: no seed has it)
        v = [p[key] for p in P if p[key] is not None]
        return f(v) if v else None

    out = {"scenario": cfg.name, "kind": cfg.kind, "seconds": args.seconds, "stop": args.stop,
           "column_bodies": column_bodies, "limits": limits, "seeds": list(args.seeds),
           "characters": next(iter(rows.values()))["metrics"]["characters"],
           "all_standing_runs": int(sum(r["metrics"]["all_standing"] for r in rows.values())),
           "standing_fraction_mean": float(scores.mean()), "standing_fraction_min": float(scores.min()),
           "fallen_max": over_seeds("fallen", max), "collisions_max": over_seeds("collisions", max),
           "column_collisions_max": over_seeds("column_collisions", max),
           "min_separation_m": over_seeds("min_separation_m", min),
           "body_contact_all": bool(all(p["body_contact"] for p in P)),
           "body_pairs_touched_max": over_seeds("body_pairs_touched", max),
           "fall_causes": {k: sum(p["fall_causes"].get(k, 0) for p in P) for k in FALL_CAUSES},
           "realtime_factor_min": over_seeds("realtime_factor", min),
           "cpu_realtime_factor_min": over_seeds("cpu_realtime_factor", min),
           "fallen_total": int(sum(p["fallen"] for p in P)),
           "collisions_total": over_seeds("collisions", sum), "column_collisions_total": over_seeds("column_collisions", sum),
           "per_seed": per_seed, "sweep": info}
    rtf = out["realtime_factor_min"]
    out["passed"] = bool(out["fallen_max"] == 0 and not out["collisions_max"] and not out["column_collisions_max"]
                         and out["body_contact_all"] and rtf is not None and rtf >= 1.0)
    if getattr(args, "compare_to", None):
        from synergait.errors import UsageError

        try:  # checked before the runs; a file changed or gone since then must not lose the runs' summary
            earlier = load_earlier(args.compare_to, cfg.name, float(args.seconds), args.seeds)
        except UsageError as exc:
            out["comparison"] = {"file": str(args.compare_to), "error": str(exc)}
        else:
            out["comparison"] = compare(out, earlier, args.compare_to)
    return out


def _cause_counts(causes: list[dict]) -> dict:
    """How many of a run's falls (``fall_causes`` of :func:`~synergait.controllers.crowd_physics.run_crowd`)
    had each cause."""
    return {k: sum(1 for f in causes if f["cause"] == k) for k in FALL_CAUSES}


def format_text(r: dict) -> str:
    lines = [f"{r['scenario']} ({r['kind']}, {r['characters']} physics characters, {r['seconds']} s) over "
             f"{len(r['seeds'])} seeds on {r['sweep']['backend']}: everybody up in {r['all_standing_runs']} runs, "
             f"standing fraction mean {r['standing_fraction_mean']:.2f}, worst {r['standing_fraction_min']:.2f}"]
    if r.get("limits"):
        lines.append("  limits: " + ", ".join(f"{k}={v}" for k, v in r["limits"].items()))
    for s, v in r["per_seed"].items():
        lines.append(f"  seed {s:>4}: standing {v['standing_fraction']:.2f} ({v['fallen']} fell), "
                     f"distance {v['distance_m']:.2f} m, {v['collisions']} overlaps, body contact "
                     f"{v['body_contact']}, real-time factor {v['realtime_factor'] or 0:.2f}, {v['wall_s']:.1f} s")
    c = r.get("fall_causes") or {}
    if any(c.values()):
        lines.append("  falls: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in c.items()))
    cols = r.get("column_collisions_total")
    lines.append(f"  over the seeds: {r.get('fallen_total')} fell, {r.get('collisions_total')} overlaps"
                 + (f", {cols} walkers through a column" if cols is not None else ""))
    cmp = r.get("comparison")
    if cmp and "error" in cmp:
        lines.append(f"  no comparison: {cmp['error']}")
    elif cmp:
        lim = ", ".join(f"{k}={v}" for k, v in (cmp.get("limits") or {}).items()) or "default limits"
        lines.append(f"  against {cmp['file']} ({lim}; stop {cmp.get('stop')}) on seeds "
                     f"{' '.join(map(str, cmp['seeds']))}:")
        for k in COMPARED:
            if k in cmp:
                v = cmp[k]
                lines.append(f"    {k.replace('_', ' ')}: {v['this']} against {v['earlier']} (fewer on {v['fewer_seeds']} "
                             f"seeds, more on {v['more_seeds']}; Wilcoxon p = {v['p_value']:.2f})")
    return "\n".join(lines)
