"""Kinematic characters: synthesized joint angles -> 3-D skeleton moved over the ground by the
thesis' propagation rule (SEED-DIGEST sec. 6, ch. 5.1.2), vectorised over characters.

Also the vectorised rotation helpers the controller uses each tick (axis-angle -> matrix,
channels -> humanoid hinge angles), each with scipy-based reference implementations in
:mod:`synergait.learning.mocap` that the tests compare against.

Skeleton (Z-up: x forward, y left, z up; metres; /work/shared/mocap/PROVENANCE.md): pelvis root;
chest joint 0.236 above the pelvis, neck 0.224 above the chest, hips at y = -/+0.085 (right, left),
knee 0.421 below the hip, ankle 0.410 below the knee, foot sole 0.05 below the ankle with heel
0.0435 behind and toe 0.1335 in front of it; shoulders at (-0.024, -/+0.183, 0.244) from the
chest joint, elbow 0.274 below the shoulder, hand 0.259 below the elbow. A joint rotation acts in
its parent's frame: ``p_child = p_joint + R_parent_chain @ offset``.

Propagation (per character, each tick): the lowest sole point (heel or toe of either foot) is
the contact point. It is pinned in the world: the heading yaw turns with the stance foot's yaw
change (``pin_rotation``), the pelvis moves horizontally so the contact point stays where it was,
and the pelvis height puts the lowest sole point on the ground (z = 0). The pelvis itself stays
upright in the heading frame apart from an optional constant tilt (the synthesized channels do
not include the root's rotation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergait.angles import wrap
from synergait.learning import mocap

from . import cpg_kernel

# ---------------------------------------------------------------------------------------------
# rotations (vectorised)


def rotvec_to_matrix(v: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (..., 3) [rad] -> rotation matrices (..., 3, 3) (Rodrigues)."""
    v = np.asarray(v, dtype=float)
    th2 = np.einsum("...i,...i->...", v, v)
    th = np.sqrt(th2)
    small = th2 < 1e-8
    ths = np.where(small, 1.0, th)
    A = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    B = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / np.where(small, 1.0, th2))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    R = np.empty(v.shape[:-1] + (3, 3))
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    R[..., 0, 0] = 1.0 - B * (yy + zz)
    R[..., 0, 1] = -A * z + B * xy
    R[..., 0, 2] = A * y + B * xz
    R[..., 1, 0] = A * z + B * xy
    R[..., 1, 1] = 1.0 - B * (xx + zz)
    R[..., 1, 2] = -A * x + B * yz
    R[..., 2, 0] = -A * y + B * xz
    R[..., 2, 1] = A * x + B * yz
    R[..., 2, 2] = 1.0 - B * (xx + yy)
    return R


def axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) about one fixed unit axis (3,) by angles (...) [rad]."""
    return rotvec_to_matrix(np.asarray(angle, dtype=float)[..., None] * np.asarray(axis, dtype=float))


def yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """Rotations about z (..., 3, 3) by yaw (...) [rad]."""
    return axis_rotation(np.array([0.0, 0.0, 1.0]), yaw)


def matrix_to_euler_yxz(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> intrinsic y-x-z Euler angles (..., 3) [rad] with
    ``R = Ry(a) Rx(b) Rz(c)``, b in [-pi/2, pi/2] (same convention as scipy's ``as_euler("YXZ")``
    away from gimbal lock)."""
    b = np.arcsin(np.clip(-R[..., 1, 2], -1.0, 1.0))
    a = np.arctan2(R[..., 0, 2], R[..., 2, 2])
    c = np.arctan2(R[..., 1, 0], R[..., 1, 1])
    return np.stack([a, b, c], axis=-1)


