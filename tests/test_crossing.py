"""Crossing benchmarks of kinematic crowds: antipodal circle and head-on groups (``synergait bench crossing``)."""

import json

import numpy as np
import pytest

from synergait import cli
from synergait.controllers import crowd as W


@pytest.mark.parametrize("n", [8, 16])
@pytest.mark.parametrize("scenario", ["circle", "groups"])
def test_no_collisions_and_everyone_arrives_within_twice_the_straight_time(scenario, n):
    run, m = W.simulate_crossing(scenario, n)
    assert m["agents"] == n
    assert m["collisions"] == 0
    assert m["min_separation_m"] >= 2 * W.CrowdParams().body_radius
    assert m["arrived"] == n
    assert m["time_ratio"] <= 2.0
    assert 0.95 <= m["mean_path_ratio"] <= m["path_ratio"] < 2.0  # arrival counts within 0.5 m of the goal


def test_scenario_geometry():
    start, goal = W.antipodal_circle(8)
    assert np.allclose(np.hypot(*start.T), 6.0)
    assert np.allclose(goal, -start)
    start, goal = W.head_on_groups(16)
    assert len(start) == 16
    assert np.all(start[:8, 0] < 0) and np.all(start[8:, 0] > 0)
    assert np.all(goal[:8, 0] > 0) and np.all(goal[8:, 0] < 0)
    assert np.allclose(np.hypot(*(goal - start).T), np.hypot(*(goal - start).T)[0])  # same distance for all


def test_crowd_is_deterministic_and_outputs_morph_weights():
    a, ma = W.simulate_crossing("circle", 8)
    b, mb = W.simulate_crossing("circle", 8)
    assert np.array_equal(a.pos, b.pos) and ma == mb
    assert a.weights.shape == a.pos.shape[:2] + (3,)
    assert np.allclose(a.weights.sum(axis=-1), 1.0)
    assert a.weights[:, :, 1:].max() > 0.2  # agents turned (left or right curved walking morphed in)


def test_collision_metric_counts_overlaps():
    p = W.CrowdParams()
    pos = np.zeros((3, 2, 2))
    pos[:, 1, 0] = [1.0, 0.4, 1.0]  # the pair touches once (0.4 m < 2 x 0.25 m)
    run = W.CrowdRun(times=np.arange(3.0), pos=pos, heading=np.zeros((3, 2)), speed=np.zeros((3, 2)),
                     weights=np.zeros((3, 2, 3)), present=np.ones((3, 2), bool), arrival_time=np.array([1.0, 2.0]),
                     goal=np.array([[1.3, 0.0], [2.6, 0.0]]), start=np.zeros((2, 2)))
    m = W.crossing_metrics(run, p)
    assert m["collisions"] == 1
    assert m["min_separation_m"] == pytest.approx(0.4)


def test_crossing_benchmark_json(capsys):
    assert cli.main(["bench", "crossing", "--agents", "8", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for sc in ("circle", "groups"):
        for key in ("collisions", "min_separation_m", "arrived", "agents", "time_ratio"):
            assert key in r[sc]
        assert r[sc]["collisions"] == 0 and r[sc]["arrived"] == 8
    assert r["body_radius_m"] == 0.25
    assert r["passed"] is True
