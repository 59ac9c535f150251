"""Scenario files (TOML): validation errors name the file and key; short kinematic runs whose
metrics come from the run (lock-step sync against its uncoupled baseline, PCA vs 3-source
convergence, soldiers forming up); determinism; the crowd command's modes and errors."""

import argparse
import dataclasses
import json
import warnings

import numpy as np
import pytest

from synergait.controllers import scenarios as sc


def _cfg(name, **changes):
    return sc.load_scenario(name).changed(**changes)


def test_every_shipped_scenario_validates():
    names = sc.list_scenarios()
    assert set(names) >= {"lockstep", "emotion_groups", "soldiers", "folk_dance", "pca_vs_sources"}
    for name in names:
        cfg = sc.load_scenario(name)
        assert cfg.kind in sc.SCHEMA and cfg.name == name
        assert type(cfg).__name__ == "".join(p.capitalize() for p in cfg.kind.split("_")) + "Scenario"
        with pytest.raises(dataclasses.FrozenInstanceError):
            cfg.seed = 3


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


def test_changed_config_is_validated_again():
    cfg = sc.load_scenario("lockstep")
    assert cfg.changed(**{"crowd.followers": 4}).crowd.followers == 4 and cfg.crowd.followers == 8
    with pytest.raises(sc.ScenarioError, match=r"lockstep.toml: unknown key 'crowd.folowers'"):
        cfg.changed(**{"crowd.folowers": 4})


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
    m = sc.run_scenario("soldiers").metrics  # 30 s; measured: formed up at 9.4 s (README)
    assert m["along_error_final_m"] < 0.15 * m["along_error_initial_m"]
    assert m["lateral_error_final_m"] < 0.25 and m["collisions"] == 0 and m["arrived"] == 6
    assert m["formed_up_time_s"] is not None and 5.0 < m["formed_up_time_s"] < 15.0
    assert m["model"]["method"] == "anechoic"


def test_pca_and_three_source_characters_both_converge_and_the_anechoic_one_is_faster():
    m = sc.run_scenario("pca_vs_sources", seconds=12.0).metrics  # the file's 5 trials, the real models
    for key in ("three_source", "pca"):
        assert m[key]["convergence_time_s"] is not None and m[key]["phase_error_final_rad_max"] < 0.1
    assert m["three_source"]["oscillators"] == 3 and m["pca"]["oscillators"] == 7
    assert m["three_source"]["model"]["method"] == "anechoic" and m["three_source"]["model"]["sources"] == 3
    assert m["three_source"]["model"]["file"].endswith("synergy_model.npz")
    assert m["pca"]["model"]["method"] == "pca" and m["pca"]["model"]["sources"] == 7
    # measured (README): 3-source 5.97 s, PCA-7 7.50 s over the 5 trials
    assert m["faster"] == "three_source"
    assert m["three_source"]["convergence_time_s"] < m["pca"]["convergence_time_s"]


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
    for name in ("lockstep", "folk_dance", "soldiers", "emotion_groups"):
        assert _cli([name, "--seconds", "1", "--json"]) == 0
        m = json.loads(capsys.readouterr().out)
        assert m["scenario"] == name and m["duration_s"] == pytest.approx(1.0, abs=0.02)
        assert m["model"]["method"] == "anechoic" and m["model"]["sources"] == 3
        assert m["model"]["file"].endswith("synergait/data/synergy_model.npz")
        assert m["steering"]["mode"] == "morph"
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\nkind = "lockstep"\n[crowd]\nspacing = "wide"\n')
    assert _cli([str(bad)]) == 1
    assert f"{bad}: key 'crowd.spacing' must be a number, got str" in capsys.readouterr().err


def test_folk_dance_corridor_locks_to_the_music():
    m = sc.run_scenario("folk_dance", seconds=22.0).metrics
    assert m["characters"] == 16 and m["collisions"] == 0 and m["model"]["method"] == "anechoic"
    assert m["corridor_order_parameter_initial"] < 0.8
    assert m["corridor_order_parameter"] > 0.99 and m["corridor_music_locking"] > 0.99
    assert m["corridor_certificate"]["contracting"]


