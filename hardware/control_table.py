"""Control tables of the supported Dynamixel X-series servos (Protocol 2.0), one named table per model.

Addresses, sizes, EEPROM/RAM area, access, defaults and value ranges from the ROBOTIS e-Manual
(XM430-W350, model 1020; XL430-W250, model 1060). EEPROM fields are writable only with torque off.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

from synergait.angles import TWO_PI
from synergait.hardware.errors import ControlTableError, UnknownServoModelError

EEPROM = "EEPROM"
RAM = "RAM"


@dataclass(frozen=True)
class Field:
    """One control table item. ``lo``/``hi`` is the static value range (``None``: read-only)."""

    name: str
    address: int
    size: int  # bytes
    area: str  # EEPROM | RAM
    writable: bool
    default: int = 0
    lo: int | None = None
    hi: int | None = None
    signed: bool = False
    allowed: tuple[int, ...] | None = None  # discrete values (operating mode, baud rate)

    @property
    def end(self) -> int:
        return self.address + self.size


# Hardware Error Status (70) bits
HW_INPUT_VOLTAGE = 0
HW_OVERHEATING = 2
HW_MOTOR_ENCODER = 3
HW_ELECTRICAL_SHOCK = 4
HW_OVERLOAD = 5
HARDWARE_ERROR_BITS = MappingProxyType({
    HW_INPUT_VOLTAGE: "input voltage error",
    HW_OVERHEATING: "overheating error",
    HW_MOTOR_ENCODER: "motor encoder error",
    HW_ELECTRICAL_SHOCK: "electrical shock error",
    HW_OVERLOAD: "overload error",
})


def hardware_error_names(status: int) -> list[str]:
    """Names of the set bits of a Hardware Error Status byte, e.g. ``["overload error (bit 5)"]``."""
    return [f"{name} (bit {bit})" for bit, name in HARDWARE_ERROR_BITS.items() if status & (1 << bit)]


# Baud rate register (8) values -> bits per second
BAUD_RATES = MappingProxyType({0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000,
                               5: 3_000_000, 6: 4_000_000, 7: 4_500_000})


def baud_index(baud: int) -> int:
    for index, rate in BAUD_RATES.items():
        if rate == baud:
            return index
    raise ControlTableError(f"baud rate {baud} is not one of the X-series rates {sorted(BAUD_RATES.values())}")


# Operating modes (11)
MODE_CURRENT = 0
MODE_VELOCITY = 1
MODE_POSITION = 3
MODE_EXTENDED_POSITION = 4
MODE_CURRENT_POSITION = 5
MODE_PWM = 16


def _fields_common(model_number: int, *, temperature_limit: int, max_voltage: int, min_voltage: int,
                   velocity_limit: int, pos_gains: tuple[int, int, int], has_current: bool,
                   modes: tuple[int, ...]) -> list[Field]:
    d_gain, i_gain, p_gain = pos_gains
    f = [
        # ---- EEPROM
        Field("model_number", 0, 2, EEPROM, False, model_number),
        Field("model_information", 2, 4, EEPROM, False, 0),
        Field("firmware_version", 6, 1, EEPROM, False, 48),
        Field("id", 7, 1, EEPROM, True, 1, 0, 252),
        Field("baud_rate", 8, 1, EEPROM, True, 1, 0, 7),
        Field("return_delay_time", 9, 1, EEPROM, True, 250, 0, 254),
        Field("drive_mode", 10, 1, EEPROM, True, 0, 0, 13),
        Field("operating_mode", 11, 1, EEPROM, True, MODE_POSITION, 0, 16, allowed=modes),
        Field("secondary_id", 12, 1, EEPROM, True, 255, 0, 255),
        Field("protocol_type", 13, 1, EEPROM, True, 2, 1, 2),
        Field("homing_offset", 20, 4, EEPROM, True, 0, -1044479, 1044479, signed=True),
        Field("moving_threshold", 24, 4, EEPROM, True, 10, 0, 1023),
        Field("temperature_limit", 31, 1, EEPROM, True, temperature_limit, 0, 100),
        Field("max_voltage_limit", 32, 2, EEPROM, True, max_voltage, min_voltage, max_voltage),
        Field("min_voltage_limit", 34, 2, EEPROM, True, min_voltage, min_voltage, max_voltage),
        Field("pwm_limit", 36, 2, EEPROM, True, 885, 0, 885),
    ]
    if has_current:
        f.append(Field("current_limit", 38, 2, EEPROM, True, 1193, 0, 1193))
    f += [
        Field("velocity_limit", 44, 4, EEPROM, True, velocity_limit, 0, 1023),
        Field("max_position_limit", 48, 4, EEPROM, True, 4095, 0, 4095),
        Field("min_position_limit", 52, 4, EEPROM, True, 0, 0, 4095),
        Field("startup_configuration", 60, 1, EEPROM, True, 0, 0, 3),
        Field("shutdown", 63, 1, EEPROM, True, 52, 0, 255),
        # ---- RAM
        Field("torque_enable", 64, 1, RAM, True, 0, 0, 1),
        Field("led", 65, 1, RAM, True, 0, 0, 1),
        Field("status_return_level", 68, 1, RAM, True, 2, 0, 2),
        Field("registered_instruction", 69, 1, RAM, False, 0),
        Field("hardware_error_status", 70, 1, RAM, False, 0),
        Field("velocity_i_gain", 76, 2, RAM, True, 1920, 0, 16383),
        Field("velocity_p_gain", 78, 2, RAM, True, 100, 0, 16383),
        Field("position_d_gain", 80, 2, RAM, True, d_gain, 0, 16383),
        Field("position_i_gain", 82, 2, RAM, True, i_gain, 0, 16383),
        Field("position_p_gain", 84, 2, RAM, True, p_gain, 0, 16383),
        Field("feedforward_2nd_gain", 88, 2, RAM, True, 0, 0, 16383),
        Field("feedforward_1st_gain", 90, 2, RAM, True, 0, 0, 16383),
        Field("bus_watchdog", 98, 1, RAM, True, 0, 0, 127, signed=True),
        Field("goal_pwm", 100, 2, RAM, True, 0, -885, 885, signed=True),
    ]
    if has_current:
        f.append(Field("goal_current", 102, 2, RAM, True, 0, -1193, 1193, signed=True))
    f += [
        Field("goal_velocity", 104, 4, RAM, True, 0, -1023, 1023, signed=True),
        Field("profile_acceleration", 108, 4, RAM, True, 0, 0, 32767),
        Field("profile_velocity", 112, 4, RAM, True, 0, 0, 32767),
        Field("goal_position", 116, 4, RAM, True, 2048, -1048575, 1048575, signed=True),
        Field("realtime_tick", 120, 2, RAM, False, 0),
        Field("moving", 122, 1, RAM, False, 0),
        Field("moving_status", 123, 1, RAM, False, 0),
        Field("present_pwm", 124, 2, RAM, False, 0, signed=True),
        Field("present_current" if has_current else "present_load", 126, 2, RAM, False, 0, signed=True),
        Field("present_velocity", 128, 4, RAM, False, 0, signed=True),
        Field("present_position", 132, 4, RAM, False, 2048, signed=True),
        Field("velocity_trajectory", 136, 4, RAM, False, 0, signed=True),
        Field("position_trajectory", 140, 4, RAM, False, 0, signed=True),
        Field("present_input_voltage", 144, 2, RAM, False, 120),
        Field("present_temperature", 146, 1, RAM, False, 30),
        Field("backup_ready", 147, 1, RAM, False, 0),
    ]
    f += _indirect_fields()
    return f


#: Indirect address / data blocks of the X-series (e-Manual, XM430-W350 and XL430-W250 control tables):
#: (first indirect address item, its address, first indirect data address, count). Indirect Address n
#: (2 bytes, RAM, 64..661, default: the address of its own Indirect Data n) names the item that Indirect
#: Data n (1 byte) reads and writes.
INDIRECT_BLOCKS = ((1, 168, 224, 28), (29, 578, 634, 28))
INDIRECT_TARGET_RANGE = (64, 661)


def _indirect_fields() -> list[Field]:
    out = []
    for first, addr0, data0, count in INDIRECT_BLOCKS:  # in address order
        for k in range(count):
            out.append(Field(f"indirect_address_{first + k}", addr0 + 2 * k, 2, RAM, True, data0 + k,
                             *INDIRECT_TARGET_RANGE))
        for k in range(count):
            out.append(Field(f"indirect_data_{first + k}", data0 + k, 1, RAM, True, 0, 0, 255))
    return out


def indirect_data_map(model: "ServoModel") -> dict[int, int]:
    """Indirect Data address -> the address of its Indirect Address item (empty for models without)."""
    out = {}
    for first, addr0, data0, count in INDIRECT_BLOCKS:
        if ("indirect_data_%d" % first) in model.by_name:
            for k in range(count):
                out[data0 + k] = addr0 + 2 * k
    return out


@dataclass(frozen=True)
class ServoModel:
    """A servo model: its control table and the units of its raw values.

    Position: ``ticks_per_rev`` ticks per revolution, tick ``center`` = 0 rad.
    Velocity unit ``velocity_unit_rpm`` rpm per LSB; current unit ``current_unit_a`` A per LSB
    (``None`` where the model has no current sensing); load unit 0.1 % for models without it.
    """

    name: str
    model_number: int
    fields: tuple[Field, ...]
    ticks_per_rev: int = 4096
    center: int = 2048
    velocity_unit_rpm: float = 0.229
    current_unit_a: float | None = 0.00269
    no_load_speed_rad_s: float = 46.0 * TWO_PI / 60  # at 12 V
    stall_torque_nm: float = 4.1
    stall_current_a: float | None = 2.3  # at 12 V (e-Manual): with the stall torque, the torque constant
    table_size: int = 662
    by_name: Mapping[str, Field] = field(init=False, repr=False, compare=False)
    by_address: Mapping[int, Field] = field(init=False, repr=False, compare=False)
    _overlap_cache: dict = field(init=False, repr=False, compare=False, default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "by_name", MappingProxyType({f.name: f for f in self.fields}))
        object.__setattr__(self, "by_address", MappingProxyType({f.address: f for f in self.fields}))

    @property
    def is_servo(self) -> bool:
        """A servo (has a goal position), not a sub-controller."""
        return "goal_position" in self.by_name

    @property
    def torque_constant(self) -> float | None:
        """Output-shaft torque constant K_t [N m / A] = stall torque / stall current (None: no current
        sensing). XM430-W350 at 12 V: 4.1 N m / 2.3 A = 1.78 N m/A."""
        if self.current_unit_a is None or not self.stall_current_a:
            return None
        return self.stall_torque_nm / self.stall_current_a

    def field(self, name: str) -> Field:
        try:
            return self.by_name[name]
        except KeyError:
            raise ControlTableError(f"servo model {self.name} has no control table item {name!r}") from None

    def fields_in(self, address: int, length: int) -> tuple[Field, ...]:
        """Items that overlap ``[address, address + length)``, in address order (memoised)."""
        key = (address, length)
        hit = self._overlap_cache.get(key)
        if hit is None:
            end = address + length
            hit = tuple(f for f in self.fields if f.address < end and f.end > address)
            self._overlap_cache[key] = hit
        return hit

    def defaults(self) -> bytearray:
        """A fresh control table image (``table_size`` bytes) holding every item's default."""
        mem = bytearray(self.table_size)
        for f in self.fields:
            mem[f.address:f.end] = (f.default & ((1 << (8 * f.size)) - 1)).to_bytes(f.size, "little")
        return mem


