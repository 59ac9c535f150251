"""Servo bus driver on ``dynamixel_sdk`` (PortHandler, PacketHandler 2.0, GroupSyncWrite, GroupSyncRead).

:class:`DynamixelDriver` is the real backend of the control loop's bus seam (:class:`BusBackend`): it
speaks to a serial port -- a USB adapter, or the emulator's pty -- through the unmodified SDK.

Per cycle: one sync read (or fast sync read) of present current, velocity and position
(addresses 126..135, 10 bytes) and one sync write of goal position (116, 4 bytes). The SDK's
``GroupSyncRead.rxPacket`` throws away each servo's error byte, so the driver sends the group's
instruction and then collects the status packets itself with ``PacketHandler.readRx`` -- which keeps
the error byte and with it the hardware alert bit (7). On an alert it reads Hardware Error Status (70).
"""

from __future__ import annotations

import termios
import time
from typing import NamedTuple, Protocol

import numpy as np
import serial

from synergait.angles import wrap
from synergait.hardware import control_table as ct
from synergait.hardware import protocol as P
from synergait.hardware.conversions import to_signed
from synergait.hardware.errors import (
    CommCorruptError, CommError, CommTimeoutError, PortError, ServoModelMismatchError, ServoStatusError,
)
from synergait.hardware.protocol import describe_error
from synergait.hardware.robot_config import RobotConfig

# SDK result codes (dynamixel_sdk.robotis_def)
COMM_SUCCESS = 0
COMM_PORT_BUSY = -1000
COMM_TX_FAIL = -1001
COMM_RX_TIMEOUT = -3001
COMM_RX_CORRUPT = -3002
RESULT_NAMES = {0: "COMM_SUCCESS", -1000: "COMM_PORT_BUSY", -1001: "COMM_TX_FAIL", -1002: "COMM_RX_FAIL",
                -2000: "COMM_TX_ERROR", -3000: "COMM_RX_WAITING", -3001: "COMM_RX_TIMEOUT",
                -3002: "COMM_RX_CORRUPT", -9000: "COMM_NOT_AVAILABLE"}


class ImuState(NamedTuple):
    """The sub-controller's IMU as read this cycle, robot frame (the board's x and y turned back, as the
    ROBOTIS framework's ``open_cr_module`` does): gyro [rad/s] (3,), acc [m/s^2] (3,), roll / pitch / yaw
    [rad] (3,) (0.1 deg resolution), ``raw`` the nine int16 registers, ``error`` its status error byte."""

    gyro: np.ndarray
    acc: np.ndarray
    rpy: np.ndarray
    raw: np.ndarray
    error: int = 0

    @property
    def quat(self) -> np.ndarray:
        """Orientation w x y z from roll, pitch, yaw (Z-Y-X)."""
        from synergait.hardware.emulator import rpy_to_quat

        return rpy_to_quat(*self.rpy)


def decode_imu(raw: bytes | np.ndarray, error: int = 0) -> ImuState:
    """The 18 bytes of :data:`~synergait.hardware.control_table.IMU_BLOCK` (gyro x y z, acc x y z, roll
    pitch yaw, int16 little endian) -> :class:`ImuState`."""
    b = np.asarray(bytearray(raw), dtype=np.uint8)
    if b.size != ct.IMU_BLOCK[1]:
        raise CommCorruptError(f"sub-controller IMU block: {b.size} bytes, expected {ct.IMU_BLOCK[1]}")
    v = b.view("<i2").astype(np.int64)  # (9,)
    board = np.array([-1.0, -1.0, 1.0])
    gyro = board * np.radians(v[0:3] / ct.GYRO_LSB_PER_DPS)
    acc = board * v[3:6] / ct.ACC_LSB_PER_G * 9.80665
    rpy = np.radians(v[6:9] / ct.RPY_LSB_PER_DEG)
    rpy[2] = wrap(rpy[2])  # yaw 0..360 deg -> -pi..pi
    return ImuState(gyro, acc, rpy, v, int(error))


class BusState(NamedTuple):
    """One read of the bus, arrays in the config's joint order, shape (n_joints,); ``imu`` the
    sub-controller's IMU (None without one)."""

    position: np.ndarray  # present position [ticks], int64
    velocity: np.ndarray  # present velocity [raw LSB, signed]
    current: np.ndarray  # present current [raw LSB, signed]
    errors: np.ndarray  # status error byte per servo (bit 7: hardware alert)
    imu: ImuState | None = None


