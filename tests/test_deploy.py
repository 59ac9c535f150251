"""The control loop (injected clock, fake bus), each injected fault end to end, and the CLI."""

import inspect
import json
import os
import signal
from dataclasses import replace
import subprocess
import sys

import numpy as np
import pytest

from synergait.commands.hardware import deploy
from synergait.hardware.driver import BusState
from synergait.hardware.emulator import emulator_for_config
from synergait.hardware.errors import CommCorruptError, CommTimeoutError
from synergait.hardware.loop import ControlLoop, SafetyConfig
from synergait.hardware.robot_config import load_robot
from synergait.hardware.targets import OP3_STANCE, hold_pose, op3_stepping_gait

CONFIG = load_robot("servo_biped")


@pytest.fixture(autouse=True)
def _sdk_timeout_slack(monkeypatch):
    """The SDK's packet timeout is 2 x LATENCY_TIMER (16 ms) + 2 ms; an emulator sharing a loaded CI
    host (or this very process) gets 2 x 50 ms."""
    import dynamixel_sdk.port_handler as port_handler

    monkeypatch.setattr(port_handler, "LATENCY_TIMER", 50)
N = len(CONFIG.joints)


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        assert dt >= 0
        self.t += dt


class FakeBus:
    """In-memory bus: present follows the last goal; each read costs ``read_cost(k)`` seconds."""

    def __init__(self, clock, read_cost=lambda k: 0.004, fail=lambda k: None):
        self.clock = clock
        self.read_cost = read_cost
        self.fail = fail
        self.present = CONFIG.rad_to_ticks(np.clip(np.zeros(N), *CONFIG.limits()))
        self.reads = 0
        self.goals: list[np.ndarray] = []
        self.torque: list[bool] = []
        self.watchdog: list[int] = []
        self.errors = np.zeros(N, dtype=np.int64)
        self.hw_status = {}

    def read_state(self):
        k = self.reads
        self.reads += 1
        self.clock.t += self.read_cost(k)
        exc = self.fail(k)
        if exc is not None:
            raise exc
        return BusState(self.present.copy(), np.zeros(N, np.int64), np.zeros(N, np.int64), self.errors.copy())

    def write_goals(self, ticks):
        self.goals.append(np.array(ticks))
        self.present = np.array(ticks)

    def set_torque(self, on):
        self.torque.append(on)

    def set_watchdog(self, ms):
        self.watchdog.append(ms)

    def hardware_error(self, servo_id):
        return self.hw_status[servo_id]

    def cycle_wire_time(self):
        return 0.00568


def run_fake(provider=None, cycles=50, safety=SafetyConfig(), log=None, **bus_kw):
    clock = FakeClock()
    bus = FakeBus(clock, **bus_kw)
    loop = ControlLoop(bus, CONFIG, provider or op3_stepping_gait(CONFIG), safety=safety, log=log,
                       clock=clock, sleep=clock.sleep, handle_signals=False)
    return loop.run(cycles=cycles), bus, clock


def read_log(path):
    return [json.loads(line) for line in open(path)]


# ---- loop logic ----------------------------------------------------------------------------------
def test_on_time_run_is_100_hz_with_one_line_per_cycle(tmp_path):
    with open(tmp_path / "run.jsonl", "w") as log:
        result, bus, _ = run_fake(cycles=200, log=log)
    lines = read_log(tmp_path / "run.jsonl")
    assert (result.cycles, result.late_cycles, result.log_lines, len(lines)) == (200, 0, 200, 200)
    assert result.rate_hz == pytest.approx(100.0, abs=1e-9)
    assert [line["cycle"] for line in lines] == list(range(200))
    assert lines[0]["joints"] == list(CONFIG.names)
    assert result.stopped_reason == "completed" and bus.torque == [True, False]
    assert bus.watchdog == [100, 0]  # armed for the run, cleared before torque off
    assert result.out_of_limit_commands == 0


