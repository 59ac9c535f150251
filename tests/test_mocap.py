"""Mocap clips: shipped clips, sign-flip removal, resample / tile, hinge targets vs MuJoCo, bad input."""

from __future__ import annotations

import json
import math
import warnings

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from synergait.learning import mocap
from synergait.learning.errors import (
    EmptyClipError,
    FrameTimeError,
    MalformedClipError,
    NonFiniteValueError,
    UnknownJointError,
)

ALL_SHIPPED = mocap.SHIPPED_GAITS + mocap.SHIPPED_ONE_SHOTS + ("jump",)
# frames in the file (PROVENANCE.md); a looping clip drops its last frame (= the first pose)
FILE_FRAMES = {"walk": 39, "walk_forward": 38, "turn_left0": 38, "turn_left1": 38, "turn_right0": 38,
               "turn_right1": 38, "punch": 65, "kick": 47, "jump": 107}


@pytest.fixture(scope="module")
def clips():
    return {name: mocap.shipped_clip(name) for name in ALL_SHIPPED}


# ---------------------------------------------------------------------------------------------
# shipped clips


@pytest.mark.parametrize("name", ALL_SHIPPED)
def test_shipped_clip_loads(clips, name):
    clip = clips[name]
    loops = name not in mocap.SHIPPED_ONE_SHOTS
    assert clip.loops is loops
    assert clip.angles.shape == (FILE_FRAMES[name] - (1 if loops else 0), 28)
    assert clip.channels == mocap.CHANNELS and clip.joints == mocap.SKELETON
    assert clip.root_pos.shape == (clip.n_frames, 3) and clip.root_quat.shape == (clip.n_frames, 4)
    assert np.isfinite(clip.angles).all()
    np.testing.assert_allclose(np.linalg.norm(clip.root_quat, axis=1), 1.0, atol=1e-12)
    assert clip.dt > 0 and clip.source.endswith(f"{name}.txt")
    assert mocap.load_clip(name).angles.tobytes() == clip.angles.tobytes()


@pytest.mark.parametrize("name", ALL_SHIPPED)
def test_shipped_channels_continuous(clips, name):
    clip = clips[name]
    a = np.vstack([clip.angles, clip.angles[:1]]) if clip.loops else clip.angles  # the seam counts too
    assert np.abs(np.diff(a, axis=0)).max() < 1.0
    # quaternion signs of the root continuous too
    assert (np.sum(clip.root_quat[1:] * clip.root_quat[:-1], axis=1) > 0).all()


def test_walk_speed_and_cycle(clips):
    walk = clips["walk"]
    assert walk.duration == pytest.approx(1.267, abs=0.001)
    assert walk.mean_speed == pytest.approx(0.978, rel=0.01)
    assert walk.dt == pytest.approx(1 / 30, rel=1e-3)


def test_path_speed_is_the_arc_of_a_turn(clips):
    """A straight walk's path speed is its chord plus sway; a sharp turn's arc is clearly longer than its
    chord (turn_right0 turns 1.7 rad a cycle)."""
    walk, turn = clips["walk"], clips["turn_right0"]
    assert walk.mean_speed < walk.path_speed < 1.01 * walk.mean_speed
    assert turn.path_speed == pytest.approx(0.790, abs=0.002)
    assert turn.path_speed > 1.07 * turn.mean_speed


def test_z_up_frames(clips):
    """Standing pelvis about 0.86 m up along +z, walking along +x (PROVENANCE.md)."""
    walk = clips["walk"]
    assert 0.75 < walk.root_pos[:, 2].mean() < 0.95
    assert walk.cycle_root_delta[0] > 0.9 * np.linalg.norm(walk.cycle_root_delta)


def test_knee_flexion_negative(clips):
    walk = clips["walk"]
    for knee in ("left_knee", "right_knee"):
        assert walk.angles[:, walk.channel_index(knee)].max() < 0.0


