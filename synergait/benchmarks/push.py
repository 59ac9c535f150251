"""``synergait bench push``: the largest pelvis push the physics walker recovers from, by direction.

The character walks (``--standing``: stands, ``controllers/standing.py``: the ankle strategy in place, a
recovery step beyond it) ``--before`` seconds, then a constant horizontal force acts on the pelvis for
0.2 s (the benchmark's disturbance, applied through ``xfrc_applied``; the controller itself never
touches the root), then it must stay up for ``--after`` seconds. The impulse [N s] is searched by
bisection per direction (forward, backward, left, right in the heading frame). The unpushed walk
and each direction's bisection are one task each, run in parallel on Ray (``--workers``, default
this machine's CPUs; ``--address`` joins a cluster; ``--workers 0`` runs them in this process) with
one JSON line per task in ``--out`` (resumable with ``--resume``).
"""

from __future__ import annotations

from dataclasses import dataclass

from synergait import cli_types as ct
from synergait.controllers import sweeps
from synergait.controllers.pushes import DIRECTIONS, PUSH_S  # the disturbance, shared with the standing tuner

NAME = "push"
HELP = "largest recovered pelvis impulse (0.2 s push) per direction"


def add_arguments(p) -> None:
    p.add_argument("--clip", type=ct.clip(), default="walk")
    ct.add_bvh_clip_options(p)
    p.add_argument("--reference", choices=("clip", "cpg"), default="cpg",
                   help="gait targets: the live synergy CPG (default) or the clip spline")
    p.add_argument("--gains", type=ct.input_file("balance gains file", text=True), default=None, help="balance gains JSON (default: shipped)")
    p.add_argument("--before", type=ct.seconds(0.5), default=4.0, help="walking time before the push [s]")
    p.add_argument("--after", type=ct.seconds(0.5), default=4.0, help="time it must stay up after the push [s]")
    p.add_argument("--max-impulse", type=ct.real(0.0, 10000.0, lo_open=True), default=100.0, help="search ceiling [N s]")
    p.add_argument("--iterations", type=ct.integer(1, 30), default=6, help="bisection steps per direction")
    p.add_argument("--directions", nargs="+", default=list(DIRECTIONS), choices=list(DIRECTIONS))
    p.add_argument("--standing", action="store_true",
                   help="push the humanoid standing still (started at rest on both feet) instead of walking")
    sweeps.add_arguments(p, out_help="JSON-lines file of the per-direction results")


def check_args(args) -> None:
    """A bad gains file is reported before any rollout (GainsFileError names the file and key); --mapping /
    --cycle need a BVH --clip."""
    ct.check_bvh_clip_options(args)
    if args.gains:
        from synergait.controllers.balance import read_gains_file

        read_gains_file(args.gains)


def survives(ref, gains, impulse: float, direction, before: float, after: float, start: str = "walking") -> bool:
    from synergait.controllers.physics import PhysicsWalker
    from synergait.controllers.pushes import push_rollout

    r = push_rollout(PhysicsWalker(ref, gains, seed=0, start=start), impulse, direction, before, after)
    return not bool(r.fell[0])


def bisect(ref, gains, direction, before: float, after: float, max_impulse: float, iterations: int,
           probes: list | None = None, start: str = "walking") -> float:
    """Largest recovered impulse [N s] in ``direction`` (heading frame), by bisection over [0, max_impulse];
    ``probes`` (a list) gets ``[impulse, survived]`` per rollout, appended in place."""
    probes = [] if probes is None else probes

    def ok(impulse):
        probes.append([impulse, survives(ref, gains, impulse, direction, before, after, start)])
        return probes[-1][1]

    if ok(max_impulse):
        return max_impulse
    lo, hi = 0.0, max_impulse
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return round(lo, 2)


@dataclass(frozen=True)
class Probe:
    """Sweep task: ``params["direction"]`` None -> 1.0 if the unpushed walk stays up else 0.0;
    a direction name -> its bisected impulse [N s]."""

    clip: str
    reference: str
    gains: dict
    before: float
    after: float
    max_impulse: float
    iterations: int
    start: str = "walking"
    bvh_options: tuple = ()  # (name, value) pairs of make_reference's BVH reading options

    def reference_key(self) -> tuple:
        return self.reference, self.clip, self.bvh_options

    def __call__(self, params, seed=None):
        from synergait.controllers.balance import BalanceGains
        from synergait.controllers.cpg_reference import make_reference

        key = self.reference_key()
        if key not in _REFS:
            _REFS[key] = make_reference(self.reference, self.clip, **dict(self.bvh_options))
        gains = BalanceGains.from_dict(self.gains)
        name = params["direction"]
        if name is None:
            return float(survives(_REFS[key], gains, 0.0, (1.0, 0.0), self.before, self.after, self.start)), {}
        probes: list = []
        best = bisect(_REFS[key], gains, DIRECTIONS[name], self.before, self.after, self.max_impulse, self.iterations,
                      probes, self.start)
        return best, {"probes": probes}


_REFS: dict = {}  # per process (each Ray worker keeps its own)


def run(args) -> dict:
    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import make_reference

    start = "standing" if getattr(args, "standing", False) else "walking"
    bvh = ct.bvh_clip_options(args)
    probe = Probe(args.clip, args.reference, load_gains(args.gains).to_dict(), args.before, args.after,
                  args.max_impulse, args.iterations, start, tuple(bvh.items()))
    # built here first: a clip the walker cannot use is one clear error before any worker starts
    _REFS[probe.reference_key()] = make_reference(args.reference, args.clip, **bvh)
    tasks = [sweeps.Task("unpushed", {"direction": None}, 0)] + \
        [sweeps.Task(name, {"direction": name}, 0) for name in args.directions]
    rows, info = sweeps.run_tasks(probe, tasks, args, desc="push")
    out = {"clip": args.clip, "reference": args.reference, "start": start, "push_s": PUSH_S, "before_s": args.before, "after_s": args.after,
           "walks_unpushed": rows["unpushed"]["score"] == 1.0, "max_impulse_Ns": {}}
    for name in args.directions:
        out["max_impulse_Ns"][name] = rows[name]["score"] if out["walks_unpushed"] else 0.0
    out["min_over_directions_Ns"] = min(out["max_impulse_Ns"].values()) if out["max_impulse_Ns"] else 0.0
    out["sweep"] = info
    return out


def format_text(r: dict) -> str:
    lines = [f"push recovery ({r['clip']}; {r['push_s']} s push after {r['before_s']} s {r.get('start', 'walking')}, "
             f"{r['after_s']} s to recover)"]
    if not r["walks_unpushed"]:
        lines.append(f"  the walker falls even without a push ({r.get('start', 'walking')})")
    for k, v in r["max_impulse_Ns"].items():
        lines.append(f"  {k:9s} {v:6.1f} N s")
    return "\n".join(lines)
