"""ergojr-sim: the robot experiment's arena (paper section 3.2) with a simulated Poppy ErgoJr, camera and ball.

One episode, as on the authors' arenas (spec robot.md section 1.4): the arm goes back to the all-zero reset pose
in 1 s (which may knock the ball), the camera takes the context frame, the 48 DMP parameters become 40 goals of
the six motors, one every 0.15 s, the camera takes the outcome frame, and when the ball's tracked angle changed by
more than 0.05 rad (wrapped, unlike the authors' rule) the robot waits 3 s for it to stop and takes the frame again.
The ball is never reset: each episode's context is where the last left it.

Both frames go through the tracker and the crop of ``imgep.robot.perception``, exactly as real frames do. What the
robot reports is what it saw: the ball's tracked position (NaN when the arm hides it, flagged by
``ball_detected``) and the end effector from the measured joints; the simulator's ground truth is kept beside it
in the ``sim_*`` fields. The engineered goal space (RGE-EFR) is the authors' ``FlatFI``: the outcome ball's polar
state and the end effector, with the context ball's polar state before them in the nearest-neighbour key; where
the tracker lost the ball, its state is the last one seen (the authors' learner did the same, silently; here
``ball_detected`` says so and the coverage metrics leave such episodes out).

Randomness: episode i draws motor and sensor noise from its own stream (the seed and i), so outcomes never depend
on batching, and ``seed(after=...)`` restores the arena from the last recorded episode's ``sim_state``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imgep.envs.base import Environment, Field, GoalModule, Outcome
from imgep.errors import check_settings
from imgep.portable import atan2
from imgep.primitives import DMP
from imgep.robot.arena import Arena, ArenaConfig, initial_state
from imgep.robot.camera import CameraConfig, render_frame
from imgep.robot.kinematics import dmp_to_degrees, forward_kinematics
from imgep.robot.motors import MotorConfig, execute, reset_path
from imgep.robot.perception import Perception, Sighting
from imgep.robot.tracker import TrackerConfig, wrapped_angle_change

# the authors' min-max normalisation of the end effector (mugllearning.py), metres; features lie in [0, 1]
EEF_LOW = np.array([-0.2293, -0.2277, 0.0123])
EEF_HIGH = np.array([0.2300, 0.2188, 0.3004])
ZERO_POSE = np.zeros(6)


def _nested(cls: type, value: object):
    """A nested config from itself or from its dict (as read back from JSON: lists become the tuples it keeps)."""
    if isinstance(value, cls):
        return value
    return cls(**{k: _tuples(v) for k, v in dict(value).items()})


def _tuples(value: object) -> object:
    """Lists (at any depth) as tuples, as the configs keep them (hashable)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list | tuple) else value


