"""The MuJoCo twin behind the emulated bus (hardware/twin.py), the synergy CPG target provider, and a
short deploy against the twin (in process and through the CLI)."""

import json
import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from synergait.commands.hardware import DEFAULT_GAIT, deploy, make_gait
from synergait.hardware import protocol as P
from synergait.hardware.driver import DynamixelDriver
from synergait.hardware.errors import DeployError
from synergait.hardware.loop import SafetyConfig
from synergait.hardware.robot_config import load_robot
from synergait.hardware.targets import synergy_cpg_gait
from synergait.hardware.twin import ServoTwin, TwinError, torque_constant, twin_emulator

CONFIG = load_robot("servo_biped")


@pytest.fixture(autouse=True)
def _sdk_timeout_slack(monkeypatch):
    """The SDK's packet timeout is 2 x LATENCY_TIMER (16 ms) + 2 ms; an emulator sharing a loaded CI
    host (or this very process) gets 2 x 50 ms."""
    import dynamixel_sdk.port_handler as port_handler

    monkeypatch.setattr(port_handler, "LATENCY_TIMER", 50)
HEAD_PAN = 19  # servo ID
TORQUE_ON = P.write(P.BROADCAST_ID, 64, b"\x01")


class ManualClock:
    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t


def make_bus():
    emu, twin = twin_emulator(CONFIG, wire_timing=False)
    return emu.bus, twin


def test_twin_starts_held_in_its_stance_and_reports_it():
    bus, twin = make_bus()
    ticks = twin.present_ticks()
    knee = CONFIG.joint("l_knee")
    assert ticks[knee.servo_id] == knee.to_ticks(1.131) == 2785  # the keyframe's bent knee
    assert {sid: s.get("present_position") for sid, s in bus.servos.items() if s.model.is_servo} == ticks
    bus.advance(0.0)
    bus.advance(0.5)  # torque off: the robot is held on its stand, no physics
    assert twin.steps == 0 and twin.held
    assert {sid: s.get("present_position") for sid, s in bus.servos.items() if s.model.is_servo} == ticks


def test_goal_step_on_one_servo_is_followed_within_cycles():
    bus, twin = make_bus()
    start = twin.present_ticks()
    bus.handle(P.decode(TORQUE_ON), 0.0)
    goal = start[HEAD_PAN] + 200  # 0.307 rad
    bus.handle(P.decode(P.write(HEAD_PAN, 116, P.le(goal, 4))), 0.0)
    servo = bus.servos[HEAD_PAN]
    trace, vel, cur = [], [], []
    for k in range(1, 41):  # 40 cycles of 10 ms on the bus clock
        bus.advance(0.01 * k)
        trace.append(servo.get("present_position"))
        vel.append(servo.get("present_velocity"))
        cur.append(servo.get("present_current"))
    assert twin.steps == 200 and not twin.held  # 0.4 s of 2 ms steps, lock-step with the bus clock
    moved = np.array(trace) - start[HEAD_PAN]
    assert moved[4] >= 40  # 5 cycles: at least 20 % of the step (measured 52 ticks)
    assert abs(moved[14] - 200) <= 20  # 15 cycles: within 10 % (measured 202)
    assert abs(moved[39] - 200) <= 8  # 40 cycles: settled (measured 205)
    assert max(vel[:5]) > 50 and cur[0] > 0  # moving towards + with positive current
    others = [sid for sid in start if sid != HEAD_PAN]  # the servos (the twin reports no sub-controller)
    drift = max(abs(bus.servos[s].get("present_position") - start[s]) for s in others)
    assert drift <= 40  # the rest holds its pose (only settling under load)
    assert twin.report()["min_up_z"] > 0.99


def test_present_current_is_motor_torque_over_the_torque_constant():
    bus, twin = make_bus()
    bus.handle(P.decode(TORQUE_ON), 0.0)
    bus.advance(0.3)
    j = CONFIG.joint("l_knee")
    k = CONFIG.names.index("l_knee")
    kt = torque_constant(j.model)
    assert kt == pytest.approx(4.1 / 2.3)
    d = twin.data
    tau = d.actuator_force[twin.act[k]] - twin.damping[k] * d.qvel[twin.vadr[k]]
    assert abs(tau) > 0.05  # the knee carries the body
    assert bus.servos[j.servo_id].get("present_current") == round(j.direction * tau / kt / 0.00269)


