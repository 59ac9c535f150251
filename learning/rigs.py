"""Which BVH joint is which of ours: rig detection from joint names and the hierarchy.

A *rig* is a naming convention for a skeleton. :func:`detect_rig` recognises the common ones
from the file's joint names (compared lower-case, without a ``namespace:`` prefix and without
``_ - . `` separators) and the hierarchy, and returns a :class:`RigMatch`: the family name and
the mapping ``{our_joint: their_joint}`` for the 12 joints of :data:`mocap.JOINTS` plus
``"root"`` (the pelvis).

Families (see :data:`FAMILIES`): ``synergait`` (our own BVH export), ``cmu_motionbuilder``
(cgspeed's MotionBuilder-friendly CMU release: ``LHipJoint``, ``LowerBack``, ``Spine1``),
``cmu_daz`` (cgspeed's Daz-friendly CMU release: ``hip``, ``abdomen``, ``lThigh``, ``lShin``,
``lShldr``), ``cmu_3dsmax`` / Biovision names (``Chest``..``Chest4``, ``RightCollar``,
``RightHip``, ``RightKnee``, ``RightAnkle``, ``RightElbow``), ``mixamo`` (``Spine2`` and
``LeftToeBase``, with or without ``mixamorig:``), ``bandai`` (``UpperLeg_L``, ``LowerLeg_L``),
and ``generic`` (``Hips``, ``Spine``, ``LeftUpLeg``, ``LeftLeg``, ``LeftFoot``, ``LeftArm``,
``LeftForeArm``, ``Head``, as most exporters write them).

The hierarchy decides what names cannot: our ``chest`` is the BVH joint where the two arms
branch off (the lowest common ancestor of the two shoulders: CMU ``Spine1``, Mixamo ``Spine2``,
Biovision ``Chest4``...), and ``root`` is the lowest common ancestor of the two hips (usually
the file's ROOT).

Anything else: a mapping file (:func:`load_mapping_file`, TOML)::

    # my_rig.toml: our joint = their joint ("" where the rig has none)
    [mapping]
    root = "pelvis"
    chest = "spine_03"
    neck = "head"
    right_hip = "thigh_r"
    right_knee = "calf_r"
    right_ankle = "foot_r"
    right_shoulder = "upperarm_r"
    right_elbow = "lowerarm_r"
    left_hip = "thigh_l"
    left_knee = "calf_l"
    left_ankle = "foot_l"
    left_shoulder = "upperarm_l"
    left_elbow = "lowerarm_l"

An unknown rig raises :class:`UnknownRigError`, listing each of our joints that found no
match and the file's closest names (difflib).
"""

from __future__ import annotations

import difflib
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from . import mocap
from .errors import UnknownJointError


class UnknownRigError(UnknownJointError):
    """The joint names of a BVH file match no known rig (pass a mapping file)."""


def normalise(name: str) -> str:
    """A joint name for matching: no ``namespace:`` prefix, lower case, no ``_ - . space``."""
    return re.sub(r"[_\-. ]", "", name.rsplit(":", 1)[-1].lower())


# candidate names per joint, in preference order (normalised spelling)
_SIDE_NAMES = {
    "hip": ["{side}upleg", "{side}thigh", "{s}thigh", "{side}upperleg", "upperleg{s}", "thigh{s}", "{s}upleg",
            "{side}hip", "{s}hip", "{side}femur", "hip{s}"],
    "knee": ["{side}leg", "{side}shin", "{s}shin", "{side}lowerleg", "lowerleg{s}", "calf{s}", "{side}calf",
             "{side}knee", "{s}knee", "shin{s}", "{s}leg", "{side}tibia", "knee{s}"],
    "ankle": ["{side}foot", "{s}foot", "foot{s}", "{side}ankle", "{s}ankle", "ankle{s}"],
    "shoulder": ["{side}arm", "{side}shldr", "{s}shldr", "{side}upperarm", "upperarm{s}", "{s}upperarm",
                 "{side}shoulder", "{s}shoulder", "{s}arm", "{side}humerus", "shoulder{s}"],
    "elbow": ["{side}forearm", "{s}forearm", "{side}lowerarm", "lowerarm{s}", "forearm{s}", "{side}elbow",
              "{s}elbow", "{side}radius", "elbow{s}"],
}
_NECK_NAMES = ["head", "neck1", "neck"]
_OURS = {"hip": "{o}_hip", "knee": "{o}_knee", "ankle": "{o}_ankle", "shoulder": "{o}_shoulder", "elbow": "{o}_elbow"}


def _side_candidates(part: str, side: str) -> list[str]:
    s = side[0]  # "l" / "r"
    return [c.format(side=side, s=s) for c in _SIDE_NAMES[part]]


@dataclass(frozen=True)
class RigMatch:
    """A rig family and its joint mapping ``{our_joint or "root": their_joint}`` (names as in the file)."""

    family: str
    mapping: dict[str, str | None]


FAMILIES: tuple[str, ...] = ("synergait", "cmu_motionbuilder", "cmu_daz", "cmu_3dsmax", "mixamo", "bandai", "generic")


