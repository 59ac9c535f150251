"""The command layer's outer loops (controllers/steering.py ``Steering.track``, the walker's speed loop):
travel-direction PI on the heading frame and the speed PI on the desired speed, fed synthetic COM
tracks and travel speeds (no physics), so each number below follows from the loop's equations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from synergait.controllers.physics import PhysicsWalker, WalkerConfig
from synergait.controllers.reference import ClipReference, capabilities
from synergait.controllers.steering import Steering
from synergait.learning import mocap

DT = 0.01
SECONDS_LOOP = 10.0
LOOP_SPEED_TOL = 0.08


@pytest.fixture(scope="module")
def walk_ref():
    return ClipReference(mocap.load_clip("walk"))


def _steering(ref, **cfg):
    cfg = {"travel_window_cycles": 1.0, "speed_window_cycles": 1.0, "outer_every": 1, **cfg}  # every tick
    st = Steering(ref, capabilities(ref), dataclasses.replace(WalkerConfig(), **cfg), 2, DT)
    st.reset([0.0, 0.0])
    return st


def _feed(st, ticks, direction, speed=1.0, start=0):
    """Two characters walking straight at ``speed`` [m/s] in ``direction`` (2,) [rad] for ``ticks``."""
    d = np.asarray(direction, dtype=float)
    for k in range(start, start + ticks):
        com = speed * k * DT * np.stack([np.cos(d), np.sin(d)], axis=1)
        st.advance(None)
        st.track(com, np.ones(2, dtype=bool))


def test_travel_estimate_is_the_cycle_displacement(walk_ref):
    st = _steering(walk_ref)
    W = len(st._hist_com)
    assert W == int(round(walk_ref.period_s / DT))
    _feed(st, W, [0.3, -0.2], speed=1.2)
    assert np.all(np.isnan(st.travel_dir))  # one window is not yet full
    _feed(st, 2, [0.3, -0.2], speed=1.2, start=W)
    np.testing.assert_allclose(st.travel_dir, [0.3, -0.2], atol=1e-9)
    np.testing.assert_allclose(st.travel_speed, [1.2, 1.2], atol=1e-9)
    np.testing.assert_array_equal(st.frame, st.yaw_cmd)  # no heading command: no correction


def test_direction_and_speed_windows_differ(walk_ref):
    """A half-cycle direction window sees only the last leg of a bent path; the cycle speed window both."""
    st = _steering(walk_ref, travel_window_cycles=0.5)
    W, Wd = len(st._hist_com), st._w_dir
    assert W == int(round(walk_ref.period_s / DT)) and Wd == int(round(0.5 * walk_ref.period_s / DT))
    com = np.zeros((2, 2))
    for k in range(2 * W):
        a = 0.0 if k < W else np.pi / 2  # east for a cycle, then north
        com = com + DT * np.array([np.cos(a), np.sin(a)])
        st.advance(None)
        st.track(com, np.ones(2, dtype=bool))
        if k == W + Wd - 1:  # the direction window: wholly north; the speed window: partly east
            np.testing.assert_allclose(st.travel_dir, np.pi / 2, atol=1e-9)
            np.testing.assert_allclose(st.travel_speed, np.hypot(W - Wd, Wd) / W, atol=1e-9)
            break
    assert k == W + Wd - 1


def test_travel_pi_turns_the_frame_against_the_drift_and_clamps(walk_ref):
    kp, ki, lim = 0.4, 0.5, 0.25
    st = _steering(walk_ref, travel_kp=kp, travel_ki=ki, travel_max=lim, travel_err_max=1.0)
    st.command([0.0, 0.0])
    W = len(st._hist_com)
    _feed(st, W + 11, [0.1, -0.4])  # 11 ticks with a full window
    # error = command - travel direction; frame = command + kp err + ki * sum(err dt) (clamped)
    err = np.array([-0.1, 0.4])
    np.testing.assert_allclose(st.travel_err, err, atol=1e-9)
    integ = np.clip(11 * err * DT, -lim / ki, lim / ki)
    np.testing.assert_allclose(st.frame, np.clip(kp * err + ki * integ, -lim, lim), atol=1e-9)
    _feed(st, 400, [0.1, -0.4], start=W + 11)
    # character 0: kp err + ki 4.11 s err, inside the clamp; character 1: the clamp
    np.testing.assert_allclose(st.frame, [kp * -0.1 + ki * 4.11 * -0.1, lim], atol=1e-9)


def test_travel_error_is_clipped(walk_ref):
    """A stumble's direction of travel (here 2 rad off the command) enters the PI as travel_err_max."""
    st = _steering(walk_ref, travel_kp=0.5, travel_ki=0.0, travel_err_max=0.35)
    st.command([0.0, 0.0])
    W = len(st._hist_com)
    _feed(st, W + 3, [2.0, -0.2])
    np.testing.assert_allclose(st.travel_err, [-0.35, 0.2], atol=1e-9)
    np.testing.assert_allclose(st.frame, [-0.175, 0.1], atol=1e-9)


