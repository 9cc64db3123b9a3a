"""The real Poppy ErgoJr over a Dynamixel bus (robot spec sections 1.1, 1.2, 4.1 item 4, 4.3).

Six XL-320s, ids 1..6 = joints m1..m6. Joint angles are in the joint convention of ``imgep.envs.ergojr.kinematics``
(what pypot reports); a motor's own angle is ``orientation · q`` and its register value ``deg_to_register`` of that
(pypot's 1023 divisor). Safety is in the driver, not the caller: every goal is clamped to the joint limits, the
firmware's EEPROM angle limits read at connect and a maximum change per control step; ``read_state`` raises
``SafetyStop`` on a hardware alert or a temperature at or above the limit; ``relax`` is a broadcast Sync Write of
Torque Enable = 0, which needs no status packet and so works even when a motor stopped answering.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imgep.errors import ImgepError
from imgep.hardware.dxl import protocol as p
from imgep.hardware.dxl.bus import Bus
from imgep.hardware.joints import ANGLE_LIMITS_DEG, MOTOR_IDS, ORIENTATIONS

LED_COLOURS = ("off", "red", "green", "yellow", "blue", "purple", "cyan", "white")


class SafetyStop(ImgepError):
    """A condition under which the arm must stop: a hardware alert, overheating, a wrong or missing motor."""


@dataclass(frozen=True)
class ErgoJrLimits:
    """What the driver lets the arm do; angles in degrees (joint convention), temperatures in °C."""

    joints: tuple[tuple[float, float], ...] = ANGLE_LIMITS_DEG
    max_step_deg: float = 40.0  # the largest goal change per control step (spec 4.3)
    max_temperature: float = 60.0  # stop at or above this (the firmware cuts torque at 65 °C)


@dataclass
class MotorInfo:
    """One motor as read at connect: for the log's manifest."""

    id: int
    joint: str
    model: int
    firmware: int
    orientation: int
    eeprom_limits_deg: tuple[float, float]
    return_delay_us: int
    status_return_level: int
    pid: tuple[int, int, int] = field(default=(0, 0, 0))


