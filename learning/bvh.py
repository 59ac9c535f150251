"""BVH motion capture (CMU, Mixamo, Truebones, ...) -> :class:`~synergait.learning.mocap.Clip`.

The parser is our own (no third-party BVH library). It reads ``HIERARCHY`` (``ROOT`` /
``JOINT`` / ``End Site`` blocks with ``OFFSET`` and ``CHANNELS`` in any order, e.g. CMU's
``Zrotation Yrotation Xrotation``) and ``MOTION`` (``Frames:``, ``Frame Time:``, then one
frame per line).

Conventions and the choices made here (read these before feeding your own files):

* **Rotations.** A joint's rotation channels, in the order the ``CHANNELS`` line lists them,
  are intrinsic Euler angles in degrees: ``Zrotation Xrotation Yrotation`` means
  ``R = Rz(a) Rx(b) Ry(c)`` (scipy ``from_euler("ZXY", ...)``). A joint with fewer than three
  rotation channels uses just those; one without any has no rotation. Position channels (on
  any joint) replace the matching components of its OFFSET: exporters write the joint's local
  position there (the root's OFFSET is then its rest position, not added again).
* **Frames.** The source's up axis (``up="y"``, the BVH default, ``"z"``, ``"x"`` or negated;
  ``up="auto"``: the axis along which the head stands above the ankles over the motion) is
  turned into our Z-up world as :mod:`mocap` does for the shipped clips (:data:`mocap.YUP_TO_ZUP`,
  rotations conjugated by it). ``forward`` says which source axis the character faces in the
  rest pose, and a yaw about the up axis is added so that axis becomes our ``+x``;
  ``forward="auto"`` (default) reads it from the rest pose when the mapping names both hips
  (the lateral axis points from the right hip to the left hip, snapped to the nearest
  horizontal axis), else takes ``"x"``.
* **Lengths.** Root positions are ``position channels * scale`` [m] (OFFSET where a channel is
  missing). ``scale="auto"`` picks the unit of :data:`UNITS` (m, cm, mm, inch, CMU's 1/0.45 inch,
  ...) that gives the leg (hip joint to ankle joint) an adult's length (:func:`detect_unit`);
  the default of :func:`load_bvh` stays ``0.01`` (centimetres).
* **Raw channels** (``mapping=None``): every non-root BVH joint becomes a spherical joint named
  as in the file, its 3 channels the axis-angle vector of its local rotation (Z-up parent
  frame, relative to the BVH rest pose). ``Clip.joints`` is that list in file order; the
  root's rotation and position are ``root_quat`` / ``root_pos``.
* **Mapped channels** (``mapping="auto"`` (rig detection, :mod:`rigs`), a rig family name, a
  TOML mapping file, a dict ``{our_joint: bvh_joint}`` or the presets :data:`CMU_MAPPING`,
  :data:`MIXAMO_MAPPING`): the clip uses the shipped 12-joint layout (:data:`mocap.SKELETON`).
  Each of our segments has a frame ``S = G_bvh(t) C``: the global rotation of the BVH joint
  mapped to it times a constant alignment ``C``; our joint is ``S_parent^-1 S`` (the pelvis
  frame for chest and hips), so BVH joints in between (CMU's ``LowerBack``/``Spine``,
  clavicles, ``LHipJoint``) are folded in. A mapping value ``None`` means "this rig has no such
  joint": its channels stay zero. ``"root"`` picks the BVH joint used as the pelvis (default:
  the file's ROOT).
* **Alignment** (``align``): ``"rest"``: ``C`` is the smallest rotation that turns our rest
  bone direction (chest, neck: up; thighs, shanks, upper arms, forearms: down) into the BVH
  rest bone direction, and a foot's ``C`` follows its shank (z along the rest shank, x towards
  the toe), so a CMU rest pose with splayed legs gives no false ankle roll. ``"motion"``
  (:func:`analyse_bvh`'s default for 30 frames or more): ``C`` is fitted, segment by segment,
  to frames built from the joint positions of the motion (thighs and shanks: bone and knee
  hinge axis; feet: ankle -> toe and that axis, then levelled in stance; upper arms and
  forearms: bone and elbow axis; chest and head: bone and shoulder line; pelvis: hip line and
  spine), which works whatever the rig's rest pose and joint-axis conventions (bones along
  local x, arms-down or T rest poses). ``"none"``: ``C`` = identity (our own export).
* **Feet retargeting** (``legs=IKLegs()``): the legs are solved from where the feet touch the
  ground instead (:func:`_ik_legs`), for characters that walk on it.
* **Revolute joints** (knees, elbows) keep only the signed rotation angle about our lateral
  hinge axis ``(0, -1, 0)`` (the twist of the local rotation about it; other components are
  dropped), as in the shipped clips: a negative knee angle is flexion, a positive elbow angle
  brings the forearm forward.
* **Loops.** BVH has no loop flag: ``loops=None`` means a one-shot clip. ``loops=True`` treats
  the file as one cycle whose last frame repeats the first pose (as DeepMimic ``"wrap"``
  clips do); it closes the loop the same way (see :func:`mocap.load_deepmimic`).
* Sign flips are removed as in :mod:`mocap` (continuous quaternions -> axis-angle).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from synergait.angles import smoothstep

from . import mocap, rigs
from .errors import (
    EmptyClipError,
    FrameTimeError,
    MalformedClipError,
    NonFiniteValueError,
    UnknownJointError,
)

CMU_SCALE = 0.0254 / 0.45  # CMU BVH length unit [m] (CMU mocap FAQ: 1/0.45 inch)

CMU_MAPPING: dict[str, str] = {
    "chest": "Spine1",
    "neck": "Head",
    "right_hip": "RightUpLeg",
    "right_knee": "RightLeg",
    "right_ankle": "RightFoot",
    "right_shoulder": "RightArm",
    "right_elbow": "RightForeArm",
    "left_hip": "LeftUpLeg",
    "left_knee": "LeftLeg",
    "left_ankle": "LeftFoot",
    "left_shoulder": "LeftArm",
    "left_elbow": "LeftForeArm",
}

# Mixamo rigs prefix names with a namespace ("mixamorig:", sometimes "mixamorig1:"); a name not
# found as given is also matched against the file's names with their namespace removed.
MIXAMO_MAPPING: dict[str, str] = {
    "chest": "mixamorig:Spine2",
    "neck": "mixamorig:Head",
    "right_hip": "mixamorig:RightUpLeg",
    "right_knee": "mixamorig:RightLeg",
    "right_ankle": "mixamorig:RightFoot",
    "right_shoulder": "mixamorig:RightArm",
    "right_elbow": "mixamorig:RightForeArm",
    "left_hip": "mixamorig:LeftUpLeg",
    "left_knee": "mixamorig:LeftLeg",
    "left_ankle": "mixamorig:LeftFoot",
    "left_shoulder": "mixamorig:LeftArm",
    "left_elbow": "mixamorig:LeftForeArm",
}

MAPPING_PRESETS: dict[str, dict[str, str]] = {"cmu": CMU_MAPPING, "mixamo": MIXAMO_MAPPING}

# our skeleton's tree (parent of each joint's segment; None = pelvis / root)
PARENTS: dict[str, str | None] = {
    "chest": None, "neck": "chest",
    "right_hip": None, "right_knee": "right_hip", "right_ankle": "right_knee",
    "right_shoulder": "chest", "right_elbow": "right_shoulder",
    "left_hip": None, "left_knee": "left_hip", "left_ankle": "left_knee",
    "left_shoulder": "chest", "left_elbow": "left_shoulder",
}
# our rest bone of each joint's segment: (joint at the bone's far end or None, direction, Z-up)
_UP, _DOWN = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)
REST_BONES: dict[str, tuple[str | None, tuple[float, float, float]] | None] = {
    "chest": ("neck", _UP), "neck": (None, _UP),
    "right_hip": ("right_knee", _DOWN), "right_knee": ("right_ankle", _DOWN), "right_ankle": None,
    "right_shoulder": ("right_elbow", _DOWN), "right_elbow": (None, _DOWN),
    "left_hip": ("left_knee", _DOWN), "left_knee": ("left_ankle", _DOWN), "left_ankle": None,
    "left_shoulder": ("left_elbow", _DOWN), "left_elbow": (None, _DOWN),
}

_FRAMES_RE = re.compile(r"^\s*frames\s*:\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*frame\s+time\s*:\s*(\S+)\s*$", re.IGNORECASE)
_ROTATION_CHANNELS = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}
_POSITION_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}


@dataclass(frozen=True)
class BvhJoint:
    """One joint of a BVH hierarchy. offset: (3,) in file units and axes; channels as written;
    parent: index into the joint list, -1 for the root; end_sites: offsets of its End Sites."""

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]
    end_sites: tuple[np.ndarray, ...] = ()


@dataclass(frozen=True)
class BvhData:
    """A parsed BVH file. frames: array (T, C) of the raw channel values (degrees, file units);
    joint k's channels are columns ``channel_start[k] : channel_start[k] + len(channels)``."""

    path: str
    joints: tuple[BvhJoint, ...]
    frames: np.ndarray
    frame_time: float
    channel_start: tuple[int, ...]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def index(self, name: str) -> int:
        """Index of a joint by name (exact, else ignoring a ``namespace:`` prefix)."""
        names = self.joint_names
        if name in names:
            return names.index(name)
        bare = name.rsplit(":", 1)[-1]
        hits = [k for k, n in enumerate(names) if n.rsplit(":", 1)[-1] == bare]
        if len(hits) == 1:
            return hits[0]
        raise UnknownJointError(f"{self.path}: no joint {name!r} in the BVH hierarchy "
                                f"(joints: {', '.join(names)})")


