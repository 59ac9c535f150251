"""The Protocol 2.0 bus emulator: control table rules, broadcast rules, faults, and the real SDK on its pty."""

import inspect
import math
import sys
import threading
import time

import dynamixel_sdk as sdk
import numpy as np
import pytest
import serial

from synergait.hardware import protocol as P
from synergait.hardware.control_table import XL430_W250, XM430_W350
from synergait.hardware.emulator import ServoBusEmulator, build_bus, parse_faults
from synergait.hardware.errors import FaultSpecError, HardwareError


def ask(bus, raw, now=0.0):
    """Send raw instruction bytes to a ServoBus; decoded replies."""
    replies = bus.handle(P.decode(raw), now)
    return [P.decode(r.data) for r in replies]


# ---- logic, no pty -----------------------------------------------------------------------------
def test_ping_reports_model_and_broadcast_ping_answers_in_id_order():
    bus = build_bus({3: XM430_W350, 1: XL430_W250})
    (r,) = ask(bus, P.ping(3))
    assert (r.servo_id, r.error, P.from_le(r.params[:2])) == (3, 0, 1020)
    replies = ask(bus, P.ping(P.BROADCAST_ID))
    assert [(r.servo_id, P.from_le(r.params[:2])) for r in replies] == [(1, 1060), (3, 1020)]
    assert ask(bus, P.ping(9)) == []  # nobody there


def test_read_write_and_broadcast_write_gets_no_reply():
    bus = build_bus([1, 2])
    (r,) = ask(bus, P.write(1, 65, b"\x01"))
    assert r.error == 0 and bus.servos[1].get("led") == 1
    assert ask(bus, P.write(P.BROADCAST_ID, 65, b"\x01")) == []
    assert bus.servos[2].get("led") == 1
    (r,) = ask(bus, P.read(1, 132, 4))
    assert P.from_le(r.params) == 2048
    assert ask(bus, P.read(P.BROADCAST_ID, 132, 4)) == []


def test_eeprom_only_with_torque_off_and_access_rules():
    bus = build_bus([1])
    assert ask(bus, P.write(1, 11, b"\x04"))[0].error == 0  # operating mode, torque off
    assert ask(bus, P.write(1, 11, b"\x03"))[0].error == 0
    assert ask(bus, P.write(1, 64, b"\x01"))[0].error == 0  # torque on
    assert ask(bus, P.write(1, 11, b"\x04"))[0].error == P.ERR_ACCESS
    assert ask(bus, P.write(1, 132, P.le(5, 4)))[0].error == P.ERR_ACCESS  # read-only
    assert ask(bus, P.write(1, 116, b"\x00\x08"))[0].error == P.ERR_DATA_LENGTH  # half an item
    assert ask(bus, P.write(1, 11, b"\x02"))[0].error == P.ERR_ACCESS
    assert ask(bus, P.write(1, 64, b"\x00"))[0].error == 0
    assert ask(bus, P.write(1, 11, b"\x02"))[0].error == P.ERR_DATA_RANGE  # mode 2 does not exist


def test_goal_outside_position_limits_is_a_data_limit_error():
    bus = build_bus([1])
    servo = bus.servos[1]
    assert ask(bus, P.write(1, 52, P.le(1000, 4)))[0].error == 0  # min position limit
    assert ask(bus, P.write(1, 48, P.le(3000, 4)))[0].error == 0  # max position limit
    assert ask(bus, P.write(1, 116, P.le(999, 4)))[0].error == P.ERR_DATA_LIMIT
    assert ask(bus, P.write(1, 116, P.le(3001, 4)))[0].error == P.ERR_DATA_LIMIT
    assert ask(bus, P.write(1, 116, P.le(2500, 4)))[0].error == 0
    assert servo.get("goal_position") == 2500


