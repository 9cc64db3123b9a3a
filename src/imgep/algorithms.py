"""The paper's algorithms as configurations of the same pieces, and every fact about each in one place: its goal
space, the model it needs, its default bootstrap and its label in figures. The command line, campaigns,
benchmarks and figures all read them here."""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from imgep.errors import ImgepError, SettingError

if TYPE_CHECKING:  # the facts import nothing else: figures and reports read labels without loading the engine
    from imgep.continual import ContinualConfig
    from imgep.contract import Environment
    from imgep.explorer import ExploreConfig
    from imgep.goalspaces import GoalSpace
    from imgep.sampling import RareConfig
    from imgep.vae import TrainedVAE, VAEConfig


@dataclass(frozen=True)
class Algorithm:
    name: str
    label: str  # in figures and tables
    description: str
    goal_space: str | None  # None (RPE) or a family of GOAL_SPACES: "efr", "vae" (trained before) or "online"
    modular: bool = False
    bootstrap: int = 100  # the authors' bootstrap for this family (spec section 3.1; Online: 2000)
    model: str | None = None  # the trained model a "vae" algorithm explores with: "vae" or "betavae"
    sampler: str | None = None  # the goal sampler it is defined by ("rare"), or None: the run's choice

    def explore_config(self, episodes: int, **settings) -> ExploreConfig:
        """The ExploreConfig of a run of ``episodes``: RPE's bootstrap is its whole budget, whatever is asked; the
        others default to their family's bootstrap (at most the budget)."""
        from imgep.explorer import ExploreConfig

        if self.goal_space is None:
            settings["bootstrap"] = episodes
        else:
            settings.setdefault("bootstrap", min(self.bootstrap, episodes))
        return ExploreConfig(episodes=episodes, **settings)


# Epochs of the Online VAE on its 2000 bootstrap images (63 steps of 32 an epoch, 2,520 steps in all, past the 1,300
# to 2,500 steps after which a VAE of ONLINE_RECIPE drew both objects on 10,000 images where it did): a whole
# 10,000-episode Online run then takes under 2 minutes on one core.
ONLINE_EPOCHS = 40
# The Online VAEs (simulation and robot) keep the recipe they were settled with: PyTorch's initialisation of today and
# no KL warm-up. The pre-trained recipe's warm-up (3,130 steps) is longer than an Online VAE's whole training (2,520
# steps in simulation, 1,260 on the robot), and neither it nor the 2018 initialisation was tried on 2,000 images.
ONLINE_RECIPE = {"init": "pytorch", "anneal_steps": 1}
MODEL_KINDS = ("vae", "betavae")  # the kinds of trained model: imgep.vae's presets; a model records its kind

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
        # beyond the paper: the two experiments its Discussion asks for
        Algorithm("rge-continual", "RGE-Continual", "Random Goal Exploration in a VAE trained on the run's bootstrap "
                  "and retrained on its outcomes every retrain_every episodes", "continual", bootstrap=2000),
        Algorithm("rge-efr-rare", "RGE-EFR-rare", "RGE-EFR with goals biased toward rarely reached outcomes", "efr",
                  sampler="rare"),
        Algorithm("rge-vae-rare", "RGE-VAE-rare", "RGE-VAE with goals biased toward rarely reached outcomes", "vae",
                  bootstrap=400, model="vae", sampler="rare"),
        Algorithm("rge-online-rare", "RGE-Online-rare", "RGE-Online with goals biased toward rarely reached outcomes",
                  "online", bootstrap=2000, sampler="rare"),
        Algorithm("rge-continual-rare", "RGE-Continual-rare", "RGE-Continual with goals biased toward rarely reached "
                  "outcomes", "continual", bootstrap=2000, sampler="rare"),
    )
}  # fmt: skip
BEYOND = ("rge-continual", "rge-efr-rare", "rge-vae-rare", "rge-online-rare", "rge-continual-rare")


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


class ModelFlagError(ImgepError):
    """A command line's model flag (``--vae FILE``) that does not fit its ``--algo``. The message is the whole line
    the command line prints, "FLAG VALUE: REASON", starting with the flag at fault: the command line adds nothing."""

    def __init__(self, flag: str, value: object, reason: str) -> None:
        super().__init__(f"{flag} {value}: {reason}")
        self.flag, self.value, self.reason = flag, value, reason


