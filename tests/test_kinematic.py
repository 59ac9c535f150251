"""Vectorised rotations and hinge conversion against scipy / mocap, forward kinematics, ground
propagation without foot skating."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synergait.controllers import kinematic as K
from synergait.learning import mocap


def test_rotvec_to_matrix_matches_scipy():
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(size=(500, 3)) * 1.2, rng.normal(size=(20, 3)) * 1e-6, np.zeros((1, 3))])
    assert np.abs(K.rotvec_to_matrix(v) - Rotation.from_rotvec(v).as_matrix()).max() < 1e-12


def test_euler_yxz_matches_scipy():
    rng = np.random.default_rng(1)
    e = np.stack([rng.uniform(-3, 3, 400), rng.uniform(-1.4, 1.4, 400), rng.uniform(-3, 3, 400)], 1)
    R = Rotation.from_euler("YXZ", e).as_matrix()
    assert np.abs(K.matrix_to_euler_yxz(R) - e).max() < 1e-9


def test_fast_hinges_equal_the_reference_per_pose():
    rng = np.random.default_rng(2)
    poses = rng.normal(scale=0.6, size=(200, len(mocap.CHANNELS)))
    ref = mocap.channels_to_hinges(poses[:, None, :])[:, 0]  # one pose at a time: no unwrapping across rows
    got = K.channels_to_hinges_fast(poses)
    assert got.shape == (200, len(mocap.HINGES))
    assert np.abs(got - ref).max() < 1e-9
    clip = mocap.shipped_clip("walk")  # and on real data (the clip stays far from gimbal lock)
    assert np.abs(K.channels_to_hinges_fast(clip.angles) - mocap.hinge_targets(clip)).max() < 1e-9


def test_forward_kinematics_zero_pose_and_knee_flexion():
    D = len(mocap.CHANNELS)
    pts, yaw = K.forward_kinematics(np.zeros((1, D)))
    P = dict(zip(K.POINTS, pts[0]))
    assert np.allclose(P["right_ankle"], [0, -0.085, -0.831])
    assert np.allclose(P["left_toe"], [0.1335, 0.085, -0.881])
    assert np.allclose(P["right_hand"], [-0.024, -0.183, 0.236 + 0.244 - 0.274 - 0.259])
    assert np.allclose(yaw, 0)
    q = np.zeros((1, D))
    q[0, mocap.CHANNELS.index("right_knee")] = -0.5  # negative = flexion
    P2 = dict(zip(K.POINTS, K.forward_kinematics(q)[0][0]))
    assert P2["right_ankle"][0] == pytest.approx(-0.410 * np.sin(0.5))  # shank swings backwards
    assert P2["right_ankle"][2] == pytest.approx(-0.421 - 0.410 * np.cos(0.5))


def test_forward_kinematics_puts_the_clip_on_the_ground():
    clip = mocap.shipped_clip("walk")
    q = clip.root_quat
    R = Rotation.from_quat(np.concatenate([q[:, 1:], q[:, :1]], 1)).as_matrix()
    pts, _ = K.forward_kinematics(clip.angles, R, clip.root_pos)
    low = pts[:, list(K.SOLE_POINTS), 2].min(axis=1)
    assert low.min() > -0.01 and low.max() < 0.03  # some sole point is always near z = 0


def _propagate(angles, n_cycles=6, **kw):
    kc = K.KinematicCharacters(angles.shape[1], **kw)
    roots, pts, contacts = [], [], []
    for t in range(len(angles)):
        pts.append(kc.update(angles[t]))
        roots.append(kc.root_pos.copy())
        contacts.append(kc.contact.copy())
    return np.array(roots), np.array(pts), np.array(contacts)


def test_propagation_pins_the_contact_point_and_matches_the_clip_speed():
    clip = mocap.shipped_clip("walk")
    A = np.tile(clip.angles, (6, 1))[:, None, :]  # (T, 1 char, D)
    roots, pts, contacts = _propagate(A)
    sole = pts[:, 0, list(K.SOLE_POINTS)]  # (T, 4, 3)
    assert np.abs(sole[:, :, 2].min(axis=1)).max() < 1e-12  # lowest sole point on the ground
    # the contact point chosen at t has not moved at t + 1 (no skating of the pinned point)
    c = contacts[:-1, 0]
    moved = sole[1:][np.arange(len(c)), c, :2] - sole[:-1][np.arange(len(c)), c, :2]
    assert np.abs(moved).max() < 1e-12
    speed = K.propagation_speed(roots, clip.dt, clip.n_frames * clip.dt)[0]
    assert speed == pytest.approx(clip.mean_speed, rel=0.04)  # 0.957 vs 0.978 m/s (upright pelvis)
    skate = K.foot_skate(pts, clip.dt)
    assert skate["mean_m_s"] < 0.1 and 0.4 < skate["contact_fraction"] < 0.7


def test_propagation_is_vectorised_over_characters():
    clip = mocap.shipped_clip("walk")
    A1 = np.tile(clip.angles, (2, 1))
    A = np.stack([A1, np.roll(A1, 7, axis=0)], axis=1)  # two characters, different phases
    roots, _, _ = _propagate(A, start_pos=np.array([[0.0, 0.0], [5.0, 1.0]]), start_yaw=np.array([0.0, 1.0]))
    r0, _, _ = _propagate(A[:, :1])
    assert np.abs(roots[:, 0] - r0[:, 0]).max() < 1e-12
    r1, _, _ = _propagate(A[:, 1:], start_pos=np.array([[5.0, 1.0]]), start_yaw=np.array([1.0]))
    assert np.abs(roots[:, 1] - r1[:, 0]).max() < 1e-12


def test_direct_rotvec_to_euler_equals_the_matrix_path_also_near_zero():
    rng = np.random.default_rng(3)
    v = np.concatenate([rng.normal(size=(500, 3)) * 1.2, rng.normal(size=(20, 3)) * 1e-7, np.zeros((1, 3))])
    want = K.matrix_to_euler_yxz(K.rotvec_to_matrix(v))
    got = np.stack(K.rotvec_to_euler_yxz(v[:, 0], v[:, 1], v[:, 2]), axis=-1)
    assert np.abs(got - want).max() < 1e-9
    assert np.all(np.isfinite(got)) and np.abs(got[-1]).max() == 0.0


@pytest.mark.parametrize("rows", [1, 3, 16, 200])
def test_compiled_hinge_conversion_equals_the_numpy_expressions_bit_for_bit(rows):
    """channels_to_hinges_fast compiles rotvec_to_euler_yxz's arithmetic around numpy's sin / arcsin /
    arctan2: its hinges must equal the numpy expressions exactly (the physics rollouts are chaotic, so
    a last-bit difference would change every one), near the zero rotation and for NaN too."""
    rng = np.random.default_rng(rows)
    poses = rng.normal(scale=0.8, size=(rows, len(mocap.CHANNELS)))
    poses[0, :3] = 1e-9 * rng.normal(size=3)  # a rotation at the 1e-12 floor
    if rows > 3:
        poses[1, 3:6] = 0.0
        poses[2, 6] = np.nan
    L = K.HingeLayout.build()
    v = poses[:, L.sph_cols]
    a, b, c = K.rotvec_to_euler_yxz(v[..., 0], v[..., 1], v[..., 2])
    want = np.empty((rows, L.n_hinges))
    want[:, L.sph_out[:, 0]], want[:, L.sph_out[:, 1]], want[:, L.sph_out[:, 2]] = a, b, c
    want[:, L.rev_out] = poses[:, L.rev_cols]
    got = K.channels_to_hinges_fast(poses)
    assert np.array_equal(got, want, equal_nan=True)
    assert np.array_equal(K.channels_to_hinges_fast(poses[0]), want[0], equal_nan=True)  # one pose (D,)
