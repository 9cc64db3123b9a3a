"""A goal space trained during exploration (beyond the paper: its Discussion's "continuously train the
representation during exploration").

RGE-Continual starts as RGE-Online (a VAE trained on the run's own bootstrap images) and then, every
``retrain_every`` episodes, retrains it on the run's outcome images so far: warm-started from its current weights
(a fresh Adam), ``retrain_epochs`` epochs on a uniform draw of at most ``retrain_images`` of them. The explorer then
re-encodes the whole archive in the new space, so that the nearest-neighbour policy and the goal samplers live in
one space (``Explorer._retrain``).

Each retraining is a function of the run's seed and its archive: its seed and its draw of images come from the
explorer's model seed and the episode it happens at. Replaying a run's episodes therefore retrains at the same
episodes on the same images; a model given in ``stored`` (the models a run kept, keyed by episode: its bootstrap's
and its retrainings') is used instead of training it again, after checking it was trained on the same images.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from imgep.configs import setting
from imgep.contract import Environment, Outcome
from imgep.errors import check_settings
from imgep.goalspaces import LearnedGoalSpace, StoredModelError
from imgep.sampling import RareConfig


@dataclass(frozen=True)
class ContinualConfig:
    """When and how RGE-Continual retrains its goal space; the defaults are those the README's "Beyond the paper"
    section measured."""

    retrain_every: int = setting(2000, "episodes between retrainings of the goal space, after the bootstrap")
    retrain_epochs: int = setting(4, "epochs of each retraining, warm-started from the current weights")
    retrain_images: int = setting(2000, "each retraining draws at most this many of the run's outcome images")

    def __post_init__(self) -> None:
        check_settings(
            {
                "retrain_every": (self.retrain_every > 0, "must be a positive integer"),
                "retrain_epochs": (self.retrain_epochs > 0, "must be a positive integer"),
                "retrain_images": (self.retrain_images > 0, "must be a positive integer"),
            },
            self,
        )  # fmt: skip


class RetrainError(StoredModelError):
    """A stored model that is not the retraining it stands for (other images, or another episode)."""


def retrain_seed(model_seed: int, episode: int) -> int:
    """The seed of the retraining at ``episode`` of a run whose explorer's model seed is ``model_seed``."""
    return int(np.random.SeedSequence([model_seed, episode]).generate_state(1, np.uint64)[0] >> np.uint64(1))


class ContinualGoalSpace(LearnedGoalSpace):
    """The VAE's posterior mean, as in ``LearnedGoalSpace``, for a model that is retrained during the run.

    ``retrainings`` lists one record per retraining (episode, seed, images, epochs, the training's last losses,
    seconds, the model's fingerprint); ``models`` holds the model after the bootstrap and after each retraining,
    keyed by the episode it was trained at.
    """

    def __init__(
        self,
        env: Environment,
        *,
        train_config,
        continual: ContinualConfig | None = None,
        sampler: str = "normal",
        bound: float = 2.5,
        rare: RareConfig | None = None,
        stored: dict[int, object] | None = None,
    ) -> None:
        super().__init__(env, None, sampler=sampler, bound=bound, train_config=train_config, name="vae-continual",
                         rare=rare, stored=stored)  # fmt: skip
        self.continual = continual or ContinualConfig()
        self.retrainings: list[dict] = []
        self.models: dict[int, object] = {}
        self.timings["retrain"] = 0.0
        self._next: int | None = None

    def fit(self, outcome: Outcome, *, seed: int, progress=None) -> None:
        super().fit(outcome, seed=seed, progress=progress)
        self.models[len(outcome)] = self.model
        self._next = len(outcome) + self.continual.retrain_every

    def due(self, size: int) -> bool:
        """Whether an archive of ``size`` episodes is due a retraining."""
        return self._next is not None and size >= self._next

    def retrain(self, outcome: Outcome, *, model_seed: int) -> dict:
        """Retrain on the outcome images of the whole archive ``outcome`` (n,) and use the new model; returns the
        retraining's record (also appended to ``retrainings``)."""
        from imgep.vae import fingerprint_images, train_vae

        n, cfg = len(outcome), self.continual
        seed = retrain_seed(model_seed, n)
        rng = np.random.default_rng(seed)
        rows = np.arange(n) if n <= cfg.retrain_images else np.sort(rng.choice(n, cfg.retrain_images, replace=False))
        images = self._observe(outcome.take(rows))
        digest = fingerprint_images(images)
        started = time.perf_counter()
        model = self.stored.get(n)
        if model is None:
            model = train_vae(images, replace(self.train_config, epochs=cfg.retrain_epochs), seed=seed,
                              initial=self.model)  # fmt: skip
        elif _origin(model) != (digest, self.model.fingerprint):
            raise RetrainError(f"the stored model of the retraining at episode {n} was trained on other images or "
                               "from another model than this run's")  # fmt: skip
        seconds = time.perf_counter() - started
        self.timings["retrain"] += seconds
        last = model.training["history"][-1]
        record = {"episode": n, "seed": seed, "images": len(rows), "images_sha256": digest,
                  "epochs": cfg.retrain_epochs, "loss": last["loss"], "reconstruction": last["reconstruction"],
                  "kl": last["kl"], "kl_per_latent": model.training["kl_per_latent"], "seconds": seconds,
                  "reused": n in self.stored, "fingerprint": model.fingerprint}  # fmt: skip
        self.retrainings.append(record)
        self.models[n] = model
        self._use(model)
        self._next = n + cfg.retrain_every
        return record

    def describe(self) -> dict:
        return {**super().describe(), "continual": asdict(self.continual), "retrainings": list(self.retrainings)}