def test_late_cycles_are_counted_and_never_skipped(tmp_path):
    slow = {10: 0.025, 11: 0.012, 40: 0.150}  # [s] read cost of those cycles (read 0 is start-up)
    with open(tmp_path / "run.jsonl", "w") as log:
        result, bus, clock = run_fake(cycles=60, log=log, read_cost=lambda k: slow.get(k, 0.004))
    lines = read_log(tmp_path / "run.jsonl")
    assert [line["cycle"] for line in lines] == list(range(60))  # every cycle ran
    late = [line["cycle"] for line in lines if line["late"]]
    # cycle 9 (read 10) ends 15 ms past its deadline; 10, 11 and 12 start behind the grid and end
    # late too, 13 is back on it. Cycle 39 overruns by 140 ms > max_lag: the grid is re-anchored once
    assert late == [9, 10, 11, 12, 39]
    assert result.late_cycles == 5 and result.resyncs == 1
    assert result.max_overrun_ms == pytest.approx(140.0)
    assert [line["t"] for line in lines][:3] == [0.0, 0.01, 0.02]  # target time stays nominal
    # the 150 ms silence before cycle 39's goal write exceeded 80 % of the 100 ms watchdog: re-armed
    assert result.watchdog_rearms == 1 and lines[39]["watchdog_rearm"] == pytest.approx(150.0, abs=0.5)
    assert bus.watchdog == [100, 0, 100, 0]


def test_targets_are_clamped_and_rate_limited():
    wild = np.full(N, 9.0)  # far outside every joint's limits
    result, bus, _ = run_fake(provider=lambda t: wild, cycles=300, safety=SafetyConfig(ramp_s=0.0, max_speed=2.0))
    lo, hi = (np.array(v) for v in zip(*(j.tick_limits for j in CONFIG.joints)))
    goals = np.array(bus.goals[1:])  # (cycles, n) ticks
    assert np.all(goals >= lo) and np.all(goals <= hi)
    assert result.clamped_targets == 300 * N and result.out_of_limit_commands == 0
    step = np.abs(np.diff(CONFIG.ticks_to_rad(goals), axis=0))
    assert step.max() <= 2.0 * 0.01 + 2 * np.pi / 4096  # 2 rad/s at 100 Hz, plus rounding to a tick
    assert np.allclose(CONFIG.ticks_to_rad(goals[-1]), CONFIG.limits()[1], atol=2e-3)


def test_startup_ramp_begins_at_the_present_pose():
    result, bus, _ = run_fake(cycles=150, safety=SafetyConfig(ramp_s=1.0))
    start = CONFIG.ticks_to_rad(bus.goals[0])
    first = CONFIG.ticks_to_rad(bus.goals[1])
    assert np.abs(first - start).max() <= 0.002  # first command = present pose (ramp weight 0)
    gait = op3_stepping_gait(CONFIG)
    final = CONFIG.ticks_to_rad(bus.goals[-1])
    assert np.abs(final - gait(1.49)).max() <= 0.002  # after the ramp: the gait itself
    k = CONFIG.names.index("l_knee")
    assert gait(0.0)[k] == OP3_STANCE["l_knee"]


def test_hardware_alert_stops_in_the_same_cycle_naming_servo_and_bit(tmp_path):
    clock = FakeClock()
    bus = FakeBus(clock)
    k = CONFIG.names.index("r_knee")
    original = bus.read_state

    def read_state():
        if bus.reads == 31:  # the read of cycle 30
            bus.errors[k] = 0x80
        return original()

    bus.read_state = read_state
    bus.hw_status[13] = 0x20
    with open(tmp_path / "run.jsonl", "w") as log:
        loop = ControlLoop(bus, CONFIG, op3_stepping_gait(CONFIG), log=log, clock=clock, sleep=clock.sleep,
                           handle_signals=False)
        result = loop.run(cycles=100)
    lines = read_log(tmp_path / "run.jsonl")
    assert result.stopped_reason == "hardware_error" and result.cycles == 31 == len(lines)
    assert result.stop_detail == "servo ID 13 (r_knee): hardware alert at cycle 30: overload error (bit 5)"
    assert result.fault["servo_id"] == 13 and result.fault["bits"] == ["overload error (bit 5)"]
    assert lines[-1]["event"] == "hardware_error" and "command" not in lines[-1]
    assert len(bus.goals) == 31  # start-up goal + cycles 0..29; nothing sent in the faulting cycle
    assert bus.torque == [True, False]