def test_quat_to_zup_matches_yup_to_zup():
    rng = np.random.default_rng(0)
    rot = Rotation.random(20, random_state=rng)
    q = np.concatenate([rot.as_quat()[:, 3:], rot.as_quat()[:, :3]], axis=1)
    z = mocap.quat_to_zup(q)
    got = Rotation.from_quat(np.concatenate([z[:, 1:], z[:, :1]], axis=1)).as_matrix()
    want = mocap.YUP_TO_ZUP @ rot.as_matrix() @ mocap.YUP_TO_ZUP.T
    np.testing.assert_allclose(got, want, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# sign flips


def test_rotation_through_pi_is_continuous():
    """A rotation about a fixed axis from 2.6 to 3.7 rad: the per-frame (canonical) axis-angle
    jumps to the opposite axis at pi; ours runs straight through."""
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    theta = np.linspace(2.6, 3.7, 45)
    rot = Rotation.from_rotvec(theta[:, None] * axis)
    xyzw = rot.as_quat()  # scipy picks w >= 0: the quaternion hemisphere flips at pi
    raw = rot.as_rotvec()
    assert np.linalg.norm(np.diff(raw, axis=0), axis=1).max() > 6.0  # the sign flip (|jump| about 2 pi)
    ours = mocap.quat_to_axis_angle(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1))
    np.testing.assert_allclose(ours, theta[:, None] * axis, atol=1e-12)
    assert np.abs(np.diff(ours, axis=0)).max() < 0.03


