"""ergojr-sim: the robot experiment's arena (paper section 3.2) with a simulated Poppy ErgoJr, camera and ball.

One episode, as on the authors' arenas (spec robot.md section 1.4): the arm goes back to the all-zero reset pose
in 1 s (which may knock the ball), the camera takes the context frame, the 48 DMP parameters become 40 goals of
the six motors, one every 0.15 s, the camera takes the outcome frame, and when the ball's tracked angle changed by
more than 0.05 rad (wrapped, unlike the authors' rule) the robot waits 3 s for it to stop and takes the frame again.
The ball is never reset: each episode's context is where the last left it.

Both frames go through the tracker and the crop of ``imgep.vision.perception``, exactly as real frames do. What the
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

from imgep.configs import setting
from imgep.contract import Outcome
from imgep.envs.ergojr.arena import (
    CONTEXT_FIELDS,
    EEF_HIGH,
    EEF_LOW,
    OUTCOME_FIELDS,
    ZERO_POSE,
    RobotArena,
    nested_config,  # fmt: skip
    settle_needed,
)
from imgep.envs.ergojr.camera import render_frame
from imgep.envs.ergojr.kinematics import dmp_to_degrees, forward_kinematics
from imgep.envs.ergojr.motors import MotorConfig, execute, reset_path
from imgep.envs.ergojr.physics import Arena, ArenaConfig, initial_state
from imgep.errors import check_settings
from imgep.primitives import DMP
from imgep.vision.camera import CameraConfig
from imgep.vision.perception import Perception, Sighting
from imgep.vision.tracker import TrackerConfig


@dataclass(frozen=True)
class ErgoJrSimConfig:
    """The episode's constants and the simulator's parts, each a config of its own (defaults: spec robot.md)."""

    n_steps: int = setting(40, "DMP steps, one goal every control period")
    settle_seconds: float = setting(3.0, "ergojr-sim: the wait when the ball moved, s")
    settle_angle: float = setting(0.05, "ergojr-sim: a larger change of the tracked angle (rad) makes it wait")
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    motors: MotorConfig = field(default_factory=MotorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        for name, cls in (("arena", ArenaConfig), ("motors", MotorConfig), ("camera", CameraConfig),
                          ("tracker", TrackerConfig)):  # fmt: skip
            object.__setattr__(self, name, nested_config(cls, getattr(self, name)))
        check_settings(
            {
                "n_steps": (self.n_steps > 0, "must be a positive integer"),
                "settle_seconds": (self.settle_seconds >= 0, "must be >= 0"),
                "settle_angle": (self.settle_angle > 0, "must be > 0"),
            },
            self,
        )


class ErgoJrSim(RobotArena):
    """The simulated ErgoJr arena; episodes run one after another (the ball carries over)."""

    name = "ergojr-sim"
    robot = "simulated-ergojr"
    Config = ErgoJrSimConfig
    outcome_fields = OUTCOME_FIELDS
    context_fields = CONTEXT_FIELDS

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

    def observation_dataset(self, n: int, seed: int) -> tuple[str, dict[str, np.ndarray]]:
        """("robot", :func:`robot_dataset` of ``seed``): the context and outcome images of random episodes."""
        return "robot", robot_dataset(self, n, seed)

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


def robot_dataset(env: ErgoJrSim, n: int, seed: int) -> dict[str, np.ndarray]:
    """n images of random episodes on a robot environment (``ergojr-sim``): each episode gives its context then its
    outcome image. Before each episode the ball is put at a random place on its track (random episodes move it in
    about 1 % of episodes, so without this the images would show it in a few places only). Also ``ball_px``
    (n, 2) the tracked centre (NaN where the arm hid the ball), ``ball_mm`` (n, 2) the true centre in the frame,
    and ``outcome`` (n,) bool: which images are outcome frames."""
    episodes = (n + 1) // 2
    param_seq, ball_seq, env_seq = np.random.SeedSequence(seed).spawn(3)
    params = np.random.default_rng(param_seq).uniform(-1.0, 1.0, (episodes, env.n_params))
    balls = np.random.default_rng(ball_seq)
    env.seed(env_seq)
    parts = []
    for row in params:
        env.place_ball(balls)
        parts.append(env.rollout(row[None]))
    out = Outcome.concat(parts)

    def interleave(context: np.ndarray, outcome: np.ndarray) -> np.ndarray:
        return np.stack([context, outcome], axis=1).reshape(2 * episodes, *context.shape[1:])[:n]

    return {
        "images": interleave(out.context_image, out.image),
        "ball_px": interleave(out.context_px, out.ball_px),
        "ball_mm": interleave(out.sim_context_ball, out.sim_ball),
        "outcome": np.arange(n) % 2 == 1,
    }