@pytest.mark.integration
def test_sdk_reads_present_positions_that_come_from_the_twin():
    clock = ManualClock(10.0)
    emu, twin = twin_emulator(CONFIG, wire_timing=False)
    emu.clock = clock
    device = emu.start()
    driver = DynamixelDriver(CONFIG, device)
    try:
        driver.open()
        state = driver.read_state()
        assert dict(zip(CONFIG.ids, state.position.tolist())) == twin.present_ticks()
        assert state.position[CONFIG.names.index("l_knee")] == 2785
        goals = state.position.copy()
        k = CONFIG.names.index("head_pan")
        goals[k] += 200
        driver.write_goals(goals)
        driver.set_torque(True)
        driver.read_state()  # a round trip: the emulator has acted on the (unanswered) sync writes
        assert twin.steps == 0  # the bus clock has not moved: no physics yet
        clock.t += 0.3  # the bus clock moves on; the next packet advances the twin by 0.3 s
        state = driver.read_state()
        q = twin.joint_angles()
        assert twin.steps == 150
        assert np.array_equal(state.position, CONFIG.rad_to_ticks(q))  # the twin's joint angles
        assert abs(state.position[k] - goals[k]) <= 20
    finally:
        driver.close()
        emu.stop()
    assert not emu.running


def test_twin_error_names_the_joint(tmp_path):
    xml = open(os.path.join(os.path.dirname(__file__), "..", "mjcf", "servo_biped.xml")).read()
    bad = tmp_path / "bad.xml"
    bad.write_text(xml.replace('<position name="r_knee" joint="r_knee"', '<position name="r_knee_x" joint="r_knee"'))
    with pytest.raises(TwinError, match=r"twin model bad: no actuator 'r_knee' for servo ID 13 \(r_knee\)"):
        ServoTwin(CONFIG, bad)


# ---- the synergy CPG provider ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def cpg_reference():
    from synergait.controllers.retarget import pca_cpg_reference

    return pca_cpg_reference(dt=0.008)  # the OP3's 8 ms cycle (125 Hz, the robot config's rate)


def test_synergy_cpg_provider_ticks_once_per_cycle(cpg_reference):
    provider = synergy_cpg_gait(CONFIG, 125.0, reference=cpg_reference)
    q = np.array([provider(k * 0.008) for k in range(190)])  # (190, 20)
    assert q.shape == (190, 20)
    assert np.allclose(q[0], cpg_reference.stance, atol=0.35)  # near the bent-knee stance
    knee = q[:, CONFIG.names.index("l_knee")]
    peaks = [i for i in range(1, 189) if knee[i] > knee[i - 1] and knee[i] >= knee[i + 1] and knee[i] > knee.mean()]
    assert len(peaks) >= 2 and (peaks[-1] - peaks[-2]) * 0.008 == pytest.approx(0.6, abs=0.03)  # the gait period
    with pytest.raises(DeployError, match=r"asked for t = 0.5000 s after t = 1.5120 s"):
        provider(0.5)
    with pytest.raises(DeployError, match=r"the CPG ticks every 0.008 s, the loop every 0.01 s"):
        synergy_cpg_gait(CONFIG, 100.0, reference=cpg_reference)


class FakeReference:
    """A CPG-like reference with its own clock: phase += dt / 0.6 s; targets = stance + a sine."""

    def __init__(self, dt, stance):
        self.dt, self.stance, self.phase = dt, np.asarray(stance, float), 0.0

    def advance(self, dt):
        self.phase = (self.phase + dt / 0.6) % 1.0
        return self.phase

    def __call__(self, phase):
        return self.stance + 0.1 * np.sin(2 * np.pi * float(phase))


