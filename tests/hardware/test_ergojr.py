"""The ErgoJr driver over a real pseudo-terminal to the XL-320 chain emulator: conversions, safety, faults."""

import time

import numpy as np
import pytest

from imgep.envs.ergojr.kinematics import ORIENTATIONS
from imgep.hardware.dxl import protocol as p
from imgep.hardware.dxl.bus import Bus, BusError
from imgep.hardware.dxl.emulator import Chain, PtyEmulator
from imgep.hardware.ergojr import ErgoJr, ErgoJrLimits, SafetyStop


@pytest.fixture
def emu():
    with PtyEmulator(Chain()) as emulator:
        yield emulator


@pytest.fixture
def arm(emu):
    with Bus(emu.port, timeout_margin_s=0.004, retries=2, backoff_s=0.0005) as bus:
        arm = ErgoJr(bus)
        arm.connect()
        yield arm


def settle(arm, goals, seconds=1.0):
    """Hold the goals until the emulated motors reach them; the last state read."""
    deadline = time.monotonic() + seconds
    while True:
        state = arm.read_state()
        if np.abs(state["position_deg"] - goals).max() < 0.5 or time.monotonic() > deadline:
            return state
        time.sleep(0.01)


def test_connect_reads_every_motor(arm):
    assert [m.id for m in arm.motors] == [1, 2, 3, 4, 5, 6] and {m.model for m in arm.motors} == {350}
    assert [m.orientation for m in arm.motors] == list(ORIENTATIONS)
    assert arm.motors[0].eeprom_limits_deg == (-150.0, 150.0) and arm.motors[0].return_delay_us == 500
    described = arm.describe()
    assert described["position_divisor"] == 1023 and len(described["motors"]) == 6


def test_goals_in_joint_degrees_reach_the_motors_with_their_orientations(emu, arm):
    arm.torque(True)
    goals = np.array([30.0, -20.0, 10.0, -15.0, 5.0, 25.0])
    sent = arm.set_goals(goals)
    np.testing.assert_array_equal(sent, goals)
    state = settle(arm, goals)  # a read's answer comes after the emulator handled the sync write before it
    written = emu.chain.writes(p.GOAL_POSITION_ADDR)
    for dxl_id, orientation, goal in zip(range(1, 7), ORIENTATIONS, goals, strict=True):
        assert written[dxl_id] == p.u16(p.deg_to_register(orientation * goal))
    np.testing.assert_allclose(state["position_deg"], goals, atol=0.3)  # within a register unit
    assert state["temperature"].shape == (6,) and not state["hardware_error"].any()


def test_goals_are_clamped_to_the_limits_and_to_a_maximum_step(arm):
    arm.torque(True)
    first = arm.set_goals(np.array([170.0, -120.0, 0.0, 0.0, 0.0, 0.0]))
    assert first[0] == 150.0 and first[1] == -90.0  # m1 saturates at ±150°, m2's lower limit
    second = arm.clamp(np.array([-150.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert second[0] == 150.0 - ErgoJrLimits().max_step_deg  # at most 40° a control step


def test_overheating_and_hardware_errors_stop_the_arm(emu, arm):
    arm.torque(True)
    emu.chain.motors[4].temperature = 61.0
    time.sleep(0.02)
    with pytest.raises(SafetyStop, match="^motor 4: 61 °C, at or above the limit of 60 °C"):
        arm.read_state()
    emu.chain.motors[4].temperature = 70.0
    time.sleep(0.02)
    with pytest.raises(SafetyStop, match="^motor 4: hardware error overheating"):
        arm.read_state()


def test_relax_reaches_every_motor_even_with_one_silent(emu, arm):
    arm.torque(True)
    emu.chain.faults.drop_ids = {3}
    arm.relax()
    deadline = time.monotonic() + 1.0  # a broadcast gets no answer: wait for the emulator to handle it
    while emu.chain.writes(p.TORQUE_ENABLE_ADDR) != dict.fromkeys(range(1, 7), b"\x00") and time.monotonic() < deadline:
        time.sleep(0.002)
    assert all(m.regs[p.TORQUE_ENABLE_ADDR] == 0 for m in emu.chain.motors.values())


def test_a_missing_motor_is_named_at_connect(emu):
    emu.chain.unplug(5)
    with Bus(emu.port, timeout_margin_s=0.004, retries=2, backoff_s=0.0005) as bus:
        with pytest.raises(BusError, match="^motor 5: ping"):
            ErgoJr(bus).connect()


def test_a_bad_led_colour_is_refused(arm):
    arm.led("green")
    with pytest.raises(ValueError, match="LED colour 'pink'"):
        arm.led("pink")
