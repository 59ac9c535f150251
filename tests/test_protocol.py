"""Protocol 2.0 codec: e-Manual vectors byte for byte, CRC-16, byte stuffing, stream parsing."""

import pytest
from dynamixel_sdk import PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from synergait.hardware import protocol as P
from synergait.hardware.errors import CrcError, PacketFormatError

SDK = PacketHandler(2.0)

# e-Manual test vectors (DYNAMIXEL-NOTES.md)
PING_1 = bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")
SYNC_READ_132_4_IDS_1_2 = bytes.fromhex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA")
STATUS_1_DATA_166 = bytes.fromhex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0")


def test_crc16_check_value():
    assert P.crc16(b"123456789") == 0xFEE8
    assert P.crc16_bitwise(b"123456789") == 0xFEE8


def test_emanual_ping_vector():
    assert P.ping(1) == PING_1
    pkt = P.decode(PING_1)
    assert (pkt.servo_id, pkt.instruction, pkt.params, pkt.error) == (1, P.PING, b"", None)


def test_emanual_sync_read_vector():
    assert P.sync_read(132, 4, [1, 2]) == SYNC_READ_132_4_IDS_1_2
    pkt = P.decode(SYNC_READ_132_4_IDS_1_2)
    assert (pkt.servo_id, pkt.name, pkt.params) == (0xFE, "sync_read", bytes([0x84, 0, 4, 0, 1, 2]))


def test_emanual_status_vector():
    assert P.status_packet(1, 0, P.le(166, 4)) == STATUS_1_DATA_166
    pkt = P.decode(STATUS_1_DATA_166)
    assert (pkt.servo_id, pkt.error, P.from_le(pkt.params)) == (1, 0, 166)


def test_sdk_builds_the_same_ping_bytes():
    # the SDK's own txPacket framing of a ping, captured through a fake port
    class Port:
        is_using = False
        sent = b""

        def clearPort(self):
            pass

        def writePort(self, packet):
            Port.sent = bytes(packet)
            return len(packet)

    tx = [0] * 10
    tx[4], tx[5], tx[6], tx[7] = 1, 3, 0, P.PING
    assert SDK.txPacket(Port(), tx) == 0
    assert Port.sent == PING_1


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_crc_table_matches_bitwise_and_sdk(data):
    assert P.crc16(data) == P.crc16_bitwise(data) == SDK.updateCRC(0, list(data), len(data))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x55, 0x01]), max_size=60).map(bytes))
def test_stuffing_roundtrip_and_no_header_inside(body):
    stuffed = P.stuff(body)
    assert P.unstuff(stuffed) == body
    # after stuffing, FF FF FD is always followed by FD: no false header inside a packet
    for i in range(len(stuffed) - 2):
        if stuffed[i:i + 3] == b"\xff\xff\xfd":
            assert i + 3 < len(stuffed) and stuffed[i + 3] == 0xFD


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 252), st.sampled_from([P.READ, P.WRITE, P.SYNC_WRITE, P.BULK_READ]),
       st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x7F, 0xFE]), max_size=80).map(bytes))
def test_instruction_packets_survive_encode_decode(servo_id, inst, params):
    raw = P.instruction_packet(servo_id, inst, params)
    pkt = P.decode(raw)
    assert (pkt.servo_id, pkt.instruction, pkt.params) == (servo_id, inst, params)
    # the SDK's framing (stuffing + CRC) of the same packet gives the same bytes
    tx = [0] * (len(params) + 10)
    tx[4], tx[7] = servo_id, inst
    tx[5], tx[6] = (len(params) + 3) & 0xFF, (len(params) + 3) >> 8
    tx[8:8 + len(params)] = list(params)
    framed = SDK.addStuffing(tx)
    n = framed[5] + (framed[6] << 8) + 7
    framed[:4] = [0xFF, 0xFF, 0xFD, 0x00]
    crc = SDK.updateCRC(0, framed, n - 2)
    framed[n - 2], framed[n - 1] = crc & 0xFF, crc >> 8
    assert bytes(framed[:n]) == raw


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 252), st.integers(0, 255),
       st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x12]), max_size=40).map(bytes),
       st.integers(0, 12), st.integers(0, 1 << 30))
