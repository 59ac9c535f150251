"""Scene composition in code: a floor and N humanoids at given poses (``mujoco.MjSpec``).

``humanoid.xml`` stays the one model file; scenes are variants made here. Each character's
bodies, joints, actuators and sensors carry the prefix ``c<i>/`` (``c0/right_knee``), so code maps
names to indices once (:func:`character_indices`) and never relies on the compiled order.
Characters collide with the floor, not with each other or themselves.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple, Sequence

import mujoco
import numpy as np

from .errors import MjcfError

HUMANOID_XML = Path(__file__).with_name("humanoid.xml")
ROOT_BODY = "pelvis"


class SceneError(MjcfError):
    """A scene cannot be built as asked (bad pose, count, or model file)."""


class Pose(NamedTuple):
    """Where a character starts: pelvis position [m] (x, y, z) and heading yaw [rad] about z."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.88
    yaw: float = 0.0


def prefix(i: int) -> str:
    return f"c{i}/"


def _floor_spec(template: mujoco.MjSpec) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "synergait_scene"
    spec.option.timestep = template.option.timestep
    spec.option.integrator = template.option.integrator
    spec.option.gravity = template.option.gravity
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                           rgb1=[0.25, 0.3, 0.35], rgb2=[0.35, 0.4, 0.45])
    mat = spec.add_material(name="grid", texrepeat=[1, 1], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.worldbody.add_light(name="sun", pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="grid",
                            contype=1, conaffinity=1, friction=[1.0, 0.05, 0.01])
    return spec


def build_spec(n_characters: int = 1, poses: Sequence[Pose] | None = None,
               model_path: str | Path = HUMANOID_XML, timestep: float | None = None) -> mujoco.MjSpec:
    """An ``MjSpec`` of a floor and ``n_characters`` humanoids (prefixes ``c0/``, ``c1/``, ...)."""
    if n_characters < 1:
        raise SceneError(f"{model_path}: n_characters must be >= 1, got {n_characters}")
    if poses is None:
        poses = [Pose(x=0.0, y=1.5 * i) for i in range(n_characters)]
    poses = [Pose(*p) for p in poses]
    if len(poses) != n_characters:
        raise SceneError(f"{model_path}: {len(poses)} poses given for {n_characters} characters")
    for i, p in enumerate(poses):
        if not np.all(np.isfinite(p)):
            raise SceneError(f"{model_path}: character {i}: pose {tuple(p)} is not finite")
    template = mujoco.MjSpec.from_file(str(model_path))
    if timestep is not None:
        template.option.timestep = float(timestep)
    scene = _floor_spec(template)
    for i, p in enumerate(poses):
        child = mujoco.MjSpec.from_file(str(model_path))
        child.option.timestep = template.option.timestep
        root = child.body(ROOT_BODY)
        if root is None:
            raise SceneError(f"{model_path}: no body {ROOT_BODY!r} to attach")
        root.pos = [0.0, 0.0, 0.0]
        half = 0.5 * p.yaw
        frame = scene.worldbody.add_frame(pos=[p.x, p.y, p.z], quat=[np.cos(half), 0.0, 0.0, np.sin(half)])
        frame.attach_body(root, prefix(i), "")
    return scene


def build_scene(n_characters: int = 1, poses: Sequence[Pose] | None = None,
                model_path: str | Path = HUMANOID_XML, timestep: float | None = None
                ) -> tuple[mujoco.MjModel, tuple[str, ...]]:
    """Compile a floor + ``n_characters`` humanoids. Returns (model, character prefixes)."""
    spec = build_spec(n_characters, poses, model_path, timestep)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise SceneError(f"{model_path}: scene does not compile: {exc}") from None
    return model, tuple(prefix(i) for i in range(n_characters))


class CharacterIndex(NamedTuple):
    """Index arrays of one character, resolved by name (hinge order: ``mocap.HINGES``)."""

    qpos_root: int  # first qpos address of the free joint (7 values)
    qvel_root: int  # first dof address of the free joint (6 values)
    qpos: np.ndarray  # (H,) qpos addresses of the hinges
    qvel: np.ndarray  # (H,) dof addresses of the hinges
    servo: np.ndarray  # (H,) actuator ids of the position servos
    motor: np.ndarray  # (H,) actuator ids of the torque motors
    body: dict  # body name (unprefixed) -> body id
    sensor_adr: dict  # sensor name (unprefixed) -> (address, dim)


def character_indices(model: mujoco.MjModel, pfx: str = "c0/", hinges: Sequence[str] | None = None) -> CharacterIndex:
    """Resolve one character's names to index arrays. Raises :class:`SceneError` naming a missing item."""
    from synergait.mjcf.gains import MOTOR_SUFFIX, humanoid_hinges

    if hinges is None:
        hinges = humanoid_hinges()

    def jid(name):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            raise SceneError(f"model has no joint {name!r}")
        return j

    def aid(name):
        a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        if a < 0:
            raise SceneError(f"model has no actuator {name!r}")
        return a

    root = jid(pfx + "root")
    joints = [jid(pfx + h) for h in hinges]
    bodies = {}
    for b in range(model.nbody):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or ""
        if name.startswith(pfx):
            bodies[name[len(pfx):]] = b
    sensors = {}
    for s in range(model.nsensor):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, s) or ""
        if name.startswith(pfx):
            sensors[name[len(pfx):]] = (int(model.sensor_adr[s]), int(model.sensor_dim[s]))
    return CharacterIndex(
        qpos_root=int(model.jnt_qposadr[root]), qvel_root=int(model.jnt_dofadr[root]),
        qpos=np.array([model.jnt_qposadr[j] for j in joints]), qvel=np.array([model.jnt_dofadr[j] for j in joints]),
        servo=np.array([aid(pfx + h) for h in hinges]), motor=np.array([aid(pfx + h + MOTOR_SUFFIX) for h in hinges]),
        body=bodies, sensor_adr=sensors)
