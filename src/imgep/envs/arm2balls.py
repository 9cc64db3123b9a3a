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

from imgep.configs import setting
from imgep.contract import Environment, Field, GoalModule, Outcome
from imgep.errors import check_settings
from imgep.portable import sincos, sincos_into
from imgep.primitives import BLOCK, CONTROLLERS, Controller, make_controller

WALK_CHUNK = 1024  # episodes of randomness drawn at once


@dataclass(frozen=True)
class Arm2BallsConfig:
    """Every constant of the environment; defaults are the authors' campaign values."""

    link_lengths: tuple[float, ...] = (0.3, 0.2, 0.2, 0.1, 0.1, 0.05, 0.05)
    object_size: float = setting(0.1, "grasp radius")  # the campaign value; the code's CLI default is 0.17
    distractor_noise: float = setting(0.1, "σ of the distractor's random-walk step")
    distractor_bound: float = setting(0.95, "the distractor's walk is clipped to ±this")
    ball_start: tuple[float, float] = (0.6, 0.6)
    distractor_start: tuple[float, float] = (0.7, -0.45)
    n_steps: int = setting(50, "steps per episode")
    controller: str = setting("dmp", "motion primitive: dmp or rbf")
    ball_render_radius: float = setting(0.17, "drawn ball radius")  # independent of the grasp radius
    distractor_render_radius: float = setting(0.15, "drawn distractor radius")
    random_start: bool = setting(False, "the ball starts uniformly in [-0.9, 0.9]² each episode")

    def __post_init__(self) -> None:
        check_settings(
            {
                "object_size": (self.object_size > 0, "must be > 0"),
                "distractor_noise": (self.distractor_noise >= 0, "must be >= 0"),
                "distractor_bound": (self.distractor_bound > 0, "must be > 0"),
                "n_steps": (self.n_steps > 0, "must be a positive integer"),
                "ball_render_radius": (self.ball_render_radius > 0, "must be > 0"),
                "distractor_render_radius": (self.distractor_render_radius > 0, "must be > 0"),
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
    def variant(self) -> str:
        """A campaign's runs are told apart by their controller."""
        return self.config.controller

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
        size = self.config.object_size
        if trajectories or n < SCREEN_FROM:
            hand = hand_positions(q, self.link_lengths)  # (N, T, 2)
            final, touching = hand[:, -1].copy(), _within(hand, start, size)
        else:
            final, touching = self._final_and_touching(q, start, size)
        grasped = touching.any(axis=1)
        grasp_step = np.where(grasped, touching.argmax(axis=1), -1)
        ball = np.where(grasped[:, None], final, rest)
        arrays = {"ball": ball, "distractor": distractor[:, -1].copy(), "hand": final, "grasp_step": grasp_step}
        if ball_start is not None:
            arrays["ball_start"] = ball_start.copy()
        if trajectories:
            held = np.arange(self.n_steps)[None, :] >= np.where(grasped, grasp_step, self.n_steps)[:, None]
            arrays.update(path_q=q, path_hand=hand, path_ball=np.where(held[:, :, None], hand, start),
                          path_distractor=distractor)  # fmt: skip
        return Outcome(arrays)

    def _final_and_touching(self, q: np.ndarray, start: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
        """The final hand (N, 2) and where it touches the ball, (N, T) bool, with the exact kinematics evaluated
        only at the last step and at the steps a float32 estimate puts within ``size + SCREEN_MARGIN`` of the
        ball: the result is the exact kinematics' at every step (the estimate errs by < 2e-5, see
        ``_near_ball``), at a fraction of the cost."""
        near = _near_ball(q, self.link_lengths, start, size + SCREEN_MARGIN)
        near[:, -1] = True
        rows, steps = np.nonzero(near)  # row-major: each episode's last step is its last entry
        hand = hand_positions(q[rows, steps][:, None, :], self.link_lengths)  # (M, 1, 2)
        centre = start if start.ndim == 1 else start[rows]
        touching = np.zeros(near.shape, dtype=bool)
        touching[rows, steps] = _within(hand, centre, size)[:, 0]
        return hand[steps == q.shape[1] - 1, 0], touching

    def observe(self, outcome: Outcome) -> np.ndarray:
        """The agent's 64×64 RGB observations of the final states, (N, 64, 64, 3) uint8 (arm not drawn)."""
        from imgep.envs.render import render_observations

        return render_observations(
            outcome.ball,
            outcome.distractor,
            ball_radius=self.config.ball_render_radius,
            distractor_radius=self.config.distractor_render_radius,
        )

    def observation_dataset(self, n: int, seed: int) -> tuple[str, dict[str, np.ndarray]]:
        """("uniform", :func:`uniform_dataset` of ``seed``): ball and distractor uniform in [-1, 1]^4."""
        return "uniform", uniform_dataset(self, n, np.random.default_rng(seed))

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


SCREEN_MARGIN = 1e-3  # float32 kinematics err by < 2e-5 here (7 angles < 7π, links summing to 1): 50× that
SCREEN_FROM = 32  # episodes: below this the screen's own ufunc calls cost more than the exact steps it saves


def _within(hand: np.ndarray, start: np.ndarray, size: float) -> np.ndarray:
    """Whether (..., 2) hand positions are strictly closer than ``size`` to ``start`` (broadcast), (...) bool."""
    offset = hand - start
    offset *= offset
    return offset[..., 0] + offset[..., 1] < size * size


def _near_ball(q: np.ndarray, link_lengths: np.ndarray, start: np.ndarray, radius: float) -> np.ndarray:
    """(N, T) bool: a float32 estimate of the hand lies within ``radius`` of the ball's start.

    Only a screen: numpy's float32 kernels differ from CPU to CPU by an ulp or so (about 1e-5 in the hand
    here), and the answer never decides an outcome, which the exact kinematics at the screened steps do.
    """
    joints = q.transpose(1, 2, 0)  # (T, J, N)
    lengths = np.asarray(link_lengths, dtype=np.float32)[None, :, None]
    near = np.empty((q.shape[0], q.shape[1]), dtype=bool)
    for first in range(0, q.shape[0], BLOCK):
        block = joints[..., first : first + BLOCK]
        phi = np.empty(block.shape, dtype=np.float32)
        phi[:, 0] = block[:, 0]
        for j in range(1, block.shape[1]):
            np.add(phi[:, j - 1], block[:, j], out=phi[:, j], casting="same_kind")
        phi *= np.float32(np.pi)
        x = (np.cos(phi) * lengths).sum(axis=1)  # (T, B)
        y = (np.sin(phi) * lengths).sum(axis=1)
        centre = start.reshape(-1, 2)[first : first + BLOCK] if start.ndim > 1 else start
        x -= centre[..., 0].astype(np.float32)
        y -= centre[..., 1].astype(np.float32)
        near[first : first + BLOCK] = (x * x + y * y < np.float32(radius * radius)).T
    return near


def hand_positions(q: np.ndarray, link_lengths: np.ndarray) -> np.ndarray:
    """Forward kinematics: (N, T, J) joint commands -> (N, T, 2) hand positions.

    The angles and the hand are sums in joint order, one elementwise addition at a time, and the sines and cosines
    are ``imgep.portable``'s, so the bits are the same on every CPU. The work runs time-major (T, J, B) on blocks
    of episodes that stay in the cache; ``q`` from a controller's ``trajectories`` is already laid out so.
    """
    joints = q.transpose(1, 2, 0)  # (T, J, N)
    steps, n_joints, n = joints.shape
    hand = np.empty((n, steps, 2))
    for start in range(0, n, BLOCK):
        block = joints[..., start : start + BLOCK]
        if block.shape[-1] < 16:  # one call; on wide blocks the joint-by-joint additions are faster (same sums)
            phi = np.cumsum(block, axis=1)
        else:
            phi = np.empty(block.shape)
            phi[:, 0] = block[:, 0]
            for j in range(1, n_joints):
                np.add(phi[:, j - 1], block[:, j], out=phi[:, j])
        phi *= np.pi
        trig = np.empty((2, *block.shape))  # l·sin, l·cos
        sincos_into(phi.reshape(-1), trig.reshape(2, -1), _lengths(tuple(link_lengths), block.shape))
        total = trig[:, :, 0].copy()
        for j in range(1, n_joints):
            total += trig[:, :, j]
        hand[start : start + BLOCK] = total[::-1].transpose(2, 1, 0)  # x = Σ l·cos, y = Σ l·sin
    return hand


@lru_cache(maxsize=16)
def _lengths(link_lengths: tuple[float, ...], shape: tuple[int, int, int]) -> np.ndarray:
    """Each link's length at every element of a (T, J, B) block, flattened."""
    return np.broadcast_to(np.asarray(link_lengths)[None, :, None], shape).ravel()


def arm_points(q: np.ndarray, link_lengths: np.ndarray) -> np.ndarray:
    """Joint positions of one pose: (J,) joint commands -> (J + 1, 2), from the base at the origin to the hand."""
    q = np.asarray(q, dtype=np.float64)
    lengths = np.asarray(link_lengths, dtype=np.float64)
    if q.shape != lengths.shape or not np.isfinite(q).all():
        raise ValueError(f"q: expected {lengths.shape} finite joint commands, got shape {q.shape}")
    sin, cos = sincos(np.cumsum(q) * np.pi)
    steps = lengths[:, None] * np.stack([cos, sin], axis=1)
    return np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)], axis=0)


def uniform_dataset(env: Arm2Balls, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The paper's simulated "VAE" database: n observations with ball and distractor uniform in [-1, 1]^4, images
    (n, 64, 64, 3) uint8 and the positions (n, 2) each. Columns 0-1 of the draw are the distractor, 2-3 the ball
    (the engineered goal space's order)."""
    positions = rng.uniform(-1.0, 1.0, (n, 4))
    ball, distractor = positions[:, 2:].copy(), positions[:, :2].copy()
    images = env.observe(Outcome({"ball": ball, "distractor": distractor}))
    return {"images": images, "ball": ball, "distractor": distractor}
