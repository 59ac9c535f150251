"""Generated motion on our skeleton -> a BVH file (written with the ``bvhio`` library).

This is how animators take a generated walk or crowd into Blender or Maya. The skeleton is the
MuJoCo humanoid's (``mjcf/humanoid.xml``; :data:`HUMANOID_OFFSETS`, checked against the
compiled model by the tests): a ROOT ``pelvis`` with position and rotation channels, one BVH
joint per joint of ours (named as ours: ``chest``, ``neck``, ``right_hip``, ``right_knee``,
``right_ankle``, ...), plus leaf joints ``head``, ``right_hand``, ``left_hand``, ``right_toe``,
``left_toe`` (no motion), 18 joints in all.

Frames: the file is Y-up (the BVH custom; x forward, y up, z to the character's right), lengths
in metres. A spherical joint's hinges ``(y, x, z)`` (:data:`mocap.HINGES`, intrinsic
``Ry Rx Rz`` in our Z-up frame) are exactly the channels ``Zrotation Xrotation Yrotation`` =
``(-y, x, z)`` in the Y-up frame (degrees); a knee or elbow angle (about our ``-y``) is its
``Zrotation``. So the file carries our hinge angles without any Euler re-decomposition, and
:func:`synergait.learning.clips.resolve_clip` (rig "synergait") reads them back exactly.

Crowds: one file per character (``walk_c0.bvh``, ``walk_c1.bvh``...: :func:`crowd_paths`),
each character's root in world coordinates, so importing all files places the crowd as it was.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import mocap
from .errors import LearningError, ShapeError


class ExportError(LearningError):
    """A BVH export that cannot be written (names the file)."""


# (joint, parent, offset from the parent joint [m], Z-up) at our zero pose: body positions of
# mjcf/humanoid.xml; leaves at the head's top, the hands' centres and the toes' front.
HUMANOID_OFFSETS: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("pelvis", None, (0.0, 0.0, 0.88)),
    ("chest", "pelvis", (0.0, 0.0, 0.236)),
    ("neck", "chest", (0.0, 0.0, 0.224)),
    ("head", "neck", (0.0, 0.0, 0.275)),
    ("right_shoulder", "chest", (-0.024, -0.183, 0.244)),
    ("right_elbow", "right_shoulder", (0.0, 0.0, -0.274)),
    ("right_hand", "right_elbow", (0.0, 0.0, -0.259)),
    ("left_shoulder", "chest", (-0.024, 0.183, 0.244)),
    ("left_elbow", "left_shoulder", (0.0, 0.0, -0.274)),
    ("left_hand", "left_elbow", (0.0, 0.0, -0.259)),
    ("right_hip", "pelvis", (0.0, -0.085, 0.0)),
    ("right_knee", "right_hip", (0.0, 0.0, -0.421)),
    ("right_ankle", "right_knee", (0.0, 0.0, -0.410)),
    ("right_toe", "right_ankle", (0.1335, 0.0, -0.05)),
    ("left_hip", "pelvis", (0.0, 0.085, 0.0)),
    ("left_knee", "left_hip", (0.0, 0.0, -0.421)),
    ("left_ankle", "left_knee", (0.0, 0.0, -0.410)),
    ("left_toe", "left_ankle", (0.1335, 0.0, -0.05)),
)
ZUP_TO_YUP = mocap.YUP_TO_ZUP.T
_ROT = ["Zrotation", "Xrotation", "Yrotation"]


def crowd_paths(path: str | Path, n: int) -> list[Path]:
    """One file per character: ``path`` itself for one character, else ``<stem>_c<k><suffix>``."""
    path = Path(path)
    if n == 1:
        return [path]
    return [path.with_name(f"{path.stem}_c{k}{path.suffix}") for k in range(n)]


def _joint_channels(hinges: np.ndarray) -> dict[str, np.ndarray]:
    """Per exported joint its (T, 3) Z, X, Y rotation channels [deg] from hinges (T, H)."""
    out: dict[str, np.ndarray] = {}
    col = 0
    for name, kind in mocap.SKELETON:
        if kind == "spherical":
            y, x, z = hinges[:, col], hinges[:, col + 1], hinges[:, col + 2]
            out[name] = np.degrees(np.stack([-y, x, z], axis=1))
            col += 3
        else:
            out[name] = np.degrees(np.stack([hinges[:, col], 0 * hinges[:, col], 0 * hinges[:, col]], axis=1))
            col += 1
    return out


def write_bvh(path: str | Path, hinges: np.ndarray, root_pos: np.ndarray, root_quat: np.ndarray,
              frame_time: float) -> Path:
    """Write generated motion to ``path`` (see the module notes).

    hinges: (T, H) [rad] in :data:`mocap.HINGES` order; root_pos: (T, 3) [m] and root_quat:
    (T, 4) w-first, Z-up world; frame_time [s]. Written to a temporary file first and moved to
    ``path`` on success (no partial file is left behind). Returns the path."""
    import bvhio
    import glm
    from SpatialTransform import Pose

    hinges = np.asarray(hinges, dtype=float)
    root_pos = np.asarray(root_pos, dtype=float)
    root_quat = np.asarray(root_quat, dtype=float)
    T = hinges.shape[0]
    if hinges.shape != (T, len(mocap.HINGES)) or root_pos.shape != (T, 3) or root_quat.shape != (T, 4) or T < 1:
        raise ShapeError(f"{path}: expected hinges (T, {len(mocap.HINGES)}), root_pos (T, 3), root_quat (T, 4); got "
                         f"{hinges.shape}, {root_pos.shape}, {root_quat.shape}")
    if not frame_time > 0:
        raise ExportError(f"{path}: frame time {frame_time} s is not positive")
    channels = _joint_channels(hinges)
    # root: position and orientation in the Y-up frame
    pos_y = root_pos @ ZUP_TO_YUP.T
    conv = Rotation.from_matrix(ZUP_TO_YUP)
    rq = Rotation.from_quat(np.concatenate([root_quat[:, 1:], root_quat[:, :1]], axis=1))
    root_rot = conv * rq * conv.inv()
    root_xyzw = root_rot.as_quat()

    def euler_quat(zxy_deg: np.ndarray) -> np.ndarray:
        return Rotation.from_euler("ZXY", zxy_deg, degrees=True).as_quat()  # intrinsic z, x, y

    joints: dict[str, bvhio.BvhJoint] = {}
    for name, parent, offset in HUMANOID_OFFSETS:
        off = np.asarray(offset) @ ZUP_TO_YUP.T if parent is not None else np.zeros(3)
        j = bvhio.BvhJoint(name, glm.vec3(*off))
        j.Channels = (["Xposition", "Yposition", "Zposition"] if parent is None else []) + list(_ROT)
        if parent is None:
            xyzw = root_xyzw
            positions = pos_y  # the root joint has OFFSET 0; its channels are its world position
        else:
            xyzw = euler_quat(channels[name]) if name in channels else np.tile([0.0, 0.0, 0.0, 1.0], (T, 1))
            positions = np.tile(off, (T, 1))
        j.Keyframes = [Pose(glm.vec3(*p), glm.quat(q[3], q[0], q[1], q[2])) for p, q in zip(positions, xyzw)]
        j.EndSite = glm.vec3(0.0, 0.05, 0.0)
        joints[name] = j
        if parent is not None:
            joints[parent].Children.append(j)
    root = joints["pelvis"]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".bvh.part", dir=path.parent)
    os.close(fd)
    try:
        bvhio.writeBvh(tmp, bvhio.BvhContainer(root, T, float(frame_time)), percision=9)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
