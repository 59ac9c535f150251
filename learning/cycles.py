"""Gait cycles in a multi-cycle recording: find the best loop, cut it, average several.

A recording of a walk holds several strides, with a start and a stop. A looping clip needs one
stride (two steps) whose last pose and velocity continue into its first. :func:`find_cycles`
estimates the stride period from the autocorrelation of the hinge angles, then scores every
window ``[start, end]`` of 0.8 to 1.25 periods by its loop residual::

    residual = RMS_h(q[end] - q[start]) + (P / 2 pi) RMS_h(dq[end] - dq[start])   [rad]

(q: hinge angles, :data:`mocap.HINGES`; dq their velocity; P the window's duration) and keeps
windows where the legs actually swing (hip-pitch range at least 60 % of the recording's best),
so standing still at the start or end of a file never counts as a loop. Windows are ranked by
the residual (plus :data:`TURN_WEIGHT`, default 0, times the root's heading change over them,
reported as ``turn_rad``), returned best first, not overlapping.

Cycle specs (the CLI's ``--cycle``, :func:`parse_cycle_spec`): ``auto`` (the best window),
``auto:N`` (the N best, averaged), ``none`` (the whole file as a one-shot clip), or
``START:END`` in frames (``120:252``) or seconds (``1.2s:2.3s``), several separated by commas
(averaged).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from synergait.angles import TWO_PI

from . import mocap
from .errors import EmptyClipError, MocapError


class CycleError(MocapError):
    """No gait cycle can be found or cut as asked (names the file and the frames)."""


class Cycle(NamedTuple):
    """A loop ``[start, end]`` (frame end repeats the pose of frame start), its residual [rad]
    and the root's heading change over it [rad]."""

    start: int
    end: int
    residual_rad: float
    turn_rad: float = 0.0


TURN_WEIGHT = 0.0  # ranking: residual + TURN_WEIGHT * |heading change| [rad / rad]; 0: the residual alone


@dataclass(frozen=True)
class CycleSpec:
    """A parsed ``--cycle`` value: kind "auto" (n best averaged), "none", or "windows" (given)."""

    kind: str
    n: int = 1
    windows: tuple[tuple[str, str], ...] = ()


_BOUND = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*(s?)\s*$")


def parse_cycle_spec(spec: str | None) -> CycleSpec:
    """``auto``, ``auto:N``, ``none``, or ``START:END[,START:END...]`` (frames, or seconds with ``s``)."""
    if spec is None:
        return CycleSpec("none")
    text = str(spec).strip().lower()
    if text in ("none", "off", "all"):
        return CycleSpec("none")
    if text == "auto":
        return CycleSpec("auto", 1)
    if text.startswith("auto:"):
        try:
            n = int(text[5:])
        except ValueError:
            n = 0
        if n < 1:
            raise CycleError(f"--cycle {spec!r}: expected auto:N with N >= 1 cycles to average")
        return CycleSpec("auto", n)
    windows = []
    for part in text.split(","):
        bounds = part.split(":")
        if len(bounds) != 2 or not all(_BOUND.match(b) for b in bounds):
            raise CycleError(f"--cycle {spec!r}: expected 'auto', 'auto:N', 'none' or START:END in frames "
                             f"(120:252) or seconds (1.2s:2.3s), several separated by commas")
        windows.append((bounds[0].strip(), bounds[1].strip()))
    return CycleSpec("windows", len(windows), tuple(windows))


def _frame(bound: str, dt: float) -> int:
    m = _BOUND.match(bound)
    value, seconds = float(m.group(1)), m.group(2) == "s"
    return int(round(value / dt)) if seconds else int(value)


def window_frames(spec: CycleSpec, dt: float, n_frames: int, where: str) -> list[tuple[int, int]]:
    """The given windows of a "windows" spec as frame pairs, checked against the clip."""
    out = []
    for a, b in spec.windows:
        s, e = _frame(a, dt), _frame(b, dt)
        if not 0 <= s < e < n_frames:
            raise CycleError(f"{where}: cycle {a}:{b} is frames {s}:{e}, outside the clip's frames 0..{n_frames - 1} "
                             f"(or empty)")
        if e - s < 3:
            raise CycleError(f"{where}: cycle {a}:{b} spans {e - s} frames; a loop needs at least 3")
        out.append((s, e))
    return out