def _family(names: set[str], raw: list[str]) -> str:
    if "lhipjoint" in names or "lowerback" in names:
        return "cmu_motionbuilder"
    if "abdomen" in names or "lshldr" in names or "rthigh" in names:
        return "cmu_daz"
    if any(n.lower().startswith("mixamorig") for n in raw):
        return "mixamo"
    if "upperlegl" in names or "upperlegr" in names:
        return "bandai"
    if "rightcollar" in names or ("rightknee" in names and "rightankle" in names):
        return "cmu_3dsmax"
    if "spine2" in names and "leftupleg" in names and "leftforearm" in names:
        return "mixamo"
    return "generic"


def _ancestors(parents: list[int], k: int) -> list[int]:
    out = []
    while k >= 0:
        out.append(k)
        k = parents[k]
    return out


def _lca(parents: list[int], a: int, b: int) -> int:
    up = set(_ancestors(parents, a))
    for k in _ancestors(parents, b):
        if k in up:
            return k
    return 0


def detect_rig(names: list[str] | tuple[str, ...], parents: list[int] | tuple[int, ...], where: str = "BVH file") -> RigMatch:
    """The rig of a hierarchy given its joint names and parent indices (-1 for the root).

    Raises UnknownRigError naming the unmatched joints and the file's closest names."""
    names = list(names)
    parents = list(parents)
    norm = [normalise(n) for n in names]
    index: dict[str, int] = {}
    for k, n in enumerate(norm):
        index.setdefault(n, k)
    if {"pelvis", *mocap.JOINTS} <= set(names):  # our own export: joints named as ours
        mapping: dict[str, str | None] = {"root": "pelvis", **{j: j for j in mocap.JOINTS}}
        return RigMatch("synergait", mapping)

    found: dict[str, int] = {}
    missing: dict[str, list[str]] = {}
    for side in ("right", "left"):
        for part, ours_t in _OURS.items():
            ours = ours_t.format(o=side)
            cands = _side_candidates(part, side)
            hit = next((index[c] for c in cands if c in index), None)
            if hit is None:
                missing[ours] = cands
            else:
                found[ours] = hit
    # knee/ankle/elbow must sit below the hip/knee/shoulder found (e.g. Biovision "RightShoulder"
    # is the upper arm, while Mixamo's "RightShoulder" is the clavicle above "RightArm")
    for side in ("right", "left"):
        for lower, upper in (("knee", "hip"), ("ankle", "knee"), ("elbow", "shoulder")):
            lo, up = found.get(f"{side}_{lower}"), found.get(f"{side}_{upper}")
            if lo is not None and up is not None and up not in _ancestors(parents, parents[lo]):
                missing[f"{side}_{lower}"] = [f"a joint below {names[up]!r}"]
    neck = next((index[c] for c in _NECK_NAMES if c in index), None)
    if neck is None:
        missing["neck"] = _NECK_NAMES
    if missing:
        lines = []
        for ours, cands in missing.items():
            close = sorted({m for c in cands for m in difflib.get_close_matches(c, norm, n=3, cutoff=0.6)})
            close_names = [names[norm.index(m)] for m in close] or difflib.get_close_matches(ours, names, n=3, cutoff=0.3)
            lines.append(f"  {ours}: none of {', '.join(cands[:4])}...; closest in the file: "
                         f"{', '.join(close_names) if close_names else '(none)'}")
        raise UnknownRigError(f"{where}: unknown rig: {len(missing)} of our joints found no BVH joint\n"
                              + "\n".join(lines)
                              + "\n(pass --mapping FILE.toml; see synergait.learning.rigs for the format)")
    chest = _lca(parents, found["right_shoulder"], found["left_shoulder"])
    root = _lca(parents, found["right_hip"], found["left_hip"])
    mapping = {"root": names[root], "chest": names[chest], "neck": names[neck]}
    for ours in mocap.JOINTS:
        if ours in found:
            mapping[ours] = names[found[ours]]
    return RigMatch(_family(set(norm), names), {k: mapping[k] for k in ("root", *mocap.JOINTS)})


def load_mapping_file(path: str | Path) -> dict[str, str | None]:
    """A mapping file (TOML, table ``[mapping]`` of ``our_joint = "their_joint"``; ``""`` = none).

    Raises UnknownJointError naming the file and the bad key."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise UnknownJointError(f"{path}: no such mapping file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UnknownJointError(f"{path}: not valid TOML ({exc})") from None
    table = doc.get("mapping", doc)
    if not isinstance(table, dict):
        raise UnknownJointError(f"{path}: expected a [mapping] table of our_joint = \"their_joint\"")
    out: dict[str, str | None] = {}
    for key, value in table.items():
        if key != "root" and key not in mocap.JOINT_KINDS:
            close = difflib.get_close_matches(key, list(mocap.JOINTS) + ["root"], n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UnknownJointError(f"{path}: key {key!r} is not one of our joints{hint} "
                                    f"(joints: root, {', '.join(mocap.JOINTS)})")
        if not isinstance(value, str):
            raise UnknownJointError(f"{path}: {key} = {value!r}: expected a joint name string (\"\" for none)")
        out[key] = value or None
    missing = [j for j in mocap.JOINTS if j not in out]
    if missing:
        raise UnknownJointError(f"{path}: no entry for joint(s) {', '.join(missing)} (map each to a BVH joint, "
                                f"or to \"\" where the rig has none)")
    return out