def test_continuous_quaternions_flips_only_signs():
    rng = np.random.default_rng(1)
    q = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.2, (50, 3)), axis=0)).as_quat()
    q = q * rng.choice([-1.0, 1.0], size=(50, 1))
    c = mocap.continuous_quaternions(q)
    assert c[0, 0] >= 0
    assert (np.sum(c[1:] * c[:-1], axis=1) > 0).all()
    np.testing.assert_allclose(np.abs(np.sum(c * q, axis=1)), 1.0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# resample and tile


def synthetic_loop(T=40, dt=0.03):
    """A looping clip whose channels are smooth periodic functions of time (known exactly)."""
    t = np.arange(T) * dt
    period = T * dt
    angles = np.stack([0.4 * np.sin(2 * np.pi * t / period + k) + 0.1 * np.cos(4 * np.pi * t / period + 2 * k)
                       for k in range(28)], axis=1)
    root_pos = np.stack([1.0 * t, 0.02 * np.sin(2 * np.pi * t / period), 0.9 + 0 * t], axis=1)
    root_quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    clip = mocap.Clip("syn", dt, mocap.SKELETON, angles, root_pos, root_quat, True,
                      cycle_root_delta=np.array([period, 0.0, 0.0]))
    return clip, lambda tt: np.stack([0.4 * np.sin(2 * np.pi * tt / period + k)
                                      + 0.1 * np.cos(4 * np.pi * tt / period + 2 * k) for k in range(28)], axis=1)


def test_resample_keeps_shared_time_points(clips):
    walk = clips["walk"]
    double = mocap.resample(walk, 2 * walk.n_frames)
    assert double.n_frames == 2 * walk.n_frames and double.dt == pytest.approx(walk.dt / 2, rel=1e-12)
    assert double.duration == pytest.approx(walk.duration, rel=1e-12)
    np.testing.assert_allclose(double.angles[::2], walk.angles, atol=1e-12)
    np.testing.assert_allclose(double.root_pos[::2], walk.root_pos, atol=1e-12)
    assert double.mean_speed == pytest.approx(walk.mean_speed, rel=1e-12)


def test_resample_periodic_spline_error_small():
    clip, exact = synthetic_loop()
    out = mocap.resample(clip, 57)
    t_new = np.arange(57) * out.dt
    err = np.abs(out.angles - exact(t_new)).max()
    assert err < 2e-4
    back = mocap.resample(out, 40)
    assert np.abs(back.angles - clip.angles).max() < 2e-4


def test_resample_one_shot_keeps_ends(clips):
    kick = clips["kick"]
    out = mocap.resample(kick, 100)
    assert out.duration == pytest.approx(kick.duration, rel=1e-12)
    np.testing.assert_allclose(out.angles[[0, -1]], kick.angles[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(out.root_pos[[0, -1]], kick.root_pos[[0, -1]], atol=1e-12)
    with pytest.raises(ValueError, match="cannot resample to 1 frames"):
        mocap.resample(kick, 1)


def test_tile_repeats_exactly(clips):
    walk = clips["walk"]
    T = walk.n_frames
    tiled = mocap.tile(walk, 3)
    assert tiled.n_frames == 3 * T and tiled.loops
    assert tiled.duration == pytest.approx(3 * walk.duration, rel=1e-12)
    for k in range(3):
        np.testing.assert_array_equal(tiled.angles[k * T:(k + 1) * T], walk.angles)
        np.testing.assert_array_equal(tiled.root_quat[k * T:(k + 1) * T], walk.root_quat)
        np.testing.assert_allclose(tiled.root_pos[k * T:(k + 1) * T], walk.root_pos + k * walk.cycle_root_delta,
                                   atol=1e-12)
    np.testing.assert_allclose(tiled.cycle_root_delta, 3 * walk.cycle_root_delta, atol=1e-12)
    assert tiled.mean_speed == pytest.approx(walk.mean_speed, rel=1e-12)
    with pytest.raises(ValueError, match="one-shot"):
        mocap.tile(clips["punch"], 2)


# ---------------------------------------------------------------------------------------------
# hinge targets vs MuJoCo

TWO_JOINTS = (("hip", "spherical"), ("knee", "revolute"))
HINGE_MJCF = """
<mujoco>
  <worldbody>
    <body name="thigh" pos="0 0 1">
      <joint name="hip_y" type="hinge" axis="0 1 0"/>
      <joint name="hip_x" type="hinge" axis="1 0 0"/>
      <joint name="hip_z" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.05"/>
      <body name="shank" pos="0 0 -0.42">
        <joint name="knee" type="hinge" axis="0 -1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _xmat(data, body):
    return data.body(body).xmat.reshape(3, 3).copy()


def test_hinge_targets_reproduce_rotations_in_mujoco():
    assert mocap.hinge_names(TWO_JOINTS) == ("hip_y", "hip_x", "hip_z", "knee")
    model = mujoco.MjModel.from_xml_string(HINGE_MJCF)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    rotvecs = Rotation.random(25, random_state=rng).as_rotvec() * rng.uniform(0.1, 1.0, (25, 1))
    knees = rng.uniform(-2.0, 0.3, 25)
    channels = np.concatenate([rotvecs, knees[:, None]], axis=1)  # (25, 4)
    hinges = mocap.channels_to_hinges(channels, TWO_JOINTS)
    names = mocap.hinge_names(TWO_JOINTS)
    adr = [model.joint(n).qposadr[0] for n in names]
    worst = 0.0
    for t in range(len(channels)):
        data.qpos[:] = 0.0
        data.qpos[adr] = hinges[t]
        mujoco.mj_kinematics(model, data)
        r_hip = Rotation.from_rotvec(channels[t, :3])
        r_knee = Rotation.from_rotvec(channels[t, 3] * mocap.REVOLUTE_AXIS_ZUP)
        worst = max(worst, np.abs(_xmat(data, "thigh") - r_hip.as_matrix()).max(),
                    np.abs(_xmat(data, "shank") - (r_hip * r_knee).as_matrix()).max())
        # xquat equals the channel's quaternion up to sign
        xyzw = r_hip.as_quat()
        assert abs(float(np.dot(data.body("thigh").xquat, np.r_[xyzw[3], xyzw[:3]]))) == pytest.approx(1.0, abs=1e-9)
    assert worst < 1e-9


def test_hinges_to_channels_round_trip():
    rng = np.random.default_rng(11)
    rotvecs = Rotation.random(200, random_state=rng).as_rotvec() * 0.999  # angle < pi: canonical
    channels = np.concatenate([rotvecs, rng.uniform(-2, 0, (200, 1))], axis=1)
    back = mocap.hinges_to_channels(mocap.channels_to_hinges(channels, TWO_JOINTS), TWO_JOINTS)
    np.testing.assert_allclose(back, channels, atol=1e-9)


def test_shipped_hinge_targets_round_trip(clips):
    """Whole clips: hinge targets are continuous in time and give back the same rotations."""
    for name in ALL_SHIPPED:
        clip = clips[name]
        h = mocap.hinge_targets(clip)
        assert h.shape == (clip.n_frames, len(mocap.HINGES))
        assert np.abs(np.diff(h, axis=0)).max() < 1.5
        back = mocap.hinges_to_channels(h)
        col = 0
        for _, kind in mocap.SKELETON:
            if kind == "spherical":
                a = Rotation.from_rotvec(back[:, col:col + 3]).as_matrix()
                b = Rotation.from_rotvec(clip.angles[:, col:col + 3]).as_matrix()
                np.testing.assert_allclose(a, b, atol=1e-9)
                col += 3
            else:
                np.testing.assert_allclose(back[:, col], clip.angles[:, col], atol=1e-12)
                col += 1
    walk = clips["walk"]
    h, vel = mocap.hinge_targets(walk), mocap.hinge_velocities(walk)
    assert vel.shape == (walk.n_frames, len(mocap.HINGES))
    np.testing.assert_allclose(vel[0], (h[1] - h[-1]) / (2 * walk.dt), atol=1e-12)  # periodic at the seam


unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.tuples(unit, unit, unit, unit).filter(lambda q: 0.1 < math.sqrt(sum(v * v for v in q))),
       st.floats(-3.0, 3.0, allow_nan=False))
def test_property_axis_angle_hinge_round_trip(q, knee):
    rot = Rotation.from_quat(q)
    channels = np.r_[rot.as_rotvec(), knee]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's gimbal-lock notice at roll = +-90 deg
        hinges = mocap.channels_to_hinges(channels, TWO_JOINTS)
    back = mocap.hinges_to_channels(hinges, TWO_JOINTS)
    assert hinges.shape == (4,)
    # scipy treats a roll within 1e-7 rad of +-90 deg as gimbal lock (third angle set to 0): the
    # decomposition is then off by up to 2 x that distance in the matrix (measured: 2.0e-7 at 1e-7,
    # 1e-15 at 2e-7), e.g. 6e-8 for q = (0, 1, 1, 6e-8) (hypothesis seed 2); exact elsewhere
    GIMBAL_ATOL = 2.5e-7
    np.testing.assert_allclose(Rotation.from_rotvec(back[:3]).as_matrix(), rot.as_matrix(), atol=GIMBAL_ATOL)
    assert back[3] == knee
    # the hinges are intrinsic y, x, z
    y, x, z = hinges[:3]
    composed = Rotation.from_rotvec([0, y, 0]) * Rotation.from_rotvec([x, 0, 0]) * Rotation.from_rotvec([0, 0, z])
    np.testing.assert_allclose(composed.as_matrix(), rot.as_matrix(), atol=GIMBAL_ATOL)


@settings(max_examples=100, deadline=None)
@given(st.tuples(unit, unit, unit).filter(lambda v: math.sqrt(sum(a * a for a in v)) > 0.1),
       st.floats(-12.0, 12.0, allow_nan=False))
def test_property_quat_axis_angle_continuous(axis, angle):
    """Any fixed-axis sweep, through pi, 2 pi or further, comes back as the straight line it was."""
    n = np.asarray(axis) / np.linalg.norm(axis)
    theta = np.linspace(0.0, angle, 60)
    xyzw = Rotation.from_rotvec(theta[:, None] * n).as_quat() * np.where(np.arange(60) % 3 == 0, -1.0, 1.0)[:, None]
    ours = mocap.quat_to_axis_angle(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1))
    np.testing.assert_allclose(ours, theta[:, None] * n, atol=1e-9)


def test_hinges_continuous_through_gimbal_lock():
    """An arm raised sideways past horizontal (roll through 90 deg) with some pitch and yaw:
    the per-frame Euler solution jumps by about pi in pitch and yaw; the time series does not."""
    roll = np.linspace(60, 120, 40) * math.pi / 180  # 40 samples: never exactly 90 (gimbal lock)
    rot = Rotation.from_euler("YXZ", np.stack([0.3 + 0 * roll, roll, -0.2 + 0 * roll], axis=1))
    channels = rot.as_rotvec()
    joints = (("shoulder", "spherical"),)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        per_frame = mocap.channels_to_hinges(channels, joints, continuous=False)
        series = mocap.channels_to_hinges(channels, joints)
    assert np.abs(np.diff(per_frame, axis=0)).max() > 3.0
    np.testing.assert_allclose(series, np.stack([0.3 + 0 * roll, roll, -0.2 + 0 * roll], axis=1), atol=1e-6)
    back = Rotation.from_rotvec(mocap.hinges_to_channels(series, joints)).as_matrix()
    np.testing.assert_allclose(back, rot.as_matrix(), atol=1e-9)


# ---------------------------------------------------------------------------------------------
# bad DeepMimic input


def _frame(dt=1 / 30):
    ident = [1.0, 0.0, 0.0, 0.0]
    row = [dt, 0.0, 0.9, 0.0] + ident
    for _, kind in mocap.SKELETON:
        row += ident if kind == "spherical" else [0.0]
    return row


def write_clip(tmp_path, frames, loop="wrap", name="bad.txt", text=None):
    path = tmp_path / name
    path.write_text(text if text is not None else json.dumps({"Loop": loop, "Frames": frames}))
    return path


def test_frame_width_is_44():
    assert mocap.DEEPMIMIC_FRAME_WIDTH == 44 == len(_frame())


def test_deepmimic_truncated_and_non_json(tmp_path):
    good = json.dumps({"Loop": "wrap", "Frames": [_frame()] * 4})
    with pytest.raises(MalformedClipError, match=r"bad\.txt: not valid JSON \(truncated.*line 1 column"):
        mocap.load_deepmimic(write_clip(tmp_path, None, text=good[: len(good) // 2]))
    with pytest.raises(MalformedClipError, match=r"bad\.txt: not valid JSON"):
        mocap.load_deepmimic(write_clip(tmp_path, None, text="HIERARCHY\nROOT Hips\n"))
    with pytest.raises(MalformedClipError, match=r"bad\.txt: no 'Frames' list"):
        mocap.load_deepmimic(write_clip(tmp_path, None, text='{"Loop": "wrap"}'))
    with pytest.raises(MalformedClipError, match=r"bad\.txt: unknown Loop mode 'forever'"):
        mocap.load_deepmimic(write_clip(tmp_path, [_frame()] * 4, loop="forever"))


def test_deepmimic_wrong_value_count(tmp_path):
    frames = [_frame() for _ in range(5)]
    frames[3] = frames[3][:-2]
    with pytest.raises(MalformedClipError, match=r"bad\.txt: frame 3: expected 44 values, got 42"):
        mocap.load_deepmimic(write_clip(tmp_path, frames))
    frames = [_frame() for _ in range(5)]
    frames[1][9] = "0.5"
    with pytest.raises(MalformedClipError, match=r"bad\.txt: frame 1: value 9 is '0\.5', not a number"):
        mocap.load_deepmimic(write_clip(tmp_path, frames))


def test_deepmimic_zero_quaternion(tmp_path):
    frames = [_frame() for _ in range(4)]
    frames[2][12:16] = [0.0, 0.0, 0.0, 0.0]  # neck
    with pytest.raises(MalformedClipError, match=r"bad\.txt: frame 2: joint 'neck' has a zero quaternion"):
        mocap.load_deepmimic(write_clip(tmp_path, frames))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_deepmimic_non_finite(tmp_path, bad):
    frames = [_frame() for _ in range(4)]
    frames[2][20] = bad  # json.dumps writes NaN / Infinity, which json.loads reads back
    with pytest.raises(NonFiniteValueError, match=r"bad\.txt: frame 2: value 20 is"):
        mocap.load_deepmimic(write_clip(tmp_path, frames))


@pytest.mark.parametrize("dt, frame", [(0.0, 1), (-0.03, 2)])
def test_deepmimic_bad_frame_time(tmp_path, dt, frame):
    frames = [_frame() for _ in range(4)]
    frames[frame][0] = dt
    with pytest.raises(FrameTimeError, match=rf"bad\.txt: frame {frame}: frame time {dt} s is not positive"):
        mocap.load_deepmimic(write_clip(tmp_path, frames))


def test_deepmimic_non_uniform_frame_time(tmp_path):
    frames = [_frame() for _ in range(6)]
    frames[2][0] = 0.05
    with pytest.raises(FrameTimeError, match=r"bad\.txt: frame 2: frame time 0\.05 s differs"):
        mocap.load_deepmimic(write_clip(tmp_path, frames))


def test_deepmimic_empty(tmp_path):
    with pytest.raises(EmptyClipError, match=r"bad\.txt: the clip has no frames"):
        mocap.load_deepmimic(write_clip(tmp_path, []))
    with pytest.raises(EmptyClipError, match=r"bad\.txt: 2 frame\(s\); a looping clip needs at least 3"):
        mocap.load_deepmimic(write_clip(tmp_path, [_frame()] * 2))
    with pytest.raises(EmptyClipError, match=r"1 frame\(s\); a one-shot clip needs at least 2"):
        mocap.load_deepmimic(write_clip(tmp_path, [_frame()], loop="none"))


def test_unknown_channel_and_clip_names(clips, tmp_path):
    with pytest.raises(UnknownJointError, match=r"clip 'walk': no channel 'left_wing_x'"):
        clips["walk"].channel_index("left_wing_x")
    with pytest.raises(FileNotFoundError, match=r"no shipped clip 'moonwalk'"):
        mocap.shipped_clip("moonwalk")
    with pytest.raises(FileNotFoundError, match=r"clip 'moonwalk': no such file"):
        mocap.load_clip("moonwalk")