READ_MODES = ("sync", "fast")


def read_instruction(config: RobotConfig, read_mode: str) -> str:
    """The instruction of the per-cycle read: sync / fast sync read of the servos, or -- with a
    sub-controller on the bus -- bulk / fast bulk read of the servos and the sub-controller together."""
    if config.subcontroller is None:
        return "sync read" if read_mode == "sync" else "fast sync read"
    return "bulk read" if read_mode == "sync" else "fast bulk read"


def cycle_bytes(config: RobotConfig, read_mode: str) -> tuple[int, int, int]:
    """Bytes on the wire per cycle: (read instruction, read replies, goal sync write)."""
    n = len(config.joints)
    L = ct.STATE_BLOCK[1]
    lengths = [L] * n
    if config.subcontroller is not None:
        lengths.append(ct.IMU_BLOCK[1])
        tx_read = 10 + 5 * len(lengths)  # header(4) id len(2) inst [id addr(2) len(2)]... crc(2)
    else:
        tx_read = 14 + n  # header(4) id len(2) inst addr(2) len(2) ids... crc(2)
    rx = 8 + sum(x + 4 for x in lengths) if read_mode == "fast" else sum(11 + x for x in lengths)
    tx_write = 14 + n * 5
    return tx_read, rx, tx_write


def cycle_wire_time(config: RobotConfig, read_mode: str = "sync") -> float:
    """Wire-time minimum [s] of one control cycle (the read, its replies with each device's return
    delay, and the goal sync write) at the configured baud rate, 10 bits per byte."""
    tx_read, rx, tx_write = cycle_bytes(config, read_mode)
    devices = len(config.joints) + (config.subcontroller is not None)
    return (tx_read + rx + tx_write) * 10.0 / config.baud_rate + devices * config.return_delay_us * 1e-6


def bus_capacity_hz(config: RobotConfig, read_mode: str = "sync") -> float:
    """The highest control rate [Hz] the bus can carry: 1 / :func:`cycle_wire_time`."""
    return 1.0 / cycle_wire_time(config, read_mode)


class BusBackend(Protocol):
    """The seam between the control loop and a servo bus (the driver, or a test's fake)."""

    def read_state(self) -> BusState: ...
    def write_goals(self, ticks: np.ndarray) -> None: ...
    def set_torque(self, on: bool) -> None: ...
    def set_watchdog(self, ms: int) -> None: ...
    def hardware_error(self, servo_id: int) -> int: ...
    def cycle_wire_time(self) -> float: ...


def _result_error(config: RobotConfig, servo_id: int | None, result: int, what: str) -> CommError:
    name = RESULT_NAMES.get(result, str(result))
    who = config.describe_servo(servo_id)
    if result == COMM_RX_TIMEOUT:
        return CommTimeoutError(f"{who}: no status packet for {what} ({name})", servo_id, result)
    if result == COMM_RX_CORRUPT:
        return CommCorruptError(f"{who}: corrupt status packet for {what} ({name})", servo_id, result)
    return CommError(f"{who}: {what} failed ({name})", servo_id, result)


