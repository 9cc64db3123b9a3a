"""Dynamixel Protocol 2.0 codec and XL-320 control table (robot spec §1.2, §4.1 item 1); pure, no I/O.

Packet: FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H. From INST to the last param every
FF FF FD gets an extra FD; LEN counts the stuffed bytes plus the CRC, and the CRC covers the stuffed bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from imgep.errors import ImgepError

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 252
MAX_PACKET_LENGTH = 1024  # LEN above this is treated as a bad header (XL-320 packets are far shorter)


class Instruction(IntEnum):
    """Protocol 2.0 instruction codes (Fast Sync/Bulk Read are not supported by the XL-320)."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    BULK_READ = 0x92
    BULK_WRITE = 0x93


ALERT_BIT = 0x80
ERROR_NAMES = {
    1: "result fail",
    2: "instruction error",
    3: "crc error",
    4: "data range error",
    5: "data length error",
    6: "data limit error",
    7: "access error",
}


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16/BUYPASS (poly 0x8005, init 0, MSB first, no final XOR) of ``data``."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]
    return crc


def stuff(body: bytes) -> bytes:
    """Insert an FD after every FF FF FD run of ``body`` (INST..params)."""
    return bytes(body).replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


def unstuff(body: bytes) -> bytes:
    """Undo :func:`stuff`."""
    return bytes(body).replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


@dataclass(frozen=True)
class Packet:
    """A decoded packet; ``error`` is the ERR byte for status packets and None for instructions."""

    id: int
    instruction: int
    params: bytes = b""
    error: int | None = None

    @property
    def is_status(self) -> bool:
        return self.instruction == Instruction.STATUS


