"""Image datasets for goal-space learning (written and read by ``imgep.formats.dataset``).

- ``uniform``: the paper's simulated "VAE" database, ball and distractor positions uniform in [-1, 1]^4, rendered
  as the agent sees them.
- ``robot``: the robot's database (the authors' ``image_generator.py``): the context and outcome images of random
  episodes on the simulated arena, with the ball's tracked and true positions.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from imgep.envs import Arm2Balls, Outcome
from imgep.formats.dataset import save_dataset


def uniform_dataset(env: Arm2Balls, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """n observations with ball and distractor uniform in [-1, 1]^4: images (n, 64, 64, 3) uint8 and positions.
    Columns 0-1 of the draw are the distractor, 2-3 the ball (the engineered goal space's order)."""
    positions = rng.uniform(-1.0, 1.0, (n, 4))
    ball, distractor = positions[:, 2:].copy(), positions[:, :2].copy()
    images = env.observe(Outcome({"ball": ball, "distractor": distractor}))
    return {"images": images, "ball": ball, "distractor": distractor}


def write_uniform_dataset(path, env: Arm2Balls, n: int, seed: int) -> dict:
    """Render ``uniform_dataset`` from ``seed`` and save it; returns its metadata."""
    data = uniform_dataset(env, n, np.random.default_rng(seed))
    return save_dataset(
        path, data, {"kind": "uniform", "seed": seed, "env": env.name, "env_config": asdict(env.config)}
    )


def robot_dataset(env, n: int, seed: int) -> dict[str, np.ndarray]:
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


def write_robot_dataset(path, env, n: int, seed: int) -> dict:
    """Collect ``robot_dataset`` from ``seed`` and save it; returns its metadata."""
    data = robot_dataset(env, n, seed)
    return save_dataset(path, data, {"kind": "robot", "seed": seed, "env": env.name, "env_config": asdict(env.config)})
