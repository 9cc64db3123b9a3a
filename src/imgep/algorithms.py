"""The paper's algorithms as configurations of the same pieces, and every fact about each in one place: its goal
space, the model it needs, its default bootstrap and its label in figures. The command line, campaigns,
benchmarks and figures all read them here."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from imgep.errors import ImgepError, SettingError

if TYPE_CHECKING:  # the facts import nothing else: figures and reports read labels without loading the engine
    from imgep.envs.base import Environment
    from imgep.explorer import ExploreConfig
    from imgep.goalspaces import GoalSpace


@dataclass(frozen=True)
class Algorithm:
    name: str
    label: str  # in figures and tables
    description: str
    goal_space: str | None  # None (RPE), "efr", "vae" (trained before) or "online" (trained on own bootstrap)
    modular: bool = False
    bootstrap: int = 100  # the authors' bootstrap for this family (spec section 3.1; Online: 2000)
    model: str | None = None  # the trained model a "vae" algorithm explores with: "vae" or "betavae"

    def explore_config(self, episodes: int, **settings) -> ExploreConfig:
        """The ExploreConfig of a run of ``episodes``: RPE's bootstrap is its whole budget, whatever is asked; the
        others default to their family's bootstrap (at most the budget)."""
        from imgep.explorer import ExploreConfig

        if self.goal_space is None:
            settings["bootstrap"] = episodes
        else:
            settings.setdefault("bootstrap", min(self.bootstrap, episodes))
        return ExploreConfig(episodes=episodes, **settings)


# Epochs of the Online VAE on its 2000 bootstrap images with the 'vae' recipe (63 steps of 32 an epoch, 2,520 steps
# in all, past the 1,300 to 2,500 steps after which the pre-trained VAE draws both objects): a whole 10,000-episode
# Online run then takes under 2 minutes on one core; the pre-trained VAE gets 25 epochs of 10,000 (7,825 steps).
ONLINE_EPOCHS = 40
MODEL_KINDS = ("vae", "betavae")

ALGORITHMS = {
    a.name: a
    for a in (
        Algorithm("rpe", "RPE", "Random Parameter Exploration: θ ~ U[-1, 1]^P every episode", None),
        Algorithm("rge-efr", "RGE-EFR", "Random Goal Exploration, engineered goal space, uniform goals", "efr"),
        Algorithm("mge-efr", "MGE-EFR", "Modular Goal Exploration, engineered modules", "efr", modular=True),
        Algorithm("rge-vae", "RGE-VAE", "Random Goal Exploration in a VAE trained before exploration", "vae",
                  bootstrap=400, model="vae"),
        Algorithm("rge-online", "RGE-Online", "Random Goal Exploration in a VAE trained on the run's own bootstrap",
                  "online", bootstrap=2000),
        Algorithm("rge-betavae", "RGE-βVAE", "Random Goal Exploration in a β-VAE latent space", "vae",
                  bootstrap=400, model="betavae"),
        Algorithm("mge-betavae", "MGE-βVAE", "Modular Goal Exploration, β-VAE latents by KL, pairs as modules",
                  "vae", modular=True, bootstrap=400, model="betavae"),
    )
}  # fmt: skip


def get_algorithm(name: str) -> Algorithm:
    """A named algorithm; ``ALGO@TAG`` is a model algorithm exploring with another model (e.g. published weights,
    ``rge-vae@authors``): campaigns give it the model ``[models] "KIND@TAG"`` and figures label it ``LABEL (TAG)``."""
    base, _, tag = name.partition("@")
    if base not in ALGORITHMS:
        raise ImgepError(f"unknown algorithm {base!r}; choose one of {', '.join(ALGORITHMS)}")
    algo = ALGORITHMS[base]
    if not tag:
        return algo
    if algo.model is None or not tag.replace("-", "").replace("_", "").isalnum():
        raise ImgepError(f"{name!r}: only the algorithms of a trained model take a model tag (ALGO@TAG, TAG a word): "
                         f"{', '.join(a.name for a in ALGORITHMS.values() if a.model)}")  # fmt: skip
    return replace(algo, name=name, label=f"{algo.label} ({tag})", model=f"{algo.model}@{tag}")


def model_kind(model) -> str:
    """The kind of goal space a model is for: "betavae" when trained with β > 1 or a capacity, else "vae"."""
    return "betavae" if model.config.beta > 1 or model.config.capacity_max > 0 else "vae"


def build_goal_space(
    name: str,
    env: Environment,
    *,
    model=None,
    train_config=None,
    sampler: str = "normal",
    bound: float = 2.5,
) -> GoalSpace | None:
    """The goal space algorithm ``name`` explores in (None for RPE).

    ``model`` is the trained VAE the "vae" algorithms need; ``train_config`` the VAE settings "rge-online" trains
    with on its bootstrap (default: the online preset of ``imgep.vae``).
    """
    from imgep.goalspaces import EngineeredGoalSpace, LearnedGoalSpace

    algo = get_algorithm(name)
    if algo.goal_space is None:
        return None
    if algo.goal_space == "efr":
        return EngineeredGoalSpace(env, modular=algo.modular)
    if env.observation_shape is None:
        raise SettingError("algo", name, f"environment {env.name} has no observations to learn a goal space from")
    if algo.goal_space == "online":
        if train_config is None:
            from imgep.vae import preset

            train_config = preset("vae", epochs=ONLINE_EPOCHS)
        return LearnedGoalSpace(env, None, sampler=sampler, bound=bound, train_config=train_config, name="vae-online")
    if model is None:
        raise SettingError("model", None, f"{name} explores in a trained {algo.model}'s latent space: give it one")
    kind = algo.model.partition("@")[0]
    if model_kind(model) != kind:
        wanted = "a β-VAE (beta > 1 or a capacity)" if kind == "betavae" else "a plain VAE (beta 1, no capacity)"
        raise SettingError("model", model.fingerprint[:12], f"{name} needs {wanted}; it has beta {model.config.beta}")
    return LearnedGoalSpace(env, model, modular=algo.modular, sampler=sampler, bound=bound, name=kind)
