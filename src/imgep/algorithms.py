"""The paper's algorithms as configurations of the same pieces: each name says which goal space it explores in."""

from __future__ import annotations

from dataclasses import dataclass

from imgep.envs.arm2balls import Arm2Balls
from imgep.goalspaces import EngineeredGoalSpace, GoalSpace, LearnedGoalSpace


@dataclass(frozen=True)
class Algorithm:
    name: str
    description: str
    goal_space: str | None  # None (RPE), "efr", "vae" (trained before) or "online" (trained on own bootstrap)
    modular: bool = False
    bootstrap: int = 100  # the authors' bootstrap for this family (spec section 3.1; Online: 2000)
    beta_vae: bool | None = None  # the model a "vae" algorithm needs: a β-VAE (True) or a plain VAE (False)


# Epochs of the Online VAE on its 2000 bootstrap images (16 steps of 128 an epoch, 480 steps in all): what keeps a
# whole 10,000-episode Online run within about a minute on 2 cores; the pre-trained VAE gets 40 epochs of 10,000.
ONLINE_EPOCHS = 30

ALGORITHMS = {
    a.name: a
    for a in (
        Algorithm("rpe", "Random Parameter Exploration: θ ~ U[-1, 1]^P every episode", None),
        Algorithm("rge-efr", "Random Goal Exploration, engineered (distractor, ball), goals U[-1, 1]^4", "efr"),
        Algorithm("mge-efr", "Modular Goal Exploration, engineered modules distractor / ball", "efr", modular=True),
        Algorithm(
            "rge-vae",
            "Random Goal Exploration in a VAE trained before exploration",
            "vae",
            bootstrap=400,
            beta_vae=False,
        ),  # fmt: skip
        Algorithm(
            "rge-online",
            "Random Goal Exploration in a VAE trained on the run's own bootstrap",
            "online",
            bootstrap=2000,
        ),  # fmt: skip
        Algorithm(
            "rge-betavae", "Random Goal Exploration in a β-VAE latent space", "vae", bootstrap=400, beta_vae=True
        ),  # fmt: skip
        Algorithm(
            "mge-betavae",
            "Modular Goal Exploration, β-VAE latents by KL, pairs as modules",
            "vae",
            modular=True,
            bootstrap=400,
            beta_vae=True,
        ),  # fmt: skip
    )
}


def get_algorithm(name: str) -> Algorithm:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}") from None


def build_goal_space(
    name: str,
    env: Arm2Balls,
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
    algo = get_algorithm(name)
    if algo.goal_space is None:
        return None
    if algo.goal_space == "efr":
        return EngineeredGoalSpace(modular=algo.modular)
    if algo.goal_space == "online":
        if train_config is None:
            from imgep.vae import preset

            train_config = preset("vae", epochs=ONLINE_EPOCHS)
        return LearnedGoalSpace(env, None, sampler=sampler, bound=bound, train_config=train_config, name="vae-online")
    if model is None:
        raise ValueError(f"{name} explores in a trained VAE's latent space: give it a model (--vae FILE)")
    is_beta = model.config.beta > 1 or model.config.capacity_max > 0
    if algo.beta_vae is not None and is_beta != algo.beta_vae:
        wanted = "a β-VAE (beta > 1 or a capacity)" if algo.beta_vae else "a plain VAE (beta 1, no capacity)"
        raise ValueError(f"{name} needs {wanted}; the model has beta {model.config.beta}")
    space = "betavae" if algo.beta_vae else "vae"
    return LearnedGoalSpace(env, model, modular=algo.modular, sampler=sampler, bound=bound, name=space)