class DynamixelDriver:
    """A Protocol 2.0 bus of the servos in ``config``, through ``dynamixel_sdk``.

    ``read_mode``: ``"sync"`` (one status packet per servo) or ``"fast"`` (fast sync read, one frame).
    ``rx_timeout_s``: how long the replies of the per-cycle read may take from its instruction
    (default 100 ms; None: the SDK's packet timeout, 2 x 16 ms USB latency timer + 2 ms + the bytes).
    A missing servo is then detected 100 ms after its read went out (3 tries: 0.3 s, then a safe stop;
    the bus watchdog stops the servos meanwhile), and a host or emulator stall shorter than that is
    no fault. ``read_block_s``: pyserial read timeout set on the SDK's port after opening. The SDK opens the
    port with timeout 0 and busy-waits for status packets, burning a core; a short blocking read
    lets it sleep in ``select`` until the bytes are there (a missing reply then times out up to
    ``read_block_s`` later than the SDK's own packet timeout). 0 keeps the SDK's busy wait.
    Counters ``bytes_tx`` / ``bytes_rx`` accumulate what crossed the wire.
    """

    def __init__(self, config: RobotConfig, port: str | None = None, *, read_mode: str = "sync",
                 read_block_s: float = 0.002, rx_timeout_s: float | None = 0.1):
        import dynamixel_sdk as sdk  # imported here so that the rest of the package does not need it

        if read_mode not in READ_MODES:
            raise ValueError(f"read_mode must be 'sync' or 'fast', got {read_mode!r}")
        self.sdk = sdk
        self.config = config
        self.port_name = port or config.port
        self.read_mode = read_mode
        self.read_block_s = read_block_s
        if rx_timeout_s is not None and not rx_timeout_s > 0:
            raise ValueError(f"rx_timeout_s must be positive, got {rx_timeout_s}")
        self.rx_timeout_s = rx_timeout_s
        self.ids = [j.servo_id for j in config.joints]
        self.index = {sid: k for k, sid in enumerate(self.ids)}
        self.n = len(self.ids)
        self.port = sdk.PortHandler(self.port_name)
        self.ph = sdk.PacketHandler(2.0)
        self.state_address, self.state_length = ct.STATE_BLOCK
        self._sync_read = sdk.GroupSyncRead(self.port, self.ph, self.state_address, self.state_length)
        for i in self.ids:
            self._sync_read.addParam(i)
        self.sub = config.subcontroller
        self._bulk_read = None
        if self.sub is not None:  # servos and the sub-controller in one bulk read
            self._bulk_read = sdk.GroupBulkRead(self.port, self.ph)
            for i in self.ids:
                self._bulk_read.addParam(i, self.state_address, self.state_length)
            self._bulk_read.addParam(self.sub.device_id, *ct.IMU_BLOCK)
        self.instruction = read_instruction(config, read_mode)
        self._goal_write = sdk.GroupSyncWrite(self.port, self.ph, ct.ADDR_GOAL_POSITION, 4)
        self._goal_params_added = False
        self.requested = False  # a read instruction sent, its replies not collected yet
        self.bytes_tx = 0
        self.bytes_rx = 0
        self.is_open = False
        self.return_delay_s = config.return_delay_us * 1e-6

    # -- port -------------------------------------------------------------------------------------
    def _port_call(self, fn, *args):
        try:
            return fn(*args)
        except (serial.SerialException, OSError, termios.error) as exc:
            self.port.is_using = False
            raise PortError(f"port {self.port_name}: {exc}") from exc

    def open(self) -> "DynamixelDriver":
        try:
            ok = self.port.openPort() and self.port.setBaudRate(self.config.baud_rate)
        except (serial.SerialException, OSError) as exc:
            raise PortError(f"port {self.port_name}: cannot open: {exc}") from exc
        if not ok:
            raise PortError(f"port {self.port_name}: cannot set baud rate {self.config.baud_rate}")
        self.port.ser.timeout = self.read_block_s
        self.is_open = True
        return self

    def close(self) -> None:
        if self.is_open:
            try:
                self.port.closePort()
            except (serial.SerialException, OSError):
                pass
            self.is_open = False

    def __enter__(self) -> "DynamixelDriver":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- unicast helpers --------------------------------------------------------------------------
    def _check(self, servo_id: int, result: int, error: int, what: str) -> None:
        if result != COMM_SUCCESS:
            raise _result_error(self.config, servo_id, result, what)
        if error & 0x7F:
            raise ServoStatusError(f"{self.config.describe_servo(servo_id)}: {what} answered "
                                   f"{describe_error(error)}", servo_id, error)

    def ping(self, servo_id: int) -> int:
        """Model number of ``servo_id``."""
        model, result, error = self._port_call(self.ph.ping, self.port, servo_id)
        self.bytes_tx += 10
        self.bytes_rx += 14 if result == COMM_SUCCESS else 0
        self._check(servo_id, result, error, "ping")
        return model

    def ping_all(self) -> dict[int, int]:
        """Ping every configured servo; the model number must match the config's model."""
        found = {}
        for j in self.config.joints:
            model = self.ping(j.servo_id)
            if model != j.model.model_number:
                raise ServoModelMismatchError(
                    f"{self.config.describe_servo(j.servo_id)}: model number {model}, config says "
                    f"{j.model.name} ({j.model.model_number})")
            found[j.servo_id] = model
        if self.sub is not None:
            model = self.ping(self.sub.device_id)
            if model != self.sub.model.model_number:
                raise ServoModelMismatchError(
                    f"sub-controller ID {self.sub.device_id}: model number {model:#06x}, config says "
                    f"{self.sub.model.name} ({self.sub.model.model_number:#06x})")
            found[self.sub.device_id] = model
        return found

    def write_byte(self, servo_id: int, address: int, value: int, what: str) -> int:
        """Unicast 1-byte write with status; returns the status error byte (alert bit included)."""
        self.cancel_request()
        result, error = self._port_call(self.ph.write1ByteTxRx, self.port, servo_id, address, value)
        self.bytes_tx += 13
        self.bytes_rx += 11 if result == COMM_SUCCESS else 0
        self._check(servo_id, result, error, what)
        return error

    def read_byte(self, servo_id: int, address: int, what: str) -> tuple[int, int]:
        self.cancel_request()
        value, result, error = self._port_call(self.ph.read1ByteTxRx, self.port, servo_id, address)
        self.bytes_tx += 14
        self.bytes_rx += 12 if result == COMM_SUCCESS else 0
        self._check(servo_id, result, error, what)
        return value, error

    def hardware_error(self, servo_id: int) -> int:
        """Hardware Error Status (70) of one servo."""
        value, _ = self.read_byte(servo_id, ct.ADDR_HARDWARE_ERROR, "read of hardware error status")
        return value

    def reboot(self, servo_id: int) -> None:
        result, error = self._port_call(self.ph.reboot, self.port, servo_id)
        self.bytes_tx += 10
        self._check(servo_id, result, error & 0x7F, "reboot")

    def configure(self) -> None:
        """Start-up settings with torque off: return delay time (EEPROM) and the watchdog cleared."""
        self.set_torque(False)
        delay = self.config.return_delay_us // 2
        for j in self.config.joints:
            value, _ = self.read_byte(j.servo_id, ct.ADDR_RETURN_DELAY, "read of return delay time")
            if value != delay:
                self.write_byte(j.servo_id, ct.ADDR_RETURN_DELAY, delay, "write of return delay time")
        if self.sub is not None:
            a = self.sub.model.field("return_delay_time").address
            value, _ = self.read_byte(self.sub.device_id, a, "read of the sub-controller's return delay time")
            if value != delay:
                self.write_byte(self.sub.device_id, a, delay, "write of the sub-controller's return delay time")
        self.set_watchdog(0)

    # -- group transfers (one instruction for all servos) ----------------------------------------
    def _sync_write(self, address: int, size: int, values) -> None:
        self.cancel_request()
        group = self.sdk.GroupSyncWrite(self.port, self.ph, address, size)
        for sid, v in zip(self.ids, values):
            group.addParam(sid, list(int(v & ((1 << (8 * size)) - 1)).to_bytes(size, "little")))
        result = self._port_call(group.txPacket)
        self.bytes_tx += 14 + self.n * (1 + size)
        if result != COMM_SUCCESS:
            raise _result_error(self.config, None, result, f"sync write of address {address}")

    def set_torque(self, on: bool) -> None:
        self._sync_write(ct.ADDR_TORQUE_ENABLE, 1, [1 if on else 0] * self.n)

    def set_watchdog(self, ms: int) -> None:
        """Bus watchdog (98) on every servo: ``ms`` rounded to 20 ms units, 0 clears it."""
        self._sync_write(ct.ADDR_BUS_WATCHDOG, 1, [int(round(ms / 20))] * self.n)

    def write_goals(self, ticks: np.ndarray) -> None:
        """Sync write of goal position, ``ticks`` (n_joints,) in joint order."""
        self.cancel_request()
        g = self._goal_write
        for sid, v in zip(self.ids, ticks):
            param = list(int(v & 0xFFFFFFFF).to_bytes(4, "little"))
            if self._goal_params_added:
                g.changeParam(sid, param)
            else:
                g.addParam(sid, param)
        self._goal_params_added = True
        result = self._port_call(g.txPacket)
        self.bytes_tx += 14 + self.n * 5
        if result != COMM_SUCCESS:
            raise _result_error(self.config, None, result, "sync write of goal position")

    def read_state(self) -> BusState:
        """Present current, velocity and position of every servo -- and, with a sub-controller, its IMU
        in the same bulk read (one read transaction per cycle). Raises CommError naming the device."""
        self.request_state()
        return self.collect_state()

    # pipelining (as the ROBOTIS framework does: the bulk read of the next cycle is sent right after
    # this cycle's goals, its replies arrive while the host sleeps, the next cycle collects them)
    def request_state(self) -> None:
        """Send the read instruction only (the replies stay in the input buffer for :meth:`collect_state`)."""
        what = self.instruction
        if self._bulk_read is not None:
            fn = self._bulk_read.fastBulkReadTxPacket if self.read_mode == "fast" else self._bulk_read.txPacket
            self.bytes_tx += 10 + 5 * (self.n + 1)
        else:
            fn = self._sync_read.fastSyncReadTxPacket if self.read_mode == "fast" else self._sync_read.txPacket
            self.bytes_tx += 14 + self.n
        result = self._port_call(fn)
        if result != COMM_SUCCESS:
            self.port.is_using = False
            raise _result_error(self.config, None, result, what)
        if self.rx_timeout_s is not None:  # replaces the SDK's 2 x 16 ms USB latency + 2 ms from now
            self.port.setPacketTimeoutMillis(self.rx_timeout_s * 1e3)
        self.requested = True

    def cancel_request(self) -> None:
        """Forget an outstanding read (its replies are flushed by the next transmission)."""
        if self.requested:
            self.requested = False
            self.port.is_using = False

    def collect_state(self) -> BusState:
        """The replies to the read :meth:`request_state` sent."""
        if not self.requested:
            raise CommError(f"{self.instruction}: collect without a request", None, None)
        self.requested = False
        try:
            if self._bulk_read is not None:
                return self._rx_bulk_fast() if self.read_mode == "fast" else self._rx_bulk()
            return self._rx_sync_fast() if self.read_mode == "fast" else self._rx_sync()
        finally:
            self.port.is_using = False

    def _rx_group(self, order: list[int], lengths: list[int], what: str) -> list[tuple[int, bytes]]:
        """The status packets of a sync or bulk read, in ``order``: ``[(error byte, data)]``.

        Reads the burst off the port and splits it with :class:`~synergait.hardware.protocol.StreamParser`
        (one pass, instead of the SDK's ``readRx`` per device: the same semantics -- packets of other IDs
        are skipped, the SDK's packet timeout set when the instruction went out applies, a bad CRC is a
        corrupt packet -- at a fraction of the host's CPU per cycle, which a loaded host pays in latency)."""
        parser = P.StreamParser()
        out: list[tuple[int, bytes]] = []
        want = sum(11 + n for n in lengths)
        k = 0
        while True:
            for item in parser.packets():
                sid = order[k]
                if isinstance(item, P.CrcError):
                    raise _result_error(self.config, sid, COMM_RX_CORRUPT, what) if sid in self.index \
                        else self._sub_error(COMM_RX_CORRUPT, what)
                if item.instruction != P.STATUS or item.servo_id != sid:
                    continue  # another device's packet (the SDK skips them too)
                out.append((item.error, item.params[:lengths[k]]))
                self.bytes_rx += len(item.raw)
                k += 1
                if k == len(order):
                    return out
            if self.port.isPacketTimeout():
                sid = order[k]
                result = COMM_RX_CORRUPT if parser.pending_start() else COMM_RX_TIMEOUT
                raise _result_error(self.config, sid, result, what) if sid in self.index \
                    else self._sub_error(result, what)
            chunk = self._port_call(self.port.readPort, max(11, want))
            if chunk:
                parser.feed(bytes(chunk))

    def _rx_sync(self) -> BusState:
        L = self.state_length
        replies = self._rx_group(self.ids, [L] * self.n, "sync read")
        raw = np.array([list(d) for _, d in replies], dtype=np.uint8).reshape(self.n, L)
        errors = np.array([e for e, _ in replies], dtype=np.int64)
        return self._decode(raw, errors)

    def _rx_sync_fast(self) -> BusState:
        L = self.state_length
        data, result, _ = self._port_call(self.ph.fastSyncReadRx, self.port, self.sdk.BROADCAST_ID,
                                          (L + 4) * self.n)
        if result != COMM_SUCCESS:
            raise _result_error(self.config, None, result, "fast sync read")
        self.bytes_rx += 8 + (L + 4) * self.n
        raw = np.zeros((self.n, L), dtype=np.uint8)
        errors = np.zeros(self.n, dtype=np.int64)
        index = {sid: k for k, sid in enumerate(self.ids)}
        seen = set()
        for slot in range(self.n):
            base = slot * (L + 4)
            error, sid = data[base], data[base + 1]
            if sid not in index or sid in seen:
                raise CommCorruptError(f"fast sync read: slot {slot} names servo ID {sid}, not one asked for",
                                       sid, COMM_RX_CORRUPT)
            seen.add(sid)
            raw[index[sid]] = data[base + 2: base + 2 + L]
            errors[index[sid]] = error
        return self._decode(raw, errors)

    def _rx_bulk(self) -> BusState:
        L = self.state_length
        order = list(self.ids) + [self.sub.device_id]
        replies = self._rx_group(order, [L] * self.n + [ct.IMU_BLOCK[1]], "bulk read")
        raw = np.array([list(d) for _, d in replies[:-1]], dtype=np.uint8).reshape(self.n, L)
        errors = np.array([e for e, _ in replies[:-1]], dtype=np.int64)
        error, data = replies[-1]
        return self._decode(raw, errors)._replace(imu=decode_imu(data, error))

    def _sub_error(self, result: int, what: str) -> CommError:
        name = RESULT_NAMES.get(result, str(result))
        who = f"sub-controller ID {self.sub.device_id} ({self.sub.model.name})"
        if result == COMM_RX_TIMEOUT:
            return CommTimeoutError(f"{who}: no status packet for {what} ({name})", self.sub.device_id, result)
        if result == COMM_RX_CORRUPT:
            return CommCorruptError(f"{who}: corrupt status packet for {what} ({name})", self.sub.device_id, result)
        return CommError(f"{who}: {what} failed ({name})", self.sub.device_id, result)

    def _rx_bulk_fast(self) -> BusState:
        L = self.state_length
        packet, result = self._port_call(self.ph.rxPacket, self.port, True)
        if result != COMM_SUCCESS:
            raise _result_error(self.config, None, result, "fast bulk read")
        lengths = [L] * self.n + [ct.IMU_BLOCK[1]]
        order = list(self.ids) + [self.sub.device_id]
        expected = 8 + sum(x + 4 for x in lengths)
        if len(packet) != expected:
            raise CommCorruptError(f"fast bulk read: frame of {len(packet)} bytes, expected {expected}", None,
                                   COMM_RX_CORRUPT)
        self.bytes_rx += expected
        raw = np.zeros((self.n, L), dtype=np.uint8)
        errors = np.zeros(self.n, dtype=np.int64)
        imu = None
        pos = 8
        for slot, (sid_expected, length) in enumerate(zip(order, lengths)):
            error, sid = packet[pos], packet[pos + 1]
            if sid != sid_expected:
                raise CommCorruptError(f"fast bulk read: slot {slot} names ID {sid}, expected {sid_expected}",
                                       sid, COMM_RX_CORRUPT)
            data = packet[pos + 2:pos + 2 + length]
            if slot < self.n:
                raw[slot] = data
                errors[slot] = error
            else:
                imu = decode_imu(bytes(data), error)
            pos += length + 4
        return self._decode(raw, errors)._replace(imu=imu)

    @staticmethod
    def _decode(raw: np.ndarray, errors: np.ndarray) -> BusState:
        # raw (n, 10): current(2) velocity(4) position(4), little endian
        r = raw.astype(np.int64)
        current = to_signed(r[:, 0] | (r[:, 1] << 8), 2)
        velocity = to_signed(r[:, 2] | (r[:, 3] << 8) | (r[:, 4] << 16) | (r[:, 5] << 24), 4)
        position = to_signed(r[:, 6] | (r[:, 7] << 8) | (r[:, 8] << 16) | (r[:, 9] << 24), 4)
        return BusState(position, velocity, current, errors)

    # -- wire time --------------------------------------------------------------------------------
    def cycle_wire_time(self) -> float:
        """Wire-time minimum [s] of one cycle (the read + the goal sync write) at the bus baud rate
        (:func:`cycle_wire_time`)."""
        return cycle_wire_time(self.config, self.read_mode)

    def read_wire_time(self) -> float:
        """Wire-time minimum [s] of the read alone: what the host must wait for (a sync write has
        no reply, so writing returns as soon as the bytes are queued)."""
        tx_read, rx, _ = cycle_bytes(self.config, self.read_mode)
        devices = self.n + (self.sub is not None)
        return (tx_read + rx) * 10.0 / self.config.baud_rate + devices * self.return_delay_s


def wait_for_port(path: str, timeout_s: float = 5.0) -> None:
    """Wait until a device path exists (an emulator started in another process)."""
    import os

    deadline = time.monotonic() + timeout_s
    while not os.path.exists(path):
        if time.monotonic() > deadline:
            raise PortError(f"port {path}: does not exist after {timeout_s} s")
        time.sleep(0.01)
