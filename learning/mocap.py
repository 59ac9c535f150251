"""Motion-capture clips: loading, axis-angle channels, sign-flip removal, resampling, hinge targets.

Conventions (used by every other module):

* World and joint frames are **Z-up**: x forward, y to the character's left, z up. The shipped
  DeepMimic clips are Y-up (x forward, y up, z right); :data:`YUP_TO_ZUP` maps a Y-up vector to
  Z-up (``x' = x, y' = -z, z' = y``, a proper rotation) and rotations are conjugated by it.
* The skeleton is the shipped clips' 12 joints in the clips' order (:data:`JOINTS`): 8 spherical
  joints give 3 axis-angle channels each (``<joint>_x``, ``_y``, ``_z``: the exponential-map
  vector in the parent frame, Z-up), 4 revolute joints (knees, elbows) give one angle each.
  28 channels in all (:data:`CHANNELS`).
* Revolute joints rotate about the lateral axis. The clips' knee/elbow angle is a rotation
  about Y-up +z (to the right), i.e. about Z-up -y: a hinge with axis ``(0, -1, 0)`` reproduces
  it, and a negative knee angle is flexion.
* Hinge targets for the MuJoCo humanoid: each spherical joint becomes three hinges in the body
  in the order **y, x, z** (pitch, roll, yaw; intrinsic, so ``R = Ry(a) Rx(b) Rz(c)``), named
  ``<joint>_y``, ``<joint>_x``, ``<joint>_z``; revolute joints are one hinge ``<joint>`` with axis
  ``(0, -1, 0)``. Roll sits in the middle because it stays small in gait, which keeps the
  decomposition far from gimbal lock. :data:`HINGES` lists them in this order.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from synergait.angles import TWO_PI, wrap

from .errors import (
    EmptyClipError,
    FrameTimeError,
    MalformedClipError,
    NonFiniteValueError,
    UnknownJointError,
)

# (name, kind) in the order of the DeepMimic frame layout.
SKELETON: tuple[tuple[str, str], ...] = (
    ("chest", "spherical"),
    ("neck", "spherical"),
    ("right_hip", "spherical"),
    ("right_knee", "revolute"),
    ("right_ankle", "spherical"),
    ("right_shoulder", "spherical"),
    ("right_elbow", "revolute"),
    ("left_hip", "spherical"),
    ("left_knee", "revolute"),
    ("left_ankle", "spherical"),
    ("left_shoulder", "spherical"),
    ("left_elbow", "revolute"),
)
JOINTS: tuple[str, ...] = tuple(name for name, _ in SKELETON)
JOINT_KINDS: dict[str, str] = dict(SKELETON)

SPHERICAL_AXES = ("x", "y", "z")  # axis-angle channel order
HINGE_ORDER = ("y", "x", "z")  # hinge order inside a MuJoCo body (intrinsic Euler "YXZ")
REVOLUTE_AXIS_ZUP = np.array([0.0, -1.0, 0.0])

YUP_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def channel_names(joints=SKELETON) -> tuple[str, ...]:
    names: list[str] = []
    for name, kind in joints:
        names.extend(f"{name}_{a}" for a in SPHERICAL_AXES) if kind == "spherical" else names.append(name)
    return tuple(names)


def hinge_names(joints=SKELETON) -> tuple[str, ...]:
    names: list[str] = []
    for name, kind in joints:
        names.extend(f"{name}_{a}" for a in HINGE_ORDER) if kind == "spherical" else names.append(name)
    return tuple(names)


CHANNELS: tuple[str, ...] = channel_names()
HINGES: tuple[str, ...] = hinge_names()

SHIPPED_GAITS: tuple[str, ...] = ("walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1")
SHIPPED_ONE_SHOTS: tuple[str, ...] = ("punch", "kick")

_DEEPMIMIC_WIDTHS = {"spherical": 4, "revolute": 1}
DEEPMIMIC_FRAME_WIDTH = 1 + 3 + 4 + sum(_DEEPMIMIC_WIDTHS[k] for _, k in SKELETON)  # 44


@dataclass(frozen=True)
class Clip:
    """One motion-capture clip as joint-angle channels.

    angles: array (T, D) [rad], axis-angle per spherical joint (3 channels) and one angle per
        revolute joint, continuous in time (sign flips removed), Z-up parent frames.
    root_pos: array (T, 3) [m], Z-up world.  root_quat: array (T, 4), w-first, Z-up world.
    dt: frame time [s].  loops: True for a periodic clip whose T frames are one cycle (frame T
        would equal frame 0).  joints: ((name, kind), ...) for the channel layout.
    cycle_root_delta: for loops, root displacement over one cycle, array (3,) [m] and yaw change
        [rad] (the pose after the last frame is the first pose moved by this).
    """

    name: str
    dt: float
    joints: tuple[tuple[str, str], ...]
    angles: np.ndarray
    root_pos: np.ndarray
    root_quat: np.ndarray
    loops: bool
    source: str = ""
    cycle_root_delta: np.ndarray = field(default_factory=lambda: np.zeros(3))
    cycle_yaw_delta: float = 0.0
    loop_residual_rad: float = 0.0

    @property
    def n_frames(self) -> int:
        return int(self.angles.shape[0])

    @property
    def duration(self) -> float:
        """Length [s]: one period for a looping clip, first to last frame otherwise."""
        return self.n_frames * self.dt if self.loops else (self.n_frames - 1) * self.dt

    @property
    def channels(self) -> tuple[str, ...]:
        return channel_names(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.joints)

    @property
    def mean_speed(self) -> float:
        """Horizontal root speed over one cycle [m/s] (looping clips), else over the clip."""
        if self.loops:
            return float(np.linalg.norm(self.cycle_root_delta[:2]) / self.duration)
        return float(np.linalg.norm(self.root_pos[-1, :2] - self.root_pos[0, :2]) / max(self.duration, 1e-12))

    @property
    def path_speed(self) -> float:
        """Horizontal root path length per second [m/s] over one cycle (looping clips; back to the
        first frame moved by the cycle's displacement), else over the clip. A turning clip's chord
        (:attr:`mean_speed`) is shorter than the arc it walks; this is the arc, sway included, as the
        physics walker's ``path_speed_mps`` measures its pelvis."""
        xy = self.root_pos[:, :2]
        if self.loops:
            xy = np.vstack([xy, xy[:1] + self.cycle_root_delta[:2]])
        return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum() / max(self.duration, 1e-12))

    def channel_index(self, channel: str) -> int:
        try:
            return self.channels.index(channel)
        except ValueError:
            raise UnknownJointError(f"clip {self.name!r}: no channel {channel!r} (has {', '.join(self.channels)})") from None


