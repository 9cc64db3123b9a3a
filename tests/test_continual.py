"""RGE-Continual: a goal space retrained during exploration, its archive re-encoded, its replay and its record."""

import json

import numpy as np
import pytest

from imgep.algorithms import build_goal_space, get_algorithm
from imgep.continual import ContinualConfig, RetrainError, retrain_seed, verify
from imgep.envs import Arm2Balls
from imgep.explorer import Explorer
from imgep.vae import preset

TRAIN = preset("vae", epochs=1, threads=1, batch_size=64)
FAST = ContinualConfig(retrain_every=60, retrain_epochs=1, retrain_images=150)


def make(seed=0, episodes=330, bootstrap=150, continual=FAST, stored=None, **settings):
    env = Arm2Balls(controller="rbf")
    space = build_goal_space("rge-continual", env, train_config=TRAIN, continual=continual, stored=stored)
    config = get_algorithm("rge-continual").explore_config(episodes, bootstrap=bootstrap, **settings)
    return Explorer(env, space, config, seed)


@pytest.fixture(scope="module")
def whole():
    explorer = make()
    return explorer, explorer.run().arrays()


def test_retrains_every_k_episodes_at_block_boundaries_and_reencodes_the_archive(whole):
    explorer, arrays = whole
    space = explorer.goal_space
    episodes = [r["episode"] for r in space.retrainings]
    assert episodes == [210, 270]  # 150 + 60, + 60; the one due at 330 would be after the budget
    assert all(r["images"] == 150 and r["epochs"] == 1 for r in space.retrainings)
    assert sorted(space.models) == [150, 210, 270]
    # the archive lives in the final space: every encoding is the last model's code of its outcome (to the float
    # noise of encoding in other batches)
    final = space.models[270]
    images = explorer.env.observe(explorer.history.outcome(slice(0, 330)))
    np.testing.assert_allclose(arrays["encoding"], final.encode(images), rtol=0, atol=1e-5)
    np.testing.assert_array_equal(arrays["encoding"][:270], final.encode(images[:270]))  # re-encoded in one batch
    assert space.model is final


def test_each_retraining_warm_starts_from_the_model_before_it(whole):
    space = whole[0].goal_space
    assert space.models[210].training["warm_start"] == space.models[150].fingerprint
    assert space.models[270].training["warm_start"] == space.models[210].fingerprint
    assert space.models[210].fingerprint != space.models[150].fingerprint


def test_a_run_without_retraining_is_the_online_run_of_the_same_seed():
    """Before its first retraining a continual run is RGE-Online: same bootstrap model, same episodes."""
    continual = make(episodes=200, continual=ContinualConfig(retrain_every=1000)).run().arrays()
    env = Arm2Balls(controller="rbf")
    online = Explorer(env, build_goal_space("rge-online", env, train_config=TRAIN),
                      get_algorithm("rge-online").explore_config(200, bootstrap=150), 0).run().arrays()  # fmt: skip
    for name in online:
        np.testing.assert_array_equal(continual[name], online[name], err_msg=name)


@pytest.mark.parametrize("cut", [150, 209, 210, 212, 301])
def test_resuming_retrains_at_the_same_episodes_identically(whole, cut):
    _, arrays = whole
    resumed = make()
    resumed.replay({k: v[:cut] for k, v in arrays.items()})
    rest = resumed.run().arrays()
    for name in arrays:
        np.testing.assert_array_equal(rest[name], arrays[name], err_msg=name)


def test_resuming_with_the_stored_models_reuses_them_without_training(whole):
    explorer, arrays = whole
    resumed = make(stored=explorer.goal_space.models)
    resumed.replay({k: v[:300] for k, v in arrays.items()})
    assert [r["reused"] for r in resumed.goal_space.retrainings] == [True, True]
    assert resumed.goal_space.timings["retrain"] < explorer.goal_space.timings["retrain"]
    np.testing.assert_array_equal(resumed.run().arrays()["encoding"], arrays["encoding"])


def test_a_stored_model_of_other_images_is_refused(whole):
    explorer, arrays = whole
    models = explorer.goal_space.models
    resumed = make(seed=0, stored={210: models[270]})
    with pytest.raises(RetrainError, match="retraining at episode 210 was trained on other images"):
        resumed.replay({k: v[:300] for k, v in arrays.items()})


def test_retraining_seeds_depend_on_the_run_and_the_episode():
    assert retrain_seed(5, 210) == retrain_seed(5, 210)
    assert len({retrain_seed(5, 210), retrain_seed(5, 270), retrain_seed(6, 210)}) == 3


def test_settings_are_checked():
    with pytest.raises(ValueError, match="retrain_every"):
        ContinualConfig(retrain_every=0)
    with pytest.raises(ValueError, match="retrain_images"):
        ContinualConfig(retrain_images=0)


def test_verify_checks_every_model_on_held_out_renders(vae):
    checks = verify(Arm2Balls(), {400: vae})
    (check,) = checks
    assert check["episode"] == 400 and set(check["redrawn"]) == set(check["r2"]) == {"ball", "distractor"}
    assert check["r2"]["ball"] > 0.5  # the conftest model carries the ball
    assert len(check["fixed_codes"]) == 16 and len(check["fixed_codes"][0]) == vae.latents
    json.dumps(checks, allow_nan=False)


def test_run_folder_keeps_every_model_and_records_each_retraining(tmp_path):
    from imgep.formats.model import load_vae
    from imgep.runner import run_exploration

    config = get_algorithm("rge-continual").explore_config(280, bootstrap=150)
    record = run_exploration(algo="rge-continual", env="arm2balls", env_config={"controller": "rbf"},
                             explore_config=config, seed=0, out=tmp_path, train_config=TRAIN,
                             continual=FAST)  # fmt: skip
    files = sorted(p.name for p in (tmp_path / "goal-spaces").iterdir())
    assert files == ["episode-000150.npz", "episode-000210.npz", "episode-000270.npz"]
    assert record["model"]["path"] == "goal-spaces/episode-000270.npz"
    assert load_vae(tmp_path / record["model"]["path"]).fingerprint == record["model"]["fingerprint"]
    assert record["config"]["continual"] == {"retrain_every": 60, "retrain_epochs": 1, "retrain_images": 150}
    assert [r["episode"] for r in record["goal_space"]["retrainings"]] == [210, 270]
    assert [c["episode"] for c in record["goal_space_checks"]] == [150, 210, 270]
    assert "reencode" in record["timings"] and "retrain" in record["timings"]
