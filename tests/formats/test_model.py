"""The model file format (imgep.formats.model): a trained VAE as one self-describing npz, and what it refuses."""

import json
import zipfile

import numpy as np
import pytest

from imgep.errors import ImgepError
from imgep.formats.model import (
    FORMAT_NAME,
    FORMAT_VERSION,
    ModelFormatError,
    import_state_dict,
    load_vae,
    save_vae,
    training_numerics,
)
from imgep.vae import weights_fingerprint


@pytest.fixture(scope="module")
def saved(small_vae, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "vae.npz"
    assert save_vae(path, small_vae) == small_vae.fingerprint
    return path


def rewrite(src, dst, edit_meta) -> None:
    """Copy a model file, passing its parsed meta through ``edit_meta``; the weights are kept as they are."""
    with np.load(src, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    meta = json.loads(str(entries["meta"]))
    edit_meta(meta)
    entries["meta"] = np.array(json.dumps(meta))
    with open(dst, "wb") as f:
        np.savez(f, **entries)


def test_save_load_round_trip(vae, saved, data):
    images = data["images"]
    loaded = load_vae(saved)
    np.testing.assert_array_equal(loaded.encode(images[:32]), vae.encode(images[:32]))
    assert loaded.fingerprint == vae.fingerprint
    assert loaded.describe() == json.loads(json.dumps(vae.describe())) and loaded.describe()["kind"] == "vae"
    assert loaded.config == vae.config and loaded.architecture == vae.architecture
    assert loaded.training == json.loads(json.dumps(vae.training))
    with np.load(saved, allow_pickle=False) as npz:
        assert "w/encoder.0.weight" in npz.files and npz["w/encoder.0.weight"].dtype == np.float32
        meta = json.loads(str(npz["meta"]))
        weights = {k[2:]: npz[k] for k in npz.files if k.startswith("w/")}
    assert (meta["format"], meta["version"]) == (FORMAT_NAME, FORMAT_VERSION)
    assert meta["weights_sha256"] == weights_fingerprint(weights) == vae.fingerprint
    assert meta["architecture"] == vae.describe()["architecture"] and meta["training"] == loaded.training


def test_the_numerics_platform_round_trips_and_an_old_file_without_it_still_loads(vae, saved, tmp_path, data):
    numerics = training_numerics(load_vae(saved))
    assert numerics == json.loads(json.dumps(vae.training["numerics"])) and numerics["key"]
    assert numerics["torch"]["intra_op_threads"] == vae.training["threads"]
    old = tmp_path / "old.npz"
    rewrite(saved, old, lambda meta: meta["training"].pop("numerics"))
    loaded = load_vae(old)
    assert training_numerics(loaded) is None and loaded.fingerprint == vae.fingerprint
    np.testing.assert_array_equal(loaded.encode(data["images"][:8]), vae.encode(data["images"][:8]))


def test_the_kind_is_recorded_in_the_file_and_read_back(vae, saved, tmp_path):
    with np.load(saved, allow_pickle=False) as npz:
        assert json.loads(str(npz["meta"]))["kind"] == vae.kind == "vae"
    loaded = load_vae(saved)
    assert loaded.kind == "vae" and loaded.describe()["kind"] == "vae"
    beta = tmp_path / "beta.npz"
    rewrite(saved, beta, lambda meta: meta.update(kind="betavae"))  # the recorded kind, whatever beta says
    loaded = load_vae(beta)
    assert loaded.kind == "betavae" and loaded.config.beta == 1 and loaded.fingerprint == vae.fingerprint
    again = tmp_path / "again.npz"
    assert save_vae(again, loaded) == vae.fingerprint and load_vae(again).kind == "betavae"


@pytest.mark.parametrize(("config", "inferred"), [({}, "vae"), ({"beta": 4.0}, "betavae"),
                                                  ({"capacity_max": 13.0}, "betavae")])  # fmt: skip
def test_an_old_file_without_a_kind_loads_with_the_kind_inferred_from_its_config(saved, tmp_path, config, inferred):
    old = tmp_path / "old.npz"

    def as_written_before_kinds(meta):
        meta.pop("kind")
        meta["config"].update(config)

    rewrite(saved, old, as_written_before_kinds)
    loaded = load_vae(old)
    assert loaded.kind == inferred and loaded.fingerprint == load_vae(saved).fingerprint


def test_a_file_with_an_unknown_kind_is_refused(saved, tmp_path):
    path = tmp_path / "edited.npz"
    rewrite(saved, path, lambda meta: meta.update(kind="gan"))
    assert_refused(path, "model kind must be one of ['vae', 'betavae'], got 'gan'")
    rewrite(saved, path, lambda meta: meta.update(kind=None))
    assert_refused(path, "got None")


def test_imported_weights_record_the_kind_they_are_imported_as(vae, tmp_path, data):
    import torch

    source = tmp_path / "published.pth"
    torch.save(vae.network.state_dict(), source)
    model = import_state_dict(source, data["images"][:16], kind="betavae")
    assert model.kind == "betavae" and model.fingerprint == vae.fingerprint
    assert save_vae(tmp_path / "imported.npz", model) == vae.fingerprint
    assert load_vae(tmp_path / "imported.npz").kind == "betavae"
    with pytest.raises(ValueError, match="model kind must be one of"):
        import_state_dict(source, data["images"][:16], kind="gan")


def test_imported_weights_record_the_platform_that_measured_them(vae, tmp_path, data):
    import torch

    source = tmp_path / "published.pth"
    torch.save(vae.network.state_dict(), source)
    model = import_state_dict(source, data["images"][:16], kind="vae")
    numerics = training_numerics(model)
    assert model.training["imported"] and numerics["torch"]["cpu_capability"]
    assert json.loads(json.dumps(numerics, allow_nan=False)) == numerics


def assert_refused(path, *fragments) -> None:
    with pytest.raises(ModelFormatError) as info:
        load_vae(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message
    for fragment in fragments:
        assert fragment in message


def test_missing_file_is_refused(tmp_path):
    assert issubclass(ModelFormatError, ImgepError)
    assert_refused(tmp_path / "absent.npz", "no such model file")


def test_truncated_file_is_refused(saved, tmp_path):
    data = saved.read_bytes()
    for cut in (len(data) // 2, len(data) - 10, 100):
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(data[:cut])
        assert_refused(path, "corrupt")


def test_foreign_files_are_refused(tmp_path):
    npz = tmp_path / "foreign.npz"
    np.savez(npz, a=np.zeros(3))
    assert_refused(npz, "no 'meta' entry")
    other_zip = tmp_path / "other.zip"
    with zipfile.ZipFile(other_zip, "w") as z:
        z.writestr("readme.txt", "hello")
    assert_refused(other_zip, "no 'meta' entry")
    text = tmp_path / "notes.txt"
    text.write_text("not a model\n")
    assert_refused(text, "corrupt")
    npy = tmp_path / "array.npy"
    np.save(npy, np.zeros(3))
    assert_refused(npy, "not an imgep VAE file")


def test_wrong_format_or_version_is_refused(saved, tmp_path):
    path = tmp_path / "edited.npz"
    rewrite(saved, path, lambda m: m.update(format="other-model"))
    assert_refused(path, "format 'other-model'")
    rewrite(saved, path, lambda m: m.update(version=99))
    assert_refused(path, "version 99")


def test_mismatched_architecture_is_refused(saved, tmp_path):
    path = tmp_path / "edited.npz"

    def to_eight_latents(meta):
        meta["architecture"]["latents"] = meta["config"]["latents"] = 8

    rewrite(saved, path, to_eight_latents)
    assert_refused(path, "8 latents", "shape (20, 256), expected (16, 256)")
    rewrite(saved, path, lambda m: m["architecture"].update(name="robot"))
    assert_refused(path, "unknown name 'robot'")


def test_edited_weights_are_refused(saved, tmp_path):
    with np.load(saved, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    entries["w/decoder.0.bias"] = entries["w/decoder.0.bias"] + 1
    path = tmp_path / "edited.npz"
    np.savez(path, **entries)
    assert_refused(path, "weights sha256")
    del entries["w/decoder.0.bias"]
    np.savez(path, **entries)
    assert_refused(path, "missing ['decoder.0.bias']")
