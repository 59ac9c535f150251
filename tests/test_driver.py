"""Driver on dynamixel_sdk against the emulator; conversions; robot config validation."""

import inspect
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from synergait.hardware import conversions as cv
from synergait.hardware.control_table import XL430_W250, XM430_W350, hardware_error_names, servo_model
from synergait.hardware.driver import DynamixelDriver, bus_capacity_hz, cycle_wire_time
from synergait.hardware.emulator import emulator_for_config
from synergait.hardware.errors import (
    CommError, CommTimeoutError, PortError, RobotConfigError, ServoModelMismatchError, UnknownServoModelError,
)
from synergait.hardware.robot_config import OP3_JOINTS, load_robot, parse_config

GOOD = {
    "robot": {"name": "two"},
    "bus": {"port": "/dev/null", "baud_rate": 1000000},
    "joints": {
        "a": {"id": 1, "direction": 1, "zero_offset": 10, "min": -1.0, "max": 1.0},
        "b": {"id": 2, "direction": -1, "zero_offset": -20, "min": -0.5, "max": 2.0},
    },
}


def config_with(**changes):
    import copy

    data = copy.deepcopy(GOOD)
    for joint, spec in changes.items():
        data["joints"][joint].update(spec)
    return data


# ---- conversions ---------------------------------------------------------------------------------
def test_position_conversion_center_offset_direction():
    assert cv.rad_to_ticks(0.0, XM430_W350) == 2048
    assert cv.rad_to_ticks(math.pi / 2, XM430_W350, zero_offset=10) == 2048 + 10 + 1024
    assert cv.rad_to_ticks(math.pi / 2, XM430_W350, zero_offset=10, direction=-1) == 2048 + 10 - 1024
    assert cv.ticks_to_rad(2048 + 10 - 1024, XM430_W350, 10, -1) == pytest.approx(math.pi / 2)
    q = np.linspace(-2.5, 2.5, 101)
    back = cv.ticks_to_rad(cv.rad_to_ticks(q, XM430_W350, -33, -1), XM430_W350, -33, -1)
    assert np.max(np.abs(back - q)) <= 0.5 * cv.rad_per_tick(XM430_W350) + 1e-12


def test_velocity_current_and_signed_conversions():
    assert cv.to_signed(0xFFFFFFFD, 4) == -3
    assert cv.to_signed(0x7FFF, 2) == 32767 and cv.to_signed(0x8000, 2) == -32768
    assert cv.velocity_to_rad_s(100, XM430_W350) == pytest.approx(100 * 0.229 * 2 * math.pi / 60)
    assert cv.rad_s_to_velocity(cv.velocity_to_rad_s(-57, XM430_W350), XM430_W350) == -57
    assert cv.current_to_amps(-1000, XM430_W350) == pytest.approx(-2.69)
    assert math.isnan(cv.current_to_amps(5, XL430_W250))
    assert hardware_error_names(0b100100) == ["overheating error (bit 2)", "overload error (bit 5)"]
    assert servo_model(1060) is XL430_W250 and servo_model("xm430-w350") is XM430_W350
    with pytest.raises(UnknownServoModelError, match="unknown servo model 'MX-28'"):
        servo_model("MX-28")


# ---- robot config --------------------------------------------------------------------------------
def test_shipped_servo_biped_has_the_20_op3_joints():
    config = load_robot("servo_biped")
    assert config.names == OP3_JOINTS and len(set(config.ids)) == 20
    assert config.baud_rate == 2_000_000 and config.watchdog_ms == 100 and config.rate_hz == 125.0
    assert config.subcontroller.device_id == 200 and config.subcontroller.model.model_number == 0x7400
    assert all(j.model is XM430_W350 for j in config.joints)
    knee = config.joint("r_knee")
    assert (knee.servo_id, knee.direction) == (13, -1)
    lo, hi = config.limits()
    ticks = config.rad_to_ticks(np.clip(np.zeros(20), lo, hi))
    assert np.allclose(config.ticks_to_rad(ticks), np.clip(np.zeros(20), lo, hi), atol=1e-3)


