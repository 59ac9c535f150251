"""``synergait tune``: CMA-ES (pycma) over the balance gains, one Ray task per rollout evaluation.

    synergait tune --evals 300 --workers 2 --seconds 10 --out tune.jsonl [--resume] [--json]

Ray starts on this machine by default (``--workers`` CPUs, default all of them); ``--address`` joins
a running cluster instead; ``--workers 0`` evaluates everything in this process without Ray. Each
finished evaluation is appended to ``--out`` as one JSON line (``eval``, ``params``, ``seed``,
``score``, ``metrics``, ...); ``--resume`` continues that file, replaying its evaluations into the
optimiser, so an interrupted run ends with the same ``--evals`` rows it would have had. Progress on
stderr; ``--json`` prints the summary (``backend``, ``workers``, ``evals``, ``evaluated``,
``resumed``, ``best``, ...). ``--gains-out`` writes the best gains for ``--gains`` / ``play``.
Exit codes: 0 ok, 1 a results file that cannot be resumed (another configuration, a bad line) or a bad
gains file, 2 bad options or the Ray backend could not start, 130 interrupted.
"""

from __future__ import annotations

import shlex
import sys


def register(sub) -> None:
    from synergait.controllers import tuning

    p = sub.add_parser("tune", help="tune the balance gains by CMA-ES over headless rollouts on Ray "
                                    "(resumable JSON-lines results)")
    tuning.add_arguments(p, out_is_results=True)
    _type_options(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run, check=tuning.check_arguments)


def _type_options(p) -> None:
    """Parse-time types for the options :func:`synergait.controllers.tuning.add_arguments` adds."""
    from dataclasses import fields

    from synergait import cli_types as ct
    from synergait.controllers.balance import BalanceGains

    names = tuple(f.name for f in fields(BalanceGains))

    def gain_name(value: str) -> str:
        if value not in names:
            import argparse
            import difflib

            hint = difflib.get_close_matches(value, names, 1)
            raise argparse.ArgumentTypeError(f"unknown balance gain {value!r}"
                                             + (f" (did you mean {hint[0]!r}?)" if hint else ""))
        return value

    ct.retype(p, evals=ct.integer(1, 100000), seconds=ct.seconds(0.5), seeds=ct.seed,
              init_noise=ct.real(0.0, 50.0), sigma=ct.real(0.0, 10.0, lo_open=True), popsize=ct.integer(2, 10000),
              rng=ct.seed, clip=ct.clip(), start=ct.input_file("gains file", text=True), params=gain_name,
              push=ct.colon_numbers(3, 3), turn=ct.colon_numbers(2, even=True), speed=ct.colon_numbers(2, 2),
              speed_weight=ct.real(0.0, 1e6), set=ct.assignment(names), gains_out=ct.output_file(".json"))
    ct.type_sweep_options(p)


def run(args) -> int:
    from synergait.controllers import sweeps, tuning
    from synergait.output import to_json

    command = "synergait " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["tune"] else \
        "synergait tune"
    try:
        summary = tuning.run_args(args, command)
    except sweeps.BackendError as exc:  # other errors (results file, gains) are reported by the CLI, exit 1
        print(f"synergait tune: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(to_json(summary, what="tune summary"))
    else:
        b = summary["best"]
        print(f"tuned {len(summary['tuned'])} gains with {summary['optimiser']} on {summary['backend']} "
              f"({summary['workers']} workers): {summary['evals']} evaluations ({summary['evaluated']} run now, "
              f"{summary['resumed']} resumed) in {summary['wall_s']:.1f} s")
        print(f"  best: eval {b['eval']}, score {b['score']:.3f}")
        if summary.get("out"):
            print(f"  evaluations: {summary['out']}")
        if summary.get("gains_out"):
            print(f"  gains: {summary['gains_out']}")
    return 0
