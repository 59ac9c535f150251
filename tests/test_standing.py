"""Standing balance, gait termination and initiation of the physics walker (controllers/standing.py).

The stop test runs the scenario of ``synergait bench stop`` (walk 10 s, speed 0, stand 10 s, walk 10 s;
about 5 s of wall time) and asserts the issue's bounds.
"""

import dataclasses
import json

import numpy as np
import pytest

from synergait import cli, render
from synergait.angles import wrap

from synergait.controllers.standing import stop_and_restart
from synergait.controllers.cpg_reference import make_reference
from synergait.controllers.errors import ControllerError
from synergait.controllers.physics import OUTER_LOOPS_OFF, PhysicsWalker, WalkerConfig
from synergait.controllers.standing import STANDING, STARTING, STOPPING, WALKING, StandingGains, support_knees


@pytest.fixture(scope="module")
def ref():
    return make_reference("cpg", "walk")


def _touch(w):
    return [w.data.sensordata[w._touch_adr[0][s]] > w.config.contact_force_N for s in ("left", "right")]


def test_quiet_stance_holds_still(ref):
    w = PhysicsWalker(ref, start="standing")
    assert w.mode[0] == STANDING
    p0 = w.pelvis_pos()[0].copy()
    r = w.run(3.0)
    assert not r.fell[0]
    assert all(_touch(w))  # both feet down
    travel = np.linalg.norm(np.diff(r.pelvis[0, :, :2], axis=0), axis=1).sum()
    assert travel < 0.05, travel  # horizontal pelvis path over 3 s [m]
    assert np.linalg.norm(r.pelvis[0, -1, :2] - r.pelvis[0, -101, :2]) < 0.005  # at rest in the last second
    assert abs(r.pelvis[0, -1, 2] - p0[2]) < 0.03


def test_small_push_absorbed_in_place(ref):
    w = PhysicsWalker(ref, start="standing")
    pel = w.idx[0].body["pelvis"]
    w.run(1.0)
    start = w.pelvis_pos()[0, :2].copy()

    def push(wk):  # 10 N s forward over 0.2 s (the benchmark-style disturbance, not a controller force)
        wk.data.xfrc_applied[pel, :3] = (50.0, 0.0, 0.0) if wk.t < 1.2 else 0.0

    r = w.run(2.5, callback=push)
    assert not r.fell[0]
    assert all(_touch(w))
    assert w.mode[0] == STANDING
    assert np.linalg.norm(w.pelvis_pos()[0, :2] - start) < 0.06  # back over its feet, no step


def test_start_from_standing_walks(ref):
    w = PhysicsWalker(ref, start="standing")
    p0 = w.pelvis_pos()[0, :2].copy()
    w.set_command(speed=ref.speed_mps)
    assert w.mode[0] == STANDING  # the weight shift begins at the next tick
    w.step()
    assert w.mode[0] == STARTING
    r = w.run(4.0)
    assert not r.fell[0]
    assert w.mode[0] == WALKING
    assert np.linalg.norm(w.pelvis_pos()[0, :2] - p0) > 1.0  # [m] in 4 s


def test_speed_commands_switch_modes_per_character(ref):
    w = PhysicsWalker(ref, n_characters=2, poses=[(0.0, 0.0, 0.88, 0.0), (0.0, 2.0, 0.88, 0.0)])
    v0 = w.speed_cmd.copy()
    w.set_command(speed=np.array([0.0, 0.8]))
    assert list(w.mode) == [STOPPING, WALKING]
    assert w.speed_cmd[0] == v0[0]  # the stopping character finishes its step at the speed it walked
    assert w.speed_target[1] == 0.8  # the walking one ramps to it (WalkerConfig.speed_ramp_mps2)
    assert w.speed_cmd[1] == v0[1]
    w.set_command(speed=0.9)
    assert list(w.mode) == [WALKING, WALKING]
    with pytest.raises(ControllerError, match="start='sitting'"):
        PhysicsWalker(ref, start="sitting")


