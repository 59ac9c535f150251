"""Scenario files (TOML): validation errors name the file and key; short kinematic runs whose
metrics come from the run (lock-step sync against its uncoupled baseline, PCA vs 3-source
convergence, soldiers forming up); determinism; the crowd command's modes and errors."""

import argparse
import json

import numpy as np
import pytest

from synergait.controllers import scenarios as sc


def _cfg(name, **changes):
    cfg = sc.load_scenario(name)
    for key, value in changes.items():
        section, _, k = key.rpartition(".")
        (cfg[section] if section else cfg)[k] = value
    return cfg


def test_every_shipped_scenario_validates():
    names = sc.list_scenarios()
    assert set(names) >= {"lockstep", "emotion_groups", "soldiers", "folk_dance", "pca_vs_sources"}
    for name in names:
        cfg = sc.load_scenario(name)
        assert cfg["kind"] in sc.SCHEMA and cfg["name"] == name


@pytest.mark.parametrize("text, message", [
    ('name = "x"\nkind = "parade"', r"<t>: key 'kind' = 'parade' is not a scenario kind"),
    ('name = "x"', r"<t>: key 'kind' is required"),
    ('name = "x"\nkind = "lockstep"\n[coupling]\nk = "strong"', r"<t>: key 'coupling.k' must be a number, got str"),
    ('name = "x"\nkind = "lockstep"\n[crowd]\nfolowers = 3', r"<t>: unknown key 'crowd.folowers'"),
    ('name = "x"\nkind = "lockstep"\n[crowd]\nfollowers = 0', r"<t>: key 'crowd.followers' has an invalid value 0"),
    ('name = "x"\nkind = "lockstep"\n[music]\ngain = 1', r"<t>: unknown key 'music' for kind 'lockstep'"),
    ('kind = "lockstep"', r"<t>: key 'name' is required"),
    ('name = "x"\nkind = "folk_dance"\n[dance]\nzones = [0, 1, 1, 2, 3]', r"key 'dance.zones' has an invalid value"),
    ('name = "x"\nkind = "lockstep"\nseconds = true', r"key 'seconds' must be a number, got bool"),
    ('name = "x\nkind', r"<t>: not valid TOML"),
])
def test_validation_errors_name_the_key(text, message):
    with pytest.raises(sc.ScenarioError, match=message):
        sc.parse_scenario(text, "<t>")


def test_unknown_scenario_name_lists_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match=r"scenario 'nope': no such file .*lockstep"):
        sc.load_scenario("nope")


def test_lockstep_crowd_synchronises_and_its_baseline_does_not():
    cfg = _cfg("lockstep", **{"crowd.followers": 4, "crowd.per_row": 2})
    res = sc.run_scenario(cfg, seconds=8.0)
    m = res.metrics
    assert m["certificate"]["contracting"]
    assert m["order_parameter_initial"] < 0.8
    assert m["order_parameter_final"] > 0.99 and m["max_phase_error_final_rad"] < 0.05
    assert m["sync_time_s"] is not None and m["sync_time_s"] < 8.0
    assert m["order_parameter_final_uncoupled"] < 0.8
    assert m["collisions"] == 0 and m["characters"] == 5


def test_soldiers_form_up():
    res = sc.run_scenario("soldiers", seconds=20.0)
    m = res.metrics
    assert m["along_error_final_m"] < 0.5 * m["along_error_initial_m"]
    assert m["lateral_error_final_m"] < 0.3 and m["collisions"] == 0


def test_pca_and_three_source_characters_both_converge():
    cfg = _cfg("pca_vs_sources", **{"models.trials": 1})
    m = sc.run_scenario(cfg, seconds=15.0).metrics
    for key in ("three_source", "pca"):
        assert m[key]["convergence_time_s"] is not None and m[key]["phase_error_final_rad_max"] < 0.1
    assert m["three_source"]["oscillators"] == 3 and m["pca"]["oscillators"] == 7


def test_same_seed_same_run():
    cfg = _cfg("emotion_groups", **{"groups.per_group": 3})
    a = sc.run_scenario(cfg, seconds=2.0, record=True)
    b = sc.run_scenario(cfg, seconds=2.0, record=True)
    c = sc.run_scenario(cfg, seconds=2.0, record=True, rng=np.random.default_rng(9))
    assert np.array_equal(a.points, b.points) and a.metrics == b.metrics
    assert not np.array_equal(a.points, c.points)
    assert a.points.shape == (len(a.times), 6, 20, 3)


def test_order_parameter_and_settle_time():
    assert sc.order_parameter(np.zeros(5)) == pytest.approx(1.0)
    assert sc.order_parameter(np.array([0.0, np.pi])) == pytest.approx(0.0, abs=1e-12)
    t = np.arange(5.0)
    assert sc.settle_time(t, [False, True, False, True, True]) == 3.0
    assert sc.settle_time(t, [True, True, True, True, False]) is None


def _cli(argv):
    from synergait.commands import crowd

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    crowd.register(sub)
    args = parser.parse_args(["crowd"] + argv)
    return args.func(args)


def test_crowd_command_json_and_physics_mode(capsys, tmp_path):
    assert _cli(["lockstep", "--seconds", "1", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["scenario"] == "lockstep" and m["duration_s"] == pytest.approx(1.0, abs=0.02)
    from synergait.controllers import physics

    if not hasattr(physics, "run_crowd"):
        assert _cli(["lockstep", "--physics"]) == 2
        assert "physics crowd mode not available yet" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\nkind = "lockstep"\n[crowd]\nspacing = "wide"\n')
    assert _cli([str(bad)]) == 1
    assert f"{bad}: key 'crowd.spacing' must be a number, got str" in capsys.readouterr().err


def test_folk_dance_corridor_locks_to_the_music():
    m = sc.run_scenario("folk_dance", seconds=22.0).metrics
    assert m["characters"] == 16 and m["collisions"] == 0
    assert m["corridor_order_parameter_initial"] < 0.8
    assert m["corridor_order_parameter"] > 0.99 and m["corridor_music_locking"] > 0.99
    assert m["corridor_certificate"]["contracting"]