def test_comm_errors_retry_then_safe_stop():
    flaky = {5: CommCorruptError("servo ID 3 (r_shoulder_roll): corrupt", 3, -3002)}
    result, bus, _ = run_fake(cycles=20, fail=lambda k: flaky.get(k))
    assert result.stopped_reason == "completed" and result.comm_retries == 1 and result.cycles == 20

    dead = CommTimeoutError("servo ID 7 (r_hip_yaw): no status packet for bulk read (COMM_RX_TIMEOUT)", 7, -3001)
    result, bus, _ = run_fake(cycles=20, fail=lambda k: dead if k >= 8 else None,
                              safety=SafetyConfig(retries=2))
    assert result.stopped_reason == "comm_failure" and result.cycles == 8
    assert result.stop_detail.endswith("gave up after 3 tries")
    assert result.fault == {"servo_id": 7, "joint": "r_hip_yaw", "result": -3001}
    assert bus.reads == 8 + 3 and bus.torque == [True, False] and not result.torque_on_at_exit

    result, bus, _ = run_fake(cycles=20, fail=lambda k: dead if k >= 8 else None,
                              safety=SafetyConfig(on_fault="hold"))
    assert result.torque_on_at_exit and bus.torque == [True] and bus.watchdog[-1] == 0
    assert np.array_equal(bus.goals[-1], bus.goals[-3])  # hold = the pose of the last good read


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_stop_the_loop_with_torque_off(sig):
    clock = FakeClock()
    bus = FakeBus(clock)
    before = signal.getsignal(sig)

    def provider(t):
        if t >= 0.05:
            os.kill(os.getpid(), sig)
        return np.zeros(N)

    loop = ControlLoop(bus, CONFIG, provider, clock=clock, sleep=clock.sleep)
    result = loop.run(cycles=100)
    assert result.stopped_reason == "signal"
    assert result.stop_detail == f"{signal.Signals(sig).name} received before cycle 6"
    assert bus.torque == [True, False]
    assert signal.getsignal(sig) is before  # handler restored


# ---- each injected fault against the emulator, through the real SDK -----------------------------
# pings (20 servos + the sub-controller), torque off, return delay reads + writes (21 each), wd, read, goal, torque, wd
STARTUP = 21 + 1 + 21 + 21 + 1 + 1 + 1 + 1 + 1


def run_emulated(tmp_path, faults, seconds=0.3, safety=SafetyConfig(ramp_s=0.2)):
    emu = emulator_for_config(CONFIG, faults=faults, wire_timing=False, return_delay=250)
    device = emu.start()
    log = tmp_path / "run.jsonl"
    try:
        out = deploy(CONFIG, device, seconds=seconds, rate_hz=100.0, log_path=str(log), safety=safety,
                     handle_signals=False)
    finally:
        emu.stop()
    assert not emu.running
    lines = read_log(log)
    assert len(lines) == out["log_lines"] == out["cycles"]  # a complete log, also when stopped
    return out, lines, emu


def test_no_fault_run_completes(tmp_path):
    out, lines, emu = run_emulated(tmp_path, None)
    assert out["stopped_reason"] == "completed" and out["cycles"] == 30
    assert out["out_of_limit_commands"] == 0 and out["comm_retries"] == 0
    assert not any(s.torque for s in emu.bus.servos.values())  # torque off on exit


def test_overload_stops_within_one_cycle_and_names_the_servo(tmp_path):
    after = STARTUP + 2 * 10 + 1  # during cycle 10's sync read
    out, lines, emu = run_emulated(tmp_path, f"overload:id=11:after={after}")
    assert out["stopped_reason"] == "hardware_error"
    assert out["fault"]["servo_id"] == 11 and out["fault"]["joint"] == "r_hip_pitch"
    assert out["stop_detail"] == "servo ID 11 (r_hip_pitch): hardware alert at cycle 10: overload error (bit 5)"
    assert out["cycles"] == 11 and lines[-1]["event"] == "hardware_error"
    assert all(v == 0 for v in lines[-2]["status"])  # the cycle before was clean
    assert not any(s.torque for s in emu.bus.servos.values())


