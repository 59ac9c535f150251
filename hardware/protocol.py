"""Dynamixel Protocol 2.0 packet codec: CRC-16, byte stuffing, instruction and status packets.

Instruction packet::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | params (stuffed) | CRC_L CRC_H      LEN = len(stuffed params) + 3

Status packet::

    FF FF FD 00 | ID | LEN_L LEN_H | 55 | ERR | params (stuffed) | CRC_L CRC_H  LEN = len(stuffed ERR+params) + 3

Byte stuffing: from INST on, an ``FD`` is inserted after every ``FF FF FD``; LEN counts the stuffed
bytes and the CRC is computed over the stuffed packet. Receivers check the CRC first, then unstuff.
CRC-16/BUYPASS: polynomial 0x8005, init 0, no reflection, no final xor, sent low byte first.

Pure functions over ``bytes``; no I/O. :class:`StreamParser` turns a byte stream (with noise,
partial packets, garbage) into packets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

from synergait.hardware.errors import CrcError, PacketFormatError

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC  # 252

# Instructions
PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
FACTORY_RESET = 0x06
REBOOT = 0x08
CLEAR = 0x10
STATUS = 0x55
SYNC_READ = 0x82
SYNC_WRITE = 0x83
FAST_SYNC_READ = 0x8A
BULK_READ = 0x92
BULK_WRITE = 0x93
FAST_BULK_READ = 0x9A

INSTRUCTION_NAMES = {
    PING: "ping", READ: "read", WRITE: "write", REG_WRITE: "reg_write", ACTION: "action",
    FACTORY_RESET: "factory_reset", REBOOT: "reboot", CLEAR: "clear", STATUS: "status",
    SYNC_READ: "sync_read", SYNC_WRITE: "sync_write", FAST_SYNC_READ: "fast_sync_read",
    BULK_READ: "bulk_read", BULK_WRITE: "bulk_write", FAST_BULK_READ: "fast_bulk_read",
}

# Error byte of a status packet
ERR_ALERT = 0x80  # bit 7: hardware alert, read Hardware Error Status (70)
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7
ERROR_NAMES = {
    0: "ok", ERR_RESULT_FAIL: "result fail", ERR_INSTRUCTION: "instruction error", ERR_CRC: "CRC error",
    ERR_DATA_RANGE: "data range error", ERR_DATA_LENGTH: "data length error",
    ERR_DATA_LIMIT: "data limit error", ERR_ACCESS: "access error",
}


def describe_error(error: int) -> str:
    """``"data limit error"``, ``"ok + hardware alert"`` ... for a status error byte."""
    text = ERROR_NAMES.get(error & 0x7F, f"unknown error {error & 0x7F}")
    return text + (" + hardware alert" if error & ERR_ALERT else "")


def _make_crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _make_crc_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/BUYPASS of ``data`` (continuing from ``crc``); ``crc16(b"123456789") == 0xFEE8``."""
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ byte) & 0xFF]
    return crc


def crc16_bitwise(data: bytes | bytearray, crc: int = 0) -> int:
    """Reference implementation of :func:`crc16`, bit by bit (the oracle for the table version)."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(body: bytes, prefix: bytes = b"") -> bytes:
    """Insert ``FD`` after every ``FF FF FD`` in ``body``.

    ``prefix`` is the packet bytes just before ``body`` (the header up to LEN_H): the SDK looks
    back across the INST boundary, so a body starting ``FD`` after ``... FF FF`` would count. In a
    real packet the byte before INST is LEN_H, so the look-back only matters for LEN_H == 0xFF.
    """
    if b"\xff\xff\xfd" not in bytes(prefix[-2:]) + bytes(body):
        return bytes(body)  # nothing to stuff (the common case): no per-byte loop
    out = bytearray()
    prev2, prev1 = (prefix[-2], prefix[-1]) if len(prefix) >= 2 else (-1, -1)
    for byte in body:
        out.append(byte)
        if byte == 0xFD and prev1 == 0xFF and prev2 == 0xFF:
            out.append(0xFD)
            # after a stuffed FD the pattern restarts
            prev2, prev1 = 0xFD, 0xFD
            continue
        prev2, prev1 = prev1, byte
    return bytes(out)


def unstuff(body: bytes, prefix: bytes = b"") -> bytes:
    """Remove the ``FD`` that :func:`stuff` inserted after every ``FF FF FD``."""
    if b"\xff\xff\xfd" not in bytes(prefix[-2:]) + bytes(body):
        return bytes(body)
    out = bytearray()
    prev2, prev1 = (prefix[-2], prefix[-1]) if len(prefix) >= 2 else (-1, -1)
    i = 0
    n = len(body)
    while i < n:
        byte = body[i]
        out.append(byte)
        if byte == 0xFD and prev1 == 0xFF and prev2 == 0xFF:
            if i + 1 < n and body[i + 1] == 0xFD:
                i += 2
                prev2, prev1 = 0xFD, 0xFD
                continue
        prev2, prev1 = prev1, byte
        i += 1
    return bytes(out)


def _frame(servo_id: int, payload: bytes) -> bytes:
    """Header + ID + LEN + stuffed payload + CRC. ``payload`` starts with INST."""
    if not 0 <= servo_id <= 0xFE:
        raise PacketFormatError(f"servo ID {servo_id} out of range 0..254")
    stuffed = stuff(payload)
    length = len(stuffed) + 2
    if length > 0xFFFF:
        raise PacketFormatError(f"packet for servo ID {servo_id}: length {length} exceeds 65535")
    head = HEADER + bytes((servo_id, length & 0xFF, length >> 8))
    packet = head + stuffed
    crc = crc16(packet)
    return packet + bytes((crc & 0xFF, crc >> 8))


def instruction_packet(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete, stuffed instruction packet with CRC."""
    return _frame(servo_id, bytes((instruction,)) + bytes(params))