@pytest.mark.parametrize("change, message", [
    ({"b": {"id": 1}}, r"joint 'b': servo id 1 is already used by joint 'a'"),
    ({"a": {"direction": 2}}, r"joint 'a': direction must be 1 or -1, got 2"),
    ({"b": {"min": 2.0}}, r"joint 'b': min 2.0 must be below max 2.0"),
    ({"a": {"max": 4.0}}, r"joint 'a': limits \[-1.0, 4.0\] rad map to ticks \[1406, 4666\]"),
    ({"a": {"model": "MX-28"}}, r"joint 'a': unknown servo model 'MX-28'"),
    ({"b": {"speed": 3}}, r"joint 'b': unknown key\(s\) speed"),
    ({"a": {"id": 300}}, r"joint 'a': servo id 300 outside 0..252"),
    ({"b": {"zero_offset": 1.5}}, r"joint 'b': zero_offset must be an integer, got 1.5"),
])
def test_config_errors_name_the_joint(change, message):
    with pytest.raises(RobotConfigError, match=r"my.toml: " + message):
        parse_config(config_with(**change), "my.toml")


def test_config_missing_op3_joint_and_bad_toml(tmp_path):
    text = load_robot("servo_biped").source
    body = open(text).read().replace("[joints.l_knee]", "[joints.l_knee_typo]")
    bad = tmp_path / "robot.toml"
    bad.write_text(body)
    with pytest.raises(RobotConfigError, match=r"robot.toml: missing joint\(s\) l_knee"):
        load_robot(bad)
    bad.write_text("[bus\nport=1")
    with pytest.raises(RobotConfigError, match="robot.toml: not valid TOML"):
        load_robot(bad)


def test_the_20_joint_list_is_defined_once_and_matches_the_toml():
    from synergait.controllers.biped import JOINTS

    assert JOINTS is OP3_JOINTS and len(JOINTS) == 20
    assert load_robot("servo_biped").names == JOINTS
    import tomllib

    shipped = tomllib.loads(open(load_robot("servo_biped").source).read())
    assert tuple(shipped["joints"]) == JOINTS


@pytest.mark.parametrize("table, key, where", [
    ("bus", "baudrate", "in [bus]"), ("robot", "type", "in [robot]"), (None, "servos", "top-level key(s)"),
    ("subcontroller", "address", "in [subcontroller]"),
])
def test_config_unknown_keys_are_refused_naming_file_and_key(tmp_path, table, key, where):
    shipped = open(load_robot("servo_biped").source).read()
    if table is None:
        body = f"{key} = 3\n" + shipped
    else:
        body = shipped.replace(f"[{table}]\n", f"[{table}]\n{key} = 3\n", 1)
    bad = tmp_path / "robot.toml"
    bad.write_text(body)
    message = f"unknown top-level key(s) {key}" if table is None else f"unknown key(s) {key} {where}"
    with pytest.raises(RobotConfigError, match=re.escape(f"{bad}: {message}")):
        load_robot(bad)


