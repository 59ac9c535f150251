"""The thesis experiments as crowd scenarios (kinematic, shipped anechoic model): the emotion groups
swapping styles (fig. 5.14), the folk dance reaching every zone and returning to the entrance with
coupled partners (ch. 5.2.2, fig. 5.7), father and son (fig. 5.8)."""

import numpy as np
import pytest

from synergait.controllers import scenarios as sc


def _cfg(name, **changes):
    return sc.load_scenario(name).changed(**changes)


def test_emotion_groups_swap_styles_without_collisions():
    m = sc.run_scenario(_cfg("emotion_groups", **{"groups.per_group": 3}), seconds=35.0).metrics  # fig. 5.14
    assert m["contagion_mode"] == "swap" and m["thesis_figure"] == "5.14"
    assert m["style_b_weight_group_a"]["initial"] == 0.0 and m["style_b_weight_group_a"]["final"] > 0.9
    assert m["style_b_weight_group_b"]["initial"] == 1.0 and m["style_b_weight_group_b"]["final"] < 0.1
    assert m["collisions"] == 0 and m["column_collisions"] == 0
    assert m["model"]["method"] == "anechoic"


def test_diffuse_contagion_ends_both_groups_on_one_mix():
    m = sc.run_scenario(_cfg("emotion_groups", **{"contagion.mode": "diffuse", "groups.per_group": 3}), seconds=25.0).metrics
    assert abs(m["style_gap_final"]) < 0.05  # the old behaviour: no swap


def test_folk_dance_dancers_reach_every_zone_and_resync_on_the_correct_leg():
    m = sc.run_scenario(_cfg("folk_dance", **{"dance.couples": 3}), seconds=60.0).metrics
    assert m["zone_reached"] == [3] * 6 and m["reached_resync_zone"] == 6
    assert m["separation_style_weight_max"] == 1.0 and m["separation_partner_gap_m"] > 3.0
    assert m["hurry_speed_ratio"] > 1.15 and m["collisions"] == 0
    assert m["resync_correct_leg_fraction"] == 1.0 and m["resync_time_s"]["synced"] == 6


def test_father_son_son_accelerates_and_settles_near_the_sigmoid_equilibrium():
    m = sc.run_scenario("father_son").metrics  # fig. 5.8, 40 s
    assert m["thesis_figure"] == "5.8" and m["contracting"] and m["model"]["method"] == "anechoic"
    d_star = m["equilibrium_distance_m"]
    assert d_star == pytest.approx(3.0 + np.log((0.2 / 0.45) / (1 - 0.2 / 0.45)) / 2.0)  # eq. 5.6 inverted
    lo, hi = m["son_pace_range"]
    assert lo < 0.85 and hi > 1.0  # slow while close, faster than the father once the gap opened
    assert m["son_accelerated"] and m["distance_max_m"] > d_star
    # measured (README): 2.889 m against d* = 2.888 m, settled within 0.2 m at 17.4 s
    assert abs(m["distance_final_m"] - d_star) < 0.15 and m["collisions"] == 0
    assert m["settle_time_s"] is not None and m["settle_time_s"] < 30.0


def test_folk_dance_returns_to_the_entrance_with_coupled_partners():
    cfg = _cfg("folk_dance_return", **{"dance.couples": 2, "dance.zones": [-6.0, 2.0, 12.0, 18.0, 24.0]})
    m = sc.run_scenario(cfg, seconds=150.0).metrics  # a shorter floor than the file's
    assert m["route"] == "return" and m["couple_k"] > 0 and m["couple_wait"] > 0
    assert m["corridor_certificate"]["contracting"]  # music, all-to-all group_k and the partner links together
    assert m["zone_reached"] == [4] * 4 and m["reached_resync_zone"] == 4  # every zone, then back
    assert m["turned_back"] == 4 and m["returned_to_entrance"] == 4
    assert m["collisions"] == 0 and m["resync_correct_leg_fraction"] == 1.0
    # partners waited for each other: side by side within 1 m along the track when home
    assert m["partner_gap_along_final_m"] < 1.0


def test_the_return_route_has_no_physics_mode():
    from synergait.controllers import crowd_physics as cp

    with pytest.raises(cp.PhysicsCrowdError, match=r"key 'dance.route' = 'return' has no physics mode"):
        cp.run_crowd("folk_dance_return", progress=False)