# ---------------------------------------------------------------------------------------------
# rotations


def quat_to_zup(quat_wxyz: np.ndarray) -> np.ndarray:
    """Y-up quaternions (..., 4) w-first -> the same rotations written in the Z-up frame."""
    out = np.array(quat_wxyz, dtype=float, copy=True)
    out[..., 1:] = out[..., 1:] @ YUP_TO_ZUP.T
    return out


def continuous_quaternions(quat_wxyz: np.ndarray) -> np.ndarray:
    """Flip signs of quaternions (T, 4) so neighbours lie in the same hemisphere; first has w >= 0."""
    q = np.array(quat_wxyz, dtype=float, copy=True)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    if q[0, 0] < 0:
        q[0] = -q[0]
    for t in range(1, len(q)):
        if np.dot(q[t], q[t - 1]) < 0:
            q[t] = -q[t]
    return q


def quat_to_axis_angle(quat_wxyz: np.ndarray) -> np.ndarray:
    """Quaternions (T, 4) w-first -> axis-angle vectors (T, 3) [rad] without sign flips.

    The first frame gets the canonical vector (angle in [0, pi]); later frames get, of the
    vectors ``(theta + 2 pi k) n`` that describe their rotation, the one that continues the
    previous frame's. So a rotation that turns past pi keeps its axis and runs on past pi (and
    past 2 pi) instead of jumping to the opposite axis: the 2 pi ambiguity of SEED-DIGEST
    section 1 removed. (Canonical angle and axis per frame; the axis orientation is flipped
    wherever it reverses between frames, and the signed angle along it unwrapped.)
    """
    q = np.array(quat_wxyz, dtype=float, copy=True)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    v = q[:, 1:] * np.where(q[:, :1] < 0, -1.0, 1.0)
    s = np.linalg.norm(v, axis=1)
    angle = 2.0 * np.arctan2(s, np.abs(q[:, 0]))  # canonical, [0, pi]
    # angle / sin(angle/2) -> 2 as s -> 0
    base = v * np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 2.0)[:, None]
    if len(q) < 2:
        return base
    # unit axes; where the angle is ~0 the axis is free: carry the last defined one forward
    defined = angle > 1e-9
    axis = np.zeros_like(base)
    axis[defined] = base[defined] / angle[defined, None]
    if not defined.any():
        return base
    last = np.where(defined, np.arange(len(q)), 0)
    np.maximum.accumulate(last, out=last)
    first = int(np.argmax(defined))
    last[:first] = first
    axis = axis[last]
    flips = np.r_[1.0, np.where(np.sum(axis[1:] * axis[:-1], axis=1) < 0, -1.0, 1.0)]
    sigma = np.cumprod(flips)
    signed = sigma * angle
    shift = np.unwrap(signed) - signed  # multiples of 2 pi
    return base + (shift * sigma)[:, None] * axis


