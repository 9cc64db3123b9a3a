"""A contract check every registered environment must pass: shapes, dtypes, bounds, seeded determinism."""

from __future__ import annotations

import numpy as np


def check_env(env, *, n: int = 64, seed: int = 0) -> None:
    """Raise AssertionError describing the first broken promise of ``env``'s rollout contract."""
    rng = np.random.default_rng(seed)
    params = rng.uniform(-1.0, 1.0, (n, env.n_params))
    a = env.rollout(params, np.random.default_rng(seed), trajectories=True)
    b = env.rollout(params, np.random.default_rng(seed))
    for name in ("ball", "distractor", "hand"):
        value = getattr(a, name)
        assert value.shape == (n, 2) and value.dtype == np.float64, f"{name}: {value.shape} {value.dtype}"
        assert np.isfinite(value).all(), f"{name} has non-finite values"
        assert np.array_equal(value, getattr(b, name)), f"{name} differs between two rollouts with one seed"
    assert a.grasp_step.shape == (n,), f"grasp_step: {a.grasp_step.shape}"
    assert (np.linalg.norm(a.hand, axis=1) <= sum(env.config.link_lengths) + 1e-9).all(), "hand beyond reach"
    bound = env.config.distractor_bound
    assert (np.abs(a.distractor) <= bound).all(), "distractor outside its bounds"
    traj = a.trajectories
    assert traj is not None and traj["hand"].shape == (n, env.n_steps, 2), "trajectories missing or misshapen"
    assert np.array_equal(traj["ball"][:, -1], a.ball), "ball trajectory does not end at the final ball"
    assert np.array_equal(traj["distractor"][:, -1], a.distractor), "distractor trajectory disagrees"
    assert (np.abs(traj["q"]) <= 1.0).all(), "joint commands outside [-1, 1]"
    c = env.rollout(params, np.random.default_rng(seed + 1))
    assert not np.array_equal(c.distractor, a.distractor), "distractor ignores the rng"
