"""``synergait play --physics``: a humanoid walking in MuJoCo physics with balance feedback.

    synergait play --physics --seconds 60 --json        # headless, measured figures as JSON
    synergait play --physics --video walk.mp4 --seconds 10
    synergait play --physics --viewer                    # interactive (needs a display)

Without ``--physics`` the clip is played kinematically (poses set, no dynamics) in the viewer
or into a video.
"""

from __future__ import annotations

import json
import os
import sys


def register(sub) -> None:
    p = sub.add_parser("play", help="play a gait on the MuJoCo humanoid (physics walker with --physics)")
    p.add_argument("--physics", action="store_true", help="simulate: reference + balance feedback on servos")
    p.add_argument("--kinematic", action="store_true",
                   help="the synergy CPG's poses moved over the ground by stance-foot pinning (no dynamics); "
                        "prints foot skate and propagation speed")
    p.add_argument("--clip", default="walk", help="looping clip for the gait reference (name or file)")
    p.add_argument("--reference", choices=("clip", "cpg", "pattern"), default=None,
                   help="gait targets: humanoid: 'cpg' (default; the live synergy CPG, shipped model, style = "
                        "--clip, phase reset at foot contact) or 'clip' (the clip's phase-indexed spline); "
                        "servo biped: 'cpg' (default; the same CPG retargeted) or 'pattern' (its own stepping pattern)")
    p.add_argument("--robot", choices=("humanoid", "servo_biped"), default="humanoid",
                   help="which character: the 45 kg humanoid or the servo biped's MuJoCo twin")
    p.add_argument("--gains", default=None, help="balance gains JSON (default: the shipped tuned file)")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated time [s]")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial-state perturbation")
    p.add_argument("--init-noise", type=float, default=0.0, help="hinge-velocity noise at start [rad/s]")
    p.add_argument("--characters", type=int, default=1, help="number of characters side by side")
    p.add_argument("--viewer", action="store_true", help="open the interactive MuJoCo viewer")
    p.add_argument("--video", default=None, help="render offscreen to this MP4 file")
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--size", default="480x360", help="video WIDTHxHEIGHT")
    p.add_argument("--json", action="store_true", help="print the measured figures as JSON")
    p.set_defaults(func=run)


def _walker(args):
    from synergait.controllers.balance import load_gains
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import PhysicsWalker

    if args.reference == "pattern":
        raise SystemExit("synergait: error: --reference pattern is for --robot servo_biped")
    ref = make_reference(args.reference or "cpg", args.clip)
    return PhysicsWalker(ref, load_gains(args.gains), n_characters=args.characters, seed=args.seed,
                         init_noise=args.init_noise)


_REFERENCE_NAMES = {"cpg": "live synergy CPG", "clip": "clip spline"}


def format_text(m: dict) -> str:
    state = f"FELL after {m['fall_time_s']:.2f} s" if m["fell"] else "stayed up"
    return "\n".join([
        f"physics walk ({m['clip']}, {_REFERENCE_NAMES.get(m.get('reference'), m.get('reference'))}, "
        f"{m['n_characters']} character(s)): {state} over {m['seconds']:.1f} s",
        f"  distance        {m['distance_m']:.2f} m",
        f"  mean speed      {m['mean_speed_mps']:.3f} m/s (reference {m['reference_speed_mps']:.3f} m/s)",
        f"  tracking RMSE   {m['tracking_rmse_rad']:.3f} rad (joints vs reference targets)",
        f"  foot slip       {m['foot_slip_mps']:.3f} m/s (feet in contact)",
        f"  realtime factor {m['realtime_factor']:.1f}x",
        f"  controller      {m['controller_share']:.1%} of physics time "
        f"(control {1000 * m['control_period_s']:.0f} ms, physics step {1000 * m['physics_step_s']:.1f} ms)",
    ])


def run(args) -> int:
    if args.viewer and args.video:
        print("synergait: error: choose --viewer or --video, not both", file=sys.stderr)
        return 2
    if args.video:  # before mujoco is imported: the GL backend is chosen at import
        os.environ.setdefault("MUJOCO_GL", "osmesa")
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
    if args.video:
        result = _render(walker, args)
    else:
        result = walker.run(args.seconds, stop_on_fall=True)
    m = dict(result.metrics)
    m["clip"] = args.clip
    m["reference"] = args.reference or "cpg"
    if args.video:
        m["video"] = args.video
    print(json.dumps(m, indent=2) if args.json else format_text(m))
    return 0


def _camera(model, data, body_id):
    from synergait.controllers.camera import follow_camera

    return follow_camera(model, data, body_id)