def check_model_flag(algo_name: str, given: str | os.PathLike | None) -> None:
    """Raise ModelFlagError when the model file ``given`` for ``--vae`` does not fit algorithm ``algo_name``: a model
    algorithm given none, a model-free one given one, or a file that does not exist."""
    algo = get_algorithm(algo_name)
    if algo.model is not None and given is None:
        raise ModelFlagError("--algo", algo_name, "needs a trained model, --vae FILE")
    if given is None:
        return
    if algo.model is None:
        raise ModelFlagError("--vae", given, f"--algo {algo_name} does not use a trained model")
    if not Path(given).is_file():
        raise ModelFlagError("--vae", given, "no such model file")


def goal_sampler_of(name: str, sampler: str | None) -> str:
    """The goal sampler a run of algorithm ``name`` uses when ``sampler`` is asked (None: not asked): the one the
    algorithm is defined by, else the one asked, else "normal" (the space's prior). A SettingError when an algorithm
    defined by its sampler is asked another."""
    fixed = get_algorithm(name).sampler
    if fixed is not None and sampler not in (None, fixed):
        raise SettingError("goal_sampler", sampler, f"{name} samples {fixed} goals (it is defined by them)")
    return fixed or sampler or "normal"


def build_goal_space(
    name: str,
    env: Environment,
    *,
    model: TrainedVAE | None = None,
    train_config: VAEConfig | None = None,
    sampler: str | None = None,
    bound: float = 2.5,
    rare: RareConfig | None = None,
    continual: ContinualConfig | None = None,
    stored: dict | None = None,
) -> GoalSpace | None:
    """The goal space algorithm ``name`` explores in (None for RPE), built by its family's factory in
    ``GOAL_SPACES``.

    ``model`` is the trained VAE the "vae" algorithms need; ``train_config`` the VAE settings "rge-online" and
    "rge-continual" train with on their bootstrap (default: ``online_train_config``). ``sampler`` (``goal_sampler_of``)
    and its ``rare`` settings pick the goals; ``continual`` is the continual family's, and ``stored`` (models a run
    kept, by the episode they were trained at) spares the goal spaces trained during a run training them again. A
    SettingError names the setting at fault: "algo" for an environment without observations to learn from, "model"
    for a missing or wrong-kind model, "goal_sampler" for a sampler the space has not.
    """
    algo = get_algorithm(name)
    if algo.goal_space is None:
        return None
    factory = GOAL_SPACES[algo.goal_space]
    pieces = Pieces(model, train_config, goal_sampler_of(name, sampler), bound, rare, continual, stored)
    return factory(algo, env, pieces)


@dataclass(frozen=True)
class Pieces:
    """What a goal-space factory may build from: the settings of ``build_goal_space``."""

    model: TrainedVAE | None
    train_config: VAEConfig | None
    sampler: str
    bound: float
    rare: RareConfig | None
    continual: ContinualConfig | None
    stored: dict | None


# ----------------------------------------------------------------------------------------------------------
# the goal-space families: one factory each, (algorithm, environment, settings) -> goal space
# ----------------------------------------------------------------------------------------------------------
class GoalSpaceFactory(Protocol):
    def __call__(self, algo: Algorithm, env: Environment, pieces: Pieces) -> GoalSpace:
        """The goal space ``algo`` explores ``env`` in; a SettingError naming the setting when it cannot."""
        ...


def engineered_goal_space(algo: Algorithm, env: Environment, pieces: Pieces) -> GoalSpace:
    """RGE-EFR / MGE-EFR: the environment's engineered outcome fields, flat or one module each; no model."""
    from imgep.goalspaces import EngineeredGoalSpace

    return EngineeredGoalSpace(env, modular=algo.modular, sampler=pieces.sampler, rare=pieces.rare)


def pretrained_goal_space(algo: Algorithm, env: Environment, pieces: Pieces) -> GoalSpace:
    """The latents of a model trained before exploration, which must be of the kind ``algo.model`` names."""
    from imgep.goalspaces import LearnedGoalSpace

    _require_observations(algo, env)
    kind, model = algo.model.partition("@")[0], pieces.model
    if model is None:
        raise SettingError("model", None, f"{algo.name} explores in a trained {algo.model}'s latent space: give it one")
    if model.kind != kind:
        raise SettingError("model", model.fingerprint[:12], f"{algo.name} needs {_KIND_NAMES[kind]} (kind {kind!r}); "
                           f"this model's kind is {model.kind!r} (beta {model.config.beta})")  # fmt: skip
    return LearnedGoalSpace(env, model, modular=algo.modular, sampler=pieces.sampler, bound=pieces.bound, name=kind,
                            rare=pieces.rare)  # fmt: skip


