"""Retargeting: the humanoid's hinge angles (``learning.mocap.HINGES``, 28) onto the servo biped's
20 joints (``controllers.biped.JOINTS``, the TOML's joint space).

One biped joint takes one humanoid hinge: ``q = clip(offset + sign * scale * (h[index] - center), lo, hi)``
per joint, so an array of hinge targets (n_chars, 28) maps to (n_chars, 20) with one fancy-indexing
gather and array algebra (:meth:`RetargetMap.__call__`; any leading shape works).

``sign`` converts the humanoid's axis conventions to the biped's (see ``mjcf/servo_biped.xml``):
humanoid hip / ankle / shoulder ``_y`` hinges turn about +y (positive = limb backward, toes down),
knees and elbows about (0, -1, 0) (knee flexion negative, elbow flexion positive), ``_x`` about +x,
``_z`` about +z. The biped's left pitch joints turn about +y (hip, knee, shoulder) or -y (ankle,
elbow), the right side's the other way; rolls about +x and yaws about +z on both sides.
``center`` is the humanoid angle that maps to the biped's ``offset`` (by default the clip's mean and
the biped's bent-knee stance: the biped keeps its own posture, only the oscillation is taken over),
``scale`` shrinks human amplitudes to the 0.28 m robot.

:class:`ClipRetargetReference` turns a clip's retargeted cycle into a gait reference for
:class:`synergait.controllers.biped.BipedWalker`: ``reference(phase)`` with the biped's own period
(the clip's cycle is replayed in one biped period) and the clip's left swing aligned with the
biped pattern's (left knee flexion peak at phase 0.25).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

from synergait.controllers.biped import JOINTS, GaitParams, StepPattern, joint_limits, load_model
from synergait.learning import mocap
from .errors import ControllerError


class RetargetError(ControllerError, ValueError):
    """A retargeting table or input is invalid (the message names the joint or hinge)."""


#: biped joint -> (humanoid hinge, sign): the axis conventions of the two models (module docstring).
SOURCE: Mapping[str, tuple[str, float]] = MappingProxyType({
    "head_pan": ("neck_z", 1.0), "head_tilt": ("neck_y", 1.0),
    "l_shoulder_pitch": ("left_shoulder_y", 1.0), "l_shoulder_roll": ("left_shoulder_x", 1.0),
    "l_elbow": ("left_elbow", 1.0),
    "r_shoulder_pitch": ("right_shoulder_y", -1.0), "r_shoulder_roll": ("right_shoulder_x", 1.0),
    "r_elbow": ("right_elbow", -1.0),
    "l_hip_yaw": ("left_hip_z", 1.0), "l_hip_roll": ("left_hip_x", 1.0), "l_hip_pitch": ("left_hip_y", 1.0),
    "l_knee": ("left_knee", -1.0), "l_ankle_pitch": ("left_ankle_y", -1.0), "l_ankle_roll": ("left_ankle_x", 1.0),
    "r_hip_yaw": ("right_hip_z", 1.0), "r_hip_roll": ("right_hip_x", 1.0), "r_hip_pitch": ("right_hip_y", -1.0),
    "r_knee": ("right_knee", 1.0), "r_ankle_pitch": ("right_ankle_y", 1.0), "r_ankle_roll": ("right_ankle_x", 1.0),
})

#: Default amplitude scale per joint kind (human walk -> 0.28 m servo biped).
DEFAULT_SCALE: Mapping[str, float] = MappingProxyType({
    "head_pan": 0.0, "head_tilt": 0.0,
    "shoulder_pitch": 0.6, "shoulder_roll": 0.0, "elbow": 0.0,
    "hip_yaw": 0.0, "hip_roll": 0.5, "hip_pitch": 0.45, "knee": 0.45, "ankle_pitch": 0.25, "ankle_roll": 0.3,
})


def _kind(joint: str) -> str:
    return joint[2:] if joint[:2] in ("l_", "r_") else joint


@dataclass(frozen=True)
class RetargetMap:
    """Per biped joint, arrays (20,): hinge ``index`` into (.., 28), ``sign``, ``scale``, ``center`` [rad]
    (humanoid angle), ``offset`` [rad] (biped angle at the center), clamp ``lo``, ``hi`` [rad]."""

    index: np.ndarray
    sign: np.ndarray
    scale: np.ndarray
    center: np.ndarray
    offset: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    joints: tuple[str, ...] = JOINTS
    hinges: tuple[str, ...] = mocap.HINGES

    def __call__(self, hinge_angles: np.ndarray) -> np.ndarray:
        """hinge_angles (..., 28) [rad] in ``hinges`` order -> biped targets (..., 20) [rad]."""
        h = np.asarray(hinge_angles, dtype=float)
        if h.shape[-1] != len(self.hinges):
            raise RetargetError(f"expected {len(self.hinges)} humanoid hinge angles in the last axis, got shape {h.shape}")
        return np.clip(self.offset + self.sign * self.scale * (h[..., self.index] - self.center), self.lo, self.hi)

    def table(self) -> list[tuple[str, str, float, float, float, float]]:
        """(joint, hinge, sign, scale, center, offset) rows, for reports."""
        return [(j, self.hinges[i], float(s), float(k), float(c), float(o))
                for j, i, s, k, c, o in zip(self.joints, self.index, self.sign, self.scale, self.center, self.offset)]


def make_map(center: np.ndarray | None = None, scale: Mapping[str, float] | None = None,
             offset: np.ndarray | None = None, limits: tuple[np.ndarray, np.ndarray] | None = None) -> RetargetMap:
    """Build a :class:`RetargetMap`.

    center: (28,) humanoid hinge angles [rad] that map to the offset (default zeros); scale: per joint
    name (``"l_knee"``) or kind (``"knee"``), overriding :data:`DEFAULT_SCALE`; offset: (20,) biped
    angles (default the bent-knee stance of :class:`StepPattern`); limits: (lo, hi) (20,) each
    (default the biped model's joint ranges).
    """
    hinges = mocap.HINGES
    hi_index = {h: i for i, h in enumerate(hinges)}
    scale = dict(scale or {})
    unknown = set(scale) - set(JOINTS) - set(DEFAULT_SCALE)
    if unknown:
        raise RetargetError(f"scale given for unknown joint(s) {', '.join(sorted(unknown))}")
    index, sign, k = [], [], []
    for j in JOINTS:
        hinge, s = SOURCE[j]
        if hinge not in hi_index:
            raise RetargetError(f"biped joint {j!r}: humanoid hinge {hinge!r} is not in mocap.HINGES")
        index.append(hi_index[hinge])
        sign.append(s)
        k.append(scale.get(j, scale.get(_kind(j), DEFAULT_SCALE[_kind(j)])))
    index = np.array(index, dtype=np.intp)
    c = np.zeros(len(hinges)) if center is None else np.asarray(center, dtype=float)
    if c.shape != (len(hinges),):
        raise RetargetError(f"center must have shape ({len(hinges)},), got {c.shape}")
    off = StepPattern().stance if offset is None else np.asarray(offset, dtype=float)
    if off.shape != (len(JOINTS),):
        raise RetargetError(f"offset must have shape ({len(JOINTS)},), got {off.shape}")
    lo, hi = limits if limits is not None else joint_limits(load_model())
    return RetargetMap(index, np.array(sign), np.array(k, dtype=float), c[index].copy(), off.copy(),
                       np.asarray(lo, float), np.asarray(hi, float))


def retarget_reference(map_: RetargetMap) -> np.ndarray:
    """The (28,) humanoid pose that maps onto the biped offset (``center`` scattered back)."""
    out = np.zeros(len(map_.hinges))
    out[map_.index] = map_.center
    return out


def left_swing_shift(hinges: np.ndarray) -> float:
    """Phase shift [cycles] that puts a hinge cycle's (N, 28) left knee flexion peak at biped phase 0.25."""
    knee = mocap.HINGES.index("left_knee")
    peak = int(np.argmin(hinges[:, knee]))  # most negative = most flexed
    return peak / hinges.shape[0] - 0.25


class ClipRetargetReference:
    """A gait reference ``phase -> (..., 20)`` from a looping clip's retargeted hinge targets.

    table: (N, 20) retargeted frames of one cycle; ``phase`` 0..1 plays the cycle once, linearly
    interpolated and periodic; ``phase_shift`` [cycles] is added before the lookup.
    """

    def __init__(self, table: np.ndarray, phase_shift: float = 0.0, stance: np.ndarray | None = None,
                 name: str = "retarget"):
        self.table = np.asarray(table, dtype=float)
        if self.table.ndim != 2 or self.table.shape[1] != len(JOINTS) or self.table.shape[0] < 2:
            raise RetargetError(f"{name}: table must have shape (N >= 2, {len(JOINTS)}), got {self.table.shape}")
        self.phase_shift = float(phase_shift)
        self.stance = self.table.mean(axis=0) if stance is None else np.asarray(stance, float)
        self.__name__ = name

    @classmethod
    def from_hinges(cls, hinges: np.ndarray, params: GaitParams = GaitParams(),
                    scale: Mapping[str, float] | None = None, name: str = "retarget") -> "ClipRetargetReference":
        """One cycle of humanoid hinge angles (N, 28) [rad] (a clip's frames, or the synergy model's
        offline reconstruction): centre on their mean, offset to the biped stance of ``params``, align
        the left knee flexion peak with phase 0.25 (the middle of the biped's left swing)."""
        h = np.asarray(hinges, dtype=float)
        if h.ndim != 2 or h.shape[1] != len(mocap.HINGES):
            raise RetargetError(f"{name}: hinge cycle must have shape (N, {len(mocap.HINGES)}), got {h.shape}")
        rmap = make_map(center=h.mean(axis=0), scale=scale, offset=StepPattern(params).stance)
        ref = cls(rmap(h), phase_shift=left_swing_shift(h), stance=rmap.offset, name=name)
        ref.map = rmap
        return ref

    @classmethod
    def from_clip(cls, clip: str | mocap.Clip = "walk", params: GaitParams = GaitParams(),
                  scale: Mapping[str, float] | None = None) -> "ClipRetargetReference":
        """Retarget a looping clip (shipped name or :class:`~synergait.learning.mocap.Clip`) with
        :meth:`from_hinges` on ``mocap.hinge_targets(clip)``."""
        c = mocap.shipped_clip(clip) if isinstance(clip, str) else clip
        if not c.loops:
            raise RetargetError(f"clip {c.name!r} does not loop: a gait reference needs one cycle")
        return cls.from_hinges(mocap.hinge_targets(c), params, scale, name=f"retarget:{c.name}")

    def __call__(self, phase) -> np.ndarray:
        ph = np.mod(np.asarray(phase, dtype=float) + self.phase_shift, 1.0)
        n = self.table.shape[0]
        x = ph * n
        i0 = np.floor(x).astype(np.intp) % n
        i1 = (i0 + 1) % n
        w = (x - np.floor(x))[..., None]
        return (1.0 - w) * self.table[i0] + w * self.table[i1]


class BipedCPGReference:
    """The online synergy CPG driving the biped: each control tick the CPG steps (one character), its
    hinge targets (1, 28) are retargeted to (1, 20), and the CPG's gait phase is the walker's phase.

    The walker calls :meth:`advance` once per tick (it owns no clock for a reference that has one)
    and ``reference(phase)`` for the targets. The CPG runs at ``speed = style period / biped period``
    so that one CPG cycle is one biped gait cycle; the retarget map is centred on the style's offline
    reconstruction (its mean hinge angles) and the phase is shifted like
    :meth:`ClipRetargetReference.from_hinges`.

    model: a :class:`~synergait.learning.synergy_model.SynergyModel` with fitted primitive maps.
    dt: control period [s] (the walker checks it against its own).
    """

    def __init__(self, model, style: str = "walk", params: GaitParams = GaitParams(), dt: float = 0.008,
                 scale: Mapping[str, float] | None = None):
        from synergait.controllers.cpg import SynergyCPG, offline_reconstruction

        self.dt = float(dt)
        self.cpg = SynergyCPG(model, None, 1, self.dt, style=style)
        period = model.style(style).period_s
        self.cpg.set_speed(period / params.period)
        cycle = mocap.channels_to_hinges(offline_reconstruction(model, style))  # (N, 28)
        self.map = make_map(center=cycle.mean(axis=0), scale=scale, offset=StepPattern(params).stance)
        self.phase_shift = left_swing_shift(cycle)
        self.stance = self.map.offset
        self.__name__ = f"cpg:{style}"
        self._q = self.map(self.cpg.hinge_targets())[0]  # (20,)

    def advance(self, dt: float) -> float:
        """Step the CPG by ``dt`` [s] (must equal its tick); returns the biped phase in [0, 1)."""
        if abs(dt - self.dt) > 1e-12:
            raise RetargetError(f"{self.__name__}: the CPG ticks every {self.dt} s, the walker every {dt} s")
        self.cpg.step()
        self._q = self.map(self.cpg.hinge_targets())[0]
        return float(np.mod(self.cpg.phase01[0] - self.phase_shift, 1.0))

    def __call__(self, phase) -> np.ndarray:
        """The current retargeted CPG targets (20,) [rad] (``phase`` is the one :meth:`advance` returned)."""
        return self._q.copy()


def synergy_cpg_reference(params: GaitParams = GaitParams(), dt: float = 0.008) -> BipedCPGReference:
    """A :class:`BipedCPGReference` on the shipped anechoic synergy model (the humanoid's CPG)."""
    from synergait.controllers.cpg_reference import load_default_model

    return BipedCPGReference(load_default_model(), "walk", params, dt)


def pca_cpg_reference(params: GaitParams = GaitParams(), dt: float = 0.008) -> BipedCPGReference:
    """A :class:`BipedCPGReference` on the PCA stand-in synergy model of the shipped walk (no anechoic fit;
    ``learning.primitive_maps.pca_cpg_model`` with fitted maps; a few seconds to build)."""
    from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps, pca_cpg_model

    model = pca_cpg_model(one_shot=None)
    model = attach_maps(model, fit_primitive_maps(model))
    return BipedCPGReference(model, "walk", params, dt)
