"""Goal spaces: engineered, and learned on a small VAE trained once for the session (a few seconds on 2 cores); and
check_goal_space, the protocol's promises, on them and on broken ones."""

import numpy as np
import pytest

from imgep.algorithms import build_goal_space
from imgep.contract import Field, Outcome
from imgep.envs import Arm2Balls
from imgep.errors import ImgepError, SettingError
from imgep.explorer import ExploreConfig, Explorer
from imgep.goalspaces import EngineeredGoalSpace, GoalSpaceError, LearnedGoalSpace, Module, check_goal_space
from imgep.metrics import coverage
from imgep.sampling import UniformBox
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


# ---------------------------------------------------------------------------------------------------------
# check_goal_space: the protocol's promises, on the package's goal spaces and on broken ones
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("random_start", [False, True])
@pytest.mark.parametrize("modular", [False, True])
def test_the_engineered_goal_spaces_keep_the_promises(modular, random_start):
    env = Arm2Balls(random_start=random_start)
    check_goal_space(EngineeredGoalSpace(env, modular=modular), env)


@pytest.mark.parametrize("sampler", ["normal", "kde"])
@pytest.mark.parametrize("modular", [False, True])
def test_the_learned_goal_spaces_keep_the_promises(vae, modular, sampler):
    space = LearnedGoalSpace(Arm2Balls(), vae, modular=modular, sampler=sampler)
    check_goal_space(space, Arm2Balls())
    assert space.modules[0].sampler.describe()["kind"] == sampler  # the check started it: a KDE was fitted


def test_the_online_goal_space_keeps_the_promises_once_fitted_on_the_episodes():
    space = build_goal_space("rge-online", Arm2Balls(), train_config=preset("vae", epochs=1, threads=1))
    check_goal_space(space, Arm2Balls(), n=24)
    assert space.fitted and space.trained_on == 24


class Float32Codes(EngineeredGoalSpace):
    def encode(self, outcome):
        return super().encode(outcome).astype(np.float32)


class NoisyCodes(EngineeredGoalSpace):
    def encode(self, outcome):
        return super().encode(outcome) + np.random.default_rng().normal(0.0, 1e-3, (len(outcome), self.dim))


class BatchDependentCodes(EngineeredGoalSpace):
    def encode(self, outcome):
        return super().encode(outcome) + 0.01 * len(outcome)


class NaNCodes(EngineeredGoalSpace):
    def encode(self, outcome):
        codes = super().encode(outcome)
        codes[0, 0] = np.nan
        return codes


class OverlappingModules(EngineeredGoalSpace):
    def __init__(self, env):
        super().__init__(env, modular=True)
        self.modules = (Module("a", (0, 1, 2), UniformBox(3)), Module("b", (2, 3), UniformBox(2)))


class MissingDimension(EngineeredGoalSpace):
    def __init__(self, env):
        super().__init__(env, modular=True)
        self.modules = self.modules[:1]


class NarrowSampler(EngineeredGoalSpace):
    def __init__(self, env):
        super().__init__(env, modular=True)
        self.modules = (self.modules[0], Module("ball", (2, 3), UniformBox(3)))


class Overshoot(UniformBox):
    def sample(self, rng):
        return rng.uniform(self.low, 2.0 * self.high, self.dim)


class GoalsOutOfBounds(EngineeredGoalSpace):
    def __init__(self, env):
        super().__init__(env)
        self.modules = (Module("all", (0, 1, 2, 3), Overshoot(4)),)


class ArrayInDescription(EngineeredGoalSpace):
    def describe(self):
        return {**super().describe(), "low": np.zeros(4)}


class WrongContextWidth(EngineeredGoalSpace):
    def context_dim(self):
        return super().context_dim() + 1


@pytest.mark.parametrize(
    ("space", "promise"),
    [
        (Float32Codes, r"encode gave \(32, 4\) float32, expected \(32, 4\) float64"),
        (NoisyCodes, "encode is not deterministic: the same outcomes encode differently"),
        (BatchDependentCodes, r"an outcome encodes differently alone and in a batch \(beyond 1e-05\)"),
        (NaNCodes, "encode gave non-finite values"),
        (OverlappingModules, r"the modules' dims \[\[0, 1, 2\], \[2, 3\]\] do not partition the 4 dimensions"),
        (MissingDimension, r"the modules' dims \[\[0, 1\]\] do not partition the 4 dimensions"),
        (NarrowSampler, "module 'ball' has 2 dims, its sampler draws 3"),
        (GoalsOutOfBounds, r"module 'all': goal \[.*\] is outside the declared bounds \[-1.0, 1.0\]"),
        (ArrayInDescription, r"describe\(\) is not JSON-able \(Object of type ndarray is not JSON serializable\)"),
        (WrongContextWidth, r"encode_context gave \(1, 2\) float64, expected \(1, 3\)"),
    ],
)
def test_a_broken_goal_space_is_caught_with_the_promise_it_breaks(space, promise):
    env = Arm2Balls(random_start=True)
    broken = space(env)
    with pytest.raises(GoalSpaceError, match=rf"^goal space '{broken.name}' \({space.__name__}\): {promise}"):
        check_goal_space(broken, env)
    assert issubclass(GoalSpaceError, ImgepError)


def test_a_learned_space_that_stays_unfitted_is_caught(vae):
    class NeverFitted(LearnedGoalSpace):
        def fit(self, outcome, *, seed, progress=None):
            pass

    space = NeverFitted(Arm2Balls(), None, train_config=preset("vae", epochs=1))
    with pytest.raises(GoalSpaceError, match=r"^goal space 'vae' \(NeverFitted\): fitted is still False after fit"):
        check_goal_space(space, Arm2Balls())