def test_walking_unchanged_without_a_stop(ref):
    """The mode hook costs the walking tick nothing: a walk with a (non-stopping) speed command is the
    same rollout as one without it."""
    cfg = WalkerConfig(**OUTER_LOOPS_OFF)  # the speed loop acts on commanded speeds by design
    a = PhysicsWalker(ref, config=cfg).run(1.5)
    w = PhysicsWalker(ref, config=cfg)
    w.set_command(speed=ref.speed_mps)
    b = w.run(1.5)
    assert np.array_equal(a.pelvis, b.pelvis)


def test_support_knees_lower_the_hips_for_a_staggered_stance():
    g = StandingGains()
    hips = np.array([[[0.0, 0.1, 0.9], [0.0, -0.1, 0.9]]])
    side_by_side = np.array([[[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]]])
    staggered = np.array([[[0.4, 0.1, 0.0], [-0.1, -0.1, 0.0]]])
    k0 = support_knees(hips, side_by_side, np.ones((1, 2)), 0.421, 0.41, g.knee)
    np.testing.assert_allclose(k0, g.knee, atol=1e-6)  # vertical legs: the standing bend
    k1 = support_knees(hips, staggered, np.ones((1, 2)), 0.421, 0.41, g.knee)[0]
    a, b = 0.421, 0.41
    length = np.sqrt(a * a + b * b + 2 * a * b * np.cos(k1))  # hip-ankle distance of each leg
    horiz = np.array([0.4, 0.1])
    height = np.sqrt(length ** 2 - horiz ** 2)
    assert abs(height[0] - height[1]) < 1e-6  # one hip height for both legs ...
    assert height[0] < np.sqrt(a * a + b * b + 2 * a * b * np.cos(g.knee)) - 0.05  # ... lowered for the long leg
    assert k1[1] < k1[0] < 0.0  # the short (rear) leg bends more


def test_walk_stop_stand_and_walk_on(ref):
    w = PhysicsWalker(ref)
    out = stop_and_restart(w, 10.0, 10.0, 10.0)
    assert not out["fell"]
    assert out["stop_time_s"] is not None and out["stop_time_s"] <= 3.0, out
    assert out["standing_drift_m"] <= 0.05, out
    assert out["restart_distance_m"] >= 5.0, out
    assert out["mode_at_end"] == "walking"


