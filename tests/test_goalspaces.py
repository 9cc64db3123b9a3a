"""Learned goal spaces on a small VAE trained once for the module (a few seconds on 2 cores)."""

import numpy as np
import pytest

from imgep.algorithms import build_goal_space
from imgep.envs import Arm2Balls, Field, Outcome
from imgep.errors import SettingError
from imgep.explorer import ExploreConfig, Explorer
from imgep.goalspaces import EngineeredGoalSpace, LearnedGoalSpace
from imgep.metrics import coverage
from imgep.vae import preset


def outcome_of(ball, distractor):
    n = len(ball)
    return Outcome({"ball": np.asarray(ball, float), "distractor": np.asarray(distractor, float),
                    "hand": np.zeros((n, 2)), "grasp_step": np.full(n, -1, np.int16)})  # fmt: skip


def test_engineered_encoding_is_distractor_then_ball():
    space = EngineeredGoalSpace(Arm2Balls(), modular=True)
    codes = space.encode(outcome_of([[0.1, 0.2]], [[0.3, 0.4]]))
    np.testing.assert_array_equal(codes, [[0.3, 0.4, 0.1, 0.2]])
    assert [m.dims for m in space.modules] == [(0, 1), (2, 3)]
    assert [m.name for m in space.modules] == ["distractor", "ball"]
    assert space.labels == ["distractor_x", "distractor_y", "ball_x", "ball_y"]
    flat = EngineeredGoalSpace(Arm2Balls())
    np.testing.assert_array_equal(flat.encode(outcome_of([[0.1, 0.2]], [[0.3, 0.4]])), [[0.3, 0.4, 0.1, 0.2]])
    assert [m.dims for m in flat.modules] == [(0, 1, 2, 3)] and flat.dim == 4


def test_learned_encoding_is_the_posterior_mean_of_the_observation(vae, data):
    env = Arm2Balls()
    space = LearnedGoalSpace(env, vae)
    out = outcome_of(data["ball"][:5], data["distractor"][:5])
    np.testing.assert_allclose(space.encode(out), vae.encode(data["images"][:5]), atol=1e-6)
    assert space.dim == 10 and len(space.modules) == 1 and space.modules[0].dims == tuple(range(10))


def test_prior_goals_are_clipped(vae):
    space = LearnedGoalSpace(Arm2Balls(), vae, bound=1.0)
    goals = np.array([space.modules[0].sampler.sample(np.random.default_rng(i)) for i in range(500)])
    assert goals.shape == (500, 10) and np.abs(goals).max() == 1.0
    assert 0.6 < goals.std() < 0.8  # a standard normal clipped at ±1


def test_modular_space_sorts_latents_by_kl_into_pairs(vae, data):
    space = LearnedGoalSpace(Arm2Balls(), vae, modular=True)
    kl = np.asarray(vae.training["kl_per_latent"])
    assert list(space.latent_order) == list(np.argsort(-kl, kind="stable"))
    assert [m.dims for m in space.modules] == [(0, 1), (2, 3), (4, 5), (6, 7), (8, 9)]
    out = outcome_of(data["ball"][:3], data["distractor"][:3])
    np.testing.assert_allclose(space.encode(out), vae.encode(data["images"][:3])[:, space.latent_order], atol=1e-6)


def test_kde_goal_sampler_follows_the_encodings(vae, data):
    space = LearnedGoalSpace(Arm2Balls(), vae, sampler="kde")
    codes = vae.encode(data["images"][:500])
    space.start(codes)
    goals = np.array([space.modules[0].sampler.sample(np.random.default_rng(i)) for i in range(400)])
    np.testing.assert_allclose(goals.mean(0), codes.mean(0), atol=0.3)
    assert space.describe()["modules"][0]["sampler"]["kind"] == "kde"


def test_algorithms_check_the_model_kind(vae):
    env = Arm2Balls()
    assert build_goal_space("rge-vae", env, model=vae).name == "vae"
    with pytest.raises(SettingError, match="rge-betavae needs a β-VAE") as info:
        build_goal_space("rge-betavae", env, model=vae)
    assert info.value.setting == "model"
    with pytest.raises(SettingError, match=r"^model None: rge-vae explores in a trained vae's .*give it one") as info:
        build_goal_space("rge-vae", env)
    assert info.value.setting == "model"
    assert not build_goal_space("rge-online", env).fitted


@pytest.mark.parametrize("seed", [0, 1])
def test_rge_vae_explores_better_than_rpe(vae, seed):
    def run(goal_space, bootstrap):
        explorer = Explorer(Arm2Balls(controller="rbf"), goal_space, ExploreConfig(episodes=2000, bootstrap=bootstrap),
                            seed)  # fmt: skip
        return coverage(explorer.run().arrays()["ball"])

    rpe = run(None, 2000)
    rge = run(LearnedGoalSpace(Arm2Balls(controller="rbf"), vae), 400)
    assert rge > 1.5 * rpe


def test_online_variant_trains_only_on_its_own_bootstrap(monkeypatch):
    import imgep.vae as vae_module

    seen = {}
    real = vae_module.train_vae

    def spy(images, config, *, seed, progress=None):
        seen["images"] = images.copy()
        return real(images, config, seed=seed, progress=progress)

    monkeypatch.setattr(vae_module, "train_vae", spy)
    env = Arm2Balls()
    space = build_goal_space("rge-online", env, train_config=preset("vae", epochs=1))
    explorer = Explorer(env, space, ExploreConfig(episodes=260, bootstrap=200), seed=4)
    h = explorer.run().arrays()
    expected = env.observe(outcome_of(h["ball"][:200], h["distractor"][:200]))
    np.testing.assert_array_equal(seen["images"], expected)
    assert space.trained_on == 200 and space.describe()["trained_on_bootstrap"] == 200
    assert not np.isnan(h["encoding"]).any()  # bootstrap episodes encoded once the model exists
    np.testing.assert_allclose(h["encoding"][:200], space.model.encode(expected), atol=1e-6)


class CameraContextArm(Arm2Balls):
    """Arm-2-Balls whose context is an image, as the robot's is (only its declared fields matter here)."""

    def __init__(self) -> None:
        super().__init__()
        self.context_fields = (Field("context_image", (64, 64, 3), "uint8"),)


def test_context_encodings_engineered_fields_and_learned_images(vae, data):
    efr = EngineeredGoalSpace(Arm2Balls(random_start=True))
    starts = np.array([[0.1, -0.2], [0.5, 0.3]])
    assert efr.context_dim() == 2
    np.testing.assert_array_equal(efr.encode_context(Outcome({"ball_start": starts})), starts)
    assert EngineeredGoalSpace(Arm2Balls()).context_dim() == 0
    images = data["images"][:3]
    for modular in (False, True):
        space = LearnedGoalSpace(CameraContextArm(), vae, modular=modular)
        codes = space.encode_context(Outcome({"context_image": images}))
        np.testing.assert_array_equal(
            codes, space.encode(Outcome({"ball": data["ball"][:3], "distractor": data["distractor"][:3]}))
        )
        assert space.context_dim() == 10
    with pytest.raises(SettingError, match="the context of arm2balls has none"):
        LearnedGoalSpace(Arm2Balls(random_start=True), vae).context_dim()