def test_dropped_and_corrupt_replies_are_retried(tmp_path):
    out, lines, emu = run_emulated(tmp_path, f"drop:id=5:after={STARTUP + 6},corrupt:id=9:after={STARTUP + 12}")
    assert out["stopped_reason"] == "completed" and out["comm_retries"] >= 2
    errors = [e for line in lines for e in line.get("comm_errors", [])]
    # the two injected faults, in order (a loaded host may add a timeout of its own after them)
    assert [e for e in errors if "ID 5 " in e or "ID 9 " in e][:2] == ["servo ID 5 (r_elbow): no status packet for bulk read (COMM_RX_TIMEOUT)",
                      "servo ID 9 (r_hip_roll): corrupt status packet for bulk read (COMM_RX_CORRUPT)"]


def test_late_reply_is_retried(tmp_path):
    out, lines, emu = run_emulated(tmp_path, f"late:id=2:ms=150:after={STARTUP + 4}")
    # one retry; on a loaded host the rest of the late burst can push the retry past its timeout too
    assert out["stopped_reason"] == "completed" and 1 <= out["comm_retries"] <= 2
    assert "servo ID 2 (l_shoulder_pitch)" in [e for line in lines for e in line.get("comm_errors", [])][0]


def test_silent_servo_gives_a_safe_stop(tmp_path):
    out, lines, emu = run_emulated(tmp_path, f"silent:id=14:after={STARTUP + 10}")
    assert out["stopped_reason"] == "comm_failure"
    assert out["stop_detail"] == ("servo ID 14 (l_knee): no status packet for bulk read (COMM_RX_TIMEOUT); "
                                  "gave up after 3 tries")
    assert lines[-1]["event"] == "comm_failure" and len(lines[-1]["comm_errors"]) == 3
    assert not any(s.torque for i, s in emu.bus.servos.items() if i != 14)


def test_port_closing_is_reported(tmp_path):
    out, lines, emu = run_emulated(tmp_path, f"close:after={STARTUP + 8}")
    assert out["stopped_reason"] == "port_error" and out["stop_detail"].startswith("port /dev/pts/")
    assert emu.closed_by_fault


