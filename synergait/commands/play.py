"""``synergait play --physics``: a humanoid walking in MuJoCo physics with balance feedback.

    synergait play --physics --seconds 60 --json        # headless, measured figures as JSON
    synergait play --physics --video walk.mp4 --seconds 10
    synergait play --physics --viewer                    # interactive (needs a display)
    synergait play --kinematic --clip walk.bvh --seconds 10 --json --bvh out.bvh   # a BVH gait, exported

``--clip`` takes a shipped name or a clip file, BVH included (rig, units and up axis detected;
``--mapping FILE.toml`` for other rigs; ``--cycle`` picks the loop). ``--bvh OUT.bvh`` writes
the generated motion on our skeleton (one file per character: ``OUT_c0.bvh``, ...; frame time =
the control period with --physics, the render period 1/fps with --kinematic).

Without ``--physics`` the clip is played kinematically (poses set, no dynamics) in the viewer
or into a video.
"""

from __future__ import annotations

import sys

from synergait.output import to_json


def register(sub) -> None:
    from synergait import cli_types as ct

    p = sub.add_parser("play", help="play a gait on the MuJoCo humanoid (physics walker with --physics)")
    p.add_argument("--physics", action="store_true", help="simulate: reference + balance feedback on servos")
    p.add_argument("--kinematic", action="store_true",
                   help="the synergy CPG's poses moved over the ground by stance-foot pinning (no dynamics); "
                        "prints foot skate and propagation speed")
    p.add_argument("--clip", type=ct.clip(), default=None,
                   help="looping clip for the gait reference (default walk): a style of the model or a looping clip "
                        "file (DeepMimic JSON, BVH), refitted into the model's sources as a new CPG style")
    ct.add_bvh_clip_options(p)
    p.add_argument("--bvh", type=ct.output_file(".bvh"), default=None, metavar="OUT.bvh",
                   help="write the generated motion as BVH on our skeleton (one file per character)")
    p.add_argument("--reference", choices=("clip", "cpg", "pattern"), default=None,
                   help="gait targets: humanoid: 'cpg' (default; the live synergy CPG, shipped model, style = "
                        "--clip, phase reset at foot contact) or 'clip' (the clip's phase-indexed spline); "
                        "servo biped: 'cpg' (default; the same CPG retargeted) or 'pattern' (its own stepping pattern)")
    p.add_argument("--robot", choices=("humanoid", "servo_biped"), default=None,
                   help="which character: the 45 kg humanoid (default) or the servo biped's MuJoCo twin")
    p.add_argument("--gains", type=ct.input_file("balance gains file", text=True), default=None,
                   help="balance gains JSON (default: the shipped tuned file)")
    p.add_argument("--seconds", type=ct.seconds(MIN_SECONDS), default=20.0, help="simulated time [s] (default: %(default)s)")
    p.add_argument("--seed", type=ct.seed, default=0, help="seed of the initial-state perturbation")
    p.add_argument("--init-noise", type=ct.real(0.0, MAX_INIT_NOISE), default=None,
                   help="hinge-velocity noise at start [rad/s] (default 0)")
    p.add_argument("--characters", type=ct.integer(1, MAX_CHARACTERS), default=None,
                   help="number of characters side by side (default 1)")
    p.add_argument("--start", choices=("walking", "standing"), default=None,
                   help="physics: start in mid-stride at walking speed (default) or at rest on both feet, setting "
                        "off at once (weight shift onto the left foot, then the first step)")
    p.add_argument("--speed-ratio", type=ct.real(0.0, MAX_SPEED_RATIO, lo_open=True), default=None, metavar="R",
                   help="physics: command R x the style's speed (reference_chord_speed_mps, as bench speed) from "
                        "the start (the walker ramps to it; cadence and stride each x sqrt(R), tracked by the speed "
                        "loop; bench speed measures 0.6-1.4)")
    p.add_argument("--clip-share", type=ct.real(0.0, 1.0, lo_open=True), default=None,
                   help="physics, a clip file that is not a style of the model: the share of its own pose the walker "
                        "plays, the rest the shipped walk (default: automatic, 0.2 for a clip whose cycle lasts "
                        "0.9-1.4 s, less when its cadence is clamped; 1: the clip alone, which the shipped gains "
                        "may not balance)")
    p.add_argument("--viewer", action="store_true", help="open the interactive MuJoCo viewer")
    p.add_argument("--video", type=ct.output_file(".mp4"), default=None, help="render offscreen to this MP4 file")
    p.add_argument("--fps", type=ct.integer(MIN_FPS, MAX_FPS), default=None,
                   help="video frame rate; with --kinematic also the CPG step 1/fps (default 30)")
    p.add_argument("--size", type=ct.size(*FRAME_BUFFER), default=None, help="video WIDTHxHEIGHT (default 480x360)")
    p.add_argument("--json", action="store_true", help="print the measured figures as JSON")
    p.set_defaults(func=run, check=check_args)


