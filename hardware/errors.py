"""Errors raised by ``synergait.hardware`` (servo buses, their emulator and deployment).

Every message names the servo (ID and, where known, the joint), the file or the packet at fault.
"""

from __future__ import annotations


class HardwareError(Exception):
    """Base class of everything ``synergait.hardware`` raises."""


# --- packets -------------------------------------------------------------------------------------
class ProtocolError(HardwareError):
    """A Protocol 2.0 packet that cannot be decoded."""


class CrcError(ProtocolError):
    """A packet whose CRC-16 does not match its bytes."""


class PacketFormatError(ProtocolError):
    """Bad header, length, reserved byte or parameter layout."""


# --- control table and conversions ---------------------------------------------------------------
class ControlTableError(HardwareError):
    """An address, size or value the servo model's control table does not have or allow."""


class UnknownServoModelError(ControlTableError):
    """A servo model name or model number that this package does not know."""


# --- robot configuration -------------------------------------------------------------------------
class RobotConfigError(HardwareError):
    """A robot configuration file that is malformed or inconsistent (message names file and joint)."""


# --- talking to a bus ----------------------------------------------------------------------------
class CommError(HardwareError):
    """A status packet that did not arrive or arrived broken.

    ``servo_id`` is the servo that failed (None when the whole transaction failed), ``result`` the
    dynamixel-sdk result code (``COMM_RX_TIMEOUT`` -3001, ``COMM_RX_CORRUPT`` -3002, ...).
    """

    def __init__(self, message: str, servo_id: int | None = None, result: int | None = None):
        super().__init__(message)
        self.servo_id = servo_id
        self.result = result


class CommTimeoutError(CommError):
    """No status packet within the SDK's packet timeout."""


class CommCorruptError(CommError):
    """A status packet with a bad CRC or a broken frame."""


class PortError(HardwareError):
    """The serial port cannot be opened, or it closed / failed under us."""


class ServoModelMismatchError(HardwareError):
    """A servo answered a ping with a model number other than the configuration's."""


class ServoHardwareError(HardwareError):
    """A servo raised its hardware alert; ``bits`` names the Hardware Error Status bits."""

    def __init__(self, message: str, servo_id: int, joint: str | None, status: int, bits: list[str]):
        super().__init__(message)
        self.servo_id = servo_id
        self.joint = joint
        self.status = status
        self.bits = bits


class ServoStatusError(HardwareError):
    """A servo answered an instruction with a non-zero error byte (range, limit, access ...)."""

    def __init__(self, message: str, servo_id: int, error: int):
        super().__init__(message)
        self.servo_id = servo_id
        self.error = error


# --- emulator / deploy ---------------------------------------------------------------------------
class FaultSpecError(HardwareError):
    """A ``--faults`` specification that cannot be parsed."""


class DeployError(HardwareError):
    """A deployment that cannot start (bad provider output, unknown joint, ...)."""


class BusCapacityError(DeployError):
    """A control rate above what the bus can carry (the message names the option and the capacity)."""