def stride_period(q: np.ndarray, dt: float, lo_s: float = 0.5, hi_s: float = 2.2) -> float:
    """Stride period [s] of hinge angles q (T, H): the lag in [lo_s, hi_s] of highest
    autocorrelation (centred, summed over hinges, normalised by the overlap)."""
    T = q.shape[0]
    x = q - q.mean(axis=0)
    lo, hi = max(2, int(lo_s / dt)), min(T - 2, int(hi_s / dt))
    if hi <= lo:
        raise CycleError(f"{T} frames of {dt:.4f} s ({T * dt:.2f} s): too short to hold a stride of "
                         f"{lo_s:.1f} s or more")
    n = 1 << int(math.ceil(math.log2(2 * T)))
    F = np.fft.rfft(x, n=n, axis=0)
    ac = np.fft.irfft(np.abs(F) ** 2, n=n, axis=0)[:T].sum(axis=1)
    ac = ac / (T - np.arange(T))
    lags = np.arange(lo, hi + 1)
    return float(lags[int(np.argmax(ac[lags]))] * dt)


def find_cycles(clip: mocap.Clip, max_cycles: int = 8) -> list[Cycle]:
    """Non-overlapping loop windows of a one-shot clip, best (lowest residual) first."""
    if clip.n_frames < 8:
        raise CycleError(f"clip {clip.name!r} ({clip.source or 'no file'}): {clip.n_frames} frames, too few for a cycle")
    q = mocap.channels_to_hinges(clip.angles, clip.joints)
    dt = clip.dt
    period = stride_period(q, dt)
    P = int(round(period / dt))
    dq = np.gradient(q, dt, axis=0)
    T = q.shape[0]
    lengths = np.arange(max(3, int(0.8 * P)), int(math.ceil(1.25 * P)) + 1)
    lengths = lengths[lengths < T]
    if not len(lengths):
        raise CycleError(f"clip {clip.name!r} ({clip.source or 'no file'}): {T} frames, shorter than one stride "
                         f"({P} frames)")
    hips = [mocap.HINGES.index(n) for n in ("right_hip_y", "left_hip_y")] if clip.joints == mocap.SKELETON else [0]
    best: list[tuple[float, int, int]] = []
    ranges = []
    for L in lengths:
        s = np.arange(0, T - L)
        e = s + L
        tau = L * dt / TWO_PI
        res = np.sqrt(np.mean((q[e] - q[s]) ** 2, axis=1)) + tau * np.sqrt(np.mean((dq[e] - dq[s]) ** 2, axis=1))
        # hip-pitch range inside each window (sliding max - min)
        win = np.lib.stride_tricks.sliding_window_view(q[:, hips], L + 1, axis=0)  # (T-L, n_hips, L+1)
        rng = (win.max(axis=-1) - win.min(axis=-1)).min(axis=1)
        ranges.append(rng)
        best.extend(zip(res.tolist(), s.tolist(), e.tolist()))
    full = np.concatenate(ranges)
    need = 0.6 * float(np.percentile(full, 95))
    yaw = np.unwrap(mocap.yaw_of(clip.root_quat))
    scored = sorted((r + TURN_WEIGHT * abs(yaw[e] - yaw[s]), r, s, e) for (r, s, e), g in zip(best, full) if g >= need)
    out: list[Cycle] = []
    for _, r, s, e in scored:
        if all(e <= c.start or s >= c.end for c in out):
            out.append(Cycle(int(s), int(e), float(r), float(yaw[e] - yaw[s])))
            if len(out) >= max_cycles:
                break
    if not out:
        raise CycleError(f"clip {clip.name!r} ({clip.source or 'no file'}): no stride found (the legs barely move)")
    return out


