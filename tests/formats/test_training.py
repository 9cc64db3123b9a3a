"""A training's kept state: resumed, it gives the uninterrupted model bit for bit; another training's is refused."""

import dataclasses

import numpy as np
import pytest

from imgep.formats.training import TrainingCheckpointError, TrainingCheckpoints, checkpoint_folder
from imgep.vae import VAEConfig, train_vae, train_vae_selected

# a β-VAE schedule whose warm-up and capacity ramp span the interruption: the step count must resume too
CONFIG = VAEConfig(latents=4, epochs=3, batch_size=32, threads=1, beta=4.0, capacity_max=5.0, capacity_steps=5,
                   anneal_steps=4)  # fmt: skip


@pytest.fixture(scope="module")
def images():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (64, 64, 64, 3), dtype=np.uint8), rng.integers(0, 256, (16, 64, 64, 3), np.uint8)


class Stop(Exception):
    pass


def stop_after(epochs: int):
    seen = []

    def progress(stats: dict) -> None:
        seen.append(stats["epoch"])
        if len(seen) == epochs:
            raise Stop

    return progress, seen


def without_seconds(history: list[dict]) -> list[dict]:
    return [{k: v for k, v in epoch.items() if k not in ("seconds", "wall_seconds")} for epoch in history]


def test_an_interrupted_training_resumed_gives_the_uninterrupted_model(tmp_path, images):
    train, held_out = images
    whole = train_vae(train, CONFIG, seed=3, validation=held_out)
    progress, _ = stop_after(2)
    with pytest.raises(Stop):
        train_vae(train, CONFIG, seed=3, validation=held_out, progress=progress,
                  checkpoints=TrainingCheckpoints(tmp_path, 1, resume=False))  # fmt: skip
    assert [p.name for p in tmp_path.iterdir()] == ["seed-3.npz"]
    progress, seen = stop_after(99)
    resumed = train_vae(train, CONFIG, seed=3, validation=held_out, progress=progress,
                        checkpoints=TrainingCheckpoints(tmp_path, 1, resume=True))  # fmt: skip
    assert resumed.fingerprint == whole.fingerprint
    assert without_seconds(resumed.training["history"]) == without_seconds(whole.training["history"])
    assert resumed.training["resumed_at"] == [2] and "resumed_at" not in whole.training
    assert seen == [1, 2, 3]  # the progress callback sees the restored epochs, then the new one


def test_a_kept_state_goes_on_longer_and_is_refused_for_fewer_epochs(tmp_path, images):
    train, _ = images
    short = dataclasses.replace(CONFIG, epochs=2)
    train_vae(train, short, seed=1, checkpoints=TrainingCheckpoints(tmp_path, 2, resume=False))
    longer = train_vae(train, CONFIG, seed=1, checkpoints=TrainingCheckpoints(tmp_path, 0, resume=True))
    assert longer.fingerprint == train_vae(train, CONFIG, seed=1).fingerprint
    with pytest.raises(TrainingCheckpointError, match="trained 2 epochs already, more than the 1 asked"):
        train_vae(train, dataclasses.replace(CONFIG, epochs=1), seed=1,
                  checkpoints=TrainingCheckpoints(tmp_path, 1, resume=True))  # fmt: skip


@pytest.mark.parametrize("stop", [3, 5])  # before the selection (seed 1 after one epoch); after it (the last epoch)
def test_candidates_resume_to_the_same_choice_and_model(tmp_path, images, stop):
    train, held_out = images
    whole = train_vae_selected(train, CONFIG, seeds=[0, 1], validation=held_out, select_epoch=2)
    progress, seen = stop_after(stop)
    with pytest.raises(Stop):
        train_vae_selected(train, CONFIG, seeds=[0, 1], validation=held_out, select_epoch=2, progress=progress,
                           checkpoints=TrainingCheckpoints(tmp_path, 1, resume=False))  # fmt: skip
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed-0.npz", "seed-1.npz"]
    progress, seen = stop_after(99)
    resumed = train_vae_selected(train, CONFIG, seeds=[0, 1], validation=held_out, select_epoch=2, progress=progress,
                                 checkpoints=TrainingCheckpoints(tmp_path, 1, resume=True))  # fmt: skip
    assert resumed.fingerprint == whole.fingerprint
    assert resumed.training["selection"] == whole.training["selection"]
    assert sorted(seen) == [1, 1, 2, 2, 3]  # each epoch once, the restored ones included
    assert resumed.training["resumed_at"] == [{3: 1, 5: 3}[stop]]