def test_status_return_level_and_return_delay():
    bus = build_bus([1], return_delay=100)
    (r,) = bus.handle(P.decode(P.ping(1)), 0.0)
    assert r.return_delay_s == pytest.approx(200e-6)
    ask(bus, P.write(1, 68, b"\x01"))
    assert ask(bus, P.write(1, 65, b"\x01")) == []  # level 1: no reply to writes
    assert len(ask(bus, P.read(1, 65, 1))) == 1
    ask(bus, P.write(1, 68, b"\x00"))
    assert ask(bus, P.read(1, 65, 1)) == []  # level 0: ping only
    assert len(ask(bus, P.ping(1))) == 1


def test_reg_write_waits_for_action():
    bus = build_bus([1, 2])
    assert ask(bus, P.instruction_packet(1, P.REG_WRITE, P.le(65, 2) + b"\x01"))[0].error == 0
    assert bus.servos[1].get("led") == 0 and bus.servos[1].get("registered_instruction") == 1
    assert ask(bus, P.instruction_packet(P.BROADCAST_ID, P.ACTION)) == []
    assert bus.servos[1].get("led") == 1 and bus.servos[1].get("registered_instruction") == 0


def test_sync_and_bulk_transfers():
    bus = build_bus([1, 2, 3])
    assert ask(bus, P.sync_write(65, 1, {1: b"\x01", 3: b"\x01"})) == []
    assert [s.get("led") for s in bus.servos.values()] == [1, 0, 1]
    replies = ask(bus, P.sync_read(65, 1, [3, 1]))
    assert [(r.servo_id, r.params) for r in replies] == [(3, b"\x01"), (1, b"\x01")]
    bulk = bytes([2]) + P.le(132, 2) + P.le(4, 2) + bytes([1]) + P.le(65, 2) + P.le(1, 2)
    replies = ask(bus, P.instruction_packet(P.BROADCAST_ID, P.BULK_READ, bulk))
    assert [(r.servo_id, P.from_le(r.params)) for r in replies] == [(2, 2048), (1, 1)]
    (frame,) = bus.handle(P.decode(P.sync_read(132, 4, [1, 2], fast=True)), 0.0)
    slots = P.parse_fast_sync_read(frame.data, [4, 4])
    assert [(i, e, P.from_le(d)) for i, e, d in slots] == [(1, 0, 2048), (2, 0, 2048)]


def test_overload_fault_alerts_turns_torque_off_until_reboot():
    bus = build_bus([1, 2], faults="overload:id=2:after=2")
    ask(bus, P.write(2, 64, b"\x01"))  # packet 1
    (r,) = ask(bus, P.ping(2))  # packet 2: the fault fires
    assert r.error == P.ERR_ALERT
    servo = bus.servos[2]
    assert servo.get("hardware_error_status") == 1 << 5 and not servo.torque
    assert ask(bus, P.write(2, 64, b"\x01"))[0].error == P.ERR_ALERT | P.ERR_RESULT_FAIL
    assert ask(bus, P.ping(1))[0].error == 0  # the other servo is fine
    ask(bus, P.instruction_packet(2, P.REBOOT))
    assert ask(bus, P.ping(2))[0].error == 0 and servo.get("hardware_error_status") == 0


def test_bus_watchdog_stops_servo_and_blocks_goals_until_cleared():
    bus = build_bus([1])
    ask(bus, P.write(1, 64, b"\x01"), now=0.0)
    ask(bus, P.write(1, 98, b"\x05"), now=0.0)  # 100 ms
    ask(bus, P.write(1, 116, P.le(3000, 4)), now=0.05)
    bus.advance(0.10)  # 50 ms since the last packet: fine
    assert bus.servos[1].get("bus_watchdog") == 5
    bus.advance(0.16)  # 110 ms since the last packet: expired
    servo = bus.servos[1]
    assert servo.get("bus_watchdog") == -1
    assert servo.get("goal_position") == servo.get("present_position")
    assert ask(bus, P.write(1, 116, P.le(3000, 4)), now=0.17)[0].error == P.ERR_DATA_RANGE
    assert ask(bus, P.write(1, 98, b"\x00"), now=0.17)[0].error == 0
    assert ask(bus, P.write(1, 116, P.le(3000, 4)), now=0.17)[0].error == 0