def _origin(model) -> tuple[str | None, str | None]:
    """(images it was trained on, model it was warm-started from): the fingerprints its training recorded."""
    return model.training.get("images_sha256"), model.training.get("warm_start")


# ----------------------------------------------------------------------------------------------------------
# the check of each model, on held-out renders (verification only: the run never reads it)
# ----------------------------------------------------------------------------------------------------------
VERIFY_SEED = 20_210_512  # the held-out renders' seed (any fixed seed no dataset of the build uses)
VERIFY_RENDERS = 1000  # half fit the position read-outs, half score them
FIXED_RENDERS = 16  # renders whose latent positions are recorded after each retraining (notebook 09)


def verify(env: Environment, models: dict[int, object]) -> list[dict]:
    """The goal-space check of each model (``models`` keyed by the episode it was trained at) on ``env``'s held-out
    renders (``Environment.observation_dataset`` of ``VERIFY_SEED``): the share of images in which each object is
    redrawn, each object's position R² from all latents, the thresholds missed (``imgep.diagnostics.THRESHOLDS``)
    and the latent positions of ``FIXED_RENDERS`` renders. Objects are Arm-2-Balls' ball and distractor, or the
    robot arena's ball (its true centre); an environment without a dataset gets an empty list."""
    from imgep.diagnostics import THRESHOLDS, position_r2, reconstruction_quality

    made = env.observation_dataset(VERIFY_RENDERS, VERIFY_SEED)
    if made is None or not models:
        return []
    data = made[1]
    images, half = data["images"], len(data["images"]) // 2
    if "distractor" in data:
        positions = {"ball": data["ball"], "distractor": data["distractor"]}
    else:
        positions = {"ball": data["ball_mm"]}
    checks = []
    for episode, model in sorted(models.items()):
        codes = model.encode(images)
        quality = reconstruction_quality(model, images[half:])
        redrawn, r2, failures = {}, {}, []
        for obj, xy in positions.items():
            shown = quality[obj]["visible"]
            redrawn[obj] = quality[obj]["reconstructed"] / shown if shown else 0.0
            r2[obj] = position_r2(codes[:half], xy[:half], codes[half:], xy[half:])
            if redrawn[obj] < THRESHOLDS[f"{obj}_redrawn"]:
                failures.append(f"{obj} redrawn in {redrawn[obj]:.1%} of images")
            if r2[obj] < THRESHOLDS[f"{obj}_r2"]:
                failures.append(f"{obj} position R² {r2[obj]:.2f}")
        checks.append(
            {
                "episode": episode,
                "bce": quality["bce"],
                "redrawn": redrawn,
                "r2": r2,
                "failures": failures,
                "fixed_codes": np.round(codes[half : half + FIXED_RENDERS], 6).tolist(),
            }
        )
    return checks
