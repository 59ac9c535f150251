"""A Dynamixel Protocol 2.0 servo bus emulated at byte level on a pseudo-terminal pair.

The real ``dynamixel_sdk`` and ``pyserial`` open the slave end (``emulator.device``) unmodified; the
emulator thread reads instruction packets from the master end and answers with status packets.

Two layers:

* :class:`ServoBus` -- transport-free logic: one :class:`EmulatedServo` (control table image of its
  model, torque, hardware error, bus watchdog, a simple motion model or a *twin* callback) per ID;
  ``handle(packet, now)`` returns the replies. Pure Python, testable without a pty.
* :class:`ServoBusEmulator` -- the pty server: stream parsing, wire timing at the bus baud rate
  (10 bits per byte, the instruction's own wire time, each servo's return delay, each reply's wire
  time, sleeping to absolute deadlines), fault injection, clean start/stop.

Faults (``parse_faults("overload:id=11:after=300,drop:id=3")``) -- comma separated, fields ``:``
separated, the first the kind, then ``key=value`` (a bare number is the servo ID):

=========  ==========================================================================================
drop       the servo's next ``count`` replies are not sent (``count=0``: all; ``p=``: probability)
corrupt    the next ``count`` replies go out with a broken CRC
late       the next ``count`` replies are delayed by ``ms`` milliseconds (default 50)
silent     from the trigger on the servo neither acts on nor answers anything
overload   Hardware Error Status bit 5 (``hwerror`` with ``bit=N`` for others); torque switches off,
           every later status carries the alert bit, only a reboot clears it
close      the emulator closes the port (the host sees the device vanish)
=========  ==========================================================================================

Triggers: ``after=N`` (from the N-th instruction packet the bus receives on, counting from 1) and/or
``t=S`` (seconds since the first packet; checked as packets arrive); default immediately. A fault on
a fast sync read member hits the whole single frame. Randomness (``p``) comes from ``seed``.

Twin hook: ``twin(dt, goals, torque) -> presents`` replaces the built-in motion model (goal approached
at the profile velocity or the no-load speed). ``presents`` maps servo ID -> present position
[ticks], or -> a :class:`TwinReading` (position [ticks], velocity [LSB], current [LSB]) when the twin
also knows velocity and current (otherwise velocity is the position's finite difference and current
the built-in proportional stand-in). It is called in the emulator thread, under the emulator's lock,
each time the bus clock advances (every packet, and every ``poll_s`` when idle): the twin runs in
lock-step with the bus clock. ``synergait.hardware.twin.ServoTwin`` (MuJoCo) plugs in here for
``synergait emulate --twin``.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Callable, Iterable, NamedTuple

import numpy as np

from synergait.hardware import protocol as P
from synergait.hardware.control_table import (
    BAUD_RATES, EEPROM, HW_OVERLOAD, MODE_CURRENT_POSITION, MODE_EXTENDED_POSITION, MODE_POSITION,
    XM430_W350, ServoModel, baud_index,
)
from synergait.hardware.errors import FaultSpecError, HardwareError

class TwinReading(NamedTuple):
    """What a twin reports for one servo: present position [ticks] (continuous), velocity and current
    [raw LSB of the servo model, signed]; ``current`` None for models without current sensing."""

    position: float
    velocity: float
    current: float | None = None


#: twin(dt [s], goals {id: goal ticks}, torque {id: bool}) -> {id: present ticks | TwinReading}
TwinFn = Callable[[float, dict[int, int], dict[int, bool]], dict[int, "int | float | TwinReading"]]

FAULT_KINDS = ("drop", "corrupt", "late", "silent", "overload", "hwerror", "close")


@dataclass
class Fault:
    kind: str
    servo_id: int | None = None
    after: int = 0
    t: float | None = None
    count: int = 1
    p: float = 1.0
    ms: float = 50.0
    bit: int = HW_OVERLOAD
    used: int = 0
    fired_at_packet: int | None = None

    def armed(self, packets: int, elapsed: float | None) -> bool:
        if packets < self.after:
            return False
        if self.t is not None and (elapsed is None or elapsed < self.t):
            return False
        return True

    def exhausted(self) -> bool:
        return self.count > 0 and self.used >= self.count


def parse_faults(spec: str | None) -> list[Fault]:
    """Parse a ``--faults`` string (see the module docstring)."""
    faults: list[Fault] = []
    if not spec:
        return faults
    for item in spec.split(","):
        item = item.strip()
        if not item:
            continue
        parts = item.split(":")
        kind = parts[0].strip().lower()
        if kind not in FAULT_KINDS:
            raise FaultSpecError(f"fault {item!r}: unknown kind {kind!r} (known: {', '.join(FAULT_KINDS)})")
        fault = Fault(kind)
        for part in parts[1:]:
            part = part.strip()
            key, sep, value = part.partition("=")
            if not sep:
                key, value = "id", part
            key = key.strip().lower()
            try:
                if key == "id":
                    fault.servo_id = int(value)
                elif key in ("after", "count", "bit"):
                    setattr(fault, key, int(value))
                elif key in ("t", "p", "ms"):
                    setattr(fault, key, float(value))
                else:
                    raise FaultSpecError(f"fault {item!r}: unknown field {key!r} (id, after, t, count, p, ms, bit)")
            except ValueError:
                raise FaultSpecError(f"fault {item!r}: field {key!r} has a bad value {value!r}") from None
        if kind != "close" and fault.servo_id is None:
            raise FaultSpecError(f"fault {item!r}: needs a servo ID (e.g. {kind}:id=3)")
        if kind == "overload":
            fault.bit = HW_OVERLOAD
        if not 0 <= fault.bit <= 7:
            raise FaultSpecError(f"fault {item!r}: bit {fault.bit} outside 0..7")
        if not 0.0 <= fault.p <= 1.0:
            raise FaultSpecError(f"fault {item!r}: probability {fault.p} outside 0..1")
        faults.append(fault)
    return faults


class EmulatedServo:
    """One servo: control table image, motion model, hardware error and watchdog state."""

    def __init__(self, servo_id: int, model: ServoModel = XM430_W350, *, baud: int = 1_000_000,
                 return_delay: int | None = None, present: int | None = None):
        self.model = model
        self._slots: dict[str, tuple[int, int, bool, int]] = {}
        self.mem = model.defaults()
        self.factory = bytes(self.mem)
        self._set("id", servo_id)
        self._set("baud_rate", baud_index(baud))
        if return_delay is not None:
            self._set("return_delay_time", return_delay)
        start = model.center if present is None else int(present)
        self.position = float(start)  # ticks, continuous
        self._set("present_position", start)
        self._set("goal_position", start)
        self.velocity_raw = 0.0
        self.pending: tuple[int, bytes] | None = None  # reg write
        self.watchdog_tripped = False
        self.last_comm: float | None = None
        self.silent = False

    # -- raw table access -------------------------------------------------------------------------
    def get(self, name: str) -> int:
        a, e, signed, _ = self._slot(name)
        return int.from_bytes(self.mem[a:e], "little", signed=signed)

    def _set(self, name: str, value: int) -> None:
        a, e, _, mask = self._slot(name)
        self.mem[a:e] = (int(value) & mask).to_bytes(e - a, "little")

    def _slot(self, name: str) -> tuple[int, int, bool, int]:
        slot = self._slots.get(name)
        if slot is None:
            f = self.model.field(name)
            slot = (f.address, f.end, f.signed, (1 << (8 * f.size)) - 1)
            self._slots[name] = slot
        return slot

    @property
    def id(self) -> int:
        return self.mem[7]

    @property
    def torque(self) -> bool:
        return self.mem[64] == 1

    @property
    def hardware_error(self) -> int:
        return self.mem[70]

    def error_byte(self, error: int = 0) -> int:
        return error | (P.ERR_ALERT if self.hardware_error else 0)

    # -- behaviour --------------------------------------------------------------------------------
    def raise_hardware_error(self, bit: int) -> None:
        self.mem[70] |= 1 << bit
        self.mem[64] = 0

    def reboot(self) -> None:
        """RAM back to defaults (hardware error cleared, torque off); EEPROM kept."""
        fresh = self.model.defaults()
        for f in self.model.fields:
            if f.area != EEPROM:
                self.mem[f.address:f.end] = fresh[f.address:f.end]
        pos = int(round(self.position))
        self._set("present_position", pos)
        self._set("goal_position", pos)
        self.watchdog_tripped = False
        self.pending = None
        self.velocity_raw = 0.0

    def factory_reset(self, option: int) -> None:
        keep_id, keep_baud = self.mem[7], self.mem[8]
        self.mem[:] = self.factory
        self.mem[7] = 1 if option == 0xFF else keep_id
        if option == 0x02:
            self.mem[8] = keep_baud
        self.reboot()

    def touch(self, now: float) -> None:
        """A packet for this servo arrived: feed the bus watchdog."""
        self.last_comm = now

    def check_watchdog(self, now: float) -> None:
        value = self.get("bus_watchdog")
        if value > 0 and self.torque and self.last_comm is not None and now - self.last_comm > value * 0.020:
            self.watchdog_tripped = True
            self._set("bus_watchdog", -1)
            self._set("goal_position", int(round(self.position)))

    def position_limits(self) -> tuple[int, int]:
        mode = self.mem[11]
        if mode == MODE_POSITION:
            return self.get("min_position_limit"), self.get("max_position_limit")
        if mode in (MODE_EXTENDED_POSITION, MODE_CURRENT_POSITION):
            return -1048575, 1048575
        return -(1 << 31), (1 << 31) - 1

    def step(self, dt: float, present: "int | float | TwinReading | None" = None) -> None:
        """Advance the motion by ``dt`` seconds; ``present`` (ticks, or a :class:`TwinReading`) comes
        from a twin if given."""
        if dt <= 0:
            return
        if isinstance(present, TwinReading):
            self._twin_reading(present)
            return
        if present is None and not self.torque and self.velocity_raw == 0.0:
            return  # at rest, nothing changes
        old = self.position
        if present is not None:
            self.position = float(present)
        elif self.torque:
            goal = self.get("goal_position")
            speed = self.get("profile_velocity")
            if speed <= 0:
                speed_ticks = self.model.no_load_speed_rad_s * self.model.ticks_per_rev / (2 * np.pi)
            else:
                speed_ticks = speed * self.model.velocity_unit_rpm / 60.0 * self.model.ticks_per_rev
            max_move = speed_ticks * dt
            err = goal - self.position
            self.position += max(-max_move, min(max_move, err))
        moved = self.position - old
        rpm = moved / dt / self.model.ticks_per_rev * 60.0
        self.velocity_raw = rpm / self.model.velocity_unit_rpm
        self._set("present_position", int(round(self.position)))
        self._set("present_velocity", int(round(self.velocity_raw)))
        if self.model.current_unit_a is not None:
            err = (self.get("goal_position") - self.position) if self.torque else 0.0
            limit = self.get("current_limit")
            self._set("present_current", int(max(-limit, min(limit, 3.0 * err))))
        self._set("moving", 1 if abs(self.velocity_raw) > 0.5 else 0)

    def _twin_reading(self, r: TwinReading) -> None:
        self.position = float(r.position)
        self.velocity_raw = float(r.velocity)
        self._set("present_position", int(round(self.position)))
        self._set("present_velocity", int(round(self.velocity_raw)))
        if self.model.current_unit_a is not None and r.current is not None:
            limit = self.get("current_limit")
            self._set("present_current", int(round(max(-limit, min(limit, r.current)))))
        self._set("moving", 1 if abs(self.velocity_raw) > 0.5 else 0)

    # -- instructions -----------------------------------------------------------------------------
    def read(self, address: int, length: int) -> tuple[int, bytes]:
        if length <= 0 or address < 0 or address + length > len(self.mem):
            return P.ERR_DATA_RANGE if length > 0 else P.ERR_DATA_LENGTH, b""
        return 0, bytes(self.mem[address:address + length])

    def check_write(self, address: int, data: bytes) -> int:
        """The error code a write of ``data`` at ``address`` would get (0: allowed)."""
        length = len(data)
        if length == 0:
            return P.ERR_DATA_LENGTH
        if address < 0 or address + length > len(self.mem):
            return P.ERR_ACCESS
        covered = self.model.fields_in(address, length)
        pos = address
        for f in covered:
            if f.address < address or f.end > address + length:
                return P.ERR_DATA_LENGTH  # partial item
            if f.address != pos:
                return P.ERR_ACCESS  # gap of reserved addresses
            pos = f.end
        if pos != address + length:
            return P.ERR_ACCESS
        for f in covered:
            if not f.writable:
                return P.ERR_ACCESS
            if f.area == EEPROM and self.torque and f.name != "torque_enable":
                return P.ERR_ACCESS
            value = int.from_bytes(data[f.address - address:f.end - address], "little", signed=f.signed)
            if f.allowed is not None and value not in f.allowed:
                return P.ERR_DATA_RANGE
            if f.lo is not None and not f.lo <= value <= f.hi:
                if f.name == "bus_watchdog" and value == 0:
                    pass
                else:
                    return P.ERR_DATA_RANGE
            if f.name == "goal_position":
                if self.watchdog_tripped:
                    return P.ERR_DATA_RANGE
                lo, hi = self.position_limits()
                if not lo <= value <= hi:
                    return P.ERR_DATA_LIMIT
            if f.name == "goal_velocity" and abs(value) > self.get("velocity_limit"):
                return P.ERR_DATA_LIMIT
            if f.name == "goal_current" and abs(value) > self.get("current_limit"):
                return P.ERR_DATA_LIMIT
            if f.name == "goal_pwm" and abs(value) > self.get("pwm_limit"):
                return P.ERR_DATA_LIMIT
            if f.name == "torque_enable" and value == 1 and self.hardware_error:
                return P.ERR_RESULT_FAIL
        return 0

    def write(self, address: int, data: bytes) -> int:
        error = self.check_write(address, data)
        if error:
            return error
        self.mem[address:address + len(data)] = data
        if address <= 98 < address + len(data) and self.get("bus_watchdog") == 0:
            self.watchdog_tripped = False
        return 0


@dataclass
class Reply:
    servo_id: int
    data: bytes
    return_delay_s: float = 0.0
    extra_delay_s: float = 0.0
    slots: int = 1


@dataclass
class BusStats:
    packets: int = 0
    crc_errors: int = 0
    replies: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    by_instruction: dict[str, int] = field(default_factory=dict)
    faults_fired: list[str] = field(default_factory=list)


class ServoBus:
    """Protocol 2.0 logic of a bus of :class:`EmulatedServo` (no I/O; ``now`` is passed in)."""

    def __init__(self, servos: Iterable[EmulatedServo], *, baud: int = 1_000_000, faults: Iterable[Fault] = (),
                 twin: TwinFn | None = None, seed: int = 0):
        self.servos: dict[int, EmulatedServo] = {}
        for s in servos:
            if s.id in self.servos:
                raise HardwareError(f"emulator: two servos with ID {s.id}")
            self.servos[s.id] = s
        self.baud = baud
        self.faults = list(faults)
        self.twin = twin
        self.rng = np.random.default_rng(seed)
        self.stats = BusStats()
        self.first_packet_time: float | None = None
        self.last_step: float | None = None
        self.close_requested = False

    # -- time -------------------------------------------------------------------------------------
    def advance(self, now: float) -> None:
        """Run motion and watchdogs up to ``now``."""
        if self.last_step is None:
            self.last_step = now
            return
        dt = now - self.last_step
        if dt <= 0:
            return
        self.last_step = now
        listening = [s for s in self.servos.values() if not s.silent]
        presents = None
        if self.twin is not None:
            goals = {s.id: s.get("goal_position") for s in listening}
            torque = {s.id: s.torque for s in listening}
            presents = self.twin(dt, goals, torque)
        for s in listening:
            s.check_watchdog(now)
            s.step(dt, None if presents is None else presents.get(s.id))

    def elapsed(self, now: float) -> float | None:
        return None if self.first_packet_time is None else now - self.first_packet_time

    def _trigger_state_faults(self, now: float) -> None:
        elapsed = self.elapsed(now)
        for f in self.faults:
            if f.kind in ("silent", "overload", "hwerror", "close") and f.used == 0 \
                    and f.armed(self.stats.packets, elapsed):
                f.used = 1
                f.fired_at_packet = self.stats.packets
                self.stats.faults_fired.append(f"{f.kind}:{f.servo_id}@{self.stats.packets}")
                if f.kind == "close":
                    self.close_requested = True
                    continue
                servo = self.servos.get(f.servo_id)
                if servo is None:
                    continue
                if f.kind == "silent":
                    servo.silent = True
                else:
                    servo.raise_hardware_error(f.bit)

    def _reply_faults(self, reply: Reply, now: float) -> Reply | None:
        """Apply drop / corrupt / late faults to one outgoing reply (``None``: dropped)."""
        elapsed = self.elapsed(now)
        for f in self.faults:
            if f.kind not in ("drop", "corrupt", "late") or f.exhausted():
                continue
            if f.servo_id != reply.servo_id or not f.armed(self.stats.packets, elapsed):
                continue
            if f.p < 1.0 and self.rng.random() >= f.p:
                continue
            f.used += 1
            self.stats.faults_fired.append(f"{f.kind}:{f.servo_id}@{self.stats.packets}")
            if f.kind == "drop":
                return None
            if f.kind == "corrupt":
                data = bytearray(reply.data)
                data[-1] ^= 0xFF
                reply = Reply(reply.servo_id, bytes(data), reply.return_delay_s, reply.extra_delay_s, reply.slots)
            elif f.kind == "late":
                reply = Reply(reply.servo_id, reply.data, reply.return_delay_s, reply.extra_delay_s + f.ms / 1000.0,
                              reply.slots)
        return reply

    # -- packets ----------------------------------------------------------------------------------
    def _listening(self, servo_id: int) -> EmulatedServo | None:
        servo = self.servos.get(servo_id)
        if servo is None or servo.silent or BAUD_RATES.get(servo.mem[8]) != self.baud:
            return None
        return servo

    def _status(self, servo: EmulatedServo, error: int = 0, params: bytes = b"", *, kind: str = "other",
                now: float = 0.0) -> list[Reply]:
        level = servo.mem[68]
        if kind == "ping" or (kind == "read" and level >= 1) or level >= 2:
            reply = Reply(servo.id, P.status_packet(servo.id, servo.error_byte(error), params),
                          servo.mem[9] * 2e-6)
            reply = self._reply_faults(reply, now)
            return [reply] if reply is not None else []
        return []

    def handle_crc_error(self, raw: bytes, now: float) -> list[Reply]:
        self.stats.crc_errors += 1
        servo = self._listening(raw[4]) if len(raw) > 4 else None
        if servo is None:
            return []
        return self._status(servo, P.ERR_CRC, now=now)

    def handle(self, packet: P.Packet, now: float) -> list[Reply]:
        """Act on one instruction packet at time ``now``; the replies, in bus order."""
        if packet.instruction == P.STATUS:
            return []  # another device's status on the wire
        if self.first_packet_time is None:
            self.first_packet_time = now
        self.stats.packets += 1
        name = packet.name
        self.stats.by_instruction[name] = self.stats.by_instruction.get(name, 0) + 1
        self.advance(now)
        self._trigger_state_faults(now)
        if self.close_requested:
            return []
        inst, params, target = packet.instruction, packet.params, packet.servo_id
        broadcast = target == P.BROADCAST_ID

        if inst == P.PING:
            ids = sorted(self.servos) if broadcast else [target]
            out = []
            for sid in ids:
                servo = self._listening(sid)
                if servo is None:
                    continue
                servo.touch(now)
                out += self._status(servo, 0, P.le(servo.get("model_number"), 2) + bytes((servo.mem[6],)),
                                    kind="ping", now=now)
            return out

        if inst in (P.SYNC_READ, P.FAST_SYNC_READ, P.SYNC_WRITE, P.BULK_READ, P.FAST_BULK_READ, P.BULK_WRITE):
            if not broadcast:
                return []
            return self._group(inst, params, now)

        if broadcast:
            targets = [s for s in (self._listening(i) for i in sorted(self.servos)) if s is not None]
        else:
            servo = self._listening(target)
            targets = [servo] if servo is not None else []
        out: list[Reply] = []
        for servo in targets:
            servo.touch(now)
            replies = self._unicast(servo, inst, params, now)
            if not broadcast:
                out += replies
        return out

    def _unicast(self, servo: EmulatedServo, inst: int, params: bytes, now: float) -> list[Reply]:
        if inst == P.READ:
            if len(params) != 4:
                return self._status(servo, P.ERR_DATA_LENGTH, kind="read", now=now)
            error, data = servo.read(P.from_le(params[:2]), P.from_le(params[2:4]))
            return self._status(servo, error, data, kind="read", now=now)
        if inst in (P.WRITE, P.REG_WRITE):
            if len(params) < 3:
                return self._status(servo, P.ERR_DATA_LENGTH, now=now)
            address, data = P.from_le(params[:2]), bytes(params[2:])
            if inst == P.WRITE:
                error = servo.write(address, data)
            else:
                error = servo.check_write(address, data)
                if not error:
                    servo.pending = (address, data)
                    servo.mem[69] = 1
            return self._status(servo, error, now=now)
        if inst == P.ACTION:
            error = 0
            if servo.pending is not None:
                error = servo.write(*servo.pending)
                servo.pending = None
                servo.mem[69] = 0
            return self._status(servo, error, now=now)
        if inst == P.REBOOT:
            replies = self._status(servo, 0, now=now)
            servo.reboot()
            return replies
        if inst == P.FACTORY_RESET:
            option = params[0] if params else 0xFF
            replies = self._status(servo, 0, now=now)
            servo.factory_reset(option)
            return replies
        if inst == P.CLEAR:
            return self._status(servo, 0, now=now)
        return self._status(servo, P.ERR_INSTRUCTION, now=now)

    def _group(self, inst: int, params: bytes, now: float) -> list[Reply]:
        out: list[Reply] = []
        if inst in (P.SYNC_READ, P.FAST_SYNC_READ):
            if len(params) < 5:
                return []
            address, length = P.from_le(params[:2]), P.from_le(params[2:4])
            requests = [(sid, address, length) for sid in params[4:]]
        elif inst in (P.BULK_READ, P.FAST_BULK_READ):
            if len(params) % 5:
                return []
            requests = [(params[i], P.from_le(params[i + 1:i + 3]), P.from_le(params[i + 3:i + 5]))
                        for i in range(0, len(params), 5)]
        elif inst == P.SYNC_WRITE:
            if len(params) < 4:
                return []
            address, length = P.from_le(params[:2]), P.from_le(params[2:4])
            body = params[4:]
            if length <= 0 or len(body) % (length + 1):
                return []
            for i in range(0, len(body), length + 1):
                servo = self._listening(body[i])
                if servo is not None:
                    servo.touch(now)
                    servo.write(address, bytes(body[i + 1:i + 1 + length]))
            return []
        else:  # BULK_WRITE: [id addr(2) len(2) data(len)]...
            i = 0
            while i + 5 <= len(params):
                sid, address, length = params[i], P.from_le(params[i + 1:i + 3]), P.from_le(params[i + 3:i + 5])
                data = bytes(params[i + 5:i + 5 + length])
                i += 5 + length
                servo = self._listening(sid)
                if servo is not None and len(data) == length:
                    servo.touch(now)
                    servo.write(address, data)
            return []

        fast = inst in (P.FAST_SYNC_READ, P.FAST_BULK_READ)
        slots: list[tuple[int, int, bytes]] = []
        delay = 0.0
        for sid, address, length in requests:
            servo = self._listening(sid)
            if servo is None:
                continue
            servo.touch(now)
            if servo.mem[68] < 1:
                continue
            error, data = servo.read(address, length)
            if fast:
                slots.append((sid, servo.error_byte(error), data if data else bytes(length)))
                delay += servo.mem[9] * 2e-6
            else:
                out += self._status(servo, error, data, kind="read", now=now)
        if fast and slots:
            reply = Reply(P.BROADCAST_ID, P.fast_sync_read_status(slots), delay, slots=len(slots))
            for sid, _, _ in slots:  # a fault on any member hits the one frame
                reply = self._reply_faults(Reply(sid, reply.data, reply.return_delay_s, reply.extra_delay_s,
                                                 reply.slots), now)
                if reply is None:
                    return []
            out.append(reply)
        return out


class ServoBusEmulator:
    """Serve a :class:`ServoBus` on a pty pair in a background thread.

    ``with ServoBusEmulator(bus, wire_timing=True) as emu: PortHandler(emu.device) ...``.
    ``clock`` is the time source of the bus logic (watchdog, motion) and of the wire timing.

    Wire timing: an instruction is acted on when its last byte would have arrived (the bus is busy
    until the previous transfer's last byte), each reply ends ``return delay + its bytes x 10 /
    baud`` after the one before. No byte is ever delivered before its wire time. With ``coalesce``
    (default) the status packets of one transaction (a sync or bulk read) are written together at
    the time the last one ends -- the host cannot finish the transaction earlier anyway -- which
    saves one wake-up per servo on both sides; ``coalesce=False`` writes each at its own time.
    """

    def __init__(self, bus: ServoBus, *, wire_timing: bool = True, coalesce: bool = True,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 poll_s: float = 0.01):
        self.bus = bus
        self.wire_timing = wire_timing
        self.coalesce = coalesce
        self.clock = clock
        self.sleep = sleep
        self.poll_s = poll_s
        self.byte_time = 10.0 / bus.baud
        self.device: str | None = None
        self._master = self._slave = None
        self._wake_r = self._wake_w = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.lock = threading.Lock()
        self.parser = P.StreamParser()
        self.closed_by_fault = False
        self.error: BaseException | None = None
        self.bus_free_at = 0.0

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> str:
        if self._thread is not None:
            return self.device  # type: ignore[return-value]
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self._master)
        self.device = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="servo-bus-emulator", daemon=True)
        self._thread.start()
        return self.device

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._wake_w is not None:
            try:
                os.write(self._wake_w, b"x")
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        self._close_fds()

    def _close_fds(self) -> None:
        for name in ("_master", "_slave", "_wake_r", "_wake_w"):
            fd = getattr(self, name)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, None)

    def __enter__(self) -> "ServoBusEmulator":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def servo(self, servo_id: int) -> EmulatedServo:
        return self.bus.servos[servo_id]

    # -- serving ----------------------------------------------------------------------------------
    def _sleep_until(self, deadline: float) -> None:
        while not self._stop.is_set():
            remaining = deadline - self.clock()
            if remaining <= 0:
                return
            self.sleep(min(remaining, 0.05))

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        give_up = time.monotonic() + 0.5
        while view and not self._stop.is_set():
            _, writable, _ = select.select([], [self._master], [], 0.05)
            if not writable:
                if time.monotonic() > give_up:
                    return  # nobody reads the slave end: drop the reply
                continue
            try:
                n = os.write(self._master, view)
            except (BlockingIOError, InterruptedError):
                continue
            view = view[n:]
        self.bus.stats.bytes_out += len(data)

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                readable, _, _ = select.select([self._master, self._wake_r], [], [], self.poll_s)
                now = self.clock()
                if self._wake_r in readable:
                    self._drain()
                    break
                if self._master not in readable:
                    with self.lock:
                        self.bus.advance(now)
                    continue
                try:
                    chunk = os.read(self._master, 4096)
                except OSError:
                    break
                if not chunk:
                    continue
                self._process(chunk, now)
            else:  # stop() seen between two selects: still act on what the host already wrote
                if self._master is not None:
                    self._drain()
        except BaseException as exc:  # surfaced to the owner, never swallowed
            self.error = exc

    def _drain(self) -> None:
        """On stop: act on what the host already wrote (a last torque-off), replies dropped."""
        while True:
            readable, _, _ = select.select([self._master], [], [], 0)
            if not readable:
                return
            try:
                chunk = os.read(self._master, 4096)
            except OSError:
                return
            if not chunk:
                return
            now = self.clock()
            self.parser.feed(chunk)
            for item in self.parser.packets():
                with self.lock:
                    if isinstance(item, P.Packet):
                        self.bus.handle(item, now)

    def _process(self, chunk: bytes, now: float) -> None:
        self.bus.stats.bytes_in += len(chunk)
        arrival = now
        # received bytes travel at the bus rate; a chunk arriving while the bus is busy waits
        start = max(arrival, self.bus_free_at) if self.wire_timing else arrival
        self.parser.feed(chunk)
        for item in self.parser.packets():
            raw = item.raw  # type: ignore[union-attr]
            end_rx = start + len(raw) * self.byte_time
            if self.wire_timing:
                self._sleep_until(end_rx)
            t = self.clock()
            with self.lock:
                if isinstance(item, P.CrcError):
                    replies = self.bus.handle_crc_error(raw, t)
                else:
                    replies = self.bus.handle(item, t)
                close = self.bus.close_requested
            if close:
                self.closed_by_fault = True
                self._stop.set()
                self._close_fds()
                return
            cursor = max(end_rx, t) if self.wire_timing else t
            pending = bytearray()
            for reply in replies:
                if reply.extra_delay_s > 0 and pending:
                    # replies before a late one go out at their own time
                    self._sleep_until(cursor)
                    self._write(bytes(pending))
                    pending.clear()
                cursor += reply.return_delay_s + reply.extra_delay_s
                if self.wire_timing:
                    cursor += len(reply.data) * self.byte_time
                if not self.coalesce or reply.extra_delay_s > 0:
                    if self.wire_timing or reply.extra_delay_s > 0:
                        self._sleep_until(cursor)
                    self._write(reply.data)
                else:
                    pending.extend(reply.data)
                self.bus.stats.replies += 1
            if pending:
                if self.wire_timing:
                    self._sleep_until(cursor)
                self._write(bytes(pending))
            self.bus_free_at = cursor
            start = cursor


def build_bus(servo_ids: Iterable[int] | dict[int, ServoModel], *, baud: int = 1_000_000,
              return_delay: int | None = None, faults: str | Iterable[Fault] | None = None,
              twin: TwinFn | None = None, seed: int = 0, present: dict[int, int] | None = None) -> ServoBus:
    """A bus of emulated servos. ``servo_ids``: IDs (all XM430-W350) or ``{id: model}``."""
    models = servo_ids if isinstance(servo_ids, dict) else {i: XM430_W350 for i in servo_ids}
    present = present or {}
    servos = [EmulatedServo(i, m, baud=baud, return_delay=return_delay, present=present.get(i))
              for i, m in models.items()]
    fault_list = parse_faults(faults) if isinstance(faults, str) or faults is None else list(faults)
    return ServoBus(servos, baud=baud, faults=fault_list, twin=twin, seed=seed)


def emulator_for_config(config, *, faults: str | None = None, wire_timing: bool = True, twin: TwinFn | None = None,
                        return_delay: int | None = None, seed: int = 0, pose: dict[str, float] | None = None,
                        baud: int | None = None) -> ServoBusEmulator:
    """An emulator holding one servo per joint of a :class:`~synergait.hardware.robot_config.RobotConfig`.

    Each servo's position limits are the joint's limits in ticks (as a configured robot would have
    them in EEPROM); the horn starts at ``pose`` (joint -> rad, default 0 clipped into the limits).
    """
    from synergait.hardware.conversions import rad_to_ticks

    baud = baud or config.baud_rate
    models = {j.servo_id: j.model for j in config.joints}
    present = {}
    for j in config.joints:
        q = (pose or {}).get(j.name, 0.0)
        q = min(max(q, j.min_rad), j.max_rad)
        present[j.servo_id] = rad_to_ticks(q, j.model, j.zero_offset, j.direction)
    bus = build_bus(models, baud=baud, return_delay=return_delay, faults=faults, twin=twin, seed=seed,
                    present=present)
    for j in config.joints:
        lo, hi = j.tick_limits
        servo = bus.servos[j.servo_id]
        servo._set("min_position_limit", max(0, lo))
        servo._set("max_position_limit", min(j.model.ticks_per_rev - 1, hi))
    return ServoBusEmulator(bus, wire_timing=wire_timing)