# ---------------------------------------------------------------------------------------------
# parsing


class _Tokens:
    """Whitespace tokens of the HIERARCHY section with their line numbers."""

    def __init__(self, path: str, lines: list[str]):
        self.path = path
        self.items: list[tuple[str, int]] = []
        self.motion_line: int | None = None
        for lineno, line in enumerate(lines, start=1):
            parts = line.replace("{", " { ").replace("}", " } ").split()
            if parts and parts[0].upper() == "MOTION":
                self.motion_line = lineno
                break
            self.items.extend((p, lineno) for p in parts)
        self.pos = 0

    def error(self, message: str, lineno: int | None = None) -> MalformedClipError:
        where = f" line {lineno}:" if lineno is not None else ""
        return MalformedClipError(f"{self.path}:{where} {message}")

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            last = self.items[-1][1] if self.items else 1
            raise self.error(f"hierarchy ends early (truncated file?): expected {what}", last)
        item = self.items[self.pos]
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        tok, lineno = self.next(repr(word))
        if tok.upper() != word.upper():
            raise self.error(f"expected {word!r}, found {tok!r}", lineno)
        return lineno

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def numbers(self, n: int, what: str) -> np.ndarray:
        values = []
        for _ in range(n):
            tok, lineno = self.next(what)
            try:
                values.append(float(tok))
            except ValueError:
                raise self.error(f"{what}: {tok!r} is not a number", lineno) from None
        out = np.asarray(values)
        if not np.isfinite(out).all():
            raise NonFiniteValueError(f"{self.path}: line {lineno}: {what} is not finite: {out.tolist()}")
        return out


def _parse_hierarchy(tok: _Tokens) -> list[BvhJoint]:
    joints: list[BvhJoint] = []
    tok.expect("HIERARCHY")
    kind, lineno = tok.next("'ROOT'")
    if kind.upper() != "ROOT":
        raise tok.error(f"expected 'ROOT', found {kind!r}", lineno)

    def block(parent: int, depth: int) -> None:
        name, lineno = tok.next("a joint name")
        if name in ("{", "}"):
            raise tok.error(f"joint without a name (found {name!r})", lineno)
        if any(j.name == name for j in joints):
            raise tok.error(f"joint {name!r} appears twice in the hierarchy", lineno)
        tok.expect("{")
        tok.expect("OFFSET")
        offset = tok.numbers(3, f"joint {name!r}: OFFSET")
        channels: tuple[str, ...] = ()
        if (tok.peek() or "").upper() == "CHANNELS":
            tok.next("CHANNELS")
            count_tok, lineno = tok.next(f"joint {name!r}: the channel count")
            try:
                count = int(count_tok)
            except ValueError:
                raise tok.error(f"joint {name!r}: channel count {count_tok!r} is not an integer", lineno) from None
            if not 0 <= count <= 6:
                raise tok.error(f"joint {name!r}: channel count {count} (expected 0 to 6)", lineno)
            names = []
            for _ in range(count):
                ch, lineno = tok.next(f"joint {name!r}: a channel name")
                low = ch.lower()
                if low not in _ROTATION_CHANNELS and low not in _POSITION_CHANNELS:
                    raise tok.error(f"joint {name!r}: unknown channel {ch!r} (CHANNELS says {count}; expected "
                                    f"Xposition..Zposition, Xrotation..Zrotation)", lineno)
                if low in names:
                    raise tok.error(f"joint {name!r}: channel {ch!r} listed twice", lineno)
                names.append(low)
            channels = tuple(names)
        index = len(joints)
        joints.append(BvhJoint(name, parent, offset, channels))
        end_sites: list[np.ndarray] = []
        while True:
            word, lineno = tok.next(f"'JOINT', 'End Site' or '}}' closing joint {name!r}")
            up = word.upper()
            if up == "}":
                break
            if up == "JOINT":
                block(index, depth + 1)
            elif up == "END":
                tok.expect("Site")
                tok.expect("{")
                tok.expect("OFFSET")
                end_sites.append(tok.numbers(3, f"End Site of joint {name!r}: OFFSET"))
                tok.expect("}")
            else:
                raise tok.error(f"unexpected {word!r} inside joint {name!r}", lineno)
        if end_sites:
            j = joints[index]
            joints[index] = BvhJoint(j.name, j.parent, j.offset, j.channels, tuple(end_sites))

    block(-1, 0)
    extra = tok.peek()
    if tok.motion_line is None:
        raise tok.error("no MOTION section after the hierarchy (truncated file?)")
    if extra is not None:
        raise tok.error(f"unexpected {extra!r} after the root joint's block (only one ROOT is supported)",
                        tok.items[tok.pos][1])
    return joints


