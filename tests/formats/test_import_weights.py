"""imgep import-weights: a PyTorch state dict of the 'cnn' architecture (new or legacy serialisation) to a model."""

import numpy as np
import pytest
import torch

from imgep.cli import main
from imgep.formats.model import ModelFormatError, import_state_dict, load_vae
from imgep.vae import Architecture, build_network


@pytest.fixture(scope="module")
def network():
    return build_network(Architecture(), torch.Generator().manual_seed(3))


def foreign_keys(net) -> dict:
    """Our weights under other names (as another code base would call them), in the same order."""
    return {f"module{i}.w": v.contiguous() for i, v in enumerate(net.state_dict().values())}


@pytest.mark.parametrize("legacy", [False, True])
def test_a_state_dict_of_our_network_imports_to_the_same_weights(tmp_path, network, data, legacy):
    source = tmp_path / "weights.pth"
    torch.save(foreign_keys(network), source, _use_new_zipfile_serialization=not legacy)
    model = import_state_dict(source, data["images"][:200], kind="betavae")
    for ours, theirs in zip(model.network.state_dict().values(), network.state_dict().values(), strict=True):
        assert torch.equal(ours, theirs)
    assert model.training["imported"] and model.training["source_keys"][0] == "module0.w"
    assert len(model.training["kl_per_latent"]) == 10 and model.config.beta > 1
    images = data["images"][:16]
    with torch.no_grad():
        expected = network.encode(torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255)[0].numpy()
    np.testing.assert_allclose(model.encode(images), expected, rtol=1e-5, atol=1e-6)


def test_the_command_writes_a_model_file_that_loads(tmp_path, network, capsys):
    torch.save({"state_dict": foreign_keys(network)}, tmp_path / "w.pt")
    assert main(["dataset", "--n", "64", "--out", str(tmp_path / "d.npz")]) == 0
    args = ["import-weights", str(tmp_path / "w.pt"), "--kind", "vae", "--data", str(tmp_path / "d.npz")]
    assert main([*args, "--out", str(tmp_path / "m.npz")]) == 0
    assert "per-latent KL" in capsys.readouterr().out
    model = load_vae(tmp_path / "m.npz")
    assert model.training["imported"] and model.config.beta == 1


def test_mismatched_foreign_and_unsafe_files_are_refused(tmp_path, network, data, capsys):
    state = foreign_keys(network)
    first = next(iter(state))
    torch.save({**state, first: torch.zeros(16, 3, 4, 4)}, tmp_path / "shape.pth")
    torch.save(dict(list(state.items())[:-2]), tmp_path / "short.pth")
    torch.save({"net": object.__new__(Architecture)}, tmp_path / "code.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    cases = {
        "shape.pth": r"tensor 'module0.w' has shape \(16, 3, 4, 4\), where the architecture has encoder.0.weight",
        "short.pth": "24 tensors, the 'cnn' architecture with 10 latents has 26",
        "code.pth": "not a state dict that loads with weights_only=True",
        "junk.pth": "not a state dict that loads with weights_only=True",
        "missing.pth": "no such state dict file",
    }
    for name, message in cases.items():
        with pytest.raises(ModelFormatError, match=message):
            import_state_dict(tmp_path / name, data["images"][:8], kind="vae")
    assert main(["dataset", "--n", "8", "--out", str(tmp_path / "d.npz")]) == 0
    args = ["import-weights", str(tmp_path / "shape.pth"), "--kind", "vae", "--data", str(tmp_path / "d.npz")]
    assert main([*args, "--out", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: imgep import-weights:") and len(err.splitlines()) == 1
    assert not (tmp_path / "m.npz").exists()


def test_imported_weights_explore_beside_our_own_model_in_one_campaign(tmp_path, capsys):
    """A state dict saved from our own trained model, imported and run as rge-vae@copy, explores exactly as the
    model it came from; both conditions are listed, each under its label."""
    from imgep.algorithms import get_algorithm

    data, root = tmp_path / "d.npz", tmp_path / "root"
    assert main(["dataset", "--n", "256", "--out", str(data)]) == 0
    assert main(["train-vae", "--data", str(data), "--epochs", "1", "--threads", "1", "--no-progress",
                 "--out", str(root / "vae.npz")]) == 0  # fmt: skip
    torch.save(load_vae(root / "vae.npz").network.state_dict(), tmp_path / "copy.pth")
    assert main(["import-weights", str(tmp_path / "copy.pth"), "--kind", "vae", "--data", str(data),
                 "--out", str(root / "copy.npz")]) == 0  # fmt: skip
    spec = tmp_path / "s.toml"
    spec.write_text('name = "s"\nepisodes = 600\nseeds = 2\nalgorithms = ["rge-vae", "rge-vae@copy"]\nthreads = 1\n'
                    '[models]\nvae = "vae.npz"\n"vae@copy" = "copy.npz"\n')  # fmt: skip
    assert main(["campaign", str(spec), "--root", str(root)]) == 0
    assert main(["aggregate", str(root / "campaign.json"), "--out", str(tmp_path / "r.json")]) == 0
    import json

    group = json.loads((tmp_path / "r.json").read_text())["groups"]["dmp"]
    assert group["rge-vae@copy"]["history_sha256"] == group["rge-vae"]["history_sha256"]
    assert group["rge-vae@copy"]["settings"]["model_fingerprint"] == group["rge-vae"]["settings"]["model_fingerprint"]
    assert get_algorithm("rge-vae@copy").label == "RGE-VAE (copy)"
