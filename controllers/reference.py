"""Gait references: hinge-angle targets indexed by gait phase.

The interface every reference implements (the synergy CPG plugs in through the same one):

* ``period_s`` -- the cycle length [s] at nominal speed; the controller advances the phase
  ``phi`` in [0, 1) by ``dt / period_s`` per tick (and may reset or entrain it at foot contact).
* ``hinges`` -- the hinge names of the targets (``mocap.HINGES`` order).
* ``sample(phase) -> (q_ref, qd_ref)`` -- targets [rad] and their time derivatives [rad/s] at
  nominal speed; ``phase`` is a scalar or an array (n,), results (H,) or (n, H).
* ``strike_phase`` -- {"left": phi, "right": phi}: the phase at which each foot touches down in
  the reference, used for resetting the phase at foot contact.
* ``root_tilt(phase) -> (pitch, roll)`` of the pelvis in the heading frame [rad] (the reference's
  torso attitude, for the balance controller's world-frame orientation target).

:class:`ClipReference` makes one from a looping clip with a periodic cubic spline, tabulated
densely once so that sampling in the tick is a table lookup with linear interpolation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from synergait.angles import TWO_PI, circular_mean
from synergait.learning import mocap

from .errors import ControllerError


# a foot strikes this much of a cycle before the feet are furthest apart (measured on walk.txt:
# sole touch-down 0.44 / 0.94, spread extremes 0.50 / 0.99)
STRIKE_LEAD = 0.06
# heading rates below this [rad/s] (a circle of 6.7 m radius at 1 m/s) are a clip's yaw drift, not a
# turn (walk.txt: 0.095 rad/s of yaw over a straight cycle, a mirrored half cycle)
TURN_DEADBAND = 0.15
# the sole-height touch-down is kept where it lies within this of the spread's estimate [cycles]
STRIKE_AGREE = 0.06


class GaitReferenceError(ControllerError, ValueError):
    """A reference cannot be built from the given clip."""


class GaitReference(ABC):
    period_s: float
    hinges: tuple[str, ...]
    strike_phase: dict

    @abstractmethod
    def sample(self, phase):
        """(q_ref, qd_ref) at ``phase`` (scalar -> (H,), array (n,) -> (n, H)) [rad], [rad/s]."""

    def root_tilt(self, phase):
        """(pitch, roll) of the pelvis in the heading frame [rad]; upright by default."""
        z = np.zeros_like(np.asarray(phase, dtype=float))
        return z, z

    def root_yaw(self, phase):
        """Pelvis yaw about the heading [rad]; zero by default."""
        return np.zeros_like(np.asarray(phase, dtype=float))


# ---------------------------------------------------------------------------------------------
# optional capabilities of a reference, checked once by the walker (:func:`capabilities`)


@runtime_checkable
class FeatureReference(Protocol):
    """One table row per tick: ``[q_ref (H), pitch, roll, yaw, com_off_left (2), com_off_right (2),
    com_vel (2)]`` at a scalar phase."""

    def features(self, phase: float) -> np.ndarray: ...


@runtime_checkable
class RootVelocityReference(Protocol):
    def root_velocity(self, phase): ...


@runtime_checkable
class LiveReference(Protocol):
    """A reference that runs (the synergy CPG): started once, stepped every tick, its phase reset at
    foot contact and held while a late foot has not landed, its cadence set by a factor."""

    live: bool

    def begin(self, n_characters: int, dt: float, phase01=0.0) -> None: ...

    def advance(self): ...

    def reset_phase(self, chars, phase01) -> None: ...

    def hold(self, chars) -> None: ...

    def set_speed(self, factor, chars=None) -> None: ...


@runtime_checkable
class StyleReference(LiveReference, Protocol):
    """A live reference with morphable styles (the CPG's ``styles``, its own ``style`` among them)."""

    styles: tuple
    style: str
    style_phase_shift: dict

    def set_style_weights(self, weights, chars=None) -> None: ...

    def style_yaw_rate(self, name: str) -> float: ...

    def style_reference(self, name: str): ...


@runtime_checkable
class ClipMorph(Protocol):
    """A weighted blend of clip references (``refs[0]`` the base, then the left and right turn clips)."""

    refs: list
    weights: np.ndarray
    clip_yaw_rates: np.ndarray

    def set_weights(self, w) -> None: ...


class ReferenceCaps(NamedTuple):
    """What a reference offers beyond :class:`GaitReference`, resolved once."""

    features: bool
    root_velocity: bool
    live: bool
    styles: bool  # live with morphable styles that include its own
    clip_morph: bool
    speed_mps: float  # [m/s], 1.0 when the reference has none
    path_speed_mps: float  # the gait's path speed [m/s] (arc of a turning gait), speed_mps when not given
    yaw_rate: float  # heading rate of the gait [rad/s], 0 when the reference has none


def capabilities(ref) -> ReferenceCaps:
    """The optional capabilities of ``ref`` (the protocols above), checked once."""
    live = isinstance(ref, LiveReference) and bool(ref.live)
    styles = live and isinstance(ref, StyleReference) and ref.style in tuple(ref.styles)
    return ReferenceCaps(features=isinstance(ref, FeatureReference), root_velocity=isinstance(ref, RootVelocityReference),
                         live=live, styles=styles, clip_morph=isinstance(ref, ClipMorph),
                         speed_mps=float(getattr(ref, "speed_mps", 1.0)),
                         path_speed_mps=float(getattr(ref, "path_speed_mps", getattr(ref, "speed_mps", 1.0))), yaw_rate=float(getattr(ref, "yaw_rate", 0.0)))


def table_lookup(table: np.ndarray, phase):
    """Linear interpolation in a periodic table (N+1, ...) sampled at phases k/N."""
    n = table.shape[0] - 1
    p = np.mod(np.asarray(phase, dtype=float), 1.0) * n
    i = np.minimum(p.astype(int), n - 1)
    f = (p - i)[..., None] if table.ndim > 1 else (p - i)
    return table[i] * (1.0 - f) + table[i + 1] * f


class ClipReference(GaitReference):
    """Phase-indexed periodic spline of a looping clip's hinge targets.

    clip: a looping :class:`mocap.Clip`.  table_size: samples per cycle of the lookup table.
    """

    def __init__(self, clip: mocap.Clip, table_size: int = 1024):
        if not clip.loops:
            raise GaitReferenceError(f"clip {clip.name!r} is a one-shot clip; a gait reference needs a looping clip")
        self.clip = clip
        self.name = clip.name
        self.period_s = float(clip.duration)
        self.hinges = mocap.HINGES
        T = clip.n_frames
        h = mocap.hinge_targets(clip)  # (T, H)
        t = np.arange(T + 1) / T
        spline = CubicSpline(t, np.vstack([h, h[:1]]), axis=0, bc_type="periodic")
        grid = np.arange(table_size + 1) / table_size
        self._q = spline(grid)  # (N+1, H)
        self._qd = spline(grid, 1) / self.period_s  # (N+1, H) [rad/s]
        # pelvis attitude relative to the heading, per frame
        quat = clip.root_quat
        rot = Rotation.from_quat(np.concatenate([quat[:, 1:], quat[:, :1]], axis=1))
        yaw = mocap.yaw_of(quat)
        local = Rotation.from_euler("z", -yaw[:, None]) * rot
        zyx = local.as_euler("ZYX")  # yaw(~0), pitch, roll
        # yaw about the heading: the clip's yaw less its linear trend over the cycle
        yaw_c = np.unwrap(yaw)
        trend = yaw_c[0] + np.arange(T) / T * clip.cycle_yaw_delta
        yaw_rel = yaw_c - trend
        yaw_rel -= yaw_rel.mean()
        self._frame_heading = yaw_c - yaw_rel  # (T,) heading (trend) of each frame [rad]
        tilt = np.stack([zyx[:, 1], zyx[:, 2], yaw_rel], axis=1)  # (T, 3)
        tspline = CubicSpline(t, np.vstack([tilt, tilt[:1]]), axis=0, bc_type="periodic")
        self._tilt = tspline(grid)  # (N+1, 3) pitch, roll, yaw
        # root velocity in the heading frame (forward, left, up) [m/s] per frame, periodic differences
        pos = clip.root_pos
        ext = np.vstack([pos[-1:] - clip.cycle_root_delta, pos, pos[:1] + clip.cycle_root_delta])
        vel = (ext[2:] - ext[:-2]) / (2.0 * clip.dt)  # (T, 3) world
        c, s = np.cos(yaw), np.sin(yaw)
        vh = np.stack([c * vel[:, 0] + s * vel[:, 1], -s * vel[:, 0] + c * vel[:, 1], vel[:, 2]], axis=1)
        vspline = CubicSpline(t, np.vstack([vh, vh[:1]]), axis=0, bc_type="periodic")
        self._root_vel = vspline(grid)  # (N+1, 3)
        self.strike_phase = self._find_strikes()
        com_tab = np.concatenate([self._com_off[:, 0], self._com_off[:, 1], self._com_vel], axis=1)  # (201, 6)
        com_fine = table_lookup(com_tab, grid)  # onto the fine grid
        self._features = np.concatenate([self._q, self._tilt, com_fine], axis=1)  # (N+1, H + 9)
        self.speed_mps = clip.mean_speed
        self.path_speed_mps = clip.path_speed
        rate = float(clip.cycle_yaw_delta) / self.period_s
        # heading rate of the gait [rad/s]; below TURN_DEADBAND a clip's yaw drift is no turn
        self.yaw_rate = rate if abs(rate) >= TURN_DEADBAND else 0.0

    def sample(self, phase):
        return table_lookup(self._q, phase), table_lookup(self._qd, phase)

    def features(self, phase: float) -> np.ndarray:
        """Everything the controller reads per tick in one lookup (scalar ``phase``): a row
        ``[q_ref (H), pitch, roll, yaw, com_off_left (2), com_off_right (2), com_vel (2)]``."""
        tab = self._features
        if getattr(self, "_features_step_of", None) is not tab:  # the rows' differences, once per table
            self._features_step, self._features_step_of = np.diff(tab, axis=0), tab
        n = tab.shape[0] - 1
        p = (phase % 1.0) * n
        i = int(p)
        if i >= n:
            i = n - 1
        return tab[i] + (p - i) * self._features_step[i]

    def root_tilt(self, phase):
        t = table_lookup(self._tilt, phase)
        return t[..., 0], t[..., 1]

    def root_yaw(self, phase):
        """Pelvis yaw about the heading [rad] (the clip's yaw oscillation, trend removed)."""
        return table_lookup(self._tilt, phase)[..., 2]

    def root_velocity(self, phase):
        """Root velocity (forward, left, up) [m/s] in the heading frame at ``phase``."""
        return table_lookup(self._root_vel, phase)

    def com_offset(self, phase, side: int):
        """Reference COM offset (forward, left) [m] from the ``side`` ankle (0 left, 1 right)."""
        return table_lookup(self._com_off[:, side], phase)

    def com_velocity(self, phase):
        """Reference COM velocity (forward, left) [m/s] in the heading frame."""
        return table_lookup(self._com_vel, phase)

    def _find_strikes(self) -> dict:
        """Phase of each foot's touch-down in the clip: the foot sole's lowest-height onset, found by
        forward kinematics of the humanoid model through the cycle."""
        import mujoco

        from synergait.mjcf.scene import character_indices, build_scene

        model, (pfx,) = build_scene(1)
        data = mujoco.MjData(model)
        idx = character_indices(model, pfx)
        N = 200
        phases = np.arange(N) / N
        q, _ = self.sample(phases)
        T = self.clip.n_frames
        fr = phases * T
        i0 = np.floor(fr).astype(int) % T
        i1 = (i0 + 1) % T
        f = (fr - np.floor(fr))[:, None]
        nxt = self.clip.root_pos[i1] + np.where((i1 == 0)[:, None], self.clip.cycle_root_delta, 0.0)
        root_pos = self.clip.root_pos[i0] * (1 - f) + nxt * f
        heights = np.zeros((N, 2))
        com = np.zeros((N, 3))
        ankles = np.zeros((N, 2, 3))
        yaw_k = self._frame_heading[i0] + (fr - np.floor(fr)) * self.clip.cycle_yaw_delta / T
        pel = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, pfx + "pelvis")
        for k in range(N):
            data.qpos[idx.qpos_root:idx.qpos_root + 3] = root_pos[k]
            data.qpos[idx.qpos_root + 3:idx.qpos_root + 7] = self.clip.root_quat[i0[k]]
            data.qpos[idx.qpos] = q[k]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            com[k] = data.subtree_com[pel]
            for j, side in enumerate(("left", "right")):
                ankles[k, j] = data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, pfx + f"{side}_foot")]
                g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, pfx + f"{side}_foot")
                R = data.geom_xmat[g].reshape(3, 3)
                corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                pts = data.geom_xpos[g] + (corners * model.geom_size[g]) @ R.T
                heights[k, j] = pts[:, 2].min()
        self.foot_heights = heights  # (N, 2) lowest foot point per phase [m], left, right
        # COM offset from each ankle and COM velocity, heading frame, periodic tables
        c, s_ = np.cos(yaw_k), np.sin(yaw_k)
        rel = com[:, None, :2] - ankles[:, :, :2]  # (N, 2 sides, 2)
        off = np.stack([c[:, None] * rel[..., 0] + s_[:, None] * rel[..., 1],
                        -s_[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]], axis=-1)  # (N, 2, 2)
        shift = self.clip.cycle_root_delta
        ext = np.vstack([com[-1:] - shift, com, com[:1] + shift])
        vel = (ext[2:] - ext[:-2]) / (2.0 * self.period_s / N)
        vh = np.stack([c * vel[:, 0] + s_ * vel[:, 1], -s_ * vel[:, 0] + c * vel[:, 1]], axis=1)  # (N, 2)
        self._com_off = np.concatenate([off, off[:1]])  # (N+1, 2, 2) [side: left, right]
        self._com_vel = np.concatenate([vh, vh[:1]])  # (N+1, 2)
        # foot spread: forward distance of the left ankle ahead of the right, pelvis frame (root fixed);
        # its maximum marks the left foot's strike, its minimum the right's, for any gait whose feet
        # alternate (robust where the clip's root height makes the feet's heights unreliable)
        spread = self._foot_spread(model, data, idx, q)
        by_spread = {"left": (np.argmax(spread) / N - STRIKE_LEAD) % 1.0,
                     "right": (np.argmin(spread) / N - STRIKE_LEAD) % 1.0}
        out = {}
        for j, side in enumerate(("left", "right")):
            hgt = heights[:, j]
            low = hgt < hgt.min() + 0.015
            onset = np.flatnonzero(low & ~np.roll(low, 1))
            best, best_len = (onset[0] if onset.size else 0), -1
            for o in onset:  # the onset that starts the longest low stretch
                L = 0
                while low[(o + L) % N] and L < N:
                    L += 1
                if L > best_len:
                    best, best_len = o, L
            h_phase = float(phases[best])
            gap = abs((h_phase - by_spread[side] + 0.5) % 1.0 - 0.5)
            # the sole's touch-down where it agrees with the spread, else the spread's estimate
            out[side] = h_phase if onset.size and gap <= STRIKE_AGREE else round(float(by_spread[side]), 3)
        return out

    @staticmethod
    def _foot_spread(model, data, idx, q: np.ndarray) -> np.ndarray:
        """Forward offset (N,) [m] of the left foot from the right one with the pelvis at the origin,
        unrotated, for the hinge poses ``q`` (N, H)."""
        import mujoco

        out = np.zeros(len(q))
        root = idx.qpos_root
        lf, rf = idx.body["left_foot"], idx.body["right_foot"]
        for k in range(len(q)):
            data.qpos[root:root + 7] = (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0)
            data.qpos[idx.qpos] = q[k]
            mujoco.mj_kinematics(model, data)
            out[k] = data.xpos[lf][0] - data.xpos[rf][0]
        return out

        return out