def parse_bvh(path: str | Path) -> BvhData:
    """Read a BVH file into its hierarchy and raw frame values (see module notes)."""
    path = str(path)
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError as exc:
        raise MalformedClipError(f"{path}: not a text file ({exc})") from None
    lines = text.splitlines()
    tok = _Tokens(path, lines)
    if not tok.items:
        if text.strip():
            raise MalformedClipError(f"{path}: no HIERARCHY section before MOTION (not a BVH file)")
        raise EmptyClipError(f"{path}: the file is empty (no HIERARCHY, no frames)")
    if tok.items[0][0].upper() != "HIERARCHY":
        raise MalformedClipError(f"{path}: line {tok.items[0][1]}: expected 'HIERARCHY', found "
                                 f"{tok.items[0][0]!r} (not a BVH file)")
    joints = _parse_hierarchy(tok)
    starts, total = [], 0
    for j in joints:
        starts.append(total)
        total += len(j.channels)

    # MOTION: "Frames: N", "Frame Time: dt", then N lines
    rest = [(k + 1, line) for k, line in enumerate(lines) if k + 1 > tok.motion_line and line.strip()]
    if not rest:
        raise MalformedClipError(f"{path}: MOTION section ends before 'Frames:' (truncated file?)")
    lineno, line = rest[0]
    match = _FRAMES_RE.match(line)
    if match is None:
        raise MalformedClipError(f"{path}: line {lineno}: expected 'Frames: <count>', found {line.strip()!r}")
    try:
        n_frames = int(match.group(1))
    except ValueError:
        raise MalformedClipError(f"{path}: line {lineno}: frame count {match.group(1)!r} is not an integer") from None
    if n_frames < 0:
        raise MalformedClipError(f"{path}: line {lineno}: negative frame count {n_frames}")
    if len(rest) < 2:
        raise MalformedClipError(f"{path}: MOTION section ends before 'Frame Time:' (truncated file?)")
    lineno, line = rest[1]
    match = _FRAME_TIME_RE.match(line)
    if match is None:
        raise MalformedClipError(f"{path}: line {lineno}: expected 'Frame Time: <seconds>', found {line.strip()!r}")
    try:
        frame_time = float(match.group(1))
    except ValueError:
        raise MalformedClipError(f"{path}: line {lineno}: frame time {match.group(1)!r} is not a number") from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise FrameTimeError(f"{path}: line {lineno}: frame time {frame_time} s is not a positive number")
    body = rest[2:]
    if n_frames == 0 or not body:
        raise EmptyClipError(f"{path}: the clip has no frames (Frames: {n_frames}, {len(body)} frame lines)")
    if len(body) < n_frames:
        raise MalformedClipError(f"{path}: 'Frames: {n_frames}' but only {len(body)} frame lines "
                                 f"(truncated file?); frame {len(body)} is missing")
    if len(body) > n_frames:
        raise MalformedClipError(f"{path}: line {body[n_frames][0]}: 'Frames: {n_frames}' but there are "
                                 f"{len(body)} frame lines")
    frames = np.empty((n_frames, total))
    for t, (lineno, line) in enumerate(body):
        parts = line.split()
        if len(parts) != total:
            raise MalformedClipError(f"{path}: frame {t} (line {lineno}): expected {total} values "
                                     f"(the hierarchy's channels), got {len(parts)}")
        try:
            frames[t] = [float(p) for p in parts]
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise MalformedClipError(f"{path}: frame {t} (line {lineno}): value {bad!r} is not a number") from None
    bad = ~np.isfinite(frames)
    if bad.any():
        t, col = np.argwhere(bad)[0]
        k = int(np.searchsorted(starts, col, side="right") - 1)
        raise NonFiniteValueError(f"{path}: frame {t}: value {col} (joint {joints[k].name!r}, channel "
                                  f"{joints[k].channels[col - starts[k]]}) is {frames[t, col]} (NaN or infinity)")
    return BvhData(path, tuple(joints), frames, frame_time, tuple(starts))


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------------
# kinematics


def _axis_vector(axis: str, up: str) -> np.ndarray:
    """A source axis name ("x", "-z", ...) as a vector in the source frame."""
    sign = -1.0 if axis.startswith("-") else 1.0
    letter = axis.lstrip("+-")
    if letter not in ("x", "y", "z") or letter == up.lstrip("+-"):
        raise ValueError(f"forward axis {axis!r}: expected a horizontal axis (not the up axis {up!r}), "
                         f"e.g. 'x', '-x', {'z' if up.lstrip('+-') == 'y' else 'y'!r}")
    v = np.zeros(3)
    v["xyz".index(letter)] = sign
    return v


UP_AXES = ("y", "z", "x", "-y", "-z", "-x")


def source_to_zup(up: str = "y", forward: str = "x") -> np.ndarray:
    """Rotation matrix (3, 3) taking source vectors to our Z-up frame (x forward, y left, z up).

    up: the source's up axis ("y", "z", "x" or with a "-"), forward: the horizontal source axis
    the character faces. Rows are (forward, left = up x forward, up), so ``up="y", forward="x"``
    is :data:`mocap.YUP_TO_ZUP`."""
    if up not in UP_AXES:
        raise ValueError(f"up must be one of {', '.join(UP_AXES)}, got {up!r}")
    u = _axis_vector(up, "q")
    f = _axis_vector(forward, up)
    return np.stack([f, np.cross(u, f), u]) + 0.0


def local_rotations(data: BvhData, convert: np.ndarray | None = None) -> list[Rotation]:
    """Each joint's local rotation over time (a Rotation of T), optionally written in another frame
    (``convert``: rotation matrix source -> target; rotations are conjugated by it)."""
    T = data.frames.shape[0]
    conv = Rotation.from_matrix(convert) if convert is not None else None
    out = []
    for j, start in zip(data.joints, data.channel_start):
        cols = [(start + k, _ROTATION_CHANNELS[c]) for k, c in enumerate(j.channels) if c in _ROTATION_CHANNELS]
        if cols:
            seq = "".join(a for _, a in cols)
            rot = Rotation.from_euler(seq, data.frames[:, [c for c, _ in cols]], degrees=True)
        else:
            rot = Rotation.identity(T)
        if conv is not None:
            rot = conv * rot * conv.inv()
        out.append(rot)
    return out


