"""Same seed twice -> identical arrays: every shipped scenario (kinematic backend, and the physics
backend for the kinds that have one), the physics walker and the servo biped walker. Short runs;
small crowds where the scenario file allows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from synergait.controllers import balance, biped
from synergait.controllers import crowd_physics as cp
from synergait.controllers import scenarios as sc
from synergait.controllers.cpg_reference import CPGReference
from synergait.controllers.physics import PhysicsWalker

#: wall-clock figures of a physics run (they vary with the machine's load)
TIMINGS = ("realtime_factor", "cpu_realtime_factor", "controller_share", "navigation_share", "wall_s", "timing")

#: physics runs: the shipped file of each kind physics mode runs, shrunk to a few characters
PHYSICS = {"folk_dance": {"dance.couples": 1}, "lockstep": {"crowd.followers": 2, "crowd.per_row": 2},
           "emotion_groups": {"groups.per_group": 1, "groups.per_row": 1}, "soldiers": {"rank.soldiers": 2},
           "father_son": {}}


def _arrays(trace: dict) -> dict:
    """The trace's numeric arrays (the backend object and other non-arrays left out)."""
    out = {}
    for key, value in trace.items():
        a = np.asarray(value) if isinstance(value, (list, np.ndarray)) else None
        if a is not None and a.dtype != object and a.size:
            out[key] = a
    return out


def _without_timings(m):
    """The metrics with the wall-clock figures left out, at every depth."""
    if isinstance(m, dict):
        return {k: _without_timings(v) for k, v in m.items() if k not in TIMINGS}
    return m


def _assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b) and len(a) > 0
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_every_shipped_scenario_and_physics_kind_is_covered():
    kinds = {sc.load_scenario(name).kind for name in PHYSICS}
    assert kinds == set(cp.SUPPORTED_KINDS) == set(sc.KINDS)
    assert len(sc.list_scenarios()) >= 7


@pytest.mark.parametrize("name", sc.list_scenarios())
def test_kinematic_scenario_same_seed_same_arrays(name):
    runs = [sc.run_scenario(name, seconds=2.0, record=True) for _ in range(2)]
    a, b = runs
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.points.shape[0] == len(a.times) > 0
    if name != "pca_vs_sources":  # it records no trace, only skeletons and metrics
        _assert_same(_arrays(a.trace), _arrays(b.trace))
    assert json.dumps(a.metrics, sort_keys=True) == json.dumps(b.metrics, sort_keys=True)


@pytest.mark.parametrize("name", sorted(PHYSICS))
def test_physics_scenario_same_seed_same_arrays(name):
    cfg = sc.load_scenario(name).changed(**PHYSICS[name]) if PHYSICS[name] else sc.load_scenario(name)
    traces, metrics = [], []
    for _ in range(2):
        tr = {}
        m = cp.run_crowd(cfg, seconds=0.6, progress=False, trace=tr)
        traces.append(_arrays(tr))
        assert {"realtime_factor", "controller_share"} <= set(m)  # the timings left out below exist
        metrics.append(_without_timings(m))
    _assert_same(*traces)
    assert traces[0]["pos"].shape[1] == metrics[0]["characters"]
    assert json.dumps(metrics[0], sort_keys=True) == json.dumps(metrics[1], sort_keys=True)


def test_physics_crowd_other_rng_other_start_phases():
    cfg = sc.load_scenario("folk_dance").changed(**PHYSICS["folk_dance"])
    runs = []
    for rng in (None, np.random.default_rng(5)):
        tr = {}
        cp.run_crowd(cfg, seconds=0.6, progress=False, trace=tr, rng=rng)
        runs.append(tr)
    assert np.abs(runs[1]["phase"][0] - runs[0]["phase"][0]).max() > 0.1


def test_physics_walker_same_seed_same_arrays_other_seed_differs():
    ref = CPGReference()
    runs = [PhysicsWalker(ref, balance.load_gains(), seed=s, init_noise=0.2).run(0.6) for s in (7, 7, 8)]
    a, b, c = runs
    for field in ("time", "pelvis", "com", "phase", "stance", "qpos", "qref", "fell", "fall_time"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert np.abs(c.qpos - a.qpos).max() > 1e-6


def test_biped_walker_same_seed_same_arrays_other_seed_differs():
    runs = [biped.BipedWalker(seed=s).run(2.0) for s in (7, 7, 8)]
    a, b, c = runs
    for field in ("time", "torso", "up_z", "qpos", "target", "touch"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert not np.array_equal(a.qpos, c.qpos)
    assert a.qpos.shape == (250, 20) and a.torso.shape == (250, 3)
