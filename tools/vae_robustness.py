"""How robust a VAE recipe is: train it on every seed x thread count asked, score each at chosen epochs.

    .venv/bin/python tools/vae_robustness.py --data DATASET --out results.jsonl --preset vae \\
        --set init=pytorch-2018 --seeds 0 1 2 3 4 --threads 1 2 --score-epochs 10 15 20 --jobs 2

Each training trains on the dataset's first ``--train`` images and records, after each epoch, the held-out loss on the
next ``--validation`` images (images only: the label-free signal a build selects by). At each scored epoch it verifies
the goal space as notebook 02 does, on renders with known positions (1,000 held-out renders of seed 1, position
read-outs fitted on 5,000 of seed 2), drawn with the environment constants of the dataset's images (a dataset made with
``imgep dataset --ball-render-radius 0.1`` is verified on renders of that ball): the share of images in which each
object is redrawn, each position's R² from all latents, the per-latent KL and ``goal_space_check``. One JSON line per
scored epoch goes to ``--out``; a training already complete there is not run again, and one interrupted goes on from the
state it keeps every epoch (``<out>.training/``), so an interrupted search resumes to the same rows. Trainings run as
subprocesses, as many at once as ``--jobs`` cores allow (a training with 2 threads takes 2). ``--pin`` pins torch's
kernels for the subprocesses (``IMGEP_PIN_NUMERICS``), to emulate another CPU kind. ``--reset-heads E`` (an experiment
on how latents are recruited) draws the latent layers afresh after epoch E (``reset_latent_heads``). ``--table`` prints
the markdown table of ``--out`` and exits (``--latents``: how each training's per-latent KL and latent groups evolve);
``--selection K`` prints instead what the build's rule (``imgep train-vae --candidates K --select-epoch E``) keeps from
the trainings there: for each first seed s, the candidate of seeds s to s+K-1 with the lowest held-out loss at epoch E,
and how that model verifies at its last scored epoch.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import imgep  # noqa: F401 (first: importing imgep pins torch's kernels, IMGEP_PIN_NUMERICS, before torch loads)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, help="dataset file from `imgep dataset` (training, then validation images)")
    p.add_argument("--out", type=Path, required=True, help="JSON lines of scores (appended; resumable)")
    p.add_argument("--preset", default="vae", choices=("vae", "betavae"))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a VAEConfig field (JSON value)")
    p.add_argument("--recipe", help="the name of this recipe in the table (default: preset and --set)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--score-epochs", type=int, nargs="+", help="epochs at which to verify (default: the last)")
    add_split_arguments(p)
    p.add_argument("--jobs", type=int, default=2, help="cores to fill with trainings")
    p.add_argument("--pin", choices=("default", "avx2", "avx512", "none"), help="IMGEP_PIN_NUMERICS for trainings")
    p.add_argument(
        "--reset-heads",
        type=int,
        metavar="EPOCH",
        help="an experiment: after EPOCH epochs, draw the latent layers afresh (reset_latent_heads)",
    )
    p.add_argument("--table", action="store_true", help="print the table of --out and exit")
    p.add_argument("--final", action="store_true", help="with --table: one row per training, its last scored epoch")
    p.add_argument("--latents", action="store_true", help="print the per-latent KL table of --out and exit")
    p.add_argument("--selection", type=int, metavar="K", help="print the table of the build's choice among K seeds")
    p.add_argument("--select-epoch", type=int, help="with --selection: the epoch compared (default: the last)")
    p.add_argument("--one", nargs=2, type=int, metavar=("SEED", "THREADS"), help=argparse.SUPPRESS)
    return p.parse_args(argv)


def add_split_arguments(p: argparse.ArgumentParser) -> None:
    """--train and --validation: the dataset's first images train, the ones after them are held out."""
    p.add_argument("--train", type=int, default=10_000, help="training images: the dataset's first (default 10000)")
    p.add_argument("--validation", type=int, default=1000, help="held-out images after them (default 1000)")