def axis_angle_to_quat(rotvec: np.ndarray) -> np.ndarray:
    """Axis-angle (..., 3) -> quaternions (..., 4) w-first."""
    xyzw = Rotation.from_rotvec(np.reshape(rotvec, (-1, 3))).as_quat()
    return np.reshape(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1), np.shape(rotvec)[:-1] + (4,))


def yaw_of(quat_wxyz: np.ndarray) -> np.ndarray:
    """Heading angle [rad] of Z-up orientations (..., 4): rotation of the body x axis about z."""
    q = np.asarray(quat_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# ---------------------------------------------------------------------------------------------
# loading


def _check_finite(path: str, frames: np.ndarray) -> None:
    bad = ~np.isfinite(frames)
    if bad.any():
        t, col = np.argwhere(bad)[0]
        raise NonFiniteValueError(f"{path}: frame {t}: value {col} is {frames[t, col]} (NaN or infinity)")


def _frame_time(path: str, durations: np.ndarray) -> float:
    """Frame time from per-frame durations; DeepMimic's last frame may have duration 0."""
    body = durations[:-1] if len(durations) > 1 else durations
    bad = np.flatnonzero(~(body > 0))
    if bad.size:
        raise FrameTimeError(f"{path}: frame {bad[0]}: frame time {body[bad[0]]} s is not positive")
    if durations[-1] < 0:
        raise FrameTimeError(f"{path}: frame {len(durations) - 1}: frame time {durations[-1]} s is negative")
    dt = float(np.median(body))
    spread = np.abs(body - dt).max() / dt
    if spread > 0.01:
        t = int(np.argmax(np.abs(body - dt)))
        raise FrameTimeError(f"{path}: frame {t}: frame time {body[t]} s differs from the clip's {dt} s by "
                             f"{spread:.0%}; non-uniform frame times are not supported")
    return dt


def load_deepmimic(path: str | Path, name: str | None = None, loops: bool | None = None) -> Clip:
    """Load a DeepMimic JSON clip (the shipped format, see PROVENANCE.md) into the 12-joint layout.

    A looping clip ("Loop": "wrap") stores the cycle's end pose as its last frame; it is used to
    close the loop: the seam mismatch is spread linearly over the cycle (reported as
    ``loop_residual_rad``) and the last frame dropped, so the T-1 frames left are one period.
    """
    path = str(path)
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError as exc:
        raise MalformedClipError(f"{path}: not a text file ({exc})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MalformedClipError(f"{path}: not valid JSON (truncated or not a DeepMimic clip): "
                                 f"{exc.msg} at line {exc.lineno} column {exc.colno}") from None
    if not isinstance(doc, dict) or "Frames" not in doc:
        raise MalformedClipError(f"{path}: no 'Frames' list (not a DeepMimic clip)")
    raw = doc["Frames"]
    if not isinstance(raw, list) or len(raw) == 0:
        raise EmptyClipError(f"{path}: the clip has no frames")
    for t, frame in enumerate(raw):
        if not isinstance(frame, list) or len(frame) != DEEPMIMIC_FRAME_WIDTH:
            got = len(frame) if isinstance(frame, list) else type(frame).__name__
            raise MalformedClipError(f"{path}: frame {t}: expected {DEEPMIMIC_FRAME_WIDTH} values, got {got}")
        for col, value in enumerate(frame):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise MalformedClipError(f"{path}: frame {t}: value {col} is {value!r}, not a number")
    frames = np.asarray(raw, dtype=float)
    _check_finite(path, frames)
    loop_flag = doc.get("Loop", "none")
    if loops is None:
        if loop_flag not in ("wrap", "none", "clamp"):
            raise MalformedClipError(f"{path}: unknown Loop mode {loop_flag!r} (expected 'wrap', 'none' or 'clamp')")
        loops = loop_flag == "wrap"
    min_frames = 3 if loops else 2
    if len(frames) < min_frames:
        raise EmptyClipError(f"{path}: {len(frames)} frame(s); a {'looping' if loops else 'one-shot'} clip "
                             f"needs at least {min_frames}")
    dt = _frame_time(path, frames[:, 0])

    root_pos = frames[:, 1:4] @ YUP_TO_ZUP.T
    root_quat = continuous_quaternions(quat_to_zup(frames[:, 4:8]))
    columns: list[np.ndarray] = []
    col = 8
    for joint, kind in SKELETON:
        width = _DEEPMIMIC_WIDTHS[kind]
        block = frames[:, col:col + width]
        if kind == "spherical":
            norms = np.linalg.norm(block, axis=1)
            bad = np.flatnonzero(norms < 1e-6)
            if bad.size:
                raise MalformedClipError(f"{path}: frame {bad[0]}: joint {joint!r} has a zero quaternion")
            columns.append(quat_to_axis_angle(quat_to_zup(block)))
        else:
            columns.append(block)
        col += width
    angles = np.concatenate(columns, axis=1)
    clip_name = name or Path(path).stem
    return _finish_clip(clip_name, dt, SKELETON, angles, root_pos, root_quat, loops, path)


def _finish_clip(name, dt, joints, angles, root_pos, root_quat, loops, source) -> Clip:
    if not loops:
        return Clip(name, dt, tuple(joints), angles, root_pos, root_quat, False, source)
    end_angles = angles[-1]
    mismatch = end_angles - angles[0]
    ramp = np.linspace(0.0, 1.0, len(angles))[:, None]
    closed = angles - ramp * mismatch
    delta = root_pos[-1] - root_pos[0]
    yaw = yaw_of(root_quat)
    yaw_delta = wrap(float(yaw[-1] - yaw[0]))
    return Clip(name, dt, tuple(joints), closed[:-1].copy(), root_pos[:-1].copy(), root_quat[:-1].copy(), True,
                source, cycle_root_delta=delta, cycle_yaw_delta=yaw_delta,
                loop_residual_rad=float(np.abs(mismatch).max()))


def load_clip(path: str | Path, **kwargs) -> Clip:
    """Load a shipped clip by name (``"walk"``) or a DeepMimic JSON file.

    BVH files go through :func:`synergait.learning.clips.resolve_clip` (rig detection, units,
    cycles); this module stays below :mod:`bvh` in the import graph."""
    from synergait.paths import resolve_clip

    if str(path).lower().endswith(".bvh"):
        raise MalformedClipError(f"{path}: a BVH file; load it with synergait.learning.clips.resolve_clip "
                                 f"(or learning.bvh.load_bvh)")
    return load_deepmimic(resolve_clip(path), **kwargs)


def shipped_clip(name: str) -> Clip:
    """One of the clips shipped in ``synergait/data/mocap`` by name."""
    from synergait.paths import MOCAP_DIR

    path = MOCAP_DIR / f"{name}.txt"
    if not path.is_file():
        shipped = sorted(p.stem for p in MOCAP_DIR.glob("*.txt"))
        raise FileNotFoundError(f"no shipped clip {name!r} (shipped: {', '.join(shipped)})")
    return load_deepmimic(path)


# ---------------------------------------------------------------------------------------------
# resampling and tiling


def resample(clip: Clip, n_frames: int) -> Clip:
    """The clip resampled to ``n_frames`` frames over the same duration (angles: cubic, periodic
    spline for loops; root: linear position, yaw kept by slerp). Returns a new clip."""
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Slerp

    if n_frames < 2:
        raise ValueError(f"clip {clip.name!r}: cannot resample to {n_frames} frames")
    T = clip.n_frames
    if clip.loops:
        t_old = np.arange(T + 1) * clip.dt
        period = T * clip.dt
        ang = np.vstack([clip.angles, clip.angles[:1]])
        spline = CubicSpline(t_old, ang, axis=0, bc_type="periodic")
        new_dt = period / n_frames
        t_new = np.arange(n_frames) * new_dt
        pos_old = np.vstack([clip.root_pos, clip.root_pos[:1] + clip.cycle_root_delta])
        root_pos = np.stack([np.interp(t_new, t_old, pos_old[:, k]) for k in range(3)], axis=1)
        t_rot, quats = t_old[:-1], clip.root_quat
    else:
        t_old = np.arange(T) * clip.dt
        new_dt = clip.duration / (n_frames - 1)
        t_new = np.clip(np.arange(n_frames) * new_dt, 0.0, t_old[-1])
        spline = CubicSpline(t_old, clip.angles, axis=0, bc_type="not-a-knot" if T >= 4 else "natural")
        root_pos = np.stack([np.interp(t_new, t_old, clip.root_pos[:, k]) for k in range(3)], axis=1)
        t_rot, quats = t_old, clip.root_quat
    rots = Rotation.from_quat(np.concatenate([quats[:, 1:], quats[:, :1]], axis=1))
    xyzw = Slerp(t_rot, rots)(np.clip(t_new, t_rot[0], t_rot[-1])).as_quat()
    root_quat = continuous_quaternions(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1))
    return replace(clip, dt=float(new_dt), angles=spline(t_new), root_pos=root_pos, root_quat=root_quat)