# ---- the CLI, wire timing on ---------------------------------------------------------------------
@pytest.mark.integration
def test_cli_emulate_and_deploy_with_wire_timing(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    emu = subprocess.Popen([sys.executable, "-m", "synergait", "emulate", "--robot", "servo_biped"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        device = emu.stdout.readline().strip()
        assert device.startswith("/dev/pts/")
        log = tmp_path / "run.jsonl"
        run = subprocess.run([sys.executable, "-m", "synergait", "deploy", "--robot", "servo_biped", "--port", device,
                              "--gait", "stepping", "--rate", "50", "--seconds", "1", "--log", str(log), "--json"],
                             capture_output=True, text=True, timeout=60, env=env)
        assert run.returncode == 0, run.stderr
        out = json.loads(run.stdout)
        assert out["cycles"] == 50 == out["log_lines"] == len(log.read_text().splitlines())
        assert out["out_of_limit_commands"] == 0 and out["stopped_reason"] == "completed"
        # 2 Mbps, bulk read of 20 servos + the sub-controller (115 + 449 bytes), goal sync write (114 bytes)
        assert out["read_instruction"] == "bulk read" and out["pipelined"] is True
        assert out["wire_min_ms"] == pytest.approx(3.39)
        assert out["wire_min_read_ms"] == pytest.approx(2.82)
        assert out["bus_capacity_hz"] == pytest.approx(295.0)
        assert 678 <= out["bytes_per_cycle"] < 678 + 40  # + start-up and shut-down packets spread over 50 cycles
        first = json.loads(log.read_text().splitlines()[0])
        assert first["gyro"] == [0.0, 0.0, 0.0] and first["rpy"] == [0.0, 0.0, 0.0]  # the IMU at rest, logged
    finally:
        emu.send_signal(signal.SIGINT)
        rc = emu.wait(timeout=10)
    assert rc == 0


def test_servo_alerting_before_start_is_never_torqued_on(tmp_path):
    out, lines, emu = run_emulated(tmp_path, "overload:id=20")
    assert out["stopped_reason"] == "hardware_error" and out["cycles"] == 0 and lines == []
    assert out["stop_detail"] == "servo ID 20 (head_tilt): hardware alert at start-up: overload error (bit 5)"
    assert not any(s.torque for s in emu.bus.servos.values())


def test_dict_provider_fills_missing_joints_with_the_last_target():
    calls = []

    def provider(t):
        calls.append(t)
        return {"l_knee": 1.0} if t < 0.1 else {"r_knee": -1.0}

    result, bus, _ = run_fake(provider=provider, cycles=40, safety=SafetyConfig(ramp_s=0.0, max_speed=100.0))
    final = CONFIG.ticks_to_rad(bus.goals[-1])
    assert final[CONFIG.names.index("l_knee")] == pytest.approx(1.0, abs=2e-3)
    assert final[CONFIG.names.index("r_knee")] == pytest.approx(-1.0, abs=2e-3)
    assert calls[:3] == [0.0, 0.01, 0.02]
    bad, bus, _ = run_fake(provider=lambda t: {"tail": 0.0}, cycles=3)
    assert bad.stopped_reason == "provider_error" and bus.torque == [True, False] and bad.log_lines == 1
    assert bad.stop_detail.startswith("target provider at cycle 0: ") and "unknown joint(s) tail" in bad.stop_detail
    held, bus, _ = run_fake(provider=hold_pose(CONFIG), cycles=5)
    assert held.stopped_reason == "completed" and bus.torque == [True, False]


# ---- gait choice and the twin's CLI options ------------------------------------------------------
def test_gait_choice_and_twin_report_needs_twin():
    from synergait.commands.hardware import DEFAULT_GAIT, GAITS, make_gait
    from synergait.hardware.errors import DeployError

    assert GAITS == ("cpg", "cpg-open", "stepping") and DEFAULT_GAIT == "cpg"
    q = make_gait(CONFIG, "stepping")(0.15)
    assert np.array_equal(q, op3_stepping_gait(CONFIG)(0.15))
    with pytest.raises(DeployError, match=r"unknown gait 'trot' \(known: cpg, cpg-open, stepping\)"):
        make_gait(CONFIG, "trot")
    bare = replace(CONFIG, subcontroller=None)
    with pytest.raises(DeployError, match=r"--gait cpg runs closed loop on the IMU of a sub-controller; the config "
                                          r"has no \[subcontroller\] \(use --gait cpg-open\)"):
        make_gait(bare, "cpg")
    run = subprocess.run([sys.executable, "-m", "synergait", "emulate", "--twin-report", "x.json"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 1 and run.stderr.strip() == "synergait: error: --twin-report needs --twin"


# ---- option checks at parse time, one-line errors --------------------------------------------------
@pytest.mark.parametrize("argv, message", [
    (["deploy", "--rate", "0"], "argument --rate: must be > 0 Hz, got 0"),
    (["deploy", "--rate", "nan"], "argument --rate: 'nan' is not a finite number"),
    (["deploy", "--seconds", "-5"], "argument --seconds: must be > 0, got -5"),
    (["deploy", "--max-speed", "-1"], "argument --max-speed: must be > 0 rad/s, got -1"),
    (["deploy", "--ramp", "-1"], "argument --ramp: must be >= 0, got -1"),
    (["deploy", "--retries", "-3"], "argument --retries: must be >= 0, got -3"),
    (["deploy", "--retries", "2.5"], "argument --retries: '2.5' is not an integer"),
    (["deploy", "--wait-port", "-1"], "argument --wait-port: must be >= 0, got -1"),
    (["deploy", "--rx-timeout-ms", "0"], "argument --rx-timeout-ms: must be > 0, got 0"),
    (["emulate", "--return-delay-us", "-2"], "argument --return-delay-us: must be >= 0, got -2"),
    (["emulate", "--imu-gyro-noise", "-0.1"], "argument --imu-gyro-noise: must be >= 0, got -0.1"),
    (["emulate", "--imu-acc-bias", "1,2"], "argument --imu-acc-bias: '1,2': give one number or three"),
    (["emulate", "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
])
def test_numeric_options_are_checked_at_parse_time(capsys, argv, message):
    from synergait.cli import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_rate_above_the_bus_capacity_is_refused_naming_option_and_capacity(capsys, tmp_path):
    from synergait.cli import main
    from synergait.hardware.driver import bus_capacity_hz

    assert bus_capacity_hz(CONFIG, "sync") == pytest.approx(2e6 / 10 / 678)  # 295 Hz
    assert bus_capacity_hz(CONFIG, "fast") == pytest.approx(2e6 / 10 / 539)  # 371 Hz
    assert main(["deploy", "--rate", "100000", "--port", str(tmp_path / "none")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["synergait: error: --rate 100000 Hz is above what the bus can carry: 295.0 Hz at most for 21 "
                   "devices at 2000000 bps with bulk read (678 bytes per cycle, return delay 0 us each; "
                   "--read-mode fast carries more)"]
    assert main(["deploy", "--rate", "300", "--read-mode", "fast", "--seconds", "0.1", "--wait-port", "0",
                 "--gait", "stepping", "--port", str(tmp_path / "none")]) == 1
    assert "does not exist" in capsys.readouterr().err  # 300 Hz passes the check in fast mode


def test_emulate_twin_report_into_a_missing_directory_is_refused_at_start(capsys, tmp_path):
    from synergait.cli import main

    target = tmp_path / "no" / "such" / "twin.json"
    assert main(["emulate", "--twin", "--twin-report", str(target)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"synergait: error: --twin-report {target}: directory {target.parent} does not exist"]


def test_deploy_errors_are_one_line(capsys, tmp_path):
    from synergait.cli import main

    bad = tmp_path / "robot.toml"
    bad.write_text(open(CONFIG.source).read().replace("[bus]\n", "[bus]\nspeed = 1\n"))
    assert main(["deploy", "--robot", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"synergait: error: {bad}: unknown key(s) speed in [bus]")
    assert main(["emulate", "--robot", "nope"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "robot 'nope': no such file and no shipped robot" in err[0]


def test_duration_bounds_the_cycle_count():
    """A loop that falls behind ends at its duration plus the tolerated lag, with fewer cycles."""
    clock = FakeClock()
    bus = FakeBus(clock, read_cost=lambda k: 0.012)  # every read takes 12 ms of a 10 ms period
    loop = ControlLoop(bus, CONFIG, hold_pose(CONFIG), rate_hz=100.0, clock=clock, sleep=clock.sleep,
                       handle_signals=False)
    result = loop.run(seconds=1.0)
    assert result.stopped_reason == "completed" and result.cycles < 100
    assert result.stop_detail == (f"ran {result.cycles} of 100 cycles: the 1.0 s duration (plus the tolerated lag of "
                                  "10 periods) was reached")
    assert result.duration_s <= 1.0 + 0.1 + 0.012 * 3  # never long: the bound, plus the cycle in flight
    clock2 = FakeClock()
    on_time = ControlLoop(FakeBus(clock2), CONFIG, hold_pose(CONFIG), rate_hz=100.0, clock=clock2,
                          sleep=clock2.sleep, handle_signals=False).run(seconds=1.0)
    assert on_time.cycles == 100 and on_time.rate_hz == pytest.approx(100.0)


# the tests that open a pseudo-terminal or start a subprocess are integration tests
for _name, _fn in list(globals().items()):
    if _name.startswith("test_") and callable(_fn) and not hasattr(_fn, "pytestmark"):
        _src = inspect.getsource(_fn)
        if any(k in _src for k in ("run_emulated(", "subprocess.", "emulator_for_config(")):
            globals()[_name] = pytest.mark.integration(_fn)
