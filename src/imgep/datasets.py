"""Image datasets for goal-space learning (written and read by ``imgep.formats.dataset``).

The paper's "VAE" database: ball and distractor positions uniform in [-1, 1]^4, rendered as the agent sees them.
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
