"""Physics crowds (controllers/crowd_physics.py) and the walker's many-character extensions
(controllers/physics.py): per-character start phases, per-character steering with the live CPG's
turn styles, style blends, the physics folk dance, lock-step, emotion-group and soldier runs, unsupported kinds."""

from __future__ import annotations

import argparse
import dataclasses
import os
import re

import numpy as np
import pytest

from synergait.angles import wrap
from synergait.controllers import crowd_physics as cp
from synergait.controllers import navigation as nav
from synergait.controllers import scenarios as sc
from synergait.controllers.cpg_reference import CPGReference
from synergait.controllers.standing import STOPPING
from synergait.controllers.physics import PhysicsWalker, WalkerConfig
from synergait.controllers.reference import ClipReference
from synergait.learning import mocap
from synergait.mjcf.scene import Pose

STYLES = ("walk", "walk_forward", "turn_left0", "turn_right1")


def _cfg(name, **changes):
    return sc.load_scenario(name).changed(**changes)


def _cli(argv):
    from synergait.commands import crowd

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    crowd.register(sub)
    args = parser.parse_args(["crowd"] + argv)
    return args.func(args)


def test_start_phases_set_pose_stance_and_cpg_per_character():
    ref = CPGReference(styles=STYLES)
    p0 = np.array([0.0, 0.3, 0.6])
    w = PhysicsWalker(ref, n_characters=3, poses=[Pose(0.0, 2.0 * i, 0.88, 0.0) for i in range(3)], phase0=p0)
    np.testing.assert_array_equal(w.phase, p0)
    # walk strikes: left 0.44, right 0.94 -> stance right, right, left; step start = last strike
    assert ref.strike_phase == {"left": 0.44, "right": 0.94}
    np.testing.assert_array_equal(w.stance, [1, 1, 0])
    np.testing.assert_allclose(w.step_start, [-0.06, -0.06, 0.44], atol=1e-12)
    for c in range(3):  # each character's hinges start on its own phase of the reference
        np.testing.assert_allclose(w.data.qpos[w.idx[c].qpos], ref.sample(p0[c])[0], atol=1e-12)
    w.step()  # the gait phase follows the live CPG's: it started on each character's phase too
    np.testing.assert_allclose(w.phase, p0, atol=1e-9)
    w.step()
    np.testing.assert_allclose(w.phase, p0 + w.dt / ref.period_s, atol=0.002)
    r = w.run(3.0)
    assert not r.fell.any()
    gap = (r.phase[1:, -1] - r.phase[0, -1]) % 1.0  # phases stay apart (reset at contact keeps them)
    assert abs(gap[0] - 0.3) < 0.15 and abs(gap[1] - 0.6) < 0.15