def tile(clip: Clip, n_cycles: int) -> Clip:
    """A looping clip repeated ``n_cycles`` times (root advanced by the cycle displacement).

    The result is still one looping clip of ``n_cycles`` periods."""
    if not clip.loops:
        raise ValueError(f"clip {clip.name!r} is a one-shot clip; only looping clips can be tiled")
    if n_cycles < 1:
        raise ValueError(f"clip {clip.name!r}: n_cycles must be >= 1, got {n_cycles}")
    angles = np.tile(clip.angles, (n_cycles, 1))
    root_pos = np.concatenate([clip.root_pos + k * clip.cycle_root_delta for k in range(n_cycles)])
    root_quat = np.tile(clip.root_quat, (n_cycles, 1))
    return replace(clip, angles=angles, root_pos=root_pos, root_quat=root_quat,
                   cycle_root_delta=clip.cycle_root_delta * n_cycles)


# ---------------------------------------------------------------------------------------------
# hinge targets for the MuJoCo humanoid


def _continuous_euler(euler: np.ndarray) -> np.ndarray:
    """Intrinsic y-x-z angles (T, 3) -> the same rotations with angles continuous in time.

    Each rotation has two y-x-z solutions, ``(a, b, c)`` and ``(a + pi, pi - b, c + pi)``; scipy
    returns the one with ``|b| <= pi/2``. When the roll ``b`` passes +-pi/2 (e.g. an arm raised
    sideways past horizontal) that choice jumps to the other branch; here each frame takes the
    solution (and the multiple of 2 pi per angle) nearest the previous frame's."""
    out = np.array(euler, dtype=float, copy=True)
    alt = out + np.array([np.pi, 0.0, np.pi])
    alt[:, 1] = np.pi - out[:, 1]
    for t in range(1, len(out)):
        prev = out[t - 1]
        best, best_d = None, np.inf
        for cand in (out[t], alt[t]):
            cand = cand + TWO_PI * np.round((prev - cand) / TWO_PI)
            d = float(np.sum((cand - prev) ** 2))
            if d < best_d:
                best, best_d = cand, d
        out[t] = best
    return out