def forward_kinematics(data: BvhData, convert: np.ndarray | None = None, scale: float = 1.0,
                       local: list[Rotation] | None = None) -> tuple[list[Rotation], np.ndarray]:
    """Global joint rotations (list of Rotation of T) and positions (T, J, 3) [scale * file units],
    in the ``convert`` frame. A joint's position channels replace the matching components of its
    OFFSET (exporters that write them, e.g. MotionBuilder, PyMO, Bandai-Namco, write the joint's
    local position there). ``local``: :func:`local_rotations` of the same frame, if already known."""
    conv = np.eye(3) if convert is None else np.asarray(convert)
    if local is None:
        local = local_rotations(data, conv)
    T = data.frames.shape[0]
    glob: list[Rotation] = []
    pos = np.zeros((T, len(data.joints), 3))
    for k, (j, start) in enumerate(zip(data.joints, data.channel_start)):
        offset = np.broadcast_to(j.offset, (T, 3)).copy()
        for c, ch in enumerate(j.channels):  # position channels give the local translation
            if ch in _POSITION_CHANNELS:
                offset[:, _POSITION_CHANNELS[ch]] = data.frames[:, start + c]
        if j.parent < 0:
            pos[:, k] = scale * offset @ conv.T
            glob.append(local[k])
        else:
            p = j.parent
            pos[:, k] = pos[:, p] + glob[p].apply(scale * offset @ conv.T)
            glob.append(glob[p] * local[k])
    return glob, pos


def rest_positions(data: BvhData, convert: np.ndarray | None = None) -> np.ndarray:
    """Joint positions (J, 3) in the rest pose (all channels zero), file units, ``convert`` frame."""
    conv = np.eye(3) if convert is None else np.asarray(convert)
    out = np.zeros((len(data.joints), 3))
    for k, j in enumerate(data.joints):
        out[k] = (out[j.parent] if j.parent >= 0 else 0.0) + conv @ j.offset
    return out


