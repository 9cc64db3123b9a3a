"""The Protocol 2.0 codec: e-manual vectors, CRC, stuffing round trips, the stream parser, unit conversions."""

import numpy as np
import pytest

from imgep.hardware.dxl import protocol as p


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def test_crc_check_value_and_table():
    assert p.crc16(b"123456789") == 0xFEE8
    assert p.CRC_TABLE[:4] == (0x0000, 0x8005, 0x800F, 0x000A)


@pytest.mark.parametrize(
    ("packet", "crc"),
    [
        ("FF FF FD 00 01 03 00 01", "19 4E"),
        ("FF FF FD 00 01 07 00 55 00 06 04 26", "65 5D"),
        ("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02", "CE FA"),
        ("FF FF FD 00 01 04 00 55 00", "A1 0C"),
    ],
)
def test_emanual_crc_vectors(packet, crc):
    value = p.crc16(h(packet))
    assert bytes([value & 0xFF, value >> 8]) == h(crc)


def test_builders_match_the_vectors():
    assert p.ping_packet(1) == h("FF FF FD 00 01 03 00 01 19 4E")
    assert p.encode_status(1, 0, h("06 04 26")) == h("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
    assert p.sync_read_packet(0x84, 4, [1, 2]) == h("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA")
    assert p.encode_status(1) == h("FF FF FD 00 01 04 00 55 00 A1 0C")
    assert p.write_packet(1, 30, p.u16(512)) == h("FF FF FD 00 01 07 00 03 1E 00 00 02 53 C5")
    assert p.read_packet(1, 37, 2) == h("FF FF FD 00 01 07 00 02 25 00 02 00 2D 95")


def test_sync_write_layout_and_size_check():
    packet = p.sync_write_packet(30, 2, {1: p.u16(512), 2: p.u16(100)})
    (decoded,) = p.StreamParser().feed(packet)
    assert decoded.id == p.BROADCAST_ID and decoded.instruction == p.Instruction.SYNC_WRITE
    assert decoded.params == h("1E 00 02 00 01 00 02 02 64 00")
    with pytest.raises(p.ImgepError, match="motor 3"):
        p.sync_write_packet(30, 2, {3: b"\x00"})


def test_stuffing_is_applied_and_counted_in_length():
    packet = p.write_packet(1, 0x1E, h("FF FF FD"))
    assert h("FF FF FD FD") in packet[7:]
    assert packet[5] | packet[6] << 8 == len(packet) - 7
    (decoded,) = p.StreamParser().feed(packet)
    assert decoded.params == h("1E 00 FF FF FD")


def _random_params(rng: np.random.Generator) -> bytes:
    """Random bytes with FF FF FD runs spliced in (possibly back to back) so stuffing is exercised."""
    chunks = [rng.integers(0, 256, rng.integers(0, 6), dtype=np.uint8).tobytes() for _ in range(rng.integers(1, 5))]
    runs = [b"\xff\xff\xfd" * int(rng.integers(1, 3)) for _ in chunks]
    return b"".join(c + r for c, r in zip(chunks, runs, strict=True))


def test_stuffing_round_trips_random_params():
    rng = np.random.default_rng(20210)
    for _ in range(300):
        params = _random_params(rng)
        assert p.unstuff(p.stuff(params)) == params
        dxl_id, error = int(rng.integers(0, 253)), int(rng.integers(0, 256))
        (status,) = p.StreamParser().feed(p.encode_status(dxl_id, error, params))
        assert (status.id, status.error, status.params) == (dxl_id, error, params)
        (inst,) = p.StreamParser().feed(p.encode(dxl_id, p.Instruction.WRITE, params))
        assert inst.params == params and inst.error is None


def _stream(rng: np.random.Generator, n: int) -> tuple[bytes, list[tuple[int, bytes]]]:
    packets = [(int(rng.integers(0, 253)), _random_params(rng)) for _ in range(n)]
    return b"".join(p.encode_status(i, 0, x) for i, x in packets), packets


def test_parser_back_to_back_and_split_reads():
    rng = np.random.default_rng(7)
    data, expected = _stream(rng, 20)
    parser = p.StreamParser()
    out, pos = [], 0
    while pos < len(data):
        step = int(rng.integers(1, 9))
        out += parser.feed(data[pos : pos + step])
        pos += step
    assert [(s.id, s.params) for s in out] == expected


def test_parser_skips_leading_garbage():
    garbage = b"\x00\xff\xff\xfd\x01\x02\xff\xff" + h("FF FF FD 00 01 FF FF")  # incl. a header with LEN 0xFFFF
    packets = p.StreamParser().feed(garbage + p.encode_status(3, 0, b"\x01\x02"))
    assert [(s.id, s.params) for s in packets] == [(3, b"\x01\x02")]


def test_parser_resyncs_after_bad_crc():
    bad = bytearray(p.encode_status(1, 0, b"\x10\x20"))
    bad[-1] ^= 0x55
    parser = p.StreamParser()
    packets = parser.feed(bytes(bad) + p.encode_status(2, 0, b"\x30"))
    assert [(s.id, s.params) for s in packets] == [(2, b"\x30")]
    assert parser.crc_errors == 1


def test_status_errors_are_named():
    assert p.error_text(0x87) == "hardware alert, access error"
    assert p.error_text(0x00) == "no error"
    status = p.Packet(3, p.Instruction.STATUS, b"", 0x04)
    with pytest.raises(p.StatusError, match=r"^motor 3: write Goal Position \(addr 30, 2 bytes\): data range error"):
        p.check_status(status, f"write {p.register_name(30, 2)}")
    alert = p.Packet(3, p.Instruction.STATUS, b"", 0x80)
    assert p.check_status(alert, "read") is alert
    with pytest.raises(p.StatusError, match="hardware alert"):
        p.check_status(alert, "read", alert_is_error=True)


def test_control_table_constants():
    assert p.MODEL_NUMBER == 350 and p.TABLE_SIZE == 53
    assert (p.REGISTERS[35].name, p.REGISTERS[35].size) == ("Torque Limit", 2)
    assert p.STATE_ADDR + p.STATE_SIZE - 1 == p.HARDWARE_ERROR_ADDR == 50
    assert p.register_name(37, 14) == "addr 37..50 (14 bytes)"


def test_unit_conversions():
    assert p.POSITION_DIVISOR == 1023
    assert p.deg_to_register(0.0) == 512 and p.deg_to_register(-150) == 0 and p.deg_to_register(150) == 1023
    assert p.deg_to_register(-180) == 0 and p.deg_to_register(180) == 1023
    values = np.arange(1024)
    assert all(p.deg_to_register(p.register_to_deg(int(v))) == v for v in values)
    rng = np.random.default_rng(1)
    for angle in rng.uniform(-150, 150, 200):
        assert abs(p.register_to_deg(p.deg_to_register(float(angle))) - angle) <= 150 / 1023 + 1e-9