#: Bounds of the options (the humanoid scene's offscreen frame buffer is 640x480).
MAX_CHARACTERS = 100
MIN_SECONDS = 0.5  # [s]: a few control ticks and video frames
MAX_INIT_NOISE = 50.0  # [rad/s]
MAX_SPEED_RATIO = 2.0  # the stride clamps at 1.4 and bench speed measures up to 1.4x: 2x is already a run
MIN_FPS, MAX_FPS = 5, 240
FRAME_BUFFER = (640, 480)
_DEFAULTS = {"start": "walking", "clip": "walk", "robot": "humanoid", "init_noise": 0.0, "characters": 1, "fps": 30, "size": "480x360"}


def check_args(args) -> None:
    """Refuse options that exclude each other or that the chosen mode would ignore; then fill the
    defaults of the options left out (UsageError names the options)."""
    from synergait import cli_types as ct
    from synergait.errors import UsageError

    ct.refuse_together(args, "viewer", "video")
    ct.refuse_together(args, "physics", "kinematic")
    biped = args.robot == "servo_biped"
    mode = ("servo biped physics" if biped else "physics") if args.physics else (
        "--kinematic" if args.kinematic else "clip playback")
    if biped and not args.physics:
        raise UsageError("--robot servo_biped needs --physics")
    clip_options = {"clip", "mapping", "cycle"}
    used = {"physics": clip_options | {"reference", "gains", "init_noise", "characters", "fps", "size", "bvh", "start",
                                       "clip_share", "speed_ratio"},
            "servo biped physics": {"reference"},
            "--kinematic": clip_options | {"fps", "size", "bvh"},
            "clip playback": clip_options | {"size"}}[mode]
    for name in ("clip", "mapping", "cycle", "bvh", "reference", "gains", "init_noise", "characters", "fps", "size",
                 "start", "clip_share", "speed_ratio"):
        if getattr(args, name) is not None and name not in used:
            raise UsageError(f"--{name.replace('_', '-')} has no effect in {mode} mode")
    ct.check_bvh_clip_options(args)
    if args.reference == "pattern" and not biped:
        raise UsageError("--reference pattern is for --robot servo_biped")
    if args.reference == "clip" and biped:
        raise UsageError("--reference clip is for the humanoid; the servo biped takes cpg or pattern")
    if biped and (args.viewer or args.video):
        raise UsageError("--viewer / --video are not available for --robot servo_biped yet")
    if not (args.physics or args.kinematic or args.viewer or args.video):
        raise UsageError("clip playback (neither --physics nor --kinematic) needs --viewer or --video")
    if args.size is not None and not args.video:
        raise UsageError("--size needs --video")
    if args.fps is not None and not (args.video or args.kinematic):
        raise UsageError("--fps needs --video (or --kinematic, where it sets the CPG step)")
    _fill_defaults(args)
    if args.gains:  # a bad gains file is reported before the walker is built
        from synergait.controllers.balance import read_gains_file

        read_gains_file(args.gains)


def _fill_defaults(args) -> None:
    for name, value in _DEFAULTS.items():
        if getattr(args, name, None) is None:
            setattr(args, name, value)


def _walker(args):
    from synergait import cli_types as ct
    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import PhysicsWalker

    if args.reference == "pattern":
        raise SystemExit("synergait: error: --reference pattern is for --robot servo_biped")
    share = getattr(args, "clip_share", None)
    kind = args.reference or "cpg"
    ref = make_reference(kind, args.clip, clip_share=share if kind == "cpg" else None, **ct.bvh_clip_options(args))
    if share is not None and not _refitted(ref):
        from synergait.errors import UsageError

        raise UsageError(f"--clip-share is for a clip file that is not a style of the model walked on the CPG "
                         f"(--clip {args.clip} with --reference {args.reference or 'cpg'} is not)")
    walker = PhysicsWalker(ref, load_gains(args.gains), n_characters=args.characters, seed=args.seed,
                           init_noise=args.init_noise, start=args.start)
    ratio = getattr(args, "speed_ratio", None)
    if args.start == "standing" or ratio is not None:  # standing: set off at once (controllers/standing.py)
        walker.set_command(speed=(1.0 if ratio is None else ratio) * walker.caps.speed_mps)
    return walker


