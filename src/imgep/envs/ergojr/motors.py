"""An imprecise XL-320 motor model for the simulated ErgoJr (robot spec §2.5, §1.1 clamping, §1.4 timing).

Each control period the driver sends one goal per joint, as APEX did (a 0.2 s pypot 'dummy' goto every 0.15 s).
A motor then moves at constant speed towards its effective goal: speed = |goal − position at command time| /
reach_duration, capped at ``max_speed``; it does not move at all when that distance is below the ±1 register
deadband. Goals are first clamped to the motor's angle limits (m1's DMP range of ±180° saturates at ±150°).

Imprecision: the effective goal is the clamped goal plus a fresh Gaussian positioning error (``noise_deg``) and an
optional constant droop of m2/m3 under the arm's weight (``sag_deg``); the position read back at the end of each
period adds a read-out error (``read_noise_deg``). Because each goto is a constant-speed ramp that may stop at its
goal, the path within a period is piecewise linear and is written in closed form at every physics substep.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imgep.envs.ergojr.kinematics import ANGLE_LIMITS_DEG
from imgep.errors import check_settings

REGISTER_DEG = 300.0 / 1023.0  # one XL-320 position unit (pypot's conversion)


@dataclass(frozen=True)
class MotorConfig:
    """Every constant of the motor model; times in seconds, angles in degrees (joint convention)."""

    control_period: float = 0.15  # one goal per period (APEX: reach, then sleep 0.15 s)
    reach_duration: float = 0.2  # pypot 'dummy' goto duration: speed = |Δ| / reach_duration
    max_speed: float = 400.0  # °/s cap on the goto speed (estimate; the XL-320's no-load speed is ≈684 °/s)
    deadband: float = REGISTER_DEG  # a motor whose |goal − position| is below this does not move (±1 unit)
    noise_deg: float = 0.5  # σ of the Gaussian positioning error added to every goal (estimate)
    read_noise_deg: float = 0.0  # σ of the Gaussian read-out error on the measured positions (estimate)
    sag_deg: float = 0.0  # droop of m2 and m3 towards positive angles (forward, down) under load (estimate)
    limits: tuple[tuple[float, float], ...] = ANGLE_LIMITS_DEG  # goals are clamped to these, per joint
    substeps: int = 36  # physics substeps per control period (dt = 0.15 / 36 = 1/240 s)
    reset_seconds: float = 1.0  # the reset to the all-zero pose is a goto of this duration

    def __post_init__(self) -> None:
        check_settings(
            {
                "control_period": (self.control_period > 0, "must be > 0"),
                "reach_duration": (self.reach_duration > 0, "must be > 0"),
                "max_speed": (self.max_speed > 0, "must be > 0"),
                "deadband": (self.deadband >= 0, "must be >= 0"),
                "noise_deg": (self.noise_deg >= 0, "must be >= 0"),
                "read_noise_deg": (self.read_noise_deg >= 0, "must be >= 0"),
                "limits": (
                    len(self.limits) == 6 and all(low < high for low, high in self.limits),
                    "must be 6 (low, high) pairs with low < high",
                ),
                "substeps": (self.substeps > 0, "must be a positive integer"),
                "reset_seconds": (self.reset_seconds > 0, "must be > 0"),
            },
            self,
        )

    @property
    def dt(self) -> float:
        """Physics substep in seconds."""
        return self.control_period / self.substeps


@dataclass(frozen=True)
class MotorTrace:
    """What the motors did over one episode of T control periods with S substeps each (all in degrees)."""

    goals_deg: np.ndarray  # (T, 6) commands after clamping to the angle limits
    measured_deg: np.ndarray  # (T, 6) positions read back at the end of each period
    path_deg: np.ndarray  # (T·S + 1, 6) true positions at every substep; row 0 is the start pose

    @property
    def final_deg(self) -> np.ndarray:
        """(6,) true position at the end of the episode."""
        return self.path_deg[-1]


def clamp_goals(commands_deg: np.ndarray, config: MotorConfig) -> np.ndarray:
    """Commands (..., 6) in degrees clamped to the motors' angle limits, as pypot and the firmware do."""
    low, high = np.asarray(config.limits, dtype=np.float64).T
    return np.clip(np.asarray(commands_deg, dtype=np.float64), low, high)


