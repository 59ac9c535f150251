"""The fig. 5.6 (arm raised at different gait phases) and ch. 6.1 (coupling topologies on walkers)
scenarios: their figures come from the runs and can fail."""

from __future__ import annotations

import numpy as np
import pytest

from synergait.controllers import scenarios as sc


@pytest.fixture(scope="module")
def arm():
    return sc.run_scenario("arm_raise")


def test_arm_raised_at_each_avatars_gait_phase_without_a_mask(arm):
    """Each avatar raises the arm when its gait crosses its trigger phase (0 and pi) and lowers it
    hold_s later at the same phase; the gait of the triggered avatar stays the twin's; the movement's
    energy share on the arm channels is the learned weights' (measured 0.739; thesis: the weights are
    significantly non-zero on shoulder and elbow only)."""
    m = arm.metrics
    cfg = sc.load_scenario("arm_raise")
    assert m["figure"] == "thesis fig. 5.6" and m["mask"] == "none" and m["all_raised_and_lowered"]
    assert m["model"]["method"] == "anechoic"
    for a, phase in zip(m["avatars"], cfg.avatars.trigger_phases):
        for key in ("phase_at_up_rad", "phase_at_down_rad"):
            assert abs(np.angle(np.exp(1j * (a[key] - phase)))) < 0.1  # within one tick's phase advance
        assert a["t_up_s"] >= cfg.one_shot.start_s and a["t_down_s"] >= a["t_up_s"] + cfg.one_shot.hold_s
        assert a["gait_phase_difference_to_twin_rad"] == 0.0
        assert a["arm_share"] == pytest.approx(m["one_shot"]["weights_arm_share"], abs=1e-9)
        assert a["peak_arm_deviation_rad"] > 1.0
    assert abs(m["avatars"][1]["t_up_s"] - m["avatars"][0]["t_up_s"]) > 0.3  # different relative timings
    assert 0.70 <= m["localisation_arm_share"] < 0.78
    # the movement comes back: after the down movement and the blend's ramp the poses equal the twins'
    X = arm.trace["angles"]
    assert np.abs(X[-1, :2] - X[-1, 2:]).max() < 1e-9
    trig = arm.trace["trigger"]  # (T, triggered avatars): the figure's green line
    assert trig.shape[1] == 2 and trig.max() == 1.0 and trig[0].max() == 0.0 and trig[-1].max() == 0.0


def test_full_clip_weights_give_the_whole_fit_share():
    cfg = sc.load_scenario("arm_raise").changed(**{"one_shot.weights": "full_clip", "seconds": 4.0})
    m = sc.run_scenario(cfg).metrics
    assert m["avatars"][0]["arm_share"] == pytest.approx(m["one_shot"]["full_fit_arm_share"], abs=1e-9)


@pytest.fixture(scope="module")
def sync():
    return sc.run_scenario(sc.load_scenario("sync_topologies").changed(seconds=10.0))


def test_sync_topologies_on_walkers_against_contraction(sync):
    """Every topology synchronises; the certified Osc1 network (osc1_only) reaches the dispersion
    tolerance within the contraction bound and decays at least at the guaranteed rate (measured
    0.42-0.88 s against 1.24 s; 7.5 s for the leader, whose bound is alpha - c); inside whole
    characters (eq. 4.9 couples Osc1 to the other oscillators) the tail is slower than the bound
    (measured 0.31-0.38 /s against 2.18 /s)."""
    m = sync.metrics
    assert [r["graph"] for r in m["topologies"]] == ["all-to-all", "chain", "ring", "star", "leader"]
    assert m["all_synchronised"] and m["model"]["method"] == "anechoic" and m["collisions"] == 0
    for r in m["topologies"]:
        assert r["contracting"] and r["coupling_bound"] == pytest.approx(2.5 * m["osc1_jacobian_bound"], rel=1e-9)
        o = r["osc1_only"]
        assert o["within_prediction"] and o["measured_rate"] >= r["guaranteed_rate"]
        assert r["sync_time_s"] > o["sync_time_s"]
        assert r["measured_rate"] < r["guaranteed_rate"] or r["graph"] == "leader"
    lead = m["topologies"][-1]
    assert lead["within_prediction"] and lead["guaranteed_rate"] == pytest.approx(lead["alpha"] - m["osc1_jacobian_bound"])


def test_new_kinds_are_listed_and_kinematic_only(capsys):
    from synergait.cli import main
    from synergait.controllers import crowd_physics as cp

    assert main(["crowd", "--list"]) == 0
    out = capsys.readouterr().out
    assert "arm_raise: fig. 5.6" in out and "sync_topologies: ch. 6.1" in out
    with pytest.raises(cp.PhysicsCrowdError, match="kind 'arm_raise' has no physics mode"):
        cp.run_crowd(sc.load_scenario("arm_raise"), seconds=1.0)
