"""``synergait crowd SCENARIO``: run a many-character scenario (a TOML file shipped in
``synergait/data/scenarios`` or a user path) headless and print its metrics.

Each scenario kind is written once (:mod:`synergait.controllers.scenarios`) and runs on either backend.
Kinematic mode (default): SynergyCPG on the shipped anechoic model (or one the file learns), kinematic
characters steered by turn-style morph. Physics mode (``--physics``): MuJoCo humanoids that walk only
through their actuators, driven by the live synergy CPG and the balance controller, steered by the same
navigation (:func:`synergait.controllers.crowd_physics.run_crowd`; kinds ``folk_dance`` (route
"line"), ``lockstep``, ``emotion_groups``, ``soldiers`` and ``following``; ``pca_vs_sources`` and the
folk dance's return route are kinematic only). Every JSON reports ``"model": {"method", "sources",
"file"}``. Physics mode prints progress on stderr; its metrics add per-character falls,
``all_standing``, ``fall_causes`` (for each fall: touched by a standing character, walked into a fallen
one, or no touch at all), the real-time factor and the physics-mode command limits.

Options: ``--seconds S`` (override the duration), ``--json``, ``--video out.mp4`` (offscreen MuJoCo
rendering on the GL backend :func:`synergait.render.ensure_backend` finds: the kinematic skeletons,
or the physics scene with ``--physics``), ``--viewer`` (interactive MuJoCo viewer; needs a display), ``--physics``,
``--list`` (shipped scenarios), ``--replay-alone K`` (physics: character K walked alone afterwards on the commands
it was sent, :func:`synergait.controllers.crowd_physics.replay_alone`), ``--limit NAME=VALUE ...`` (physics: any
field of :class:`~synergait.controllers.crowd_physics.PhysicsLimits`, read by
:func:`~synergait.controllers.crowd_physics.limits_from_text`; the metrics' ``physics_limits`` say what ran).
Exit codes: 0 ok, 1 bad scenario file, 2 mode not available (no display for ``--viewer``, a kind
without a physics mode, no offscreen GL / ffmpeg for ``--video``).
"""

from __future__ import annotations

import sys

from synergait.output import to_json

#: physics limits with options of their own (refused in --limit)
DEDICATED_LIMITS = ("column_bodies",)


def register(sub) -> None:
    from synergait import cli_types as ct

    p = sub.add_parser("crowd", help="run a many-character scenario (lock-step crowd, emotion groups, soldiers, "
                                     "folk dance, father and son, anechoic 3-source vs PCA-7) and print its metrics")
    p.add_argument("scenario", nargs="?", type=ct.named_or_file(_scenario_path, "scenario"),
                   help="shipped scenario name or path to a scenario .toml")
    p.add_argument("--list", action="store_true", help="list the shipped scenarios")
    p.add_argument("--seconds", type=ct.seconds(), default=None, help="duration [s] (default: the file's)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--video", type=ct.output_file(".mp4"), default=None, metavar="OUT.mp4",
                   help="render the run to an MP4 file")
    p.add_argument("--fps", type=ct.integer(5, 120), default=None, help="video frame rate (default: 30)")
    p.add_argument("--size", type=ct.size(1920, 1080), default=None, help="video size WxH (default: 640x360)")
    p.add_argument("--viewer", action="store_true", help="show the run in the interactive MuJoCo viewer")
    p.add_argument("--physics", action="store_true", help="physics characters instead of kinematic ones")
    p.add_argument("--column-bodies", action="store_true",
                   help="physics: the scenario's columns are bodies the characters collide with "
                        "(default: in the scene, seen but not felt)")
    p.add_argument("--replay-alone", type=ct.integer(0, 100000), default=None, metavar="K",
                   help="physics: afterwards walk character K alone on the commands it was sent (was its fall its "
                        "own gait's or the crowd's doing?); reported under replay_alone")
    p.add_argument("--limit", type=ct.name_value(), nargs="+", default=None, metavar="NAME=VALUE",
                   help="physics: set physics limits (controllers/crowd_physics.py PhysicsLimits, e.g. "
                        "heading_limit=0.6 stop=on); reported under physics_limits")
    p.set_defaults(func=run, check=check_args)


def _scenario_path(name):
    from synergait.paths import DATA_DIR, resolve_bundled

    return resolve_bundled(name, DATA_DIR / "scenarios", ".toml", "scenario")


