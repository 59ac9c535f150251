"""Free MuJoCo cameras for offscreen videos and viewers (library level: used by ``synergait play
--physics --video`` and by the physics crowd's videos)."""

from __future__ import annotations


def follow_camera(model, data, body_id: int, distance: float = 3.5, azimuth: float = 120.0,
                  elevation: float = -15.0):
    """A free camera looking at body ``body_id``'s position (the caller moves ``lookat`` to follow)."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance = distance
    cam.azimuth = azimuth
    cam.elevation = elevation
    cam.lookat[:] = data.xpos[body_id]
    return cam