def channels_to_hinges(angles: np.ndarray, joints=SKELETON, continuous: bool = True) -> np.ndarray:
    """Axis-angle channels (..., D) -> humanoid hinge angles (..., H) [rad] in :data:`HINGES` order.

    Each spherical joint's rotation is decomposed as intrinsic y-x-z Euler angles (the order of
    the three hinges in the MuJoCo body); revolute channels pass through. A single pose (or
    ``continuous=False``) gets the solution with roll in [-pi/2, pi/2] per frame; a time series
    (T, D) is made continuous in time (no 2 pi jumps, and no jump between the two Euler
    solutions when the roll passes +-pi/2, so the roll may then leave [-pi/2, pi/2]; see
    :func:`_continuous_euler`). Exactly at roll +-pi/2 (gimbal lock) scipy warns and splits the
    yaw arbitrarily. The shipped gait clips stay below 30 deg of roll; ``punch`` crosses 90.
    """
    angles = np.asarray(angles, dtype=float)
    lead = angles.shape[:-1]
    flat = angles.reshape(-1, angles.shape[-1])
    out: list[np.ndarray] = []
    col = 0
    for _, kind in joints:
        if kind == "spherical":
            euler = Rotation.from_rotvec(flat[:, col:col + 3]).as_euler("YXZ")  # intrinsic y, x, z
            if angles.ndim == 2 and continuous:
                euler = _continuous_euler(euler)
            out.append(euler)
            col += 3
        else:
            out.append(flat[:, col:col + 1])
            col += 1
    if col != flat.shape[1]:
        raise ValueError(f"expected {col} channels for this skeleton, got {flat.shape[1]}")
    return np.concatenate(out, axis=1).reshape(lead + (-1,))