def _refitted(ref) -> bool:
    """A CPG reference in a style refitted from a clip file (not one of the shipped gaits)."""
    from synergait.learning import mocap

    return hasattr(ref, "clip_period_s") and getattr(ref, "style", None) not in mocap.SHIPPED_GAITS


def _is_bvh(clip: str) -> bool:
    return str(clip).lower().endswith(".bvh")


def _gait_clip(args):
    from synergait.learning.clips import resolve_clip

    return resolve_clip(args.clip, mapping=args.mapping, cycle=args.cycle, gait=True, retarget=args.retarget)


def _bvh_style(args):
    """(shipped model with the BVH gait refitted as a style, style name, the clip)."""
    from synergait.controllers.cpg_reference import load_default_model
    from synergait.learning.clip_styles import with_style

    clip = _gait_clip(args)
    model, name, _, _ = with_style(load_default_model(), clip)
    return model, name, clip


def _export(args, frames, dt) -> list[str]:
    """Write recorded (hinges, root_pos, root_quat) per character to --bvh files."""
    import numpy as np

    from synergait.learning.export import crowd_paths, write_bvh

    paths = crowd_paths(args.bvh, len(frames))
    for path, (h, p, q) in zip(paths, frames):
        write_bvh(path, np.asarray(h), np.asarray(p), np.asarray(q), dt)
    return [str(p) for p in paths]


_REFERENCE_NAMES = {"cpg": "live synergy CPG", "clip": "clip spline"}


def format_text(m: dict) -> str:
    state = f"FELL after {m['fall_time_s']:.2f} s" if m["fell"] else "stayed up"
    return "\n".join([
        f"physics walk ({m['clip']}, {_REFERENCE_NAMES.get(m.get('reference'), m.get('reference'))}, "
        f"{m['n_characters']} character(s)): {state} over {m['seconds']:.1f} s",
        f"  distance        {m['distance_m']:.2f} m",
        f"  mean speed      {m['mean_speed_mps']:.3f} m/s start to end, path {m['path_speed_mps']:.3f} m/s "
        f"(reference {m['reference_speed_mps']:.3f} m/s)",
        f"  tracking RMSE   {m['tracking_rmse_rad']:.3f} rad (joints vs reference targets)",
        f"  foot slip       {m['foot_slip_mps']:.3f} m/s (feet in contact)",
        *([f"  crab            {m['crab_deg']:+.1f} deg (walking direction off the pelvis's, second half)"]
          if m.get("crab_deg") is not None else []),
        f"  realtime factor {m['realtime_factor']:.1f}x",
        f"  controller      {m['controller_share']:.1%} of physics time "
        f"(control {1000 * m['control_period_s']:.0f} ms, physics step {1000 * m['physics_step_s']:.1f} ms)",
    ])


def run(args) -> int:
    _fill_defaults(args)  # when called without the CLI's check_args
    if args.viewer and args.video:
        print("synergait: error: choose --viewer or --video, not both", file=sys.stderr)
        return 2
    if args.video or args.viewer:  # before mujoco is imported: the GL backend is chosen at import
        from synergait.render import prepare

        prepare(viewer=args.viewer)  # RenderError: the CLI exits 2 with its message
    if args.physics and args.kinematic:
        print("synergait: error: choose --physics or --kinematic, not both", file=sys.stderr)
        return 2
    if args.kinematic:
        return _cpg_kinematic(args)
    if not args.physics:
        return _kinematic(args)
    if args.robot == "servo_biped":
        return _biped(args)
    walker = _walker(args)
    if args.viewer:
        return _view(walker, args)
    record = _recorder(walker) if args.bvh else None
    if args.video:
        result = _render(walker, args, record)
    else:
        result = walker.run(args.seconds, stop_on_fall=not args.bvh, callback=record)
    m = dict(result.metrics)
    m["clip"] = args.clip
    m["reference"] = args.reference or "cpg"
    m["start"] = args.start
    if getattr(args, "speed_ratio", None) is not None:
        m["commanded_speed_mps"] = float(walker.speed_target[0])
    ref = walker.ref
    if _refitted(ref):  # a refitted clip: how it was fed to the walker
        m["refit"] = {"clip_period_s": ref.clip_period_s, "period_s": float(ref.period_s),
                      "home_style": ref.home, "home_weight": float(ref.home_weight),
                      "clip_share": round(1.0 - float(ref.home_weight), 6)}
    if args.video:
        m["video"] = args.video
    if record is not None:
        m["bvh"] = _export(args, record.frames, walker.dt)
    print(to_json(m) if args.json else format_text(m))
    return 1 if m["fell"] else 0  # a character that fell is a failed run


