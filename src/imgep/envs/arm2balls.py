"""Arm-2-Balls: a 7-joint planar arm, a graspable ball and a random-walking distractor (spec section 1).

Kinematic control: at every step the arm pose is set to the commanded joints q_t ∈ [-1, 1]^7, the absolute link
angles are φ_i = π·Σ_{j≤i} q_j and the hand is Σ_i l_i (cos φ_i, sin φ_i). Once the hand comes closer than
``object_size`` to the ball, the ball sticks to the hand for the rest of the episode. The distractor follows a
clipped Gaussian random walk that no action influences. Every episode starts from the same context, unless
``random_start`` (the authors' unused ``stochastic`` option) draws the ball's start uniformly in [-0.9, 0.9]².

Randomness: episode i of a run takes the i-th distractor walk (and start) of the seeded stream, drawn ahead in
chunks of ``WALK_CHUNK`` episodes, so outcomes never depend on how rollouts are batched.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar

import numpy as np

from imgep.envs.base import Environment, Field, GoalModule, Outcome
from imgep.errors import check_settings
from imgep.primitives import CONTROLLERS, Controller, make_controller

WALK_CHUNK = 1024  # episodes of randomness drawn at once


@dataclass(frozen=True)
class Arm2BallsConfig:
    """Every constant of the environment; defaults are the authors' campaign values."""

    link_lengths: tuple[float, ...] = (0.3, 0.2, 0.2, 0.1, 0.1, 0.05, 0.05)
    object_size: float = 0.1  # grasp radius (the campaign value; the code's CLI default is 0.17)
    distractor_noise: float = 0.1  # σ of the distractor's per-step Gaussian step
    distractor_bound: float = 0.95  # the walk is clipped to ±bound on each axis
    ball_start: tuple[float, float] = (0.6, 0.6)
    distractor_start: tuple[float, float] = (0.7, -0.45)
    n_steps: int = 50
    controller: str = "dmp"
    ball_render_radius: float = 0.17  # drawn radius, independent of the grasp radius
    distractor_render_radius: float = 0.15
    random_start: bool = False  # the ball starts uniformly in [-0.9, 0.9]² each episode (a varying context)

    def __post_init__(self) -> None:
        check_settings(
            {
                "object_size": (self.object_size > 0, "must be > 0"),
                "distractor_noise": (self.distractor_noise >= 0, "must be >= 0"),
                "distractor_bound": (self.distractor_bound > 0, "must be > 0"),
                "n_steps": (self.n_steps > 0, "must be a positive integer"),
                "link_lengths": (len(self.link_lengths) > 0 and min(self.link_lengths) > 0, "must all be > 0"),
                "controller": (self.controller in CONTROLLERS, f"choose one of {', '.join(CONTROLLERS)}"),
            },
            self,
        )