def _wxyz(rot: Rotation) -> np.ndarray:
    xyzw = rot.as_quat()
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def twist_angle(quat_wxyz: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed rotation angle (T,) [rad] of quaternions (T, 4) about a unit ``axis`` (the twist of
    a swing-twist split), continuous in time."""
    q = mocap.continuous_quaternions(quat_wxyz)
    angle = 2.0 * np.arctan2(q[:, 1:] @ np.asarray(axis, dtype=float), q[:, 0])
    return np.unwrap(angle)


def _min_rotation(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The smallest rotation taking direction ``a`` to direction ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    cross = np.cross(a, b)
    s, c = np.linalg.norm(cross), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return Rotation.identity()
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(math.pi * perp / np.linalg.norm(perp))
    return Rotation.from_rotvec(cross / s * math.atan2(s, c))


# ---------------------------------------------------------------------------------------------
# loading


def _resolve_mapping(data: BvhData, mapping) -> tuple[int, dict[str, int | None]]:
    if isinstance(mapping, str):
        key = mapping.lower()
        if key not in MAPPING_PRESETS:
            raise UnknownJointError(f"{data.path}: unknown mapping preset {mapping!r} "
                                    f"(presets: {', '.join(MAPPING_PRESETS)})")
        mapping = MAPPING_PRESETS[key]
    if not isinstance(mapping, dict):
        raise TypeError(f"mapping must be a dict our_joint -> bvh_joint or a preset name, got {type(mapping).__name__}")
    for ours in mapping:
        if ours != "root" and ours not in mocap.JOINT_KINDS:
            raise UnknownJointError(f"{data.path}: mapping names joint {ours!r}, which our skeleton does not have "
                                    f"(joints: {', '.join(mocap.JOINTS)}, or 'root')")
    missing = [j for j in mocap.JOINTS if j not in mapping]
    if missing:
        raise UnknownJointError(f"{data.path}: mapping has no entry for joint(s) {', '.join(missing)} "
                                f"(map each to a BVH joint, or to None where the rig has none)")
    root = data.index(mapping["root"]) if mapping.get("root") is not None else 0
    resolved: dict[str, int | None] = {}
    for ours in mocap.JOINTS:
        bvh_name = mapping[ours]
        if bvh_name is None:
            resolved[ours] = None
            continue
        try:
            resolved[ours] = data.index(bvh_name)
        except UnknownJointError as exc:
            raise UnknownJointError(f"{exc} (mapping for joint {ours!r})") from None
    # each mapped joint must lie below the one mapped to its parent
    for ours, b in resolved.items():
        if b is None:
            continue
        parent = _mapped_parent(ours, resolved, root)
        k = data.joints[b].parent
        while k >= 0 and k != parent:
            k = data.joints[k].parent
        if k != parent:
            raise UnknownJointError(f"{data.path}: mapping {ours!r} -> {data.joints[b].name!r}: that BVH joint is "
                                    f"not below {data.joints[parent].name!r} (mapped to its parent) in the hierarchy")
    return root, resolved


def _mapped_parent(ours: str, resolved: dict[str, int | None], root: int) -> int:
    p = PARENTS[ours]
    while p is not None and resolved[p] is None:
        p = PARENTS[p]
    return root if p is None else resolved[p]  # type: ignore[return-value]


def _auto_forward(data: BvhData, resolved: dict[str, int | None] | None, up: str) -> str:
    """The horizontal source axis the character faces at rest, from the hips (right -> left)."""
    if not resolved or resolved.get("left_hip") is None or resolved.get("right_hip") is None:
        return "x" if up.lstrip("+-") != "x" else "z"
    rest = rest_positions(data)
    return _forward_from_lateral(rest[resolved["left_hip"]] - rest[resolved["right_hip"]], up)


def _forward_from_lateral(lateral: np.ndarray, up: str) -> str:
    u = _axis_vector(up, "q")
    lateral = lateral - np.dot(lateral, u) * u
    fallback = "x" if up.lstrip("+-") != "x" else "z"
    if np.linalg.norm(lateral) < 1e-9:
        return fallback
    fwd = np.cross(lateral, u)  # forward = left x up
    a = int(np.argmax(np.abs(fwd)))
    return ("-" if fwd[a] < 0 else "") + "xyz"[a]


# ---------------------------------------------------------------------------------------------
# units, up axis, analysis

UNITS: dict[str, float] = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": CMU_SCALE,
                           "ft": 0.3048}
TYPICAL_LEG_M = 0.85  # hip joint to ankle joint of an adult [m]; picks the unit of a file


def leg_length(data: BvhData, resolved: dict[str, int | None]) -> float:
    """Mean length of the two legs (hip joint -> ankle joint along the hierarchy) [file units]."""
    lengths = []
    for side in ("right", "left"):
        hip, ankle = resolved.get(f"{side}_hip"), resolved.get(f"{side}_ankle")
        if hip is None or ankle is None:
            continue
        total, k = 0.0, ankle
        while k >= 0 and k != hip:
            total += float(np.linalg.norm(data.joints[k].offset))
            k = data.joints[k].parent
        if k == hip:
            lengths.append(total)
    if not lengths:
        raise UnknownJointError(f"{data.path}: no hip -> ankle chain to measure the leg length (pass scale=)")
    return float(np.mean(lengths))


def detect_unit(leg: float) -> tuple[str, float]:
    """(unit name, metres per file unit) that makes a leg of ``leg`` file units closest to an adult's."""
    if not leg > 0:
        raise ValueError(f"leg length {leg} is not positive")
    name = min(UNITS, key=lambda u: abs(math.log(leg * UNITS[u] / TYPICAL_LEG_M)))
    return name, UNITS[name]


def detect_up(data: BvhData, resolved: dict[str, int | None], frames: int = 200) -> str:
    """The source up axis ("y", "-z", ...): the axis along which the head stands above the
    ankles, averaged over (up to) ``frames`` frames of the motion (not the rest pose, which
    some rigs define lying down)."""
    head = resolved.get("neck") or resolved.get("chest")
    feet = [resolved.get("right_ankle"), resolved.get("left_ankle")]
    if head is None or None in feet:
        return "y"
    step = max(1, data.frames.shape[0] // frames)
    sub = BvhData(data.path, data.joints, data.frames[::step], data.frame_time, data.channel_start)
    _, pos = forward_kinematics(sub)
    v = (pos[:, head] - 0.5 * (pos[:, feet[0]] + pos[:, feet[1]])).mean(axis=0)
    a = int(np.argmax(np.abs(v)))
    return ("-" if v[a] < 0 else "") + "xyz"[a]


@dataclass(frozen=True)
class BvhReport:
    """What :func:`analyse_bvh` found out about a file besides the clip.

    rig: family name (see :mod:`rigs`) or "mapping" for a user mapping. mapping: their joint ->
    our joint. unit, scale [m per file unit], up: source up axis, forward: source axis faced at
    the first frame, height_m: standing height [m] (head top over the lowest point of the
    feet), floor_m: height of the ground in the clip's root_pos [m] (lowest point of the feet),
    leg_m: hip -> ankle [m], align: how segments were aligned ("motion", "rest", "none")."""

    rig: str
    mapping: dict[str, str]
    unit: str
    scale: float
    up: str
    forward: str
    height_m: float
    floor_m: float
    leg_m: float
    align: str


def _mapping_arg(data: BvhData, mapping) -> tuple[dict | str | None, str]:
    """Turn "auto" / a TOML path / a family name / a dict into what _resolve_mapping takes."""


    if mapping is None:
        return None, "raw"
    if isinstance(mapping, (str, Path)) and (str(mapping).lower().endswith(".toml") or Path(str(mapping)).is_file()):
        return rigs.load_mapping_file(mapping), "mapping"
    if isinstance(mapping, str) and mapping.lower() in ("auto", *rigs.FAMILIES):
        match = rigs.detect_rig(data.joint_names, [j.parent for j in data.joints], where=data.path)
        if mapping.lower() not in ("auto", match.family):
            raise rigs.UnknownRigError(f"{data.path}: asked for rig {mapping!r}, but the joint names are those of "
                                       f"{match.family!r}")
        return match.mapping, match.family
    if isinstance(mapping, str):
        return mapping, mapping.lower()
    return mapping, "mapping"


# ---------------------------------------------------------------------------------------------
# segment frames

# which of our joints' positions span each segment and fix its frame: (primary axis, secondary axis)
_REST_FOOT_SLOPE = 0.35  # ankle -> toe slope below horizontal of our humanoid's foot [rad] (fallback)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _two_axis_frame(primary: np.ndarray, secondary: np.ndarray, order: str) -> np.ndarray:
    """Rotation matrices (..., 3, 3) whose ``order[0]`` column is ``primary`` (normalised) and whose
    ``order[1]`` column is ``secondary`` made orthogonal to it (right-handed)."""
    a = _unit(primary)
    b = _unit(secondary - np.sum(secondary * a, axis=-1, keepdims=True) * a)
    cols = {order[0]: a, order[1]: b}
    third = ({"x", "y", "z"} - set(order)).pop()
    # x = y cross z, y = z cross x, z = x cross y
    if third == "x":
        cols["x"] = np.cross(cols["y"], cols["z"])
    elif third == "y":
        cols["y"] = np.cross(cols["z"], cols["x"])
    else:
        cols["z"] = np.cross(cols["x"], cols["y"])
    return np.stack([cols["x"], cols["y"], cols["z"]], axis=-1)


def _end_point(data: BvhData, b: int, pos: np.ndarray, glob: list[Rotation], scale: float, conv: np.ndarray,
               prefer: int | None = None) -> np.ndarray | None:
    """Position (T, 3) of the far end of BVH joint b's bone: ``prefer`` (a mapped child), else its
    longest child joint, else its first End Site."""
    if prefer is not None:
        return pos[:, prefer]
    kids = [k for k, j in enumerate(data.joints) if j.parent == b]
    kids = [k for k in kids if np.linalg.norm(data.joints[k].offset) > 1e-9]
    if kids:
        k = max(kids, key=lambda k: np.linalg.norm(data.joints[k].offset))
        return pos[:, k]
    sites = [e for e in data.joints[b].end_sites if np.linalg.norm(e) > 1e-9]
    if sites:
        off = scale * (conv @ sites[0])
        return pos[:, b] + glob[b].apply(np.tile(off, (pos.shape[0], 1)))
    return None


def _hinge(upper: np.ndarray, mid: np.ndarray, lower: np.ndarray, sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Hinge axis (T, 3) of a limb from three joint positions, and where it is defined (bend > 15 deg)."""
    cross = np.cross(mid - upper, lower - mid) * sign
    s = np.linalg.norm(cross, axis=1) / np.maximum(
        np.linalg.norm(mid - upper, axis=1) * np.linalg.norm(lower - mid, axis=1), 1e-12)
    return _unit(cross), s > math.sin(math.radians(15.0))


def _foot_slope(ankle: np.ndarray, toe: np.ndarray) -> float:
    """Slope of ankle -> toe below horizontal in stance [rad]: median over the frames where the
    ankle is within 2 cm of its lowest height (the foot flat on the ground)."""
    low = ankle[:, 2] <= ankle[:, 2].min() + 0.02
    d = toe[low] - ankle[low]
    slope = np.arctan2(-d[:, 2], np.linalg.norm(d[:, :2], axis=1))
    return float(np.median(slope)) if len(slope) else _REST_FOOT_SLOPE


def _motion_alignment(data, resolved, root, pos, glob, scale, conv) -> dict[str, Rotation]:
    """Per segment the constant rotation C with (segment frame) = G_bvh(t) C, estimated from the
    joint positions of the motion (rig-convention free; see load_bvh's notes)."""
    J = resolved
    P = {k: (pos[:, v] if v is not None else None) for k, v in J.items()}
    out: dict[str, Rotation] = {}

    def fit(ours: str, b: int, frames: np.ndarray, valid: np.ndarray, ours_frame: np.ndarray) -> None:
        if valid.sum() < 3:
            return
        g = glob[b][np.flatnonzero(valid)]
        target = Rotation.from_matrix(frames[valid] @ ours_frame.T)
        out[ours] = (g.inv() * target).mean()

    T = pos.shape[0]
    every = np.ones(T, dtype=bool)
    if P["left_hip"] is not None and P["right_hip"] is not None:
        lateral = P["left_hip"] - P["right_hip"]
        mid = 0.5 * (P["left_hip"] + P["right_hip"])
        top = P["chest"] if P["chest"] is not None else pos[:, root] + np.array([0.0, 0.0, 1.0])
        fit("root", root, _two_axis_frame(lateral, top - mid, "yz"), every, np.eye(3))
    else:
        lateral = None
    shoulders = (P["left_shoulder"] - P["right_shoulder"]) if (P["left_shoulder"] is not None and
                                                               P["right_shoulder"] is not None) else lateral
    if J["chest"] is not None and shoulders is not None:
        up_end = P["neck"] if P["neck"] is not None else _end_point(data, J["chest"], pos, glob, scale, conv)
        if up_end is not None:
            fit("chest", J["chest"], _two_axis_frame(up_end - P["chest"], shoulders, "zy"), every, np.eye(3))
    if J["neck"] is not None and shoulders is not None:
        top = _end_point(data, J["neck"], pos, glob, scale, conv)
        below = data.joints[J["neck"]].parent
        bone = (top - P["neck"]) if top is not None else (P["neck"] - pos[:, below] if below >= 0 else None)
        if bone is not None and np.linalg.norm(bone, axis=1).min() > 1e-9:
            fit("neck", J["neck"], _two_axis_frame(bone, shoulders, "zy"), every, np.eye(3))
    for side in ("right", "left"):
        hip, knee, ankle = (f"{side}_{p}" for p in ("hip", "knee", "ankle"))
        if None not in (J[hip], J[knee], J[ankle]):
            axis, ok = _hinge(P[hip], P[knee], P[ankle], 1.0)
            fit(hip, J[hip], _two_axis_frame(P[hip] - P[knee], axis, "zy"), ok, np.eye(3))
            fit(knee, J[knee], _two_axis_frame(P[knee] - P[ankle], axis, "zy"), ok, np.eye(3))
            toe = _end_point(data, J[ankle], pos, glob, scale, conv)
            if toe is not None:
                slope = _foot_slope(P[ankle], toe)
                ours_frame = _two_axis_frame(np.array([math.cos(slope), 0.0, -math.sin(slope)]),
                                             np.array([0.0, 1.0, 0.0]), "xy")
                fit(ankle, J[ankle], _two_axis_frame(toe - P[ankle], axis, "xy"), ok, ours_frame)
        sh, el = f"{side}_shoulder", f"{side}_elbow"
        if None not in (J[sh], J[el]):
            wrist = _end_point(data, J[el], pos, glob, scale, conv)
            if wrist is None:
                continue
            axis, ok = _hinge(P[sh], P[el], wrist, -1.0)
            if ok.sum() < max(10, T // 20) and shoulders is not None:  # straight arms: the chest's lateral axis
                axis, ok = _unit(shoulders), every
            fit(sh, J[sh], _two_axis_frame(P[sh] - P[el], axis, "zy"), ok, np.eye(3))
            fit(el, J[el], _two_axis_frame(P[el] - wrist, axis, "zy"), ok, np.eye(3))
    _flat_feet(out, J, pos, glob, data.frame_time)
    return out


def _flat_feet(C: dict[str, Rotation], resolved, pos, glob, dt: float) -> None:
    """Make each foot's frame level in stance (modifies ``C`` in place): over the frames where
    the BVH ankle is within 2 cm of its lowest height and moves slower than 0.3 m/s, the mean
    rotation that takes the foot frame to its own heading is appended to the foot's constant.
    Our sole (heel and toe points) lies along the foot frame's x axis, so a level frame is a
    flat foot; rigs differ in where their toe joint sits, which sets no pitch by itself."""
    for side in ("right", "left"):
        ours = f"{side}_ankle"
        b = resolved.get(ours)
        if b is None or ours not in C:
            continue
        a = pos[:, b]
        speed = np.linalg.norm(np.gradient(a[:, :2], dt, axis=0), axis=1)
        stance = (a[:, 2] <= a[:, 2].min() + 0.02) & (speed < 0.3)
        if stance.sum() < 3:
            continue
        idx = np.flatnonzero(stance)
        frame = glob[b][idx] * C[ours]
        C[ours] = C[ours] * (frame.inv() * _level_frame(frame)).mean()


def _rest_alignment(data, resolved, conv) -> dict[str, Rotation]:
    """Per segment the rotation taking our rest bone to the BVH rest bone (smallest rotation),
    the feet following their shank: their frame has z along the rest shank and x towards the toe."""
    rest = rest_positions(data, conv)
    align: dict[str, Rotation] = {}
    for ours in mocap.JOINTS:
        b = resolved[ours]
        if b is None:
            continue
        if ours.endswith("_ankle"):
            knee = resolved[ours.replace("ankle", "knee")]
            kids = [k for k, j in enumerate(data.joints) if j.parent == b and np.linalg.norm(j.offset) > 1e-9]
            toe = (rest[kids[0]] - rest[b]) if kids else (conv @ data.joints[b].end_sites[0]
                                                          if data.joints[b].end_sites else None)
            if knee is None or toe is None:
                continue
            shank = rest[knee] - rest[b]
            if np.linalg.norm(np.cross(shank, toe)) < 1e-9:
                continue
            align[ours] = Rotation.from_matrix(_two_axis_frame(shank, toe, "zx"))
            continue
        bone = REST_BONES[ours]
        if bone is None:
            continue
        child, ours_dir = bone
        if child is not None and resolved.get(child) is not None:
            d = rest[resolved[child]] - rest[b]
        else:
            kids = [k for k, j in enumerate(data.joints) if j.parent == b]
            if kids:
                d = conv @ data.joints[kids[0]].offset
            elif data.joints[b].end_sites:
                d = conv @ data.joints[b].end_sites[0]
            else:
                continue
        if np.linalg.norm(d) > 1e-9:
            align[ours] = _min_rotation(np.asarray(ours_dir), d)
    return align


def analyse_bvh(path: str | Path, mapping: dict[str, str | None] | str | None = "auto", name: str | None = None,
                loops: bool | None = None, up: str = "auto", scale: float | str = "auto", forward: str = "auto",
                align: str = "auto", align_rest: bool = True, pelvis: str = "segment",
                legs: IKLegs | None = None) -> tuple[mocap.Clip, BvhReport | None]:
    """Load a BVH file as a Clip and report what was detected (see :func:`load_bvh`).

    pelvis: "segment" (the root is the pelvis segment's frame) or "level" (the root keeps only
    its heading; the pelvis tilt goes into the hips and the chest). legs: an :class:`IKLegs` to
    retarget the legs by their feet (:func:`_ik_legs`; implies pelvis "level", mapped mode)."""
    data = parse_bvh(path)
    path = data.path
    loops = bool(loops) if loops is not None else False
    T = data.frames.shape[0]
    min_frames = 3 if loops else 2
    if T < min_frames:
        raise EmptyClipError(f"{path}: {T} frame(s); a {'looping' if loops else 'one-shot'} clip "
                             f"needs at least {min_frames}")
    mapping_value, rig = _mapping_arg(data, mapping)
    root, resolved = (0, None) if mapping_value is None else _resolve_mapping(data, mapping_value)
    if up == "auto":
        up = detect_up(data, resolved) if resolved else "y"
    if up not in UP_AXES:
        raise ValueError(f"{path}: up must be 'auto' or one of {', '.join(UP_AXES)}, got {up!r}")
    unit = "given"
    if scale == "auto":
        if resolved is None:
            unit, scale = "cm", 0.01
        else:
            unit, scale = detect_unit(leg_length(data, resolved))
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise ValueError(f"{path}: scale must be a positive number of metres per file unit, got {scale!r}")
    fwd = _auto_forward(data, resolved, up) if forward == "auto" else forward
    conv = source_to_zup(up, fwd)
    local = local_rotations(data, conv)
    glob, pos = forward_kinematics(data, conv, scale, local)
    clip_name = name or Path(path).stem

    if resolved is None:
        root_pos = pos[:, root]
        root_quat = mocap.continuous_quaternions(_wxyz(glob[root]))
        joints = tuple((j.name, "spherical") for j in data.joints[1:])
        if not joints:
            raise EmptyClipError(f"{path}: the hierarchy has only its root joint {data.joints[0].name!r}; "
                                 f"no joint channels to load")
        angles = np.concatenate([mocap.quat_to_axis_angle(_wxyz(r)) for r in local[1:]], axis=1)
        clip = mocap._finish_clip(clip_name, data.frame_time, joints, angles, root_pos, root_quat, loops, path)
        return clip, None

    if align == "auto":
        align = "none" if (rig == "synergait" or not align_rest) else ("motion" if T >= 30 else "rest")
    if align not in ("motion", "rest", "none"):
        raise ValueError(f"{path}: align must be 'auto', 'motion', 'rest' or 'none', got {align!r}")
    C: dict[str, Rotation] = {}
    if align == "rest":
        C = _rest_alignment(data, resolved, conv)
    elif align == "motion":
        C = _motion_alignment(data, resolved, root, pos, glob, scale, conv)
        fallback = _rest_alignment(data, resolved, conv)
        for ours in mocap.JOINTS:
            if ours not in C and ours in fallback:
                C[ours] = fallback[ours]
    ident = Rotation.identity()
    root_frame = glob[root] * C.get("root", ident)
    if pelvis not in ("segment", "level"):
        raise ValueError(f"{path}: pelvis must be 'segment' or 'level', got {pelvis!r}")
    if pelvis == "level" or legs is not None:
        root_frame = _level_frame(root_frame)
    root_pos = pos[:, root]
    root_quat = mocap.continuous_quaternions(_wxyz(root_frame))
    columns = []
    for ours, kind in mocap.SKELETON:
        b = resolved[ours]
        if b is None:
            columns.append(np.zeros((T, 3 if kind == "spherical" else 1)))
            continue
        parent = PARENTS[ours]
        while parent is not None and resolved[parent] is None:
            parent = PARENTS[parent]
        if parent is None:
            parent_frame = root_frame
        else:
            parent_frame = glob[resolved[parent]] * C.get(parent, ident)
        rel = parent_frame.inv() * glob[b] * C.get(ours, ident)
        q = _wxyz(rel)
        if kind == "spherical":
            columns.append(mocap.quat_to_axis_angle(q))
        else:
            columns.append(twist_angle(q, mocap.REVOLUTE_AXIS_ZUP)[:, None])
    angles = np.concatenate(columns, axis=1)
    if legs is not None:
        _ik_legs(angles, legs, resolved, pos, glob, C, root_frame, leg_length(data, resolved) * float(scale),
                 lambda b: _end_point(data, b, pos, glob, scale, conv), data.frame_time)
    clip = mocap._finish_clip(clip_name, data.frame_time, mocap.SKELETON, angles, root_pos, root_quat, loops, path)
    names = data.joint_names
    height, floor = _height(data, pos, glob, scale, conv, resolved)
    report = BvhReport(rig=rig, mapping={names[b]: ours for ours, b in [("root", root), *resolved.items()]
                                         if b is not None},
                       unit=unit, scale=float(scale), up=up, forward=fwd,
                       height_m=height, floor_m=floor, leg_m=leg_length(data, resolved) * float(scale),
                       align=align)
    return clip, report


@dataclass(frozen=True)
class IKLegs:
    """Our leg for foot-based retargeting (:func:`_ik_legs`): thigh and shank lengths [m], the
    hips' distance from the pelvis centre line [m], our sole points in the foot frame [m]
    (defaults: the MuJoCo humanoid's, mjcf/humanoid.xml) and the least height [m] of a swinging
    foot's lowest sole point over the stance ground (0: off)."""

    thigh_m: float = 0.421
    shank_m: float = 0.410
    hip_half_width_m: float = 0.085
    heel: tuple[float, float, float] = (-0.0435, 0.0, -0.05)
    toe: tuple[float, float, float] = (0.1335, 0.0, -0.05)
    swing_clearance_m: float = 0.08
    swing_speed_mps: tuple[float, float] = (0.3, 0.6)  # a foot swings from the first to the second speed


def _ik_legs(angles: np.ndarray, legs: IKLegs, resolved, pos, glob, C, level: Rotation, their_leg_m: float,
             toe_of, dt: float) -> None:
    """Overwrite the hip, knee and ankle channels of ``angles`` (T, D) in place so that our feet
    touch the ground where theirs do (feet retargeting).

    In the level pelvis frame and at our scale (k = our leg / their leg): their sole gets a heel
    point (4.35 cm behind the ankle, like ours) and a ball point (their toe joint), both at the
    toe joint's height in stance; our foot keeps their foot's orientation and is placed so that
    our heel covers their heel while that is the lower point, our toe corner their ball while
    that is (a 1 cm logistic blend), at their ankle's height. A swinging foot (their ankle faster
    than 0.3..0.6 m/s over the ground) is lifted where its lowest sole point would pass lower
    than ``legs.swing_clearance_m`` over the stance ground. The leg is then solved for that
    ankle: two-link IK with the knee in the plane of their knee (of their foot's forward axis
    where the leg is straight). Their planted feet stay planted on our skeleton, which copying
    joint angles cannot give when the feet, the leg proportions or the pelvis tilt differ."""
    L1, L2 = legs.thigh_m, legs.shank_m
    k = (L1 + L2) / their_leg_m
    mid = 0.5 * (pos[:, resolved["right_hip"]] + pos[:, resolved["left_hip"]])
    inv = level.inv()
    cols = dict(zip(mocap.JOINTS, np.cumsum([0] + [3 if kd == "spherical" else 1 for _, kd in mocap.SKELETON])[:-1]))
    heel_o, tip_o = np.asarray(legs.heel), np.asarray(legs.toe)
    T = pos.shape[0]
    for side, sign in (("right", -1.0), ("left", 1.0)):
        hip, knee, ankle = (resolved[f"{side}_{p}"] for p in ("hip", "knee", "ankle"))
        if None in (hip, knee, ankle):
            continue
        foot = inv * glob[ankle] * C.get(f"{side}_ankle", Rotation.identity())
        a = k * inv.apply(pos[:, ankle] - mid)  # their ankle from their hips' midpoint, level frame, our scale
        target = a.copy()
        toe = toe_of(ankle)
        if toe is not None:
            ball = foot.inv().apply(k * inv.apply(toe - mid) - a)  # their toe joint in the foot frame
            a_w = a[:, 2] + k * mid[:, 2]  # height over their floor (+ a constant)
            stance = a_w <= a_w.min() + 0.02 * k
            z_sole = float(np.median(ball[stance, 2]))
            bx = float(np.median(ball[stance, 0]))
            their_heel = a + foot.apply(np.tile([heel_o[0], 0.0, z_sole], (T, 1)))
            their_ball = a + foot.apply(np.tile([bx, 0.0, z_sole], (T, 1)))
            w = (1.0 / (1.0 + np.exp(-(their_heel[:, 2] - their_ball[:, 2]) / 0.01)))[:, None]
            ours_heel = their_heel - foot.apply(np.tile(heel_o, (T, 1)))
            ours_tip = their_ball - foot.apply(np.tile(tip_o, (T, 1)))
            target = w * ours_tip + (1.0 - w) * ours_heel
            target[:, 2] = a[:, 2]  # heights stay theirs: both feet keep their vertical relation
        if legs.swing_clearance_m > 0:
            speed = k * np.linalg.norm(np.gradient(pos[:, ankle, :2], dt, axis=0), axis=1)
            lo, hi = legs.swing_speed_mps
            s = smoothstep((speed - lo) / (hi - lo))
            sole = np.minimum(foot.apply(np.tile(heel_o, (T, 1)))[:, 2], foot.apply(np.tile(tip_o, (T, 1)))[:, 2])
            low = target[:, 2] + k * mid[:, 2] + sole
            ground = float(np.median(low[s < 0.05])) if (s < 0.05).any() else float(low.min())
            target[:, 2] += s * np.maximum(0.0, legs.swing_clearance_m - (low - ground))
        v = target - np.array([0.0, sign * legs.hip_half_width_m, 0.0])  # (T, 3) from our hip
        d = np.clip(np.linalg.norm(v, axis=1), 0.05, 0.9999 * (L1 + L2))
        u = _unit(v)
        w_k = inv.apply(pos[:, knee] - pos[:, hip])
        f = foot.apply(np.array([1.0, 0.0, 0.0]))
        w_off = w_k - np.sum(w_k * u, axis=1, keepdims=True) * u
        f_off = f - np.sum(f * u, axis=1, keepdims=True) * u
        n = _unit(w_off + 0.15 * np.linalg.norm(w_k, axis=1, keepdims=True) * _unit(f_off))
        cos_in = np.clip((L1 ** 2 + L2 ** 2 - d ** 2) / (2 * L1 * L2), -1.0, 1.0)
        flex = math.pi - np.arccos(cos_in)
        alpha = np.arccos(np.clip((L1 ** 2 + d ** 2 - L2 ** 2) / (2 * L1 * d), -1.0, 1.0))
        K = L1 * (np.cos(alpha)[:, None] * u + np.sin(alpha)[:, None] * n)  # the knee from the hip
        z = -_unit(K)
        y = _unit(np.cross(n, u))  # the knee's hinge axis
        thigh = Rotation.from_matrix(np.stack([np.cross(y, z), y, z], axis=-1))
        shank = thigh * Rotation.from_rotvec(-flex[:, None] * mocap.REVOLUTE_AXIS_ZUP)
        c = cols[f"{side}_hip"]
        angles[:, c:c + 3] = mocap.quat_to_axis_angle(_wxyz(thigh))
        angles[:, cols[f"{side}_knee"]] = -flex
        c = cols[f"{side}_ankle"]
        angles[:, c:c + 3] = mocap.quat_to_axis_angle(_wxyz(shank.inv() * foot))


def _level_frame(frame: Rotation) -> Rotation:
    """The heading of a frame: the yaw-only rotation whose x axis is the frame's x axis made horizontal."""
    x = frame.apply(np.array([1.0, 0.0, 0.0]))
    y = frame.apply(np.array([0.0, 1.0, 0.0]))
    fwd = np.where((np.linalg.norm(x[:, :2], axis=1) > 0.3)[:, None], x, np.cross(y, [0.0, 0.0, 1.0]))
    return Rotation.from_euler("z", np.arctan2(fwd[:, 1], fwd[:, 0])[:, None])


def _height(data, pos, glob, scale, conv, resolved) -> tuple[float, float]:
    """(standing height [m]: median over frames of the highest point (joints and End Sites) above
    the lowest; floor height [m]: 2nd percentile of the lowest point)."""
    pts = [pos]
    for k, j in enumerate(data.joints):
        for e in j.end_sites:
            off = scale * (conv @ e)
            pts.append((pos[:, k] + glob[k].apply(np.tile(off, (pos.shape[0], 1))))[:, None])
    allp = np.concatenate(pts, axis=1)
    low = allp[:, :, 2].min(axis=1)
    return float(np.median(allp[:, :, 2].max(axis=1) - low)), float(np.percentile(low, 2))


def load_bvh(path: str | Path, mapping: dict[str, str | None] | str | None = None, name: str | None = None,
             loops: bool | None = None, up: str = "y", scale: float | str = 0.01, forward: str = "auto",
             align_rest: bool = True, align: str | None = None) -> mocap.Clip:
    """Load a BVH file as a :class:`~synergait.learning.mocap.Clip` (see the module notes).

    mapping: None (raw channels: every non-root BVH joint spherical); "auto" (detect the rig,
        :func:`rigs.detect_rig`) or a rig family name; a path to a TOML mapping file
        (:func:`rigs.load_mapping_file`); a dict ``{our_joint: bvh_joint_or_None}`` covering all
        of :data:`mocap.JOINTS` (optional ``"root"``); or a preset name ("cmu", "mixamo").
    up: the source's up axis ("y", "z", "x", "-y", ...) or "auto" (from the motion: the head
        above the ankles). forward: the source axis the character faces, or "auto" (from the
        hips at the first frame).
    scale: metres per file length unit, or "auto" (the unit of :data:`UNITS` that gives an
        adult's leg, :func:`detect_unit`).
    loops: True if the frames are one cycle with the last frame repeating the first.
    align: mapped mode only: "rest" (our rest bones onto the BVH rest bones, feet following
        their shank), "motion" (each segment's frame fitted to the joint positions of the
        motion: thighs and shanks by the knee's hinge axis, feet by ankle -> toe and that axis,
        arms by the elbow's axis, chest and head by the shoulder line, pelvis by the hip line;
        works whatever the rig's rest pose and joint-axis conventions), "none", or None (from
        ``align_rest``: "rest" or "none"). :func:`analyse_bvh` defaults to "auto" ("motion"
        for clips of 30 frames or more).
    Raises the :mod:`errors` classes with the file, line, frame or joint at fault.
    """
    if align is None:
        align = "rest" if align_rest else "none"
    clip, _ = analyse_bvh(path, mapping=mapping, name=name, loops=loops, up=up, scale=scale, forward=forward,
                          align=align, align_rest=align_rest)
    return clip
