"""The pyserial bus against the XL-320 chain emulator over a real pty: normal use and every fault knob."""

import time

import pytest

from imgep.hardware.dxl import protocol as p
from imgep.hardware.dxl.bus import Bus, BusCRCError, BusTimeout, MotorError
from imgep.hardware.dxl.emulator import Chain, PtyEmulator

IDS = (1, 2, 3, 4, 5, 6)


@pytest.fixture
def emu():
    with PtyEmulator(Chain(IDS)) as emulator:
        yield emulator


@pytest.fixture
def bus(emu):
    with Bus(emu.port, timeout_margin_s=0.004, retries=3, backoff_s=0.0005) as b:
        yield b


def torque_on(bus: Bus) -> None:
    bus.sync_write(p.TORQUE_ENABLE_ADDR, 1, dict.fromkeys(IDS, b"\x01"))


def test_ping_all_motors(bus):
    assert [bus.ping(i) for i in IDS] == [350] * 6
    assert bus.counters.timeouts == bus.counters.crc_errors == bus.counters.retries == 0


def test_sync_write_goals_then_sync_read_state(emu, bus):
    torque_on(bus)
    goals = {i: 512 + 40 * i for i in IDS}
    bus.sync_write(p.GOAL_POSITION_ADDR, 2, {i: p.u16(v) for i, v in goals.items()})
    first = bus.sync_read(p.STATE_ADDR, p.STATE_SIZE, IDS)
    assert all(first[i][49 - 37] == 1 for i in IDS)  # Moving
    deadline = time.monotonic() + 2.0  # 684 °/s ≈ 2300 units/s: 240 units take ~0.1 s
    while time.monotonic() < deadline:
        state = bus.sync_read(p.STATE_ADDR, p.STATE_SIZE, IDS)
        if all(int.from_bytes(state[i][:2], "little") == goals[i] for i in IDS):
            break
        time.sleep(0.01)
    assert list(state) == list(IDS) and all(len(v) == 14 for v in state.values())
    for i, block in state.items():
        assert int.from_bytes(block[0:2], "little") == goals[i]
        assert block[46 - 37] == emu.chain.motors[i].regs[46]  # Present Temperature
        assert block[50 - 37] == 0  # Hardware Error Status
    assert bus.counters.timeouts == 0


def test_moving_speed_slows_the_slew(emu, bus):
    torque_on(bus)
    bus.write(1, p.MOVING_SPEED_ADDR, p.u16(150))  # 100 °/s
    bus.write(1, p.GOAL_POSITION_ADDR, p.u16(1000))
    time.sleep(0.1)
    position = int.from_bytes(bus.read(1, p.PRESENT_POSITION_ADDR, 2), "little")
    assert 512 < position < 800


def test_full_state_read_is_one_transaction(emu, bus):
    before = len(emu.chain.instructions)
    state = bus.sync_read(37, 14, IDS)
    assert len(emu.chain.instructions) == before + 1
    assert emu.chain.instructions[-1].instruction == p.Instruction.SYNC_READ
    assert sum(len(v) for v in state.values()) == 84


def test_bad_crc_once_is_retried(emu, bus):
    emu.chain.faults.corrupt_replies = {emu.chain.replies_sent}
    assert bus.read(3, p.PRESENT_POSITION_ADDR, 2) == p.u16(512)
    assert (bus.counters.crc_errors, bus.counters.retries) == (1, 1)


def test_always_bad_crc_names_the_motor(emu, bus):
    emu.chain.faults.corrupt_ids = {4}
    with pytest.raises(BusCRCError, match=r"^motor 4: read Present Position \(addr 37, 2 bytes\): bad CRC"):
        bus.read(4, p.PRESENT_POSITION_ADDR, 2)
    assert bus.counters.crc_errors == 3


def test_dropped_replies_time_out_naming_motor_and_operation(emu, bus):
    emu.chain.faults.drop_ids = {2}
    with pytest.raises(BusTimeout, match=r"^motor 2: read Present Position \(addr 37, 2 bytes\): no status after 3"):
        bus.read(2, p.PRESENT_POSITION_ADDR, 2)
    assert bus.counters.timeouts == 3 and bus.counters.retries == 2


def test_dropped_reply_once_recovers(emu, bus):
    emu.chain.faults.drop_next = 1
    assert bus.ping(5) == 350
    assert bus.counters.timeouts == 1


def test_missing_motor_named_by_sync_read_fallback(emu, bus):
    emu.chain.unplug(5)
    with pytest.raises(BusTimeout, match=r"^motor 5: read addr 37\.\.50"):
        bus.sync_read(37, 14, IDS)
    reads = [pk.id for pk in emu.chain.instructions if pk.instruction == p.Instruction.READ]
    assert reads == [1, 2, 3, 4, 5, 5, 5]