def test_default_start_phase_is_unchanged_and_bad_phases_are_named():
    ref = ClipReference(mocap.shipped_clip("walk"))
    a = PhysicsWalker(ref, n_characters=2).run(0.3)
    b = PhysicsWalker(ref, n_characters=2, phase0=0.0).run(0.3)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    with pytest.raises(ValueError, match=r"phase0 has shape \(3,\), expected \(2,\)"):
        PhysicsWalker(ref, n_characters=2, phase0=[0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match=r"phase0 must lie in \[0, 1\)"):
        PhysicsWalker(ref, n_characters=2, phase0=[0.0, 1.5])


def test_two_characters_turn_to_their_own_headings():
    ref = CPGReference(styles=STYLES)
    w = PhysicsWalker(ref, n_characters=2, poses=[Pose(0.0, 0.0, 0.88, 0.0), Pose(0.0, 3.0, 0.88, 0.0)])
    cmd = np.radians([60.0, -60.0])
    seen = {}

    def cb(wk):
        if wk.t >= 2.0:
            wk.set_command(yaw=cmd)
        if abs(wk.t - 2.5) < 1e-9:
            seen["w"] = wk.style_weights
            seen["u"] = wk.turn_blend.copy()

    r = w.run(8.0, callback=cb)
    assert not r.fell.any()
    k = ref.styles.index
    # half a second into the turn: character 0 blends in the left turn style, character 1 the right
    top = w.config.cpg_turn_blend_max
    assert seen["u"][0] == pytest.approx(top) and seen["u"][1] == pytest.approx(-top)
    assert seen["w"][0, k("turn_left0")] == pytest.approx(top) and seen["w"][1, k("turn_right1")] == pytest.approx(top)
    assert seen["w"][0, k("walk")] == pytest.approx(1.0 - top) and seen["w"][0, k("turn_right1")] == 0.0
    np.testing.assert_allclose(np.degrees(w.yaw_cmd), [60.0, -60.0], atol=1.0)  # heading commands reached
    # walking direction over the cycle that ends 4 s after the command (the turn done): measured 45 / -48 deg
    # with the travel feedback and the lateral drift correction (session 8; 49 / -26 before)
    k = int(round(6.0 / w.dt))
    d = r.pelvis[:, k, :2] - r.pelvis[:, k - 128, :2]
    direction = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    assert direction[0] > 40.0 and direction[1] < -20.0
    # the heading rate came from the turn clips' yaw per cycle
    left, right = (abs(mocap.shipped_clip(n).cycle_yaw_delta) / mocap.shipped_clip(n).duration
                   for n in ("turn_left0", "turn_right1"))
    assert w.turn_yaw_rates == pytest.approx((left, right))


def test_parameter_morph_is_sent_only_when_weights_change():
    class Counting(CPGReference):
        calls = 0

        def set_style_weights(self, weights, chars=None):
            Counting.calls += 1
            super().set_style_weights(weights, chars)

    ref = Counting(styles=STYLES)
    w = PhysicsWalker(ref, n_characters=2, config=WalkerConfig(cpg_style_blend="parameters"))
    w.set_command(yaw=np.radians([60.0, 60.0]))  # error > turn_blend_rad for the whole run: u saturated
    w.run(0.5)
    assert Counting.calls == 1
    np.testing.assert_allclose(ref.cpg.style_weights[:, ref.styles.index("turn_left0")], w.config.cpg_turn_blend_max)


def test_hinge_blend_gives_the_other_styles_limit_cycle():
    ref = CPGReference(styles=("walk", "walk_forward"))
    w = PhysicsWalker(ref)
    w.set_straight_style([0.0, 1.0])
    q = w.step()[0]
    other = CPGReference(style="walk_forward", styles=("walk_forward",))
    shift = other.strike_phase["right"] - ref.strike_phase["right"]
    q_wf = other.sample((w.phase[0] + shift) % 1.0)[0]
    assert np.sqrt(np.mean((q - q_wf) ** 2)) < 0.03  # the CPG keeps walking its own style underneath
    assert np.sqrt(np.mean((q - ref.sample(w.phase[0])[0]) ** 2)) > 0.1
    with pytest.raises(ValueError, match="sum to 1"):
        w.set_straight_style([0.5, 0.6])


def test_arrived_walkers_walking_on_keep_their_personal_space():
    """Two arrived characters 1 m apart side by side, walking on (+x): with walk_on_avoid each is pushed away
    from the other by the personal-space term alone (no goal); without it their headings stay."""
    cfg = _cfg("folk_dance")
    pos = np.array([[0.0, 0.0], [0.0, 1.0]])
    yaw = np.zeros(2)
    turned = {}
    for on in (True, False):
        lim = cp.PhysicsLimits(personal_space_m=2.0, personal_gain=1.5, walk_on_avoid=on)
        pn = cp.PhysicsNav(cfg, pos, yaw, 0.02, lim)
        pn.active[:] = False  # arrived
        pn.update(pos, pos + [4.0, 0.0], np.ones(2), standing=np.ones(2, dtype=bool))
        turned[on] = pn.phi.copy()
    # the push: (1 - 1 m / 2 m) x 1.5 rad/s for 0.02 s, away from the neighbour (character 0 right, 1 left)
    np.testing.assert_allclose(turned[True], [-0.015, 0.015], atol=1e-12)
    np.testing.assert_array_equal(turned[False], yaw)


def test_an_arrived_walker_walking_on_turns_back_to_its_arrival_heading():
    """Pushed off the heading it arrived with (no neighbour in its personal space), a walker walking on turns
    back at walk_on_restore per radian; with 0 its heading drifts wherever the pushes left it."""
    cfg = _cfg("folk_dance")
    pos = np.array([[0.0, 0.0], [0.0, 10.0]])
    goal = pos + [0.2, 0.0]  # within the arrival radius: both arrive at the first update, heading 0
    phi = {}
    for restore in (1.5, 0.0):
        lim = cp.PhysicsLimits(personal_space_m=2.0, walk_on_restore=restore)
        pn = cp.PhysicsNav(cfg, pos, np.zeros(2), 0.02, lim)
        pn.update(pos, goal, np.ones(2), standing=np.ones(2, dtype=bool))
        assert not pn.active.any()
        pn.phi[0] = 0.5  # pushed off by a neighbour that has gone
        pn.update(pos, goal, np.ones(2), standing=np.ones(2, dtype=bool))
        phi[restore] = pn.phi[0]
    assert phi[1.5] == pytest.approx(0.5 - 1.5 * 0.5 * 0.02, abs=1e-12)
    assert phi[0.0] == 0.5


def test_navigation_on_measured_positions_matches_the_heading_rate_function():
    cfg = _cfg("folk_dance", **{"nav.avoid_weight": 1.0})  # the file's 0.3 scales the others' repellers
    rng = np.random.default_rng(3)
    pos = rng.uniform(-3.0, 3.0, (6, 2))
    yaw = rng.uniform(-1.0, 1.0, 6)
    dt = 0.02
    pn = cp.PhysicsNav(cfg, pos, yaw, dt, cp.PhysicsLimits(personal_space_m=0.0))
    goal = pos + [4.0, 0.0]
    pn.update(pos, goal, np.ones(6))  # standing still (velocity 0), nothing held up: phi += dt * rate
    mine = wrap(pn.phi - yaw) / dt
    ref = nav.heading_rate(yaw, pos, np.zeros((6, 2)), goal, p=pn.navp)
    np.testing.assert_allclose(mine, ref, atol=1e-12)


def test_small_physics_folk_dance_stays_up_and_reports():
    cfg = _cfg("folk_dance", **{"dance.couples": 2})
    tr = {}
    m = cp.run_crowd(cfg, seconds=6.0, progress=False, trace=tr)
    for key in ("all_standing", "fallen", "fell", "fall_time_s", "distance_m", "realtime_factor", "controller_share",
                "collisions", "min_separation_m", "corridor_order_parameter", "corridor_music_locking",
                "separation_style_weight_max", "physics_limits", "music_tempo_hz", "zone_reached"):
        assert key in m
    assert m["mode"] == "physics" and m["characters"] == 4 and len(m["fell"]) == 4
    assert m["all_standing"] is True and m["fallen"] == 0 and m["fall_time_s"] == [None] * 4
    assert m["duration_s"] == pytest.approx(6.0)
    assert m["distance_m"] > 3.0  # about 0.8 m/s after the start
    assert m["collisions"] == 0 and m["min_separation_m"] > 0.8  # partners start 1.4 m apart
    assert 0.0 <= m["corridor_order_parameter"] <= 1.0 and m["zone_reached"] == [0, 0, 0, 0]
    assert m["realtime_factor"] > 0.0 and m["controller_share"] > 0.0
    w = tr["walker"]  # only actuators moved them
    assert np.all(w.data.qfrc_applied == 0.0) and np.all(w.data.xfrc_applied == 0.0) and w.model.neq == 0
    assert w.config.stride_exponent == 0.0  # the dance's pace and slow-down go to the cadence alone
    assert tr["pos"].shape == (300, 4, 2) and tr["phase"].shape == (300, 4)
    # bodies collide in the scene; these partners (1.4 m) and couples (2 m) never touched
    assert m["body_contact"] is True and m["body_contacts"]["pairs_touched"] == 0
    assert m["body_contacts"]["first_contact_s"] is None and tr["touching"].shape == (300, 4)
    assert not tr["touching"].any()
    assert m["fall_causes"] == []  # nobody fell


def test_fall_causes_tell_touches_fallen_bodies_and_own_falls_apart():
    """Each fall's cause from the contacts logged before it: a standing character's touch within the window,
    only characters already down, or nothing (a touch longer ago than the window does not count)."""
    from types import SimpleNamespace

    win = cp.FALL_TOUCH_WINDOW_S
    fell = np.array([True, True, True, False, True])
    fall_time = np.array([10.0, 11.0, 20.0, np.inf, 30.0])
    log = [(9.0, np.array([[0, 3]]), np.array([[False, False]])),  # 3 (standing) touches 0 a second before its fall
           (10.5, np.array([[0, 1]]), np.array([[True, False]])),  # 1 walks into 0, already down
           (20.0 - win - 0.5, np.array([[2, 3]]), np.array([[False, False]])),  # before 2's window
           (30.2, np.array([[3, 4]]), np.array([[False, True]]))]  # 4 already down when touched
    crowd = SimpleNamespace(walker=SimpleNamespace(fell=fell, fall_time=fall_time), _touch_log=log, body_contact=True)
    causes = cp.PhysicsCrowd._fall_causes(crowd)
    assert [f["character"] for f in causes] == [0, 1, 2, 4]  # by fall time
    assert [f["cause"] for f in causes] == ["touch", "fallen_body", "no_touch", "no_touch"]
    assert causes[0]["touched_by"] == [3] and causes[1]["fallen_bodies"] == [0] and causes[1]["touched_by"] == []
    crowd.body_contact = False  # nothing was checked: no cause claimed
    assert all(f["cause"] is None for f in cp.PhysicsCrowd._fall_causes(crowd))


def test_small_physics_lockstep_is_certified_and_stays_up():
    cfg = _cfg("lockstep", **{"crowd.followers": 2, "crowd.per_row": 2, "coupling.baseline": False})
    m = cp.run_crowd(cfg, seconds=8.0, progress=False)
    assert m["characters"] == 3 and m["all_standing"] is True
    assert m["certificate"]["contracting"] is True  # the file's graph
    assert m["physics_coupling"]["osc1_scale"] == cp.PhysicsLimits().coupling_scale
    # the followers' gait phases lock to the leader's (frequency coupling on the physics gait)
    assert m["order_parameter_initial"] < 0.7 and m["order_parameter_final"] > 0.9
    assert m["collisions"] == 0 and "order_parameter_final_uncoupled" not in m


def test_unsupported_kind_is_named(capsys):
    with pytest.raises(cp.PhysicsCrowdError, match=r"kind 'pca_vs_sources' has no physics mode; physics mode runs "
                                                   r"the kinds folk_dance, lockstep, emotion_groups, soldiers"):
        cp.run_crowd("pca_vs_sources", progress=False)
    assert _cli(["pca_vs_sources", "--physics"]) == 2
    err = capsys.readouterr().err
    assert "kind 'pca_vs_sources' has no physics mode" in err and "4-source synergy model drives every physics body" in err


def test_small_physics_emotion_groups_stay_up_and_spread_styles():
    # 10 m apart: with contacts between the bodies, 6 m (meeting 1 s after hold_s) bumped one walker over
    cfg = _cfg("emotion_groups", **{"groups.per_group": 2, "groups.per_row": 2, "groups.gap": 10.0})
    tr = {}
    m = cp.run_crowd(cfg, seconds=6.0, progress=False, trace=tr)
    for key in ("all_standing", "fallen", "realtime_factor", "controller_share", "collisions", "min_separation_m",
                "column_collisions", "min_column_clearance_m", "arrived", "arrival_rate", "style_b_weight_group_a",
                "style_b_weight_group_b", "style_gap_final", "mean_arrival_time_s", "physics_styles"):
        assert key in m
    assert m["characters"] == 4 and m["all_standing"] is True and m["fallen"] == 0
    assert m["duration_s"] == pytest.approx(6.0)
    assert m["physics_styles"]["styles"] == ["walk", "walk_forward"] and m["physics_styles"]["start"] == "walk"
    assert m["model"]["method"] == "anechoic"
    # the groups met (10 m apart, about 1 m/s each): contagion moved both groups' style weights
    assert m["style_b_weight_group_a"]["initial"] == 0.0 and m["style_b_weight_group_a"]["final"] > 0.05
    assert m["style_b_weight_group_b"]["initial"] == 1.0 and m["style_b_weight_group_b"]["final"] < 0.95
    # group b walks walk_forward from hold_s on (ramped in from walk): the walker's straight style weights
    w = tr["walker"]
    k = w.ref.styles.index("walk_forward")
    np.testing.assert_allclose(w.straight_style_weights[:, k], tr["styles_sent"][-1][:, k], atol=1e-12)
    assert tr["styles_sent"][0][:, k].max() == 0.0  # everyone starts in walk
    np.testing.assert_allclose(tr["styles_sent"][-1][:, k], np.round(tr["eta"][-1] / 0.02) * 0.02, atol=1e-9)
    assert np.all(w.data.qfrc_applied == 0.0) and np.all(w.data.xfrc_applied == 0.0)
    # emotion groups slow by stride and cadence (the walker's stride on), never below the kind's floors
    lim = cp.PhysicsLimits()
    assert "emotion_groups" in lim.stride_kinds and w.config.stride_exponent > 0.0
    floors = dict(lim.stride_cadence_min_styles)
    W = w.straight_style_weights
    assert np.all(tr["cadence"][-1] >= W @ np.array([floors.get(s, lim.stride_cadence_min) for s in w.ref.styles])
                  - 1e-12)


def test_small_physics_soldiers_couple_distance_to_speed_and_stay_up():
    cfg = _cfg("soldiers", **{"rank.soldiers": 3})
    tr = {}
    m = cp.run_crowd(cfg, seconds=8.0, progress=False, trace=tr)
    for key in ("all_standing", "fallen", "realtime_factor", "collisions", "min_separation_m", "arrived",
                "along_error_initial_m", "along_error_final_m", "lateral_error_initial_m", "lateral_error_final_m",
                "formed_up_time_s", "order_parameter_final", "physics_coupling", "physics_styles"):
        assert key in m
    assert m["characters"] == 3 and m["all_standing"] is True and m["collisions"] == 0
    A, C = tr["along"], tr["cadence"]  # (T, 3): guide (index 1) ahead [m], cadence sent
    after = tr["t"] >= cp.PhysicsLimits().hold_s + 2.0
    # a follower behind the guide (along > 0.3 m) steps faster than the guide, one ahead slower
    behind, ahead = (A > 0.3) & after[:, None], (A < -0.3) & after[:, None]
    assert behind.any() or ahead.any()
    assert np.all(C[behind] > 1.0) and np.all(C[ahead] < 1.0)
    # the guide is not coupled: never faster than its pace (slower only behind someone, the navigation's slow-down)
    assert C[:, 1].max() <= 1.0 + 1e-12 and np.all(tr["step"][:, 1] == 1.0)
    lim = cp.PhysicsLimits()
    assert C.min() >= lim.cadence_min - 1e-12 and C.max() <= lim.cadence_max + 1e-12
    # no along-track error bound here: on the canonical model (learn d2d8633) the slot +1.2 m soldier walks
    # off to the right in this 8 s run (1.0 -> 4.0 m); the 30 s rank of the file closes to 0.15 m


def test_viewer_without_display_is_refused_before_running(capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    from synergait import cli

    assert cli.main(["crowd", "lockstep", "--physics", "--viewer", "--seconds", "1"]) == 2  # RenderError -> 2
    assert "--viewer needs a display" in capsys.readouterr().err
    assert not os.environ.get("DISPLAY")


def test_two_walkers_walking_into_each_other_touch_and_do_not_interpenetrate():
    """Head-on, 1.6 m apart, no navigation: the bodies meet through MuJoCo contacts (reported between the
    two characters, never within one), the contacts' penetration stays small and the pelvises apart."""
    from synergait.mjcf import scene

    ref = CPGReference(styles=("walk",))
    w = PhysicsWalker(ref, n_characters=2, poses=[Pose(0.0, 0.0, 0.88, 0.0), Pose(1.6, 0.05, 0.88, np.pi)])
    owner = scene.character_of_geom(w.model, w.prefixes)
    seen = {"pairs": 0, "dist": [], "self": 0, "gap": []}

    def cb(wk):
        pairs, dist = scene.character_contacts(wk.model, wk.data, owner)
        seen["pairs"] += len(pairs)
        seen["dist"].extend(dist.tolist())
        g = owner[wk.data.contact.geom[:wk.data.ncon]]
        seen["self"] += int(np.sum((g[:, 0] == g[:, 1]) & (g[:, 0] >= 0)))
        p = wk.pelvis_pos()
        seen["gap"].append(float(p[1, 0] - p[0, 0]))  # along x: c1 ahead of c0 until they pass through

    r = w.run(2.5, callback=cb)
    assert seen["pairs"] > 0  # they touched
    assert seen["self"] == 0
    assert min(seen["dist"]) > -0.05  # penetration of any contact < 5 cm (measured 4.1 cm with the shipped gains)
    # the pelvises stay apart along the line of approach: no passing through (measured 0.146 m with the shipped
    # gains as the bodies fall onto each other; without contacts the gap goes negative, test below)
    assert min(seen["gap"]) > 0.1
    # (the head-on bump fells both with the shipped gains, at about 2 s: open in issue 12)
    assert np.all(w.data.xfrc_applied == 0.0) and np.all(w.data.qfrc_applied == 0.0)


def test_without_contact_the_same_walkers_pass_through_each_other():
    """The check above can fail: with the characters' contacts switched off they pass through."""
    from synergait.mjcf import scene

    ref = CPGReference(styles=("walk",))
    w = PhysicsWalker(ref, n_characters=2, poses=[Pose(0.0, 0.0, 0.88, 0.0), Pose(1.6, 0.05, 0.88, np.pi)])
    scene.set_character_contact(w.model, w.prefixes, False)
    gap = []
    w.run(2.5, callback=lambda wk: gap.append(float(wk.pelvis_pos()[1, 0] - wk.pelvis_pos()[0, 0])))
    assert min(gap) < -1.0  # walked through each other and on


def test_a_walker_walking_into_a_column_is_stopped_by_it_and_passes_a_column_switched_off():
    """A column in the scene (mjcf.scene) is a body: the walker's geoms touch it and its pelvis stays
    in front of it; switched off (seen, not felt) the same walker walks through."""
    from synergait.mjcf import scene

    ref = CPGReference(styles=("walk",))
    out = {}
    for contact in (True, False):
        w = PhysicsWalker(ref, n_characters=1, poses=[Pose(0.0, 0.0, 0.88, 0.0)], columns=[(1.3, 0.0, 0.3)])
        scene.set_column_contact(w.model, contact)
        owner = scene.character_of_geom(w.model, w.prefixes)
        cols = scene.column_geoms(w.model)
        seen = {"touch": 0, "x": []}

        def cb(wk):
            seen["touch"] += len(scene.column_contacts(wk.data, owner, cols))
            seen["x"].append(float(wk.pelvis_pos()[0, 0]))

        w.run(3.0, callback=cb)
        out[contact] = seen
        assert np.all(w.data.xfrc_applied == 0.0) and np.all(w.data.qfrc_applied == 0.0)
    # the pelvis stays in front of the column's surface (measured 0.93 m, first touch at 0.57 s)
    assert out[True]["touch"] > 0 and max(out[True]["x"]) < 1.3 - 0.3
    assert out[False]["touch"] == 0 and max(out[False]["x"]) > 1.6  # through it and on


def test_physics_crowd_scene_shows_the_scenario_columns_and_collides_with_them_when_asked():
    from dataclasses import replace

    from synergait.mjcf import scene

    cfg = _cfg("emotion_groups")
    start = np.array([[0.0, 0.0], [6.0, 0.0]])
    for bodies in (False, True):
        lim = replace(cp.PhysicsLimits(), column_bodies=bodies)
        crowd = cp.PhysicsCrowd(cfg, start, np.array([0.0, np.pi]), np.zeros(2), ["walk"], lim,
                                columns=np.array(cfg.columns.positions), column_radius=cfg.columns.radius)
        m = crowd.walker.model
        g = scene.column_geoms(m)
        assert len(g) == len(cfg.columns.positions)
        np.testing.assert_allclose(m.geom_pos[g, :2], cfg.columns.positions)
        np.testing.assert_allclose(m.geom_size[g, 0], cfg.columns.radius)
        assert np.all(m.geom_contype[g] == int(bodies)) and np.all(m.geom_conaffinity[g] == int(bodies))
        report = crowd._contact_report()
        assert report["column_bodies"] is bodies and report["characters_touching_columns"] == 0
        # emotion groups keep the walker's lateral drift PI (PhysicsLimits.lateral_drift_kinds), not its travel PI
        assert crowd.walker.config.lat_drift_kp > 0.0 and crowd.walker.config.travel_kp == 0.0


def test_the_lateral_drift_loop_takes_the_crowd_walkers_crab_away_and_is_kept_where_the_limits_say():
    """A lone crowd walker (the crowd's outer loops off) walks far off its heading with its pelvis turned
    little (a crab); with the walker's lateral drift PI kept it walks close to its heading."""
    import math

    crab = cp.calibrate("walk", stance_ankle_roll_free=0.0).drift_rad
    kept = cp.calibrate("walk", stance_ankle_roll_free=0.0, lateral_drift_loop=True).drift_rad
    assert abs(math.degrees(crab)) > 20.0  # measured 38 deg
    assert abs(math.degrees(kept)) < 5.0  # measured 0.3 deg
    lim = cp.PhysicsLimits()
    assert cp.crowd_loops(True)["travel_kp"] == 0.0 and "lat_drift_kp" not in cp.crowd_loops(True)
    assert cp.crowd_loops(False)["lat_drift_kp"] == 0.0
    for kind, keeps in (("emotion_groups", True), ("folk_dance", True), ("lockstep", False)):
        assert (kind in lim.lateral_drift_kinds) is keeps


def _pair_crowd(gap, stop, hold_s=0.0):
    """Two physics characters head-on ``gap`` m apart (emotion groups' navigation settings)."""
    from dataclasses import replace

    cfg = _cfg("emotion_groups")
    lim = replace(cp.PhysicsLimits(), stop=stop, hold_s=hold_s, stop_after_s=0.0)
    start = np.array([[0.0, 0.0], [gap, 0.0]])
    return cp.PhysicsCrowd(cfg, start, np.array([0.0, np.pi]), np.zeros(2), ["walk"], lim), start


def test_speed_factor_reaches_the_speed_command_down_to_zero_when_the_walker_can_stand():
    crowd, start = _pair_crowd(0.9, "on")  # surface gap 0.9 m: inside slow_radius 1.8, near stop_radius 0.8
    assert crowd.stops and crowd.can_stop
    goal = start[::-1] + [[5.0, 0.0], [-5.0, 0.0]]
    crowd.step(goal)
    nv = crowd.cfg.nav
    s = np.clip((0.9 - nv.stop_radius) / (nv.slow_radius - nv.stop_radius), 0.0, 1.0)
    np.testing.assert_allclose(crowd.slow, [s, s])  # the navigation's factor, as the kinematic one
    assert s < crowd.limits.stop_below and np.all(crowd.stopped)
    # both stop and wait: the speed-0 command puts the walkers into their stopping mode (speed_cmd keeps the
    # last walking speed for the restart)
    assert np.all(crowd.walker.mode == STOPPING)
    far, start = _pair_crowd(1.6, "on")  # s = 0.8: walk on, slower by s (the pace's cadence unchanged)
    far.step(start[::-1] + [[5.0, 0.0], [-5.0, 0.0]])
    assert not far.stopped.any()
    np.testing.assert_allclose(far.speed_f, (1.6 - nv.stop_radius) / (nv.slow_radius - nv.stop_radius))
    # walking never slower than the cadence floor's speed (the head-on groups' stride floor, per style)
    floor = far.v_ref * (far.walker.straight_style_weights @ far.style_cadence_min) ** 2
    assert far.cadence_tau_s == far.limits.emotion_cadence_tau_s  # the head-on groups' faster low pass
    a = far.nav.dt / far.cadence_tau_s  # the walking factor is low-passed like the cadence
    np.testing.assert_allclose(far.walker.speed_cmd, np.maximum(far.v_ref * far.cadence ** 2 * (1 - a + a * far.speed_f),
                                                               floor))
    for _ in range(200):  # 4 s of commands (no physics step): the walking speed settles at the factor's speed
        far.step(start[::-1] + [[5.0, 0.0], [-5.0, 0.0]])
    settled = np.maximum(far.v_ref * far.cadence ** 2 * far.speed_f, floor)
    assert np.all(settled > floor)  # 0.8 v_ref: above the stride floor's 0.59 v_ref
    np.testing.assert_allclose(far.walker.speed_cmd, settled, rtol=0.01)
    assert not far.stopped.any()
    # arrived: speed 0 (stands)
    far.nav.active[:] = False
    far.step(start[::-1])
    assert np.all(far.walker.mode == STOPPING)


def test_without_a_standing_walker_the_speed_command_keeps_the_cadence_floor():
    crowd, start = _pair_crowd(0.9, "auto")
    assert crowd.stops == cp.walker_can_stand(crowd.walker)
    off, _ = _pair_crowd(0.9, "off")
    assert not off.stops and not off.can_stop
    off.step(start[::-1] + [[5.0, 0.0], [-5.0, 0.0]])
    floor = off.v_ref * off.limits.cadence_min ** 2
    assert np.all(off.walker.speed_cmd >= floor - 1e-12) and not off.stopped.any()
    with pytest.raises(cp.PhysicsLimitsError, match="PhysicsLimits.stop = 'sometimes': expected one of auto, on, off"):
        _pair_crowd(0.9, "sometimes")


def test_crowd_json_says_the_bodies_collide(capsys):
    import json

    assert _cli(["folk_dance", "--physics", "--json", "--seconds", "0.5"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["body_contact"] is True and m["characters"] == 16
    assert set(m["body_contacts"]) >= {"pairs_touched", "contact_time_s", "max_penetration_m", "first_contact_s"}
    assert m["stops"]["speed_zero"] is cp.walker_can_stand(PhysicsWalker(CPGReference(styles=("walk",))))


def test_crowd_column_bodies_reach_the_physics_scene_and_need_physics(capsys):
    import json

    from synergait.commands import crowd
    from synergait.errors import UsageError

    assert _cli(["emotion_groups", "--physics", "--column-bodies", "--json", "--seconds", "0.5"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["physics_limits"]["column_bodies"] is True and m["body_contacts"]["column_bodies"] is True
    assert m["body_contacts"]["characters_touching_columns"] == 0  # nobody near a column in 0.5 s
    parser = argparse.ArgumentParser()
    crowd.register(parser.add_subparsers())
    with pytest.raises(UsageError, match="--column-bodies needs --physics"):
        crowd.check_args(parser.parse_args(["crowd", "emotion_groups", "--column-bodies"]))


def test_crowd_seeds_passes_the_stop_limit(capsys, tmp_path):
    import json

    from synergait import cli

    out = tmp_path / "runs.jsonl"
    assert cli.main(["bench", "crowd_seeds", "--scenario", "emotion_groups", "--seeds", "0", "--seconds", "0.5",
                     "--workers", "0", "--stop", "on", "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["stop"] == "on"
    rows = [json.loads(line) for line in out.read_text().splitlines() if line.strip()]
    m = [row["metrics"] for row in rows if "metrics" in row][0]
    assert m["physics_limits"]["stop"] == "on" and m["stops"]["speed_zero"] is True


@pytest.mark.parametrize("field, value, why", [("walk_on_restore", -1.0, "must not be negative"),
                                               ("personal_gain", float("nan"), "must be finite"),
                                               ("stance_ankle_roll_free", 1.5, "expected a number in [0, 1]")])
def test_physics_limits_refuse_bad_values_by_name(field, value, why):
    assert cp.NON_NEGATIVE_LIMITS <= {f.name for f in dataclasses.fields(cp.PhysicsLimits)}
    with pytest.raises(cp.PhysicsLimitsError, match=f"PhysicsLimits.{field} = .*{re.escape(why)}"):
        cp.PhysicsLimits(**{field: value})


def test_replay_alone_walks_an_untouched_character_as_in_the_crowd():
    """A crowd character's recorded commands (heading, speed, straight styles) walk a lone walker of the crowd's
    configuration along the same pelvis path while nobody touches it: MuJoCo steps the characters independently,
    so a lone replay tells a walker's own fall from the crowd's doing. Scenarios that drive the CPG (music) are
    refused, as are characters the crowd does not have."""
    cfg = _cfg("emotion_groups", **{"groups.per_group": 2, "groups.per_row": 2})
    tr = {}
    cp.run_crowd(cfg, seconds=5.0, progress=False, trace=tr)
    turned = np.ptp(tr["yaw_sent"][:, 1])  # the navigation steered it after the 2 s hold
    r = cp.replay_alone(tr["crowd"], 1)
    assert r["character"] == 1 and r["seconds"] == pytest.approx(5.0)
    assert r["crowd_fall_s"] is None and r["alone_fall_s"] is None and r["first_touch_s"] is None
    assert r["path_deviation_m"] < 1e-6 and turned > 0.05  # measured 3e-14 m, 0.22 rad
    with pytest.raises(cp.PhysicsCrowdError, match="characters 0..3"):
        cp.replay_alone(tr["crowd"], 4)
    dance = {}
    cp.run_crowd(_cfg("folk_dance", **{"dance.couples": 1}), seconds=0.2, progress=False, trace=dance)
    with pytest.raises(cp.PhysicsCrowdError, match="drives the CPG"):
        cp.replay_alone(dance["crowd"], 0)


def test_crowd_replay_alone_from_the_cli(capsys):
    """``crowd --physics --replay-alone K`` adds the replay to the metrics; a character the scenario lacks is
    refused before the run (exit 2), a scenario it cannot replay keeps the run's metrics with the reason, and
    without --physics the option is refused."""
    import json

    from synergait.commands import crowd
    from synergait.errors import UsageError

    assert _cli(["emotion_groups", "--physics", "--json", "--seconds", "3", "--replay-alone", "4"]) == 0
    m = json.loads(capsys.readouterr().out)
    r = m["replay_alone"]
    assert r["character"] == 4 and r["alone_fall_s"] is None and r["path_deviation_m"] < 1e-6
    assert _cli(["emotion_groups", "--physics", "--seconds", "0.5", "--replay-alone", "12"]) == 2
    assert "it has characters 0..11" in capsys.readouterr().err
    assert _cli(["folk_dance", "--physics", "--json", "--seconds", "0.2", "--replay-alone", "0"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert "drives the CPG" in m["replay_alone"]["error"] and m["fallen"] == 0 and "corridor_order_parameter" in m
    parser = argparse.ArgumentParser()
    crowd.register(parser.add_subparsers())
    with pytest.raises(UsageError, match="--replay-alone needs --physics"):
        crowd.check_args(parser.parse_args(["crowd", "emotion_groups", "--replay-alone", "1"]))
    with pytest.raises(UsageError, match="--list takes no scenario or run options"):
        crowd.check_args(parser.parse_args(["crowd", "--list", "--replay-alone", "1"]))


def test_limits_from_text_reads_each_field_by_its_kind():
    """``--limit NAME=VALUE`` text becomes the field's kind; what a limit refuses is named with the option."""
    lim = cp.limits_from_text({"heading_limit": "0.6", "nav_every": "3", "body_contact": "off", "stop": "on",
                               "stance_ankle_roll_free": "none", "stride_kinds": "emotion_groups, soldiers",
                               "cadence_min_styles": "walk_forward:0.95,walk:0.9"})
    assert lim.heading_limit == 0.6 and lim.nav_every == 3 and lim.body_contact is False and lim.stop == "on"
    assert lim.stance_ankle_roll_free is None and lim.stride_kinds == ("emotion_groups", "soldiers")
    assert lim.cadence_min_styles == (("walk_forward", 0.95), ("walk", 0.9))
    assert cp.limits_from_text({}) == cp.PhysicsLimits()
    base = cp.PhysicsLimits(column_bodies=True)
    assert cp.limits_from_text({"hold_s": "1"}, base).column_bodies is True  # on top of the base given
    for values, why in [({"hold_ss": "1"}, "--limit hold_ss: not a physics limit (did you mean 'hold_s'?)"),
                        ({"hold_s": "x"}, "--limit hold_s=x: expected a finite number"),
                        ({"hold_s": "nan"}, "--limit hold_s=nan: expected a finite number"),
                        ({"stance_ankle_roll_free": "inf"}, "expected a finite number or none"),
                        ({"hold_s": "-1"}, "--limit: PhysicsLimits.hold_s = -1.0: must not be negative"),
                        ({"nav_every": "0"}, "PhysicsLimits.nav_every = 0: expected a whole number >= 1"),
                        ({"nav_every": "1.5"}, "--limit nav_every=1.5: expected a whole number"),
                        ({"body_contact": "maybe"}, "--limit body_contact=maybe: expected true or false"),
                        ({"stop": "sometimes"}, "PhysicsLimits.stop = 'sometimes': expected one of auto, on, off"),
                        ({"cadence_min_styles": "walk=0.9"}, "expected STYLE:NUMBER items"),
                        ({"stride_kinds": "emotion_group"}, "PhysicsLimits.stride_kinds: unknown scenario kind(s) "
                                                            "'emotion_group'"),
                        ({"stance_ankle_roll_free": "2"}, "expected a number in \\[0, 1\\]")]:
        with pytest.raises(cp.PhysicsLimitsError, match=re.escape(why) if "\\[" not in why else why):
            cp.limits_from_text(values)


def test_crowd_limit_option_sets_physics_limits_and_refuses_bad_ones(capsys, tmp_path):
    """``crowd --physics --limit ...`` runs with the limits set (body contact off reaches the scene) and reports
    them; a bad name or value, a name given twice, a field with its own option, or no --physics: exit 2 before
    any run. ``bench crowd_seeds --limit`` reports the fields it set and keeps them in each task's parameters."""
    import json

    from synergait import cli
    from synergait.commands import crowd
    from synergait.errors import UsageError

    assert _cli(["soldiers", "--physics", "--json", "--seconds", "0.5", "--limit", "body_contact=off",
                 "heading_limit=0.7"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["body_contact"] is False and m["physics_limits"]["heading_limit"] == 0.7
    parser = argparse.ArgumentParser()
    crowd.register(parser.add_subparsers())
    for argv, why in [(["--limit", "hold_s=1"], "--limit needs --physics"),
                      (["--physics", "--limit", "hold_ss=1"], "not a physics limit"),
                      (["--physics", "--limit", "hold_s=1", "hold_s=2"], "--limit names hold_s more than once"),
                      (["--physics", "--limit", "column_bodies=on"], "--limit column_bodies: use --column-bodies")]:
        with pytest.raises(UsageError, match=re.escape(why)):
            crowd.check_args(parser.parse_args(["crowd", "soldiers"] + argv))
    with pytest.raises(SystemExit):  # argparse: not NAME=VALUE
        parser.parse_args(["crowd", "soldiers", "--physics", "--limit", "hold_s"])
    assert cli.main(["bench", "crowd_seeds", "--scenario", "soldiers", "--seeds", "0", "--seconds", "0.5",
                     "--workers", "0", "--limit", "stop=on"]) == 2
    assert "--limit stop: use --stop" in capsys.readouterr().err
    assert cli.main(["bench", "crowd_seeds", "--scenario", "soldiers", "--seeds", "0", "--seconds", "0.5",
                     "--workers", "0", "--limit", "heading_limit=0.7", "nav_every=3", "--json", "--no-progress",
                     "--out", str(tmp_path / "runs.jsonl")]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["limits"] == {"heading_limit": 0.7, "nav_every": 3}
    row = [json.loads(line) for line in (tmp_path / "runs.jsonl").read_text().splitlines() if '"metrics"' in line][0]
    assert row["params"]["limits"] == {"heading_limit": "0.7", "nav_every": "3"}
    assert row["metrics"]["physics_limits"]["heading_limit"] == 0.7 and row["metrics"]["physics_limits"]["nav_every"] == 3
    # the same seed compared with the run above: its figures, totals and the run's own figures agree
    (tmp_path / "earlier.json").write_text(json.dumps(r))
    assert cli.main(["bench", "crowd_seeds", "--scenario", "soldiers", "--seeds", "0", "--seconds", "0.5",
                     "--workers", "0", "--json", "--no-progress", "--compare-to", str(tmp_path / "earlier.json")]) == 0
    r2 = json.loads(capsys.readouterr().out)
    c = r2["comparison"]
    assert c["seeds"] == [0] and c["limits"] == {"heading_limit": 0.7, "nav_every": 3}
    assert r2["fallen_total"] == r2["per_seed"]["0"]["fallen"] and r2["collisions_total"] == r2["per_seed"]["0"]["collisions"]
    for k in ("fallen", "collisions"):
        assert c[k]["this"] == r2["per_seed"]["0"][k] and c[k]["earlier"] == r["per_seed"]["0"][k]
        assert c[k]["fewer_seeds"] + c[k]["more_seeds"] == int(c[k]["this"] != c[k]["earlier"])


def _seeds_result(fallen, collisions, scenario="emotion_groups", seconds=50.0):
    return {"scenario": scenario, "seconds": seconds, "limits": {}, "stop": "auto", "column_bodies": False,
            "per_seed": {str(s): {"fallen": f, "collisions": c, "column_collisions": None}
                         for s, (f, c) in enumerate(zip(fallen, collisions))}}


def test_crowd_seeds_comparison_counts_seeds_and_tests_the_differences():
    """``compare``: totals over the shared seeds, seeds with fewer / more, a Wilcoxon p-value that is small only for a
    consistent difference (10 seeds, each one fall fewer: exact two-sided p = 2 / 2^10) and 1 when every seed ties;
    a figure one side lacks (no columns) is left out."""
    from synergait.benchmarks.crowd_seeds import compare

    base = _seeds_result([2] * 10, [5] * 10)
    better = _seeds_result([1] * 10, [5, 4, 6, 5, 5, 4, 6, 5, 5, 5])
    c = compare(better, base, "base.json")
    assert c["seeds"] == list(range(10)) and "column_collisions" not in c
    assert c["fallen"] == {"this": 10, "earlier": 20, "fewer_seeds": 10, "more_seeds": 0,
                           "p_value": pytest.approx(2 / 2 ** 10)}
    assert c["collisions"]["this"] == c["collisions"]["earlier"] == 50
    assert (c["collisions"]["fewer_seeds"], c["collisions"]["more_seeds"]) == (2, 2) and c["collisions"]["p_value"] > 0.5
    assert compare(base, base, "base.json")["fallen"]["p_value"] == 1.0
    mixed = _seeds_result([0, 4, 1, 3, 2, 2, 0, 4, 2, 2], [5] * 10)  # the same total, both ways
    assert compare(mixed, base, "base.json")["fallen"]["p_value"] > 0.5
    partial = _seeds_result([1, 1], [5, 5])  # seeds 0 and 1 only
    assert compare(partial, base, "base.json")["seeds"] == [0, 1]


def test_crowd_seeds_compare_to_refuses_a_result_that_does_not_fit(tmp_path):
    """--compare-to: a file that is not JSON, not a crowd_seeds result, of another scenario or duration, without a
    shared seed, or with a figure that is not a count is refused before any run, naming the file and what is wrong."""
    import json

    from synergait import cli
    from synergait.errors import UsageError
    from synergait.benchmarks import crowd_seeds

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    crowd_seeds.add_arguments(sub.add_parser("crowd_seeds"))
    cases = [("not json", "not JSON"), (json.dumps([1, 2]), "no per_seed figures"),
             (json.dumps({**_seeds_result([0], [0]), "per_seed": {}}), "no per_seed figures"),
             (json.dumps(_seeds_result([0], [0], scenario="folk_dance")), "scenario 'folk_dance', this run 'emotion_groups'"),
             (json.dumps(_seeds_result([0], [0], seconds=10.0)), "ran 10.0 s, this run 50 s (--seconds)"),
             (json.dumps({**_seeds_result([0], [0]), "per_seed": {"7": {"fallen": 0}}}), "seeds 7, none of this run's"),
             (json.dumps(_seeds_result([-1], [0])), "seed 0: fallen = -1, expected a count")]
    for k, (text, why) in enumerate(cases):
        f = tmp_path / f"earlier{k}.json"
        f.write_text(text)
        args = parser.parse_args(["crowd_seeds", "--scenario", "emotion_groups", "--seeds", "0", "--seconds", "50",
                                  "--compare-to", str(f)])
        with pytest.raises(UsageError, match=re.escape(f"--compare-to {f}: {why}")):
            crowd_seeds.check_args(args)
    assert cli.main(["bench", "crowd_seeds", "--scenario", "emotion_groups", "--seeds", "0", "--seconds", "50",
                     "--compare-to", str(tmp_path / "earlier0.json")]) == 2


def test_crowd_seeds_keeps_its_figures_when_the_earlier_result_goes_bad_during_the_runs(tmp_path):
    """--compare-to is checked before the runs; a file that no longer fits once they are done is reported under
    ``comparison`` (its error), and the runs' own figures are all there."""
    import json

    from synergait.benchmarks import crowd_seeds

    f = tmp_path / "earlier.json"
    f.write_text(json.dumps(_seeds_result([0], [0], scenario="soldiers", seconds=0.5)))
    parser = argparse.ArgumentParser()
    crowd_seeds.add_arguments(parser.add_subparsers().add_parser("crowd_seeds"))
    args = parser.parse_args(["crowd_seeds", "--scenario", "soldiers", "--seeds", "0", "--seconds", "0.5",
                              "--workers", "0", "--no-progress", "--compare-to", str(f)])
    crowd_seeds.check_args(args)
    f.write_text("{")  # overwritten while the bench ran
    r = crowd_seeds.run(args)
    assert r["comparison"]["file"] == str(f) and "not JSON" in r["comparison"]["error"]
    assert r["per_seed"]["0"]["fallen"] == r["fallen_total"] and r["collisions_total"] is not None
    assert "no comparison: --compare-to" in crowd_seeds.format_text(r)
