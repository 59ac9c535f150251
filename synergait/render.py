"""All rendering in one place: the GL backend, offscreen frames, MP4 files, the viewer, the cameras,
and the skeleton drawing of recorded kinematic crowd runs (``synergait play`` / ``synergait crowd``).

It imports nothing of the library (only :mod:`synergait.errors`), so every layer and the command
line may use it; a recorded run comes in as data (:class:`ScenarioResult`-like: ``points``,
``bones``, ``columns``, ``dt``).

MuJoCo picks its OpenGL backend when ``mujoco`` is first imported (``MUJOCO_GL``), so the
backend is chosen before that, by probing each candidate in a subprocess: the user's
``MUJOCO_GL`` if set, else ``egl``, else ``osmesa``. :func:`ensure_backend` sets the one that
works (or raises :class:`RenderError` naming what to install). :class:`VideoWriter` writes an
MP4 (imageio-ffmpeg) to a temporary file and moves it into place only when every frame is
written, so a failure never leaves a broken video behind.
"""

from __future__ import annotations

import contextlib
import functools
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from synergait.angles import TWO_PI
from synergait.errors import SynergaitError

CANDIDATES = ("egl", "osmesa")
INSTALL_HINT = ("install an offscreen OpenGL library: `apt-get install libegl1` (EGL, GPU or Mesa) or "
                "`apt-get install libosmesa6` (OSMesa, software), or set MUJOCO_GL to a backend that works")
FFMPEG_HINT = "`pip install imageio-ffmpeg` (or `pip install synergait[video]`)"

_PROBE = ("import mujoco\n"
          "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"1\"/></worldbody></mujoco>')\n"
          "r = mujoco.Renderer(m, 16, 16)\n"
          "r.update_scene(mujoco.MjData(m))\n"
          "r.render()\n"
          "r.close()\n")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class RenderError(SynergaitError, RuntimeError):
    """Rendering cannot start (no GL backend, no ffmpeg, no display); the message says what to install.
    The CLI exits with ``exit_code`` (2: the requested --video / --viewer cannot be served here)."""

    exit_code = 2


@functools.lru_cache(maxsize=None)
def probe(backend: str, timeout_s: float = 60.0) -> bool:
    """Whether ``mujoco.Renderer`` draws a frame with ``MUJOCO_GL=backend`` (in a subprocess)."""
    env = {**os.environ, "MUJOCO_GL": backend}
    if backend == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif backend == "egl":
        env.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def choose_backend() -> str | None:
    """The user's MUJOCO_GL if it works, else the first of :data:`CANDIDATES` that does, else None."""
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    order = ([user] if user else []) + [b for b in CANDIDATES if b != user]
    for backend in order:
        if probe(backend):
            return backend
    return None


def ensure_backend() -> str:
    """Choose a working backend and set MUJOCO_GL (before mujoco is imported). Raises RenderError.

    If mujoco is already imported, its backend is kept (it cannot change in this process)."""
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    backend = choose_backend()
    if backend is None:
        tried = ", ".join(dict.fromkeys(([os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else [])
                                        + list(CANDIDATES)))
        raise RenderError(f"no OpenGL backend works for offscreen rendering (tried MUJOCO_GL={tried}); {INSTALL_HINT}")
    os.environ["MUJOCO_GL"] = backend
    if backend in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend


def ensure_ffmpeg():
    """The imageio_ffmpeg module with a usable ffmpeg binary, or RenderError naming the install."""
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError) as exc:
        raise RenderError(f"writing MP4 needs ffmpeg ({exc}); {FFMPEG_HINT}") from None
    return imageio_ffmpeg


def check_display() -> None:
    """RenderError unless an interactive window can open (a display on Linux)."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RenderError("--viewer needs a display (no DISPLAY or WAYLAND_DISPLAY is set); render offscreen with "
                          "--video FILE.mp4 instead (or run under xvfb-run)")


def prepare(viewer: bool) -> None:
    """Before mujoco is imported (it picks its GL backend at import): the viewer needs a display
    (:func:`check_display`), offscreen video a GL backend and ffmpeg (:func:`ensure_backend`,
    :func:`ensure_ffmpeg`). RenderError naming what is missing."""
    if viewer:
        check_display()
    else:
        ensure_backend()
        ensure_ffmpeg()


def tracking_camera(data, body_id: int, distance: float = 3.5, azimuth: float = 120.0, elevation: float = -15.0):
    """A free camera looking at a body, for :class:`FrameRenderer` (lookat updated per frame)."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance = distance
    cam.azimuth = azimuth
    cam.elevation = elevation
    cam.lookat[:] = data.xpos[body_id]
    return cam


