"""A Protocol 2.0 bus over pyserial (robot spec §4.1 item 2): one lock, deadlines, bounded retries, counters.

Opened with ``serial.serial_for_url(url, baudrate, timeout=0)``, so a device path, a pty path or ``loop://``
work unchanged. Each transaction resets the input buffer, writes one packet, then parses what comes back until
the expected status packets arrived or a deadline passed (wire time at the baud + return delays + a margin).
Instruction packets seen on the line (a half-duplex adapter's echo) and stale status packets (wrong id or size,
e.g. a late answer to an earlier transaction) are skipped.
"""

from __future__ import annotations

import select
import threading
import time
from dataclasses import dataclass

import serial

from imgep.errors import ImgepError
from imgep.hardware.dxl import protocol as p
from imgep.hardware.dxl.protocol import Packet, StatusError

ERGOJR_IDS = (1, 2, 3, 4, 5, 6)
STATUS_OVERHEAD = 11  # header 4 + id + len 2 + inst + err + crc 2


class BusError(ImgepError):
    """A transaction that got no usable answer."""


class BusTimeout(BusError):
    """No (complete) status packet before the deadline, on every try."""


class BusCRCError(BusError):
    """Status packets arrived but failed their CRC, on every try."""


class MotorError(StatusError):
    """A motor answered with error bits set in its status ERR byte."""


@dataclass
class BusCounters:
    transactions: int = 0
    timeouts: int = 0
    crc_errors: int = 0
    retries: int = 0


class Bus:
    """Dynamixel Protocol 2.0 master for one serial line."""

    def __init__(
        self,
        port_or_url: str,
        baudrate: int = 1_000_000,
        timeout_margin_s: float = 0.010,
        retries: int = 3,
        return_delay_s: float = 500e-6,
        backoff_s: float = 0.001,
        alert_is_error: bool = False,
    ) -> None:
        self.baudrate, self.margin_s, self.retries = baudrate, timeout_margin_s, max(1, retries)
        self.return_delay_s, self.backoff_s, self.alert_is_error = return_delay_s, backoff_s, alert_is_error
        self.counters = BusCounters()
        self.alerts: dict[int, int] = {}  # id -> last ERR byte with the hardware-alert bit set
        self._lock = threading.Lock()
        self._parser = p.StreamParser()
        self._serial = serial.serial_for_url(port_or_url, baudrate=baudrate, timeout=0)
        try:
            self._fd: int | None = self._serial.fileno()
        except (AttributeError, NotImplementedError, OSError, serial.SerialException):
            self._fd = None

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._serial.close()

    def ping(self, dxl_id: int) -> int:
        """The model number of motor ``dxl_id`` (350 for an XL-320)."""
        (status,) = self._transact(p.ping_packet(dxl_id), {dxl_id: 3}, dxl_id, "ping")
        return status.params[0] | status.params[1] << 8

    def read(self, dxl_id: int, address: int, size: int) -> bytes:
        operation = f"read {p.register_name(address, size)}"
        (status,) = self._transact(p.read_packet(dxl_id, address, size), {dxl_id: size}, dxl_id, operation)
        return status.params

    def write(self, dxl_id: int, address: int, data: bytes) -> None:
        """Write and wait for the status (the XL-320 default Status Return Level 2); broadcast gets none."""
        operation = f"write {p.register_name(address, len(data))}"
        expect = {} if dxl_id == p.BROADCAST_ID else {dxl_id: 0}
        self._transact(p.write_packet(dxl_id, address, data), expect, dxl_id, operation)

    def reboot(self, dxl_id: int) -> None:
        self._transact(p.reboot_packet(dxl_id), {dxl_id: 0}, dxl_id, "reboot")

    def sync_write(self, address: int, size: int, data: dict[int, bytes]) -> None:
        """One Sync Write; no status comes back."""
        operation = f"sync write {p.register_name(address, size)}"
        self._transact(p.sync_write_packet(address, size, data), {}, p.BROADCAST_ID, operation)

    def sync_read(self, address: int, size: int, ids: tuple[int, ...] = ERGOJR_IDS) -> dict[int, bytes]:
        """One Sync Read; on failure read the ids one by one so the error names the motor that is missing."""
        operation = f"sync read {p.register_name(address, size)}"
        packet = p.sync_read_packet(address, size, ids)
        try:
            statuses = self._transact(packet, dict.fromkeys(ids, size), ids[0], operation)
        except BusError:
            return {i: self.read(i, address, size) for i in ids}
        return {s.id: s.params for s in statuses}

    def broadcast_torque_off(self, ids: tuple[int, ...] = ERGOJR_IDS) -> None:
        """Sync Write Torque Enable = 0 to ``ids``; needs no status, so it works with a silent motor."""
        self.sync_write(p.TORQUE_ENABLE_ADDR, 1, dict.fromkeys(ids, b"\x00"))

    def deadline_s(self, packet: bytes, expect: dict[int, int]) -> float:
        """Wire time of the packet and the expected answers at the baud, plus return delays and the margin."""
        n_bytes = len(packet) + sum(STATUS_OVERHEAD + size for size in expect.values())
        return 10 * n_bytes / self.baudrate + len(expect) * self.return_delay_s + self.margin_s

    def _transact(self, packet: bytes, expect: dict[int, int], motor_id: int, operation: str) -> list[Packet]:
        with self._lock:
            self.counters.transactions += 1
            crc_failed = False
            for attempt in range(self.retries):
                if attempt:
                    self.counters.retries += 1
                    time.sleep(self.backoff_s * 2 ** (attempt - 1))
                got, crc_failed = self._attempt(packet, expect, operation)
                if got is not None:
                    return [got[i] for i in expect]
                if crc_failed:
                    self.counters.crc_errors += 1
                else:
                    self.counters.timeouts += 1
            who = f"motor {motor_id}" if len(expect) <= 1 else "motors " + ",".join(map(str, expect))
            if crc_failed:
                raise BusCRCError(f"{who}: {operation}: bad CRC after {self.retries} tries")
            timeout_ms = round(1000 * self.deadline_s(packet, expect))
            raise BusTimeout(f"{who}: {operation}: no status after {self.retries} tries (timeout {timeout_ms} ms)")

    def _attempt(self, packet: bytes, expect: dict[int, int], operation: str) -> tuple[dict | None, bool]:
        """One write and read; (statuses by id or None, whether a CRC error was seen)."""
        self._serial.reset_input_buffer()
        self._parser.clear()
        crc_before = self._parser.crc_errors
        self._serial.write(packet)
        got: dict[int, Packet] = {}
        deadline = time.monotonic() + self.deadline_s(packet, expect)
        while len(got) < len(expect):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None, self._parser.crc_errors > crc_before
            for status in self._parser.feed(self._receive(remaining)):
                if status.is_status and expect.get(status.id) == len(status.params) and status.id not in got:
                    got[status.id] = self._checked(status, operation)
        return got, False

    def _checked(self, status: Packet, operation: str) -> Packet:
        error = status.error or 0
        if error & p.ALERT_BIT:
            self.alerts[status.id] = error
        if error & 0x7F or (self.alert_is_error and error & p.ALERT_BIT):
            raise MotorError(status.id, error, operation)
        return status

    def _receive(self, remaining: float) -> bytes:
        if self._fd is not None:
            select.select([self._fd], [], [], remaining)
        else:
            time.sleep(min(remaining, 0.0002))
        return self._serial.read(self._serial.in_waiting or 1)
