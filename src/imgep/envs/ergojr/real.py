"""ergojr: the robot experiment on a real Poppy ErgoJr, its camera and the arena (the episode of ``ergojr-sim``).

The same episode as the simulated arena (spec robot.md section 1.4): the arm goes back to the all-zero pose in
``reset_seconds``, the camera takes the context frame, the 40 DMP goals are sent one every ``control_period`` on
a monotonic-deadline scheduler (each a goto of ``reach_duration``, as pypot's 'dummy' goto: Moving Speed =
|Δ| / duration), the camera takes the outcome frame, and the robot waits ``settle_seconds`` when the ball's tracked
angle changed. It reports the fields of ``ergojr-sim`` less the simulator's truth, plus each episode's health. The
driver clamps every goal and stops on a hardware alert or overheating (``imgep.hardware.ergojr.SafetyStop``); the
caller turns the torque off on every exit path (``close``).

Not in the registry: it needs a serial port and a camera; ``imgep capture --robot ergojr`` builds it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from imgep.contract import Field, Outcome
from imgep.envs.ergojr.arena import (
    CONTEXT_FIELDS,
    EEF_HIGH,
    EEF_LOW,
    OUTCOME_FIELDS,
    RobotArena,
    nested_config,
    settle_needed,  # fmt: skip
)
from imgep.envs.ergojr.kinematics import MOTOR_IDS, dmp_to_degrees, forward_kinematics
from imgep.errors import check_settings
from imgep.hardware.dxl import protocol as p
from imgep.hardware.ergojr import ErgoJr
from imgep.primitives import DMP
from imgep.vision.camera import Camera, CameraConfig
from imgep.vision.perception import Calibration, Perception, Sighting
from imgep.vision.tracker import TrackerConfig

HEALTH_FIELDS = (
    Field("max_temperature", (6,), doc="the hottest each motor was during the episode, °C"),
    Field("min_voltage", (), doc="the lowest supply voltage read during the episode, V"),
    Field("overruns", (), "int16", doc="control steps that started late (after their deadline)"),
    Field("bus_retries", (), "int32", doc="bus retries during the episode (timeouts and CRC errors)"),
)


@dataclass(frozen=True)
class ErgoJrHardwareConfig:
    """The episode's timing (the authors' by default) and the camera pipeline's constants."""

    n_steps: int = 40
    control_period: float = 0.15  # s between goals (APEX: reach, then sleep 0.15 s)
    reach_duration: float = 0.2  # s: each goal is a goto of this duration
    reset_seconds: float = 1.0
    settle_seconds: float = 3.0
    settle_angle: float = 0.05
    camera: CameraConfig = field(default_factory=CameraConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "camera", nested_config(CameraConfig, self.camera))
        object.__setattr__(self, "tracker", nested_config(TrackerConfig, self.tracker))
        check_settings(
            {
                "n_steps": (self.n_steps > 0, "must be a positive integer"),
                "control_period": (self.control_period > 0, "must be > 0"),
                "reach_duration": (self.reach_duration > 0, "must be > 0"),
                "reset_seconds": (self.reset_seconds >= 0, "must be >= 0"),
                "settle_seconds": (self.settle_seconds >= 0, "must be >= 0"),
                "settle_angle": (self.settle_angle > 0, "must be > 0"),
            },
            self,
        )