def offscreen_renderer(model, width: int, height: int, max_geom: int = 10000):
    """A ``mujoco.Renderer`` of ``width`` x ``height`` (the model's offscreen buffer enlarged to fit),
    or RenderError naming what to install when no GL context can be made."""
    import mujoco

    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
    try:
        return mujoco.Renderer(model, height=int(height), width=int(width), max_geom=max_geom)
    except Exception as exc:  # noqa: BLE001  (mujoco raises bare Exceptions for GL failures)
        raise RenderError(f"no offscreen GL context for MuJoCo (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}; "
                          f"{INSTALL_HINT}") from None


def open_viewer(model, data):
    """The interactive passive viewer on ``model`` / ``data`` (a context manager), or RenderError
    without a display."""
    check_display()
    import mujoco.viewer

    return mujoco.viewer.launch_passive(model, data)


class CrowdCamera:
    """A free camera on the centre of a crowd: the centre low-passed from frame to frame
    (``smoothing`` of the new centre each frame), the distance backing off with the crowd's spread
    (``1.6 spread + 3 m``, at least ``min_distance``); a lone character counts as ``lone_spread``."""

    def __init__(self, elevation: float = -30.0, azimuth: float = 120.0, min_distance: float = 4.0,
                 lone_spread: float = 1.0, height: float = 0.8, smoothing: float = 0.1):
        import mujoco

        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.elevation = elevation
        self.camera.azimuth = azimuth
        self.min_distance, self.lone_spread, self.height, self.smoothing = min_distance, lone_spread, height, smoothing
        self.centre = None

    def follow(self, roots):
        """Aim at the roots (n, 3) [m] of this frame; returns the ``mujoco.MjvCamera``."""
        roots = np.asarray(roots, dtype=float)
        c = roots.mean(0)
        self.centre = c if self.centre is None else (1.0 - self.smoothing) * self.centre + self.smoothing * c
        spread = float(np.max(np.linalg.norm(roots[:, :2] - c[:2], axis=1))) if len(roots) > 1 else self.lone_spread
        self.camera.lookat[:] = [self.centre[0], self.centre[1], self.height]
        self.camera.distance = max(self.min_distance, 1.6 * spread + 3.0)
        return self.camera


class VideoWriter:
    """Frames (H, W, 3) uint8 -> an MP4 at ``fps``; the file appears only on :meth:`close` after success.

    Use as a context manager: an exception inside the block deletes the partial file."""

    def __init__(self, path: str | Path, size: tuple[int, int], fps: float):
        ffmpeg = ensure_ffmpeg()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".part.mp4", dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp)
        self.n_frames = 0
        self._writer = ffmpeg.write_frames(str(self._tmp), size, fps=fps, macro_block_size=8, quality=7)
        self._writer.send(None)

    def send(self, frame) -> None:
        self._writer.send(frame.tobytes())
        self.n_frames += 1

    def close(self, ok: bool = True) -> None:
        try:
            self._writer.close()
        finally:
            if ok and self.n_frames > 0:
                os.chmod(self._tmp, 0o666 & ~_umask())  # mkstemp makes it private
                os.replace(self._tmp, self.path)
            elif self._tmp.exists():
                self._tmp.unlink()

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(ok=exc_type is None)


class FrameRenderer:
    """An offscreen ``mujoco.Renderer`` following a body; closed explicitly (context manager)."""

    def __init__(self, model, data, body_id: int, size: tuple[int, int], height: float = 0.8):
        w, h = size
        self.data, self.body_id, self.height = data, body_id, height
        self.renderer = offscreen_renderer(model, w, h)
        self.camera = tracking_camera(data, body_id)

    def render(self):
        self.camera.lookat[:] = self.data.xpos[self.body_id]
        self.camera.lookat[2] = self.height
        self.renderer.update_scene(self.data, camera=self.camera)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> "FrameRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def walker_video(walker, path, size_text: str, fps: int, character: int = 0):
    """A tracking-camera MP4 of one physics walker's ``character`` at ``path``: yields the callback to call with
    the walker after every tick (it renders every ``1 / (fps dt)``-th tick)."""
    size = parse_size(size_text)
    every = max(1, int(round(1.0 / (fps * walker.dt))))
    with VideoWriter(path, size, fps) as video, \
            FrameRenderer(walker.model, walker.data, walker.idx[character].body["pelvis"], size) as frames:
        def frame(wk):
            if wk.ticks % every == 0:
                video.send(frames.render())

        yield frame