def test_travel_pi_off_without_gains_or_command(walk_ref):
    st = _steering(walk_ref, travel_ki=0.5)
    W = len(st._hist_com)
    _feed(st, W + 50, [0.3, 0.3])  # no command: the frame is the heading
    np.testing.assert_array_equal(st.frame, [0.0, 0.0])
    st = _steering(walk_ref, travel_kp=0.0, travel_ki=0.0, turn_blend_travel=0.0)  # command, no gains
    st.command([0.0, 0.0])
    _feed(st, W + 50, [0.3, 0.3])
    np.testing.assert_array_equal(st.frame, [0.0, 0.0])


def test_travel_error_feeds_the_turn_blend():
    """With ``turn_blend_travel`` a body that walks right of a reached heading gets a left turn blend."""
    from synergait.controllers.cpg_reference import make_reference

    ref = make_reference("cpg", "walk")
    cfg = dataclasses.replace(WalkerConfig(), turn_blend_travel=1.0, travel_ki=0.0, outer_every=1)
    st = Steering(ref, capabilities(ref), cfg, 1, DT)
    st.reset([0.0])
    st.command([0.0])
    W = len(st._hist_com)
    for k in range(W + 3):
        st.advance(None)
        st.track(np.array([[k * DT, -0.2 * k * DT]]), np.ones(1, dtype=bool))
    err = -np.arctan2(-0.2, 1.0)  # the body travels right of heading 0
    u = round(min(err / cfg.turn_blend_rad, cfg.cpg_turn_blend_max) / cfg.style_weight_step) * cfg.style_weight_step
    assert st.turn_blend[0] == pytest.approx(u)
    assert st.yaw_cmd[0] == 0.0  # the heading itself stays on the command


def test_speed_loop_raises_the_desired_speed_and_the_cadence(walk_ref):
    cfg = dataclasses.replace(WalkerConfig(), speed_loop_kp=0.5, speed_loop_ki=2.0, speed_loop_max=0.3,
                              speed_loop_step=0.01, speed_loop_rate=0.0,
                              outer_every=1)
    w = PhysicsWalker(walk_ref, config=cfg, seed=0)
    v0 = walk_ref.speed_mps
    w._speed_loop(np.array([0.5 * v0]))  # no speed command yet: nothing
    assert w.speed_corr[0] == 0.0
    w.set_command(speed=v0)
    w._speed_loop(np.array([0.8 * v0]))  # 20 % slow: s = kp 0.2 + ki 0.2 dt, quantised to 0.01
    assert w.speed_corr[0] == pytest.approx(0.10)
    assert w._cadence is None  # recomputed at the next tick from speed_des
    assert w.speed_des[0] == pytest.approx(1.10 * v0)
    for _ in range(200):
        w._speed_loop(np.array([0.8 * v0]))
    assert w.speed_corr[0] == pytest.approx(0.3)  # clamped at speed_loop_max
    for _ in range(300):
        w._speed_loop(np.array([1.5 * v0]))  # too fast: the correction goes negative
    assert w.speed_corr[0] < 0.0
    s = w.speed_corr[0]
    w.control()  # a slowing correction reaches the cadence at speed_loop_cadence_slow of its size
    assert w._cadence[0] == pytest.approx(np.sqrt(1.0 + cfg.speed_loop_cadence_slow * s))
    assert w.speed_des[0] == pytest.approx((1.0 + s) * v0)


