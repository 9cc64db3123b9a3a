"""Shared fixtures: small seeded generators and environments."""

import numpy as np
import pytest

from imgep.envs import Arm2Balls


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(params=["dmp", "rbf"])
def env(request) -> Arm2Balls:
    return Arm2Balls(controller=request.param)
