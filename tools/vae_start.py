"""Train a VAE preset for some epochs and keep its state: the starting point of ``tools/vae_branch.py``.

    .venv/bin/python tools/vae_start.py --data DATASET --seed 0 --epochs 40 --out data/scratch/vae40

trains ``--preset`` (default ``vae``, the VAE recipe) on the dataset's first ``--train`` images, one line per
epoch with the held-out loss of the ``--validation`` images after them, and keeps the state in
``<out>/seed-S.npz`` (as ``tools/vae_robustness.py`` keeps its own, which it drops when a training completes).
The README's E40, Y, Y9, Y10 and R40 chains start here. Torch's kernels follow ``IMGEP_PIN_NUMERICS``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import imgep  # noqa: F401 (first: importing imgep pins torch's kernels, IMGEP_PIN_NUMERICS, before torch loads)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import vae_robustness  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True, help="dataset file from `imgep dataset`")
    p.add_argument("--preset", default="vae", choices=("vae", "betavae"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int, required=True, help="epochs to train (the preset's own count is ignored)")
    p.add_argument("--threads", type=int, default=1)
    vae_robustness.add_split_arguments(p)
    p.add_argument("--out", type=Path, required=True, help="folder for the kept state (seed-S.npz)")
    args = p.parse_args(argv)
    if args.epochs < 1 or args.threads < 1:
        p.error("--epochs and --threads must be at least 1")
    return args


def main(argv: list[str] | None = None) -> None:
    from imgep.formats.dataset import load_dataset
    from imgep.formats.training import TrainingCheckpoints
    from imgep.vae import PRESETS, Training

    args = parse_args(argv)
    kept = TrainingCheckpoints(args.out, 1, resume=False)
    if kept.path(args.seed).exists():
        raise SystemExit(f"error: --out {args.out}: a state is kept there already ({kept.path(args.seed).name})")
    images = load_dataset(args.data)[0]["images"]
    train, validation = vae_robustness.split_images(images, args)
    if len(validation) == 0:
        raise SystemExit(f"error: --data {args.data}: no held-out images after the first {args.train}")
    config = dataclasses.replace(PRESETS[args.preset], threads=args.threads, epochs=args.epochs)
    training = Training(train, config, seed=args.seed, validation=validation)
    while training.epoch < args.epochs:
        training.run_epoch()
        held = training.history[-1]["validation"]
        print(f"epoch {training.epoch}: held-out reconstruction {held['reconstruction']:.1f}, KL {held['kl']:.1f}")
    kept.save(training, force=True)
    print(f"state at epoch {training.epoch} (step {training.step}) -> {kept.path(args.seed)}")


if __name__ == "__main__":
    main()
