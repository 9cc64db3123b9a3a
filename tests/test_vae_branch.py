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


def test_the_latents_beyond_the_largest_are_the_active_ones_largest_first():
    tool = load_tool("vae_branch")
    kl = np.array([4.69, 0.0, 0.01, 5.16, 5.3, 0.01, 4.72, 0.05, 5.37, 0.2])  # H's at epoch 210, and one
    assert tool.latents_beyond(kl, 3) == [6, 0, 9]
    assert tool.latents_beyond(kl, 0) == [8, 4, 3, 6, 0, 9]
    assert tool.latents_beyond(kl, 10) == []
    assert tool.dead_latents(kl) == [1, 2, 5, 7]


def test_redrawing_latents_changes_only_their_weights_and_zeroes_their_adam_moments():
    from torch import nn

    from imgep.vae import Training, VAEConfig

    tool = load_tool("vae_branch")
    images = np.random.default_rng(0).integers(0, 256, (32, 64, 64, 3), dtype=np.uint8)
    training = Training(images, VAEConfig(latents=4, batch_size=16, epochs=1, threads=1), seed=0)
    training.run_epoch()
    enc = [m for m in training.net.encoder if isinstance(m, nn.Linear)][-1]
    dec = [m for m in training.net.decoder if isinstance(m, nn.Linear)][0]
    before = {name: p.detach().clone() for name, p in training.net.named_parameters()}
    tool.redraw_latents(training, [2])
    after = dict(training.net.named_parameters())
    changed = {name for name in before if not (before[name] == after[name]).all()}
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
    branch.main([*flags, "--redraw-dead", "--out", str(dead)])
    (row,) = robustness.read_rows(dead)
    kl = training.snapshot().kl_per_latent(images[64:80])
    assert row["redrawn"] == branch.dead_latents(kl) == list(range(10))
    assert row["validation"] != same[0]["validation"]
