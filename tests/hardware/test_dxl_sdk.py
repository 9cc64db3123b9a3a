"""dynamixel-sdk 4.1.0 as an independent oracle: byte-for-byte packets, and the SDK driving our emulator."""

import time

import pytest

from imgep.hardware.dxl import protocol as p
from imgep.hardware.dxl.emulator import Chain, PtyEmulator

sdk = pytest.importorskip("dynamixel_sdk")
IDS = (1, 2, 3, 4, 5, 6)


class CapturePort:
    """Just enough of a PortHandler for the SDK's txPacket: it records what would go on the wire."""

    def __init__(self) -> None:
        self.is_using = False
        self.sent: list[bytes] = []
        self.baudrate = 1_000_000

    def clearPort(self) -> None:  # noqa: N802 - the SDK's method names
        pass

    def writePort(self, packet: list[int]) -> int:  # noqa: N802
        self.sent.append(bytes(packet))
        self.is_using = False
        return len(packet)

    def setPacketTimeout(self, length: int) -> None:  # noqa: N802
        pass


@pytest.fixture
def handler():
    return sdk.PacketHandler(2.0), CapturePort()


def test_ping_bytes_match(handler):
    ph, port = handler
    packet = [0] * 10
    packet[4], packet[5], packet[7] = 1, 3, p.Instruction.PING
    ph.txPacket(port, packet)
    assert port.sent[-1] == p.ping_packet(1)


def test_read_and_write_bytes_match(handler):
    ph, port = handler
    ph.readTx(port, 3, p.PRESENT_POSITION_ADDR, 2)
    assert port.sent[-1] == p.read_packet(3, 37, 2)
    ph.writeTxOnly(port, 1, p.GOAL_POSITION_ADDR, 2, [0x00, 0x02])
    assert port.sent[-1] == p.write_packet(1, 30, p.u16(512))


def test_stuffed_write_bytes_match_sdk_stuffing(handler):
    ph, port = handler
    data = [0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD]
    packet = [0xFF, 0xFF, 0xFD, 0x00, 2, len(data) + 5, 0, p.Instruction.WRITE, 40, 0, *data, 0, 0]
    stuffed = ph.addStuffing(packet)
    n = stuffed[5] + 7
    crc = ph.updateCRC(0, stuffed, n - 2)
    stuffed[n - 2 : n] = [crc & 0xFF, crc >> 8]
    ours = p.write_packet(2, 40, bytes(data))
    assert bytes(stuffed[:n]) == ours and ours.count(b"\xff\xff\xfd\xfd") == 2


def test_sdk_txpacket_drops_its_own_stuffing(handler):
    """SDK 4.1.0 quirk: txPacket discards addStuffing's new list, so it sends FF FF FD unstuffed."""
    ph, port = handler
    data = [0xFF, 0xFF, 0xFD]
    ph.writeTxOnly(port, 2, 40, len(data), list(data))
    assert port.sent[-1] != p.write_packet(2, 40, bytes(data))
    assert p.unstuff(p.write_packet(2, 40, bytes(data))[7:-2]) == port.sent[-1][7:-2]


def test_sync_read_and_sync_write_bytes_match(handler):
    ph, port = handler
    group = sdk.GroupSyncWrite(port, ph, p.GOAL_POSITION_ADDR, 2)
    goals = {i: p.u16(300 + 50 * i) for i in IDS}
    for i, data in goals.items():
        group.addParam(i, list(data))
    group.txPacket()
    assert port.sent[-1] == p.sync_write_packet(30, 2, goals)
    ph.syncReadTx(port, 37, 14, list(IDS), len(IDS), False)
    assert port.sent[-1] == p.sync_read_packet(37, 14, IDS)


def test_sdk_drives_the_emulator_over_a_pty():
    with PtyEmulator(Chain(IDS)) as emu:
        port = sdk.PortHandler(emu.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = sdk.PacketHandler(2.0)
        try:
            for i in IDS:
                model, result, error = ph.ping(port, i)
                assert (model, result, error) == (350, sdk.COMM_SUCCESS, 0)
            position, result, _ = ph.read2ByteTxRx(port, 1, p.PRESENT_POSITION_ADDR)
            assert (position, result) == (512, sdk.COMM_SUCCESS)
            for i in IDS:
                assert ph.write1ByteTxRx(port, i, p.TORQUE_ENABLE_ADDR, 1)[0] == sdk.COMM_SUCCESS
            writer = sdk.GroupSyncWrite(port, ph, p.GOAL_POSITION_ADDR, 2)
            for i in IDS:
                writer.addParam(i, list(p.u16(400 + 20 * i)))
            assert writer.txPacket() == sdk.COMM_SUCCESS
            time.sleep(0.1)
            reader = sdk.GroupSyncRead(port, ph, p.PRESENT_POSITION_ADDR, 2)
            for i in IDS:
                reader.addParam(i)
            assert reader.txRxPacket() == sdk.COMM_SUCCESS
            assert {i: reader.getData(i, 37, 2) for i in IDS} == {i: 400 + 20 * i for i in IDS}
            emu.chain.motors[2].regs[13:16] = b"\xff\xff\xfd"  # a status our emulator stuffs; the SDK unstuffs it
            assert ph.readTxRx(port, 2, 13, 3) == ([0xFF, 0xFF, 0xFD], sdk.COMM_SUCCESS, 0)
        finally:
            port.closePort()