XM430_W350 = ServoModel(
    "XM430-W350", 1020,
    tuple(_fields_common(1020, temperature_limit=80, max_voltage=160, min_voltage=95, velocity_limit=200,
                         pos_gains=(0, 0, 800), has_current=True, modes=(0, 1, 3, 4, 5, 16))),
    current_unit_a=0.00269, no_load_speed_rad_s=46.0 * TWO_PI / 60, stall_torque_nm=4.1,
)

XL430_W250 = ServoModel(
    "XL430-W250", 1060,
    tuple(_fields_common(1060, temperature_limit=72, max_voltage=140, min_voltage=60, velocity_limit=265,
                         pos_gains=(4000, 0, 640), has_current=False, modes=(1, 3, 4, 16))),
    current_unit_a=None, no_load_speed_rad_s=57.0 * TWO_PI / 60, stall_torque_nm=1.4, stall_current_a=1.3,
)

# ---- the OP3's sub-controller -----------------------------------------------------------------------
#: ROBOTIS OP3 sub-controller (OpenCR running the ``opencr_op3`` firmware): ID 200, model number 0x7400,
#: firmware 2, 2 Mbps (baud index 4). Control table as the firmware's ``dxl_mem_op3_t`` lays it out and
#: the ROBOTIS framework's ``OPEN-CR.device`` file names it (the framework bulk-reads button,
#: present_voltage, gyro, acc and roll/pitch/yaw each cycle). Units (firmware ``dxl_hw_op3``, ROBOTIS
#: ``open_cr_module``): gyro +-2000 deg/s over +-32800 (16.4 LSB per deg/s), acc +-2 g over +-32768
#: (16384 LSB per g), roll / pitch / yaw 0.1 deg (roll and pitch in -180..180, yaw 0..360), voltage 0.1 V.
#: Gyro and acc are in the board's frame: the framework turns them into the robot frame as
#: (-x, -y, z) (``open_cr_module.cpp``); roll / pitch / yaw are the robot's.
OPENCR_MODEL_NUMBER = 0x7400
OPENCR_ID = 200
GYRO_LSB_PER_DPS = 32800 / 2000
ACC_LSB_PER_G = 32768 / 2
RPY_LSB_PER_DEG = 10.0