def test_speed_loop_is_rate_limited_and_ends_at_a_stop(walk_ref):
    cfg = dataclasses.replace(WalkerConfig(), speed_loop_kp=1.0, speed_loop_ki=1.0, speed_loop_rate=0.5,
                              speed_loop_step=0.01, outer_every=1)
    w = PhysicsWalker(walk_ref, config=cfg, seed=0)
    v0 = walk_ref.speed_mps
    w.set_command(speed=v0)
    for _ in range(100):  # 1 s at half the commanded speed: the PI asks for more than 0.5
        w._speed_loop(np.array([0.5 * v0]))
    assert w._speed_raw[0] == pytest.approx(0.5)  # 0.5 /s for 1 s
    assert w.speed_corr[0] == pytest.approx(0.5)
    w.set_command(speed=0.0)  # stopping: the correction and its integral are dropped
    w._speed_loop(np.array([0.5 * v0]))
    assert w.speed_corr[0] == 0.0 and w._speed_int[0] == 0.0 and w._speed_raw[0] == 0.0
    assert w.speed_des[0] == w.speed_cmd[0]


def test_speed_loop_waits_after_a_restart(walk_ref):
    """For ``speed_loop_restart_hold_s`` after a restart's first step the loop holds its correction at 0
    (the body is still gathering speed when the travel window fills); after that it tracks again."""
    cfg = dataclasses.replace(WalkerConfig(), speed_loop_rate=0.0, outer_every=1)
    w = PhysicsWalker(walk_ref, config=cfg, seed=0)
    v0 = walk_ref.speed_mps
    w.set_command(speed=v0)
    w.standing.walk_since[0] = w.t - 0.5 * cfg.speed_loop_restart_hold_s  # set off half the hold ago
    w._speed_loop(np.array([0.5 * v0]))
    assert w.speed_corr[0] == 0.0 and w._speed_int[0] == 0.0
    w.standing.walk_since[0] = w.t - cfg.speed_loop_restart_hold_s
    w._speed_loop(np.array([0.5 * v0]))
    assert w.speed_corr[0] > 0.0
    with pytest.raises(ValueError, match="speed_loop_restart_hold_s"):
        WalkerConfig(speed_loop_restart_hold_s=-1.0)


def test_outer_loops_walk_the_commanded_direction_and_speed():
    """A short physics walk at 1.0x with heading 0 commanded: with the outer loops (the defaults) the body
    travels nearer the commanded direction and speed than with them off (OUTER_LOOPS_OFF): measured
    +0.5 deg / 1.02 of the command on, 37.4 deg / 0.85 off, over the last two cycles of 10 s."""
    from synergait.controllers.cpg_reference import make_reference
    from synergait.controllers.physics import OUTER_LOOPS_OFF

    out = {}
    for name, cfg in (("on", WalkerConfig()), ("off", WalkerConfig(**OUTER_LOOPS_OFF))):
        ref = make_reference("cpg", "walk")
        w = PhysicsWalker(ref, config=cfg, seed=0)
        w.set_command(yaw=0.0, speed=1.0 * ref.speed_mps)
        r = w.run(SECONDS_LOOP)
        assert not r.fell[0], f"loops {name}: fell at {r.fall_time[0]:.2f} s"
        k = int(round(ref.period_s / w.dt))
        d = r.com[0, -1, :2] - r.com[0, -1 - 2 * k, :2]  # the last two cycles
        out[name] = (float(np.degrees(np.arctan2(d[1], d[0]))), float(np.hypot(*d) / (2 * k * w.dt) / (1.0 * ref.speed_mps)))
    (dir_on, v_on), (dir_off, v_off) = out["on"], out["off"]
    assert abs(v_on - 1.0) < LOOP_SPEED_TOL and v_on > v_off + 0.1, out
    assert abs(dir_on) < abs(dir_off) - 3.0, out