def online_goal_space(algo: Algorithm, env: Environment, pieces: Pieces) -> GoalSpace:
    """RGE-Online: a VAE trained on the run's own bootstrap with ``train_config`` (default: ``online_train_config``);
    a ``model`` given is not used."""
    from imgep.goalspaces import LearnedGoalSpace

    _require_observations(algo, env)
    return LearnedGoalSpace(env, None, sampler=pieces.sampler, bound=pieces.bound, rare=pieces.rare,
                            train_config=pieces.train_config or online_train_config(), name="vae-online",
                            stored=pieces.stored)  # fmt: skip


def continual_goal_space(algo: Algorithm, env: Environment, pieces: Pieces) -> GoalSpace:
    """RGE-Continual: RGE-Online's VAE, retrained during the run (``imgep.continual``)."""
    from imgep.continual import ContinualGoalSpace

    _require_observations(algo, env)
    return ContinualGoalSpace(env, train_config=pieces.train_config or online_train_config(),
                              continual=pieces.continual, sampler=pieces.sampler, bound=pieces.bound,
                              rare=pieces.rare, stored=pieces.stored)  # fmt: skip


# Algorithm.goal_space names one of these; a new family of goal space is one entry
GOAL_SPACES: dict[str, GoalSpaceFactory] = {
    "efr": engineered_goal_space,
    "vae": pretrained_goal_space,
    "online": online_goal_space,
    "continual": continual_goal_space,
}
_KIND_NAMES = {"vae": "a plain VAE", "betavae": "a β-VAE"}


def _require_observations(algo: Algorithm, env: Environment) -> None:
    if env.observation_shape is None:
        raise SettingError("algo", algo.name, f"environment {env.name} has no observations to learn a goal space from")


# The robot experiment (paper section 3.2; spec reference-experiments section 3.2): per-episode schedule, contextual
# nearest neighbour, 10 % random episodes, 20 % exploitation, σ = 0.4; 100 random episodes first, 2,000 for
# RGE-Online (``--bootstrap 1000`` gives the Discussion's "first thousand examples").
ROBOT_ALGORITHMS = ("rpe", "rge-efr", "rge-vae", "rge-online")
ROBOT_BEYOND = ("rge-continual", "rge-efr-rare", "rge-online-rare")  # the new conditions on the simulated robot
ROBOT_EXPLORE = {
    "schedule": "episode",
    "contextual": True,
    "noise": 0.4,  # the authors' sigma_explo_ratio 0.2 of the [-1, 1] range
    "interest_window": 200,
    "interest_init": 0.0,  # so the first goal-directed episode of a module exploits, as in the authors' code
    "random_episodes": 0.1,
    "exploit_probability": 0.2,
    "chunk": 1,  # one episode per proposal: each is logged, with its encoding, before the next starts
}
# random episodes first; 100 for the others (n_motor_babbling)
ROBOT_BOOTSTRAP = {"rge-online": 2000, "rge-online-rare": 2000, "rge-continual": 2000, "rge-continual-rare": 2000}
# Epochs of the robot's Online VAE on its 2,000 bootstrap images: 1,260 steps of 32 (the robot VAE pre-trained on
# the robot dataset redraws the ball after 1,500 steps on 4,000 images); 8 such runs fit `make robot-logs`' budget.
ROBOT_ONLINE_EPOCHS = 20


def robot_explore_config(algo: str, episodes: int, **settings):
    """The ExploreConfig of a robot run: ``ROBOT_EXPLORE`` and the robot bootstrap, overridden by ``settings``."""
    settings = {**ROBOT_EXPLORE, **settings}
    settings.setdefault("bootstrap", min(ROBOT_BOOTSTRAP.get(algo, 100), episodes))
    return get_algorithm(algo).explore_config(episodes, **settings)


def online_train_config(**overrides):
    """The Online VAE's training: the 'vae' preset with ``ONLINE_RECIPE``, for ``ONLINE_EPOCHS`` epochs."""
    from imgep.vae import preset

    return preset("vae", **{"epochs": ONLINE_EPOCHS, **ONLINE_RECIPE, **overrides})


def robot_train_config(**overrides):
    """The VAE recipe for the robot's Online goal space: ``online_train_config`` on the robot network (darlacnn) for
    ``ROBOT_ONLINE_EPOCHS`` epochs, one thread."""
    return online_train_config(**{"epochs": ROBOT_ONLINE_EPOCHS, "architecture": "darlacnn", "threads": 1, **overrides})
