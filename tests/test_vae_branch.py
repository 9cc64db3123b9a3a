"""tools/vae_branch.py: going on from a kept training state with another capacity schedule, on a few images."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def load_tool(name):
    sys.path.insert(0, str(ROOT / "tools"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def small_training(epochs: int):
    """A 4-latent training on 32 random images, one epoch in."""
    from imgep.vae import Training, VAEConfig

    images = np.random.default_rng(0).integers(0, 256, (32, 64, 64, 3), dtype=np.uint8)
    training = Training(images, VAEConfig(latents=4, batch_size=16, epochs=epochs, threads=1), seed=0)
    training.run_epoch()
    return training


def weights(training) -> dict:
    """A copy of every weight of the training's network, by name."""
    return {name: p.detach().clone() for name, p in training.net.named_parameters()}


def changed_since(before: dict, training) -> set[str]:
    """The names of the weights that differ from ``before``."""
    return {name for name, p in training.net.named_parameters() if not (before[name] == p).all()}


def test_the_latents_beyond_the_largest_are_the_active_ones_largest_first():
    tool = load_tool("vae_branch")
    kl = np.array([4.69, 0.0, 0.01, 5.16, 5.3, 0.01, 4.72, 0.05, 5.37, 0.2])  # H's at epoch 210, and one
    assert tool.latents_beyond(kl, 3) == [6, 0, 9]
    assert tool.latents_beyond(kl, 0) == [8, 4, 3, 6, 0, 9]
    assert tool.latents_beyond(kl, 10) == []
    assert tool.dead_latents(kl) == [1, 2, 5, 7]


def test_redrawing_latents_changes_only_their_weights_and_zeroes_their_adam_moments():
    tool = load_tool("vae_branch")
    training = small_training(1)
    enc, dec = tool.vae_robustness.latent_layers(training.net)
    before = weights(training)
    tool.redraw_latents(training, [2])
    after = dict(training.net.named_parameters())
    changed = changed_since(before, training)
    enc_name = next(n for n, p in after.items() if p is enc.weight).rsplit(".", 1)[0]
    dec_name = next(n for n, p in after.items() if p is dec.weight).rsplit(".", 1)[0]
    assert changed == {f"{enc_name}.weight", f"{enc_name}.bias", f"{dec_name}.weight"}
    rows = (~(before[f"{enc_name}.weight"] == enc.weight).all(dim=1)).nonzero().flatten().tolist()
    assert rows == [2, 6]  # the mean and log-variance of latent 2 (of 4)
    cols = (~(before[f"{dec_name}.weight"] == dec.weight).all(dim=0)).nonzero().flatten().tolist()
    assert cols == [2]
    state = training.optimiser.state
    assert (state[enc.weight]["exp_avg"][[2, 6]] == 0).all() and (state[enc.weight]["exp_avg"][[0, 1, 3]] != 0).any()
    assert (state[dec.weight]["exp_avg_sq"][:, 2] == 0).all() and (state[dec.weight]["exp_avg_sq"][:, 0] != 0).any()


def test_held_latents_keep_their_latent_layer_entries_while_the_rest_trains():
    tool = load_tool("vae_branch")
    training = small_training(3)
    enc, dec = tool.vae_robustness.latent_layers(training.net)
    before = [p.detach().clone() for p in (enc.weight, enc.bias, dec.weight)]
    tool.hold_latents(training, [0, 3])
    training.run_epoch()
    training.run_epoch()
    (w0, b0, d0), (w1, b1, d1) = before, (enc.weight, enc.bias, dec.weight)
    held, free = [0, 3, 4, 7], [1, 2, 5, 6]  # the means and log-variances of latents 0 and 3 (of 4)
    assert (w1[held] == w0[held]).all() and (b1[held] == b0[held]).all() and (d1[:, [0, 3]] == d0[:, [0, 3]]).all()
    assert (w1[free] != w0[free]).any(dim=1).all() and (d1[:, [1, 2]] != d0[:, [1, 2]]).any(dim=0).all()
    assert (b1[free] != b0[free]).all()


@pytest.mark.parametrize("parts", [("encoder", "decoder"), ("encoder",)])
def test_a_held_network_trains_only_the_fresh_latents_entries_of_its_held_parts(parts):
    tool = load_tool("vae_branch")
    training = small_training(3)
    enc, dec = tool.vae_robustness.latent_layers(training.net)
    before = weights(training)
    tool.hold_network(training, [1], parts)
    training.run_epoch()
    changed = changed_since(before, training)
    names = {id(p): name for name, p in training.net.named_parameters()}
    free = {names[id(enc.weight)], names[id(enc.bias)]}
    if parts == ("encoder",):
        free |= {name for name in before if name.startswith("decoder.")}
    else:
        free.add(names[id(dec.weight)])
        assert (dec.weight != before[names[id(dec.weight)]]).any(dim=0).nonzero().flatten().tolist() == [1]
    assert changed == free
    assert (enc.weight != before[names[id(enc.weight)]]).any(dim=1).nonzero().flatten().tolist() == [1, 5]