def test_closed_loop_gait_is_the_twin_walks_feedback_on_the_bus_imu():
    from synergait.controllers.biped import (
        JOINTS, BalanceFeedback, FeedbackGains, GaitParams, StepPattern, fade_in, joint_limits, load_model,
        quat_heading, torso_roll_pitch,
    )
    from synergait.hardware.driver import ImuState
    from synergait.hardware.emulator import rpy_to_quat
    from synergait.hardware.targets import ClosedLoopCPGGait

    stance = StepPattern().stance
    gait = ClosedLoopCPGGait(CONFIG, 125.0, reference=FakeReference(0.008, stance))
    oracle = FakeReference(0.008, stance)
    lo, hi = joint_limits(load_model())
    fb = BalanceFeedback(FeedbackGains(), GaitParams(), lo, hi)
    rng = np.random.default_rng(4)
    heading0 = 0.3
    for k in range(60):
        gyro = rng.normal(0, 0.5, 3)
        rpy = np.array([rng.normal(0, 0.05), rng.normal(0, 0.05), heading0 + rng.normal(0, 0.1)])
        imu = ImuState(gyro, np.array([0, 0, 9.8]), rpy, np.zeros(9, int))
        q = gait(k * 0.008, imu)
        phase = oracle.advance(0.008) if k else 0.0
        ramp = fade_in(k * 0.008, 1.2)
        if k == 0:
            heading_d = quat_heading(rpy_to_quat(*rpy))  # the desired heading: the first reading's
        want = fb(stance + ramp * (oracle(phase) - stance), phase, gyro, rpy_to_quat(*rpy), heading_d, ramp)
        np.testing.assert_allclose(q, want[[JOINTS.index(n) for n in CONFIG.names]], atol=1e-12)
    # the tilt term is really there: a forward lean moves the hip pitches by the tilt gain
    g = FeedbackGains()
    quat = rpy_to_quat(0.0, 0.1, 0.0)
    assert torso_roll_pitch(quat)[1] == pytest.approx(0.1, abs=1e-9)
    with pytest.raises(DeployError, match=r"no IMU reading .* use --gait cpg-open"):
        gait(1.0, None)
    assert g.tilt_hip_pitch != 0


def test_subcontroller_imu_registers_follow_the_twin():
    from synergait.hardware.control_table import ACC_LSB_PER_G, GYRO_LSB_PER_DPS
    from synergait.hardware.driver import decode_imu
    from synergait.hardware.emulator import quat_to_rpy

    bus, twin = make_bus()
    sub = bus.servos[200]
    bus.handle(P.decode(TORQUE_ON), 0.0)
    for k in range(1, 31):
        bus.advance(0.01 * k)
    imu = twin.imu_reading()
    assert twin.steps == 150 and imu.acc[2] == pytest.approx(9.81, rel=0.1)  # standing: 1 g up
    raw = bytes(sub.read(32, 18)[1])
    regs = np.frombuffer(raw, "<i2")
    board = np.array([-1, -1, 1])
    np.testing.assert_array_equal(regs[:3], np.rint(board * np.degrees(imu.gyro) * GYRO_LSB_PER_DPS))
    np.testing.assert_array_equal(regs[3:6], np.rint(board * imu.acc / 9.80665 * ACC_LSB_PER_G))
    rpy = np.degrees(quat_to_rpy(imu.quat))
    np.testing.assert_array_equal(regs[6:8], np.rint(rpy[:2] * 10))
    back = decode_imu(raw)  # what the driver makes of it: the robot frame again
    np.testing.assert_allclose(back.gyro, imu.gyro, atol=np.radians(1 / GYRO_LSB_PER_DPS))
    np.testing.assert_allclose(back.rpy[:2], quat_to_rpy(imu.quat)[:2], atol=np.radians(0.06))


# ---- deploy against the twin ----------------------------------------------------------------------
def _drain(device: str) -> None:
    """One ping round trip through the real SDK: the emulator answers packets in order, so every
    packet the loop sent before (its last goals, the final torque-off) has been applied when the
    reply arrives; stopping the emulator right away may drop bytes still queued."""
    from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

    port = PortHandler(device)
    assert port.openPort() and port.setBaudRate(CONFIG.baud_rate)
    try:
        _, comm, _ = PacketHandler(2.0).ping(port, CONFIG.ids[0])
        assert comm == COMM_SUCCESS
    finally:
        port.closePort()