def test_motion_model_moves_toward_goal_at_no_load_speed():
    bus = build_bus([1])
    ask(bus, P.write(1, 64, b"\x01"), now=0.0)
    ask(bus, P.write(1, 116, P.le(3048, 4)), now=0.0)
    bus.advance(0.1)
    servo = bus.servos[1]
    expected = 2048 + XM430_W350.no_load_speed_rad_s * 4096 / (2 * 3.141592653589793) * 0.1
    assert servo.get("present_position") == round(expected)
    assert servo.get("present_velocity") > 0


def test_twin_callback_sets_present_positions():
    calls = []

    def twin(dt, goals, torque):
        calls.append((round(dt, 3), dict(goals)))
        return {sid: goal - 7 for sid, goal in goals.items()}

    bus = build_bus([1, 2], twin=twin)
    ask(bus, P.write(1, 116, P.le(2100, 4)), now=0.0)
    ask(bus, P.ping(1), now=0.02)
    assert calls[-1] == (0.02, {1: 2100, 2: 2048})
    assert bus.servos[1].get("present_position") == 2093


def test_fault_spec_errors_name_the_item():
    assert [f.kind for f in parse_faults("drop:3,late:id=2:ms=80,close:t=1.5")] == ["drop", "late", "close"]
    with pytest.raises(FaultSpecError, match="unknown kind 'melt'"):
        parse_faults("melt:id=1")
    with pytest.raises(FaultSpecError, match=r"fault 'drop': needs a servo ID"):
        parse_faults("drop")
    with pytest.raises(FaultSpecError, match="field 'after' has a bad value 'x'"):
        parse_faults("silent:id=1:after=x")


# ---- the real SDK on the pty ---------------------------------------------------------------------
@pytest.fixture
def emulator(monkeypatch):
    import dynamixel_sdk.port_handler as port_handler

    # the SDK's packet timeout is 2 x LATENCY_TIMER (16 ms, the USB adapter's latency) + 2 ms; the
    # emulator's thread shares this process and a loaded CI host: give it 2 x 50 ms
    monkeypatch.setattr(port_handler, "LATENCY_TIMER", 50)
    emus = []

    def make(ids=range(1, 5), wire_timing=False, clock=None, **kw):
        ids = ids if isinstance(ids, dict) else list(ids)
        extra = {} if clock is None else {"clock": clock}
        emu = ServoBusEmulator(build_bus(ids, return_delay=0, **kw), wire_timing=wire_timing, **extra)
        emu.start()
        emus.append(emu)
        port = sdk.PortHandler(emu.device)
        assert port.openPort()
        emus.append(port)
        return emu, port, sdk.PacketHandler(2.0)

    # the SDK busy-waits for replies holding the GIL; a short switch interval lets the emulator's
    # thread in this same process answer within the SDK's packet timeout on a loaded machine
    interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    yield make
    sys.setswitchinterval(interval)
    for obj in reversed(emus):
        if isinstance(obj, sdk.PortHandler):
            obj.closePort()
        else:
            obj.stop()
            assert not obj.running


def test_sdk_ping_and_missing_id(emulator):
    emu, port, ph = emulator([1, 2])
    assert ph.ping(port, 2) == (1020, 0, 0)
    assert ph.ping(port, 7)[1] == sdk.COMM_RX_TIMEOUT


def test_sdk_sync_write_then_sync_read(emulator):
    emu, port, ph = emulator([1, 2, 3])
    write = sdk.GroupSyncWrite(port, ph, 116, 4)
    for sid, goal in ((1, 1000), (2, 3000), (3, 2048)):
        assert write.addParam(sid, list(P.le(goal, 4)))
    assert write.txPacket() == sdk.COMM_SUCCESS
    read = sdk.GroupSyncRead(port, ph, 116, 4)
    for sid in (1, 2, 3):
        read.addParam(sid)
    assert read.txRxPacket() == sdk.COMM_SUCCESS
    assert [read.getData(s, 116, 4) for s in (1, 2, 3)] == [1000, 3000, 2048]