@dataclass(frozen=True)
class HingeLayout:
    """Index arrays for channels (D,) -> hinges (H,), resolved once (house style 3)."""

    sph_cols: np.ndarray  # (n_sph, 3) channel columns of each spherical joint's axis-angle vector
    sph_out: np.ndarray  # (n_sph, 3) hinge columns of its (y, x, z) hinges
    rev_cols: np.ndarray  # (n_rev,) channel column of each revolute joint
    rev_out: np.ndarray  # (n_rev,) its hinge column
    n_hinges: int

    @classmethod
    def build(cls, joints=mocap.SKELETON) -> "HingeLayout":
        sc, so, rc, ro = [], [], [], []
        c = h = 0
        for _, kind in joints:
            if kind == "spherical":
                sc.append([c, c + 1, c + 2])
                so.append([h, h + 1, h + 2])
                c += 3
                h += 3
            else:
                rc.append(c)
                ro.append(h)
                c += 1
                h += 1
        return cls(np.array(sc, dtype=np.int64).reshape(-1, 3), np.array(so, dtype=np.int64).reshape(-1, 3),
                   np.array(rc, dtype=np.int64), np.array(ro, dtype=np.int64), h)


_DEFAULT_LAYOUT = HingeLayout.build()


def rotvec_to_euler_yxz(x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """Axis-angle vectors given by components x, y, z (...) [rad] -> intrinsic y-x-z Euler angles
    (a, b, c), each (...), as :func:`matrix_to_euler_yxz` of :func:`rotvec_to_matrix`, computing only
    the five matrix entries the angles need (the per-tick hinge conversion of the CPG).
    Rodrigues' coefficients as sin(t)/t and 2 sin^2(t/2)/t^2: no cancellation near t = 0."""
    xx, yy, zz = x * x, y * y, z * z
    t = np.maximum(np.sqrt(xx + yy + zz), 1e-12)
    A = np.sin(t) / t
    s = np.sin(0.5 * t) / t
    B = 2.0 * s * s
    b = np.arcsin(np.clip(A * x - B * (y * z), -1.0, 1.0))  # -R[1, 2]
    a = np.arctan2(A * y + B * (x * z), 1.0 - B * (xx + yy))  # R[0, 2], R[2, 2]
    c = np.arctan2(A * z + B * (x * y), 1.0 - B * (xx + zz))  # R[1, 0], R[1, 1]
    return a, b, c


def channels_to_hinges_fast(angles: np.ndarray, layout: HingeLayout = _DEFAULT_LAYOUT) -> np.ndarray:
    """Axis-angle channels (..., D) -> hinge angles (..., H) [rad], :data:`mocap.HINGES` order.

    :func:`mocap.channels_to_hinges` for one pose per row (no unwrapping along any axis: rows are
    characters, not time), the CPG's per-step conversion: :func:`rotvec_to_euler_yxz`'s arithmetic
    compiled (controllers/cpg_kernel.py), its sin / arcsin / arctan2 as numpy calls, so the result
    equals the numpy expressions bit for bit at a fraction of their call overhead.
    """
    angles = np.asarray(angles, dtype=float)
    rows = np.ascontiguousarray(angles.reshape(-1, angles.shape[-1]))
    t = cpg_kernel.rotvec_angles(rows, layout.sph_cols)
    arg, num, den = cpg_kernel.rotvec_euler_arguments(rows, layout.sph_cols, t, np.sin(t))
    out = cpg_kernel.hinges_from_euler(rows, np.arcsin(arg), np.arctan2(num, den), layout.sph_out,
                                       layout.rev_cols, layout.rev_out, layout.n_hinges)
    return out.reshape(angles.shape[:-1] + (layout.n_hinges,))


# ---------------------------------------------------------------------------------------------
# skeleton and forward kinematics

PELVIS_TO_CHEST = np.array([0.0, 0.0, 0.236])
CHEST_TO_NECK = np.array([0.0, 0.0, 0.224])
NECK_TO_HEAD = np.array([0.0, 0.0, 0.175])
HIP_OFFSET = {"right": np.array([0.0, -0.085, 0.0]), "left": np.array([0.0, 0.085, 0.0])}
HIP_TO_KNEE = np.array([0.0, 0.0, -0.421])
KNEE_TO_ANKLE = np.array([0.0, 0.0, -0.410])
ANKLE_TO_HEEL = np.array([-0.0435, 0.0, -0.05])
ANKLE_TO_TOE = np.array([0.1335, 0.0, -0.05])
SHOULDER_OFFSET = {"right": np.array([-0.024, -0.183, 0.244]), "left": np.array([-0.024, 0.183, 0.244])}
SHOULDER_TO_ELBOW = np.array([0.0, 0.0, -0.274])
ELBOW_TO_HAND = np.array([0.0, 0.0, -0.259])

#: Points returned by :func:`forward_kinematics`, in this order.
POINTS = ("pelvis", "chest", "neck", "head",
          "right_hip", "right_knee", "right_ankle", "right_heel", "right_toe",
          "left_hip", "left_knee", "left_ankle", "left_heel", "left_toe",
          "right_shoulder", "right_elbow", "right_hand", "left_shoulder", "left_elbow", "left_hand")
SOLE_POINTS = (POINTS.index("right_heel"), POINTS.index("right_toe"),
               POINTS.index("left_heel"), POINTS.index("left_toe"))
SOLE_FOOT = np.array([0, 0, 1, 1])  # 0 right, 1 left
#: Bones of the drawn skeleton, as pairs of :data:`POINTS` names, and as (B, 2) indices into them.
BONES = (("pelvis", "chest"), ("chest", "neck"), ("neck", "head"),
         ("pelvis", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"),
         ("right_ankle", "right_toe"), ("right_heel", "right_toe"),
         ("pelvis", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
         ("left_ankle", "left_toe"), ("left_heel", "left_toe"),
         ("chest", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_hand"),
         ("chest", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"))
BONE_INDEX = np.array([[POINTS.index(a), POINTS.index(b)] for a, b in BONES], dtype=np.int64)
HEAD_POINT = POINTS.index("head")


def _channel_slices(joints=mocap.SKELETON) -> dict[str, slice]:
    out, c = {}, 0
    for name, kind in joints:
        w = 3 if kind == "spherical" else 1
        out[name] = slice(c, c + w)
        c += w
    return out


_SLICES = _channel_slices()


def forward_kinematics(angles: np.ndarray, root_rot: np.ndarray | None = None,
                       root_pos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Skeleton points for poses (..., D) [rad] -> (points (..., P, 3) [m], foot yaw (..., 2) [rad]).

    root_rot: (..., 3, 3) pelvis orientation (default identity); root_pos: (..., 3) (default 0).
    Points in :data:`POINTS` order. Foot yaw: heading of each foot's x axis (right, left) in the
    frame of root_rot's parent (the world when root_rot is the world orientation).
    """
    angles = np.asarray(angles, dtype=float)
    lead = angles.shape[:-1]
    Rr = np.broadcast_to(np.eye(3), lead + (3, 3)) if root_rot is None else root_rot
    p0 = np.zeros(lead + (3,)) if root_pos is None else np.asarray(root_pos, dtype=float)
    S = _SLICES

    def rot(name):
        return rotvec_to_matrix(angles[..., S[name]])

    def hinge(name):
        return axis_rotation(mocap.REVOLUTE_AXIS_ZUP, angles[..., S[name].start])

    def mv(R, v):
        return np.einsum("...ij,j->...i", R, v)

    pts = {"pelvis": p0}
    Rc = Rr @ rot("chest")
    pts["chest"] = p0 + mv(Rr, PELVIS_TO_CHEST)
    pts["neck"] = pts["chest"] + mv(Rc, CHEST_TO_NECK)
    pts["head"] = pts["neck"] + mv(Rc @ rot("neck"), NECK_TO_HEAD)
    yaws = []
    for side in ("right", "left"):
        Rh = Rr @ rot(f"{side}_hip")
        hip = p0 + mv(Rr, HIP_OFFSET[side])
        Rk = Rh @ hinge(f"{side}_knee")
        knee = hip + mv(Rh, HIP_TO_KNEE)
        Ra = Rk @ rot(f"{side}_ankle")
        ankle = knee + mv(Rk, KNEE_TO_ANKLE)
        pts[f"{side}_hip"], pts[f"{side}_knee"], pts[f"{side}_ankle"] = hip, knee, ankle
        pts[f"{side}_heel"] = ankle + mv(Ra, ANKLE_TO_HEEL)
        pts[f"{side}_toe"] = ankle + mv(Ra, ANKLE_TO_TOE)
        yaws.append(np.arctan2(Ra[..., 1, 0], Ra[..., 0, 0]))
    for side in ("right", "left"):
        Rs = Rc @ rot(f"{side}_shoulder")
        sh = pts["chest"] + mv(Rc, SHOULDER_OFFSET[side])
        el = sh + mv(Rs, SHOULDER_TO_ELBOW)
        Re = Rs @ hinge(f"{side}_elbow")
        pts[f"{side}_shoulder"], pts[f"{side}_elbow"] = sh, el
        pts[f"{side}_hand"] = el + mv(Re, ELBOW_TO_HAND)
    return np.stack([pts[n] for n in POINTS], axis=-2), np.stack(yaws, axis=-1)


def tilt_matrix(pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Pelvis tilt in the heading frame: ``Ry(pitch) Rx(roll)`` (3, 3); pitch > 0 leans forward."""
    return axis_rotation(np.array([0.0, 1.0, 0.0]), pitch) @ axis_rotation(np.array([1.0, 0.0, 0.0]), roll)


# ---------------------------------------------------------------------------------------------
# propagation over the ground


class KinematicCharacters:
    """Kinematic characters moved over flat ground (z = 0) by stance-foot pinning, all at once.

    ``update(angles)`` with angles (n_chars, D) [rad] advances one tick; afterwards ``root_pos``
    (n_chars, 3) [m], ``yaw`` (n_chars,) [rad], ``points`` (n_chars, P, 3) [m] world skeleton,
    ``contact`` (n_chars,) index into :data:`SOLE_POINTS` of the pinned point. Arrays are
    replaced (not modified in place) each tick.

    start_pos (n_chars, 2) [m] and start_yaw (n_chars,) [rad] place the characters; tilt (3, 3)
    is the constant pelvis tilt in the heading frame (default upright); pin_rotation: turn the
    heading with the stance foot's yaw change (the thesis' rotation term).
    """

    def __init__(self, n_chars: int, start_pos: np.ndarray | None = None, start_yaw: np.ndarray | None = None,
                 tilt: np.ndarray | None = None, pin_rotation: bool = True):
        self.n_chars = int(n_chars)
        self.tilt = np.eye(3) if tilt is None else np.asarray(tilt, dtype=float)
        self.pin_rotation = bool(pin_rotation)
        self.root_pos = np.zeros((self.n_chars, 3))
        if start_pos is not None:
            self.root_pos[:, :2] = start_pos
        self.yaw = np.zeros(self.n_chars) if start_yaw is None else np.array(start_yaw, dtype=float)
        self.points: np.ndarray | None = None
        self.contact = np.zeros(self.n_chars, dtype=np.int64)
        self._local_prev: np.ndarray | None = None  # (n, 4, 3) sole points in the heading frame
        self._foot_yaw_prev: np.ndarray | None = None  # (n, 2)
        self._rows = np.arange(self.n_chars)

    def update(self, angles: np.ndarray, turn=None) -> np.ndarray:
        """One tick with poses (n_chars, D) [rad]; returns the world skeleton points (n_chars, P, 3).

        turn: optional extra yaw change (n_chars,) or scalar [rad] for this tick (steering by the
        navigation dynamics), applied about the pinned contact point like the stance foot's own
        yaw change, so the contact point does not skate."""
        pts_local, foot_yaw = forward_kinematics(angles, np.broadcast_to(self.tilt, (self.n_chars, 3, 3)))
        sole = pts_local[:, SOLE_POINTS, :]  # (n, 4, 3) heading frame, pelvis at origin
        rows = self._rows
        if self._local_prev is not None:
            c = self.contact
            foot = SOLE_FOOT[c]
            Rw = yaw_matrix(self.yaw)
            anchor = self.root_pos + np.einsum("nij,nj->ni", Rw, self._local_prev[rows, c])  # world contact point
            if self.pin_rotation:
                dyaw = wrap(foot_yaw[rows, foot] - self._foot_yaw_prev[rows, foot])
                self.yaw = self.yaw - dyaw
                Rw = yaw_matrix(self.yaw)
            if turn is not None:
                self.yaw = wrap(self.yaw + np.broadcast_to(np.asarray(turn, dtype=float), (self.n_chars,)))
                Rw = yaw_matrix(self.yaw)
            moved = np.einsum("nij,nj->ni", Rw, sole[rows, c])
            root = anchor - moved
        else:
            root = self.root_pos.copy()
            if turn is not None:
                self.yaw = wrap(self.yaw + np.broadcast_to(np.asarray(turn, dtype=float), (self.n_chars,)))
        self.contact = np.argmin(sole[:, :, 2], axis=1)
        root[:, 2] = -sole[rows, self.contact, 2]
        self.root_pos = root
        self._local_prev = sole
        self._foot_yaw_prev = foot_yaw
        Rw = yaw_matrix(self.yaw)
        self.points = np.einsum("nij,npj->npi", Rw, pts_local) + root[:, None, :]
        return self.points


def foot_skate(points: np.ndarray, dt: float, contact_height: float = 0.01) -> dict:
    """Foot skate of a world skeleton trajectory (T, n_chars, P, 3) or (T, P, 3) [m].

    For each foot, its lowest sole point (heel or toe) counts as in contact while below
    ``contact_height`` [m] above the ground; skate is that point's horizontal speed [m/s] over
    ticks where it is in contact at both ends. Returns mean and max [m/s] and the contact fraction.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim == 3:
        p = p[:, None]
    speeds, n_contact, n_total = [], 0, 0
    for heel, toe in ((SOLE_POINTS[0], SOLE_POINTS[1]), (SOLE_POINTS[2], SOLE_POINTS[3])):
        hz, tz = p[:, :, heel, 2], p[:, :, toe, 2]
        low = np.where(hz <= tz, heel, toe)  # (T, n)
        lowpt = np.where((hz <= tz)[..., None], p[:, :, heel], p[:, :, toe])  # (T, n, 3)
        inc = lowpt[..., 2] < contact_height
        # use the same physical point at both ends of the interval
        same = low[1:] == low[:-1]
        pt_next = np.where((low[:-1] == heel)[..., None], p[1:, :, heel], p[1:, :, toe])
        v = np.linalg.norm(pt_next[..., :2] - lowpt[:-1, :, :2], axis=-1) / dt
        ok = inc[1:] & inc[:-1] & same
        speeds.append(v[ok])
        n_contact += int(inc.sum())
        n_total += inc.size
    s = np.concatenate(speeds) if speeds else np.zeros(0)
    return {"mean_m_s": float(s.mean()) if s.size else 0.0, "max_m_s": float(s.max()) if s.size else 0.0,
            "contact_fraction": n_contact / max(n_total, 1)}


def propagation_speed(root_pos: np.ndarray, dt: float, period_s: float) -> np.ndarray:
    """Propagation speed [m/s] from a root trajectory (T, n_chars, 3) or (T, 3) sampled every dt [s]:
    the mean horizontal displacement over one gait period divided by the period (the clip's
    ``mean_speed`` convention; curved paths are not penalised beyond one cycle)."""
    r = np.asarray(root_pos, dtype=float)
    m = int(round(period_s / dt))
    if m < 1 or m >= len(r):
        raise ValueError(f"propagation_speed: need more than one period ({m} ticks) of samples, got {len(r)}")
    return np.linalg.norm(r[m:, ..., :2] - r[:-m, ..., :2], axis=-1).mean(axis=0) / (m * dt)
