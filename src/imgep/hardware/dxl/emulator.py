"""An XL-320 chain emulator answering real Protocol 2.0 packets, with fault knobs and a pty transport (spec §4.4).

``Chain`` holds one 53-byte register file per id and answers instruction packets the way the e-manual describes
(EEPROM lock, range checks, status return level, sync read in id-list order). ``advance(dt)`` runs a simple
dynamics model: position slews toward the goal at Moving Speed, temperature rises with motion and decays, and
overheating sets Hardware Error Status, the alert bit and Torque Limit = 0. ``PtyEmulator`` serves a chain on a
pseudo-terminal so pyserial and dynamixel-sdk open its ``port`` as a serial device.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field

from imgep.hardware.dxl import protocol as p
from imgep.hardware.dxl.protocol import Instruction, Packet

ERR_INSTRUCTION, ERR_CRC, ERR_RANGE, ERR_LENGTH, ERR_LIMIT, ERR_ACCESS = 2, 3, 4, 5, 6, 7
AMBIENT_C = 28.0
HEAT_PER_DEG = 0.02  # °C per degree moved (a made-up, fast-heating model)
COOLING_PER_S = 0.05  # fraction of the excess over ambient lost per second
UNITS_PER_DEG = p.POSITION_DIVISOR / p.POSITION_RANGE_DEG

DEFAULTS = {
    p.MODEL_NUMBER_ADDR: (p.MODEL_NUMBER, 2),
    p.FIRMWARE_ADDR: (29, 1),
    4: (3, 1),
    p.RETURN_DELAY_ADDR: (250, 1),
    p.CW_LIMIT_ADDR: (0, 2),
    p.CCW_LIMIT_ADDR: (1023, 2),
    11: (2, 1),
    p.TEMPERATURE_LIMIT_ADDR: (65, 1),
    13: (60, 1),
    14: (90, 1),
    p.MAX_TORQUE_ADDR: (1023, 2),
    p.STATUS_RETURN_LEVEL_ADDR: (2, 1),
    p.SHUTDOWN_ADDR: (3, 1),
    p.P_GAIN_ADDR: (32, 1),
    p.GOAL_POSITION_ADDR: (512, 2),
    p.TORQUE_LIMIT_ADDR: (1023, 2),
    p.PRESENT_POSITION_ADDR: (512, 2),
    p.PRESENT_VOLTAGE_ADDR: (74, 1),
    p.PRESENT_TEMPERATURE_ADDR: (int(AMBIENT_C), 1),
    p.PUNCH_ADDR: (32, 2),
}


class XL320:
    """One motor: its register file, a float position/temperature state, and the e-manual write rules."""

    def __init__(self, dxl_id: int) -> None:
        self.regs = bytearray(p.TABLE_SIZE)
        for address, (value, size) in DEFAULTS.items():
            self.regs[address : address + size] = value.to_bytes(size, "little")
        self.regs[p.ID_ADDR] = dxl_id
        self.position = 512.0
        self.temperature = AMBIENT_C
        self.forced_error = 0  # fault knob: OR-ed into every status ERR byte
        self.pending: tuple[int, bytes] | None = None  # a Reg Write waiting for Action

    @property
    def id(self) -> int:
        return self.regs[p.ID_ADDR]

    def get(self, address: int) -> int:
        size = p.REGISTERS[address].size
        return int.from_bytes(self.regs[address : address + size], "little")

    def put(self, address: int, value: int) -> None:
        size = p.REGISTERS[address].size
        self.regs[address : address + size] = int(value).to_bytes(size, "little")

    def status_error(self, code: int = 0) -> int:
        alert = p.ALERT_BIT if self.regs[p.HARDWARE_ERROR_ADDR] else 0
        return code | alert | self.forced_error

    def read(self, address: int, size: int) -> tuple[int, bytes]:
        if size < 1 or address + size > p.TABLE_SIZE:
            return ERR_LENGTH, b""
        return 0, bytes(self.regs[address : address + size])

    def check_write(self, address: int, data: bytes) -> int:
        """The ERR code a write of ``data`` at ``address`` would get (0 if it is accepted)."""
        end = address + len(data)
        if not data or end > p.TABLE_SIZE:
            return ERR_LENGTH
        for reg in p.CONTROL_TABLE:
            if reg.address + reg.size <= address or reg.address >= end:
                continue
            if reg.address < address or reg.address + reg.size > end:
                return ERR_LENGTH  # a partial register
            if not reg.writable or (reg.eeprom and self.regs[p.TORQUE_ENABLE_ADDR]):
                return ERR_ACCESS
            value = int.from_bytes(data[reg.address - address : reg.address - address + reg.size], "little")
            if not reg.low <= value <= reg.high:
                return ERR_RANGE
            if reg.address == p.GOAL_POSITION_ADDR and not self.get(p.CW_LIMIT_ADDR) <= value <= self.get(
                p.CCW_LIMIT_ADDR
            ):
                return ERR_LIMIT
        return 0

    def write(self, address: int, data: bytes) -> int:
        code = self.check_write(address, data)
        if code == 0:
            for reg in p.CONTROL_TABLE:
                if address <= reg.address < address + len(data):
                    offset = reg.address - address
                    self.regs[reg.address : reg.address + reg.size] = data[offset : offset + reg.size]
            self._refresh_moving()
        return code

    def reboot(self) -> None:
        """Power-cycle: RAM back to defaults (torque off, Torque Limit = Max Torque, no error); EEPROM kept."""
        self.regs[p.TORQUE_ENABLE_ADDR] = 0
        self.regs[p.HARDWARE_ERROR_ADDR] = 0
        self.put(p.TORQUE_LIMIT_ADDR, self.get(p.MAX_TORQUE_ADDR))
        self.put(p.GOAL_POSITION_ADDR, round(self.position))

    def advance(self, dt: float) -> None:
        """Slew toward the goal at Moving Speed, heat with motion, cool toward ambient, trip on overheating."""
        moved = 0.0
        if self.regs[p.TORQUE_ENABLE_ADDR] and self.get(p.TORQUE_LIMIT_ADDR) > 0:
            goal = min(max(self.get(p.GOAL_POSITION_ADDR), self.get(p.CW_LIMIT_ADDR)), self.get(p.CCW_LIMIT_ADDR))
            speed_units = self.get(p.MOVING_SPEED_ADDR) & 0x3FF
            speed = min(speed_units * p.SPEED_UNIT_DEG_S, p.MAX_SPEED_DEG_S) if speed_units else p.MAX_SPEED_DEG_S
            step = min(abs(goal - self.position), speed * UNITS_PER_DEG * dt)
            moved = step if goal >= self.position else -step
            self.position += moved
        self._update_present(moved, dt)
        self.temperature += HEAT_PER_DEG * abs(moved) / UNITS_PER_DEG
        self.temperature -= (self.temperature - AMBIENT_C) * min(1.0, COOLING_PER_S * dt)
        self._check_overheat()

    def _update_present(self, moved: float, dt: float) -> None:
        self.put(p.PRESENT_POSITION_ADDR, round(self.position))
        speed = round(abs(moved) / UNITS_PER_DEG / dt / p.SPEED_UNIT_DEG_S) if dt > 0 else 0
        self.put(p.PRESENT_SPEED_ADDR, min(speed, 1023) | (0x400 if moved < 0 else 0))
        self._refresh_moving(moved)

    def _refresh_moving(self, moved: float = 0.0) -> None:
        goal = self.get(p.GOAL_POSITION_ADDR)
        torque_on = bool(self.regs[p.TORQUE_ENABLE_ADDR]) and self.get(p.TORQUE_LIMIT_ADDR) > 0
        self.regs[p.MOVING_ADDR] = int(moved != 0 or (torque_on and abs(goal - self.position) >= 1))

    def _check_overheat(self) -> None:
        self.regs[p.PRESENT_TEMPERATURE_ADDR] = min(255, max(0, round(self.temperature)))
        if self.temperature > self.regs[p.TEMPERATURE_LIMIT_ADDR]:
            self.regs[p.HARDWARE_ERROR_ADDR] |= p.SHUTDOWN_OVERHEATING
            if self.regs[p.SHUTDOWN_ADDR] & p.SHUTDOWN_OVERHEATING:
                self.put(p.TORQUE_LIMIT_ADDR, 0)


@dataclass
class Faults:
    """Fault knobs. Reply indices count every status packet the chain sends, from 0."""

    corrupt_replies: set[int] = field(default_factory=set)  # corrupt the CRC of these replies
    corrupt_ids: set[int] = field(default_factory=set)  # always corrupt replies from these ids
    drop_ids: set[int] = field(default_factory=set)  # these ids act but never answer
    drop_next: int = 0  # drop this many next replies
    late_next: int = 0  # hold this many next replies until the next instruction arrives


class Chain:
    """A daisy chain of XL-320s answering instruction packets (bytes in, bytes out)."""

    def __init__(self, ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6)) -> None:
        self.motors = {i: XL320(i) for i in ids}
        self.faults = Faults()
        self.instructions: list[Packet] = []  # every instruction seen, in order
        self.replies_sent = 0
        self._parser = p.StreamParser()
        self._late: list[bytes] = []
        self._lock = threading.Lock()

    def unplug(self, dxl_id: int) -> None:
        """Remove a motor from the chain (a 'missing id')."""
        self.motors.pop(dxl_id)

    def advance(self, dt: float) -> None:
        with self._lock:
            for motor in self.motors.values():
                motor.advance(dt)

    def feed(self, data: bytes) -> bytes:
        """Parse incoming bytes and return what the chain puts on the wire in answer."""
        out = bytearray()
        with self._lock:
            for packet in self._parser.feed(data):
                if packet.is_status:
                    continue  # another device's status (or our own echo)
                out += b"".join(self._late)
                self._late.clear()
                self.instructions.append(packet)
                for reply in self.handle(packet):
                    out += self._deliver(reply)
        return bytes(out)

    def writes(self, address: int) -> dict[int, bytes]:
        """The last data written at ``address`` per id, over Write, Reg Write and Sync Write instructions."""
        seen: dict[int, bytes] = {}
        for packet in self.instructions:
            for dxl_id, start, data in _write_targets(packet, self.motors):
                if start == address:
                    seen[dxl_id] = data
        return seen

    def _deliver(self, reply: bytes) -> bytes:
        index, dxl_id = self.replies_sent, reply[4]
        self.replies_sent += 1
        if index in self.faults.corrupt_replies or dxl_id in self.faults.corrupt_ids:
            reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
        if dxl_id in self.faults.drop_ids or self.faults.drop_next > 0:
            self.faults.drop_next = max(0, self.faults.drop_next - 1)
            return b""
        if self.faults.late_next > 0:
            self.faults.late_next -= 1
            self._late.append(reply)
            return b""
        return reply

    def handle(self, packet: Packet) -> list[bytes]:
        """The status packets answering one instruction, in wire order."""
        inst = packet.instruction
        if inst == Instruction.SYNC_READ:
            return self._sync_read(packet.params)
        if inst == Instruction.SYNC_WRITE:
            self._sync_write(packet.params)
            return []
        targets = list(self.motors.values()) if packet.id == p.BROADCAST_ID else [self.motors.get(packet.id)]
        replies = []
        for motor in targets:
            if motor is None:
                continue
            reply = self._single(motor, packet)
            if reply is not None and (packet.id != p.BROADCAST_ID or inst == Instruction.PING):
                replies.append(reply)
        return replies

    def _single(self, motor: XL320, packet: Packet) -> bytes | None:
        inst, params = packet.instruction, packet.params
        level = motor.regs[p.STATUS_RETURN_LEVEL_ADDR]
        if inst == Instruction.PING:
            return p.encode_status(motor.id, motor.status_error(), p.u16(p.MODEL_NUMBER) + bytes([motor.regs[2]]))
        if inst == Instruction.READ:
            if len(params) != 4:
                return _status(motor, ERR_LENGTH, level >= 1)
            code, data = motor.read(_u16(params, 0), _u16(params, 2))
            return p.encode_status(motor.id, motor.status_error(code), data) if level >= 1 else None
        return _status(motor, self._execute(motor, inst, params), level >= 2)

    def _execute(self, motor: XL320, inst: int, params: bytes) -> int:
        if inst == Instruction.WRITE and len(params) > 2:
            return motor.write(_u16(params, 0), params[2:])
        if inst == Instruction.REG_WRITE and len(params) > 2:
            code = motor.check_write(_u16(params, 0), params[2:])
            if code == 0:
                motor.pending = (_u16(params, 0), params[2:])
                motor.regs[p.REGISTERED_ADDR] = 1
            return code
        if inst == Instruction.ACTION:
            if motor.pending is not None:
                motor.write(*motor.pending)
                motor.pending, motor.regs[p.REGISTERED_ADDR] = None, 0
            return 0
        if inst == Instruction.REBOOT:
            motor.reboot()
            return 0
        return ERR_INSTRUCTION if inst not in (Instruction.WRITE, Instruction.REG_WRITE) else ERR_LENGTH

    def _sync_read(self, params: bytes) -> list[bytes]:
        if len(params) < 5:
            return []
        address, size = _u16(params, 0), _u16(params, 2)
        replies = []
        for dxl_id in params[4:]:
            motor = self.motors.get(dxl_id)
            if motor is not None and motor.regs[p.STATUS_RETURN_LEVEL_ADDR] >= 1:
                code, data = motor.read(address, size)
                replies.append(p.encode_status(dxl_id, motor.status_error(code), data))
        return replies

    def _sync_write(self, params: bytes) -> None:
        for dxl_id, address, data in _sync_write_items(params):
            if dxl_id in self.motors:
                self.motors[dxl_id].write(address, data)


def _u16(data: bytes, offset: int) -> int:
    return data[offset] | data[offset + 1] << 8


def _status(motor: XL320, code: int, answer: bool) -> bytes | None:
    return p.encode_status(motor.id, motor.status_error(code)) if answer else None


def _sync_write_items(params: bytes) -> list[tuple[int, int, bytes]]:
    if len(params) < 4:
        return []
    address, size = _u16(params, 0), _u16(params, 2)
    items, pos = [], 4
    while size and pos + 1 + size <= len(params):
        items.append((params[pos], address, bytes(params[pos + 1 : pos + 1 + size])))
        pos += 1 + size
    return items


def _write_targets(packet: Packet, motors: dict[int, XL320]) -> list[tuple[int, int, bytes]]:
    if packet.instruction == Instruction.SYNC_WRITE:
        return _sync_write_items(packet.params)
    if packet.instruction in (Instruction.WRITE, Instruction.REG_WRITE) and len(packet.params) > 2:
        ids = list(motors) if packet.id == p.BROADCAST_ID else [packet.id]
        return [(i, _u16(packet.params, 0), bytes(packet.params[2:])) for i in ids]
    return []


class PtyEmulator:
    """Serve ``chain`` on a pseudo-terminal from a daemon thread; open ``.port`` with pyserial or dynamixel-sdk."""

    def __init__(self, chain: Chain | None = None, poll_s: float = 0.002) -> None:
        self.chain = chain if chain is not None else Chain()
        self.poll_s = poll_s
        self.port = ""
        self._fds: tuple[int, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> PtyEmulator:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self._fds = (master, slave)
        self.port = os.ttyname(slave)
        self._thread = threading.Thread(target=self._serve, name="xl320-pty", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._fds is not None:
            for fd in self._fds:
                os.close(fd)
            self._fds = None

    def _serve(self) -> None:
        master = self._fds[0]
        last = time.monotonic()
        while not self._stop.is_set():
            ready, _, _ = select.select([master], [], [], self.poll_s)
            now = time.monotonic()
            self.chain.advance(now - last)
            last = now
            if not ready:
                continue
            try:
                data = os.read(master, 4096)
            except OSError:
                continue  # no client has the slave open at the moment
            reply = self.chain.feed(data)
            if reply:
                os.write(master, reply)
