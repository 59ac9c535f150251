"""Rendering of recorded kinematic scenario runs (``synergait crowd NAME --video / --viewer``):
capsule skeletons over a MuJoCo floor with the static columns, offscreen to MP4 or in the viewer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from synergait.angles import TWO_PI
from synergait.render import RenderError  # one class for every render path

from .backend import ScenarioResult



#: Bones of the capsule skeleton, as pairs of :data:`kinematic.POINTS` names.
BONES = (("pelvis", "chest"), ("chest", "neck"), ("neck", "head"),
         ("pelvis", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"),
         ("right_ankle", "right_toe"), ("right_heel", "right_toe"),
         ("pelvis", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
         ("left_ankle", "left_toe"), ("left_heel", "left_toe"),
         ("chest", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_hand"),
         ("chest", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"))




def _scene_model(columns: np.ndarray, column_radius: float = 0.3):
    """A MuJoCo model built with MjSpec: floor, light and the static columns (no characters: their
    capsule skeletons are drawn as scene geoms each frame, so no physics is stepped)."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = 1920
    spec.visual.global_.offheight = 1080
    wb = spec.worldbody
    floor = wb.add_geom()
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [200.0, 200.0, 0.1]
    floor.rgba = [0.55, 0.6, 0.55, 1.0]
    light = wb.add_light()
    light.pos = [0.0, 0.0, 30.0]
    light.dir = [0.0, 0.3, -1.0]
    if hasattr(mujoco, "mjtLightType"):  # MuJoCo >= 3.3: light type enum
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    else:
        light.directional = True
    for k, (x, y) in enumerate(np.asarray(columns).reshape(-1, 2)):
        g = wb.add_geom()
        g.name = f"column{k}"
        g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        g.size = [column_radius, 1.5, 0.0]
        g.pos = [float(x), float(y), 1.5]
        g.rgba = [0.8, 0.75, 0.65, 1.0]
    return spec.compile()


def render_frames(result: ScenarioResult, fps: int = 30, width: int = 640, height: int = 360):
    """Yield RGB frames (height, width, 3) uint8 of a recorded run (``run_scenario(record=True)``):
    capsule skeletons of every character over the floor, camera following the crowd's centre.
    Uses MUJOCO_GL (osmesa by default when unset: headless)."""
    import os

    os.environ.setdefault("MUJOCO_GL", "osmesa")
    import mujoco

    if result.points is None:
        raise RenderError("the run has no recorded skeletons: run_scenario(..., record=True)")
    from ..kinematic import POINTS

    pts = result.points  # (T, n, P, 3)
    ia = np.array([POINTS.index(a) for a, _ in BONES])
    ib = np.array([POINTS.index(b) for _, b in BONES])
    model = _scene_model(result.columns)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = pts.shape[1]
    nbones = len(BONES) + 1
    try:
        renderer = mujoco.Renderer(model, height=height, width=width, max_geom=model.ngeom + n * nbones + 16)
    except Exception as exc:  # no GL context
        raise RenderError(f"no offscreen GL context for MuJoCo (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}; "
                          f"install libosmesa6 (apt-get install -y libosmesa6) or set MUJOCO_GL=egl") from None
    hue = np.arange(n) / max(n, 1)
    rgba = np.stack([0.5 + 0.4 * np.cos(TWO_PI * hue), 0.5 + 0.4 * np.cos(TWO_PI * (hue - 1 / 3)),
                     0.5 + 0.4 * np.cos(TWO_PI * (hue - 2 / 3)), np.ones(n)], 1).astype(np.float32)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.elevation = -30.0
    cam.azimuth = 120.0
    step = max(1, int(round(1.0 / (fps * result.dt))))
    centre = None
    try:
        for k in range(0, len(pts), step):
            p = pts[k].astype(float)  # (n, P, 3)
            c = p[:, 0].mean(0)
            centre = c if centre is None else 0.9 * centre + 0.1 * c
            spread = float(np.max(np.linalg.norm(p[:, 0, :2] - c[:2], axis=1))) if n > 1 else 1.0
            cam.lookat[:] = [centre[0], centre[1], 0.8]
            cam.distance = max(4.0, 1.6 * spread + 3.0)
            renderer.update_scene(data, camera=cam)
            scn = renderer.scene
            for i in range(n):
                for a, b in zip(p[i, ia], p[i, ib]):
                    if scn.ngeom >= scn.maxgeom:
                        break
                    g = scn.geoms[scn.ngeom]
                    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9), rgba[i])
                    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.045, a, b)
                    scn.ngeom += 1
                if scn.ngeom < scn.maxgeom:
                    g = scn.geoms[scn.ngeom]
                    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.1, 0.0, 0.0]), p[i, 3],
                                        np.eye(3).ravel(), rgba[i])
                    scn.ngeom += 1
            yield renderer.render()
    finally:
        renderer.close()


def render_video(result: ScenarioResult, path, fps: int = 30, width: int = 640, height: int = 360) -> dict:
    """Write a recorded run to an MP4 file (imageio-ffmpeg, tqdm progress bar). Returns
    {"path", "frames", "fps", "width", "height"}."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RenderError("--video needs imageio-ffmpeg (pip install 'synergait[video]')") from None
    from tqdm import tqdm

    width, height = int(width) // 16 * 16, int(height) // 16 * 16  # macroblock-aligned sizes
    step = max(1, int(round(1.0 / (fps * result.dt))))
    total = (len(result.points) + step - 1) // step if result.points is not None else 0
    writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, quality=7, macro_block_size=16)
    writer.send(None)
    frames = 0
    try:
        for frame in tqdm(render_frames(result, fps, width, height), total=total, desc=f"video {Path(path).name}",
                          unit="frame"):
            writer.send(np.ascontiguousarray(frame))
            frames += 1
    finally:
        writer.close()
    return {"path": str(path), "frames": frames, "fps": fps, "width": width, "height": height}


def show_viewer(result: ScenarioResult) -> None:
    """Replay a recorded run in the interactive MuJoCo viewer (needs a display)."""
    import time

    import mujoco
    import mujoco.viewer

    from ..kinematic import POINTS

    pts = result.points
    ia = np.array([POINTS.index(a) for a, _ in BONES])
    ib = np.array([POINTS.index(b) for _, b in BONES])
    model = _scene_model(result.columns)
    data = mujoco.MjData(model)
    with mujoco.viewer.launch_passive(model, data) as v:
        for k in range(len(pts)):
            if not v.is_running():
                break
            scn = v.user_scn
            scn.ngeom = 0
            for i in range(pts.shape[1]):
                for a, b in zip(pts[k, i, ia].astype(float), pts[k, i, ib].astype(float)):
                    if scn.ngeom >= scn.maxgeom:
                        break
                    g = scn.geoms[scn.ngeom]
                    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9),
                                        np.array([0.3, 0.5, 0.8, 1.0], np.float32))
                    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.045, a, b)
                    scn.ngeom += 1
            v.sync()
            time.sleep(result.dt)
