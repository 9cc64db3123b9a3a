"""The algorithms' facts: goal spaces built by the registry of families, and the model each one needs."""

import numpy as np
import pytest
import torch

import imgep.algorithms as algorithms
from imgep.algorithms import (
    ALGORITHMS,
    GOAL_SPACES,
    MODEL_KINDS,
    Algorithm,
    ModelFlagError,
    build_goal_space,
    check_model_flag,
)
from imgep.envs import Arm2Balls
from imgep.errors import ImgepError, SettingError
from imgep.goalspaces import EngineeredGoalSpace, LearnedGoalSpace
from imgep.vae import PRESETS, TrainedVAE, VAEConfig, build_network, preset


def model_of(kind: str, config: VAEConfig = VAEConfig()) -> TrainedVAE:  # noqa: B008 (frozen)
    """An untrained network with the metadata a goal space reads; its recorded ``kind`` whatever its config."""
    network = build_network(config.network(), torch.Generator().manual_seed(0))
    return TrainedVAE(network, config, {"kl_per_latent": np.linspace(1.0, 0.1, config.latents).tolist()}, kind=kind)


class Blind(Arm2Balls):
    """Arm-2-Balls without observations (as an environment that reports only states)."""

    observation_shape = None


# ---------------------------------------------------------------------------------------------------------
# the registry of goal-space families
# ---------------------------------------------------------------------------------------------------------
def test_every_goal_space_an_algorithm_names_is_a_registered_family():
    families = {a.goal_space for a in ALGORITHMS.values()}
    assert families == {None, *GOAL_SPACES} == {None, "efr", "vae", "online", "continual"}


def test_a_new_family_is_one_entry_and_build_goal_space_hands_it_every_setting(monkeypatch):
    calls = []

    def toy(algo, env, pieces):
        calls.append((algo.name, env.name, pieces))
        return EngineeredGoalSpace(env, modular=algo.modular)

    monkeypatch.setitem(GOAL_SPACES, "toy", toy)
    monkeypatch.setitem(ALGORITHMS, "rge-toy", Algorithm("rge-toy", "RGE-Toy", "a toy family", "toy", modular=True))
    space = build_goal_space("rge-toy", Arm2Balls(), model="m", train_config="c", sampler="kde", bound=1.5,
                             rare="r", continual="k", stored={1: "s"})  # fmt: skip
    assert calls == [("rge-toy", "arm2balls", algorithms.Pieces("m", "c", "kde", 1.5, "r", "k", {1: "s"}))]
    assert isinstance(space, EngineeredGoalSpace) and space.name == "efr-modular"
    assert build_goal_space("rpe", Arm2Balls()) is None and len(calls) == 1  # RPE has no goal space


def test_each_family_builds_its_goal_space():
    env = Arm2Balls()
    flat, modular = build_goal_space("rge-efr", env), build_goal_space("mge-efr", env)
    assert (flat.name, len(flat.modules), modular.name, len(modular.modules)) == ("efr-flat", 1, "efr-modular", 2)
    space = build_goal_space("mge-betavae", env, model=model_of("betavae"), sampler="kde", bound=2.0)
    assert isinstance(space, LearnedGoalSpace) and space.name == "betavae" and len(space.modules) == 5
    assert (space.sampler_kind, space.bound, space.modular) == ("kde", 2.0, True)
    online = build_goal_space("rge-online", env)
    assert not online.fitted and online.name == "vae-online"
    assert online.train_config == preset("vae", epochs=algorithms.ONLINE_EPOCHS, init="pytorch", anneal_steps=1)
    given = preset("vae", epochs=1)
    assert build_goal_space("rge-online", env, train_config=given).train_config is given


def test_the_beyond_families_get_their_settings_and_the_rare_algorithms_their_sampler():
    from imgep.continual import ContinualConfig, ContinualGoalSpace
    from imgep.sampling import RareConfig

    env = Arm2Balls()
    continual = build_goal_space("rge-continual", env, continual=ContinualConfig(retrain_every=7))
    assert isinstance(continual, ContinualGoalSpace) and continual.continual.retrain_every == 7
    assert continual.train_config == build_goal_space("rge-online", env).train_config  # RGE-Online's training
    rare = build_goal_space("rge-efr-rare", env, rare=RareConfig(rare_exponent=-0.5))
    assert (rare.sampler_kind, rare.rare.rare_exponent) == ("rare", -0.5)
    assert build_goal_space("rge-vae-rare", env, model=model_of("vae")).sampler_kind == "rare"
    assert algorithms.goal_sampler_of("rge-vae", None) == "normal"
    assert algorithms.goal_sampler_of("rge-vae", "rare") == "rare"
    with pytest.raises(SettingError, match="rge-online-rare samples rare goals"):
        algorithms.goal_sampler_of("rge-online-rare", "kde")
    with pytest.raises(SettingError, match="engineered goal space samples normal"):
        build_goal_space("rge-efr", env, sampler="kde")