def test_speed_command_ramps_and_sets_stride_and_placement_gain():
    """A walking character's speed command ramps at speed_ramp_mps2; the live CPG's amplitude (stride)
    follows (speed / style speed) ** stride_exponent, clamped; the placement's speed gain is the speed
    loop's only for characters with a speed command."""
    from synergait.controllers.cpg_reference import make_reference

    ref = make_reference("cpg", "walk")
    cfg = dataclasses.replace(WalkerConfig(), speed_loop_kp=0.0, speed_loop_ki=1e-9, speed_ramp_mps2=0.5,
                              outer_every=1)
    w = PhysicsWalker(ref, n_characters=2, poses=[(0.0, 0.0, 0.88, 0.0), (0.0, 2.0, 0.88, 0.0)], config=cfg, seed=0)
    v0 = ref.speed_mps
    assert np.allclose(w.placement_speed_gain, w.gains.ip_speed_gain)
    w.set_command(speed=np.array([0.5 * v0, v0]))
    assert np.allclose(w.placement_speed_gain, cfg.speed_loop_placement_gain)
    for k in range(10):
        w.step()
    drop = v0 - w.speed_cmd[0]  # 10 ticks at 0.5 m/s^2 (the outer update runs before each tick's control)
    assert drop == pytest.approx(0.5 * 10 * w.dt, rel=1e-6)
    assert w.speed_cmd[1] == v0
    ratio = w.speed_cmd / v0
    expect = np.clip(ratio ** cfg.stride_exponent, cfg.stride_min, cfg.stride_max)
    assert np.allclose(w.stride, expect) and np.allclose(ref.cpg.amplitude, expect)
    for k in range(200):
        w.step()
    assert w.speed_cmd[0] == pytest.approx(0.5 * v0)  # the ramp ends at the command
    assert ref.cpg.amplitude[0] == pytest.approx(max(np.sqrt(0.5), cfg.stride_min))
    w.set_command(speed=np.array([v0, v0]))  # back up, then a stop halfway: the stopping step keeps its pace
    for k in range(10):
        w.step()
    mid = w.speed_cmd[0]
    assert 0.5 * v0 < mid < v0
    w.set_command(speed=np.array([0.0, v0]))
    for k in range(5):
        w.step()
    assert w.speed_cmd[0] == mid


def test_lateral_drift_pi_at_touch_downs(walk_ref):
    """Steering.touch_down: a same-foot touch-down a cycle later gives the mean lateral velocity in the heading
    frame; the bias is kp v + ki x its integral (half the cycle per step), clamped; none across a stop."""
    kp, ki, lim = 0.05, 0.2, 0.03
    st = _steering(walk_ref, lat_drift_kp=kp, lat_drift_ki=ki, lat_drift_max=lim)
    T = walk_ref.period_s
    assert st.touch_down(0, 0, np.array([0.0, 0.0]), 1.0) is None  # the first touch-down of that foot: no cycle yet
    bias = st.touch_down(0, 0, np.array([1.0, 0.2]), 1.0 + T)  # 0.2 m to the left over a cycle
    v = 0.2 / T
    assert st.lateral_velocity[0] == pytest.approx(v)
    assert bias == pytest.approx(kp * v + ki * v * 0.5 * T)
    assert st.lateral_bias[0] == bias and st.lateral_bias[1] == 0.0
    for k in range(2, 40):  # a steady drift: the integral runs into the clamp
        bias = st.touch_down(0, 0, np.array([float(k), 0.2 * k]), 1.0 + k * T)
    assert bias == pytest.approx(lim)
    assert st.touch_down(0, 0, np.array([50.0, 8.0]), 1.0 + 45 * T) is None  # 6 cycles since: a stop in between
    st = _steering(walk_ref, lat_drift_kp=kp, lat_drift_ki=ki)
    st.frame[:] = np.pi / 2  # heading +y: a drift toward -x is to the left
    st.touch_down(1, 1, np.array([0.0, 0.0]), 1.0)
    assert st.touch_down(1, 1, np.array([-0.2, 1.0]), 1.0 + T) > 0.0