OPENCR_OP3 = ServoModel(
    "OpenCR-OP3", OPENCR_MODEL_NUMBER,
    (
        Field("model_number", 0, 2, EEPROM, False, OPENCR_MODEL_NUMBER),
        Field("firmware_version", 2, 1, EEPROM, False, 2),
        Field("id", 3, 1, EEPROM, True, OPENCR_ID, 0, 252),
        Field("baud_rate", 4, 1, EEPROM, True, 4, 0, 7),
        Field("return_delay_time", 5, 1, EEPROM, True, 0, 0, 254),
        Field("status_return_level", 16, 1, EEPROM, True, 2, 0, 2),
        Field("roll_offset", 18, 2, EEPROM, True, 0, -1800, 1800, signed=True),
        Field("pitch_offset", 20, 2, EEPROM, True, 0, -1800, 1800, signed=True),
        Field("yaw_offset", 22, 2, EEPROM, True, 0, -1800, 1800, signed=True),
        Field("dynamixel_power", 24, 1, RAM, True, 1, 0, 1),
        Field("led", 25, 1, RAM, True, 0, 0, 7),
        Field("led_rgb", 26, 2, RAM, True, 0, 0, 32767),
        Field("buzzer", 28, 2, RAM, True, 0, 0, 65535),
        Field("button", 30, 1, RAM, False, 0),
        Field("present_voltage", 31, 1, RAM, False, 120),
        Field("gyro_x", 32, 2, RAM, False, 0, signed=True),
        Field("gyro_y", 34, 2, RAM, False, 0, signed=True),
        Field("gyro_z", 36, 2, RAM, False, 0, signed=True),
        Field("acc_x", 38, 2, RAM, False, 0, signed=True),
        Field("acc_y", 40, 2, RAM, False, 0, signed=True),
        Field("acc_z", 42, 2, RAM, False, int(ACC_LSB_PER_G), signed=True),
        Field("roll", 44, 2, RAM, False, 0, signed=True),
        Field("pitch", 46, 2, RAM, False, 0, signed=True),
        Field("yaw", 48, 2, RAM, False, 0, signed=True),
        Field("imu_control", 50, 1, RAM, True, 0, 0, 255),
    ),
    current_unit_a=None, no_load_speed_rad_s=0.0, stall_torque_nm=0.0, stall_current_a=None, table_size=51,
)
#: the block the control loop bulk-reads from the sub-controller: gyro x y z, acc x y z, roll pitch yaw
IMU_BLOCK = (32, 18)

