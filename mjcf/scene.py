"""Scene composition in code: a floor and N humanoids at given poses (``mujoco.MjSpec``).

``humanoid.xml`` stays the one model file; scenes are variants made here. Each character's
bodies, joints, actuators and sensors carry the prefix ``c<i>/`` (``c0/right_knee``), so code maps
names to indices once (:func:`character_indices`) and never relies on the compiled order.

Contacts (MuJoCo's own filter, no pairs): two geoms are tested when the contype of one and the
conaffinity of the other share a bit. Bit 0 is the floor's (every body geom has contype bit 0, the
floor conaffinity 1). Character ``i`` gets a code ``S_i = i + 1`` over the bits 1..30: its geoms'
contype is ``1 | S_i << 1`` and their conaffinity the complement ``~S_i << 1`` (bits 1..30). Within
a character contype & conaffinity = 0 (no self-collision, as in ``humanoid.xml``); two characters
``i != j`` have ``S_i != S_j``, so one of them has a bit the other lacks and their geoms collide.
The codes are distinct for up to 2^30 - 1 characters (not 32: a bit per character would run out);
MuJoCo's broadphase (sweep and prune on body bounding boxes, filtered by the bodies' OR-ed
contype / conaffinity) keeps far-apart characters out of the narrow phase. ``contact=False``
builds the earlier scene: characters touch the floor only.

Columns (``columns``: static cylinders standing on the floor, a crowd scenario's obstacles) are world
geoms with the floor's codes (contype = conaffinity = 1): every character's geoms collide with them
through bit 0, as with the floor, and they do not collide with the floor or each other (world geoms).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple, Sequence

import mujoco
import numpy as np

from .errors import MjcfError

HUMANOID_XML = Path(__file__).with_name("humanoid.xml")
ROOT_BODY = "pelvis"
CODE_BITS = 30  # bits 1..30 of contype / conaffinity carry the character codes (bit 0: the floor)
MAX_CONTACT_CHARACTERS = (1 << CODE_BITS) - 1
COLUMN_HEIGHT = 3.0  # [m] (the kinematic renderer's columns: synergait.render)
COLUMN_RGBA = (0.8, 0.75, 0.65, 1.0)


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


def contact_bits(i: int, contact: bool = True) -> tuple[int, int]:
    """(contype, conaffinity) of character ``i``'s geoms (module docstring); without ``contact``
    the humanoid's own (1, 0): the floor only."""
    if not contact:
        return 1, 0
    if not 0 <= i < MAX_CONTACT_CHARACTERS:
        raise SceneError(f"character {i}: contact codes cover characters 0 .. {MAX_CONTACT_CHARACTERS - 1}")
    code = i + 1
    mask = (1 << CODE_BITS) - 1
    return 1 | (code << 1), ((~code) & mask) << 1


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


def _check_columns(columns, where) -> np.ndarray:
    cols = np.asarray(columns if columns is not None else np.zeros((0, 3)), dtype=float)
    if cols.size == 0:
        return np.zeros((0, 3))
    if cols.ndim != 2 or cols.shape[1] != 3:
        raise SceneError(f"{where}: columns must be (x, y, radius) rows, got shape {cols.shape}")
    ok = np.all(np.isfinite(cols), axis=1) & (cols[:, 2] > 0.0)
    if not ok.all():
        bad = int(np.flatnonzero(~ok)[0])
        raise SceneError(f"{where}: column {bad} {tuple(float(v) for v in cols[bad])}: expected finite x, y and a radius > 0 [m]")
    return cols


def build_spec(n_characters: int = 1, poses: Sequence[Pose] | None = None,
               model_path: str | Path = HUMANOID_XML, timestep: float | None = None,
               contact: bool = True, columns=None) -> mujoco.MjSpec:
    """An ``MjSpec`` of a floor and ``n_characters`` humanoids (prefixes ``c0/``, ``c1/``, ...);
    ``contact``: characters collide with each other (:func:`contact_bits`), else the floor only;
    ``columns``: (m, 3) rows (x, y, radius) [m] of static cylinders the characters collide with."""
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
    cols = _check_columns(columns, model_path)
    template = mujoco.MjSpec.from_file(str(model_path))
    if timestep is not None:
        template.option.timestep = float(timestep)
    scene = _floor_spec(template)
    for k, (x, y, r) in enumerate(cols):
        scene.worldbody.add_geom(name=f"column{k}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                                 size=[float(r), COLUMN_HEIGHT / 2.0, 0.0], pos=[float(x), float(y), COLUMN_HEIGHT / 2.0],
                                 rgba=list(COLUMN_RGBA), contype=1, conaffinity=1, friction=[0.5, 0.005, 0.0001])
    for i, p in enumerate(poses):
        child = mujoco.MjSpec.from_file(str(model_path))
        child.option.timestep = template.option.timestep
        root = child.body(ROOT_BODY)
        if root is None:
            raise SceneError(f"{model_path}: no body {ROOT_BODY!r} to attach")
        root.pos = [0.0, 0.0, 0.0]
        ctype, caff = contact_bits(i, contact and n_characters > 1)
        for g in child.geoms:
            if g.contype or g.conaffinity:  # the humanoid's colliding geoms (none is visual-only today)
                g.contype, g.conaffinity = ctype, caff
        half = 0.5 * p.yaw
        frame = scene.worldbody.add_frame(pos=[p.x, p.y, p.z], quat=[np.cos(half), 0.0, 0.0, np.sin(half)])
        frame.attach_body(root, prefix(i), "")
    return scene


