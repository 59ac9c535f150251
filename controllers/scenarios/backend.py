"""The backend protocol a scenario drives, and the run result.

A scenario (:mod:`.lockstep`, :mod:`.folk_dance`, ...) is written once against :class:`Backend`:
it lays the characters out, then every tick reads positions and gait phases, sends pace, step
size, style mixture, music drive, Osc1 coupling or distance-frequency following, and calls
:meth:`Backend.step` with the goals; its metrics come from :meth:`Backend.arrays` and its own
records. Two backends implement it: the kinematic :class:`~.world.World` (SynergyCPG + stance-foot
propagation) and the physics :class:`~synergait.controllers.crowd_physics.PhysicsCrowd` (MuJoCo humanoids
on the live CPG). What a backend cannot do as asked (a physics walker cannot stop, nor slow below
its cadence floor) it says in its own metrics.
"""

from __future__ import annotations

from typing import Callable, NamedTuple, Protocol

import numpy as np

from ..kinematic import BONE_INDEX, HEAD_POINT


class Backend(Protocol):
    """What a scenario needs from a crowd of characters. Arrays are per character (n,)."""

    n: int
    dt: float  # [s] between scenario ticks
    t: float  # [s] simulated time
    mode: str  # "kinematic" | "physics"
    can_stop: bool  # whether an arrived character stands still
    active: np.ndarray  # (n,) bool: still navigating (not arrived, not fallen)
    arrival_time: np.ndarray  # (n,) [s], inf before arrival
    avoid_weight: float  # factor on the other characters' repellers

    def positions(self) -> np.ndarray: ...  # (n, 2) [m]

    def gait_phase(self) -> np.ndarray: ...  # (n,) [rad]

    def gait_frequency(self) -> float: ...  # [rad/s] of the straight gait at nominal pace

    def standing(self) -> np.ndarray: ...  # (n,) bool

    def set_pace(self, pace) -> None: ...  # eigenfrequency factor (n,)

    def set_step(self, step) -> None: ...  # step-size factor (n,)

    def set_following(self, distance, m, max_rel: float) -> None: ...  # eq. 2.36 on the eigenfrequency

    def set_styles(self, weights, names) -> None: ...  # straight style mixture (n, S) over names

    def set_drive(self, phase_fn, gain) -> None: ...  # music on Osc1

    def set_coupling(self, graph, context: str): ...  # Osc1 coupling; returns the certificate

    def osc1_jacobian_bound(self) -> float: ...

    def step(self, goal, arrive_line=None) -> None: ...  # navigate towards goals (n, 2) [m]; advance

    def run(self, seconds: float, tick: Callable) -> dict: ...  # tick(self) per scenario tick; metrics

    def arrays(self) -> dict: ...  # "t" (T,), "pos" (T, n, 2), "phase" (T, n), "standing" (T, n)


class ScenarioResult(NamedTuple):
    name: str
    kind: str
    metrics: dict  # JSON-ready figures computed from the run
    times: np.ndarray  # (T,) [s]
    points: np.ndarray | None  # (T, n, P, 3) world skeletons [m] when recorded (float32), kinematic only
    columns: np.ndarray  # (m, 2) static columns [m]
    dt: float
    trace: dict  # the run's recorded arrays (backend and scenario), for tests and plots
    bones: np.ndarray = BONE_INDEX  # (B, 2) indices into the points' P axis: the skeleton drawn
    head: int = HEAD_POINT  # the points' index of the head


def ticks(cfg, seconds, dt=None) -> int:
    return int(round((cfg.seconds if seconds is None else seconds) / (cfg.dt if dt is None else dt)))


def base_metrics(be, arr: dict, cfg, columns=None, column_radius: float = 0.0, reached=None) -> dict:
    """Collisions, arrival and duration of a run (both backends)."""
    from .metrics import collision_count

    m = collision_count(arr["pos"], cfg.nav.body_radius, None, columns if columns is not None and len(columns) else None,
                        column_radius)
    reached = np.isfinite(be.arrival_time) if reached is None else np.asarray(reached, dtype=bool)
    m.update({"characters": be.n, "arrived": int(reached.sum()), "arrival_rate": float(reached.mean()),
              "duration_s": float(be.t)})
    return m