class ErgoJr:
    """The arm on ``bus``: ``connect``, then ``torque(True)``, ``set_goals`` and ``read_state`` each control step."""

    def __init__(self, bus: Bus, limits: ErgoJrLimits | None = None) -> None:
        self.bus, self.limits = bus, limits or ErgoJrLimits()
        self.motors: list[MotorInfo] = []
        self._bounds = np.asarray(self.limits.joints, dtype=np.float64)
        self._last_goal: np.ndarray | None = None

    def connect(self) -> list[MotorInfo]:
        """Ping the six motors, check they are XL-320s, read their firmware and EEPROM settings."""
        self.motors = []
        for index, dxl_id in enumerate(MOTOR_IDS):
            model = self.bus.ping(dxl_id)
            if model != p.MODEL_NUMBER:
                raise SafetyStop(f"motor {dxl_id}: model number {model}, expected {p.MODEL_NUMBER} (an XL-320)")
            eeprom = self.bus.read(dxl_id, p.MODEL_NUMBER_ADDR, p.SHUTDOWN_ADDR + 1)
            gains = self.bus.read(dxl_id, p.D_GAIN_ADDR, 3)
            orientation = ORIENTATIONS[index]
            cw, ccw = (p.register_to_deg(_u16(eeprom, a)) * orientation for a in (p.CW_LIMIT_ADDR, p.CCW_LIMIT_ADDR))
            self.motors.append(MotorInfo(
                id=dxl_id, joint=f"m{index + 1}", model=model, firmware=eeprom[p.FIRMWARE_ADDR],
                orientation=orientation, eeprom_limits_deg=(min(cw, ccw), max(cw, ccw)),
                return_delay_us=2 * eeprom[p.RETURN_DELAY_ADDR], status_return_level=eeprom[p.STATUS_RETURN_LEVEL_ADDR],
                pid=(gains[2], gains[1], gains[0]),
            ))  # fmt: skip
        eeprom_bounds = np.array([m.eeprom_limits_deg for m in self.motors])
        self._bounds = np.stack([np.maximum(self._bounds[:, 0], eeprom_bounds[:, 0]),
                                 np.minimum(self._bounds[:, 1], eeprom_bounds[:, 1])], axis=1)  # fmt: skip
        return self.motors

    def torque(self, on: bool) -> None:
        """Torque Enable of all six motors in one Sync Write."""
        self.bus.sync_write(p.TORQUE_ENABLE_ADDR, 1, dict.fromkeys(MOTOR_IDS, bytes([int(on)])))
        if not on:
            self._last_goal = None

    def led(self, colour: str) -> None:
        if colour not in LED_COLOURS:
            raise ImgepError(f"LED colour {colour!r}: choose one of {', '.join(LED_COLOURS)}")
        self.bus.sync_write(p.LED_ADDR, 1, dict.fromkeys(MOTOR_IDS, bytes([LED_COLOURS.index(colour)])))

    def clamp(self, goals_deg: np.ndarray) -> np.ndarray:
        """(6,) joint goals clamped to the limits and to ``max_step_deg`` from the last goal sent."""
        goals = np.clip(np.asarray(goals_deg, dtype=np.float64), self._bounds[:, 0], self._bounds[:, 1])
        if self._last_goal is not None:
            step = self.limits.max_step_deg
            goals = np.clip(goals, self._last_goal - step, self._last_goal + step)
        return goals

    def set_goals(self, goals_deg: np.ndarray) -> np.ndarray:
        """Send the (6,) joint goals, clamped, in one Sync Write of Goal Position; returns what was sent."""
        goals = self.clamp(goals_deg)
        motors = zip(MOTOR_IDS, ORIENTATIONS, goals, strict=True)
        data = {dxl_id: p.u16(p.deg_to_register(o * g)) for dxl_id, o, g in motors}
        self.bus.sync_write(p.GOAL_POSITION_ADDR, 2, data)
        self._last_goal = goals
        return goals

    def read_state(self) -> dict[str, np.ndarray]:
        """One Sync Read of addresses 37..50 of the six motors: joint positions (deg), load, voltage (V),
        temperature (°C), moving and hardware error flags, each (6,). Raises SafetyStop on an alert or overheating."""
        blocks = self.bus.sync_read(p.STATE_ADDR, p.STATE_SIZE, MOTOR_IDS)
        rows = [blocks[i] for i in MOTOR_IDS]
        offset = lambda addr: addr - p.STATE_ADDR  # noqa: E731
        position = np.array([o * p.register_to_deg(_u16(r, offset(p.PRESENT_POSITION_ADDR)))
                             for o, r in zip(ORIENTATIONS, rows, strict=True)])  # fmt: skip
        state = {
            "position_deg": position,
            "load": np.array([_signed(_u16(r, offset(p.PRESENT_LOAD_ADDR))) for r in rows]),
            "voltage": np.array([r[offset(p.PRESENT_VOLTAGE_ADDR)] / 10.0 for r in rows]),
            "temperature": np.array([float(r[offset(p.PRESENT_TEMPERATURE_ADDR)]) for r in rows]),
            "moving": np.array([bool(r[offset(p.MOVING_ADDR)]) for r in rows]),
            "hardware_error": np.array([r[offset(p.HARDWARE_ERROR_ADDR)] for r in rows]),
        }
        self._check(state)
        return state

    def relax(self) -> None:
        """Torque off on every motor by broadcast (no status needed): the last action on every exit path."""
        self.bus.broadcast_torque_off(MOTOR_IDS)
        self._last_goal = None

    def describe(self) -> dict:
        """The motor table for a log's manifest."""
        return {"motors": [vars(m) | {"eeprom_limits_deg": list(m.eeprom_limits_deg), "pid": list(m.pid)}
                           for m in self.motors], "limits_deg": self._bounds.tolist(),
                "max_step_deg": self.limits.max_step_deg, "max_temperature": self.limits.max_temperature,
                "position_divisor": p.POSITION_DIVISOR, "baudrate": self.bus.baudrate}  # fmt: skip

    def _check(self, state: dict[str, np.ndarray]) -> None:
        for index, dxl_id in enumerate(MOTOR_IDS):
            error = int(state["hardware_error"][index])
            if error:
                bits = [name for bit, name in ((p.SHUTDOWN_OVERLOAD, "overload"), (p.SHUTDOWN_OVERHEATING,
                        "overheating"), (p.SHUTDOWN_VOLTAGE, "input voltage")) if error & bit]  # fmt: skip
                raise SafetyStop(f"motor {dxl_id}: hardware error {', '.join(bits) or hex(error)}")
            temperature = state["temperature"][index]
            if temperature >= self.limits.max_temperature:
                raise SafetyStop(f"motor {dxl_id}: {temperature:.0f} °C, at or above the limit of "
                                 f"{self.limits.max_temperature:.0f} °C")  # fmt: skip


def _u16(data: bytes, offset: int) -> int:
    return data[offset] | data[offset + 1] << 8


def _signed(value: int) -> int:
    """Present Load/Speed: bit 10 is the direction, the low 10 bits the magnitude."""
    return -(value & 0x3FF) if value & 0x400 else value & 0x3FF