def test_held_layers_are_named_by_their_prefix():
    tool = load_tool("vae_branch")
    training = small_training(3)
    before = weights(training)
    tool.hold_network(training, [], ("encoder.0", "encoder.2"))
    training.run_epoch()
    assert set(before) - changed_since(before, training) == {
        "encoder.0.weight",
        "encoder.0.bias",
        "encoder.2.weight",
        "encoder.2.bias",
    }


def test_a_branch_goes_on_from_the_kept_state_with_its_schedule(tmp_path, monkeypatch):
    from imgep.cli import main as imgep
    from imgep.vae import Training, VAEConfig, anneal_factor, kl_schedule, preset

    robustness, branch = load_tool("vae_robustness"), load_tool("vae_branch")
    data, out = tmp_path / "d.npz", tmp_path / "run.jsonl"
    assert imgep(["dataset", "--n", "80", "--seed", "0", "--out", str(data)]) == 0
    held_out, fit = robustness.verification_sets()
    fewer = ({k: v[:200] for k, v in held_out.items()}, {k: v[:600] for k, v in fit.items()})

    def small(drawn=None):
        return fewer

    monkeypatch.setattr(robustness, "verification_sets", small)
    monkeypatch.setattr(branch.vae_robustness, "verification_sets", small)
    args = robustness.parse_args(["--data", str(data), "--out", str(out), "--set", "epochs=4", "--set", "batch_size=32",
                                  "--train", "64", "--validation", "16", "--score-epochs", "4"])  # fmt: skip
    robustness.run_one(args, 3, 1)  # a whole training: rows of epoch 4
    state = tmp_path / "kept" / "seed-3.npz"  # the same training's state at epoch 2, as the search keeps it
    images = np.load(data)["images"]
    config = preset("vae", epochs=4, batch_size=32, threads=1)
    training = Training(images[:64], config, seed=3, validation=images[64:80])
    training.run_epoch()
    training.run_epoch()
    start = ["--data", str(data), "--seed", "3", "--epochs", "2", "--train", "64", "--validation", "16"]
    load_tool("vae_start").main([*start, "--out", str(state.parent)])  # the state vae_branch starts from
    with pytest.raises(SystemExit, match="a state is kept there already"):
        load_tool("vae_start").main([*start, "--out", str(state.parent)])
    flags = ["--state", str(state), "--data", str(data), "--train", "64", "--validation", "16", "--recipe", "b",
             "--capacity", "0", "0", "1", "--epochs", "2", "--score-every", "2"]  # fmt: skip
    branch.main([*flags, "--out", str(tmp_path / "same.jsonl")])  # no capacity, β 1: the training's own epochs
    same, whole = robustness.read_rows(tmp_path / "same.jsonl"), robustness.read_rows(out)
    assert [r["epoch"] for r in same] == [4] and same[0]["branched_at"]["epoch"] == 2
    assert same[0]["validation"] == whole[-1]["validation"] and same[0]["kl_per_latent"] == whole[-1]["kl_per_latent"]
    flags[flags.index("--capacity") + 1 : flags.index("--capacity") + 4] = ["6", "2", "40"]
    branch.main([*flags, "--beta", "50", "--lr", "3e-4", "--redraw-beyond", "1", "--out", str(tmp_path / "b.jsonl")])
    (row,) = robustness.read_rows(tmp_path / "b.jsonl")
    config = row["config"]
    assert (config["beta"], config["capacity_start"], config["capacity_max"], config["lr"]) == (50.0, 6.0, 2.0, 3e-4)
    assert config["pretrain_steps"] == row["branched_at"]["step"] == 4 and row["step"] == 8
    weight = 50 * anneal_factor(8, 3130)  # the recipe's KL warm-up still under way
    assert kl_schedule(row["step"], VAEConfig.from_dict(config)) == (weight, pytest.approx(6 - 4 * 4 / 40))
    assert isinstance(row["redrawn"], list) and row["validation"] != same[0]["validation"]
    kept = json.loads(str(np.load(tmp_path / "b.jsonl.state" / "seed-3.npz")["meta"][()]))
    assert kept["identity"]["config"] == config  # the branch's state, to branch again from
    lr_only = tmp_path / "lr.jsonl"  # the rate is the one Adam steps with: another rate, other weights
    branch.main([*flags[: flags.index("--capacity")], "--capacity", "0", "0", "1", "--epochs", "2", "--score-every",
                 "2", "--lr", "1e-2", "--out", str(lr_only)])  # fmt: skip
    assert robustness.read_rows(lr_only)[0]["validation"] != same[0]["validation"]
    dead = tmp_path / "dead.jsonl"  # two epochs in, the KL warm-up has every latent shut: all drawn afresh
    branch.main([*flags, "--redraw-dead", "--hold-active", "--out", str(dead)])
    (row,) = robustness.read_rows(dead)
    kl = training.snapshot().kl_per_latent(images[64:80])
    assert row["redrawn"] == branch.dead_latents(kl) == list(range(10)) and row["held"] == []
    with pytest.raises(SystemExit, match="--hold-network and --hold-encoder train only"):
        branch.main([*flags, "--hold-network", "--out", str(dead)])
    assert row["validation"] != same[0]["validation"]
