"""Shared fixtures: small seeded generators and environments."""

import numpy as np
import pytest

from imgep.envs import Arm2Balls


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(params=["dmp", "rbf"])
def env(request) -> Arm2Balls:
    """Each controller's environment, seeded with 0 (rollouts draw the distractor walks from its own stream)."""
    return Arm2Balls(controller=request.param).seed(0)


@pytest.fixture(scope="session")
def uniform_data() -> dict[str, np.ndarray]:
    """2048 observations with ball and distractor uniform in [-1, 1]^4, and their positions."""
    from imgep.envs.arm2balls import uniform_dataset

    return uniform_dataset(Arm2Balls(), 2048, np.random.default_rng(0))


@pytest.fixture(scope="session")
def small_vae(uniform_data):
    """A VAE trained briefly on ``uniform_data`` (about 10 s on 2 cores): crude, but its latents carry the ball.

    Large batches from the mean-colour output bias draw the ball within 200 steps; the recipe needs thousands (and
    its KL warm-up would still be at 7 % of its weight here, so this model has none).
    """
    from imgep.vae import preset, train_vae

    config = preset("vae", epochs=12, batch_size=128, output_bias_init=True, init="pytorch", anneal_steps=1)
    return train_vae(uniform_data["images"], config, seed=0)


@pytest.fixture
def data(uniform_data):
    return uniform_data


@pytest.fixture
def vae(small_vae):
    return small_vae


@pytest.fixture
def interrupt(monkeypatch):
    """``interrupt(call, after)``: ``call()`` until Arm2Balls' rollouts have made ``after`` episodes, then a Ctrl-C."""

    def interrupted(call, after: int) -> None:
        rollout, made = Arm2Balls.rollout, [0]

        def counting(self, params, **kwargs):
            made[0] += len(params)
            if made[0] > after:
                raise KeyboardInterrupt
            return rollout(self, params, **kwargs)

        with monkeypatch.context() as patch:
            patch.setattr(Arm2Balls, "rollout", counting)
            with pytest.raises(KeyboardInterrupt):
                call()

    return interrupted