class MorphReference(GaitReference):
    """A weighted blend of looping clip references, phase-aligned at the right foot's touch-down
    (the straight walk morphed with turn clips for steering).

    refs: :class:`ClipReference` list, ``refs[0]`` the base. ``set_weights(w)`` with w (len(refs),)
    summing to 1 (modified in place between ticks); the period, targets and features blend with
    the weights; strike phases are the base's.
    """

    def __init__(self, refs):
        if not refs:
            raise GaitReferenceError("a morph needs at least one reference")
        self.refs = list(refs)
        base = self.refs[0]
        self.hinges = base.hinges
        self.name = "+".join(r.name for r in self.refs)
        self.strike_phase = dict(base.strike_phase)
        self.speed_mps = base.speed_mps
        self.path_speed_mps = getattr(base, "path_speed_mps", base.speed_mps)
        self._shift = np.array([r.strike_phase["right"] - base.strike_phase["right"] for r in self.refs])
        self._periods = np.array([r.period_s for r in self.refs])
        self._speeds = np.array([r.speed_mps for r in self.refs])
        self.clip_yaw_rates = np.array([r.clip.cycle_yaw_delta / r.period_s for r in self.refs])
        self.weights = np.zeros(len(self.refs))
        self.weights[0] = 1.0
        self.period_s = float(self._periods[0])

    def set_weights(self, w) -> None:
        w = np.asarray(w, dtype=float)
        if w.shape != self.weights.shape or np.any(w < -1e-12) or abs(w.sum() - 1.0) > 1e-9:
            raise GaitReferenceError(f"morph weights must be {len(self.refs)} non-negative numbers summing to 1, got {w}")
        self.weights[:] = w
        self.period_s = float(self._periods @ w)

    @property
    def yaw_rate(self) -> float:
        """Heading rate [rad/s] of the blend (the clips' turn per cycle over their periods)."""
        return float(self.clip_yaw_rates @ self.weights)

    def _blend(self, fn, phase):
        out = None
        for w, r, s in zip(self.weights, self.refs, self._shift):
            if w == 0.0:
                continue
            v = fn(r, phase + s)
            out = w * v if out is None else out + w * v
        return out

    def sample(self, phase):
        q = self._blend(lambda r, p: r.sample(p)[0], phase)
        qd = self._blend(lambda r, p: r.sample(p)[1], phase)
        return q, qd

    def features(self, phase: float) -> np.ndarray:
        return self._blend(lambda r, p: r.features(p), phase)

    def root_tilt(self, phase):
        row = self.features(float(phase))
        return row[len(self.hinges)], row[len(self.hinges) + 1]

    def root_velocity(self, phase):
        return self._blend(lambda r, p: r.root_velocity(p), phase)


def strike_alignment(base_strike: dict, base: str, styles) -> dict:
    """Per style of ``styles`` with a shipped clip (``base`` itself left out), the phase shift
    [cycles] that puts its two foot strikes closest (circular mean of both feet) to ``base_strike``
    (``{"left", "right"}`` strike phases [cycles] of the base style). The clips start at different
    events of the step cycle (turn_left0's right strike is 0.1 cycle from walk's), so a morph would
    otherwise mix mis-phased patterns; the walker also resets the phase to the base style's strikes
    at every touch-down."""
    out = {}
    for name in styles:
        if name == base or name not in mocap.SHIPPED_GAITS:
            continue
        sp = ClipReference(mocap.shipped_clip(name)).strike_phase
        d = np.array([base_strike[f] - sp[f] for f in ("left", "right")])
        out[name] = float(circular_mean(TWO_PI * d) / TWO_PI)
    return out