def execute(
    commands_deg: np.ndarray, start_deg: np.ndarray, config: MotorConfig, rng: np.random.Generator
) -> MotorTrace:
    """Run (T, 6) goals, one per control period, from the (6,) start pose; ``rng`` draws the noise."""
    commands = np.asarray(commands_deg, dtype=np.float64)
    start = np.asarray(start_deg, dtype=np.float64)
    if commands.ndim != 2 or commands.shape[1] != 6 or start.shape != (6,):
        raise ValueError(f"expected commands (T, 6) and start (6,), got {commands.shape} and {start.shape}")
    goals = clamp_goals(commands, config)
    targets = goals + rng.normal(0.0, config.noise_deg, goals.shape) if config.noise_deg else goals.copy()
    targets[:, 1:3] += config.sag_deg
    targets = clamp_goals(targets, config)  # the firmware limits bound the motor whatever its error
    times = _substep_times(config.control_period, config.substeps)
    period_start, distance = _period_moves(targets, start, config)
    path = np.empty((len(goals) * config.substeps + 1, 6))
    path[0] = start
    out = path[1:].reshape(len(goals), config.substeps, 6)
    _ramps(period_start, distance, times, config.reach_duration, config.max_speed, out)
    measured = path[config.substeps :: config.substeps].copy()
    if config.read_noise_deg:
        measured += rng.normal(0.0, config.read_noise_deg, measured.shape)
    return MotorTrace(goals_deg=goals, measured_deg=measured, path_deg=path)


def _substep_times(duration: float, n_steps: int) -> np.ndarray:
    """(n_steps,) times of the substeps in seconds, the last exactly ``duration``."""
    return duration * (np.arange(1, n_steps + 1) / n_steps)


def _period_moves(targets: np.ndarray, start: np.ndarray, config: MotorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per period (T, 6): the position at command time and the signed distance to go (0 within the deadband).

    Only this recurrence loops, over periods and joints in plain floats (numpy calls on 6-vectors cost ~3x more);
    the substeps follow in closed form. The move over one period is the ramp of ``_ramps`` at t = control_period,
    with the same float operations, so that the path stays continuous to the last bit.
    """
    fraction = min(config.control_period / config.reach_duration, 1.0)
    cap, deadband = config.max_speed * config.control_period, config.deadband
    starts, distances = [], []
    for position, column in zip(start.tolist(), targets.T.tolist(), strict=True):
        joint_starts, joint_distances = [], []
        for target in column:
            delta = target - position
            if abs(delta) < deadband:
                delta = 0.0
            joint_starts.append(position)
            joint_distances.append(delta)
            position += math.copysign(min(abs(delta) * fraction, cap), delta)
        starts.append(joint_starts)
        distances.append(joint_distances)
    return np.array(starts).T, np.array(distances).T


def _ramps(
    start: np.ndarray, distance: np.ndarray, times: np.ndarray, duration: float, max_speed: float, out: np.ndarray
) -> None:
    """Gotos of ``duration`` capped at ``max_speed``: constant-speed moves that stop at their goal.

    (K, 6) starts and signed distances, (S,) times since the command -> positions written to ``out`` (K, S, 6).
    The distance covered after t is min(|Δ|·min(t/duration, 1), max_speed·t).
    """
    share = np.minimum(times / duration, 1.0)[None, :, None]
    magnitude = np.abs(distance)
    np.multiply(magnitude[:, None, :], share, out=out)
    if magnitude.max(initial=0.0) > max_speed * duration:  # the speed cap binds somewhere
        np.minimum(out, (max_speed * times)[None, :, None], out=out)
    np.copysign(out, distance[:, None, :], out=out)
    out += start[:, None, :]


def reset_path(start_deg: np.ndarray, config: MotorConfig) -> np.ndarray:
    """Positions (R + 1, 6) at every substep of the reset goto from the (6,) start to the all-zero pose.

    R = round(reset_seconds / dt) substeps (240 at the defaults): one goto lasting R·dt ≈ reset_seconds at constant
    speed (capped at max_speed), without noise, that ends exactly at zero; row 0 is the start. Joints within the
    deadband of zero stay put.
    """
    start = np.asarray(start_deg, dtype=np.float64)
    if start.shape != (6,):
        raise ValueError(f"start_deg: expected shape (6,), got {start.shape}")
    n_steps = max(1, round(config.reset_seconds / config.dt))
    distance = -start
    distance[np.abs(distance) < config.deadband] = 0.0
    times = _substep_times(n_steps * config.dt, n_steps)
    path = np.empty((n_steps + 1, 6))
    path[0] = start
    _ramps(start[None], distance[None], times, times[-1], config.max_speed, path[None, 1:])
    return path