class Arm2Balls(Environment):
    """The simulated environment; ``rollout`` runs a whole (N, P) batch of parameter vectors at once."""

    name = "arm2balls"
    Config = Arm2BallsConfig
    outcome_fields = (
        Field("ball", (2,), doc="final ball position"),
        Field("distractor", (2,), doc="final distractor position"),
        Field("hand", (2,), doc="final hand position"),
        Field("grasp_step", (), "int16", doc="step at which the ball was grasped, -1 if never"),
    )
    evaluated = "ball"
    engineered = (GoalModule("distractor", ("distractor",)), GoalModule("ball", ("ball",)))
    START_BOUND: ClassVar[float] = 0.9

    def __init__(self, config: Arm2BallsConfig | None = None, **overrides: object) -> None:
        super().__init__(config, **overrides)
        cfg = self.config
        self.controller: Controller = make_controller(
            cfg.controller, n_joints=len(cfg.link_lengths), n_steps=cfg.n_steps
        )
        self.link_lengths = np.asarray(cfg.link_lengths, dtype=np.float64)
        self.ball_start = np.asarray(cfg.ball_start, dtype=np.float64)
        self.distractor_start = np.asarray(cfg.distractor_start, dtype=np.float64)
        start = Field("ball_start", (2,), doc="ball position before the episode")
        self.context_fields = (start,) if cfg.random_start else ()
        self._rng: np.random.Generator | None = None

    @property
    def n_params(self) -> int:
        return self.controller.n_params

    @property
    def n_steps(self) -> int:
        return self.config.n_steps

    def seed(self, seed: int | np.random.SeedSequence, *, after: Outcome | None = None) -> Arm2Balls:
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self._rng = np.random.default_rng(seq)
        # a separate stream for the starts, so that random_start leaves the distractor walks unchanged
        self._start_rng = np.random.default_rng(np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, 7)))
        self._walks, self._starts, self._next = np.empty((0, self.n_steps, 2)), np.empty((0, 2)), 0
        if after is not None:
            self._take(len(after))
        return self

    def rollout(self, params: np.ndarray, *, trajectories: bool = False) -> Outcome:
        """Roll out (N, P) parameters through the controller; ``trajectories`` adds (N, T, ...) ``path_*`` fields."""
        q = self.controller.trajectories(params)
        walks, starts = self._take(len(q))
        return self.simulate(q, walks, starts, trajectories=trajectories)

    def rerun(self, params: np.ndarray, previous: Outcome) -> Outcome:
        """The arm and ball repeat ``previous`` exactly (they depend on the parameters alone); the distractor takes
        the next walks of the stream. With a random start the ball starts elsewhere, so it is a new rollout."""
        if self.config.random_start:
            return self.rollout(params)
        walks, _ = self._take(len(params))
        return Outcome(
            {
                "ball": previous.ball.copy(),
                "distractor": walks[:, -1].copy(),
                "hand": previous.hand.copy(),
                "grasp_step": previous.grasp_step.copy(),
            }
        )

    def context(self) -> Outcome:
        if not self.config.random_start:
            return Outcome({})
        self._ensure(1)
        return Outcome({"ball_start": self._starts[self._next : self._next + 1].copy()})

    def simulate(
        self,
        q: np.ndarray,
        distractor: np.ndarray,
        ball_start: np.ndarray | None = None,
        *,
        trajectories: bool = False,
    ) -> Outcome:
        """Run (N, T, J) joint commands with distractor paths (N, T, 2) and ball starts (N, 2) (default: the
        config's)."""
        n = q.shape[0]
        if q.shape[1:] != (self.n_steps, len(self.link_lengths)):
            raise ValueError(
                f"joint commands must have shape (N, {self.n_steps}, {len(self.link_lengths)}), got {q.shape}"
            )
        if distractor.shape != (n, self.n_steps, 2):
            raise ValueError(f"distractor paths must have shape {(n, self.n_steps, 2)}, got {distractor.shape}")
        rest = self.ball_start if ball_start is None else ball_start  # (2,) or (N, 2)
        start = rest if ball_start is None else rest[:, None, :]
        hand = hand_positions(q, self.link_lengths)  # (N, T, 2)
        offset = hand - start
        touching = np.einsum("ntk,ntk->nt", offset, offset) < self.config.object_size**2
        grasped = touching.any(axis=1)
        grasp_step = np.where(grasped, touching.argmax(axis=1), -1)
        ball = np.where(grasped[:, None], hand[:, -1], rest)
        arrays = {"ball": ball, "distractor": distractor[:, -1].copy(), "hand": hand[:, -1].copy(),
                  "grasp_step": grasp_step}  # fmt: skip
        if ball_start is not None:
            arrays["ball_start"] = ball_start.copy()
        if trajectories:
            held = np.arange(self.n_steps)[None, :] >= np.where(grasped, grasp_step, self.n_steps)[:, None]
            arrays.update(path_q=q, path_hand=hand, path_ball=np.where(held[:, :, None], hand, start),
                          path_distractor=distractor)  # fmt: skip
        return Outcome(arrays)

    def observe(self, outcome: Outcome) -> np.ndarray:
        """The agent's 64×64 RGB observations of the final states, (N, 64, 64, 3) uint8 (arm not drawn)."""
        from imgep.envs.render import render_observations

        return render_observations(
            outcome.ball,
            outcome.distractor,
            ball_radius=self.config.ball_render_radius,
            distractor_radius=self.config.distractor_render_radius,
        )

    def summary(self, outcome: Outcome) -> dict:
        return {"ball_moved_fraction": float((outcome.grasp_step >= 0).mean()) if len(outcome) else 0.0}

    def _ensure(self, n: int) -> None:
        """Draw whole chunks of walks (and starts) until n more episodes are buffered."""
        if self._rng is None:
            raise RuntimeError("Arm2Balls: call seed() before running episodes")
        if self._next + n <= len(self._walks):
            return
        n_chunks = -(-(self._next + n - len(self._walks)) // WALK_CHUNK)
        walks = [self._walk_chunk() for _ in range(n_chunks)]
        self._walks = np.concatenate([self._walks[self._next :], *walks])
        if self.config.random_start:
            b = self.START_BOUND
            starts = self._start_rng.uniform(-b, b, (n_chunks * WALK_CHUNK, 2))
            self._starts = np.concatenate([self._starts[self._next :], starts])
        self._next = 0

    def _take(self, n: int) -> tuple[np.ndarray, np.ndarray | None]:
        self._ensure(n)
        rows = slice(self._next, self._next + n)
        self._next += n
        return self._walks[rows], self._starts[rows] if self.config.random_start else None

    def _walk_chunk(self) -> np.ndarray:
        """Distractor positions after each of the T steps of WALK_CHUNK episodes, (WALK_CHUNK, T, 2)."""
        cfg = self.config
        steps = self._rng.standard_normal((cfg.n_steps, WALK_CHUNK, 2))
        steps *= cfg.distractor_noise
        paths = np.empty((cfg.n_steps, WALK_CHUNK, 2))
        d = np.broadcast_to(self.distractor_start, (WALK_CHUNK, 2)).copy()
        lo, hi = -cfg.distractor_bound, cfg.distractor_bound
        for t in range(cfg.n_steps):
            d += steps[t]
            np.clip(d, lo, hi, out=d)
            paths[t] = d
        return paths.transpose(1, 0, 2)


def hand_positions(q: np.ndarray, link_lengths: np.ndarray) -> np.ndarray:
    """Forward kinematics: (N, T, J) joint commands -> (N, T, 2) hand positions.

    The cumulative joint sum is a product with a triangular matrix. Cosines and sines come from torch: its
    vectorised float64 kernels run several times faster than numpy's here, on small and large batches alike.
    """
    import torch  # deferred: importing torch takes about a second, and only rollouts need it

    phi = torch.from_numpy(q @ _cumulative_angles(q.shape[-1]))
    cos, sin = torch.cos(phi).numpy(), torch.sin(phi).numpy()
    hand = np.empty(q.shape[:-1] + (2,))
    np.matmul(cos, link_lengths, out=hand[..., 0])
    np.matmul(sin, link_lengths, out=hand[..., 1])
    return hand


def arm_points(q: np.ndarray, link_lengths: np.ndarray) -> np.ndarray:
    """Joint positions of one pose: (J,) joint commands -> (J + 1, 2), from the base at the origin to the hand."""
    q = np.asarray(q, dtype=np.float64)
    lengths = np.asarray(link_lengths, dtype=np.float64)
    if q.shape != lengths.shape or not np.isfinite(q).all():
        raise ValueError(f"q: expected {lengths.shape} finite joint commands, got shape {q.shape}")
    phi = q @ _cumulative_angles(len(q))
    steps = lengths[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)], axis=0)


@lru_cache(maxsize=8)
def _cumulative_angles(n_joints: int) -> np.ndarray:
    """(J, J) matrix M with (q @ M)_i = π·Σ_{j≤i} q_j."""
    return np.pi * np.triu(np.ones((n_joints, n_joints)))