def test_status_packets_survive_and_any_flipped_bit_is_caught(servo_id, error, params, flip_at, bit):
    raw = P.status_packet(servo_id, error, params)
    pkt = P.decode(raw)
    assert (pkt.servo_id, pkt.error, pkt.params) == (servo_id, error, params)
    broken = bytearray(raw)
    pos = 7 + flip_at % (len(raw) - 7)  # a payload or CRC byte
    broken[pos] ^= 1 << (bit % 8)
    with pytest.raises(CrcError, match=f"servo ID {servo_id}"):
        P.decode(bytes(broken))


def test_decode_rejects_bad_frames_with_specific_messages():
    with pytest.raises(PacketFormatError, match="shorter than the 10-byte minimum"):
        P.decode(b"\xff\xff\xfd\x00\x01")
    with pytest.raises(PacketFormatError, match="bad header"):
        P.decode(b"\xff\xff\xfe\x00\x01\x03\x00\x01\x19\x4e")
    with pytest.raises(PacketFormatError, match="servo ID 1: LEN says 10 bytes, packet has 11"):
        P.decode(PING_1 + b"\x00")
    with pytest.raises(CrcError, match=r"servo ID 1: CRC 0x4E18 does not match computed 0x4E19"):
        P.decode(PING_1[:-2] + b"\x18\x4e")


def test_stream_parser_skips_garbage_and_joins_split_packets():
    parser = P.StreamParser()
    stream = b"\x00\x13\xff" + PING_1 + STATUS_1_DATA_166[:5]
    parser.feed(stream)
    out = list(parser.packets())
    assert [p.instruction for p in out] == [P.PING]
    assert parser.dropped_bytes == 3
    parser.feed(STATUS_1_DATA_166[5:] + PING_1[:-1] + b"\x00")
    out = list(parser.packets())
    assert isinstance(out[0], P.Packet) and out[0].error == 0 and P.from_le(out[0].params) == 166
    assert isinstance(out[1], CrcError)
    assert len(parser.buffer) == 0


def test_fast_sync_read_frame_layout_and_parse():
    slots = [(1, 0, bytes([1, 2, 3, 4])), (2, 0x80, bytes([5, 6, 7, 8]))]
    frame = P.fast_sync_read_status(slots)
    assert frame[:8] == bytes.fromhex("FF FF FD 00 FE 11 00 55")
    assert len(frame) == 7 + 0x11
    assert frame[8:10] == bytes([0, 1]) and frame[16:18] == bytes([0x80, 2])
    # the last slot's CRC is the packet CRC (what the SDK checks)
    assert P.from_le(frame[-2:]) == P.crc16(frame[:-2])
    assert P.parse_fast_sync_read(frame, [4, 4]) == slots
    broken = bytearray(frame)
    broken[10] ^= 0xFF
    with pytest.raises(CrcError, match="servo ID 1"):
        P.parse_fast_sync_read(bytes(broken), [4, 4])


def test_describe_error_names_code_and_alert():
    assert P.describe_error(0x86) == "data limit error + hardware alert"
    assert P.describe_error(0) == "ok"


def test_sdk_unstuffing_agrees_except_its_in_place_quirk():
    # ordinary stuffed data: the SDK's receive side gives the same bytes as ours
    params = bytes.fromhex("01 FF FF FD 02 FF FF FD FD")
    raw = P.status_packet(1, 0, params)
    assert bytes(SDK.removeStuffing(list(raw))[9:9 + len(params)]) == params == P.decode(raw).params
    # dynamixel_sdk 4.1.0 unstuffs in place and reads bytes it has already overwritten: after a
    # removed FD, "FF FD FD" is taken for stuffing too. Our decoder keeps the data.
    params = bytes.fromhex("FF FF FD FF FD FD")
    raw = P.status_packet(0, 0, params)
    assert P.decode(raw).params == params
    assert bytes(SDK.removeStuffing(list(raw))[9:9 + len(params)]) != params


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 252), st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x33]),
                                                       max_size=20).map(bytes)), min_size=1, max_size=6),
       st.lists(st.integers(1, 17), min_size=1, max_size=30))
def test_stream_parser_is_independent_of_chunking(packets, cuts):
    stream = b"".join(P.status_packet(i, 0, d) for i, d in packets)
    parser = P.StreamParser()
    out, pos, k = [], 0, 0
    while pos < len(stream):
        step = cuts[k % len(cuts)]
        parser.feed(stream[pos:pos + step])
        out.extend(parser.packets())
        pos, k = pos + step, k + 1
    assert [(p.servo_id, p.params) for p in out] == packets