def test_the_recorded_kind_decides_not_beta():
    env = Arm2Balls()
    plain_with_beta = model_of("vae", VAEConfig(beta=4.0, capacity_max=13.0))
    assert build_goal_space("rge-vae", env, model=plain_with_beta).model is plain_with_beta
    assert build_goal_space("rge-vae@authors", env, model=plain_with_beta).name == "vae"
    beta_of_beta_one = model_of("betavae")
    assert build_goal_space("rge-betavae", env, model=beta_of_beta_one).name == "betavae"
    with pytest.raises(SettingError, match=r"rge-betavae needs a β-VAE \(kind 'betavae'\); this model's kind is "
                       r"'vae' \(beta 4.0\)") as info:  # fmt: skip
        build_goal_space("rge-betavae", env, model=plain_with_beta)
    assert info.value.setting == "model" and info.value.value == plain_with_beta.fingerprint[:12]
    with pytest.raises(SettingError, match=r"rge-vae@authors needs a plain VAE \(kind 'vae'\)"):
        build_goal_space("rge-vae@authors", env, model=beta_of_beta_one)


def test_a_missing_model_or_observations_name_their_setting():
    with pytest.raises(SettingError, match=r"^model None: rge-betavae explores in a trained betavae's latent space: "
                       "give it one$") as info:  # fmt: skip
        build_goal_space("rge-betavae", Arm2Balls())
    assert info.value.setting == "model"
    for name in ("rge-vae", "rge-online"):
        with pytest.raises(SettingError, match=f"^algo '{name}': environment arm2balls has no observations") as info:
            build_goal_space(name, Blind(), model=model_of("vae"))
        assert info.value.setting == "algo"
    assert build_goal_space("mge-efr", Blind()).dim == 4  # the engineered space needs none


def test_the_goal_space_registry_is_read_when_building(monkeypatch):
    monkeypatch.setitem(algorithms.GOAL_SPACES, "efr", lambda algo, env, pieces: ("built", algo.name))
    assert build_goal_space("mge-efr", Arm2Balls()) == ("built", "mge-efr")


def test_the_model_kinds_are_those_the_algorithms_name_and_the_presets_train():
    named = {a.model for a in ALGORITHMS.values() if a.model is not None}
    assert set(MODEL_KINDS) == named == set(PRESETS) == {"vae", "betavae"}
    for kind in MODEL_KINDS:
        assert model_of(kind).kind == kind
    with pytest.raises(ValueError, match=r"model kind must be one of \['vae', 'betavae'\], got 'gan'"):
        model_of("gan")


# ---------------------------------------------------------------------------------------------------------
# the model flag
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("algo", "given", "flag", "message"),
    [
        ("rge-vae", None, "--algo", "--algo rge-vae: needs a trained model, --vae FILE"),
        ("mge-betavae", None, "--algo", "--algo mge-betavae: needs a trained model, --vae FILE"),
        ("rge-vae@authors", None, "--algo", "--algo rge-vae@authors: needs a trained model, --vae FILE"),
        ("rge-efr", "model.npz", "--vae", "--vae {path}: --algo rge-efr does not use a trained model"),
        ("rpe", "model.npz", "--vae", "--vae {path}: --algo rpe does not use a trained model"),
        ("rge-online", "absent.npz", "--vae", "--vae {path}: --algo rge-online does not use a trained model"),
        ("rge-vae", "absent.npz", "--vae", "--vae {path}: no such model file"),
    ],
)
def test_check_model_flag_refuses_with_the_command_line_message(tmp_path, algo, given, flag, message):
    (tmp_path / "model.npz").write_bytes(b"")
    path = None if given is None else tmp_path / given
    with pytest.raises(ModelFlagError) as info:
        check_model_flag(algo, path)
    assert str(info.value) == message.format(path=path)
    assert isinstance(info.value, ImgepError) and info.value.flag == flag


def test_check_model_flag_accepts_what_fits(tmp_path):
    model = tmp_path / "model.npz"
    model.write_bytes(b"")  # the flag check looks only for the file; loading it is the model format's job
    for algo in ("rge-vae", "rge-betavae", "mge-betavae", "rge-vae@authors"):
        assert check_model_flag(algo, model) is None
        assert check_model_flag(algo, str(model)) is None
    for algo in ("rpe", "rge-efr", "mge-efr", "rge-online"):
        assert check_model_flag(algo, None) is None
    with pytest.raises(ModelFlagError, match=f"^--vae {tmp_path}: no such model file$"):
        check_model_flag("rge-vae", tmp_path)  # a folder is not a model file
    with pytest.raises(ImgepError, match="unknown algorithm 'vae'"):
        check_model_flag("vae", model)


def test_the_algorithms_that_need_a_model_are_those_that_declare_one():
    needing = {a.name for a in ALGORITHMS.values() if a.model is not None}
    assert needing == {"rge-vae", "rge-betavae", "mge-betavae", "rge-vae-rare"}
    assert all(ALGORITHMS[name].goal_space == "vae" for name in needing)