def status_packet(servo_id: int, error: int = 0, params: bytes = b"") -> bytes:
    """A complete, stuffed status packet (INST 0x55) with CRC."""
    return _frame(servo_id, bytes((STATUS, error & 0xFF)) + bytes(params))


@dataclass(frozen=True)
class Packet:
    """A decoded packet. ``params`` are unstuffed; ``error`` is set for status packets only."""

    servo_id: int
    instruction: int
    params: bytes
    error: int | None = None
    raw: bytes = b""

    @property
    def name(self) -> str:
        return INSTRUCTION_NAMES.get(self.instruction, f"0x{self.instruction:02X}")


def decode(raw: bytes, *, do_unstuff: bool = True) -> Packet:
    """Decode exactly one packet (header through CRC). Raises :class:`CrcError` / :class:`PacketFormatError`."""
    raw = bytes(raw)
    if len(raw) < 10:
        raise PacketFormatError(f"packet of {len(raw)} bytes is shorter than the 10-byte minimum")
    if raw[:4] != HEADER:
        raise PacketFormatError(f"bad header {raw[:4].hex(' ')} (expected ff ff fd 00)")
    length = raw[5] | (raw[6] << 8)
    if len(raw) != 7 + length:
        raise PacketFormatError(f"servo ID {raw[4]}: LEN says {7 + length} bytes, packet has {len(raw)}")
    if length < 3:
        raise PacketFormatError(f"servo ID {raw[4]}: LEN {length} < 3")
    crc = raw[-2] | (raw[-1] << 8)
    expect = crc16(raw[:-2])
    if crc != expect:
        raise CrcError(f"servo ID {raw[4]}: CRC 0x{crc:04X} does not match computed 0x{expect:04X}")
    payload = raw[7:-2]
    if do_unstuff:
        payload = unstuff(payload, raw[5:7])
    instruction = payload[0]
    if instruction == STATUS:
        if len(payload) < 2:
            raise PacketFormatError(f"servo ID {raw[4]}: status packet without error byte")
        return Packet(raw[4], STATUS, payload[2:], payload[1], raw)
    return Packet(raw[4], instruction, payload[1:], None, raw)


class StreamParser:
    """Incremental packet finder: ``feed(bytes)`` then iterate ``packets()``.

    Garbage before a header is dropped (counted in ``dropped_bytes``); a packet whose CRC fails is
    yielded as a :class:`CrcError` instance (not raised) so a servo can answer it with a CRC error.
    """

    def __init__(self, max_length: int = 4096):
        self.buffer = bytearray()
        self.max_length = max_length
        self.dropped_bytes = 0

    def feed(self, data: bytes) -> None:
        self.buffer.extend(data)

    def clear(self) -> None:
        self.buffer.clear()

    def pending_start(self) -> bool:
        """True while a header (or part of one) sits in the buffer: a packet is arriving."""
        return len(self.buffer) > 0

    def packets(self) -> Iterator[Packet | CrcError]:
        buf = self.buffer
        while True:
            idx = buf.find(HEADER)
            if idx < 0:
                # keep a possible partial header at the end
                keep = 0
                for k in (3, 2, 1):
                    if len(buf) >= k and bytes(buf[-k:]) == HEADER[:k]:
                        keep = k
                        break
                self.dropped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return
            if idx:
                self.dropped_bytes += idx
                del buf[:idx]
            if len(buf) < 7:
                return
            length = buf[5] | (buf[6] << 8)
            if length < 3 or length > self.max_length:
                self.dropped_bytes += 1
                del buf[:1]
                continue
            total = 7 + length
            if len(buf) < total:
                return
            raw = bytes(buf[:total])
            try:
                packet = decode(raw)
            except CrcError as exc:
                del buf[:total]
                exc.raw = raw  # type: ignore[attr-defined]
                yield exc
                continue
            except PacketFormatError:
                self.dropped_bytes += 1
                del buf[:1]
                continue
            del buf[:total]
            yield packet