def build_scene(n_characters: int = 1, poses: Sequence[Pose] | None = None,
                model_path: str | Path = HUMANOID_XML, timestep: float | None = None,
                contact: bool = True, columns=None) -> tuple[mujoco.MjModel, tuple[str, ...]]:
    """Compile a floor + ``n_characters`` humanoids (``contact``: with contacts between them) and
    the static ``columns`` (x, y, radius) [m]. Returns (model, character prefixes)."""
    spec = build_spec(n_characters, poses, model_path, timestep, contact, columns)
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


def character_of_geom(model: mujoco.MjModel, prefixes: Sequence[str]) -> np.ndarray:
    """(ngeom,) index of the character each geom belongs to (by its body's name prefix), -1 for
    the floor and anything else in the world."""
    owner = np.full(model.ngeom, -1, dtype=np.int64)
    body_owner = np.full(model.nbody, -1, dtype=np.int64)
    for b in range(model.nbody):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or ""
        for i, p in enumerate(prefixes):
            if name.startswith(p):
                body_owner[b] = i
                break
    owner[:] = body_owner[model.geom_bodyid]
    return owner


def set_character_contact(model: mujoco.MjModel, prefixes: Sequence[str], contact: bool) -> None:
    """Switch contacts between characters on or off in a compiled scene, in place: the geoms'
    contype / conaffinity (:func:`contact_bits`) and the bodies' (their OR, which the broadphase
    filters on). For comparisons (``bench crowd_physics_scale``); scenes are built with contact."""
    owner = character_of_geom(model, prefixes)
    for i in range(len(prefixes)):
        g = np.flatnonzero((owner == i) & ((model.geom_contype != 0) | (model.geom_conaffinity != 0)))
        model.geom_contype[g], model.geom_conaffinity[g] = contact_bits(i, contact and len(prefixes) > 1)
    model.body_contype[:] = 0
    model.body_conaffinity[:] = 0
    for b, ct, ca in zip(model.geom_bodyid, model.geom_contype, model.geom_conaffinity):
        model.body_contype[b] |= ct
        model.body_conaffinity[b] |= ca


def character_contacts(model: mujoco.MjModel, data: mujoco.MjData, owner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The active contacts between two characters' geoms: (k, 2) character pairs (lower first) and
    (k,) signed distances [m] (negative: penetration). ``owner``: :func:`character_of_geom`."""
    n = data.ncon
    if n == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    geom = data.contact.geom[:n]
    a, b = owner[geom[:, 0]], owner[geom[:, 1]]
    sel = (a >= 0) & (b >= 0) & (a != b)
    pairs = np.sort(np.stack([a[sel], b[sel]], 1), axis=1)
    return pairs, data.contact.dist[:n][sel].copy()


def column_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Geom ids of the scene's columns (world geoms named ``column<k>`` by :func:`build_spec`)."""
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(model.ngeom)]
    return np.array([g for g, nm in enumerate(names)
                     if model.geom_bodyid[g] == 0 and nm.startswith("column") and nm[6:].isdigit()], dtype=np.int64)


def column_contacts(data: mujoco.MjData, owner: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """The characters (sorted, unique) whose geoms touch a column now; columns: :func:`column_geoms`."""
    n = data.ncon
    if n == 0 or len(columns) == 0:
        return np.zeros(0, dtype=np.int64)
    geom = data.contact.geom[:n]
    col = np.isin(geom, columns)
    hit = col[:, 0] ^ col[:, 1]
    other = np.where(col[:, 0], geom[:, 1], geom[:, 0])[hit]
    who = owner[other]
    return np.unique(who[who >= 0])


def set_column_contact(model: mujoco.MjModel, contact: bool) -> None:
    """Columns that characters collide with (the floor's codes, :func:`build_spec`) or that they pass
    through (no codes: seen, not felt), in place in a compiled scene."""
    g = column_geoms(model)
    model.geom_contype[g] = model.geom_conaffinity[g] = 1 if contact else 0

