"""Go on from a kept VAE training state with another capacity schedule: the README's β-VAE schedules K and M on.

    .venv/bin/python tools/vae_branch.py --state RUN.jsonl.training/<hash>/seed-1.npz --data DATASET \\
        --out branch.jsonl --recipe "H's state at epoch 210, ..." --capacity 25 12 6260 --epochs 40 --score-every 5

The state is one that ``tools/vae_robustness.py`` keeps every epoch (copy it: that tool overwrites it, and drops it
when its training completes). From the state's step on, the capacity goes linearly from C0 to C1 over STEPS steps,
then is held (the config records this as ``pretrain_steps`` = the state's step); ``--beta`` may replace β and
``--lr`` Adam's learning rate (its moments are kept).
``--redraw-beyond K`` (an experiment on how latents are recruited) first draws afresh every active latent (held-out
KL of at least 0.1 nat) but the K of largest held-out KL: their encoder outputs (mean and log-variance) and their
decoder inputs, PyTorch's rule, with those entries' Adam moments zeroed; ``--redraw-dead`` draws afresh the latents
below that KL (the ones a trained code has shut). Five holds keep weights as they are for the whole branch (their
gradients and Adam moments zeroed; the experiments of the README's schedules BF to R6c): ``--hold-active`` the
latent layers' entries of the active latents not drawn afresh (the layers before them still train),
``--hold-network`` every weight but the fresh latents' entries of the latent layers, ``--hold-encoder`` every
encoder weight but those (the held latents then read exactly what they read before, the fresh ones the same
features), ``--hold-features`` every encoder weight but its latent layer, and ``--hold-convolutions`` the encoder's
convolutions. The choices read images only. Every
``--score-every`` epochs one JSON line in ``tools/vae_robustness.py``'s format goes to ``--out`` (with
``branched_at`` and ``redrawn``), and the state is kept in ``<out>.state/seed-S.npz`` to branch again from.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import imgep  # noqa: F401 (first: importing imgep pins torch's kernels, IMGEP_PIN_NUMERICS, before torch loads)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import vae_robustness  # noqa: E402

ACTIVE_KL = 0.1  # nats: a latent below this on the held-out images carries nothing, and is left as it is


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_state_arguments(p)
    p.add_argument("--out", type=Path, required=True, help="JSON lines of scores (appended)")
    p.add_argument("--recipe", required=True, help="the name of this branch in the tables")
    p.add_argument("--capacity", nargs=3, type=float, required=True, metavar=("C0", "C1", "STEPS"))
    p.add_argument("--beta", type=float, help="replace the state's β")
    p.add_argument("--lr", type=float, help="replace the state's Adam learning rate")
    p.add_argument("--epochs", type=int, required=True, help="epochs to train after the state's")
    p.add_argument("--score-every", type=int, default=5)
    p.add_argument("--redraw-beyond", type=int, metavar="K", help="draw afresh the active latents but the K largest")
    p.add_argument("--redraw-dead", action="store_true", help="draw afresh the latents below 0.1 nat")
    hold = p.add_mutually_exclusive_group()
    hold.add_argument("--hold-active", action="store_true", help="keep the active latents' latent-layer entries")
    hold.add_argument("--hold-network", action="store_true", help="keep every weight but the fresh latents' entries")
    hold.add_argument("--hold-encoder", action="store_true", help="keep the encoder's weights but the fresh latents'")
    hold.add_argument("--hold-features", action="store_true", help="keep the encoder's weights but its latent layer's")
    hold.add_argument("--hold-convolutions", action="store_true", help="keep the encoder's convolutions")
    return p.parse_args(argv)


def add_state_arguments(p: argparse.ArgumentParser) -> None:
    """--state, the kept training state, and --data with --train and --validation, the images it was trained on."""
    p.add_argument("--state", type=Path, required=True, help="a kept training state (seed-S.npz)")
    p.add_argument("--data", type=Path, required=True, help="the dataset the state was trained on")
    vae_robustness.add_split_arguments(p)


def latents_beyond(kl: np.ndarray, keep: int) -> list[int]:
    """The latents with held-out KL ``kl`` (L,) ≥ ACTIVE_KL that are not among the ``keep`` of largest KL, largest
    first (the order they are drawn in)."""
    order = np.argsort(-np.asarray(kl))
    return [int(j) for j in order[keep:] if kl[j] >= ACTIVE_KL]


def dead_latents(kl: np.ndarray) -> list[int]:
    """The latents with held-out KL ``kl`` (L,) below ACTIVE_KL, in index order."""
    return [int(j) for j in np.flatnonzero(np.asarray(kl) < ACTIVE_KL)]


def redraw_latents(training, latents: list[int]) -> None:
    """Draw the encoder's outputs (mean j and log-variance L + j) and the decoder's input column j of each latent j
    afresh from the training's generator, U(±1/sqrt(fan_in)), and zero Adam's moments of those entries."""
    import torch

    from imgep.vae import _training_settings

    n, state = training.config.latents, training.optimiser.state
    enc, dec = vae_robustness.latent_layers(training.net)
    b_enc, b_dec = 1 / np.sqrt(enc.weight.shape[1]), 1 / np.sqrt(dec.weight.shape[1])
    with _training_settings(training.threads), torch.no_grad():
        for j in latents:
            for row in (j, n + j):
                enc.weight[row].uniform_(-b_enc, b_enc, generator=training.generator)
                enc.bias[row].uniform_(-b_enc, b_enc, generator=training.generator)
                for p in (enc.weight, enc.bias):
                    for moment in ("exp_avg", "exp_avg_sq"):
                        state[p][moment][row] = 0
            dec.weight[:, j].uniform_(-b_dec, b_dec, generator=training.generator)
            for moment in ("exp_avg", "exp_avg_sq"):
                state[dec.weight][moment][:, j] = 0


def hold_latents(training, latents: list[int]) -> None:
    """Keep the latent layers' entries of each latent j (encoder rows j and L + j, decoder column j) as they are from
    now on; every other weight trains."""
    import torch

    masks = {p: torch.ones_like(p) for p in training.net.parameters()}
    for param, index in latent_entries(training, latents):
        masks[param][index] = 0
    hold_weights(training, masks)


def hold_network(training, free: list[int], parts: tuple[str, ...] = ("encoder", "decoder")) -> None:
    """Keep every weight of the network's ``parts`` (parameter-name prefixes: "encoder", "encoder.0", ...) as it is
    from now on but the latent layers' entries of the latents ``free``; the other weights train."""
    import torch

    def held(name: str) -> bool:
        return any(name == part or name.startswith(part + ".") for part in parts)

    masks = {
        p: torch.zeros_like(p) if held(name) else torch.ones_like(p) for name, p in training.net.named_parameters()
    }
    for param, index in latent_entries(training, free):
        masks[param][index] = 1
    hold_weights(training, masks)