def parse_size(text: str) -> tuple[int, int]:
    """``"480x360"`` -> (480, 360); ValueError naming the option otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 480x360") from None
    if w < 16 or h < 16 or w % 8 or h % 8:
        raise ValueError(f"--size {text!r}: width and height must be multiples of 8, at least 16")
    return w, h


# ---------------------------------------------------------------------------------------------
# recorded kinematic crowd runs: capsule skeletons over a floor with the static columns

SKELETON_RADIUS = 0.045  # capsule radius of a bone [m]
HEAD_RADIUS = 0.1  # [m]
COLUMN_HEIGHT = 3.0  # [m]


def _crowd_scene(columns, column_radius: float = 0.3):
    """A MuJoCo model built with MjSpec: floor, light and the static columns (no characters: their
    skeletons are drawn as scene geoms each frame, so no physics is stepped)."""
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
        g.size = [column_radius, COLUMN_HEIGHT / 2.0, 0.0]
        g.pos = [float(x), float(y), COLUMN_HEIGHT / 2.0]
        g.rgba = [0.8, 0.75, 0.65, 1.0]
    return spec.compile()


def character_colours(n: int):
    """(n, 4) float32 RGBA: one hue per character around the colour circle."""
    hue = np.arange(n) / max(n, 1)
    return np.stack([0.5 + 0.4 * np.cos(TWO_PI * hue), 0.5 + 0.4 * np.cos(TWO_PI * (hue - 1 / 3)),
                     0.5 + 0.4 * np.cos(TWO_PI * (hue - 2 / 3)), np.ones(n)], 1).astype(np.float32)


def _draw_skeletons(scn, points, bones, rgba, head: int | None) -> None:
    """Append capsule bones (and a head sphere at point ``head``) of every character to ``scn``."""
    import mujoco

    ia, ib = bones[:, 0], bones[:, 1]
    for i in range(points.shape[0]):
        for a, b in zip(points[i, ia], points[i, ib]):
            if scn.ngeom >= scn.maxgeom:
                return
            g = scn.geoms[scn.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9), rgba[i])
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, SKELETON_RADIUS, a, b)
            scn.ngeom += 1
        if head is not None and scn.ngeom < scn.maxgeom:
            g = scn.geoms[scn.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([HEAD_RADIUS, 0.0, 0.0]), points[i, head],
                                np.eye(3).ravel(), rgba[i])
            scn.ngeom += 1


def _recorded(result):
    if result.points is None:
        raise RenderError(f"scenario {result.name!r}: the run has no recorded skeletons: run_scenario(..., record=True)")
    return np.asarray(result.bones, dtype=np.int64).reshape(-1, 2)


def _frame_step(result, fps: float) -> int:
    return max(1, int(round(1.0 / (fps * result.dt))))


def scenario_frames(result, fps: float = 30, size: tuple[int, int] = (640, 360)):
    """Yield RGB frames (height, width, 3) uint8 of a recorded kinematic run (``result.points``
    (T, n, P, 3) [m], ``result.bones`` (B, 2) point indices, ``result.head`` the head point,
    ``result.columns``, ``result.dt``): capsule skeletons of every character over the floor, the
    camera following the crowd's centre."""
    ensure_backend()
    import mujoco

    bones = _recorded(result)
    pts = result.points  # (T, n, P, 3)
    model = _crowd_scene(result.columns)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = pts.shape[1]
    renderer = offscreen_renderer(model, size[0], size[1], max_geom=model.ngeom + n * (len(bones) + 1) + 16)
    rgba = character_colours(n)
    camera = CrowdCamera()
    try:
        for k in range(0, len(pts), _frame_step(result, fps)):
            p = pts[k].astype(float)  # (n, P, 3)
            renderer.update_scene(data, camera=camera.follow(p[:, 0]))
            _draw_skeletons(renderer.scene, p, bones, rgba, result.head)
            yield renderer.render()
    finally:
        renderer.close()


def scenario_video(result, path, fps: float = 30, size: tuple[int, int] = (640, 360)) -> dict:
    """Write a recorded kinematic run to an MP4 (:class:`VideoWriter`, tqdm progress bar). Returns
    {"path", "frames", "fps", "width", "height"}."""
    from tqdm import tqdm

    _recorded(result)
    ensure_ffmpeg()
    step = _frame_step(result, fps)
    total = (len(result.points) + step - 1) // step
    with VideoWriter(path, size, fps) as video:
        for frame in tqdm(scenario_frames(result, fps, size), total=total, desc=f"video {Path(path).name}",
                          unit="frame"):
            video.send(frame)
    return {"path": str(path), "frames": video.n_frames, "fps": fps, "width": size[0], "height": size[1]}


def scenario_viewer(result) -> None:
    """Replay a recorded kinematic run in the interactive viewer (RenderError without a display)."""
    import time

    import mujoco

    bones = _recorded(result)
    pts = result.points
    model = _crowd_scene(result.columns)
    data = mujoco.MjData(model)
    rgba = np.tile(np.array([0.3, 0.5, 0.8, 1.0], np.float32), (pts.shape[1], 1))
    with open_viewer(model, data) as v:
        for k in range(len(pts)):
            if not v.is_running():
                break
            v.user_scn.ngeom = 0
            _draw_skeletons(v.user_scn, pts[k].astype(float), bones, rgba, None)
            v.sync()
            time.sleep(result.dt)