def test_sdk_fast_sync_read(emulator):
    emu, port, ph = emulator([4, 5, 6])
    emu.servo(5).set("present_position", 1234)
    emu.servo(5).position = 1234.0
    read = sdk.GroupSyncRead(port, ph, 132, 4)
    for sid in (4, 5, 6):
        read.addParam(sid)
    assert read.fastSyncRead() == sdk.COMM_SUCCESS
    assert [read.getData(s, 132, 4) for s in (4, 5, 6)] == [2048, 1234, 2048]


def test_sdk_bulk_read_and_write(emulator):
    emu, port, ph = emulator([1, 2])
    bw = sdk.GroupBulkWrite(port, ph)
    assert bw.addParam(1, 65, 1, [1]) and bw.addParam(2, 116, 4, list(P.le(2222, 4)))
    assert bw.txPacket() == sdk.COMM_SUCCESS
    br = sdk.GroupBulkRead(port, ph)
    assert br.addParam(1, 65, 1) and br.addParam(2, 116, 4)
    assert br.txRxPacket() == sdk.COMM_SUCCESS
    assert (br.getData(1, 65, 1), br.getData(2, 116, 4)) == (1, 2222)


def test_sdk_sees_corrupt_and_dropped_replies(emulator):
    emu, port, ph = emulator([1, 2], faults="corrupt:id=2:count=1,drop:id=1:after=2:count=1")
    assert ph.ping(port, 2)[1] == sdk.COMM_RX_CORRUPT  # packet 1
    assert ph.ping(port, 2)[1] == sdk.COMM_SUCCESS  # count used up
    assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT  # packet 3: dropped
    assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS
    assert emu.bus.stats.faults_fired == ["corrupt:2@1", "drop:1@3"]


def test_sync_read_with_wire_timing_takes_at_least_the_wire_time(emulator):
    emu, port, ph = emulator(range(1, 21), wire_timing=True)
    read = sdk.GroupSyncRead(port, ph, 126, 10)
    for sid in range(1, 21):
        read.addParam(sid)
    assert read.txRxPacket() == sdk.COMM_SUCCESS  # warm up
    t0 = time.perf_counter()
    assert read.txRxPacket() == sdk.COMM_SUCCESS
    elapsed = time.perf_counter() - t0
    wire = (14 + 20 + 20 * (11 + 10)) * 10 / 1_000_000  # instruction + 20 status packets at 1 Mbps
    assert wire == pytest.approx(4.54e-3)
    assert elapsed >= wire


def test_port_close_fault_makes_the_device_vanish(emulator):
    emu, port, ph = emulator([1], faults="close:after=1")
    with pytest.raises(serial.SerialException, match="device disconnected"):
        ph.ping(port, 1)
    assert emu.stopped.wait(2.0)
    assert emu.closed_by_fault and not emu.running


def test_sdk_stuffing_end_to_end(emulator):
    emu, port, ph = emulator([1])
    value = -131073  # homing offset 0xFFFDFFFF: "FF FF FD" on the wire both ways
    assert P.le(value, 4) == b"\xff\xff\xfd\xff"
    assert ph.write4ByteTxRx(port, 1, 20, value & 0xFFFFFFFF) == (sdk.COMM_SUCCESS, 0)
    assert emu.servo(1).get("homing_offset") == value
    data, result, error = ph.read4ByteTxRx(port, 1, 20)
    assert (result, error, data) == (sdk.COMM_SUCCESS, 0, value & 0xFFFFFFFF)


def test_instruction_with_bad_crc_gets_a_crc_error_status(emulator):
    emu, port, ph = emulator([1])
    bad = bytearray(P.ping(1))
    bad[-1] ^= 0x55
    port.ser.write(bytes(bad))
    deadline = time.monotonic() + 1
    buf = b""
    while len(buf) < 11 and time.monotonic() < deadline:
        buf += port.ser.read(11 - len(buf))
    reply = P.decode(buf)
    assert (reply.servo_id, reply.error) == (1, P.ERR_CRC)
    assert emu.bus.stats.crc_errors == 1


