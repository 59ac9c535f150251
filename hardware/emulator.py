"""A Dynamixel Protocol 2.0 servo bus emulated at byte level on a pseudo-terminal pair.

The real ``dynamixel_sdk`` and ``pyserial`` open the slave end (``emulator.device``) unmodified; the
emulator thread reads instruction packets from the master end and answers with status packets.

Fidelity beyond read / write / sync / bulk / fast reads (each pinned by an SDK-level test in
``tests/test_emulator.py``): an ID write (address 7) re-files the servo under its new ID (the status
still comes from the old one, as the SDK expects); Clear Multi-Turn (0x10) in extended position mode;
Indirect Address 1-28 (168..222) / 29-56 (578..632) and their Indirect Data (224..251 / 634..661)
mirror and write through to their targets (targets' rules apply; indirect addresses only with torque
off); Realtime Tick (120) counts bus-clock milliseconds; Moving (122) and Moving Status (123); Present
Current from a documented torque model (:class:`EmulatedServo`). The OP3's OpenCR sub-controller
(:class:`EmulatedSubController`, ID 200, model 0x7400) answers on the same bus with its IMU registers
fed from the twin (:class:`ImuReading`, with :class:`ImuNoise`).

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

import math
import os
import select
import struct
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Callable, Iterable, NamedTuple

import numpy as np

from synergait.angles import TWO_PI
from synergait.hardware import protocol as P
from synergait.hardware.control_table import (
    BAUD_RATES, EEPROM, HW_OVERLOAD, MODE_CURRENT_POSITION, MODE_EXTENDED_POSITION, MODE_POSITION,
    ACC_LSB_PER_G, GYRO_LSB_PER_DPS, OPENCR_ID, OPENCR_OP3, RPY_LSB_PER_DEG, XM430_W350, ServoModel, baud_index,
    indirect_data_map,
)
from synergait.hardware.errors import FaultSpecError, HardwareError

#: the X-series layout the hot path packs directly (checked for every servo model at construction)
_STATE = struct.Struct("<hii")  # present current / load (126), velocity (128), position (132)
_I32 = struct.Struct("<i")
_U16 = struct.Struct("<H")
_PROFILE = struct.Struct("<II")  # profile acceleration (108), profile velocity (112)
_FIXED = {"moving_threshold": 24, "profile_acceleration": 108, "profile_velocity": 112, "goal_position": 116,
          "realtime_tick": 120, "moving": 122, "moving_status": 123, "present_velocity": 128,
          "present_position": 132}


class TwinReading(NamedTuple):
    """What a twin reports for one servo: present position [ticks] (continuous), velocity and current
    [raw LSB of the servo model, signed]; ``current`` None for models without current sensing."""

    position: float
    velocity: float
    current: float | None = None


#: twin(dt [s], goals {id: goal ticks}, torque {id: bool}) -> {id: present ticks | TwinReading}
TwinFn = Callable[[float, dict[int, int], dict[int, bool]], dict[int, "int | float | TwinReading"]]

#: Coulomb friction torque [N m] at the output shaft the motor overcomes while the unloaded horn moves
#: (built-in motion model's Present Current; a stand-in figure, not an e-Manual value).
FRICTION_NM = 0.05
#: |goal - present| [ticks] within which Moving Status reports In-Position (the e-Manual does not give
#: the servo's window; 20 ticks = 1.76 deg).
IN_POSITION_TICKS = 20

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
    """One servo: control table image, motion model, hardware error and watchdog state.

    Built-in motion model (no twin): the horn moves towards the goal at the profile velocity (or the
    no-load speed), unloaded. Present Current then is the current of that unloaded motion: the motor
    torque only overcomes the gearbox's friction, modelled as a Coulomb torque :data:`FRICTION_NM` at
    the output while the horn moves, ``I = sign(v) FRICTION_NM / K_t`` with the model's torque constant
    ``K_t = stall torque / stall current`` (XM430-W350: 1.78 N m/A -> 0.028 A, 10 LSB of 2.69 mA);
    0 at rest or with torque off. With a twin the current comes from the twin's joint torque (same
    ``K_t``, :mod:`synergait.hardware.twin`).

    Realtime Tick (120) counts milliseconds of the bus clock modulo 32768 from power-up (and reboot).
    Moving (122) is 1 while ``|present velocity| >`` Moving Threshold (24) or the servo is still
    on its way to the goal; Moving Status (123): bit 0 In-Position (``|goal - present|`` within
    :data:`IN_POSITION_TICKS`, torque on), bit 1 Profile Ongoing (torque on, not in position), bits
    4-5 the velocity profile (00 step: profile velocity 0; 01 rectangular: acceleration 0; 11
    trapezoidal). Clear Multi-Turn (0x10) in extended position mode, at rest, moves Present Position
    into 0..4095 by whole turns (the goal moves with it, so the horn stays where it is).
    """

    def __init__(self, servo_id: int, model: ServoModel = XM430_W350, *, baud: int = 1_000_000,
                 return_delay: int | None = None, present: int | None = None):
        self.model = model
        self._slots: dict[str, tuple[int, int, bool, int]] = {}
        self.mem = model.defaults()
        self.factory = bytes(self.mem)
        by = model.by_name
        self.a_id = by["id"].address
        self.a_baud = by["baud_rate"].address
        self.a_delay = by["return_delay_time"].address
        self.a_level = by["status_return_level"].address
        self.a_fw = by["firmware_version"].address
        self.a_torque = by["torque_enable"].address if "torque_enable" in by else None
        self.a_hwerr = by["hardware_error_status"].address if "hardware_error_status" in by else None
        self.a_registered = by["registered_instruction"].address if "registered_instruction" in by else None
        self.indirect = indirect_data_map(model)  # indirect data address -> its indirect address item
        self.set("id", servo_id)
        self.set("baud_rate", baud_index(baud))
        if return_delay is not None:
            self.set("return_delay_time", return_delay)
        self.id_written = False  # set by a write of the ID item: the bus re-files this device
        self.turn_offset = 0  # ticks (whole turns) removed by Clear Multi-Turn: present = physical - offset
        self.tick_ms = 0.0
        self.pending: tuple[int, bytes] | None = None  # reg write
        self.watchdog_tripped = False
        self.last_comm: float | None = None
        self.silent = False
        self.velocity_raw = 0.0
        if model.is_servo:
            for name, address in _FIXED.items():
                if model.field(name).address != address:
                    raise HardwareError(f"emulator: servo model {model.name}: {name} at {model.field(name).address}, "
                                        f"the X-series layout has it at {address}")
            start = model.center if present is None else int(present)
            self.position = float(start)  # ticks, continuous (physical)
            self.set("present_position", start)
            self.set("goal_position", start)

    # -- raw table access -------------------------------------------------------------------------
    def get(self, name: str) -> int:
        a, e, signed, _ = self._slot(name)
        return int.from_bytes(self.mem[a:e], "little", signed=signed)

    def set(self, name: str, value: int) -> None:
        """Write a control-table field directly, bypassing the bus's access rules (read-only fields
        included): how the emulated servo updates its own state, and how a test sets one up."""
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
        return self.mem[self.a_id]

    @property
    def baud_index(self) -> int:
        return self.mem[self.a_baud]

    @property
    def return_delay_s(self) -> float:
        return self.mem[self.a_delay] * 2e-6

    @property
    def status_return_level(self) -> int:
        return self.mem[self.a_level]

    @property
    def firmware(self) -> int:
        return self.mem[self.a_fw]

    @property
    def torque(self) -> bool:
        return self.a_torque is not None and self.mem[self.a_torque] == 1

    @property
    def hardware_error(self) -> int:
        return self.mem[self.a_hwerr] if self.a_hwerr is not None else 0

    def error_byte(self, error: int = 0) -> int:
        return error | (P.ERR_ALERT if self.hardware_error else 0)

    # -- behaviour --------------------------------------------------------------------------------
    def raise_hardware_error(self, bit: int) -> None:
        if self.a_hwerr is None:
            return
        self.mem[self.a_hwerr] |= 1 << bit
        if self.a_torque is not None:
            self.mem[self.a_torque] = 0

    def reboot(self) -> None:
        """RAM back to defaults (hardware error cleared, torque off, realtime tick 0); EEPROM kept."""
        fresh = self.model.defaults()
        for f in self.model.fields:
            if f.area != EEPROM:
                self.mem[f.address:f.end] = fresh[f.address:f.end]
        self.tick_ms = 0.0
        self.watchdog_tripped = False
        self.pending = None
        self.velocity_raw = 0.0
        if self.model.is_servo:
            pos = int(round(self.position - self.turn_offset))
            self.set("present_position", pos)
            self.set("goal_position", pos)

    def factory_reset(self, option: int) -> None:
        keep_id, keep_baud = self.mem[self.a_id], self.mem[self.a_baud]
        self.mem[:] = self.factory
        self.mem[self.a_id] = 1 if option == 0xFF else keep_id
        if option == 0x02:
            self.mem[self.a_baud] = keep_baud
        self.reboot()

    def touch(self, now: float) -> None:
        """A packet for this servo arrived: feed the bus watchdog."""
        self.last_comm = now

    def check_watchdog(self, now: float) -> None:
        value = self.get("bus_watchdog")
        if value > 0 and self.torque and self.last_comm is not None and now - self.last_comm > value * 0.020:
            self.watchdog_tripped = True
            self.set("bus_watchdog", -1)
            self.set("goal_position", int(round(self.position - self.turn_offset)))

    def position_limits(self) -> tuple[int, int]:
        mode = self.mem[11]
        if mode == MODE_POSITION:
            return self.get("min_position_limit"), self.get("max_position_limit")
        if mode in (MODE_EXTENDED_POSITION, MODE_CURRENT_POSITION):
            return -1048575, 1048575
        return -(1 << 31), (1 << 31) - 1

    def physical_goal(self) -> int:
        """Goal position [ticks] in the horn's physical frame (what a twin tracks)."""
        return _I32.unpack_from(self.mem, 116)[0] + self.turn_offset

    def clear_multi_turn(self) -> int:
        """Clear (0x10) option 0x01: the error code (0: done; result fail while moving)."""
        if self.mem[11] != MODE_EXTENDED_POSITION:
            return 0  # nothing to clear: the position stays within one turn
        if self.get("moving"):
            return P.ERR_RESULT_FAIL
        present = int(round(self.position - self.turn_offset))
        turns = (present // self.model.ticks_per_rev) * self.model.ticks_per_rev
        if turns:
            self.turn_offset += turns
            self.set("present_position", present - turns)
            self.set("goal_position", self.get("goal_position") - turns)
        return 0

    def tick(self, dt: float) -> None:
        """Realtime Tick: milliseconds modulo 32768."""
        self.tick_ms = (self.tick_ms + dt * 1000.0) % 32768.0
        _U16.pack_into(self.mem, 120, int(self.tick_ms))

    def step(self, dt: float, present: "int | float | TwinReading | None" = None) -> None:
        """Advance the motion by ``dt`` seconds; ``present`` (ticks, or a :class:`TwinReading`) comes
        from a twin if given (physical frame)."""
        if dt <= 0:
            return
        self.tick(dt)
        if isinstance(present, TwinReading):
            self._twin_reading(present)
            return
        if present is None and not self.torque and self.velocity_raw == 0.0:
            self._update_moving()
            return  # at rest, nothing changes
        old = self.position
        if present is not None:
            self.position = float(present)
        elif self.torque:
            goal = self.physical_goal()
            speed = self.get("profile_velocity")
            if speed <= 0:
                speed_ticks = self.model.no_load_speed_rad_s * self.model.ticks_per_rev / TWO_PI
            else:
                speed_ticks = speed * self.model.velocity_unit_rpm / 60.0 * self.model.ticks_per_rev
            max_move = speed_ticks * dt
            err = goal - self.position
            self.position += max(-max_move, min(max_move, err))
        moved = self.position - old
        rpm = moved / dt / self.model.ticks_per_rev * 60.0
        self.velocity_raw = rpm / self.model.velocity_unit_rpm
        self.set("present_position", int(round(self.position - self.turn_offset)))
        self.set("present_velocity", int(round(self.velocity_raw)))
        kt = self.model.torque_constant
        if kt is not None:
            amps = FRICTION_NM / kt if (self.torque and moved != 0.0) else 0.0
            self.set("present_current", int(round(np.sign(moved) * amps / self.model.current_unit_a)))
        self._update_moving()

    def _twin_reading(self, r: TwinReading) -> None:
        self.position = float(r.position)
        self.velocity_raw = float(r.velocity)
        mem = self.mem
        if self.model.current_unit_a is not None and r.current is not None:
            limit = mem[38] | (mem[39] << 8)  # current limit (38, 2 bytes)
            current = int(round(max(-limit, min(limit, r.current))))
        else:
            current = _STATE.unpack_from(mem, 126)[0]
        _STATE.pack_into(mem, 126, current, int(round(self.velocity_raw)),
                         int(round(self.position - self.turn_offset)))
        self._update_moving()

    def _update_moving(self) -> None:
        mem = self.mem
        err = abs(_I32.unpack_from(mem, 116)[0] + self.turn_offset - self.position)
        on = mem[64] == 1
        in_position = on and err <= IN_POSITION_TICKS
        ongoing = on and not in_position
        threshold = _I32.unpack_from(mem, 24)[0]
        moving = abs(self.velocity_raw) > threshold or ongoing
        accel, velocity = _PROFILE.unpack_from(mem, 108)
        profile = 0b00 if velocity == 0 else (0b01 if accel == 0 else 0b11)  # step / rectangular / trapezoidal
        mem[122] = 1 if moving else 0
        mem[123] = int(in_position) | (int(ongoing) << 1) | (profile << 4)

    # -- instructions -----------------------------------------------------------------------------
    def set_registered(self, value: int) -> None:
        if self.a_registered is not None:
            self.mem[self.a_registered] = value

    def _indirect_target(self, data_address: int) -> int:
        a = self.indirect[data_address]
        return self.mem[a] | (self.mem[a + 1] << 8)

    def _resolve(self, address: int, length: int) -> list[int]:
        """Per byte of ``[address, address + length)``: the table address it stands for (indirect data
        bytes -> their indirect address's target; a target inside the indirect data itself is read
        as plain memory)."""
        if not self.indirect:
            return list(range(address, address + length))
        return [self._indirect_target(a) if a in self.indirect else a for a in range(address, address + length)]

    def _touches_indirect(self, address: int, length: int) -> bool:
        return bool(self.indirect) and any(a in self.indirect for a in range(address, address + length))

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        if length <= 0 or address < 0 or address + length > len(self.mem):
            return P.ERR_DATA_RANGE if length > 0 else P.ERR_DATA_LENGTH, b""
        if self._touches_indirect(address, length):
            mem = self.mem
            return 0, bytes(mem[a] if 0 <= a < len(mem) else 0 for a in self._resolve(address, length))
        return 0, bytes(self.mem[address:address + length])

    def _write_runs(self, address: int, data: bytes) -> list[tuple[int, bytes]]:
        """The write as runs of (table address, bytes): plain bytes where they are, indirect data bytes
        at their targets (consecutive targets joined)."""
        if not self._touches_indirect(address, len(data)):
            return [(address, data)]
        runs: list[tuple[int, bytearray]] = []
        for offset, target in enumerate(self._resolve(address, len(data))):
            if runs and runs[-1][0] + len(runs[-1][1]) == target:
                runs[-1][1].append(data[offset])
            else:
                runs.append((target, bytearray((data[offset],))))
        return [(a, bytes(b)) for a, b in runs]

    def check_write(self, address: int, data: bytes) -> int:
        """The error code a write of ``data`` at ``address`` would get (0: allowed). Writes through
        Indirect Data are checked against the items they land on."""
        if len(data) == 0:
            return P.ERR_DATA_LENGTH
        if address < 0 or address + len(data) > len(self.mem):
            return P.ERR_ACCESS
        for a, chunk in self._write_runs(address, data):
            error = self._check_plain(a, chunk)
            if error:
                return error
        return 0

    def _check_plain(self, address: int, data: bytes) -> int:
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
            if f.address in self.indirect:
                continue  # indirect data pointing at itself: plain memory
            if not f.writable:
                return P.ERR_ACCESS
            if self.torque and f.name.startswith("indirect_address"):
                return P.ERR_ACCESS  # indirect addresses are set with torque off (as on the servo)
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
        for a, chunk in self._write_runs(address, data):
            self.mem[a:a + len(chunk)] = chunk
            if a <= self.a_id < a + len(chunk):
                self.id_written = True
            if self.model.is_servo and a <= 98 < a + len(chunk) and self.get("bus_watchdog") == 0:
                self.watchdog_tripped = False
        return 0


class ImuReading(NamedTuple):
    """What the twin's IMU measures, robot (torso) frame: angular velocity [rad/s] (3,), specific
    force [m/s^2] (3,) (+g up at rest), orientation quaternion w x y z (world from torso) (4,)."""

    gyro: np.ndarray
    acc: np.ndarray
    quat: np.ndarray


@dataclass(frozen=True)
class ImuNoise:
    """Sensor imperfections of the emulated IMU: white noise (std per sample) and constant bias per
    axis, robot frame. gyro [rad/s], acc [m/s^2]; orientation noise [rad] on roll, pitch and yaw."""

    gyro_std: float = 0.0
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_std: float = 0.0
    acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_std: float = 0.0

    def __post_init__(self):
        for name in ("gyro_std", "acc_std", "rpy_std"):
            if not (getattr(self, name) >= 0 and math.isfinite(getattr(self, name))):
                raise HardwareError(f"IMU noise: {name} must be a finite number >= 0, got {getattr(self, name)}")
        for name in ("gyro_bias", "acc_bias"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise HardwareError(f"IMU noise: {name} must be 3 finite numbers, got {v}")


G = 9.80665
#: robot frame -> the OpenCR board frame of the gyro and accelerometer registers (the framework
#: negates x and y back, ``open_cr_module.cpp``)
BOARD_AXES = np.array([-1.0, -1.0, 1.0])


def quat_to_rpy(q) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] (Z-Y-X Euler angles) of a w x y z quaternion."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rpy_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Inverse of :func:`quat_to_rpy`: w x y z."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


class EmulatedSubController(EmulatedServo):
    """The OP3's OpenCR sub-controller (model 0x7400, ID 200, :data:`~synergait.hardware.control_table.OPENCR_OP3`):
    answers ping, read, write, sync / bulk / fast reads like a servo; its IMU registers follow an
    :class:`ImuReading` (the twin's, or at rest: level, still) plus :class:`ImuNoise` (seeded).

    Registers, as the ``opencr_op3`` firmware writes them: gyro [16.4 LSB per deg/s] and acc [16384
    LSB per g] in the board frame (robot x and y negated), int16, saturating; roll, pitch, yaw
    [0.1 deg] minus the offset registers, roll and pitch in -180..180 deg, yaw 0..360 deg.
    """

    def __init__(self, device_id: int = OPENCR_ID, model: ServoModel = OPENCR_OP3, *, baud: int = 2_000_000,
                 return_delay: int | None = None, noise: ImuNoise = ImuNoise(), seed: int = 0):
        super().__init__(device_id, model, baud=baud, return_delay=return_delay)
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.last: ImuReading | None = None
        self.update(ImuReading(np.zeros(3), np.array([0.0, 0.0, G]), np.array([1.0, 0.0, 0.0, 0.0])))

    def check_watchdog(self, now: float) -> None:
        return

    def physical_goal(self) -> int:
        return 0

    def clear_multi_turn(self) -> int:
        return P.ERR_INSTRUCTION

    def step(self, dt: float, imu: "ImuReading | None" = None) -> None:
        if dt <= 0:
            return
        self.update(imu if imu is not None else self.last)

    def update(self, imu: ImuReading) -> None:
        """Write the IMU registers from one reading (noise and bias added here)."""
        self.last = imu
        n = self.noise
        gyro = np.asarray(imu.gyro, float) + np.asarray(n.gyro_bias)
        acc = np.asarray(imu.acc, float) + np.asarray(n.acc_bias)
        roll, pitch, yaw = quat_to_rpy(imu.quat)
        if n.gyro_std:
            gyro = gyro + n.gyro_std * self.rng.standard_normal(3)
        if n.acc_std:
            acc = acc + n.acc_std * self.rng.standard_normal(3)
        if n.rpy_std:
            roll, pitch, yaw = np.array([roll, pitch, yaw]) + n.rpy_std * self.rng.standard_normal(3)
        g = np.clip(np.rint(BOARD_AXES * np.degrees(gyro) * GYRO_LSB_PER_DPS), -32768, 32767).astype(int)
        a = np.clip(np.rint(BOARD_AXES * acc / G * ACC_LSB_PER_G), -32768, 32767).astype(int)
        for name, v in zip(("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z"), (*g, *a)):
            self.set(name, int(v))
        for name, angle, wrap360 in (("roll", roll, False), ("pitch", pitch, False), ("yaw", yaw, True)):
            deg = math.degrees(float(angle)) - self.get(f"{name}_offset") / RPY_LSB_PER_DEG
            deg = deg % 360.0 if wrap360 else (deg + 180.0) % 360.0 - 180.0
            self.set(name, int(round(deg * RPY_LSB_PER_DEG)) % 3600 if wrap360 else int(round(deg * RPY_LSB_PER_DEG)))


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
        self.shadowed: list[EmulatedServo] = []  # devices whose ID another took by an ID change
        self._last_presents = None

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
        servos = [s for s in listening if s.model.is_servo]
        presents = None
        if self.twin is not None:
            goals = {s.id: s.physical_goal() for s in servos}
            torque = {s.id: s.torque for s in servos}
            presents = self.twin(dt, goals, torque)
        if presents is not None and presents is self._last_presents:
            for s in servos:  # the twin did not move: only the clocks (and goal-dependent status) run on
                s.check_watchdog(now)
                s.tick(dt)
                s._update_moving()
        else:
            for s in servos:
                s.check_watchdog(now)
                s.step(dt, None if presents is None else presents.get(s.id))
        self._last_presents = presents
        if len(servos) != len(listening):
            reading = getattr(self.twin, "imu_reading", None)
            imu = reading() if reading is not None else None
            for s in listening:
                if not s.model.is_servo:
                    s.step(dt, imu)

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
        if servo is None or servo.silent or BAUD_RATES.get(servo.baud_index) != self.baud:
            return None
        return servo

    def _status(self, servo: EmulatedServo, error: int = 0, params: bytes = b"", *, kind: str = "other",
                now: float = 0.0, reply_id: int | None = None) -> list[Reply]:
        level = servo.status_return_level
        if kind == "ping" or (kind == "read" and level >= 1) or level >= 2:
            sid = servo.id if reply_id is None else reply_id
            reply = Reply(sid, P.status_packet(sid, servo.error_byte(error), params), servo.return_delay_s)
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
        # the packet reached its servos at or before ``now``: their watchdogs are fed before the bus
        # clock (and the watchdog check) moves to ``now`` -- a stall of the emulator's own thread, with
        # the host's packets queued on the pty, is not bus silence
        for servo in self._addressed(packet):
            servo.touch(now)
        self.advance(now)
        self._trigger_state_faults(now)
        if self.close_requested:
            return []
        replies = self._dispatch(packet, now)
        self._refile()
        return replies

    def _addressed(self, packet: P.Packet) -> list[EmulatedServo]:
        inst, params, target = packet.instruction, packet.params, packet.servo_id
        if target != P.BROADCAST_ID:
            servo = self._listening(target)
            return [servo] if servo is not None else []
        ids: list[int] = []
        if inst in (P.SYNC_READ, P.FAST_SYNC_READ):
            ids = list(params[4:])
        elif inst in (P.BULK_READ, P.FAST_BULK_READ):
            ids = list(params[0::5])
        elif inst == P.SYNC_WRITE and len(params) >= 4:
            length = P.from_le(params[2:4])
            ids = list(params[4::length + 1]) if length > 0 else []
        elif inst == P.BULK_WRITE:
            i = 0
            while i + 5 <= len(params):
                ids.append(params[i])
                i += 5 + P.from_le(params[i + 3:i + 5])
        else:
            ids = list(self.servos)
        return [s for s in (self._listening(i) for i in ids) if s is not None]

    def _refile(self) -> None:
        """A servo whose ID (address 7) was written is filed under its new ID from now on (a second
        device on the same ID shadows nothing: the later one wins the key, both stay on the bus)."""
        written = [s for s in self.servos.values() if s.id_written]
        if not written:
            return
        for s in written:
            s.id_written = False
        moved = [(sid, s) for sid, s in self.servos.items() if sid != s.id]
        for sid, s in moved:
            del self.servos[sid]
        for sid, s in moved:
            if s.id in self.servos:
                self.shadowed.append(self.servos[s.id])
            self.servos[s.id] = s
        self.servos = dict(sorted(self.servos.items()))

    def _dispatch(self, packet: P.Packet, now: float) -> list[Reply]:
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
                out += self._status(servo, 0, P.le(servo.get("model_number"), 2) + bytes((servo.firmware,)),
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
                old_id = servo.id
                error = servo.write(address, data)
                if servo.id != old_id:  # the status of an ID change still comes from the old ID
                    return self._status(servo, error, now=now, reply_id=old_id)
            else:
                error = servo.check_write(address, data)
                if not error:
                    servo.pending = (address, data)
                    servo.set_registered(1)
            return self._status(servo, error, now=now)
        if inst == P.ACTION:
            error = 0
            if servo.pending is not None:
                error = servo.write(*servo.pending)
                servo.pending = None
                servo.set_registered(0)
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
            # option 0x01 + "DXL\"" (44 58 4C 22): clear multi-turn; anything else: instruction error
            if bytes(params) != b"\x01\x44\x58\x4c\x22" or not servo.model.is_servo:
                return self._status(servo, P.ERR_INSTRUCTION, now=now)
            return self._status(servo, servo.clear_multi_turn(), now=now)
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
            if servo.status_return_level < 1:
                continue
            error, data = servo.read(address, length)
            if fast:
                slots.append((sid, servo.error_byte(error), data if data else bytes(length)))
                delay += servo.return_delay_s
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

    Wire timing: an instruction is acted on at the bus time its last byte would have arrived (the bus
    is busy until the previous transfer's last byte; the bus clock then runs up to that time, twin
    included, without waiting for it), each reply ends ``return delay + its bytes x 10 / baud`` after
    the one before. No byte is ever delivered before its wire time. With ``coalesce``
    (default) the status packets of one transaction (a sync or bulk read) are written together at
    the time the last one ends -- the host cannot finish the transaction earlier anyway -- which
    saves one wake-up per servo on both sides; ``coalesce=False`` writes each at its own time.
    ``low_latency``: the bus thread asks the scheduler for a 0.5 ms slice
    (:func:`synergait.hardware.realtime.request_short_slice`) so that it wakes on time on a loaded host.
    """

    def __init__(self, bus: ServoBus, *, wire_timing: bool = True, coalesce: bool = True,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 poll_s: float = 0.01, low_latency: bool = True):
        self.bus = bus
        self.low_latency = low_latency
        self.short_slice = False  # whether the bus thread got its short scheduler slice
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
        self.stopped = threading.Event()  # set when the bus thread has ended (stop, a close fault, an error)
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
        self.stopped.clear()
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
        if self.low_latency:
            from synergait.hardware.realtime import request_short_slice

            self.short_slice = request_short_slice(0.0005)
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
        finally:
            self.stopped.set()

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
            # acted on at the bus time its last byte arrives (no wake-up just for that: the replies'
            # deadline below is the one sleep; a loaded host pays every extra wake-up in latency)
            t = max(end_rx, self.clock()) if self.wire_timing else self.clock()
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
              twin: TwinFn | None = None, seed: int = 0, present: dict[int, int] | None = None,
              imu_noise: ImuNoise = ImuNoise()) -> ServoBus:
    """A bus of emulated devices. ``servo_ids``: IDs (all XM430-W350) or ``{id: model}``; a model that
    is not a servo (:data:`~synergait.hardware.control_table.OPENCR_OP3`) becomes an
    :class:`EmulatedSubController` with ``imu_noise`` (its noise seeded from ``seed``)."""
    models = servo_ids if isinstance(servo_ids, dict) else {i: XM430_W350 for i in servo_ids}
    present = present or {}
    devices: list[EmulatedServo] = []
    for i, m in models.items():
        if m.is_servo:
            devices.append(EmulatedServo(i, m, baud=baud, return_delay=return_delay, present=present.get(i)))
        else:
            devices.append(EmulatedSubController(i, m, baud=baud, return_delay=return_delay, noise=imu_noise,
                                                 seed=seed + 1))
    fault_list = parse_faults(faults) if isinstance(faults, str) or faults is None else list(faults)
    return ServoBus(devices, baud=baud, faults=fault_list, twin=twin, seed=seed)


def emulator_for_config(config, *, faults: str | None = None, wire_timing: bool = True, twin: TwinFn | None = None,
                        return_delay: int | None = None, seed: int = 0, pose: dict[str, float] | None = None,
                        baud: int | None = None, imu_noise: ImuNoise = ImuNoise(),
                        clock: Callable[[], float] = time.monotonic) -> ServoBusEmulator:
    """An emulator holding one servo per joint of a :class:`~synergait.hardware.robot_config.RobotConfig`
    (and its sub-controller, if the config has one).

    Each servo's position limits are the joint's limits in ticks (as a configured robot would have
    them in EEPROM); the horn starts at ``pose`` (joint -> rad, default 0 clipped into the limits).
    """
    from synergait.hardware.conversions import rad_to_ticks

    baud = baud or config.baud_rate
    models = {j.servo_id: j.model for j in config.joints}
    sub = getattr(config, "subcontroller", None)
    if sub is not None:
        models[sub.device_id] = sub.model
    present = {}
    for j in config.joints:
        q = (pose or {}).get(j.name, 0.0)
        q = min(max(q, j.min_rad), j.max_rad)
        present[j.servo_id] = rad_to_ticks(q, j.model, j.zero_offset, j.direction)
    bus = build_bus(models, baud=baud, return_delay=return_delay, faults=faults, twin=twin, seed=seed,
                    present=present, imu_noise=imu_noise)
    for j in config.joints:
        lo, hi = j.tick_limits
        servo = bus.servos[j.servo_id]
        servo.set("min_position_limit", max(0, lo))
        servo.set("max_position_limit", min(j.model.ticks_per_rev - 1, hi))
    return ServoBusEmulator(bus, wire_timing=wire_timing, clock=clock)