def test_lateral_drift_is_off_for_turning_gaits():
    """A turning style walks off its frame by its own dynamics: its straightness is 0, so no correction."""
    from synergait.controllers.cpg_reference import make_reference

    for style, straight in (("walk", 1.0), ("turn_left0", 0.0)):
        ref = make_reference("cpg", style)
        st = Steering(ref, capabilities(ref), WalkerConfig(), 1, DT)
        st.reset([0.0])
        assert st.straightness()[0] == straight
        st.touch_down(0, 0, np.array([0.0, 0.0]), 1.0)
        st.touch_down(0, 0, np.array([1.0, 0.3]), 1.0 + ref.period_s)
        assert (st.lateral_bias[0] > 0.0) == bool(straight)


def test_plain_walk_walks_its_start_heading():
    """No command: the walk style crabbed 38 deg off its start heading (the tuned step_width 0); with the
    lateral drift correction it keeps it. Measured over 20 s (start to end): 4.4 deg on, 35.6 deg off."""
    from synergait.controllers.physics import rollout

    out = {}
    for name, cfg in (("on", WalkerConfig()), ("off", WalkerConfig(lat_drift_kp=0.0, lat_drift_ki=0.0))):
        r = rollout(20.0, "walk", config=cfg)
        assert not r.metrics["fell"], name
        d = r.pelvis[0, -1, :2] - r.pelvis[0, 0, :2]
        out[name] = float(np.degrees(np.arctan2(d[1], d[0])))
    assert abs(out["on"]) < 8.0 and abs(out["off"]) > 20.0, out


@pytest.mark.parametrize("field, value, why", [("lat_drift_max", -0.05, "must not be negative"),
                                               ("travel_err_max", float("nan"), "must be finite"),
                                               ("lat_drift_ki", float("inf"), "must be finite"),
                                               ("travel_kp", -0.5, "must not be negative")])
def test_walker_config_refuses_bad_values(field, value, why):
    from synergait.controllers.physics import WalkerConfigError

    with pytest.raises(WalkerConfigError, match=rf"WalkerConfig\.{field} = .*{why}"):
        WalkerConfig(**{field: value})
    with pytest.raises(WalkerConfigError):
        dataclasses.replace(WalkerConfig(), **{field: value})


def test_compiled_turning_heading_step_equals_the_numpy_expressions():
    """An uncommanded turning style's heading tick runs compiled (tick_kernel.turning_heading_step); it must
    equal the numpy path (yaw += rate dt, then yaw += follow dt * wrap(body - yaw)) bit for bit, at the wrap's
    boundaries too."""
    from synergait.angles import wrap
    from synergait.controllers import tick_kernel

    rng = np.random.default_rng(4)
    n = 64
    yaw = rng.uniform(-7.0, 7.0, n)
    body = yaw + rng.uniform(-4.0, 4.0, n)
    body[:4] = yaw[:4] + np.array([np.pi, -np.pi, 3 * np.pi, 0.0])
    rate, follow = rng.uniform(-0.8, 0.8, n), rng.uniform(0.0, 0.05, n)
    want = yaw + rate * 0.01
    want = want + follow * wrap(body - want)
    got, target = yaw.copy(), np.zeros(n)
    tick_kernel.turning_heading_step(got, target, rate, 0.01, follow, body)
    assert np.array_equal(got, want) and np.array_equal(target, want)