def hinges_to_channels(hinges: np.ndarray, joints=SKELETON) -> np.ndarray:
    """Inverse of :func:`channels_to_hinges` (up to the 2 pi ambiguity of the rotation vector)."""
    hinges = np.asarray(hinges, dtype=float)
    lead = hinges.shape[:-1]
    flat = hinges.reshape(-1, hinges.shape[-1])
    out: list[np.ndarray] = []
    col = 0
    for _, kind in joints:
        if kind == "spherical":
            out.append(Rotation.from_euler("YXZ", flat[:, col:col + 3]).as_rotvec())
            col += 3
        else:
            out.append(flat[:, col:col + 1])
            col += 1
    return np.concatenate(out, axis=1).reshape(lead + (-1,))


def hinge_targets(clip: Clip) -> np.ndarray:
    """The clip's hinge-angle targets (T, H) [rad] for the MuJoCo humanoid, :data:`HINGES` order."""
    return channels_to_hinges(clip.angles, clip.joints)


def hinge_velocities(clip: Clip) -> np.ndarray:
    """Hinge angular velocities (T, H) [rad/s] by central differences (periodic for loops)."""
    h = hinge_targets(clip)
    if clip.loops:
        return (np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)) / (2.0 * clip.dt)
    return np.gradient(h, clip.dt, axis=0)
