"""BVH loader: golden files written by the tests themselves, known rotations recovered, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synergait.learning import bvh, mocap
from synergait.learning.errors import (
    EmptyClipError,
    FrameTimeError,
    MalformedClipError,
    NonFiniteValueError,
    UnknownJointError,
)

DEG = math.pi / 180.0


# ---------------------------------------------------------------------------------------------
# a tiny BVH writer (golden data made here)


def bvh_text(joints, frames, frame_time=1.0 / 30.0, n_frames=None):
    """joints: list of (name, parent_name_or_None, offset, channels, end_site_offset_or_None) in
    depth-first order; frames: rows of channel values in that order."""
    children: dict[str | None, list] = {}
    for j in joints:
        children.setdefault(j[1], []).append(j)
    out = ["HIERARCHY"]

    def emit(j, depth):
        name, _, offset, channels, end = j
        pad = "  " * depth
        out.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        out.append(pad + "{")
        out.append(f"{pad}  OFFSET {offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}")
        if channels:
            out.append(f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}")
        for c in children.get(name, []):
            emit(c, depth + 1)
        if end is not None:
            out.append(f"{pad}  End Site")
            out.append(pad + "  {")
            out.append(f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}")
            out.append(pad + "  }")
        out.append(pad + "}")

    emit(children[None][0], 0)
    out.append("MOTION")
    out.append(f"Frames: {len(frames) if n_frames is None else n_frames}")
    out.append(f"Frame Time: {frame_time!r}")
    out.extend(" ".join(repr(float(v)) for v in row) for row in frames)
    return "\n".join(out) + "\n"


def elementary(axis: str, deg: float) -> np.ndarray:
    """Right-handed rotation matrix about a coordinate axis, written out by hand."""
    c, s = math.cos(deg * DEG), math.sin(deg * DEG)
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_matrix(channels, values) -> np.ndarray:
    """The BVH rule: the rotation channels multiply in the order they are listed."""
    m = np.eye(3)
    for ch, v in zip([c for c in channels if c.endswith("rotation")], values):
        m = m @ elementary(ch[0].upper(), v)
    return m


CHAIN_CHANNELS = {
    "A": ("Xposition", "Yposition", "Zposition", "Yrotation", "Zrotation", "Xrotation"),
    "B": ("Zrotation", "Xrotation", "Yrotation"),
    "C": ("Xrotation", "Yrotation", "Zrotation"),
}
CHAIN = [
    ("A", None, (0.0, 0.0, 0.0), CHAIN_CHANNELS["A"], None),
    ("B", "A", (0.0, 10.0, 0.0), CHAIN_CHANNELS["B"], None),
    ("C", "B", (0.0, 0.0, 20.0), CHAIN_CHANNELS["C"], (5.0, 0.0, 0.0)),
]


def chain_frames(rng, n=5):
    pos = rng.uniform(-50, 50, size=(n, 3))
    rot = rng.uniform(-170, 170, size=(n, 9))
    return np.concatenate([pos, rot], axis=1)


def assert_same_rotation(rotvec, matrix, tol=1e-9):
    got = Rotation.from_rotvec(rotvec).as_matrix()
    np.testing.assert_allclose(got, matrix, atol=tol)


# ---------------------------------------------------------------------------------------------
# raw channels


@pytest.mark.parametrize("up", ["y", "z"])
def test_chain_rotations_recovered(tmp_path, up):
    rng = np.random.default_rng(3)
    frames = chain_frames(rng)
    path = tmp_path / "chain.bvh"
    path.write_text(bvh_text(CHAIN, frames, frame_time=0.025))
    clip = bvh.load_bvh(path, up=up)
    conv = mocap.YUP_TO_ZUP if up == "y" else np.eye(3)
    assert clip.joints == (("B", "spherical"), ("C", "spherical"))
    assert clip.channels == ("B_x", "B_y", "B_z", "C_x", "C_y", "C_z")
    assert clip.angles.shape == (5, 6)
    assert clip.dt == 0.025 and clip.loops is False and clip.name == "chain"
    for t, row in enumerate(frames):
        ra = euler_matrix(CHAIN_CHANNELS["A"], row[3:6])
        rb = euler_matrix(CHAIN_CHANNELS["B"], row[6:9])
        rc = euler_matrix(CHAIN_CHANNELS["C"], row[9:12])
        assert_same_rotation(clip.angles[t, 0:3], conv @ rb @ conv.T)
        assert_same_rotation(clip.angles[t, 3:6], conv @ rc @ conv.T)
        root = Rotation.from_quat(np.r_[clip.root_quat[t, 1:], clip.root_quat[t, 0]]).as_matrix()
        np.testing.assert_allclose(root, conv @ ra @ conv.T, atol=1e-9)
        np.testing.assert_allclose(clip.root_pos[t], 0.01 * conv @ row[:3], atol=1e-12)
        # forward kinematics of the end site, by hand vs from the clip's channels
        end_by_hand = row[:3] + ra @ (np.array([0, 10.0, 0]) + rb @ (np.array([0, 0, 20.0]) + rc @ [5.0, 0, 0]))
        ga = root
        gb = ga @ Rotation.from_rotvec(clip.angles[t, 0:3]).as_matrix()
        gc = gb @ Rotation.from_rotvec(clip.angles[t, 3:6]).as_matrix()
        end_zup = clip.root_pos[t] + 0.01 * (ga @ conv @ [0, 10.0, 0] + gb @ conv @ [0, 0, 20.0] + gc @ conv @ [5.0, 0, 0])
        np.testing.assert_allclose(end_zup, 0.01 * conv @ end_by_hand, atol=1e-9)


def test_single_axis_golden_value(tmp_path):
    """Zrotation 90 in a Y-up file is a rotation about Y-up +z = Z-up -y: rotvec (0, -pi/2, 0)."""
    joints = [("R", None, (0, 0, 0), ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"), None),
              ("K", "R", (0, -40, 0), ("Zrotation", "Xrotation", "Yrotation"), (0, -40, 0))]
    frames = [[0, 90, 0, 0, 0, 0, 90, 0, 0], [0, 90, 0, 0, 0, 0, 0, 45, 0]]
    path = tmp_path / "one.bvh"
    path.write_text(bvh_text(joints, frames))
    clip = bvh.load_bvh(path)
    np.testing.assert_allclose(clip.angles[0], [0.0, -math.pi / 2, 0.0], atol=1e-12)
    np.testing.assert_allclose(clip.angles[1], [math.pi / 4, 0.0, 0.0], atol=1e-12)  # Y-up x = Z-up x
    np.testing.assert_allclose(clip.root_pos[:, 2], [0.9, 0.9], atol=1e-12)
    z_up = bvh.load_bvh(path, up="z")
    np.testing.assert_allclose(z_up.angles[0], [0.0, 0.0, math.pi / 2], atol=1e-12)


def test_rotation_through_pi_stays_continuous(tmp_path):
    """A joint turning 150 -> 210 deg about one axis: channels run past pi, never flip sign."""
    joints = [("R", None, (0, 0, 0), ("Zrotation", "Xrotation", "Yrotation"), None),
              ("K", "R", (0, -40, 0), ("Zrotation", "Xrotation", "Yrotation"), (0, -40, 0))]
    deg = np.linspace(150.0, 210.0, 31)
    frames = [[0, 0, 0, d, 0, 0] for d in deg]
    path = tmp_path / "spin.bvh"
    path.write_text(bvh_text(joints, frames))
    clip = bvh.load_bvh(path)
    expected = np.outer(deg * DEG, [0.0, -1.0, 0.0])  # about Z-up -y
    np.testing.assert_allclose(clip.angles, expected, atol=1e-9)
    assert np.abs(np.diff(clip.angles, axis=0)).max() < 2.1 * DEG
    # what a per-frame conversion does instead: a 2 pi jump in the middle
    raw = Rotation.from_euler("ZXY", [[d, 0, 0] for d in deg], degrees=True).as_rotvec()
    assert np.abs(np.diff(raw, axis=0)).max() > 6.0


def test_loops_flag_and_scale(tmp_path):
    phase = np.linspace(0.0, 2.0 * math.pi, 6)  # smooth, one cycle, last frame = first pose
    frames = np.zeros((6, 12))
    frames[:, 3:] = 40.0 * np.sin(phase[:, None] + np.arange(9))
    frames[-1] = frames[0]
    frames[-1, :3] += (0.0, 0.0, 100.0)  # one cycle moves 100 units along source +z
    path = tmp_path / "cycle.bvh"
    path.write_text(bvh_text(CHAIN, frames))
    one_shot = bvh.load_bvh(path, scale=1.0)
    assert one_shot.loops is False and one_shot.n_frames == 6
    cyc = bvh.load_bvh(path, loops=True, scale=0.02, name="c")
    assert cyc.loops is True and cyc.n_frames == 5 and cyc.name == "c"
    np.testing.assert_allclose(cyc.cycle_root_delta, [0.0, -2.0, 0.0], atol=1e-12)  # YUP_TO_ZUP: z -> -y
    assert cyc.loop_residual_rad < 1e-9
    assert cyc.mean_speed == pytest.approx(2.0 / (5 / 30.0), rel=1e-12)
    with pytest.raises(MalformedClipError, match="a BVH file; load it with synergait.learning.clips.resolve_clip"):
        mocap.load_clip(path)


def test_forward_axis_option(tmp_path):
    path = tmp_path / "f.bvh"
    frames = np.zeros((2, 12))
    frames[1, 2] = 100.0  # root moves along source +z
    path.write_text(bvh_text(CHAIN, frames))
    facing_z = bvh.load_bvh(path, forward="z", scale=0.01)
    np.testing.assert_allclose(facing_z.root_pos[1] - facing_z.root_pos[0], [1.0, 0.0, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="forward axis 'y'"):
        bvh.load_bvh(path, forward="y")
    with pytest.raises(ValueError, match="up must be 'auto' or one of y, z, x, -y, -z, -x, got 'w'"):
        bvh.load_bvh(path, up="w")
    with pytest.raises(ValueError, match="scale must be a positive number"):
        bvh.load_bvh(path, scale=0.0)


# ---------------------------------------------------------------------------------------------
# mapped onto our 12 joints: a CMU-style rig (names and nesting as in the CMU BVH conversions)

CH6 = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
CH3 = ("Zrotation", "Yrotation", "Xrotation")
CMU_RIG = [
    ("Hips", None, (0, 0, 0), CH6, None),
    ("LHipJoint", "Hips", (0, 0, 0), CH3, None),
    ("LeftUpLeg", "LHipJoint", (9, -3, 0), CH3, None),
    ("LeftLeg", "LeftUpLeg", (0, -42, 0), CH3, None),
    ("LeftFoot", "LeftLeg", (0, -41, 0), CH3, None),
    ("LeftToeBase", "LeftFoot", (0, -5, 12), CH3, (0, 0, 4)),
    ("RHipJoint", "Hips", (0, 0, 0), CH3, None),
    ("RightUpLeg", "RHipJoint", (-9, -3, 0), CH3, None),
    ("RightLeg", "RightUpLeg", (0, -42, 0), CH3, None),
    ("RightFoot", "RightLeg", (0, -41, 0), CH3, None),
    ("RightToeBase", "RightFoot", (0, -5, 12), CH3, (0, 0, 4)),
    ("LowerBack", "Hips", (0, 5, 0), CH3, None),
    ("Spine", "LowerBack", (0, 10, 0), CH3, None),
    ("Spine1", "Spine", (0, 10, 0), CH3, None),
    ("Neck", "Spine1", (0, 20, 0), CH3, None),
    ("Neck1", "Neck", (0, 5, 0), CH3, None),
    ("Head", "Neck1", (0, 5, 0), CH3, (0, 15, 0)),
    ("LeftShoulder", "Spine1", (3, 18, 0), CH3, None),
    ("LeftArm", "LeftShoulder", (15, 0, 0), CH3, None),
    ("LeftForeArm", "LeftArm", (27, 0, 0), CH3, None),
    ("LeftHand", "LeftForeArm", (25, 0, 0), CH3, (8, 0, 0)),
    ("RightShoulder", "Spine1", (-3, 18, 0), CH3, None),
    ("RightArm", "RightShoulder", (-15, 0, 0), CH3, None),
    ("RightForeArm", "RightArm", (-27, 0, 0), CH3, None),
    ("RightHand", "RightForeArm", (-25, 0, 0), CH3, (-8, 0, 0)),
]
RIG_NAMES = [j[0] for j in CMU_RIG]


def rig_frame(root=(0.0, 90.0, 0.0), root_rot=(0.0, 0.0, 0.0), **joint_rot):
    """One frame: joint_rot maps a BVH joint name to (Z, Y, X) degrees."""
    row = list(root) + list(root_rot)
    for name in RIG_NAMES[1:]:
        row += list(joint_rot.get(name, (0.0, 0.0, 0.0)))
    return row


def write_rig(tmp_path, frames, name="cmu_style.bvh"):
    path = tmp_path / name
    path.write_text(bvh_text(CMU_RIG, frames))
    return path


def ch(clip, channel, t=None):
    col = clip.angles[:, clip.channel_index(channel)]
    return col if t is None else col[t]


def spherical(clip, joint, t):
    i = clip.channel_index(f"{joint}_x")
    return clip.angles[t, i:i + 3]


@pytest.fixture()
def cmu_clip(tmp_path):
    frames = [
        rig_frame(),  # the T-pose
        rig_frame(root=(0.0, 90.0, 10.0), LeftLeg=(0, 0, 30), RightUpLeg=(0, 0, -20), LeftUpLeg=(15, 0, 0),
                  LeftArm=(-90, 0, 0), LeftForeArm=(0, -60, 0), RightArm=(90, 0, 0)),
        rig_frame(root=(0.0, 90.0, 20.0), root_rot=(0, 90, 0), LowerBack=(0, 0, 5), Spine=(0, 0, 5),
                  Spine1=(0, 0, 10), Neck1=(0, 0, -15), RightForeArm=(0, 40, 0)),
    ]
    return bvh.load_bvh(write_rig(tmp_path, frames), mapping=bvh.CMU_MAPPING)


def test_mapped_layout(cmu_clip):
    assert cmu_clip.joints == mocap.SKELETON
    assert cmu_clip.channels == mocap.CHANNELS
    assert cmu_clip.angles.shape == (3, 28)


def test_mapped_tpose_is_arms_raised(cmu_clip):
    """Frame 0 is the BVH rest pose (T-pose): with rest alignment our shoulders roll 90 deg up."""
    np.testing.assert_allclose(spherical(cmu_clip, "left_shoulder", 0), [math.pi / 2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(spherical(cmu_clip, "right_shoulder", 0), [-math.pi / 2, 0, 0], atol=1e-12)
    others = [c for c in mocap.CHANNELS if not c.startswith(("left_shoulder", "right_shoulder"))]
    np.testing.assert_allclose([ch(cmu_clip, c, 0) for c in others], 0.0, atol=1e-12)


def test_mapped_known_angles(cmu_clip):
    # knee flexion (BVH Xrotation +30 bends the shank back): negative, as in the shipped clips
    assert ch(cmu_clip, "left_knee", 1) == pytest.approx(-30 * DEG, abs=1e-12)
    # hip flexion forward 20 deg: rotation about our y (left) by -20 deg
    np.testing.assert_allclose(spherical(cmu_clip, "right_hip", 1), [0, -20 * DEG, 0], atol=1e-12)
    # left hip abduction 15 deg: about our x (forward)
    np.testing.assert_allclose(spherical(cmu_clip, "left_hip", 1), [15 * DEG, 0, 0], atol=1e-12)
    # arms brought down from the T-pose: our zero pose; elbow flexed 60 deg forward: +60 deg
    np.testing.assert_allclose(spherical(cmu_clip, "left_shoulder", 1), 0.0, atol=1e-12)
    np.testing.assert_allclose(spherical(cmu_clip, "right_shoulder", 1), 0.0, atol=1e-12)
    assert ch(cmu_clip, "left_elbow", 1) == pytest.approx(60 * DEG, abs=1e-12)
    # LowerBack, Spine, Spine1 fold into our chest: 20 deg forward bend about our y
    np.testing.assert_allclose(spherical(cmu_clip, "chest", 2), [0, 20 * DEG, 0], atol=1e-12)
    np.testing.assert_allclose(spherical(cmu_clip, "neck", 2), [0, -15 * DEG, 0], atol=1e-12)
    # right elbow in the T-pose, flexed forward 40 deg (right arm: BVH Yrotation +40)
    assert ch(cmu_clip, "right_elbow", 2) == pytest.approx(40 * DEG, abs=1e-12)


def test_mapped_root_path(cmu_clip):
    """CMU characters face +z; forward='auto' finds that from the hips and makes it our +x."""
    np.testing.assert_allclose(cmu_clip.root_pos, [[0, 0, 0.9], [0.1, 0, 0.9], [0.2, 0, 0.9]], atol=1e-12)
    yaw = mocap.yaw_of(cmu_clip.root_quat)
    np.testing.assert_allclose(yaw, [0.0, 0.0, math.pi / 2], atol=1e-12)  # BVH Yrotation +90: turned left


def test_mapped_without_rest_alignment(tmp_path):
    path = write_rig(tmp_path, [rig_frame(), rig_frame(LeftArm=(-90, 0, 0))])
    clip = bvh.load_bvh(path, mapping="cmu", align_rest=False)
    np.testing.assert_allclose(clip.angles[0], 0.0, atol=1e-12)
    # arm down from the T-pose, rotation about source -z... i.e. about our x by -90 deg
    np.testing.assert_allclose(spherical(clip, "left_shoulder", 1), [-math.pi / 2, 0, 0], atol=1e-12)


def test_mapped_none_entries_and_hinges(tmp_path):
    mapping = dict(bvh.CMU_MAPPING, neck=None)
    arms_down = {"LeftArm": (-90, 0, 0), "RightArm": (90, 0, 0)}  # the T-pose would be gimbal lock for y-x-z
    path = write_rig(tmp_path, [rig_frame(Head=(0, 0, 30), **arms_down), rig_frame(Neck1=(10, 0, 0), **arms_down)])
    clip = bvh.load_bvh(path, mapping=mapping)
    np.testing.assert_array_equal(spherical(clip, "neck", 0), 0.0)
    np.testing.assert_array_equal(spherical(clip, "neck", 1), 0.0)
    hinges = mocap.hinge_targets(clip)
    assert hinges.shape == (2, len(mocap.HINGES))
    assert np.isfinite(hinges).all()


def test_namespace_prefix_matches(tmp_path):
    rig = [(f"mixamorig:{n}", None if p is None else f"mixamorig:{p}", o, c, e) for n, p, o, c, e in CMU_RIG]
    rig = [(n.replace("Spine1", "Spine2"), p and p.replace("Spine1", "Spine2"), o, c, e) for n, p, o, c, e in rig]
    path = tmp_path / "mixamo1.bvh"
    text = bvh_text(rig, [rig_frame(), rig_frame(LeftLeg=(0, 0, 45))]).replace("mixamorig:", "mixamorig1:")
    path.write_text(text)
    clip = bvh.load_bvh(path, mapping=bvh.MIXAMO_MAPPING)
    assert ch(clip, "left_knee", 1) == pytest.approx(-45 * DEG, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# bad input


def good_chain_text(n=3):
    return bvh_text(CHAIN, np.zeros((n, 12)))


def write(tmp_path, text, name="bad.bvh"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_truncated_hierarchy(tmp_path):
    text = good_chain_text()
    path = write(tmp_path, text[: text.index("JOINT C") + 12])
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: line \d+: hierarchy ends early \(truncated"):
        bvh.load_bvh(path)


def test_truncated_motion(tmp_path):
    text = good_chain_text(3)
    path = write(tmp_path, "\n".join(text.splitlines()[:-1]) + "\n")
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: 'Frames: 3' but only 2 frame lines.*frame 2 is missing"):
        bvh.load_bvh(path)
    path = write(tmp_path, text[: text.index("Frames:")])
    with pytest.raises(MalformedClipError, match="MOTION section ends before 'Frames:'"):
        bvh.load_bvh(path)


def test_not_bvh(tmp_path):
    path = write(tmp_path, '{"Loop": "wrap", "Frames": []}')
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: line 1: expected 'HIERARCHY', found '\{'"):
        bvh.load_bvh(path)
    path.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(MalformedClipError, match="not a text file"):
        bvh.load_bvh(path)


@pytest.mark.parametrize("old, new, message", [
    ("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Wrotation Yrotation",
     r"joint 'B': unknown channel 'Wrotation'"),
    ("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 4 Zrotation Xrotation Yrotation",
     r"joint 'B': unknown channel 'JOINT'"),
    ("OFFSET 0.000000 0.000000 20.000000", "OFFSET 0.000000 zero 20.000000",
     r"joint 'C': OFFSET: 'zero' is not a number"),
    ("JOINT C", "JOINT B", r"joint 'B' appears twice"),
    ("End Site", "Begin Site", r"unexpected 'Begin' inside joint 'C'"),
    ("ROOT A", "ROOT", r"joint without a name \(found '\{'\)"),
])
def test_broken_hierarchy(tmp_path, old, new, message):
    text = good_chain_text()
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: line \d+: .*" + message):
        bvh.load_bvh(path)


def test_missing_closing_brace(tmp_path):
    lines = good_chain_text().splitlines()
    motion = lines.index("MOTION")
    path = write(tmp_path, "\n".join(lines[:motion - 1] + lines[motion:]))  # drop the root's "}"
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: line \d+: hierarchy ends early.*closing joint 'A'"):
        bvh.load_bvh(path)


def test_wrong_value_count_names_frame(tmp_path):
    frames = np.zeros((4, 12)).tolist()
    frames[2] = frames[2][:-1]
    path = write(tmp_path, bvh_text(CHAIN, frames))
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: frame 2 \(line \d+\): expected 12 values .* got 11"):
        bvh.load_bvh(path)
    text = good_chain_text(3).replace("\n0.0 0.0", "\n0.0 x", 1)
    with pytest.raises(MalformedClipError, match=r"frame 0 \(line \d+\): value 'x' is not a number"):
        bvh.load_bvh(write(tmp_path, text))


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_names_frame_and_joint(tmp_path, bad):
    frames = np.zeros((4, 12))
    frames[3, 7] = float(bad)
    path = write(tmp_path, bvh_text(CHAIN, frames))
    with pytest.raises(NonFiniteValueError, match=r"bad\.bvh: frame 3: value 7 \(joint 'B', channel xrotation\)"):
        bvh.load_bvh(path)


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan")])
def test_bad_frame_time(tmp_path, dt):
    path = write(tmp_path, bvh_text(CHAIN, np.zeros((3, 12)), frame_time=dt))
    with pytest.raises(FrameTimeError, match=r"bad\.bvh: line \d+: frame time .* is not a positive number"):
        bvh.load_bvh(path)


def test_empty_clips(tmp_path):
    with pytest.raises(EmptyClipError, match=r"bad\.bvh: the clip has no frames \(Frames: 0"):
        bvh.load_bvh(write(tmp_path, bvh_text(CHAIN, [])))
    with pytest.raises(EmptyClipError, match=r"bad\.bvh: 1 frame\(s\); a one-shot clip needs at least 2"):
        bvh.load_bvh(write(tmp_path, bvh_text(CHAIN, np.zeros((1, 12)))))
    with pytest.raises(EmptyClipError, match=r"a looping clip needs at least 3"):
        bvh.load_bvh(write(tmp_path, bvh_text(CHAIN, np.zeros((2, 12)))), loops=True)
    with pytest.raises(EmptyClipError, match=r"bad\.bvh: the file is empty"):
        bvh.load_bvh(write(tmp_path, "\n \n"))


def test_mapping_errors(tmp_path):
    path = write_rig(tmp_path, [rig_frame(), rig_frame()], name="rig.bvh")
    with pytest.raises(UnknownJointError, match=r"rig\.bvh: mapping names joint 'left_wing'"):
        bvh.load_bvh(path, mapping=dict(bvh.CMU_MAPPING, left_wing="LeftArm"))
    with pytest.raises(UnknownJointError, match=r"rig\.bvh: no joint 'LeftUpLegg' .*\(mapping for joint 'left_hip'\)"):
        bvh.load_bvh(path, mapping=dict(bvh.CMU_MAPPING, left_hip="LeftUpLegg"))
    partial = {k: v for k, v in bvh.CMU_MAPPING.items() if k != "right_elbow"}
    with pytest.raises(UnknownJointError, match=r"mapping has no entry for joint\(s\) right_elbow"):
        bvh.load_bvh(path, mapping=partial)
    with pytest.raises(UnknownJointError, match=r"mapping 'left_knee' -> 'RightLeg': .* not below 'LeftUpLeg'"):
        bvh.load_bvh(path, mapping=dict(bvh.CMU_MAPPING, left_knee="RightLeg"))
    with pytest.raises(UnknownJointError, match=r"unknown mapping preset 'vicon'"):
        bvh.load_bvh(path, mapping="vicon")


def test_motion_header_errors(tmp_path):
    text = good_chain_text(3)
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: line \d+: frame count 'three' is not an integer"):
        bvh.load_bvh(write(tmp_path, text.replace("Frames: 3", "Frames: three")))
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: line \d+: expected 'Frame Time: <seconds>'"):
        bvh.load_bvh(write(tmp_path, text.replace("Frame Time:", "FrameTime:")))
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: line \d+: 'Frames: 2' but there are 3 frame lines"):
        bvh.load_bvh(write(tmp_path, text.replace("Frames: 3", "Frames: 2")))
    with pytest.raises(MalformedClipError, match=r"bad\.bvh: no MOTION section"):
        bvh.load_bvh(write(tmp_path, text[: text.index("MOTION")]))
    tight = text.replace("Frame Time: ", "Frame Time:").replace("Frames: 3", "FRAMES:3").replace("\n", "\r\n")
    clip = bvh.load_bvh(write(tmp_path, tight, name="tight.bvh"))
    assert clip.n_frames == 3 and clip.dt == pytest.approx(1 / 30, rel=1e-12)


@pytest.mark.parametrize("name", ["walk", "punch"])
def test_shipped_clip_round_trips_through_cmu_style_bvh(tmp_path, name):
    """Write a shipped clip as a CMU-style BVH (T-pose rest, facing +z, Z-Y-X Euler in degrees,
    centimetres), by inverting the documented retargeting by hand; loading it must give the
    clip's channels back."""
    clip = mocap.shipped_clip(name)
    conv = Rotation.from_matrix(bvh.source_to_zup("y", "z"))
    up = Rotation.from_rotvec([math.pi / 2, 0, 0])  # our arm-down rest -> the rig's T-pose arms
    align = {"left_shoulder": up, "left_elbow": up, "right_shoulder": up.inv(), "right_elbow": up.inv()}
    ours_of = {v: k for k, v in bvh.CMU_MAPPING.items()}
    ident = Rotation.identity()
    rows = []
    for t in range(clip.n_frames):
        root_src = conv.inv().apply(clip.root_pos[t]) / 0.01
        q = clip.root_quat[t]
        root_rot = conv.inv() * Rotation.from_quat([q[1], q[2], q[3], q[0]]) * conv
        row = list(root_src) + list(root_rot.as_euler("ZYX", degrees=True))
        for bvh_name in RIG_NAMES[1:]:
            ours = ours_of.get(bvh_name)
            if ours is None:
                row += [0.0, 0.0, 0.0]
                continue
            i = clip.channel_index(f"{ours}_x" if mocap.JOINT_KINDS[ours] == "spherical" else ours)
            local = (Rotation.from_rotvec(clip.angles[t, i:i + 3]) if mocap.JOINT_KINDS[ours] == "spherical"
                     else Rotation.from_rotvec(clip.angles[t, i] * mocap.REVOLUTE_AXIS_ZUP))
            parent = bvh.PARENTS[ours]
            rot = align.get(parent, ident) * local * align.get(ours, ident).inv()
            row += list((conv.inv() * rot * conv).as_euler("ZYX", degrees=True))
        rows.append(row)
    path = write_rig(tmp_path, rows, name=f"{name}.bvh")
    back = bvh.load_bvh(path, mapping="cmu", loops=False)
    np.testing.assert_allclose(back.angles, clip.angles, atol=1e-9)
    np.testing.assert_allclose(back.root_pos, clip.root_pos, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(back.root_quat * clip.root_quat, axis=1)), 1.0, atol=1e-9)