def test_only_due_epochs_are_kept(tmp_path, images):
    train, _ = images
    saved = []

    class Recording(TrainingCheckpoints):
        def save(self, training, *, force=False):
            before = self.path(training.seed).exists() and self.path(training.seed).stat().st_mtime_ns
            super().save(training, force=force)
            if self.path(training.seed).exists() and self.path(training.seed).stat().st_mtime_ns != before:
                saved.append(training.epoch)

    train_vae(train, CONFIG, seed=0, checkpoints=Recording(tmp_path / "every2", 2, resume=False))
    assert saved == [2]
    saved.clear()
    train_vae_selected(train, CONFIG, seeds=[0], validation=images[1], select_epoch=1,
                       checkpoints=Recording(tmp_path / "select", 2, resume=False))  # fmt: skip
    assert saved == [1, 2]  # the selection's epoch, then every second one
    saved.clear()
    train_vae_selected(train, CONFIG, seeds=[0], validation=images[1], select_epoch=1,
                       checkpoints=Recording(tmp_path / "never", 0, resume=False))  # fmt: skip
    assert saved == [] and not (tmp_path / "never").exists()


def kept_state(tmp_path, images) -> tuple[TrainingCheckpoints, bytes]:
    train, _ = images
    train_vae(train, dataclasses.replace(CONFIG, epochs=1), seed=0,
              checkpoints=TrainingCheckpoints(tmp_path, 1, resume=False))  # fmt: skip
    return TrainingCheckpoints(tmp_path, 1, resume=True), (tmp_path / "seed-0.npz").read_bytes()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"lr": 5e-4}, "kept by another training (config.lr 0.001 there, 0.0005 now)"),
        ({"threads": 2}, "(config.threads 1 there, 2 now)"),
        ({"capacity_max": 6.0}, "(config.capacity_max 5.0 there, 6.0 now)"),
    ],
)
def test_the_state_of_another_training_is_refused_and_left_as_it_was(tmp_path, images, change, message):
    checkpoints, before = kept_state(tmp_path, images)
    with pytest.raises(TrainingCheckpointError, match=rf"seed-0\.npz: .*{message.replace('(', '.').replace(')', '.')}"):
        train_vae(images[0], dataclasses.replace(CONFIG, **change), seed=0, checkpoints=checkpoints)
    assert (tmp_path / "seed-0.npz").read_bytes() == before


def test_a_state_goes_on_where_the_learned_kernels_agree_and_not_elsewhere(tmp_path, images, monkeypatch):
    """Another numpy SIMD level or BLAS (an AVX-512 machine beside an AVX2 one) trains the same bytes; another torch
    capability does not."""
    import imgep.vae

    checkpoints, before = kept_state(tmp_path, images)
    real = imgep.vae.numerics_platform

    def elsewhere(edit):
        def platform(*args, **kwargs):
            record = real(*args, **kwargs)
            edit(record)
            return record

        monkeypatch.setattr(imgep.vae, "numerics_platform", platform)

    elsewhere(lambda r: r["numpy"].update(found=["X86_V3", "AVX512_ICL"]) or r["env"].update(OPENBLAS_L2_SIZE="512"))
    progress, seen = stop_after(99)
    train_vae(images[0], CONFIG, seed=0, progress=progress, checkpoints=checkpoints)
    assert seen == [1, 2, 3]  # epoch 1 restored
    (tmp_path / "seed-0.npz").write_bytes(before)
    elsewhere(lambda r: r["torch"].update(cpu_capability="DEFAULT"))
    refused = r"seed-0\.npz: .*numerics '[^']+' there, '[^']+-default-t1-\w+' now"
    with pytest.raises(TrainingCheckpointError, match=refused):
        train_vae(images[0], CONFIG, seed=0, checkpoints=checkpoints)


def test_other_images_are_refused(tmp_path, images):
    checkpoints, _ = kept_state(tmp_path, images)
    with pytest.raises(TrainingCheckpointError, match="images_sha256"):
        train_vae(images[0][:32], CONFIG, seed=0, checkpoints=checkpoints)


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda p: p.write_bytes(p.read_bytes()[:1000]), "unreadable or truncated training checkpoint"),
        (lambda p: np.savez(p, x=np.zeros(2)), "not a training checkpoint (imgep-vae-training version 1)"),
        ("shape", "damaged training checkpoint (array net/"),
    ],
)
def test_a_damaged_state_names_its_file(tmp_path, images, damage, message):
    checkpoints, _ = kept_state(tmp_path, images)
    path = tmp_path / "seed-0.npz"
    if damage == "shape":
        with np.load(path) as archive:
            arrays = {k: archive[k] for k in archive.files}
        first = next(k for k in arrays if k.startswith("net/"))
        arrays[first] = arrays[first][:1]
        np.savez(path, **arrays)
    else:
        damage(path)
    with pytest.raises(TrainingCheckpointError, match=f"{path}: {message.replace('(', '.').replace(')', '.')}"):
        train_vae(images[0], CONFIG, seed=0, checkpoints=checkpoints)


def test_the_folder_sits_beside_the_model_and_drop_removes_only_ours(tmp_path):
    assert checkpoint_folder(tmp_path / "m" / "vae.npz") == tmp_path / "m" / "vae.npz.training"
    folder = tmp_path / "vae.npz.training"
    folder.mkdir()
    (folder / "seed-0.npz").write_bytes(b"x")
    TrainingCheckpoints(folder, 1, resume=True).drop()
    assert not folder.exists()
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    TrainingCheckpoints(folder, 1, resume=True).drop()
    assert (folder / "notes.txt").exists()