def loop_residual(clip: mocap.Clip, start: int, end: int) -> float:
    """The residual [rad] of the window [start, end] (see the module notes)."""
    q = mocap.channels_to_hinges(clip.angles, clip.joints)
    dq = np.gradient(q, clip.dt, axis=0)
    tau = (end - start) * clip.dt / TWO_PI
    return float(np.sqrt(np.mean((q[end] - q[start]) ** 2)) + tau * np.sqrt(np.mean((dq[end] - dq[start]) ** 2)))


def _resample_window(clip: mocap.Clip, s: int, e: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames s..e (inclusive) of angles, root position (relative to frame s) and root quaternion,
    resampled to n + 1 evenly spaced samples."""
    t_old = np.arange(s, e + 1, dtype=float)
    t_new = np.linspace(s, e, n + 1)
    ang = np.stack([np.interp(t_new, t_old, clip.angles[s:e + 1, k]) for k in range(clip.angles.shape[1])], axis=1)
    rel = clip.root_pos[s:e + 1] - clip.root_pos[s]
    pos = np.stack([np.interp(t_new, t_old, rel[:, k]) for k in range(3)], axis=1)
    q = clip.root_quat[s:e + 1]
    rots = Rotation.from_quat(np.concatenate([q[:, 1:], q[:, :1]], axis=1))
    xyzw = Slerp(t_old, rots)(t_new).as_quat()
    return ang, pos, np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def cut_cycle(clip: mocap.Clip, windows: list[tuple[int, int]], name: str | None = None) -> mocap.Clip:
    """A looping clip from one window [start, end] of a one-shot clip, or the average of several
    (each resampled to their mean length; angles and root path relative to each start averaged,
    the root's orientation and start taken from the first window). The seam is closed as for
    DeepMimic loops (:func:`mocap._finish_clip`)."""
    if clip.loops:
        raise CycleError(f"clip {clip.name!r} is already a looping clip")
    if not windows:
        raise EmptyClipError(f"clip {clip.name!r}: no cycle windows given")
    if len(windows) == 1:
        s, e = windows[0]
        ang, pos, quat = clip.angles[s:e + 1], clip.root_pos[s:e + 1], clip.root_quat[s:e + 1]
        dt = clip.dt
    else:
        n = int(round(np.mean([e - s for s, e in windows])))
        parts = [_resample_window(clip, s, e, n) for s, e in windows]
        ang = np.mean([p[0] for p in parts], axis=0)
        pos = np.mean([p[1] for p in parts], axis=0) + clip.root_pos[windows[0][0]]
        quat = parts[0][2]
        dt = float(np.mean([(e - s) * clip.dt / n for s, e in windows]))
    out = mocap._finish_clip(name or clip.name, dt, clip.joints, np.asarray(ang), np.asarray(pos),
                             mocap.continuous_quaternions(np.asarray(quat)), True, clip.source)
    return out


def face_forward(clip: mocap.Clip) -> mocap.Clip:
    """The clip turned about z so that its travel (one cycle's root displacement, or first to last
    frame) points along +x, and moved so that it starts above the origin."""
    delta = clip.cycle_root_delta if clip.loops else clip.root_pos[-1] - clip.root_pos[0]
    if np.linalg.norm(delta[:2]) < 1e-6:
        yaw = float(np.mean(mocap.yaw_of(clip.root_quat)))
    else:
        yaw = math.atan2(delta[1], delta[0])
    turn = Rotation.from_euler("z", -yaw)
    pos = clip.root_pos - np.array([clip.root_pos[0, 0], clip.root_pos[0, 1], 0.0])
    pos = turn.apply(pos)
    q = clip.root_quat
    rots = turn * Rotation.from_quat(np.concatenate([q[:, 1:], q[:, :1]], axis=1))
    xyzw = rots.as_quat()
    quat = mocap.continuous_quaternions(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1))
    return replace(clip, root_pos=pos, root_quat=quat, cycle_root_delta=turn.apply(clip.cycle_root_delta))