def _render(walker, args):
    """Roll out while rendering offscreen frames to an MP4 (imageio-ffmpeg), with a progress bar."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    import imageio_ffmpeg
    import mujoco
    from tqdm import tqdm

    w, h = (int(v) for v in args.size.lower().split("x"))
    m, d = walker.model, walker.data
    pelvis = walker.idx[0].body["pelvis"]
    every = max(1, int(round(1.0 / (args.fps * walker.dt))))
    writer = imageio_ffmpeg.write_frames(args.video, (w, h), fps=args.fps, macro_block_size=8, quality=7)
    writer.send(None)
    n_ticks = int(round(args.seconds / walker.dt))
    bar = tqdm(total=n_ticks, desc=f"rendering {args.video}", unit="tick", file=sys.stderr)
    renderer = mujoco.Renderer(m, height=h, width=w)
    try:
        cam = _camera(m, d, pelvis)
        state = {"k": 0}

        def frame(wk):
            bar.update(1)
            if state["k"] % every == 0:
                cam.lookat[:] = d.xpos[pelvis]
                cam.lookat[2] = 0.8
                renderer.update_scene(d, camera=cam)
                writer.send(renderer.render().tobytes())
            state["k"] += 1

        result = walker.run(args.seconds, stop_on_fall=False, callback=frame)
    finally:
        renderer.close()
        writer.close()
        bar.close()
    return result


def _view(walker, args) -> int:
    import time

    import mujoco.viewer

    with mujoco.viewer.launch_passive(walker.model, walker.data) as viewer:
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
    from synergait.controllers.biped import rollout

    reference = args.reference or "cpg"
    if reference == "clip":
        print("synergait: error: --reference clip is for the humanoid; the biped takes cpg or pattern", file=sys.stderr)
        return 2
    m = rollout(seconds=args.seconds, seed=args.seed, reference=reference)
    m = {k: v for k, v in m.items() if isinstance(v, (bool, int, float, str, type(None)))}
    m["robot"] = "servo_biped"
    m["reference"] = reference
    if args.json:
        print(json.dumps(m, indent=2))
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

    model = load_default_model()
    style = model.style(args.clip)
    dt = 1.0 / args.fps
    cpg = SynergyCPG(model, n_chars=1, dt=dt, style=args.clip)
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
    clip_speed = mocap.shipped_clip(args.clip).mean_speed if args.clip in mocap.SHIPPED_GAITS else float("nan")
    speed = float(propagation_speed(roots, dt, style.period_s)) if args.seconds > 1.5 * style.period_s else float("nan")
    m = {"mode": "kinematic", "style": args.clip, "seconds": n * dt, "dt_s": dt,
         "distance_m": float(np.linalg.norm(roots[-1, :2] - roots[0, :2])),
         "propagation_speed_mps": speed, "clip_speed_mps": clip_speed,
         "speed_error": abs(speed - clip_speed) / clip_speed if clip_speed == clip_speed else None,
         "foot_skate_mean_mps": skate["mean_m_s"], "foot_skate_max_mps": skate["max_m_s"]}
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
        print(json.dumps(m, indent=2))
    else:
        print(f"kinematic CPG walk ({args.clip}): {m['distance_m']:.2f} m in {m['seconds']:.1f} s, propagation "
              f"{speed:.3f} m/s (clip {clip_speed:.3f} m/s), foot skate mean {m['foot_skate_mean_mps']:.3f} m/s")
    return 0


def _kinematic(args) -> int:
    """The clip's poses on the model without dynamics (viewer or video)."""
    import mujoco
    import numpy as np

    from synergait.learning import mocap
    from synergait.mjcf.scene import build_scene, character_indices

    if not (args.viewer or args.video):
        print("synergait: error: clip playback (neither --physics nor --kinematic) needs --viewer or --video", file=sys.stderr)
        return 2
    clip = mocap.load_clip(args.clip)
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
        print(json.dumps({"clip": args.clip, "video": args.video, "frames": n}) if args.json else
              f"wrote {args.video} ({n} frames, kinematic playback of {args.clip})")
    return 0


def _show_poses(model, data, idx, pose, n, dt, args, what) -> None:
    """Show poses ``pose(k)`` for k < n, every ``dt`` [s]: the viewer in real time, or an MP4."""
    import mujoco
    import numpy as np

    if args.viewer:
        import time

        import mujoco.viewer

        with mujoco.viewer.launch_passive(model, data) as viewer:
            for k in range(n):
                if not viewer.is_running():
                    break
                pose(k)
                viewer.sync()
                time.sleep(dt)
        return
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    import imageio_ffmpeg
    from tqdm import tqdm

    w, h = (int(v) for v in args.size.lower().split("x"))
    writer = imageio_ffmpeg.write_frames(args.video, (w, h), fps=int(round(1 / dt)), macro_block_size=8)
    writer.send(None)
    renderer = mujoco.Renderer(model, height=h, width=w)
    try:
        pelvis = idx.body["pelvis"]
        cam = _camera(model, data, pelvis)
        for k in tqdm(range(n), desc=f"rendering {args.video} ({what})", file=sys.stderr):
            pose(k)
            cam.lookat[:] = np.array([data.xpos[pelvis][0], data.xpos[pelvis][1], 0.8])
            renderer.update_scene(data, camera=cam)
            writer.send(renderer.render().tobytes())
    finally:
        renderer.close()
        writer.close()