def test_config_kind_binary_and_missing_files(tmp_path):
    shipped = open(load_robot("servo_biped").source).read()
    bad = tmp_path / "robot.toml"
    bad.write_text(shipped.replace('kind = "op3"', 'kind = "nao"'))
    with pytest.raises(RobotConfigError, match=re.escape(f"{bad}: [robot] kind 'nao' is not supported "
                                                         "(known: op3, generic")):
        load_robot(bad)
    bad.write_text(shipped.replace('kind = "op3"', 'kind = "generic"').replace("[joints.head_pan]", "[joints.eye]"))
    assert load_robot(bad).kind == "generic" and "eye" in load_robot(bad).names  # generic: any joints
    bad.write_text(shipped + "\n[joints.tail]\nid = 42\nmin = -1.0\nmax = 1.0\n")
    with pytest.raises(RobotConfigError, match=r"joint\(s\) tail are not OP3 joints"):
        load_robot(bad)
    bad.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe")
    with pytest.raises(RobotConfigError, match=re.escape(f"{bad}: not a text file (not UTF-8 at byte 0)")):
        load_robot(bad)
    bad.write_bytes(b"[bus]\x00port = 1")
    with pytest.raises(RobotConfigError, match=re.escape(f"{bad}: not a text file (NUL bytes)")):
        load_robot(bad)
    with pytest.raises(RobotConfigError, match=r"robot 'nope': no such file and no shipped robot of that name"):
        load_robot("nope")
    bad.write_text(shipped.replace('model = "OpenCR-OP3"', 'model = "XM430-W350"'))
    with pytest.raises(RobotConfigError, match=r"\[subcontroller\]: model XM430-W350 is a servo"):
        load_robot(bad)
    bad.write_text(shipped.replace("id = 200", "id = 13"))
    with pytest.raises(RobotConfigError, match=r"\[subcontroller\] id 13 is already used by joint 'r_knee'"):
        load_robot(bad)


# ---- driver against the emulator -----------------------------------------------------------------
@pytest.fixture
def biped(monkeypatch):
    import dynamixel_sdk.port_handler as port_handler

    monkeypatch.setattr(port_handler, "LATENCY_TIMER", 50)  # slack for the in-process emulator on a loaded host
    config = load_robot("servo_biped")
    emu = emulator_for_config(config, wire_timing=False, return_delay=250)
    emu.start()
    driver = DynamixelDriver(config, emu.device)
    driver.open()
    yield config, emu, driver
    driver.close()
    emu.stop()
    assert not emu.running


def test_driver_pings_configures_and_reads_signed_state(biped):
    config, emu, driver = biped
    assert driver.ping_all() == {**{sid: 1020 for sid in config.ids}, 200: 0x7400}
    driver.configure()
    assert {emu.servo(s).get("return_delay_time") for s in config.ids} == {0}
    servo = emu.servo(config.joint("l_knee").servo_id)
    servo.set("torque_enable", 1)
    servo.set("goal_position", servo.get("present_position") - 500)  # moving down: negative readings
    driver.read_state()
    state = driver.read_state()
    k = config.names.index("l_knee")
    assert state.velocity[k] == servo.get("present_velocity") < 0
    assert state.current[k] == servo.get("present_current") < 0
    expected = [emu.servo(s).get("present_position") for s in config.ids]
    assert state.position.tolist() == expected
    assert not state.errors.any()
    servo.set("torque_enable", 0)
    driver.close()  # one port per driver: the fast one opens the device afresh
    with DynamixelDriver(config, emu.device, read_mode="fast") as fast:
        fs = fast.read_state()
    assert fs.position.tolist() == [emu.servo(s).get("present_position") for s in config.ids]
    assert fs.velocity[k] == 0
    # the IMU came in the same bulk read: level and still, 1 g up (16384 LSB), in both read modes
    for imu in (state.imu, fs.imu):
        assert imu.raw.tolist() == [0, 0, 0, 0, 0, 16384, 0, 0, 0]
        assert imu.acc[2] == pytest.approx(9.80665) and not imu.gyro.any() and not imu.rpy.any()


def test_driver_writes_goals_torque_and_watchdog(biped):
    config, emu, driver = biped
    goals = np.array([j.to_ticks(0.02) for j in config.joints])
    driver.write_goals(goals)
    driver.write_goals(goals + 1)  # second cycle: changeParam path
    driver.ping(config.ids[0])  # a round trip: the emulator has handled the writes before it
    assert [emu.servo(s).get("goal_position") for s in config.ids] == (goals + 1).tolist()
    driver.set_torque(True)
    driver.set_watchdog(100)
    driver.ping(config.ids[0])
    assert all(emu.servo(s).torque and emu.servo(s).get("bus_watchdog") == 5 for s in config.ids)
    driver.set_watchdog(0)
    driver.set_torque(False)
    driver.ping(config.ids[0])
    assert not any(emu.servo(s).torque for s in config.ids)