def test_play_starts_standing_on_request(capsys):
    assert cli.main(["play", "--physics", "--start", "standing", "--seconds", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["start"] == "standing" and out["fell"] is False
    assert out["distance_m"] > 1.0  # set off from rest: weight shift, first step, walking
    assert cli.main(["play", "--robot", "servo_biped", "--physics", "--start", "standing"]) == 2  # humanoid only


@pytest.mark.parametrize("t_stop", [6.0, 6.2, 6.4, 6.6, 6.8])
def test_a_stop_commanded_anywhere_in_the_step_cycle_stands_and_walks_on(ref, t_stop):
    """One step cycle of stop moments (right after a touch-down, mid-swing, waiting for touch-down, both
    feet): each comes to a safe stand within the issue's 3 s and sets off again."""
    w = PhysicsWalker(ref)
    out = stop_and_restart(w, t_stop, 3.5, 2.5)
    assert not out["fell"], out
    assert out["stop_time_s"] is not None and out["stop_time_s"] <= 3.0, out
    assert out["standing_drift_m"] <= 0.1, out
    # [m] in 2.5 s, weight shift included: 0.68-1.02 measured (0.70-0.83 before the walking stance ankle let go
    # of the clip's roll, BalanceGains.stance_ankle_roll_free: the first steps from standing are slower)
    assert out["restart_distance_m"] >= 0.6, out
    assert out["mode_at_end"] == "walking"


def test_the_closing_step_waits_for_a_touch_down_the_landed_foot_can_brake(ref):
    """close_xi_max < 0 rejects every touch-down: the walker walks close_wait_steps more steps in STOPPING
    before its closing step (the gate is what picks the touch-down)."""
    from dataclasses import replace

    g = replace(StandingGains(), close_xi_max=-1.0, close_wait_steps=2)
    w = PhysicsWalker(ref, standing_gains=g)
    w.run(4.0)
    w.set_command(speed=0.0)
    steps, last = 0, int(w.stance[0])
    while w.mode[0] == STOPPING and w.t < 8.0:
        w.step()
        if w.mode[0] == STOPPING and int(w.stance[0]) != last:
            steps, last = steps + 1, int(w.stance[0])
    assert w.mode[0] == STANDING
    assert steps == 2  # touch-downs walked through before the one the closing step starts at
    assert w.standing.waited[0] == 0


def test_standing_frame_is_the_direction_of_travel_fixed_at_the_stop(ref):
    w = PhysicsWalker(ref)
    w.run(5.0)
    v = w.standing.vel_lp[0]
    assert np.hypot(*v) > 0.5  # walking: the low-passed velocity
    assert abs(w.standing.heading_of(0) - np.arctan2(v[1], v[0])) < 1e-12
    w.set_command(speed=0.0)
    while w.mode[0] == STOPPING:
        w.step()
    h = w.standing.heading[0]
    assert np.isfinite(h)
    w.run(1.0)
    assert w.standing.heading_of(0) == h  # fixed while standing


def test_a_larger_push_in_stance_is_caught_by_a_recovery_step(ref):
    w = PhysicsWalker(ref, start="standing")
    pel = w.idx[0].body["pelvis"]
    w.run(1.0)

    def push(wk):  # 24 N s forward over 0.2 s: beyond the ankle strategy (one or two recovery steps catch it;
        # as closing steps, before session 9, 18 N s fell after four)
        wk.data.xfrc_applied[pel, :3] = (120.0, 0.0, 0.0) if wk.t < 1.2 else 0.0

    r = w.run(4.0, callback=push)
    assert not r.fell[0]
    assert 1 <= w.standing.recoveries[0] <= 3
    assert w.mode[0] == STANDING


def test_bench_push_standing(capsys):
    """``bench push --standing``: the humanoid pushed while standing; 30 N s backward is recovered (measured
    34.7 N s by the full bisection; 17.8 before the recovery step of session 9)."""
    assert cli.main(["bench", "push", "--standing", "--directions", "backward", "--before", "1", "--after", "4",
                     "--max-impulse", "30", "--iterations", "1", "--workers", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["start"] == "standing" and out["walks_unpushed"] is True
    assert out["max_impulse_Ns"] == {"backward": 30.0}


def test_bench_stop_at_several_moments(capsys):
    assert cli.main(["bench", "stop", "--stop-at", "5.0", "5.3", "--stand", "3", "--restart", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_moments"] == 2 and [m["stop_at_s"] for m in out["moments"]] == [5.0, 5.3]
    assert out["stayed_up"] == sum(not m["fell"] for m in out["moments"]) == 2
    p = [m["step_progress_at_command"] for m in out["moments"]]
    assert p[0] != p[1] and all(0.0 <= x <= 1.2 for x in p)
    # 1 s of restart cannot meet restart_distance_m >= 5: the bounds are applied per moment
    assert out["passed_moments"] == 0 and out["passed"] is False


def test_standing_tuner_space_names_standing_gains():
    from dataclasses import fields

    from synergait.controllers.standing_tuning import SPACE

    names = {f.name for f in fields(StandingGains)}
    assert set(SPACE) <= names, set(SPACE) - names
    assert {"recover_margin", "recover_lat_extra", "knee_blend_s"} <= set(SPACE)
    assert all(lo < hi for lo, hi in SPACE.values())


def test_standing_tuner_push_parts_score_falls():
    """``--pushes``: four parts per impulse (one per direction); a push the humanoid stands through scores 0,
    one it falls from loses up to ``push_weight``."""
    from dataclasses import asdict

    from synergait.controllers.standing_tuning import StopObjective, StopSettings

    obj = StopObjective(asdict(StandingGains()), StopSettings(stops=(5.0,), pushes=(10.0, 80.0)))
    parts = obj.parts()
    assert len(parts) == 1 + 2 * 4 and sum("push" in p for p in parts) == 8
    small = obj.run_part({}, {"push": 10.0, "direction": "left"})
    big = obj.run_part({}, {"push": 80.0, "direction": "forward"})
    assert small.score == 0.0 and small.metrics["rollouts"][0]["fell"] is False
    assert big.metrics["rollouts"][0]["fell"] is True and -2.0 <= big.score <= -1.0


@pytest.mark.parametrize("argv, why", [(["--pushes", "-5"], "--pushes: every value must be a finite impulse"),
                                       (["--pushes", "20", "--push-weight", "nan"], "--push-weight"),
                                       (["--stops", "0"], "--stops: every value must be a finite number of seconds"),
                                       (["--params", "recover_wait_s"], "invalid choice: 'recover_wait_s'")])
def test_standing_tuner_refuses_bad_arguments(argv, why, capsys, tmp_path):
    from synergait.controllers import standing_tuning

    with pytest.raises(SystemExit) as e:
        standing_tuning.main(argv + ["--out", str(tmp_path / "s.json")])
    assert e.value.code == 2 and why in capsys.readouterr().err
    assert not (tmp_path / "s.json.jsonl").exists()  # refused before any evaluation


def _off_deg(a, target):
    """|a - target| wrapped, in degrees."""
    return abs(np.degrees(wrap(float(a) - float(target))))


def _yaw_error_deg(w, target):
    return _off_deg(w.pelvis_yaw()[0], target)


@pytest.mark.parametrize("turn_deg", [90.0, -90.0])
def test_a_standing_character_turns_on_the_spot_to_a_commanded_heading(ref, turn_deg):
    w = PhysicsWalker(ref, start="standing")
    w.run(0.5)
    start = w.pelvis_pos()[0, :2].copy()
    target = w.standing.heading[0] + np.radians(turn_deg)
    # no speed: it stays standing and turns by pairs of steps (about 2.4 s a pair), the first once it has stood
    # turn_settle_s (2 s)
    w.set_command(yaw=target)
    r = w.run(16.0)
    assert not r.fell[0]
    assert w.mode[0] == STANDING
    assert w.standing.turns[0] >= 5  # at most turn_step (0.3 rad) a pair: 1.57 rad takes 5 or more
    assert w.standing.recoveries[0] == 0
    assert _yaw_error_deg(w, target) < 10.0
    assert _off_deg(w.standing.heading[0], target) < 9.0  # within turn_deadband
    assert np.linalg.norm(w.pelvis_pos()[0, :2] - start) < 0.3  # on the spot
    assert all(_touch(w))


def test_after_a_stop_a_walk_command_far_off_the_heading_turns_first_then_walks_along_it(ref):
    w = PhysicsWalker(ref)
    w.run(5.0)
    w.set_command(speed=0.0)
    w.run(3.0)
    assert w.mode[0] == STANDING and w.standing.turns[0] == 0  # no heading command: no turn
    target = w.standing.heading[0] - np.radians(60.0)
    w.set_command(yaw=target, speed=w.caps.speed_mps)  # beyond turn_start_max: turns on the spot first
    w.run(2.0)
    assert w.mode[0] == STANDING and w.standing.turns[0] >= 1
    r = w.run(8.0)
    assert not r.fell[0]
    assert w.mode[0] == WALKING
    travel = r.pelvis[0, -1, :2] - r.pelvis[0, -301, :2]  # the last 3 s
    assert np.linalg.norm(travel) > 2.0
    assert _off_deg(np.arctan2(travel[1], travel[0]), target) < 12.0


def test_a_walk_command_near_the_standing_heading_sets_off_without_turning(ref):
    w = PhysicsWalker(ref, start="standing")
    w.run(0.5)
    w.set_command(yaw=w.standing.heading[0] + 0.3, speed=w.caps.speed_mps)  # within turn_start_max (0.5 rad)
    r = w.run(3.0)
    assert not r.fell[0]
    assert w.standing.turns[0] == 0
    assert w.mode[0] == WALKING


def test_turning_on_the_spot_can_be_switched_off(ref):
    w = PhysicsWalker(ref, start="standing", standing_gains=StandingGains(turn_step=0.0))
    w.run(0.5)
    h = w.standing.heading[0]
    w.set_command(yaw=h + 1.0)
    r = w.run(3.0)
    assert not r.fell[0]
    assert w.standing.turns[0] == 0 and w.standing.heading[0] == h


def test_bench_turn(capsys):
    assert cli.main(["bench", "turn", "--turns", "30", "-30", "--turn-time", "8", "--walk", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_turns"] == 2 and [t["turn_deg"] for t in out["turns"]] == [30.0, -30.0]
    for t in out["turns"]:
        assert not t["fell"] and t["step_pairs"] >= 1 and abs(t["yaw_error_deg"]) <= 10.0
        assert t["turn_time_s"] is not None and t["turn_travel_m"] < 0.2 and t["walk_distance_m"] > 1.0
        assert abs(t["walk_direction_error_deg"]) < 15.0
    assert out["turned"] == out["stayed_up"] == 2 and out["passed"] is True


@pytest.mark.parametrize("argv", [["--turns", "200"], ["--turns", "nan"], ["--tolerance", "0"], ["--turn-time", "-1"]])
def test_bench_turn_refuses_bad_arguments(argv, capsys):
    assert cli.main(["bench", "turn", *argv]) == 2
    assert argv[0] in capsys.readouterr().err


@pytest.mark.parametrize("field, value", [("turn_step", -0.1), ("turn_deadband", -1.0), ("turn_shift_max_s", -1.0),
                                          ("step_s", float("nan")), ("turn_over_m", float("inf"))])
def test_standing_gains_refuse_bad_numbers(field, value):
    from synergait.controllers.standing import StandingGainsError

    with pytest.raises(StandingGainsError, match=field):
        StandingGains(**{field: value})
    assert issubclass(StandingGainsError, ControllerError)


def test_a_stop_in_the_first_steps_of_a_walk_waits_for_stop_min_walk_s(ref):
    w = PhysicsWalker(ref, start="standing")
    w.run(1.0)
    w.set_command(speed=w.caps.speed_mps)
    while w.mode[0] != WALKING:  # gait initiation: the weight shift, then the walking tick
        w.step()
    t_walk = w.t
    assert abs(w.standing.walk_since[0] - t_walk) <= 1.5 * w.dt
    w.run(0.5)
    w.set_command(speed=0.0)  # 0.5 s into the walk: the walker walks on to stop_min_walk_s (2.5 s)
    assert w.mode[0] == WALKING  # held: it walks on as walking (lateral drift correction on), not stopping
    closed = None
    for _ in range(int(6.0 / w.dt)):
        w.step()
        if closed is None and w.mode[0] == STANDING:
            closed = w.t
    assert not w.fell[0]
    assert closed is not None and closed - t_walk >= w.standing.g.stop_min_walk_s
    assert closed - t_walk < w.standing.g.stop_min_walk_s + 1.5  # then at the next touch-downs
    assert w.mode[0] == STANDING and all(_touch(w))


def test_a_go_command_cancels_a_held_stop(ref):
    w = PhysicsWalker(ref, start="standing")
    w.run(1.0)
    w.set_command(speed=w.caps.speed_mps)
    while w.mode[0] != WALKING:
        w.step()
    w.run(0.5)
    w.set_command(speed=0.0)  # held (within stop_min_walk_s of the first step) ...
    w.run(0.5)
    w.set_command(speed=w.caps.speed_mps)  # ... and called off before it is taken
    modes = set()
    for _ in range(int(4.0 / w.dt)):
        w.step()
        modes.add(int(w.mode[0]))
    assert not w.fell[0] and modes == {WALKING}


def test_the_first_turning_pair_after_a_stop_waits_turn_settle_s(ref):
    w = PhysicsWalker(ref)
    w.run(5.0)
    w.set_command(speed=0.0)
    while w.mode[0] != STANDING or w.standing.swing[0] >= 0:  # until the closing step has landed
        w.step()
    landed = w.t
    w.set_command(yaw=w.standing.heading[0] + 0.6)  # beyond the deadband: turns on the spot
    first = None
    for _ in range(int(5.0 / w.dt)):
        w.step()
        if first is None and w.standing.turns[0] > 0:
            first = w.t
    assert not w.fell[0]
    assert first is not None and first - landed >= w.standing.g.turn_settle_s - w.dt
    assert w.standing.turn_chain[0] or w.standing.turn_left[0] > 0  # the pairs that follow chain on


def test_bench_stop_go_keys_and_a_schedule_the_waits_keep_up(capsys):
    """Schedule 1 fells the walker without turn_settle_s / stop_min_walk_s (bench stop_go seeds 0-15: 12
    schedules fell before the waits and the speed loop's restart hold, 8 with the hold alone, 2 with both);
    the next test runs it without the waits."""
    assert cli.main(["bench", "stop_go", "--schedules", "1", "--seed", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    row = out["rollouts"][0]
    assert out["n_rollouts"] == 1 and out["walker"] == "shipped" and out["realtime_factor"] > 0
    assert set(row) >= {"schedule", "fell", "fall_time_s", "commands", "turn_pairs", "recovery_steps", "last_commands"}
    assert row["schedule"] == 1 and row["commands"] >= 6
    assert row["fell"] is False and out["fallen"] == 0 and out["passed"] is True


def test_without_the_waits_the_same_schedule_falls():
    import math

    from synergait.benchmarks import stop_go

    from synergait.controllers.balance import load_gains

    no_waits = dataclasses.replace(StandingGains(), turn_settle_s=0.0, stop_min_walk_s=0.0)
    w = PhysicsWalker(make_reference("cpg", "walk"), load_gains(), seed=0, standing_gains=no_waits)
    row = stop_go.stop_go(w, 30.0, np.random.default_rng(1), math.radians(29.0))
    assert row["fell"] is True


@pytest.mark.parametrize("argv, why", [(["--styles", "walk=1"], "--walker crowd"),
                                       (["--walker", "crowd", "--styles", "walk:1"], "must be NAME=VALUE"),
                                       (["--walker", "crowd", "--styles", "walk=-1"], "must not be negative"),
                                       (["--walker", "crowd", "--styles", "walk=0"], "sum to 0"),
                                       (["--walker", "crowd", "--styles", "hop=1"], "unknown style 'hop'"),
                                       (["--heading-change", "nan"], "--heading-change"),
                                       (["--schedules", "0"], "--schedules"),
                                       (["--video", "sg.mp4"], "--video renders one rollout"),
                                       (["--schedules", "1", "--fps", "10"], "--fps / --size need --video")])
def test_bench_stop_go_refuses_bad_arguments(argv, why, capsys):
    assert cli.main(["bench", "stop_go", "--seconds", "5", *argv]) == 2
    assert why in capsys.readouterr().err


@pytest.mark.skipif(render.choose_backend() is None, reason="no offscreen OpenGL backend here (apt-get install libosmesa6)")
def test_bench_stop_go_renders_one_schedule(tmp_path, capsys):
    out = tmp_path / "stop_go.mp4"
    assert cli.main(["bench", "stop_go", "--schedules", "1", "--seconds", "6", "--video", str(out), "--size", "64x48",
                     "--fps", "10", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["video"] == str(out)
    assert out.stat().st_size > 1000


@pytest.mark.skipif(render.choose_backend() is None, reason="no offscreen OpenGL backend here (apt-get install libosmesa6)")
def test_bench_stop_go_video_of_a_fall_goes_on_after_it_and_keeps_the_fall_keys(tmp_path, capsys):
    """Schedule 12 falls at 17.65 s; the video runs 1.5 s further, the keys stay those at the fall."""
    import re
    import subprocess

    from synergait.benchmarks.stop_go import FALL_VIDEO_S
    from synergait.render import ensure_ffmpeg

    argv = ["bench", "stop_go", "--schedules", "1", "--seed", "12", "--seconds", "19", "--json"]
    assert cli.main(argv) == 0
    plain = json.loads(capsys.readouterr().out)["rollouts"][0]
    out = tmp_path / "fall.mp4"
    assert cli.main(argv + ["--video", str(out), "--size", "64x48", "--fps", "10"]) == 0
    filmed = json.loads(capsys.readouterr().out)["rollouts"][0]
    assert plain["fell"] is True and filmed == plain
    probe = subprocess.run([ensure_ffmpeg().get_ffmpeg_exe(), "-i", str(out)], capture_output=True, text=True).stderr
    _, m, sec = re.search(r"Duration: (\d+):(\d+):([\d.]+)", probe).groups()
    assert float(sec) + 60 * int(m) == pytest.approx(plain["fall_time_s"] + FALL_VIDEO_S, abs=0.3)
