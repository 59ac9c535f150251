"""The one table of actuator gains for the humanoid (``mjcf/humanoid.xml``).

Every hinge has a position servo (stiffness ``kp`` [N m/rad], damping ``kv`` [N m s/rad], integrated
implicitly by MuJoCo's ``implicitfast`` integrator) and, beside it, a torque motor for the balance
controller's feedback torques; both share the hinge's force limit ``force`` [N m]. Values follow the
published mocap-tracking gains for this 45 kg skeleton (DeepMimic: chest 1000/100, hip and knee
500/50, ankle and shoulder 400/40, elbow 300/30, neck 100/10).

``humanoid.xml`` carries the same numbers (``actuator_xml()`` wrote its actuator block);
:func:`check_model` compares a compiled model with this table and raises
:class:`GainMismatchError` naming the actuator at fault.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import NamedTuple
from xml.etree import ElementTree

import numpy as np

from .errors import MjcfError

HUMANOID_XML = Path(__file__).with_name("humanoid.xml")


class Gain(NamedTuple):
    kp: float  # [N m / rad]
    kv: float  # [N m s / rad]
    force: float  # [N m], symmetric limit


# per joint of the clips' skeleton (spherical joints: the same for their three hinges)
JOINT_GAINS: dict[str, Gain] = {
    "chest": Gain(1000.0, 100.0, 400.0),
    "neck": Gain(100.0, 10.0, 50.0),
    "right_hip": Gain(500.0, 50.0, 400.0),
    "right_knee": Gain(500.0, 50.0, 400.0),
    "right_ankle": Gain(400.0, 40.0, 200.0),
    "right_shoulder": Gain(400.0, 40.0, 100.0),
    "right_elbow": Gain(300.0, 30.0, 60.0),
    "left_hip": Gain(500.0, 50.0, 400.0),
    "left_knee": Gain(500.0, 50.0, 400.0),
    "left_ankle": Gain(400.0, 40.0, 200.0),
    "left_shoulder": Gain(400.0, 40.0, 100.0),
    "left_elbow": Gain(300.0, 30.0, 60.0),
}

MOTOR_SUFFIX = "_motor"


class GainMismatchError(MjcfError):
    """A compiled model's actuator differs from the gain table."""


@functools.cache
def _hinges() -> tuple[str, ...]:
    """The humanoid's hinges in servo order, read from ``humanoid.xml`` (mjcf depends on nothing of
    ours; tests/test_mjcf_humanoid.py checks this is ``learning.mocap.HINGES``)."""
    root = ElementTree.parse(HUMANOID_XML).getroot()
    return tuple(servo.get("joint") for servo in root.iter("position"))


def joint_of(hinge: str) -> str:
    """``"right_hip_x"`` -> ``"right_hip"``; ``"right_knee"`` -> ``"right_knee"``."""
    if hinge in JOINT_GAINS:
        return hinge
    base, _, axis = hinge.rpartition("_")
    if axis in ("x", "y", "z") and base in JOINT_GAINS:
        return base
    raise KeyError(f"hinge {hinge!r} belongs to no joint of the gain table")


def hinge_gains() -> dict[str, Gain]:
    """Gain per hinge, in :data:`synergait.learning.mocap.HINGES` order."""
    return {h: JOINT_GAINS[joint_of(h)] for h in _hinges()}


def gain_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kp, kv, force) arrays (H,) in HINGES order."""
    g = np.array(list(hinge_gains().values()), dtype=float)
    return g[:, 0].copy(), g[:, 1].copy(), g[:, 2].copy()


def actuator_xml(indent: str = "    ") -> str:
    """The ``<actuator>`` body for humanoid.xml: servos in HINGES order, then motors."""
    lines = []
    for h, g in hinge_gains().items():
        lines.append(f'{indent}<position name="{h}" joint="{h}" kp="{g.kp:g}" kv="{g.kv:g}" '
                     f'forcerange="{-g.force:g} {g.force:g}"/>')
    for h, g in hinge_gains().items():
        lines.append(f'{indent}<motor name="{h}{MOTOR_SUFFIX}" joint="{h}" gear="1" '
                     f'ctrlrange="{-g.force:g} {g.force:g}" forcerange="{-g.force:g} {g.force:g}"/>')
    return "\n".join(lines)


def check_model(model, prefix: str = "") -> None:
    """Raise :class:`GainMismatchError` unless every servo/motor of ``model`` (names ``prefix + hinge``)
    has the table's kp, kv and force limit."""
    import mujoco

    for h, g in hinge_gains().items():
        name = prefix + h
        a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        if a < 0:
            raise GainMismatchError(f"model has no servo actuator {name!r}")
        kp = model.actuator_gainprm[a, 0]
        kv = -model.actuator_biasprm[a, 2]
        if not (np.isclose(kp, g.kp) and np.isclose(-model.actuator_biasprm[a, 1], g.kp) and np.isclose(kv, g.kv)):
            raise GainMismatchError(f"servo {name!r}: kp {kp:g}, kv {kv:g}; the gain table says kp {g.kp:g}, kv {g.kv:g}")
        fr = model.actuator_forcerange[a]
        if not (model.actuator_forcelimited[a] and np.allclose(fr, [-g.force, g.force])):
            raise GainMismatchError(f"servo {name!r}: force range {fr.tolist()}; the gain table says +-{g.force:g} N m")
        m = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name + MOTOR_SUFFIX)
        if m < 0:
            raise GainMismatchError(f"model has no motor actuator {name + MOTOR_SUFFIX!r}")
        fr = model.actuator_forcerange[m]
        if not (model.actuator_forcelimited[m] and np.allclose(fr, [-g.force, g.force])):
            raise GainMismatchError(f"motor {name + MOTOR_SUFFIX!r}: force range {fr.tolist()}; "
                                    f"the gain table says +-{g.force:g} N m")


def humanoid_hinges() -> tuple[str, ...]:
    """The humanoid's hinge names in servo (= ``learning.mocap.HINGES``) order."""
    return _hinges()