@dataclass(frozen=True)
class ErgoJrSimConfig:
    """The episode's constants and the simulator's parts, each a config of its own (defaults: spec robot.md)."""

    n_steps: int = 40  # DMP steps, one goal every control period
    settle_seconds: float = 3.0  # the wait when the ball moved
    settle_angle: float = 0.05  # rad: a larger (wrapped) change of the tracked angle triggers the wait
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    motors: MotorConfig = field(default_factory=MotorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        for name, cls in (("arena", ArenaConfig), ("motors", MotorConfig), ("camera", CameraConfig),
                          ("tracker", TrackerConfig)):  # fmt: skip
            object.__setattr__(self, name, _nested(cls, getattr(self, name)))
        check_settings(
            {
                "n_steps": (self.n_steps > 0, "must be a positive integer"),
                "settle_seconds": (self.settle_seconds >= 0, "must be >= 0"),
                "settle_angle": (self.settle_angle > 0, "must be > 0"),
            },
            self,
        )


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


class ErgoJrSim(RobotArena):
    """The simulated ErgoJr arena; episodes run one after another (the ball carries over)."""

    name = "ergojr-sim"
    robot = "simulated-ergojr"
    Config = ErgoJrSimConfig
    outcome_fields = OUTCOME_FIELDS
    context_fields = CONTEXT_FIELDS
    evaluated = "ball"
    engineered = (GoalModule("ball+eef", ("ball_state", "eef")),)
    engineered_context = ("context_state",)

    def __init__(self, config: ErgoJrSimConfig | None = None, **overrides: object) -> None:
        super().__init__(config, **overrides)
        cfg = self.config
        self.dmp = DMP(n_joints=6, n_steps=cfg.n_steps)
        self.arena = Arena(cfg.arena)
        self.perception = Perception(cfg.camera, cfg.tracker)
        self._seq: np.random.SeedSequence | None = None
        self._context = None

    @property
    def n_params(self) -> int:
        return self.dmp.n_params

    def seed(self, seed: int | np.random.SeedSequence, *, after: Outcome | None = None) -> ErgoJrSim:
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self._seq = seq
        start_rng = np.random.default_rng(np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, 1 << 30)))
        self._ball = initial_state(self.config.arena, start_rng)
        self._joints = ZERO_POSE.copy()
        self.perception.calibrate(self._frame(self._ball, ZERO_POSE, None))
        self._last_seen = np.array([np.nan, np.nan])
        self._episode, self._context = 0, None
        if after is not None and len(after):
            self._ball = after.sim_state[-1].copy()
            self._joints = after.sim_joints[-1].copy()
            self._last_seen = after.ball_state[-1].copy()
            self._episode = len(after)
        return self

    def place_ball(self, rng: np.random.Generator) -> None:
        """Put the ball at rest at a random place on its track (the next context sees it there): how the robot
        dataset shows the ball all around the track, which random episodes alone rarely move it to."""
        if self._context is not None:
            raise RuntimeError("place_ball between episodes, not after the context was taken")
        self._ball = initial_state(self.config.arena, rng)

    @property
    def calibration(self):
        return self.perception.calibration

    def summary(self, outcome: Outcome) -> dict:
        n = max(len(outcome), 1)
        return {"robot": {
            "ball_detected": float(outcome.ball_detected.mean()) if len(outcome) else None,
            "ball_moved": float(outcome.sim_moved.sum() / n),
            "arm_contact": float(outcome.sim_contact.sum() / n),
            "reseeded": int(outcome.sim_reseeded.sum()),
        }}  # fmt: skip

    # ------------------------------------------------------------------------------------------------------
    def _rng(self) -> np.random.Generator:
        """The current episode's own stream."""
        seq = self._seq
        return np.random.default_rng(np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, self._episode)))

    def _frame(self, ball: np.ndarray, joints: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        arm = forward_kinematics(joints) * 1000.0
        return render_frame(ball[:2], arm, self.config.camera, rng)

    def _capture_context(self) -> tuple[Outcome, Sighting, np.random.Generator]:
        """Reset the arm (the ball may be knocked), then look: the context row, its sighting, the episode's rng."""
        if self._seq is None:
            raise RuntimeError("seed the environment before running episodes")
        rng = self._rng()
        moved = self.arena.run(self._ball, reset_path(self._joints, self.config.motors), rng=rng)
        self._ball, self._joints = moved.state, ZERO_POSE.copy()
        seen = self.perception.see(self._frame(self._ball, ZERO_POSE, rng))
        state = self._state_seen(seen)
        row = Outcome({
            "context_state": state[None].copy(),
            "context_ball": seen.xy[None],
            "context_px": seen.px[None],
            "context_detected": np.array([seen.detected]),
            "context_image": seen.image[None],
            "sim_context_ball": self._ball[None, :2].copy(),
        })  # fmt: skip
        self._reseeded = moved.reseeded
        return row, seen, rng

    def _episode_outcome(self, params: np.ndarray) -> Outcome:
        self.context()
        context, before, rng = self._context
        cfg = self.config
        commands = dmp_to_degrees(self.dmp.trajectories(params[None])[0])
        trace = execute(commands, ZERO_POSE, cfg.motors, rng)
        run = self.arena.run(self._ball, trace.path_deg, rng=rng)
        seen = self.perception.see(self._frame(run.state, trace.final_deg, rng))
        moved, contact, reseeded, settle = run.moved, run.contact, run.reseeded or self._reseeded, 0.0
        if settle_needed(before, seen, cfg.settle_angle):
            still = self.arena.run(run.state, trace.final_deg[None], settle_seconds=cfg.settle_seconds, rng=rng)
            run, settle = still, cfg.settle_seconds
            moved, reseeded = moved or still.moved, reseeded or still.reseeded
            seen = self.perception.see(self._frame(run.state, trace.final_deg, rng))
        self._ball, self._joints = run.state, trace.final_deg.copy()
        state = self._state_seen(seen)
        measured = trace.measured_deg[-1]
        eef_m = forward_kinematics(measured)[-1]
        outcome = {
            "ball": seen.xy, "ball_px": seen.px, "ball_detected": np.array(seen.detected), "ball_state": state,
            "eef": (eef_m - EEF_LOW) / (EEF_HIGH - EEF_LOW), "eef_m": eef_m, "joints": measured,
            "commands": trace.goals_deg, "measured": trace.measured_deg, "settle_s": np.array(settle),
            "image": seen.image, "sim_ball": run.state[:2], "sim_state": run.state, "sim_joints": trace.final_deg,
            "sim_moved": np.array(moved), "sim_contact": np.array(contact), "sim_reseeded": np.array(reseeded),
        }  # fmt: skip
        fields = {f.name: f for f in OUTCOME_FIELDS}
        arrays = {k: np.asarray(v, dtype=fields[k].dtype)[None].copy() for k, v in outcome.items()}
        self._episode, self._context = self._episode + 1, None
        return Outcome({**arrays, **context.arrays})


def settle_needed(before: Sighting, after: Sighting, angle: float) -> bool:
    """The settle rule: the tracked angle changed by more than ``angle`` (wrapped), or the ball was seen in only one
    of the two frames (the robot cannot tell whether it moved, so it waits)."""
    if before.detected != after.detected:
        return True
    if not before.detected:
        return False
    change = wrapped_angle_change(atan2(*before.xy[::-1]), atan2(*after.xy[::-1]))
    return abs(float(change)) > angle