# ---- fidelity (issue 14), through the SDK as users call it, on an injected bus clock -------------
class BusClock:
    """The emulator's injected clock: the bus time moves only when the test moves it."""

    def __init__(self, t=10.0):
        self.t = t
        self.lock = threading.Lock()

    def __call__(self):
        with self.lock:
            return self.t

    def advance(self, dt):
        with self.lock:
            self.t += dt


def test_sdk_id_change_refiles_the_servo(emulator):
    emu, port, ph = emulator([1, 3])
    assert ph.write1ByteTxRx(port, 3, 7, 9) == (sdk.COMM_SUCCESS, 0)  # ID (EEPROM, torque off)
    assert ph.ping(port, 9) == (1020, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT
    assert sorted(emu.bus.servos) == [1, 9] and emu.servo(9).id == 9
    found, result = ph.broadcastPing(port)
    assert result == sdk.COMM_SUCCESS and sorted(found) == [1, 9] and found[9][0] == 1020
    # reads and writes reach it under the new ID
    assert ph.write1ByteTxRx(port, 9, 65, 1) == (sdk.COMM_SUCCESS, 0)
    assert emu.servo(9).get("led") == 1


def test_sdk_clear_multi_turn_in_extended_position_mode(emulator):
    clock = BusClock()
    emu, port, ph = emulator([1], clock=clock)
    assert ph.write1ByteTxRx(port, 1, 11, 4) == (sdk.COMM_SUCCESS, 0)  # extended position mode
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, 116, 4734) == (sdk.COMM_SUCCESS, 0)
    clock.advance(2.0)  # 2686 ticks at the no-load speed (3140 ticks/s) take 0.86 s
    ph.read1ByteTxRx(port, 1, 122)  # a packet: the bus time moves to the new clock
    clock.advance(0.05)
    assert ph.read1ByteTxRx(port, 1, 122) == (0, sdk.COMM_SUCCESS, 0)  # at rest
    assert ph.read4ByteTxRx(port, 1, 132) == (4734, sdk.COMM_SUCCESS, 0)
    assert ph.clearMultiTurn(port, 1) == (sdk.COMM_SUCCESS, 0)
    present, result, _ = ph.read4ByteTxRx(port, 1, 132)
    assert result == sdk.COMM_SUCCESS and present == 4734 - 4096 and 0 <= present <= 4095
    assert ph.read4ByteTxRx(port, 1, 116)[0] == 638  # the goal moved with it: the horn stays
    clock.advance(0.5)
    assert ph.read4ByteTxRx(port, 1, 132)[0] == 638


def test_sdk_clear_multi_turn_while_moving_fails(emulator):
    clock = BusClock()
    emu, port, ph = emulator([1], clock=clock)
    ph.write1ByteTxRx(port, 1, 11, 4)
    ph.write1ByteTxRx(port, 1, 64, 1)
    ph.write4ByteTxRx(port, 1, 116, 9000)
    clock.advance(0.1)
    assert ph.read1ByteTxRx(port, 1, 122)[0] == 1
    assert ph.clearMultiTurn(port, 1) == (sdk.COMM_SUCCESS, P.ERR_RESULT_FAIL)