def test_driver_reads_hardware_error_after_alert(biped):
    config, emu, driver = biped
    sid = config.joint("r_hip_pitch").servo_id
    emu.servo(sid).raise_hardware_error(5)
    state = driver.read_state()
    k = config.names.index("r_hip_pitch")
    assert state.errors[k] == 0x80 and np.count_nonzero(state.errors) == 1
    assert driver.hardware_error(sid) == 0x20


def test_driver_errors_name_servo_and_joint(biped):
    config, emu, driver = biped
    emu.servo(13).silent = True
    with pytest.raises(CommTimeoutError, match=r"servo ID 13 \(r_knee\): no status packet for bulk read"):
        driver.read_state()
    emu.servo(13).silent = False
    emu.servo(14).model = XL430_W250
    emu.servo(14).set("model_number", 1060)
    with pytest.raises(ServoModelMismatchError, match=r"servo ID 14 \(l_knee\): model number 1060, config says "
                                                      r"XM430-W350 \(1020\)"):
        driver.ping_all()
    emu.stop()
    with pytest.raises(PortError, match="port /dev/pts/"):
        for _ in range(3):
            driver.read_state()


def test_driver_cannot_open_missing_port():
    config = load_robot("servo_biped", port="/nonexistent/ttyUSB9")
    with pytest.raises(PortError, match="port /nonexistent/ttyUSB9: cannot open"):
        DynamixelDriver(config).open()


def test_wire_time_minimum_of_a_cycle():
    config = load_robot("servo_biped")
    driver = DynamixelDriver(config, "/dev/null")
    # 2 Mbps; bulk read of 20 servos (10 bytes) + the sub-controller (18 bytes): 10 + 21 x 5 = 115-byte
    # instruction, 20 x 21 + 29 bytes of status; sync write: 14 + 20 x 5 bytes
    assert driver.cycle_wire_time() == pytest.approx((115 + 449 + 114) * 10 / 2e6)
    assert driver.read_wire_time() == pytest.approx((115 + 449) * 10 / 2e6)
    fast = DynamixelDriver(config, "/dev/null", read_mode="fast")
    assert fast.read_wire_time() == pytest.approx((115 + 8 + 20 * 14 + 22) * 10 / 2e6)
    assert bus_capacity_hz(config, "sync") == pytest.approx(2e6 / 10 / (115 + 449 + 114))
    # without the sub-controller: the sync read of the servos alone
    bare = replace(config, subcontroller=None)
    assert cycle_wire_time(bare, "sync") == pytest.approx((34 + 420 + 114) * 10 / 2e6)


def test_one_read_transaction_per_cycle_carries_the_imu(biped):
    config, emu, driver = biped
    driver.ping_all()
    driver.configure()
    before = dict(emu.bus.stats.by_instruction)
    for _ in range(5):
        state = driver.read_state()
        assert state.imu is not None and state.imu.acc[2] == pytest.approx(9.80665)
    after = emu.bus.stats.by_instruction
    grew = {k: after.get(k, 0) - before.get(k, 0) for k in after if after.get(k, 0) != before.get(k, 0)}
    reads = {k: v for k, v in grew.items() if "read" in k or k == "ping"}
    assert reads == {"bulk_read": 5}  # no separate read of the sub-controller
    # pipelined: the instruction goes out first, the replies are collected later
    driver.request_state()
    assert driver.requested
    assert driver.collect_state().imu is not None and not driver.requested
    with pytest.raises(CommError, match="bulk read: collect without a request"):
        driver.collect_state()


# the tests that open a pseudo-terminal (the biped fixture) are integration tests
for _name, _fn in list(globals().items()):
    if _name.startswith("test_") and "biped" in inspect.signature(_fn).parameters:
        globals()[_name] = pytest.mark.integration(_fn)
