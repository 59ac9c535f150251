"""One resolver from what a user types after ``--clip`` to a :class:`~synergait.learning.mocap.Clip`.

:func:`resolve_clip` takes a shipped clip's name (``walk``), a DeepMimic JSON file or a BVH
file, plus the options the commands expose (``--mapping``, ``--cycle``), and returns a clip on
our 12-joint skeleton. For a BVH file it detects the rig (:mod:`rigs`) or reads the mapping
file, the units and the up axis (:mod:`bvh`), aligns every segment, puts the ground at z = 0,
and, where the clip is used as a gait (``gait=True``, or ``cycle`` given), cuts the best loop
(:mod:`cycles`), turns it to walk along +x and scales its root path to our humanoid's legs
(:data:`HUMANOID_LEG_M`), so the clip drives our character as the shipped ones do. Joint angles
come segment by segment (``retarget="angles"``, for synergies) or, for the legs, from where the
feet touch the ground (``retarget="feet"``, for characters walking on it: see
:func:`bvh._ik_legs`).
:func:`inspect_file` is the data behind ``synergait mocap inspect``.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

from . import bvh, cycles, mocap

# hip joint -> ankle joint of the MuJoCo humanoid (mjcf/humanoid.xml: thigh 0.421 + shin 0.410) [m]
HUMANOID_LEG_M = 0.831


def is_bvh(name_or_path: str | Path) -> bool:
    return str(name_or_path).lower().endswith(".bvh")


def clip_name(path: str | Path) -> str:
    """A style name for a clip file: its stem, with characters other than letters, digits, ``_``
    and ``-`` replaced by ``_``."""
    return re.sub(r"[^A-Za-z0-9_\-]", "_", Path(str(path)).stem)


RETARGETS = ("angles", "feet")


def load_bvh_clip(path: str | Path, *, mapping=None, cycle: str | None = None, up: str = "auto",
                  scale: float | str = "auto", retarget: str = "angles", scale_root: bool = True,
                  name: str | None = None) -> tuple[mocap.Clip, bvh.BvhReport, list[cycles.Cycle]]:
    """A BVH file as a clip (see the module notes), its analysis and the cycles found or given.

    cycle: None / "none" (one-shot, all frames), "auto", "auto:N", "START:END[,...]".
    retarget: "angles" (every joint's rotation, segment by segment: the performer's joint angles,
        for synergy analysis) or "feet" (the legs solved so that our feet touch the ground where
        theirs do, with a swing clearance, :class:`bvh.IKLegs`: for characters that walk on the
        ground, kinematic or physics). scale_root: scale the root path by our leg over theirs."""
    if retarget not in RETARGETS:
        raise ValueError(f"{path}: retarget must be one of {', '.join(RETARGETS)}, got {retarget!r}")
    clip, report = bvh.analyse_bvh(path, mapping="auto" if mapping is None else mapping, up=up, scale=scale,
                                   name=name or clip_name(path), legs=bvh.IKLegs() if retarget == "feet" else None)
    assert report is not None
    pos = clip.root_pos.copy()
    pos[:, 2] -= report.floor_m
    clip = replace(clip, root_pos=pos)
    spec = cycles.parse_cycle_spec(cycle)
    found: list[cycles.Cycle] = []
    if spec.kind == "auto":
        found = cycles.find_cycles(clip)[:spec.n]
    elif spec.kind == "windows":
        found = [cycles.Cycle(s, e, cycles.loop_residual(clip, s, e))
                 for s, e in cycles.window_frames(spec, clip.dt, clip.n_frames, str(path))]
    if found:  # (a given window's turn is not needed: cut_cycle uses start and end only)
        clip = cycles.face_forward(cycles.cut_cycle(clip, [(c.start, c.end) for c in found]))
    if scale_root and report.leg_m > 0:
        k = HUMANOID_LEG_M / report.leg_m
        clip = replace(clip, root_pos=clip.root_pos * k, cycle_root_delta=clip.cycle_root_delta * k)
    return clip, report, found


def resolve_clip(name_or_path: str | Path, *, mapping=None, cycle: str | None = None, gait: bool = False,
                 up: str = "auto", scale: float | str = "auto", retarget: str = "angles") -> mocap.Clip:
    """The clip a ``--clip`` value names: a shipped name or a DeepMimic file
    (:func:`mocap.load_clip`), or a BVH file (:func:`load_bvh_clip`; ``cycle`` defaults to
    "auto" when ``gait`` is True, else to the whole file as a one-shot; ``retarget`` "angles"
    or "feet")."""
    if not is_bvh(name_or_path):
        return mocap.load_clip(name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(f"clip {str(name_or_path)!r}: no such BVH file")
    if cycle is None and gait:
        cycle = "auto"
    clip, _, _ = load_bvh_clip(path, mapping=mapping, cycle=cycle, up=up, scale=scale, retarget=retarget)
    return clip


def resolve_clips(names_or_paths, *, mapping=None, cycle: str | None = None, gait: bool = True) -> list[mocap.Clip]:
    """Several ``--clips`` values (see :func:`resolve_clip`)."""
    return [resolve_clip(n, mapping=mapping, cycle=cycle, gait=gait) for n in names_or_paths]


def inspect_file(path: str | Path, *, mapping=None, cycle: str | None = "auto:8") -> dict:
    """What ``synergait mocap inspect`` prints: rig, mapping (their joint -> our joint), frames,
    fps, height_m, up_axis, cycles [{start, end, residual_rad}] (frames of the file), hinges
    {name: [min, mean, max]} [rad] over the whole file on our hinge decomposition."""
    clip, report, _ = load_bvh_clip(path, mapping=mapping, cycle=None, scale_root=False)
    spec = cycles.parse_cycle_spec(cycle)
    try:
        if spec.kind == "windows":
            found = [cycles.Cycle(s, e, cycles.loop_residual(clip, s, e))
                     for s, e in cycles.window_frames(spec, clip.dt, clip.n_frames, str(path))]
        elif spec.kind == "auto":
            found = cycles.find_cycles(clip, max_cycles=spec.n)
        else:
            found = []
    except cycles.CycleError:
        found = []
    h = mocap.channels_to_hinges(clip.angles)
    return {
        "file": str(path),
        "rig": report.rig,
        "mapping": dict(report.mapping),
        "frames": clip.n_frames,
        "fps": 1.0 / clip.dt,
        "height_m": report.height_m,
        "leg_m": report.leg_m,
        "unit": report.unit,
        "scale_m_per_unit": report.scale,
        "up_axis": report.up,
        "align": report.align,
        "cycles": [{"start": c.start, "end": c.end, "residual_rad": c.residual_rad,
                    "seconds": (c.end - c.start) * clip.dt, "turn_rad": c.turn_rad} for c in found],
        "hinges": {n: [float(h[:, k].min()), float(h[:, k].mean()), float(h[:, k].max())]
                   for k, n in enumerate(mocap.HINGES)},
    }
