"""Offscreen rendering and the viewer, in one place (called from the CLI; no controller imports it).

MuJoCo picks its OpenGL backend when ``mujoco`` is first imported (``MUJOCO_GL``), so the
backend is chosen before that, by probing each candidate in a subprocess: the user's
``MUJOCO_GL`` if set, else ``egl``, else ``osmesa``. :func:`ensure_backend` sets the one that
works (or raises :class:`RenderError` naming what to install). :class:`VideoWriter` writes an
MP4 (imageio-ffmpeg) to a temporary file and moves it into place only when every frame is
written, so a failure never leaves a broken video behind.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import tempfile
from pathlib import Path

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
    """Rendering cannot start (no GL backend, no ffmpeg, no display); the message says what to install."""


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
        import mujoco

        w, h = size
        self.data, self.body_id, self.height = data, body_id, height
        self.renderer = mujoco.Renderer(model, height=h, width=w)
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


def parse_size(text: str) -> tuple[int, int]:
    """``"480x360"`` -> (480, 360); ValueError naming the option otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 480x360") from None
    if w < 16 or h < 16 or w % 8 or h % 8:
        raise ValueError(f"--size {text!r}: width and height must be multiples of 8, at least 16")
    return w, h