def split_images(images: np.ndarray, args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """(training images, held-out images) of a dataset's ``images`` by --train and --validation."""
    return images[: args.train], images[args.train : args.train + args.validation]


def recipe_config(args: argparse.Namespace):
    """The VAEConfig of the preset with --set applied; and the recipe's name."""
    from imgep.vae import preset

    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            overrides[key] = json.loads(value)  # numbers, booleans, null
        except json.JSONDecodeError:
            overrides[key] = value  # a bare string, e.g. init=pytorch-2018
    reset = [f"reset-heads={args.reset_heads}"] if args.reset_heads is not None else []
    name = args.recipe or " ".join([args.preset, *args.set, *reset])
    return preset(args.preset, **overrides), name


def verification_sets(drawn: dict | None = None) -> tuple[dict, dict]:
    """Notebook 02's renders with known positions: 1,000 held-out (seed 1) and 5,000 to fit read-outs (seed 2),
    drawn with the environment constants ``drawn`` (those of the training images that differ from the defaults)."""
    from imgep.envs import make_env
    from imgep.envs.arm2balls import uniform_dataset

    env = make_env("arm2balls", drawn)
    return uniform_dataset(env, 1000, np.random.default_rng(1)), uniform_dataset(env, 5000, np.random.default_rng(2))


def drawn_differently(meta: dict) -> dict:
    """The environment constants a dataset's images were made with that differ from the defaults ({}: none)."""
    from dataclasses import asdict

    from imgep.envs.arm2balls import Arm2BallsConfig

    default = asdict(Arm2BallsConfig())
    given = {k: tuple(v) if isinstance(v, list) else v for k, v in meta.get("env_config", {}).items()}
    return {k: v for k, v in given.items() if k in default and v != default[k]}


def score(model, held_out: dict, fit: dict) -> dict:
    """What notebook 02 verifies of a model, as one JSON-able row."""
    from imgep.diagnostics import goal_space_check, goal_space_content, reconstruction_quality

    quality = reconstruction_quality(model, held_out["images"])
    content = goal_space_content(model, fit, held_out)
    kl = np.sort(model.kl_per_latent(held_out["images"]))[::-1]
    shares = {o: quality[o]["reconstructed"] / max(quality[o]["visible"], 1) for o in ("ball", "distractor")}
    return {
        "ball_redrawn": shares["ball"], "distractor_redrawn": shares["distractor"],
        "ball_r2": content["r2"]["ball"], "distractor_r2": content["r2"]["distractor"],
        "heldout_bce": quality["bce"], "kl_per_latent": [round(float(v), 3) for v in kl],
        "separate": content["separate"], "latents": content["latents"],
        "check": goal_space_check(quality, content, separate=False),
        "check_separate": goal_space_check(quality, content, separate=True),
    }  # fmt: skip


def run_one(args: argparse.Namespace, seed: int, threads: int) -> None:
    """Train one seed with ``threads`` threads; append a line per scored epoch to --out. The training keeps its
    state every epoch in ``state_folder``, and goes on from it when run again; the folder is removed at the end."""
    import dataclasses

    import torch

    from imgep.formats.dataset import load_dataset
    from imgep.formats.training import TrainingCheckpoints
    from imgep.vae import Training

    config, name = recipe_config(args)
    config = dataclasses.replace(config, threads=threads)
    arrays, meta = load_dataset(args.data)
    images, drawn = arrays["images"], drawn_differently(meta)
    train, validation = split_images(images, args)
    held_out, fit = verification_sets(drawn)
    epochs = sorted(set(args.score_epochs or [config.epochs]))
    config = dataclasses.replace(config, epochs=max(config.epochs, epochs[-1]))
    pin = os.environ.get("IMGEP_PIN_NUMERICS", "")
    written = {r["epoch"] for r in read_rows(args.out) if _key(r) == (name, seed, threads, pin)}
    checkpoints = TrainingCheckpoints(state_folder(args.out, name, seed, threads, pin), 1, resume=True)
    training = Training(train, config, seed=seed, validation=validation if len(validation) else None)
    checkpoints.restore(training)
    while True:
        if training.epoch == args.reset_heads:  # before the epoch after it: a state kept at that epoch resets too
            reset_latent_heads(training)
        if training.epoch in epochs and training.epoch not in written:  # a restored epoch may be unwritten yet
            row = {
                "recipe": name, "config": config.to_dict(), "seed": seed, "threads": threads, "epoch": training.epoch,
                "pin": pin, "reset_heads": args.reset_heads, "step": training.step,
                "train_images": len(train), "capability": torch.backends.cpu.get_cpu_capability(),
                "train_loss": training.history[-1]["loss"], "validation": training.history[-1].get("validation"),
                "wall_seconds": time.perf_counter() - training.started,
                **score(training.snapshot(), held_out, fit),
            }  # fmt: skip
            if training.resumed_at:
                row["resumed_at"] = training.resumed_at
            if drawn:  # the verification renders are drawn as the training images were
                row["drawn"] = drawn
            if training.epoch == epochs[-1]:
                from imgep.numerics import numerics_platform
                from imgep.vae import _training_settings

                with _training_settings(threads):  # the keys name the training's thread count, not this process's
                    row["numerics"] = numerics_platform(torch=True)["key"]
                row["learned_key"] = training.identity["numerics"]
                row["complete"] = True
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")
        if training.epoch >= epochs[-1]:
            break
        training.run_epoch()
        checkpoints.save(training)
    checkpoints.drop()
    with contextlib.suppress(OSError):  # the search's state folder, once no training keeps a state there
        checkpoints.folder.parent.rmdir()


def reset_latent_heads(training) -> None:
    """Draw the encoder's last layer (256 -> 2 x latents) and the decoder's first (latents -> 256) afresh from the
    training's generator, PyTorch's rule, and drop their Adam state: the latents start again from features already
    trained (an experiment on how latents are recruited, not a recipe of the package)."""
    from imgep.vae import _init_weights, _training_settings

    with _training_settings(training.threads):
        for layer in latent_layers(training.net):
            _init_weights(layer, training.generator)  # weight, then bias: U(-1/sqrt(fan_in), +1/sqrt(fan_in))
            for p in (layer.weight, layer.bias):
                training.optimiser.state.pop(p, None)


def latent_layers(net) -> tuple:
    """The network's latent layers: the encoder's last Linear (hidden -> 2 x latents, means then log-variances) and
    the decoder's first (latents -> hidden)."""
    from torch import nn

    return (
        [m for m in net.encoder if isinstance(m, nn.Linear)][-1],
        [m for m in net.decoder if isinstance(m, nn.Linear)][0],
    )


def state_folder(out: Path, recipe: str, seed: int, threads: int, pin: str) -> Path:
    """Where one training of the search keeps its state: ``<out>.training/<hash of recipe, seed, threads, pin>``."""
    digest = hashlib.sha256(json.dumps([recipe, seed, threads, pin]).encode()).hexdigest()[:16]
    return out.with_name(out.name + ".training") / digest


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def done_keys(rows: list[dict]) -> set:
    return {_key(r) for r in rows if r.get("complete")}


def run_all(args: argparse.Namespace) -> None:
    """Every (seed, threads) not yet complete in --out, as subprocesses filling --jobs cores."""
    _, name = recipe_config(args)
    env = dict(os.environ)
    if args.pin:
        from imgep.numerics import PINS

        for variable in PINS["default"]:  # what importing imgep here pinned: each training pins its own level
            env.pop(variable, None)
        env["IMGEP_PIN_NUMERICS"] = args.pin
    pin = env.get("IMGEP_PIN_NUMERICS", "")
    done = done_keys(read_rows(args.out))
    # interleaved, first in first out: a multi-thread training every two single-thread ones, so that an
    # interrupted search has covered both thread counts of its first seeds
    todo = [(s, t) for t in sorted(args.threads) for s in args.seeds if (name, s, t, pin) not in done]
    todo.sort(key=lambda job: job[0] * job[1] + 1.5 * (job[1] - 1))
    running: list[tuple[subprocess.Popen, int]] = []
    base = [sys.executable, __file__, *sys.argv[1:]]
    while todo or running:
        free = args.jobs - sum(t for _, t in running)
        if todo and (todo[0][1] <= free or not running):
            seed, threads = todo.pop(0)
            print(f"start seed {seed}, {threads} thread(s)", flush=True)
            running.append((subprocess.Popen([*base, "--one", str(seed), str(threads)], env=env), threads))
            continue
        time.sleep(2)
        for proc, threads in list(running):
            if proc.poll() is not None:
                running.remove((proc, threads))
                if proc.returncode:
                    sys.exit(f"vae_robustness: a training failed (exit {proc.returncode})")


def table(rows: list[dict], *, final: bool = False) -> str:
    """Markdown: one row per recipe, pin, seed, threads and scored epoch; with ``final``, one per training (its last
    scored epoch, "stopped" where the training did not end), with the distractor's share at each scored epoch
    before it."""
    head = "| recipe | torch kernels | seed | threads | epoch | ball % | distractor % |"
    head += " distractor % by epoch |" if final else ""
    lines = [head + " ball R² | distractor R² | held-out loss | per-latent KL (nats) | check | min |",
             "|---" * (14 if final else 13) + "|"]  # fmt: skip
    rows = _in_order(rows)
    last = {_key(r): r for r in rows}  # each training's last scored epoch (sorted by epoch)
    for r in rows:
        if final and last[_key(r)] is not r:
            continue
        val, kernels = r.get("validation") or {}, _kernels(r)
        epoch = f"{r['epoch']}" if r.get("complete") or not final else f"{r['epoch']} (stopped)"
        line = (f"| {r['recipe']} | {kernels} | {r['seed']} | {r['threads']} | {epoch} | "
                f"{100 * r['ball_redrawn']:.1f} | {100 * r['distractor_redrawn']:.1f} |")  # fmt: skip
        if final:
            same = [q for q in rows if _key(q) == _key(r) and q["epoch"] < r["epoch"]]
            line += " " + " / ".join(f"{100 * q['distractor_redrawn']:.0f}" for q in same) + " |"
        lines.append(
            f"{line} {r['ball_r2']:.2f} | {r['distractor_r2']:.2f} | {val.get('loss', float('nan')):.1f} | "
            f"{' '.join(f'{v:.1f}' for v in r['kl_per_latent'])} | {_verdict(r)} | "
            f"{r['wall_seconds'] / 60:.0f} |"
        )
    return "\n".join(lines)


def latents_table(rows: list[dict]) -> str:
    """Markdown: how each training's code evolves, one row per scored epoch: the held-out reconstruction and KL,
    the per-latent KL, which object each informative latent follows, and whether the objects are redrawn and carried
    by separate latents (``goal_space_check(separate=True)``)."""
    lines = ["| recipe | seed | threads | epoch | reconstruction | KL | per-latent KL (nats) | ball latents | "
             "distractor latents | ball % | distractor % | ball R² | distractor R² | separate check | min |",
             "|---" * 15 + "|"]  # fmt: skip
    for r in _in_order(rows):
        val, groups = r.get("validation") or {}, r.get("latents") or {}
        cells = [
            r["recipe"], r["seed"], r["threads"], r["epoch"], f"{val.get('reconstruction', float('nan')):.1f}",
            f"{val.get('kl', float('nan')):.1f}", " ".join(f"{v:.2f}" for v in r["kl_per_latent"]),
            len(groups.get("ball", [])), len(groups.get("distractor", [])), f"{100 * r['ball_redrawn']:.1f}",
            f"{100 * r['distractor_redrawn']:.1f}", f"{r['ball_r2']:.2f}", f"{r['distractor_r2']:.2f}",
            "passes" if not r["check_separate"] else "fails", f"{r['wall_seconds'] / 60:.0f}",
        ]  # fmt: skip
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(lines)


def selection_table(rows: list[dict], candidates: int, select_epoch: int | None = None) -> str:
    """Markdown: for each recipe, pin, threads and first seed s whose K = ``candidates`` trainings s..s+K-1 are all
    complete, the one the build keeps (the lowest held-out loss at ``select_epoch``, default the last; the first seed
    on a tie, as ``imgep.vae.train_vae_selected``) and its verification at its last scored epoch."""
    done, complete = done_keys(rows), {}
    for r in rows:
        if _key(r) in done:
            complete.setdefault(_key(r), {})[r["epoch"]] = r
    lines = ["| recipe | torch kernels | threads | seeds | held-out loss at the compared epoch | kept | ball % |"
             " distractor % | ball R² | distractor R² | check |", "|---" * 11 + "|"]  # fmt: skip
    for key in sorted(complete, key=lambda k: (k[0], k[3], k[2], k[1])):
        recipe, seed, threads, pin = key
        group = [complete.get((recipe, s, threads, pin)) for s in range(seed, seed + candidates)]
        if any(g is None for g in group):
            continue
        epoch = select_epoch or max(group[0])
        if any(epoch not in g for g in group):
            continue
        losses = [g[epoch]["validation"]["loss"] for g in group]
        kept = group[int(np.argmin(losses))]
        final = kept[max(kept)]
        lines.append(
            f"| {recipe} | {_kernels(final)} | {threads} | {seed}-{seed + candidates - 1} (epoch {epoch}) | "
            f"{' / '.join(f'{v:.1f}' for v in losses)} | {final['seed']} | {100 * final['ball_redrawn']:.1f} | "
            f"{100 * final['distractor_redrawn']:.1f} | {final['ball_r2']:.2f} | {final['distractor_r2']:.2f} | "
            f"{_verdict(final)} |"
        )
    return "\n".join(lines)


def _in_order(rows: list[dict]) -> list[dict]:
    """Rows by recipe, pin, threads, seed, then scored epoch: each training's epochs together, in order."""
    return sorted(rows, key=lambda r: (r["recipe"], r["pin"], r["threads"], r["seed"], r["epoch"]))


def _key(row: dict) -> tuple:
    return row["recipe"], row["seed"], row["threads"], row["pin"]


def _kernels(row: dict) -> str:
    """The torch kernels a row trained on (rows recorded before the capability was kept name the pin)."""
    return row.get("capability", row["pin"] or "avx2").lower()


def _verdict(row: dict) -> str:
    return "passes" if not row["check"] else "fails"


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.selection:
        print(selection_table(read_rows(args.out), args.selection, args.select_epoch))
        return
    if args.latents:
        print(latents_table(read_rows(args.out)))
        return
    if args.table:
        print(table(read_rows(args.out), final=args.final))
        return
    if args.data is None:
        sys.exit("vae_robustness: --data is required to train")
    if args.one:
        run_one(args, *args.one)
    else:
        run_all(args)
        print(table(read_rows(args.out)))


if __name__ == "__main__":
    main()