# --- parameter helpers (little endian) ------------------------------------------------------------
def le(value: int, size: int) -> bytes:
    """``value`` as ``size`` little-endian bytes (two's complement for negatives)."""
    return (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")


def from_le(data: bytes, signed: bool = False) -> int:
    return int.from_bytes(bytes(data), "little", signed=signed)


def ping(servo_id: int) -> bytes:
    return instruction_packet(servo_id, PING)


def read(servo_id: int, address: int, length: int) -> bytes:
    return instruction_packet(servo_id, READ, le(address, 2) + le(length, 2))


def write(servo_id: int, address: int, data: bytes) -> bytes:
    return instruction_packet(servo_id, WRITE, le(address, 2) + bytes(data))


def sync_read(address: int, length: int, ids: list[int], fast: bool = False) -> bytes:
    return instruction_packet(BROADCAST_ID, FAST_SYNC_READ if fast else SYNC_READ,
                              le(address, 2) + le(length, 2) + bytes(ids))


def sync_write(address: int, length: int, data: dict[int, bytes]) -> bytes:
    params = bytearray(le(address, 2) + le(length, 2))
    for servo_id, chunk in data.items():
        if len(chunk) != length:
            raise PacketFormatError(f"sync write to servo ID {servo_id}: {len(chunk)} bytes, expected {length}")
        params.append(servo_id)
        params.extend(chunk)
    return instruction_packet(BROADCAST_ID, SYNC_WRITE, bytes(params))


def fast_sync_read_status(slots: list[tuple[int, int, bytes]]) -> bytes:
    """The single reply frame to a fast sync read: ``[(servo_id, error, data), ...]`` in request order.

    Layout ``FF FF FD 00 FE LEN 55 [ERR ID data CRC]...``: each slot's CRC is the running CRC of the
    frame up to that slot's end, so the last slot's CRC is the packet CRC (what the SDK checks).
    The frame is sent unstuffed (the SDK does not unstuff it).
    """
    body_len = 1 + sum(len(d) + 4 for _, _, d in slots)
    frame = bytearray(HEADER + bytes((BROADCAST_ID, (body_len + 0) & 0xFF, (body_len + 0) >> 8)) + b"\x55")
    # LEN counts INST + slots (the final CRC is the last slot's 2 bytes)
    crc = crc16(frame)
    for servo_id, error, data in slots:
        chunk = bytes((error & 0xFF, servo_id)) + bytes(data)
        crc = crc16(chunk, crc)  # the running CRC, continued (linear, not per slot from the start)
        tail = bytes((crc & 0xFF, crc >> 8))
        frame.extend(chunk + tail)
        crc = crc16(tail, crc)
    return bytes(frame)


def parse_fast_sync_read(frame: bytes, lengths: list[int]) -> list[tuple[int, int, bytes]]:
    """Split a fast sync read frame into ``[(servo_id, error, data)]``; ``lengths`` per slot.

    Checks the packet CRC (the last slot's) and every slot's running CRC.
    """
    frame = bytes(frame)
    if frame[:4] != HEADER or frame[4] != BROADCAST_ID or frame[7] != STATUS:
        raise PacketFormatError(f"not a fast sync read frame: {frame[:8].hex(' ')}")
    out = []
    idx = 8
    for n in lengths:
        end = idx + 2 + n
        if end + 2 > len(frame):
            raise PacketFormatError(f"fast sync read frame of {len(frame)} bytes is too short for its slots")
        crc = frame[end] | (frame[end + 1] << 8)
        if crc != crc16(frame[:end]):
            raise CrcError(f"fast sync read slot of servo ID {frame[idx + 1]}: CRC mismatch")
        out.append((frame[idx + 1], frame[idx], frame[idx + 2:end]))
        idx = end + 2
    return out
