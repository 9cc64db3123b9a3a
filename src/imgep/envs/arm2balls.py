"""Arm-2-Balls: a 7-joint planar arm, a graspable ball and a random-walking distractor (spec section 1).

Kinematic control: at every step the arm pose is set to the commanded joints q_t ∈ [-1, 1]^7, the absolute link
angles are φ_i = π·Σ_{j≤i} q_j and the hand is Σ_i l_i (cos φ_i, sin φ_i). Once the hand comes closer than
``object_size`` to the ball, the ball sticks to the hand for the rest of the episode. The distractor follows a
clipped Gaussian random walk that no action influences. Every episode starts from the same context.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np

from imgep.primitives import Controller, make_controller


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

    def __post_init__(self) -> None:
        checks = {
            "object_size": self.object_size > 0,
            "distractor_noise": self.distractor_noise >= 0,
            "distractor_bound": self.distractor_bound > 0,
            "n_steps": self.n_steps > 0,
            "link_lengths": len(self.link_lengths) > 0 and min(self.link_lengths) > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"invalid Arm-2-Balls {name}: {getattr(self, name)!r}")


@dataclass
class Outcome:
    """Result of a batch of N episodes. Final states are (N, 2) float64; trajectories are present on request."""

    ball: np.ndarray
    distractor: np.ndarray
    hand: np.ndarray
    grasp_step: np.ndarray  # (N,) first step at which the ball was grasped, -1 if never
    trajectories: dict[str, np.ndarray] | None = field(default=None)

    def __len__(self) -> int:
        return len(self.ball)


class Arm2Balls:
    """The simulated environment; ``rollout`` runs a whole (N, P) batch of parameter vectors."""

    name = "arm2balls"
    # The arm and the ball are a deterministic function of the parameters; only the distractor is random.
    # Re-running archived parameters may therefore reuse their arm/ball outcome with a fresh distractor walk.
    deterministic_arm = True

    def __init__(self, config: Arm2BallsConfig | None = None, **overrides: object) -> None:
        base = config or Arm2BallsConfig()
        self.config = Arm2BallsConfig(**{**asdict(base), **overrides}) if overrides else base
        cfg = self.config
        self.controller: Controller = make_controller(
            cfg.controller, n_joints=len(cfg.link_lengths), n_steps=cfg.n_steps
        )
        self.link_lengths = np.asarray(cfg.link_lengths, dtype=np.float64)
        self.ball_start = np.asarray(cfg.ball_start, dtype=np.float64)
        self.distractor_start = np.asarray(cfg.distractor_start, dtype=np.float64)

    @property
    def n_params(self) -> int:
        return self.controller.n_params

    @property
    def n_steps(self) -> int:
        return self.config.n_steps

    def distractor_paths(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Distractor positions after each of the T steps of n episodes, shape (n, T, 2)."""
        cfg = self.config
        steps = rng.standard_normal((cfg.n_steps, n, 2))
        steps *= cfg.distractor_noise
        paths = np.empty((cfg.n_steps, n, 2))
        d = np.broadcast_to(self.distractor_start, (n, 2)).copy()
        lo, hi = -cfg.distractor_bound, cfg.distractor_bound
        for t in range(cfg.n_steps):
            d += steps[t]
            np.clip(d, lo, hi, out=d)
            paths[t] = d
        return paths.transpose(1, 0, 2)

    def rollout(
        self,
        params: np.ndarray,
        rng: np.random.Generator | None = None,
        *,
        distractor: np.ndarray | None = None,
        trajectories: bool = False,
    ) -> Outcome:
        """Roll out (N, P) parameters through the controller; see ``simulate``."""
        return self.simulate(
            self.controller.trajectories(params), rng, distractor=distractor, trajectories=trajectories
        )

    def simulate(
        self,
        q: np.ndarray,
        rng: np.random.Generator | None = None,
        *,
        distractor: np.ndarray | None = None,
        trajectories: bool = False,
    ) -> Outcome:
        """Run (N, T, J) joint commands. The distractor walk is drawn from ``rng`` unless given as (N, T, 2)."""
        n = q.shape[0]
        if q.shape[1:] != (self.n_steps, len(self.link_lengths)):
            raise ValueError(
                f"joint commands must have shape (N, {self.n_steps}, {len(self.link_lengths)}), got {q.shape}"
            )
        if distractor is None:
            if rng is None:
                raise ValueError("a rollout needs an rng or precomputed distractor paths")
            distractor = self.distractor_paths(n, rng)
        elif distractor.shape != (n, self.n_steps, 2):
            raise ValueError(f"distractor paths must have shape {(n, self.n_steps, 2)}, got {distractor.shape}")
        hand = hand_positions(q, self.link_lengths)  # (N, T, 2)
        offset = hand - self.ball_start
        touching = np.einsum("ntk,ntk->nt", offset, offset) < self.config.object_size**2
        grasped = touching.any(axis=1)
        grasp_step = np.where(grasped, touching.argmax(axis=1), -1)
        ball = np.where(grasped[:, None], hand[:, -1], self.ball_start)
        out = Outcome(ball=ball, distractor=distractor[:, -1].copy(), hand=hand[:, -1].copy(), grasp_step=grasp_step)
        if trajectories:
            held = np.arange(self.n_steps)[None, :] >= np.where(grasped, grasp_step, self.n_steps)[:, None]
            ball_path = np.where(held[:, :, None], hand, self.ball_start)
            out.trajectories = {"q": q, "hand": hand, "ball": ball_path, "distractor": distractor}
        return out

    def observe(self, outcome: Outcome) -> np.ndarray:
        """The agent's 64×64 RGB observations of the final states, (N, 64, 64, 3) uint8 (arm not drawn)."""
        from imgep.envs.render import render_observations

        return render_observations(
            outcome.ball,
            outcome.distractor,
            ball_radius=self.config.ball_render_radius,
            distractor_radius=self.config.distractor_render_radius,
        )


def repeat_outcome(previous: Outcome, distractor: np.ndarray) -> Outcome:
    """The outcome of re-running the parameters that produced ``previous`` (k episodes) with new distractor
    paths (k, T, 2): identical arm and ball, since they depend on the parameters alone."""
    return Outcome(
        ball=previous.ball.copy(),
        distractor=distractor[:, -1].copy(),
        hand=previous.hand.copy(),
        grasp_step=previous.grasp_step.copy(),
    )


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


@lru_cache(maxsize=8)
def _cumulative_angles(n_joints: int) -> np.ndarray:
    """(J, J) matrix M with (q @ M)_i = π·Σ_{j≤i} q_j."""
    return np.pi * np.triu(np.ones((n_joints, n_joints)))