class ErgoJrHardware(RobotArena):
    """The arena on real hardware: ``arm`` (connected), ``camera`` and, if known, the arena ``calibration``."""

    name = "ergojr"
    robot = "poppy-ergojr"
    Config = ErgoJrHardwareConfig
    outcome_fields = tuple(f for f in OUTCOME_FIELDS if not f.name.startswith("sim_")) + HEALTH_FIELDS
    context_fields = tuple(f for f in CONTEXT_FIELDS if not f.name.startswith("sim_"))

    def __init__(self, config: ErgoJrHardwareConfig | None, *, arm: ErgoJr, camera: Camera,
                 calibration: Calibration | None = None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:  # fmt: skip
        super().__init__(config)
        self.arm, self.camera, self.clock, self.sleep = arm, camera, clock, sleep
        self.dmp = DMP(n_joints=6, n_steps=self.config.n_steps)
        self.perception = Perception(self.config.camera, self.config.tracker, calibration)
        self._context = None
        self._last_seen = np.array([np.nan, np.nan])

    @property
    def n_params(self) -> int:
        return self.dmp.n_params

    @property
    def calibration(self) -> Calibration:
        if self.perception.calibration is None:
            self.perception.calibrate(self.camera.read()[1])
        return self.perception.calibration

    def seed(self, seed, *, after: Outcome | None = None) -> ErgoJrHardware:
        """Nothing is random here; ``after`` (recorded episodes) gives the last ball state seen."""
        self.calibration  # noqa: B018  (measured on the first frame when no calibration file was given)
        if after is not None and len(after):
            self._last_seen = after.ball_state[-1].copy()
        self._context = None
        return self

    def summary(self, outcome: Outcome) -> dict:
        n = len(outcome)
        return {"robot": {"ball_detected": float(outcome.ball_detected.mean()) if n else None,
                          "ball_moved": None, "overruns": int(outcome.overruns.sum()) if n else 0}}  # fmt: skip

    def close(self) -> None:
        """Torque off on every motor (a broadcast: it needs no answer), then let the camera go."""
        try:
            self.arm.relax()
        finally:
            close = getattr(self.camera, "close", None)
            if close is not None:
                close()

    # ------------------------------------------------------------------------------------------------------
    def _look(self) -> Sighting:
        return self.perception.see(self.camera.read()[1])

    def _capture_context(self):
        self._health = {"temperature": np.zeros(6), "voltage": np.inf, "overruns": 0,
                        "retries": self.arm.bus.counters.retries}  # fmt: skip
        self._goto(np.zeros(6), self.config.reset_seconds)
        seen = self._look()
        state = self._state_seen(seen)
        row = Outcome({"context_state": state[None].copy(), "context_ball": seen.xy[None], "context_px": seen.px[None],
                       "context_detected": np.array([seen.detected]), "context_image": seen.image[None]})  # fmt: skip
        return row, seen

    def _goto(self, goal: np.ndarray, seconds: float) -> None:
        """Ramp from where the arm is to ``goal`` over ``seconds``, one goal a control period."""
        start = self._read()["position_deg"]
        steps = max(1, round(seconds / self.config.control_period))
        for k in range(1, steps + 1):
            self.arm.set_goals(start + (goal - start) * k / steps)
            self.sleep(self.config.control_period)
        self._read()

    def _read(self) -> dict[str, np.ndarray]:
        state = self.arm.read_state()
        health = self._health
        health["temperature"] = np.maximum(health["temperature"], state["temperature"])
        health["voltage"] = min(health["voltage"], float(state["voltage"].min()))
        return state

    def _speeds(self, goals: np.ndarray, position: np.ndarray) -> None:
        """Moving Speed = |Δ| / reach_duration per motor (pypot's 'dummy' goto), in 0.666 °/s units (0: max)."""
        speed = np.abs(goals - position) / self.config.reach_duration / p.SPEED_UNIT_DEG_S
        units = np.clip(np.round(speed), 1, 1023).astype(int)
        speeds = {i: p.u16(int(u)) for i, u in zip(MOTOR_IDS, units, strict=True)}
        self.arm.bus.sync_write(p.MOVING_SPEED_ADDR, 2, speeds)

    def _episode_outcome(self, params: np.ndarray) -> Outcome:
        self.context()
        context, before = self._context
        cfg = self.config
        commands = dmp_to_degrees(self.dmp.trajectories(params[None])[0])
        goals, measured = np.empty_like(commands), np.empty_like(commands)
        position = self._read()["position_deg"]
        start = self.clock()
        for k in range(cfg.n_steps):
            deadline = start + k * cfg.control_period
            wait = deadline - self.clock()
            if wait > 0:
                self.sleep(wait)
            elif k:
                self._health["overruns"] += 1
            goals[k] = self.arm.clamp(commands[k])
            self._speeds(goals[k], position)
            self.arm.set_goals(goals[k])
            position = measured[k] = self._read()["position_deg"]
        self.sleep(max(0.0, start + cfg.n_steps * cfg.control_period - self.clock()))
        seen, settle = self._look(), 0.0
        if settle_needed(before, seen, cfg.settle_angle):
            self.sleep(cfg.settle_seconds)
            seen, settle = self._look(), cfg.settle_seconds
        state = self._state_seen(seen)
        eef_m = forward_kinematics(measured[-1])[-1]
        health = self._health
        outcome = {
            "ball": seen.xy, "ball_px": seen.px, "ball_detected": np.array(seen.detected), "ball_state": state,
            "eef": (eef_m - EEF_LOW) / (EEF_HIGH - EEF_LOW), "eef_m": eef_m, "joints": measured[-1],
            "commands": goals, "measured": measured, "settle_s": np.array(settle), "image": seen.image,
            "max_temperature": health["temperature"], "min_voltage": np.array(health["voltage"]),
            "overruns": np.array(health["overruns"]),
            "bus_retries": np.array(self.arm.bus.counters.retries - health["retries"]),
        }  # fmt: skip
        fields = {f.name: f for f in self.outcome_fields}
        arrays = {k: np.asarray(v, dtype=fields[k].dtype)[None].copy() for k, v in outcome.items()}
        self._context = None
        return Outcome({**arrays, **context.arrays})