def test_sdk_indirect_address_mirrors_present_position_and_writes_land(emulator):
    clock = BusClock()
    emu, port, ph = emulator([1], clock=clock)
    # Indirect Address 1..4 (168..174) -> Present Position (132..135); 5..8 -> Goal Position (116..119)
    for k in range(4):
        assert ph.write2ByteTxRx(port, 1, 168 + 2 * k, 132 + k) == (sdk.COMM_SUCCESS, 0)
        assert ph.write2ByteTxRx(port, 1, 176 + 2 * k, 116 + k) == (sdk.COMM_SUCCESS, 0)
    # the second block: Indirect Address 29 (578) -> Moving (122), its data at 634
    assert ph.write2ByteTxRx(port, 1, 578, 122) == (sdk.COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 1, 224) == (2048, sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 1, 168, 140)[1] == P.ERR_ACCESS  # indirect addresses: torque off only
    assert ph.write4ByteTxRx(port, 1, 228, 2548) == (sdk.COMM_SUCCESS, 0)  # goal through indirect data
    assert emu.servo(1).get("goal_position") == 2548
    clock.advance(0.05)
    assert ph.read1ByteTxRx(port, 1, 634) == (1, sdk.COMM_SUCCESS, 0)  # moving, seen through 634
    present = ph.read4ByteTxRx(port, 1, 224)[0]
    assert present == ph.read4ByteTxRx(port, 1, 132)[0] == emu.servo(1).get("present_position")
    assert 2048 < present < 2548
    # the SDK's indirect-address example reads both in one go: data 1..4 and 5..8 -> 8 bytes
    data, result, _ = ph.readTxRx(port, 1, 224, 8)
    assert result == sdk.COMM_SUCCESS and P.from_le(bytes(data[4:])) == 2548
    # a write through indirect data obeys the target's rules: past the max position limit
    assert ph.write4ByteTxRx(port, 1, 228, 5000)[1] == P.ERR_DATA_LIMIT


def test_sdk_realtime_tick_advances_with_the_bus_clock(emulator):
    clock = BusClock()
    emu, port, ph = emulator([1], clock=clock)
    t0, result, _ = ph.read2ByteTxRx(port, 1, 120)
    assert result == sdk.COMM_SUCCESS
    clock.advance(0.250)
    assert ph.read2ByteTxRx(port, 1, 120)[0] == (t0 + 250) % 32768
    clock.advance(40.0)  # wraps at 32768 ms
    assert ph.read2ByteTxRx(port, 1, 120)[0] == (t0 + 40250) % 32768


def test_sdk_moving_goes_one_then_zero_with_in_position(emulator):
    clock = BusClock()
    emu, port, ph = emulator([1], clock=clock)
    assert ph.read1ByteTxRx(port, 1, 122)[0] == 0
    ph.write1ByteTxRx(port, 1, 64, 1)
    ph.write4ByteTxRx(port, 1, 116, 3048)  # 1000 ticks away: 0.32 s at the no-load speed
    clock.advance(0.1)
    assert ph.read1ByteTxRx(port, 1, 122)[0] == 1
    status = ph.read1ByteTxRx(port, 1, 123)[0]
    assert status & 0x01 == 0 and status & 0x02  # not in position, profile ongoing
    current = P.from_le(bytes(ph.readTxRx(port, 1, 126, 2)[0]))
    # unloaded: friction only, I = 0.05 N m / (4.1 N m / 2.3 A) = 28 mA = 10 LSB, not the 1193 LSB limit
    assert current == round(0.05 / (4.1 / 2.3) / 0.00269) == 10
    clock.advance(0.5)
    ph.read1ByteTxRx(port, 1, 122)
    clock.advance(0.05)
    assert ph.read1ByteTxRx(port, 1, 122)[0] == 0
    status = ph.read1ByteTxRx(port, 1, 123)[0]
    assert status & 0x01 == 1 and status & 0x02 == 0  # In-Position, profile done
    assert ph.read4ByteTxRx(port, 1, 132)[0] == 3048
    assert P.from_le(bytes(ph.readTxRx(port, 1, 126, 2)[0])) == 0  # at rest: no current