def test_late_reply_is_discarded_by_the_next_transaction(emu):
    with Bus(emu.port, timeout_margin_s=0.004, retries=1) as bus:
        emu.chain.faults.late_next = 1
        with pytest.raises(BusTimeout):
            bus.read(1, p.PRESENT_POSITION_ADDR, 2)
        assert bus.read(1, p.ID_ADDR, 1) == b"\x01"  # the late 2-byte answer arrives first and is skipped
        assert bus.ping(1) == 350
        assert bus.read(1, p.PRESENT_POSITION_ADDR, 2) == p.u16(512)


def test_overheating_sets_error_bits(emu, bus):
    torque_on(bus)
    motor = emu.chain.motors[3]
    motor.temperature = 70.0
    time.sleep(0.02)  # let the dynamics see it
    state = bus.sync_read(37, 14, IDS)
    assert state[3][50 - 37] & p.SHUTDOWN_OVERHEATING
    assert bus.alerts.get(3, 0) & p.ALERT_BIT and set(bus.alerts) == {3}
    assert bus.read(3, p.TORQUE_LIMIT_ADDR, 2) == p.u16(0)
    with Bus(emu.port, alert_is_error=True) as strict, pytest.raises(MotorError, match="^motor 3: .*hardware alert"):
        strict.read(3, p.PRESENT_TEMPERATURE_ADDR, 1)


def test_forced_motor_error_bit(emu, bus):
    emu.chain.motors[6].forced_error = 0x01
    with pytest.raises(MotorError, match=r"^motor 6: read Present Position .*: result fail"):
        bus.read(6, p.PRESENT_POSITION_ADDR, 2)


def test_eeprom_write_with_torque_on_is_access_error(emu, bus):
    torque_on(bus)
    with pytest.raises(MotorError, match=r"^motor 2: write CW Angle Limit \(addr 6, 2 bytes\): access error") as info:
        bus.write(2, p.CW_LIMIT_ADDR, p.u16(100))
    assert info.value.error & 0x7F == 7
    bus.write(2, p.TORQUE_ENABLE_ADDR, b"\x00")
    bus.write(2, p.CW_LIMIT_ADDR, p.u16(100))
    assert emu.chain.motors[2].get(p.CW_LIMIT_ADDR) == 100


def test_range_and_limit_errors(bus):
    with pytest.raises(MotorError, match="data range error"):
        bus.write(1, p.GOAL_POSITION_ADDR, p.u16(2000))
    with pytest.raises(MotorError, match="access error"):
        bus.write(1, p.PRESENT_POSITION_ADDR, p.u16(0))
    bus.write(1, p.CCW_LIMIT_ADDR, p.u16(800))
    with pytest.raises(MotorError, match="data limit error"):
        bus.write(1, p.GOAL_POSITION_ADDR, p.u16(900))


def test_broadcast_torque_off_reaches_every_motor(emu, bus):
    torque_on(bus)
    emu.chain.faults.drop_ids = {4}  # a silent motor does not matter: no status is awaited
    bus.broadcast_torque_off()
    deadline = time.monotonic() + 1.0  # no answer comes back: wait for the emulator thread to handle it
    while emu.chain.writes(p.TORQUE_ENABLE_ADDR) != dict.fromkeys(IDS, b"\x00") and time.monotonic() < deadline:
        time.sleep(0.002)
    assert emu.chain.writes(p.TORQUE_ENABLE_ADDR) == dict.fromkeys(IDS, b"\x00")
    assert all(m.regs[p.TORQUE_ENABLE_ADDR] == 0 for m in emu.chain.motors.values())


def test_reboot_restores_torque_limit(emu, bus):
    emu.chain.motors[2].put(p.TORQUE_LIMIT_ADDR, 0)
    bus.reboot(2)
    assert bus.read(2, p.TORQUE_LIMIT_ADDR, 2) == p.u16(1023)


def test_reg_write_and_action(emu, bus):
    emu.chain.feed(p.reg_write_packet(1, p.LED_ADDR, b"\x02"))
    assert emu.chain.motors[1].regs[p.REGISTERED_ADDR] == 1 and emu.chain.motors[1].regs[p.LED_ADDR] == 0
    emu.chain.feed(p.action_packet())
    assert emu.chain.motors[1].regs[p.LED_ADDR] == 2


def test_status_return_level_zero_answers_only_ping():
    chain = Chain((1,))
    chain.motors[1].regs[p.STATUS_RETURN_LEVEL_ADDR] = 0
    assert chain.feed(p.write_packet(1, p.LED_ADDR, b"\x01")) == b""
    assert chain.feed(p.read_packet(1, p.LED_ADDR, 1)) == b""
    assert len(p.StreamParser().feed(chain.feed(p.ping_packet(1)))) == 1


def test_loop_url_echo_is_not_mistaken_for_status():
    with Bus("loop://", timeout_margin_s=0.002, retries=1) as bus, pytest.raises(BusTimeout, match="motor 1: ping"):
        bus.ping(1)