def encode(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """Frame INST + params for ``dxl_id``: stuff, add the length and the CRC."""
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes([dxl_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def encode_status(dxl_id: int, error: int = 0, params: bytes = b"") -> bytes:
    """A status packet (INST 0x55, then the ERR byte, then params)."""
    return encode(dxl_id, Instruction.STATUS, bytes([error]) + bytes(params))


def u16(value: int) -> bytes:
    """Little-endian 2 bytes."""
    return int(value).to_bytes(2, "little")


def ping_packet(dxl_id: int) -> bytes:
    return encode(dxl_id, Instruction.PING)


def read_packet(dxl_id: int, address: int, size: int) -> bytes:
    return encode(dxl_id, Instruction.READ, u16(address) + u16(size))


def write_packet(dxl_id: int, address: int, data: bytes) -> bytes:
    return encode(dxl_id, Instruction.WRITE, u16(address) + bytes(data))


def reg_write_packet(dxl_id: int, address: int, data: bytes) -> bytes:
    return encode(dxl_id, Instruction.REG_WRITE, u16(address) + bytes(data))


def action_packet(dxl_id: int = BROADCAST_ID) -> bytes:
    return encode(dxl_id, Instruction.ACTION)


def reboot_packet(dxl_id: int) -> bytes:
    return encode(dxl_id, Instruction.REBOOT)


def sync_read_packet(address: int, size: int, ids: list[int] | tuple[int, ...]) -> bytes:
    return encode(BROADCAST_ID, Instruction.SYNC_READ, u16(address) + u16(size) + bytes(ids))


def sync_write_packet(address: int, size: int, data: dict[int, bytes]) -> bytes:
    """One Sync Write of ``size`` bytes at ``address`` for each ``{id: data}``."""
    params = bytearray(u16(address) + u16(size))
    for dxl_id, chunk in data.items():
        if len(chunk) != size:
            raise ImgepError(f"motor {dxl_id}: sync write addr {address}: {len(chunk)} bytes, expected {size}")
        params += bytes([dxl_id]) + bytes(chunk)
    return encode(BROADCAST_ID, Instruction.SYNC_WRITE, bytes(params))


def error_text(error: int) -> str:
    """Human text for an ERR byte, e.g. 'hardware alert, access error'."""
    parts = ["hardware alert"] if error & ALERT_BIT else []
    code = error & 0x7F
    if code:
        parts.append(ERROR_NAMES.get(code, f"error {code}"))
    return ", ".join(parts) or "no error"


class StatusError(ImgepError):
    """A status packet whose ERR byte reports a failure; ``motor_id`` and ``error`` keep the facts."""

    def __init__(self, motor_id: int, error: int, operation: str) -> None:
        super().__init__(f"motor {motor_id}: {operation}: {error_text(error)} (ERR 0x{error:02X})")
        self.motor_id, self.error, self.operation = motor_id, error, operation


def check_status(packet: Packet, operation: str, alert_is_error: bool = False) -> Packet:
    """Raise StatusError if ``packet`` reports an instruction error (or the alert bit, if asked)."""
    error = packet.error or 0
    if error & 0x7F or (alert_is_error and error & ALERT_BIT):
        raise StatusError(packet.id, error, operation)
    return packet


def decode(frame: bytes) -> Packet:
    """Decode one complete frame whose CRC is already checked."""
    body = unstuff(frame[7:-2])
    if body[0] == Instruction.STATUS:
        return Packet(frame[4], body[0], body[2:], body[1])
    return Packet(frame[4], body[0], body[1:])


class StreamParser:
    """Incremental parser: feed bytes, get complete packets; skips garbage and resyncs after a bad header/CRC."""

    def __init__(self) -> None:
        self._buffer = bytearray()
        self.crc_errors = 0
        self.bad_headers = 0

    def feed(self, data: bytes) -> list[Packet]:
        self._buffer += data
        packets = []
        while (packet := self._next()) is not None:
            packets.append(packet)
        return packets

    def clear(self) -> None:
        self._buffer.clear()

    def _next(self) -> Packet | None:
        buf = self._buffer
        while True:
            start = buf.find(HEADER)
            if start < 0:
                del buf[: max(0, len(buf) - 3)]  # keep a possible partial header
                return None
            del buf[:start]
            if len(buf) < 7:
                return None
            length = buf[5] | buf[6] << 8
            if not 3 <= length <= MAX_PACKET_LENGTH or buf[4] == 0xFF:
                self.bad_headers += 1
                del buf[:1]
                continue
            if len(buf) < 7 + length:
                return None
            frame = bytes(buf[: 7 + length])
            if crc16(frame[:-2]) != (frame[-2] | frame[-1] << 8):
                self.crc_errors += 1
                del buf[:1]
                continue
            del buf[: 7 + length]
            return decode(frame)


@dataclass(frozen=True)
class Register:
    """One control-table entry: name, address, size, EEPROM area, writable, and the valid range."""

    name: str
    address: int
    size: int
    eeprom: bool = False
    writable: bool = True
    low: int = 0
    high: int = 0


CONTROL_TABLE = (
    Register("Model Number", 0, 2, True, False),
    Register("Firmware Version", 2, 1, True, False),
    Register("ID", 3, 1, True, True, 0, MAX_ID),
    Register("Baud Rate", 4, 1, True, True, 0, 3),
    Register("Return Delay Time", 5, 1, True, True, 0, 254),
    Register("CW Angle Limit", 6, 2, True, True, 0, 1023),
    Register("CCW Angle Limit", 8, 2, True, True, 0, 1023),
    Register("Control Mode", 11, 1, True, True, 1, 2),
    Register("Temperature Limit", 12, 1, True, True, 0, 150),
    Register("Min Voltage Limit", 13, 1, True, True, 50, 250),
    Register("Max Voltage Limit", 14, 1, True, True, 50, 250),
    Register("Max Torque", 15, 2, True, True, 0, 1023),
    Register("Status Return Level", 17, 1, True, True, 0, 2),
    Register("Shutdown", 18, 1, True, True, 0, 7),
    Register("Torque Enable", 24, 1, False, True, 0, 1),
    Register("LED", 25, 1, False, True, 0, 7),
    Register("D Gain", 27, 1, False, True, 0, 254),
    Register("I Gain", 28, 1, False, True, 0, 254),
    Register("P Gain", 29, 1, False, True, 0, 254),
    Register("Goal Position", 30, 2, False, True, 0, 1023),
    Register("Moving Speed", 32, 2, False, True, 0, 2047),
    Register("Torque Limit", 35, 2, False, True, 0, 1023),
    Register("Present Position", 37, 2, False, False),
    Register("Present Speed", 39, 2, False, False),
    Register("Present Load", 41, 2, False, False),
    Register("Present Voltage", 45, 1, False, False),
    Register("Present Temperature", 46, 1, False, False),
    Register("Registered", 47, 1, False, False),
    Register("Moving", 49, 1, False, False),
    Register("Hardware Error Status", 50, 1, False, False),
    Register("Punch", 51, 2, False, True, 0, 1023),
)
REGISTERS = {reg.address: reg for reg in CONTROL_TABLE}
TABLE_SIZE = 53
MODEL_NUMBER = 350

MODEL_NUMBER_ADDR, FIRMWARE_ADDR, ID_ADDR, RETURN_DELAY_ADDR = 0, 2, 3, 5
CW_LIMIT_ADDR, CCW_LIMIT_ADDR, TEMPERATURE_LIMIT_ADDR, MAX_TORQUE_ADDR = 6, 8, 12, 15
STATUS_RETURN_LEVEL_ADDR, SHUTDOWN_ADDR = 17, 18
TORQUE_ENABLE_ADDR, LED_ADDR, D_GAIN_ADDR, I_GAIN_ADDR, P_GAIN_ADDR = 24, 25, 27, 28, 29
GOAL_POSITION_ADDR, MOVING_SPEED_ADDR, TORQUE_LIMIT_ADDR = 30, 32, 35
PRESENT_POSITION_ADDR, PRESENT_SPEED_ADDR, PRESENT_LOAD_ADDR = 37, 39, 41
PRESENT_VOLTAGE_ADDR, PRESENT_TEMPERATURE_ADDR, REGISTERED_ADDR, MOVING_ADDR = 45, 46, 47, 49
HARDWARE_ERROR_ADDR, PUNCH_ADDR = 50, 51
STATE_ADDR, STATE_SIZE = 37, 14  # Present Position .. Hardware Error Status, one contiguous block

SHUTDOWN_OVERLOAD, SHUTDOWN_OVERHEATING, SHUTDOWN_VOLTAGE = 0x01, 0x02, 0x04

POSITION_DIVISOR = 1023  # pypot's convention: 300° over 1023 units (rustypot uses 1024; < 0.15° apart)
POSITION_RANGE_DEG = 300.0
SPEED_UNIT_DEG_S = 0.666  # joint-mode Moving Speed unit (≈0.111 rpm)
MAX_SPEED_DEG_S = 684.0  # no-load speed at 7.4 V; Moving Speed 0 means this


def deg_to_register(angle_deg: float) -> int:
    """Motor angle (deg, 0 at centre) to a Goal/Present Position value, clamped to 0..1023."""
    value = round(POSITION_DIVISOR * (angle_deg + POSITION_RANGE_DEG / 2) / POSITION_RANGE_DEG)
    return min(max(value, 0), POSITION_DIVISOR)


def register_to_deg(value: int) -> float:
    """Position register value to motor angle in degrees."""
    return POSITION_RANGE_DEG * value / POSITION_DIVISOR - POSITION_RANGE_DEG / 2


def register_name(address: int, size: int) -> str:
    """'Present Position (addr 37, 2 bytes)' or 'addr 37..50 (14 bytes)' for a span that is not one register."""
    reg = REGISTERS.get(address)
    if reg is not None and reg.size == size:
        return f"{reg.name} (addr {address}, {size} bytes)"
    return f"addr {address}..{address + size - 1} ({size} bytes)"