MODELS: Mapping[str, ServoModel] = MappingProxyType({m.name: m for m in (XM430_W350, XL430_W250, OPENCR_OP3)})
MODELS_BY_NUMBER: Mapping[int, ServoModel] = MappingProxyType({m.model_number: m for m in MODELS.values()})


def servo_model(name_or_number: str | int) -> ServoModel:
    """Look up a model by name (``"XM430-W350"``, case-insensitive) or model number (1020)."""
    if isinstance(name_or_number, int):
        if name_or_number in MODELS_BY_NUMBER:
            return MODELS_BY_NUMBER[name_or_number]
    else:
        for name, model in MODELS.items():
            if name.lower() == str(name_or_number).lower():
                return model
    raise UnknownServoModelError(f"unknown servo model {name_or_number!r} (known: {', '.join(MODELS)})")


# Addresses the driver uses (same on both models)
ADDR_RETURN_DELAY = 9
ADDR_OPERATING_MODE = 11
ADDR_MAX_POSITION = 48
ADDR_MIN_POSITION = 52
ADDR_TORQUE_ENABLE = 64
ADDR_STATUS_RETURN_LEVEL = 68
ADDR_HARDWARE_ERROR = 70
ADDR_BUS_WATCHDOG = 98
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_CURRENT = 126
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132
ADDR_REALTIME_TICK = 120
ADDR_MOVING = 122
ADDR_MOVING_STATUS = 123
ADDR_ID = 7
#: the block the control loop reads each cycle: present current (2), velocity (4), position (4)
STATE_BLOCK = (ADDR_PRESENT_CURRENT, 10)