def _recorder(walker):
    """A per-tick callback recording each character's hinges and root (for --bvh)."""
    idx = walker.idx
    frames = [([], [], []) for _ in idx]

    def record(wk):
        q = walker.data.qpos
        for (h, p, r), ix in zip(frames, idx):
            h.append(q[ix.qpos].copy())
            p.append(q[ix.qpos_root:ix.qpos_root + 3].copy())
            r.append(q[ix.qpos_root + 3:ix.qpos_root + 7].copy())

    record.frames = frames
    return record


def _render(walker, args, record=None):
    """Roll out while rendering offscreen frames to an MP4 (imageio-ffmpeg), with a progress bar."""
    from tqdm import tqdm

    from synergait.render import FrameRenderer, VideoWriter, parse_size

    size = parse_size(args.size)
    pelvis = walker.idx[0].body["pelvis"]
    every = max(1, int(round(1.0 / (args.fps * walker.dt))))
    n_ticks = int(round(args.seconds / walker.dt))
    with VideoWriter(args.video, size, args.fps) as video, \
            FrameRenderer(walker.model, walker.data, pelvis, size) as frames, \
            tqdm(total=n_ticks, desc=f"rendering {args.video}", unit="tick", file=sys.stderr) as bar:
        state = {"k": 0}

        def frame(wk):
            bar.update(1)
            if record is not None:
                record(wk)
            if state["k"] % every == 0:
                video.send(frames.render())
            state["k"] += 1

        result = walker.run(args.seconds, stop_on_fall=False, callback=frame)
    return result


def _view(walker, args) -> int:
    import time

    from synergait.render import open_viewer

    with open_viewer(walker.model, walker.data) as viewer:
        t_end = time.time() + args.seconds
        while viewer.is_running() and walker.t < args.seconds and time.time() < t_end + 3600:
            t0 = time.perf_counter()
            walker.step()
            viewer.sync()
            time.sleep(max(0.0, walker.dt - (time.perf_counter() - t0)))
    return 0


def _biped(args) -> int:
    """The servo biped's MuJoCo twin walking headless (controllers/biped.py)."""
    if args.viewer or args.video:
        print("synergait: error: --viewer / --video are not available for --robot servo_biped yet", file=sys.stderr)
        return 2
    from synergait.controllers.biped_rollout import rollout

    reference = args.reference or "cpg"
    if reference == "clip":
        print("synergait: error: --reference clip is for the humanoid; the biped takes cpg or pattern", file=sys.stderr)
        return 2
    m = rollout(seconds=args.seconds, seed=args.seed, reference=reference)
    m = {k: v for k, v in m.items() if isinstance(v, (bool, int, float, str, type(None)))}
    m["robot"] = "servo_biped"
    m["reference"] = reference
    if args.json:
        print(to_json(m))
    else:
        state = "FELL" if m["fell"] else "stayed up"
        print(f"servo biped twin: {state} over {m['seconds']:.1f} s, {m['distance_m']:.2f} m "
              f"at {m['mean_speed_mps']:.3f} m/s")
    return 0


