"""What each latent of a kept VAE training state carries: the per-latent reading of the β-VAE schedules in the README.

    .venv/bin/python tools/latent_roles.py --state BRANCH.jsonl.state/seed-1.npz --data DATASET

The state is one that ``tools/vae_robustness.py`` or ``tools/vae_branch.py`` keeps (it is read, never written).
On notebook 02's renders with known positions (``tools/vae_robustness.verification_sets``), drawn as the dataset's
images were, it prints each object's position R² from its own group of latents and from the other's (the
separate-latents check: ``imgep.diagnostics.goal_space_content``), then one line per latent of at least 0.1 nat:
its held-out KL, the shares of its variance that each object's position explains, and the object it follows
(``imgep.diagnostics.latent_roles``). ``--features`` adds each object's position R² read linearly (ridge) from the
encoder's hidden layer, the features its latent layer reads: whether an object the code has dropped is still seen
by the network. The positions verify a model; nothing here chooses one.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

import imgep  # noqa: F401 (first: importing imgep pins torch's kernels, IMGEP_PIN_NUMERICS, before torch loads)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import vae_branch  # noqa: E402
import vae_robustness  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    vae_branch.add_state_arguments(p)
    p.add_argument("--features", action="store_true", help="also read the positions from the encoder's hidden layer")
    return p.parse_args(argv)


def encoder_features(net) -> Callable[[np.ndarray], np.ndarray]:
    """images (N, 64, 64, 3) uint8 -> (N, H): the encoder's output before its latent layer (its last Linear)."""
    import torch

    from imgep.vae import _to_input

    body = net.encoder[:-1]

    def features(images: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            chunks = (torch.from_numpy(np.ascontiguousarray(images[i : i + 500])) for i in range(0, len(images), 500))
            return torch.cat([body(_to_input(chunk)) for chunk in chunks]).numpy()

    return features


def feature_r2(features: Callable[[np.ndarray], np.ndarray], held_out: dict, fit: dict) -> dict[str, float]:
    """Each object's position R² on ``held_out`` from a ridge read-out of ``features`` fitted on ``fit``."""
    from sklearn.linear_model import RidgeCV

    train, test = features(fit["images"]), features(held_out["images"])
    return {obj: float(RidgeCV(alphas=np.logspace(-3, 3, 7)).fit(train, fit[obj]).score(test, held_out[obj]))
            for obj in ("ball", "distractor")}  # fmt: skip


def report(model, held_out: dict, fit: dict) -> list[str]:
    """The lines printed for a model: own and cross R² of each object, then its latents of largest KL first."""
    from imgep.diagnostics import goal_space_content, latent_roles

    content = goal_space_content(model, fit, held_out)
    own, cross = content["own_r2"], content["cross_r2"]
    lines = [f"own R² ball {own['ball']:.2f}, distractor {own['distractor']:.2f}; "
             f"cross R² ball {cross['ball']:.2f}, distractor {cross['distractor']:.2f}; "
             f"separate: {'yes' if content['separate'] else 'no'}"]  # fmt: skip
    active = vae_branch.ACTIVE_KL
    roles = latent_roles(model, held_out["images"], held_out["ball"], held_out["distractor"], min_kl=active)
    for r in sorted(roles, key=lambda r: -r["kl"]):
        if r["kl"] >= active:
            lines.append(f"latent {r['latent']}: KL {r['kl']:.2f}, ball R² {r['ball_r2']:.2f}, "
                         f"distractor R² {r['distractor_r2']:.2f}, follows {r['follows']}")  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    training, _, drawn = vae_branch.load_training(args)
    held_out, fit = vae_robustness.verification_sets(drawn)
    print(f"{args.state}: epoch {training.epoch}, step {training.step}")
    print("\n".join(report(training.snapshot(), held_out, fit)))
    if args.features:
        r2 = feature_r2(encoder_features(training.net.eval()), held_out, fit)
        print(f"encoder's hidden layer: ball R² {r2['ball']:.2f}, distractor R² {r2['distractor']:.2f}")


if __name__ == "__main__":
    main()
