"""What the simulated and the real ErgoJr arena share: the fields an episode reports, the engineered goal space,
the settle rule and ``RobotArena``, the episode loop both run (spec robot.md section 1.4)."""

from __future__ import annotations

import dataclasses

import numpy as np

from imgep.contract import Environment, Field, GoalModule, Outcome
from imgep.portable import atan2
from imgep.vision.perception import Sighting
from imgep.vision.tracker import wrapped_angle_change

# the authors' min-max normalisation of the end effector (mugllearning.py), metres; features lie in [0, 1]
EEF_LOW = np.array([-0.2293, -0.2277, 0.0123])
EEF_HIGH = np.array([0.2300, 0.2188, 0.3004])
ZERO_POSE = np.zeros(6)


def nested_config(cls: type, value: object):
    """A nested config from itself or from its dict (as read back from JSON: lists become the tuples it keeps)."""
    if isinstance(value, cls):
        return value
    return cls(**{k: _tuples(v) for k, v in dict(value).items()})


def _tuples(value: object) -> object:
    """Lists (at any depth) as tuples, as the configs keep them (hashable)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list | tuple) else value


_BALL = "the ball's tracked centre"
OUTCOME_FIELDS = (
    Field("ball", (2,), doc=f"{_BALL} about the arena centre, in arena radii (x right, y up); NaN if not found",
          missing=True),
    Field("ball_px", (2,), doc=f"{_BALL} in pixels of the raw frame; NaN if not found", missing=True),
    Field("ball_detected", (), "bool", doc="the tracker found the ball in the outcome frame"),
    Field("ball_state", (2,), doc="the authors' polar ball state ((r - 2.236)/97.24, (θ + π)/2π); last seen if lost"),
    Field("eef", (3,), doc="end effector from the measured joints, the authors' min-max features in [0, 1]"),
    Field("eef_m", (3,), doc="end effector from the measured joints, metres in the base frame"),
    Field("joints", (6,), doc="measured joint angles at the end of the movement, degrees"),
    Field("commands", (40, 6), "float32", doc="commanded joint goals of each control step, degrees"),
    Field("measured", (40, 6), "float32", doc="joint angles read back at each control step, degrees"),
    Field("settle_s", (), doc="seconds waited for the ball to stop before the outcome frame"),
    Field("image", (64, 64, 3), "uint8", doc="the outcome observation (the VAE's input)"),
    Field("sim_ball", (2,), doc="simulator truth: the ball's centre in mm"),
    Field("sim_state", (5,), doc="simulator truth: ball x, y (mm), velocity (mm/s) and spin (rad/s) at the end"),
    Field("sim_joints", (6,), doc="simulator truth: joint angles at the end, degrees"),
    Field("sim_moved", (), "bool", doc="simulator truth: the ball moved during the episode"),
    Field("sim_contact", (), "bool", doc="simulator truth: the arm touched the ball"),
    Field("sim_reseeded", (), "bool", doc="the ball left the track and was put back on it (an event of the log)"),
)  # fmt: skip
CONTEXT_FIELDS = (
    Field("context_state", (2,), doc="the context ball's polar state (last seen if lost): the contextual key"),
    Field("context_ball", (2,), doc=f"{_BALL} before the episode, in arena radii; NaN if not found", missing=True),
    Field("context_px", (2,), doc=f"{_BALL} before the episode, in pixels; NaN if not found", missing=True),
    Field("context_detected", (), "bool", doc="the tracker found the ball in the context frame"),
    Field("context_image", (64, 64, 3), "uint8", doc="the context observation"),
    Field("sim_context_ball", (2,), doc="simulator truth: the ball's centre in mm in the context frame"),
)


class RobotArena(Environment):
    """What the simulated and the real arena share: the context taken once per episode (``_capture_context`` returns
    the row first), episodes run one after another (``_episode_outcome``), the ball state last seen."""

    stateful = True
    _context: tuple | None = None
    _last_seen: np.ndarray

    def context(self) -> Outcome:
        if self._context is None:
            self._context = self._capture_context()
        return self._context[0]

    def rollout(self, params: np.ndarray) -> Outcome:
        params = np.asarray(params, dtype=np.float64)
        if params.ndim != 2 or params.shape[1] != self.n_params:
            raise ValueError(f"parameters must have shape (N, {self.n_params}), got {params.shape}")
        return Outcome.concat([self._episode_outcome(p) for p in params]) if len(params) else self.empty_outcome(0)

    def observe(self, outcome: Outcome) -> np.ndarray:
        return outcome.image

    def _state_seen(self, seen: Sighting) -> np.ndarray:
        """The ball's polar state in a frame: what the tracker found, or the last state seen when it lost the ball."""
        if seen.detected:
            self._last_seen = seen.features
        return self._last_seen

    # the engineered goal space (RGE-EFR): the authors' FlatFI, the outcome ball's polar state and the end effector
    evaluated = "ball"
    engineered = (GoalModule("ball+eef", ("ball_state", "eef")),)
    engineered_context = ("context_state",)

    def describe(self) -> dict:
        """The robot's facts for a log's manifest: which robot, its DMP, camera, tracker and calibration."""
        config = self.config
        return {
            "robot": self.robot,
            "source": "simulator" if self.robot.startswith("simulated") else "hardware",
            "dmp": {"n_dmps": 6, "n_bfs": self.dmp.n_basis, "n_steps": self.dmp.n_steps,
                    "weight_scale": self.dmp.weight_scale, "goal_scale": 1.0, "n_params": self.n_params,
                    "paper_n_params": 49, "velocity_integrated": False},  # the authors' first-order quirk, spec 2
            "camera": {"width": config.camera.width, "height": config.camera.height},
            "tracker": dataclasses.asdict(config.tracker),
            "calibration": self.calibration.to_dict(),
        }  # fmt: skip


def settle_needed(before: Sighting, after: Sighting, angle: float) -> bool:
    """The settle rule: the tracked angle changed by more than ``angle`` (wrapped), or the ball was seen in only one
    of the two frames (the robot cannot tell whether it moved, so it waits)."""
    if before.detected != after.detected:
        return True
    if not before.detected:
        return False
    change = wrapped_angle_change(atan2(*before.xy[::-1]), atan2(*after.xy[::-1]))
    return abs(float(change)) > angle