def latent_entries(training, latents: list[int]) -> list[tuple]:
    """(parameter, index) of the latent layers' entries of the latents: encoder rows j and L + j, decoder column j."""
    n = training.config.latents
    enc, dec = vae_robustness.latent_layers(training.net)
    rows = [r for j in latents for r in (j, n + j)]
    return [(enc.weight, (rows,)), (enc.bias, (rows,)), (dec.weight, (slice(None), latents))]


def hold_weights(training, masks: dict) -> None:
    """Train only the entries where ``masks[p]`` is 1: hooks zero the other entries' gradients and their Adam moments
    are zeroed, so Adam leaves them unchanged."""
    state = training.optimiser.state
    for param, mask in masks.items():
        if mask.all():
            continue
        param.register_hook(lambda grad, mask=mask: grad * mask)
        for moment in ("exp_avg", "exp_avg_sq"):
            state[param][moment].mul_(mask)


def load_training(args: argparse.Namespace):
    """The Training of the kept state, restored (its identity checked against the dataset's images); its validation
    images; and the environment constants the dataset was drawn with that differ from the defaults."""
    from imgep.formats.dataset import load_dataset
    from imgep.formats.training import TrainingCheckpoints
    from imgep.vae import Training, VAEConfig

    try:
        with np.load(args.state) as kept:
            meta = json.loads(str(kept["meta"][()]))
    except (OSError, ValueError, KeyError) as error:
        raise SystemExit(f"error: --state {args.state}: not a readable kept training state ({error})") from None
    identity = meta["identity"]
    arrays, data_meta = load_dataset(args.data)
    images = arrays["images"]
    train, validation = vae_robustness.split_images(images, args)
    training = Training(train, VAEConfig.from_dict(identity["config"]), seed=identity["seed"], validation=validation)
    checkpoints = TrainingCheckpoints(args.state.parent, 1, resume=True)
    if checkpoints.path(training.seed) != args.state:
        raise SystemExit(f"error: --state {args.state}: expected a file named seed-{training.seed}.npz")
    if not checkpoints.restore(training):
        raise SystemExit(f"error: --state {args.state}: no state kept there")
    return training, validation, vae_robustness.drawn_differently(data_meta)