def _cpg_kinematic(args) -> int:
    """The synergy CPG's poses on a kinematic character (thesis ch. 5.1.2 ground propagation):
    metrics always, plus the viewer or a video of the MuJoCo humanoid posed kinematically."""
    import mujoco
    import numpy as np

    from synergait.controllers.cpg import SynergyCPG
    from synergait.controllers.cpg_reference import load_default_model
    from synergait.controllers.kinematic import KinematicCharacters, foot_skate, propagation_speed
    from synergait.learning import mocap

    if _is_bvh(args.clip):
        model, style_name, gait = _bvh_style(args)
        clip_speed = gait.mean_speed
    else:
        model, style_name = load_default_model(), args.clip
        clip_speed = mocap.shipped_clip(args.clip).mean_speed if args.clip in mocap.SHIPPED_GAITS else float("nan")
    style = model.style(style_name)
    dt = 1.0 / args.fps
    cpg = SynergyCPG(model, n_chars=1, dt=dt, style=style_name)
    chars = KinematicCharacters(1)
    n = int(round(args.seconds / dt))
    roots, points, hinges, yaws = [], [], [], []
    for _ in range(n):
        points.append(chars.update(cpg.step()))
        roots.append(chars.root_pos[0].copy())
        yaws.append(float(chars.yaw[0]))
        hinges.append(cpg.hinge_targets()[0].copy())
    roots = np.array(roots)
    skate = foot_skate(np.array(points), dt)
    speed = float(propagation_speed(roots, dt, style.period_s)) if args.seconds > 1.5 * style.period_s else float("nan")
    m = {"mode": "kinematic", "style": args.clip, "seconds": n * dt, "dt_s": dt,
         "distance_m": float(np.linalg.norm(roots[-1, :2] - roots[0, :2])),
         "propagation_speed_mps": speed, "clip_speed_mps": clip_speed,
         "speed_error": abs(speed - clip_speed) / clip_speed if clip_speed == clip_speed else None,
         "foot_skate_mean_mps": skate["mean_m_s"], "foot_skate_max_mps": skate["max_m_s"]}
    if args.bvh:
        quats = [[np.cos(y / 2), 0.0, 0.0, np.sin(y / 2)] for y in yaws]
        m["bvh"] = _export(args, [(hinges, roots, quats)], dt)
    if args.viewer or args.video:
        from synergait.mjcf.scene import build_scene, character_indices

        mj, (pfx,) = build_scene(1)
        data = mujoco.MjData(mj)
        idx = character_indices(mj, pfx)

        def pose(k):
            data.qpos[idx.qpos_root:idx.qpos_root + 3] = roots[k]
            data.qpos[idx.qpos_root + 3:idx.qpos_root + 7] = [np.cos(yaws[k] / 2), 0.0, 0.0, np.sin(yaws[k] / 2)]
            data.qpos[idx.qpos] = hinges[k]
            mujoco.mj_kinematics(mj, data)

        _show_poses(mj, data, idx, pose, n, dt, args, f"kinematic CPG walk ({args.clip})")
        if args.video:
            m["video"] = args.video
    if args.json:
        print(to_json(m))
    else:
        print(f"kinematic CPG walk ({args.clip}): {m['distance_m']:.2f} m in {m['seconds']:.1f} s, propagation "
              f"{speed:.3f} m/s (clip {clip_speed:.3f} m/s), foot skate mean {m['foot_skate_mean_mps']:.3f} m/s")
    return 0


def _kinematic(args) -> int:
    """The clip's poses on the model without dynamics (viewer or video)."""
    import mujoco

    from synergait.learning import mocap
    from synergait.mjcf.scene import build_scene, character_indices

    if not (args.viewer or args.video):
        print("synergait: error: clip playback (neither --physics nor --kinematic) needs --viewer or --video", file=sys.stderr)
        return 2
    from synergait.learning.clips import resolve_clip

    clip = resolve_clip(args.clip, mapping=args.mapping, cycle=args.cycle, retarget=args.retarget)
    q = mocap.hinge_targets(clip)
    model, (pfx,) = build_scene(1)
    data = mujoco.MjData(model)
    idx = character_indices(model, pfx)
    n = int(round(args.seconds / clip.dt))

    def pose(k):
        T = clip.n_frames
        cyc, i = divmod(k, T)
        data.qpos[idx.qpos_root:idx.qpos_root + 3] = clip.root_pos[i] + (cyc * clip.cycle_root_delta if clip.loops else 0)
        data.qpos[idx.qpos_root + 3:idx.qpos_root + 7] = clip.root_quat[i]
        data.qpos[idx.qpos] = q[i]
        mujoco.mj_kinematics(model, data)

    _show_poses(model, data, idx, pose, n, clip.dt, args, f"kinematic playback of {args.clip}")
    if args.video:
        print(to_json({"clip": args.clip, "video": args.video, "frames": n}, indent=None) if args.json else
              f"wrote {args.video} ({n} frames, kinematic playback of {args.clip})")
    return 0


def _show_poses(model, data, idx, pose, n, dt, args, what) -> None:
    """Show poses ``pose(k)`` for k < n, every ``dt`` [s]: the viewer in real time, or an MP4."""
    if args.viewer:
        import time

        from synergait.render import open_viewer

        with open_viewer(model, data) as viewer:
            for k in range(n):
                if not viewer.is_running():
                    break
                pose(k)
                viewer.sync()
                time.sleep(dt)
        return
    from tqdm import tqdm

    from synergait.render import FrameRenderer, VideoWriter, parse_size

    size = parse_size(args.size)
    with VideoWriter(args.video, size, 1.0 / dt) as video, \
            FrameRenderer(model, data, idx.body["pelvis"], size) as frames:
        for k in tqdm(range(n), desc=f"rendering {args.video} ({what})", file=sys.stderr):
            pose(k)
            video.send(frames.render())