def check_args(args) -> None:
    """Options that exclude each other or do nothing are refused (UsageError); defaults filled."""
    from synergait.cli_types import refuse_together, require_video_support
    from synergait.errors import UsageError

    if args.list:
        given = [f"--{n}" for n in ("seconds", "video", "fps", "size") if getattr(args, n) is not None]
        given += [f"--{n.replace('_', '-')}" for n in ("viewer", "physics", "column_bodies") if getattr(args, n)]
        given += [f"--{n.replace('_', '-')}" for n in ("replay_alone", "limit") if getattr(args, n, None) is not None]
        if args.scenario or given:
            raise UsageError(f"--list takes no scenario or run options (got {', '.join(given) or args.scenario})")
        return
    if not args.scenario:
        raise UsageError("a SCENARIO is required (see --list)")
    refuse_together(args, "viewer", "video")
    if args.column_bodies and not args.physics:
        raise UsageError("--column-bodies needs --physics (kinematic characters have no bodies)")
    if getattr(args, "replay_alone", None) is not None and not args.physics:
        raise UsageError("--replay-alone needs --physics (it replays a physics character's commands)")
    if getattr(args, "limit", None) and not args.physics:
        raise UsageError("--limit needs --physics (the limits are physics mode's)")
    if getattr(args, "limit", None):  # checked before the run (the import brings MuJoCo: physics runs only)
        from synergait.controllers.crowd_physics import limit_options

        limit_options(args, dedicated=DEDICATED_LIMITS)
    for name in ("fps", "size"):
        if getattr(args, name) is not None and not args.video:
            raise UsageError(f"--{name} needs --video")
    require_video_support(args)
    _fill_defaults(args)


def _fill_defaults(args) -> None:
    args.fps = 30 if args.fps is None else args.fps
    args.size = "640x360" if args.size is None else args.size


def _print_text(m: dict) -> None:
    print(f"scenario {m.get('scenario')} ({m.get('kind')}), {m.get('characters')} characters, "
          f"{m.get('duration_s', 0):.1f} s")
    for k, v in m.items():
        if k in ("scenario", "kind"):
            continue
        if k == "fall_causes":
            v = "; ".join(_fall_text(f) for f in v) or "none"
        elif isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, dict):
            v = ", ".join(f"{a}={b:.4g}" if isinstance(b, float) else f"{a}={b}" for a, b in v.items())
        print(f"  {k}: {v}")


def _fall_text(f: dict) -> str:
    who = {"touch": f" by {', '.join(map(str, f['touched_by']))}",
           "fallen_body": f" (into {', '.join(map(str, f['fallen_bodies']))})"}.get(f["cause"], "")
    return f"character {f['character']} at {f['time_s']:.2f} s: {f['cause']}{who}"


def run(args) -> int:
    _fill_defaults(args)  # when called without the CLI's check_args
    if args.video or args.viewer:  # before mujoco is imported: the GL backend is chosen at import
        from synergait.render import prepare

        prepare(viewer=args.viewer)  # RenderError: the CLI exits 2 with its message
    from synergait.controllers import scenarios as sc

    if args.list:
        for name in sc.list_scenarios():
            print(f"{name}: {sc.load_scenario(name).description}")
        return 0
    if not args.scenario:
        print("synergait crowd: error: a SCENARIO is required (see --list)", file=sys.stderr)
        return 2
    try:
        cfg = sc.load_scenario(args.scenario)
    except sc.ScenarioError as exc:
        print(f"synergait crowd: error: {exc}", file=sys.stderr)
        return 1
    from synergait.controllers.scenario_checks import MIN_STEPS

    if args.seconds is not None and args.seconds < MIN_STEPS * cfg.dt:
        from synergait.errors import UsageError

        raise UsageError(f"--seconds {args.seconds:g} gives fewer than {MIN_STEPS} steps of the scenario's "
                         f"dt = {cfg.dt:g} s")
    if args.physics:
        from synergait.controllers import crowd_physics as cp
        from synergait.render import parse_size

        from dataclasses import replace

        limits = cp.limits_from_text(cp.limit_options(args, dedicated=DEDICATED_LIMITS), replace(
            cp.PhysicsLimits(), column_bodies=bool(getattr(args, "column_bodies", False))))
        try:
            metrics = cp.run_crowd(cfg, seconds=args.seconds, viewer=args.viewer, video=args.video,
                                   progress=True, fps=args.fps, size=parse_size(args.size), limits=limits,
                                   replay=getattr(args, "replay_alone", None))
        except (cp.PhysicsCrowdError, cp.ViewerError) as exc:
            print(f"synergait crowd: error: {exc}", file=sys.stderr)
            return 2
        except sc.ScenarioError as exc:
            print(f"synergait crowd: error: {exc}", file=sys.stderr)
            return 1
        print(to_json(metrics)) if args.json else _print_text(metrics)
        return 0
    record = bool(args.video or args.viewer)
    res = sc.run_scenario(cfg, seconds=args.seconds, record=record)
    if args.video or args.viewer:
        from synergait.render import parse_size, scenario_video, scenario_viewer

        if args.video:  # a RenderError: the CLI exits 2 with its message
            res.metrics["video"] = scenario_video(res, args.video, fps=args.fps, size=parse_size(args.size))
        else:
            scenario_viewer(res)
    if args.json:
        print(to_json(res.metrics))
    else:
        _print_text(res.metrics)
    return 0