def redraw_and_hold(args: argparse.Namespace, training, validation: np.ndarray) -> tuple[list[int] | None, object]:
    """Draw afresh and hold what the flags ask for, from each latent's KL on the validation images (N, 64, 64, 3);
    returns the latents drawn afresh and what is held (latents, a name, or None), for the rows."""
    import torch

    redrawn = held = None
    if (args.hold_network or args.hold_encoder) and args.redraw_beyond is None and not args.redraw_dead:
        raise SystemExit("error: --hold-network and --hold-encoder train only the latents drawn afresh there: give "
                         "--redraw-beyond or --redraw-dead")  # fmt: skip
    if args.redraw_beyond is not None or args.redraw_dead or args.hold_active:
        kl = training.snapshot().kl_per_latent(validation)
    if args.redraw_beyond is not None or args.redraw_dead:
        redrawn = latents_beyond(kl, args.redraw_beyond) if args.redraw_beyond is not None else []
        redrawn += dead_latents(kl) if args.redraw_dead else []
        redraw_latents(training, redrawn)
    if args.hold_active:
        held = sorted(set(latents_beyond(kl, 0)) - set(redrawn or []))
        hold_latents(training, held)
    elif args.hold_network or args.hold_encoder:
        held = "network" if args.hold_network else "encoder"
        hold_network(training, redrawn, ("encoder", "decoder") if args.hold_network else ("encoder",))
    elif args.hold_features:
        held = "features"
        hold_network(training, list(range(training.config.latents)), ("encoder",))
    elif args.hold_convolutions:
        held = "convolutions"
        convolutions = [f"encoder.{i}" for i, m in enumerate(training.net.encoder) if isinstance(m, torch.nn.Conv2d)]
        hold_network(training, [], tuple(convolutions))
    return redrawn, held


def main(argv: list[str] | None = None) -> None:
    import torch

    from imgep.formats.training import TrainingCheckpoints

    args = parse_args(argv)
    training, validation, drawn = load_training(args)
    start, step0 = training.epoch, training.step
    redrawn, held = redraw_and_hold(args, training, validation)
    c0, c1, steps = args.capacity
    given = {k: v for k, v in (("beta", args.beta), ("lr", args.lr)) if v is not None}
    training.config = dataclasses.replace(training.config, pretrain_steps=step0, capacity_start=c0, capacity_max=c1,
                                          capacity_steps=int(steps), epochs=start + args.epochs, **given)  # fmt: skip
    for group in training.optimiser.param_groups:  # the restored optimiser kept the state's rate
        group["lr"] = training.config.lr
    training.__dict__.pop("identity", None)  # the kept states from here on are the branch's, with its config
    kept = TrainingCheckpoints(Path(f"{args.out}.state"), 1, resume=False)
    held_out, fit = vae_robustness.verification_sets(drawn)
    while training.epoch < start + args.epochs:
        training.run_epoch()
        if (training.epoch - start) % args.score_every and training.epoch < start + args.epochs:
            continue
        row = {
            "recipe": args.recipe, "config": training.config.to_dict(), "seed": training.seed,
            "threads": training.threads, "epoch": training.epoch, "step": training.step,
            "pin": os.environ.get("IMGEP_PIN_NUMERICS", ""),
            "branched_at": {"state": str(args.state), "epoch": start, "step": step0}, "redrawn": redrawn,
            **({"held": held} if held is not None else {}),
            "train_images": len(training.images), "capability": torch.backends.cpu.get_cpu_capability(),
            "train_loss": training.history[-1]["loss"], "validation": training.history[-1]["validation"],
            "wall_seconds": time.perf_counter() - training.started,
            **vae_robustness.score(training.snapshot(), held_out, fit),
        }  # fmt: skip
        if drawn:
            row["drawn"] = drawn
        with open(args.out, "a") as f:
            f.write(json.dumps(row) + "\n")
        kept.save(training, force=True)


if __name__ == "__main__":
    main()