@pytest.mark.integration
def test_short_deploy_keeps_the_twin_upright(tmp_path, cpg_reference):
    from synergait.hardware.targets import ClosedLoopCPGGait

    assert DEFAULT_GAIT == "cpg"  # the closed-loop CPG
    emu, twin = twin_emulator(CONFIG, wire_timing=False)
    device = emu.start()
    log = tmp_path / "run.jsonl"
    try:
        out = deploy(CONFIG, device, seconds=1.5, log_path=str(log),
                     provider=ClosedLoopCPGGait(CONFIG, 125.0, reference=cpg_reference),
                     safety=SafetyConfig(), handle_signals=False)
        _drain(device)
    finally:
        emu.stop()
    assert not emu.running and not any(t.name == "servo-bus-emulator" for t in threading.enumerate())
    lines = log.read_text().splitlines()
    assert out["stopped_reason"] == "completed" and out["cycles"] == out["log_lines"] == len(lines)
    # 188 cycles at 125 Hz; a loaded host may end the run at its duration bound with fewer
    assert out["cycles"] == 188 or (94 <= out["cycles"] < 188 and "duration" in out["stop_detail"])
    assert out["rate_configured_hz"] == 125.0 and json.loads(lines[5])["gyro"] is not None
    assert out["out_of_limit_commands"] == 0
    rep = twin.report()
    assert rep["driven_s"] == pytest.approx(out["duration_s"], abs=0.1)  # physics ran while the loop drove it
    assert rep["driven_s"] >= 1.45
    assert rep["fell"] is False and rep["min_up_z"] > 0.85 and rep["walked"]["up_z"] > 0.85
    # the last logged command [ticks] is what the twin's position actuators were given [rad]
    last = json.loads(lines[-1])
    np.testing.assert_allclose(twin.data.ctrl[twin.act], CONFIG.ticks_to_rad(np.array(last["command"])), atol=1e-12)


@pytest.mark.integration
def test_cli_emulate_twin_and_deploy_cpg_write_a_twin_report(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    report = tmp_path / "twin.json"
    emu = subprocess.Popen([sys.executable, "-m", "synergait", "emulate", "--robot", "servo_biped", "--twin",
                            "--no-wire-timing", "--twin-report", str(report), "--json"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        head = json.loads(emu.stdout.readline())
        assert head["twin"] is True and head["device"].startswith("/dev/pts/")
        run = subprocess.run([sys.executable, "-m", "synergait", "deploy", "--port", head["device"], "--seconds", "1",
                              "--rate", "50", "--gait", "cpg", "--json"], capture_output=True, text=True, timeout=60, env=env)
        assert run.returncode == 0, run.stderr
        out = json.loads(run.stdout)
        assert out["gait"] == "cpg" and out["cycles"] == 50 == out["log_lines"]  # 50 Hz: robust on a loaded CI host
        assert out["out_of_limit_commands"] == 0
    finally:
        emu.send_signal(signal.SIGINT)
        rc = emu.wait(timeout=10)
    assert rc == 0
    rep = json.loads(report.read_text())
    assert rep["stayed_up"] is True and rep["driven_s"] == pytest.approx(out["duration_s"], abs=0.1)
    assert rep["mode"] == "lock-step with the bus clock"


@pytest.mark.integration
def test_overloaded_knee_goes_limp_and_the_twin_falls(tmp_path):
    """--faults with --twin: an overload switches the servo's torque off, its joint goes limp in physics."""
    # packets before cycle 0: pings (20 + the sub-controller), torque off, return delay reads (21) and
    # writes (the 20 servos at their factory 500 us; the OpenCR's is 0 already), wd, read, goal, torque, wd
    startup = 21 + 1 + 21 + 20 + 1 + 1 + 1 + 1 + 1
    emu, twin = twin_emulator(CONFIG, wire_timing=False, faults=f"overload:id=13:after={startup + 2 * 50 + 1}")
    device = emu.start()
    try:
        out = deploy(CONFIG, device, seconds=1.0, provider=make_gait(CONFIG, "stepping"),
                     safety=SafetyConfig(on_fault="hold"), handle_signals=False)
        # the fault hits packet startup + 101 (cycle 50's read); a watchdog re-arm after a host stall
        # (2 extra sync writes) moves that packet one cycle on
        assert out["stopped_reason"] == "hardware_error" and out["torque_on_at_exit"]
        assert out["cycles"] == 51 + out["watchdog_rearms"] + out["comm_retries"] // 2
        assert out["stop_detail"].startswith(f"servo ID 13 (r_knee): hardware alert at cycle {out['cycles'] - 1}:")
        twin.fell_event.wait(5.0)  # the emulator keeps the bus clock (and the twin) running while idle
    finally:
        emu.stop()
    rep = twin.report()
    k = CONFIG.names.index("r_knee")
    assert not twin.torque[k] and twin.torque.sum() == 19  # the others hold their pose
    assert rep["fell"] is True and rep["fall_time_s"] > 0.5  # after the fault at cycle 50 (measured 1.4 s)
