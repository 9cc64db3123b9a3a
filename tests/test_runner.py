"""One run into its folder: its checkpoints, and a resume that writes the history of an uninterrupted run."""

import json

import pytest

from imgep.algorithms import get_algorithm
from imgep.continual import ContinualConfig
from imgep.explorer import ResumeError
from imgep.formats.run import CHECKPOINT_RECORD, RunFormatError, checkpoint_name, load_run
from imgep.goalspaces import StoredModelError
from imgep.runner import run_exploration
from imgep.vae import preset

TRAIN = preset("vae", epochs=1, threads=1, batch_size=64)
FAST = ContinualConfig(retrain_every=60, retrain_epochs=1, retrain_images=150)
EPISODES = {"rge-efr": 400, "rge-online": 300, "rge-continual": 330}


def run(algo, out, seed=0, resume=False, checkpoint_every=50, **settings):
    """A small run of ``algo`` into ``out``; ``settings`` are the explorer's."""
    config = get_algorithm(algo).explore_config(EPISODES[algo], bootstrap=150, **settings)
    return run_exploration(algo=algo, env="arm2balls", env_config={"controller": "rbf"}, explore_config=config,
                           seed=seed, out=out, train_config=None if algo == "rge-efr" else TRAIN,
                           continual=FAST if algo == "rge-continual" else None, resume=resume,
                           checkpoint_every=checkpoint_every)  # fmt: skip


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """Each algorithm's uninterrupted run, without checkpoints: its record."""
    root = tmp_path_factory.mktemp("whole")
    return {algo: run(algo, root / algo, checkpoint_every=0) for algo in EPISODES}


@pytest.mark.parametrize("algo", list(EPISODES))
def test_a_resumed_run_writes_the_history_of_the_uninterrupted_one(whole, tmp_path, interrupt, algo):
    interrupt(lambda: run(algo, tmp_path), after=250)
    kept = json.loads((tmp_path / CHECKPOINT_RECORD).read_text())
    assert kept["status"] == "partial" and 150 <= kept["episodes_done"] < EPISODES[algo] and kept["seed"] == 0
    assert sorted(p.name for p in tmp_path.glob("checkpoint-*.npz")) == [checkpoint_name(kept["episodes_done"])]
    record = run(algo, tmp_path, resume=True)
    assert record["history_sha256"] == whole[algo]["history_sha256"]
    assert record["resumed_at"] == [kept["episodes_done"]] and "resumed_at" not in whole[algo]
    assert (record["model"] or {}).get("fingerprint") == (whole[algo]["model"] or {}).get("fingerprint")
    load_run(tmp_path)
    assert not (tmp_path / CHECKPOINT_RECORD).exists() and not list(tmp_path.glob("checkpoint-*.npz"))


def test_a_resume_uses_the_models_the_run_kept_instead_of_training_them(whole, tmp_path, interrupt, monkeypatch):
    interrupt(lambda: run("rge-continual", tmp_path, checkpoint_every=20), after=290)
    assert json.loads((tmp_path / CHECKPOINT_RECORD).read_text())["episodes_done"] >= 270  # after both retrainings
    monkeypatch.setattr("imgep.vae.train_vae", lambda *a, **k: pytest.fail("a kept model was trained again"))
    record = run("rge-continual", tmp_path, resume=True)
    assert [r["reused"] for r in record["goal_space"]["retrainings"]] == [True, True]
    assert record["history_sha256"] == whole["rge-continual"]["history_sha256"]


def test_an_interrupted_run_resumed_twice_records_both(whole, tmp_path, interrupt):
    interrupt(lambda: run("rge-efr", tmp_path), after=200)
    interrupt(lambda: run("rge-efr", tmp_path, resume=True), after=150)  # counts the rollouts after the first stop
    record = run("rge-efr", tmp_path, resume=True)
    assert len(record["resumed_at"]) == 2 and record["resumed_at"][0] < record["resumed_at"][1]
    assert record["history_sha256"] == whole["rge-efr"]["history_sha256"]


@pytest.mark.parametrize(("change", "named"), [({"seed": 1}, "seed"), ({"noise": 0.1}, "config.noise")])
def test_a_checkpoint_of_another_run_is_refused_naming_what_differs(tmp_path, interrupt, change, named):
    interrupt(lambda: run("rge-efr", tmp_path), after=250)
    before = (tmp_path / CHECKPOINT_RECORD).read_bytes()
    with pytest.raises(ResumeError, match=f"started with another {named} than this command's"):
        run("rge-efr", tmp_path, resume=True, **change)
    assert (tmp_path / CHECKPOINT_RECORD).read_bytes() == before  # nothing recorded is lost


def test_a_damaged_checkpoint_is_a_clear_error(tmp_path, interrupt):
    interrupt(lambda: run("rge-efr", tmp_path), after=250)
    (history,) = tmp_path.glob("checkpoint-*.npz")
    history.write_bytes(history.read_bytes()[:-100])
    with pytest.raises(RunFormatError, match=history.name):
        run("rge-efr", tmp_path, resume=True)


def test_a_kept_bootstrap_model_of_another_run_is_refused(whole, tmp_path, interrupt):
    interrupt(lambda: run("rge-online", tmp_path), after=250)
    other = tmp_path / "other"
    run("rge-online", other, seed=1, checkpoint_every=0)
    (tmp_path / "vae.npz").write_bytes((other / "vae.npz").read_bytes())
    with pytest.raises(StoredModelError, match="bootstrap .150 episodes. was trained on other images"):
        run("rge-online", tmp_path, resume=True)
