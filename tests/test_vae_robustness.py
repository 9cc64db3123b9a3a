"""tools/vae_robustness.py: the recipe-robustness search behind the README's tables, run end to end on a few images.

It trains each (seed, threads) in a subprocess, scores the scored epochs against notebook 02's renders, appends one
JSON line each, skips a training already complete when run again, and prints the table.
"""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def load_tool():
    spec = importlib.util.spec_from_file_location("vae_robustness", ROOT / "tools" / "vae_robustness.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_search_scores_each_training_resumes_and_prints_its_table(tmp_path, monkeypatch, capsys):
    from imgep.cli import main

    tool = load_tool()
    data, out = tmp_path / "d.npz", tmp_path / "scores.jsonl"
    assert main(["dataset", "--n", "80", "--seed", "0", "--out", str(data)]) == 0
    argv = ["--data", str(data), "--out", str(out), "--set", "epochs=2", "--set", "batch_size=32", "--set",
            "init=pytorch-2018", "--seeds", "3", "--threads", "1", "--train", "64", "--validation", "16",
            "--score-epochs", "1", "2", "--jobs", "1"]  # fmt: skip
    monkeypatch.setattr(sys, "argv", [str(ROOT / "tools" / "vae_robustness.py"), *argv])
    tool.main(argv)
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["seed"], r["threads"], r["epoch"]) for r in rows] == [(3, 1, 1), (3, 1, 2)]
    assert rows[-1]["complete"] and "complete" not in rows[0] and rows[-1]["train_images"] == 64
    assert "-t1-" in rows[-1]["numerics"] and "-t1-" in rows[-1]["learned_key"]  # the training's threads, not ours
    assert rows[-1]["recipe"] == "vae epochs=2 batch_size=32 init=pytorch-2018"
    config = rows[-1]["config"]  # the whole recipe, as trained
    assert (config["epochs"], config["batch_size"], config["init"], config["threads"]) == (2, 32, "pytorch-2018", 1)
    assert config["anneal_steps"] == 3130 and config["lr"] == 1e-3
    assert len(rows[-1]["kl_per_latent"]) == 10 and rows[-1]["kl_per_latent"] == sorted(rows[-1]["kl_per_latent"])[::-1]
    assert rows[-1]["check"] and 0.0 <= rows[-1]["ball_redrawn"] <= 1.0  # 2 epochs on 64 images: not a goal space
    losses = [r["validation"]["loss"] for r in rows]
    assert np.isfinite(losses).all() and losses[0] != losses[1]
    table = capsys.readouterr().out
    assert f"| vae epochs=2 batch_size=32 init=pytorch-2018 | {rows[-1]['capability'].lower()} | 3 | 1 | 2 |" in table
    tool.main(argv)  # complete already: nothing is trained again
    assert len(out.read_text().splitlines()) == 2


def test_the_selection_table_keeps_what_the_build_would():
    def row(seed, epoch, loss, distractor, complete=False):
        verified = {"ball_redrawn": 0.99, "distractor_redrawn": distractor, "ball_r2": 0.9, "distractor_r2": 0.8,
                    "check": [] if distractor > 0.9 else ["distractor"]}  # fmt: skip
        key = {"recipe": "r", "seed": seed, "threads": 1, "pin": "", "epoch": epoch, "validation": {"loss": loss}}
        return {**key, **verified, **({"complete": True} if complete else {})}

    rows = [
        row(0, 10, 440.0, 0.0),
        row(0, 20, 420.0, 0.0, True),
        row(1, 10, 190.0, 0.9),
        row(1, 20, 150.0, 0.95, True),
        row(2, 10, 190.0, 0.5),
        row(2, 20, 160.0, 0.97, True),
        row(3, 10, 200.0, 0.7),
    ]  # seed 3 never finished
    lines = load_tool().selection_table(rows, 2, select_epoch=10).splitlines()[2:]
    assert [line.split(" | ")[3:6] for line in lines] == [
        ["0-1 (epoch 10)", "440.0 / 190.0", "1"],
        ["1-2 (epoch 10)", "190.0 / 190.0", "1"],
    ]  # a tie: the first
    assert all(line.endswith("| 95.0 | 0.90 | 0.80 | passes |") for line in lines)  # the kept seed 1 at its epoch 20
    assert "2-3" not in load_tool().selection_table(rows, 2)


def test_the_latents_table_follows_each_training_epoch_by_epoch():
    def row(epoch, kl, groups, separate):
        return {"recipe": "b", "seed": 0, "threads": 1, "pin": "", "epoch": epoch, "wall_seconds": 120.0 * epoch,
                "validation": {"reconstruction": 300.0 - epoch, "kl": sum(kl)}, "kl_per_latent": kl,
                "latents": groups, "ball_redrawn": 0.99, "distractor_redrawn": 0.5, "ball_r2": 0.9,
                "distractor_r2": 0.4, "check_separate": [] if separate else ["not separate"]}  # fmt: skip

    rows = [row(20, [3.0, 3.0, 2.5, 2.5], {"ball": [0, 1], "distractor": [2, 3]}, True),
            row(10, [4.0, 1.0, 0.5, 0.0], {"ball": [0, 1, 2], "distractor": []}, False)]  # fmt: skip
    lines = load_tool().latents_table(rows).splitlines()[2:]
    assert [line.split(" | ")[3:9] for line in lines] == [
        ["10", "290.0", "5.5", "4.00 1.00 0.50 0.00", "3", "0"],
        ["20", "280.0", "11.0", "3.00 3.00 2.50 2.50", "2", "2"],
    ]
    assert lines[0].endswith("| fails | 20 |") and lines[1].endswith("| passes | 40 |")