def _turn_world(steering="morph"):
    cfg = _cfg("lockstep", **{"nav.steering": steering})
    make, _ = sc.kinematic_backend(cfg)
    w = make(np.array([[0.0, 0.0]]), np.zeros(1), np.zeros(1), ["walk"])
    return cfg, w


def test_steering_by_morph_turns_at_the_blend_of_the_turn_styles_yaw_rates():
    cfg, w = _turn_world()
    from synergait.learning import mocap

    rl, rr = (abs(mocap.shipped_clip(n).cycle_yaw_delta) / mocap.shipped_clip(n).duration
              for n in ("turn_left1", "turn_right1"))
    assert w.turn_rates == pytest.approx((rl, rr))
    goal = np.array([[0.0, 20.0]])  # 90 deg to the left
    k_left, k_right = w.turn_index
    seen = []
    for _ in range(120):
        w.step(goal)
        W = w.cpg.style_weights[0]
        seen.append((W[k_left], W[k_right], w.turn_rate[0]))
        # the heading rate is the blend of the measured yaw rates, nothing else
        assert w.turn_rate[0] == pytest.approx(W[k_left] * rl - W[k_right] * rr, abs=1e-12)
        assert W.sum() == pytest.approx(1.0)
    s = np.array(seen)
    # left turn style blended in, the right one only from the balanced mixture (eq. 5.12) and fading
    assert s[:, 0].max() > 0.3 and s[:, 1].max() <= (1 - w.beta) / 8 + 1e-12 and s[-1, 1] < s[0, 1]
    assert np.degrees(w.kc.yaw[0]) > 30.0  # the character turned left by the blend
    # back to straight walking once on course: the turn weight fades
    for _ in range(600):
        w.step(goal)
    assert w.cpg.style_weights[0, k_left] < 0.5 * s[:, 0].max()  # the turn weight fades towards the balanced mix


def test_balanced_mixture_at_zero_turn_rate_does_not_turn():
    cfg = _cfg("lockstep", **{"nav.balanced": True})
    make, _ = sc.kinematic_backend(cfg)
    w = make(np.array([[0.0, 0.0]]), np.zeros(1), np.zeros(1), ["walk"])  # weights set at turn rate 0
    W = w.cpg.style_weights[0]
    k_left, k_right = w.turn_index
    assert W[w.style_names.index("walk")] == pytest.approx(0.75)  # eq. 5.12
    assert W[k_left] == pytest.approx((1 + w.beta) / 8) and W[k_right] == pytest.approx((1 - w.beta) / 8)
    assert w.turn_rate[0] == pytest.approx(0.0, abs=1e-12)


def test_unknown_turn_style_is_named():
    with pytest.raises(sc.ScenarioError, match=r"key 'nav.turn_styles' names 'spin'"):
        cfg = _cfg("lockstep", **{"nav.turn_styles": ["spin", "turn_right1"]})
        sc.kinematic_backend(cfg)[0](np.zeros((1, 2)), np.zeros(1), np.zeros(1), ["walk"])


def test_a_scenario_can_learn_its_model_from_named_clips_with_the_anechoic_method():
    cfg = _cfg("lockstep", **{"model.learn": ["walk", "turn_left1", "turn_right1"], "model.gaits": ["walk"],
                              "crowd.followers": 2, "coupling.baseline": False, "nav.balanced": False})
    res = sc.run_scenario(cfg, seconds=4.0)
    m = res.metrics
    assert m["model"] == {"method": "anechoic", "sources": 3, "non_periodic_sources": 0,
                          "file": "learned from clips walk, turn_left1, turn_right1 (3 sources, anechoic)"}
    walked = res.trace["pos"][-1, :, 0] - res.trace["pos"][0, :, 0]
    # the learned model walks and steers by its turn styles (the balanced mixture is off: this branch's
    # learning code fits without the canonical alignment of learn d2d8633, and its mixtures walk slowly)
    assert walked.min() > 1.5  # measured 1.8 .. 2.9 m in 4 s (fade-in included)
    assert m["steering"]["mode"] == "morph" and m["order_parameter_final"] > 0.95
    with pytest.raises(sc.ScenarioError, match=r"key 'model.gaits' = 'walk_forward' is not a periodic style"):
        sc.run_scenario(cfg.changed(**{"model.gaits": ["walk_forward"]}), seconds=0.1)
