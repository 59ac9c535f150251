"""Robot configuration: joint -> servo ID, direction, zero offset, limits, servo model; bus port and baud.

A TOML file (``hardware/robots/<name>.toml``), validated on load; every error names the file and the
joint. Joint order is the file's order; the driver and the loop work on arrays in that order.

```toml
[robot]
name = "servo_biped"
kind = "op3"               # "op3": the 20 OP3 joints required; "generic": any joints
[bus]
port = "/dev/ttyUSB0"
baud_rate = 2000000
return_delay_us = 0        # written to every servo at start-up (EEPROM, torque off)
watchdog_ms = 100          # bus watchdog armed while the loop runs (0: off)
control_cycle_ms = 8       # the control loop's period (deploy --rate defaults to 1000 / this)
[subcontroller]            # optional: the OpenCR at ID 200 with the IMU, read in the same bulk read
id = 200
model = "OpenCR-OP3"
[defaults]
model = "XM430-W350"
[joints.r_knee]
id = 13
direction = -1             # +1: joint angle and tick count grow together
zero_offset = 0            # ticks added to the model's centre tick (2048) for 0 rad
min = -2.3                 # [rad], joint space
max = 0.1
```
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Sequence

import numpy as np

from synergait.angles import TWO_PI
from synergait.hardware.control_table import BAUD_RATES, ServoModel, servo_model
from synergait.hardware.conversions import rad_to_ticks, ticks_to_rad
from synergait.hardware.errors import RobotConfigError, UnknownServoModelError
from synergait.mjcf.servo_gains import OP3_JOINTS


#: ``[robot] kind``: what each one requires of the joints
KINDS = ("op3", "generic")
_TOP_KEYS = {"robot", "bus", "defaults", "joints", "subcontroller"}
_ROBOT_KEYS = {"name", "kind"}
_BUS_KEYS = {"port", "baud_rate", "return_delay_us", "watchdog_ms", "control_cycle_ms"}
_DEFAULTS_KEYS = {"model"}
_SUB_KEYS = {"id", "model"}
_JOINT_KEYS = {"id", "direction", "zero_offset", "min", "max", "model"}


@dataclass(frozen=True)
class SubControllerConfig:
    """A non-servo device on the bus read each cycle (the OP3's OpenCR with its IMU)."""

    device_id: int
    model: ServoModel


@dataclass(frozen=True)
class JointConfig:
    name: str
    servo_id: int
    direction: int  # +1 / -1
    zero_offset: int  # ticks
    min_rad: float
    max_rad: float
    model: ServoModel

    @property
    def tick_limits(self) -> tuple[int, int]:
        """(low, high) tick limits of this joint (sorted: direction -1 swaps them)."""
        a = rad_to_ticks(self.min_rad, self.model, self.zero_offset, self.direction)
        b = rad_to_ticks(self.max_rad, self.model, self.zero_offset, self.direction)
        return (min(a, b), max(a, b))

    def to_ticks(self, rad: float) -> int:
        return rad_to_ticks(rad, self.model, self.zero_offset, self.direction)

    def to_rad(self, ticks: int) -> float:
        return ticks_to_rad(ticks, self.model, self.zero_offset, self.direction)


@dataclass(frozen=True)
class RobotConfig:
    name: str
    port: str
    baud_rate: int
    joints: tuple[JointConfig, ...]
    return_delay_us: int = 0
    watchdog_ms: int = 100
    source: str = "<memory>"
    control_cycle_ms: float = 8.0
    subcontroller: SubControllerConfig | None = None
    kind: str = "generic"

    @property
    def rate_hz(self) -> float:
        """The configured control rate [Hz] (1000 / ``control_cycle_ms``)."""
        return 1000.0 / self.control_cycle_ms

    def with_port(self, port: str) -> "RobotConfig":
        from dataclasses import replace

        return replace(self, port=port)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(j.servo_id for j in self.joints)

    def joint(self, name: str) -> JointConfig:
        for j in self.joints:
            if j.name == name:
                return j
        raise RobotConfigError(f"{self.source}: no joint {name!r} (joints: {', '.join(self.names)})")

    def joint_of_servo(self, servo_id: int) -> str | None:
        for j in self.joints:
            if j.servo_id == servo_id:
                return j.name
        return None

    def describe_servo(self, servo_id: int | None) -> str:
        if servo_id is None:
            return "the bus"
        name = self.joint_of_servo(servo_id)
        return f"servo ID {servo_id} ({name})" if name else f"servo ID {servo_id}"

    # -- arrays in joint order (resolved once; the per-cycle path is array algebra) --------------
    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) [rad], shape (n_joints,)."""
        return (np.array([j.min_rad for j in self.joints]), np.array([j.max_rad for j in self.joints]))

    def conversion_arrays(self):
        """center+offset (n,), direction (n,), ticks per rad (n,) for vectorised conversions."""
        base = np.array([j.model.center + j.zero_offset for j in self.joints], dtype=float)
        direction = np.array([j.direction for j in self.joints], dtype=float)
        per_rad = np.array([j.model.ticks_per_rev / TWO_PI for j in self.joints])
        return base, direction, per_rad

    def rad_to_ticks(self, q: np.ndarray) -> np.ndarray:
        base, direction, per_rad = self.conversion_arrays()
        return np.rint(base + direction * np.asarray(q, float) * per_rad).astype(np.int64)

    def ticks_to_rad(self, ticks: np.ndarray) -> np.ndarray:
        base, direction, per_rad = self.conversion_arrays()
        return direction * (np.asarray(ticks, float) - base) / per_rad

    def vector(self, angles: dict[str, float], default: np.ndarray | None = None) -> np.ndarray:
        """Joint-name dict -> array in joint order; missing joints from ``default`` (else error)."""
        unknown = set(angles) - set(self.names)
        if unknown:
            raise RobotConfigError(f"{self.source}: unknown joint(s) {', '.join(sorted(unknown))}")
        out = np.empty(len(self.joints))
        for i, j in enumerate(self.joints):
            if j.name in angles:
                out[i] = float(angles[j.name])
            elif default is not None:
                out[i] = default[i]
            else:
                raise RobotConfigError(f"{self.source}: no target for joint {j.name!r}")
        return out


def _int(value, what: str, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise RobotConfigError(f"{where}: {what} must be an integer, got {value!r}")
    return value


def _float(value, what: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise RobotConfigError(f"{where}: {what} must be a finite number, got {value!r}")
    return float(value)


def _table(data: dict, key: str, source: str, allowed: set[str], required: bool = False) -> dict:
    value = data.get(key)
    if value is None:
        if required:
            raise RobotConfigError(f"{source}: missing [{key}] table")
        return {}
    if not isinstance(value, dict):
        raise RobotConfigError(f"{source}: [{key}] must be a table")
    extra = set(value) - allowed
    if extra:
        raise RobotConfigError(f"{source}: unknown key(s) {', '.join(sorted(extra))} in [{key}] "
                               f"(allowed: {', '.join(sorted(allowed))})")
    return value


def parse_config(data: dict, source: str = "<memory>", *, require: Sequence[str] | None = None) -> RobotConfig:
    """Validate a decoded TOML document into a :class:`RobotConfig` (unknown keys and kinds refused)."""
    extra = set(data) - _TOP_KEYS
    if extra:
        raise RobotConfigError(f"{source}: unknown top-level key(s) {', '.join(sorted(extra))} "
                               f"(allowed: {', '.join(sorted(_TOP_KEYS))})")
    robot = _table(data, "robot", source, _ROBOT_KEYS)
    if "bus" not in data:
        raise RobotConfigError(f"{source}: missing [bus] table (port, baud_rate)")
    bus = _table(data, "bus", source, _BUS_KEYS, required=True)
    defaults = _table(data, "defaults", source, _DEFAULTS_KEYS)
    sub_spec = _table(data, "subcontroller", source, _SUB_KEYS)
    name = str(robot.get("name", Path(source).stem))
    kind = robot.get("kind", "generic")
    if kind not in KINDS:
        raise RobotConfigError(f"{source}: [robot] kind {kind!r} is not supported (known: {', '.join(KINDS)}; "
                               "\"op3\" requires the 20 OP3 joints, \"generic\" takes any joints)")
    if kind == "op3" and require is None:
        require = OP3_JOINTS
    port = bus.get("port")
    if not isinstance(port, str) or not port:
        raise RobotConfigError(f"{source}: [bus] port must be a non-empty string")
    baud = _int(bus.get("baud_rate", 1_000_000), "[bus] baud_rate", source)
    if baud not in BAUD_RATES.values():
        raise RobotConfigError(f"{source}: [bus] baud_rate {baud} is not an X-series rate "
                               f"({', '.join(str(b) for b in BAUD_RATES.values())})")
    return_delay_us = _int(bus.get("return_delay_us", 0), "[bus] return_delay_us", source)
    if not 0 <= return_delay_us <= 508 or return_delay_us % 2:
        raise RobotConfigError(f"{source}: [bus] return_delay_us {return_delay_us} must be even, 0..508")
    watchdog_ms = _int(bus.get("watchdog_ms", 100), "[bus] watchdog_ms", source)
    if not 0 <= watchdog_ms <= 127 * 20 or watchdog_ms % 20:
        raise RobotConfigError(f"{source}: [bus] watchdog_ms {watchdog_ms} must be a multiple of 20, 0..2540")
    cycle_ms = _float(bus.get("control_cycle_ms", 8.0), "[bus] control_cycle_ms", source)
    if not 0.5 <= cycle_ms <= 1000.0:
        raise RobotConfigError(f"{source}: [bus] control_cycle_ms {cycle_ms} must be within 0.5..1000")
    subcontroller = None
    if sub_spec:
        where = f"{source}: [subcontroller]"
        sid = _int(sub_spec.get("id", 200), "id", where)
        if not 0 <= sid <= 252:
            raise RobotConfigError(f"{where}: id {sid} outside 0..252")
        try:
            smodel = servo_model(sub_spec.get("model", "OpenCR-OP3"))
        except UnknownServoModelError as exc:
            raise RobotConfigError(f"{where}: {exc}") from None
        if smodel.is_servo:
            raise RobotConfigError(f"{where}: model {smodel.name} is a servo, not a sub-controller")
        subcontroller = SubControllerConfig(sid, smodel)
    default_model = defaults.get("model", "XM430-W350")
    joints_table = data.get("joints")
    if not isinstance(joints_table, dict) or not joints_table:
        raise RobotConfigError(f"{source}: no [joints.<name>] tables")

    joints: list[JointConfig] = []
    seen_ids: dict[int, str] = {}
    for jname, spec in joints_table.items():
        where = f"{source}: joint {jname!r}"
        if not isinstance(spec, dict):
            raise RobotConfigError(f"{where}: must be a table")
        extra = set(spec) - _JOINT_KEYS
        if extra:
            raise RobotConfigError(f"{where}: unknown key(s) {', '.join(sorted(extra))} "
                                   f"(allowed: {', '.join(sorted(_JOINT_KEYS))})")
        if "id" not in spec:
            raise RobotConfigError(f"{where}: missing servo id")
        sid = _int(spec["id"], "id", where)
        if not 0 <= sid <= 252:
            raise RobotConfigError(f"{where}: servo id {sid} outside 0..252")
        if sid in seen_ids:
            raise RobotConfigError(f"{where}: servo id {sid} is already used by joint {seen_ids[sid]!r}")
        seen_ids[sid] = jname
        direction = _int(spec.get("direction", 1), "direction", where)
        if direction not in (1, -1):
            raise RobotConfigError(f"{where}: direction must be 1 or -1, got {direction}")
        try:
            model = servo_model(spec.get("model", default_model))
        except UnknownServoModelError as exc:
            raise RobotConfigError(f"{where}: {exc}") from None
        if not model.is_servo:
            raise RobotConfigError(f"{where}: model {model.name} is not a servo")
        offset = _int(spec.get("zero_offset", 0), "zero_offset", where)
        if not -model.center < offset < model.ticks_per_rev - model.center:
            raise RobotConfigError(f"{where}: zero_offset {offset} ticks moves 0 rad off the servo's range")
        if "min" not in spec or "max" not in spec:
            raise RobotConfigError(f"{where}: needs both min and max [rad]")
        lo = _float(spec["min"], "min", where)
        hi = _float(spec["max"], "max", where)
        if not lo < hi:
            raise RobotConfigError(f"{where}: min {lo} must be below max {hi}")
        joint = JointConfig(jname, sid, direction, offset, lo, hi, model)
        tlo, thi = joint.tick_limits
        if tlo < 0 or thi > model.ticks_per_rev - 1:
            raise RobotConfigError(f"{where}: limits [{lo}, {hi}] rad map to ticks [{tlo}, {thi}], outside the "
                                   f"servo's 0..{model.ticks_per_rev - 1}")
        joints.append(joint)
    if subcontroller is not None and subcontroller.device_id in seen_ids:
        raise RobotConfigError(f"{source}: [subcontroller] id {subcontroller.device_id} is already used by joint "
                               f"{seen_ids[subcontroller.device_id]!r}")
    if require is not None:
        missing = [n for n in require if n not in joints_table]
        if missing:
            raise RobotConfigError(f"{source}: missing joint(s) {', '.join(missing)}")
        if kind == "op3":
            extra_joints = [n for n in joints_table if n not in require]
            if extra_joints:
                raise RobotConfigError(f"{source}: joint(s) {', '.join(extra_joints)} are not OP3 joints "
                                       f"(kind = \"op3\": exactly {', '.join(require)})")
    return RobotConfig(name, port, baud, tuple(joints), return_delay_us, watchdog_ms, source, cycle_ms,
                       subcontroller, kind)


def robots_dir() -> Path:
    return Path(str(resources.files("synergait.hardware"))) / "robots"


def resolve_robot(name_or_path: str | Path) -> Path:
    """A shipped robot name (``"servo_biped"``) or a path to a user's TOML file."""
    from synergait.paths import resolve_bundled

    return resolve_bundled(name_or_path, robots_dir(), ".toml", "robot")


def load_robot(name_or_path: str | Path, *, port: str | None = None) -> RobotConfig:
    """Load and validate a robot config; ``port`` overrides ``[bus] port``."""
    try:
        path = resolve_robot(name_or_path)
    except FileNotFoundError as exc:
        raise RobotConfigError(str(exc)) from None
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RobotConfigError(f"{path}: not a text file (not UTF-8 at byte {exc.start}): a robot config "
                               "is a TOML file") from None
    except OSError as exc:
        raise RobotConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if "\x00" in text:
        raise RobotConfigError(f"{path}: not a text file (NUL bytes): a robot config is a TOML file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotConfigError(f"{path}: not valid TOML: {exc}") from None
    config = parse_config(data, str(path))
    if port is not None:
        config = config.with_port(port)
    return config