def test_an_interrupted_training_goes_on_from_its_kept_state_to_the_same_rows(tmp_path, monkeypatch):
    from imgep.cli import main
    from imgep.vae import Training

    tool = load_tool()
    data = tmp_path / "d.npz"
    assert main(["dataset", "--n", "80", "--seed", "0", "--out", str(data)]) == 0
    held_out, fit = tool.verification_sets()  # fewer renders to verify with: the rows are compared, not judged
    small = ({k: v[:200] for k, v in held_out.items()}, {k: v[:600] for k, v in fit.items()})
    monkeypatch.setattr(tool, "verification_sets", lambda drawn=None: small)

    def args(out):
        return tool.parse_args(["--data", str(data), "--out", str(out), "--set", "epochs=3", "--set", "batch_size=32",
                                "--train", "64", "--validation", "16", "--score-epochs", "3",
                                "--reset-heads", "2"])  # fmt: skip

    tool.run_one(args(tmp_path / "whole.jsonl"), 3, 1)
    run_epoch = Training.run_epoch

    def interrupted(self):
        if self.epoch == 2:
            raise KeyboardInterrupt
        return run_epoch(self)

    out = tmp_path / "scores.jsonl"
    with monkeypatch.context() as patch, pytest.raises(KeyboardInterrupt):
        patch.setattr(Training, "run_epoch", interrupted)
        tool.run_one(args(out), 3, 1)
    assert not out.exists()
    assert tool.state_folder(
        out, "vae epochs=3 batch_size=32 reset-heads=2", 3, 1, ""
    ).is_dir()  # kept before the reset
    tool.run_one(args(out), 3, 1)
    rows, whole = tool.read_rows(out), tool.read_rows(tmp_path / "whole.jsonl")
    assert [r["epoch"] for r in rows] == [3] and rows[-1]["resumed_at"] == [2] and rows[-1]["complete"]
    for row, other in zip(rows, whole, strict=True):
        kept = {k: v for k, v in row.items() if k not in ("wall_seconds", "resumed_at")}
        assert kept == {k: v for k, v in other.items() if k != "wall_seconds"}
    assert not (tmp_path / "scores.jsonl.training").exists()


def test_resetting_the_latent_heads_draws_only_them_afresh_and_drops_their_adam_state():
    from imgep.vae import Training, VAEConfig

    tool = load_tool()
    images = np.random.default_rng(0).integers(0, 256, (32, 64, 64, 3), dtype=np.uint8)
    training = Training(images, VAEConfig(batch_size=32, epochs=2, threads=1), seed=0)
    training.run_epoch()
    before = {k: v.clone() for k, v in training.net.state_dict().items()}
    tool.reset_latent_heads(training)
    after = training.net.state_dict()
    changed = sorted(k for k in before if not (before[k] == after[k]).all())
    assert changed == ["decoder.0.bias", "decoder.0.weight", "encoder.13.bias", "encoder.13.weight"]
    assert after["encoder.13.weight"].abs().max() <= 1 / 16 and after["decoder.0.weight"].abs().max() <= 1 / 10**0.5
    heads = {id(training.net.get_parameter(k)) for k in changed}
    assert {id(p) for p in training.optimiser.state} == {id(p) for p in training.net.parameters()} - heads
    training.run_epoch()  # Adam starts their moments again
    assert len(training.optimiser.state) == len(list(training.net.parameters()))


def test_the_verification_renders_are_drawn_as_the_training_images_were(tmp_path):
    from imgep.datasets import write_dataset
    from imgep.envs import make_env
    from imgep.formats.dataset import load_dataset

    tool = load_tool()
    default, small = tmp_path / "default.npz", tmp_path / "small.npz"
    write_dataset(default, make_env("arm2balls"), 8, 0)
    write_dataset(small, make_env("arm2balls", {"ball_render_radius": 0.1}), 8, 0)
    assert tool.drawn_differently(load_dataset(default)[1]) == {}
    drawn = tool.drawn_differently(load_dataset(small)[1])
    assert drawn == {"ball_render_radius": 0.1}
    (held_out, fit), (plain, _) = tool.verification_sets(drawn), tool.verification_sets()
    assert np.array_equal(held_out["ball"], plain["ball"]) and len(fit["images"]) == 5000

    def lit(images: np.ndarray) -> np.ndarray:  # (N,) pixels drawn in each image
        return (images > 0).any(axis=-1).sum(axis=(1, 2))

    assert (lit(held_out["images"]) <= lit(plain["images"])).all()  # the smaller ball, at the same positions
    assert lit(held_out["images"]).mean() < 0.8 * lit(plain["images"]).mean()