def test_sdk_opencr_subcontroller_answers_at_200_with_its_control_table(emulator):
    from synergait.hardware.control_table import OPENCR_OP3
    from synergait.hardware.emulator import ImuReading, quat_to_rpy, rpy_to_quat

    emu, port, ph = emulator({1: XM430_W350, 200: OPENCR_OP3}, baud=2_000_000)
    assert port.setBaudRate(2_000_000)
    assert ph.ping(port, 200) == (0x7400, sdk.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 200, 2) == (2, sdk.COMM_SUCCESS, 0)  # firmware version
    assert ph.read1ByteTxRx(port, 200, 3) == (200, sdk.COMM_SUCCESS, 0)  # its ID lives at 3
    sub = emu.servo(200)
    q = rpy_to_quat(0.1, -0.2, 2.0)
    assert quat_to_rpy(q) == pytest.approx((0.1, -0.2, 2.0))
    sub.update(ImuReading([0.5, -1.0, 0.25], [1.0, -2.0, 9.0], q))
    data, result, _ = ph.readTxRx(port, 200, 32, 18)
    assert result == sdk.COMM_SUCCESS
    regs = [int.from_bytes(bytes(data[i:i + 2]), "little", signed=True) for i in range(0, 18, 2)]
    dps = [math.degrees(w) for w in (0.5, -1.0, 0.25)]
    # board frame: robot x and y negated; 16.4 LSB per deg/s, 16384 LSB per g, 0.1 deg
    assert regs[:3] == [round(-dps[0] * 16.4), round(-dps[1] * 16.4), round(dps[2] * 16.4)]
    assert regs[3:6] == [round(-1.0 / 9.80665 * 16384), round(2.0 / 9.80665 * 16384), round(9.0 / 9.80665 * 16384)]
    assert regs[6:] == [round(math.degrees(0.1) * 10), round(math.degrees(-0.2) * 10), round(math.degrees(2.0) * 10)]
    # LEDs and buzzer are writable, the IMU registers read-only
    assert ph.write2ByteTxRx(port, 200, 26, 0x7C00) == (sdk.COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 200, 32, 5)[1] == P.ERR_ACCESS
    # one bulk read: the servo's state block and the IMU block
    bulk = sdk.GroupBulkRead(port, ph)
    assert bulk.addParam(1, 132, 4) and bulk.addParam(200, 32, 18)
    assert bulk.txRxPacket() == sdk.COMM_SUCCESS
    assert bulk.getData(1, 132, 4) == 2048 and bulk.getData(200, 42, 2) == round(9.0 / 9.80665 * 16384)


def test_imu_noise_and_bias_are_seeded_and_measured():
    from synergait.hardware.emulator import EmulatedSubController, ImuNoise, ImuReading

    still = ImuReading([0.0, 0.0, 0.0], [0.0, 0.0, 9.80665], [1.0, 0.0, 0.0, 0.0])
    noise = ImuNoise(gyro_std=0.02, gyro_bias=(0.05, 0.0, -0.05), acc_std=0.1)
    a = EmulatedSubController(noise=noise, seed=3)
    b = EmulatedSubController(noise=noise, seed=3)
    gx, gz, az = [], [], []
    for _ in range(2000):
        a.update(still)
        b.update(still)
        assert a.mem == b.mem  # same seed, same samples
        gx.append(-a.get("gyro_x") / 16.4)  # back to the robot frame, deg/s
        gz.append(a.get("gyro_z") / 16.4)
        az.append(a.get("acc_z") / 16384 * 9.80665)
    gx, gz, az = (np.array(v) for v in (gx, gz, az))
    assert np.mean(gx) == pytest.approx(math.degrees(0.05), abs=0.06)
    assert np.mean(gz) == pytest.approx(math.degrees(-0.05), abs=0.06)
    assert np.std(gx) == pytest.approx(math.degrees(0.02), rel=0.1)
    assert np.std(az) == pytest.approx(0.1, rel=0.1) and np.mean(az) == pytest.approx(9.80665, abs=0.01)
    with pytest.raises(HardwareError, match="IMU noise: gyro_std must be a finite number >= 0, got -1"):
        ImuNoise(gyro_std=-1)


# the tests that open a pseudo-terminal (the emulator fixture) are integration tests
for _name, _fn in list(globals().items()):
    if _name.startswith("test_") and "emulator" in inspect.signature(_fn).parameters:
        globals()[_name] = pytest.mark.integration(_fn)
