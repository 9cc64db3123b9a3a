"""Campaign specs: which runs a campaign holds, read from a small TOML file and checked before anything runs.

A spec names the environment, the algorithms, seeds, the budget and the settings shared by every run, with
optional per-algorithm settings and an optional sweep of one setting::

    name = "paper"
    env = "arm2balls"               # any registered environment
    episodes = 10000
    seeds = 20                      # seeds 0..19, or a list such as [0, 3, 7]
    algorithms = ["rpe", "rge-efr", "rge-vae", "rge-online"]
    threads = 1                     # torch threads per run, fixed so every executor computes the same floats

    [models]                        # trained goal-space models, relative to the campaign's data folder
    vae = "models/vae.npz"

    [settings]                      # the environment's constants (its Config), ExploreConfig fields, goal_sampler,
    controller = "dmp"              # goal_bound: Arm-2-Balls' controller is one of its constants like any other
    noise = 0.05

    [sweep]                         # optional: one setting, a variant of the campaign per value
    controller = ["dmp", "rbf"]

    [algorithm.rge-online]
    online_epochs = 30
    seeds = 5                       # this algorithm's own seeds (a count or a list), e.g. for a costly extra

Each run becomes a :class:`RunTask`, a plain JSON-able description that a local process or a Dask worker executes.
Runs are grouped by variant: the swept value, or without a sweep the environment's own ``variant`` label (Arm-2-Balls:
its controller; an environment without one: its name); they live under ``ROOT/runs/VARIANT/ALGO/seedNN``.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from imgep import envs
from imgep.algorithms import MODEL_KINDS, ONLINE_EPOCHS, get_algorithm, goal_sampler_of
from imgep.continual import ContinualConfig
from imgep.errors import ImgepError
from imgep.explorer import ExploreConfig
from imgep.fileio import read_document
from imgep.sampling import RareConfig

TOP_KEYS = {"name", "env", "episodes", "seeds", "algorithms", "threads", "models", "settings", "sweep", "algorithm",
            "description"}  # fmt: skip
RARE_SETTINGS = {f.name for f in fields(RareConfig)}  # the rarity-biased sampler's (goal_sampler "rare")
CONTINUAL_SETTINGS = {f.name for f in fields(ContinualConfig)}  # rge-continual's retrainings
RUN_SETTINGS = {"goal_sampler", "goal_bound", "online_epochs"} | RARE_SETTINGS | CONTINUAL_SETTINGS
EXPLORE_SETTINGS = {f.name for f in fields(ExploreConfig)} - {"episodes"}


class CampaignSpecError(ImgepError):
    """A campaign spec that cannot be run as written; the message names the file and the key."""


@dataclass(frozen=True)
class RunTask:
    """Everything one run needs, JSON-able so that it travels to any worker."""

    campaign: str
    algo: str
    variant: str  # the group its results go to: the swept value, or the environment's variant label
    seed: int
    out: str  # the run folder
    env_name: str
    env: dict  # the environment's Config fields
    explore: dict  # ExploreConfig fields
    goal_sampler: str = "normal"
    goal_bound: float = 2.5
    online_epochs: int | None = None  # rge-online and rge-continual only
    rare: dict | None = None  # RareConfig fields, for a run whose goal sampler is "rare"
    continual: dict | None = None  # ContinualConfig fields, rge-continual only
    model_path: str | None = None  # the "vae" algorithms only
    model_fingerprint: str | None = None
    threads: int = 1

    @property
    def label(self) -> str:
        return f"{self.variant}/{self.algo}/seed{self.seed:02d}"

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class CampaignSpec:
    path: Path
    name: str
    env: str
    episodes: int
    seeds: tuple[int, ...]
    algorithms: tuple[str, ...]
    threads: int
    models: dict[str, str]
    settings: dict
    per_algorithm: dict[str, dict] = field(default_factory=dict)
    description: str = ""
    algorithm_seeds: dict[str, tuple[int, ...]] = field(default_factory=dict)
    sweep: tuple[str, tuple] | None = None  # (setting, its values): one variant of the campaign per value

    def seeds_of(self, algo: str) -> tuple[int, ...]:
        """The seeds ``algo`` runs with: its own ``seeds`` under [algorithm.ALGO], else the campaign's."""
        return self.algorithm_seeds.get(algo, self.seeds)


def load_spec(path: Path) -> CampaignSpec:
    """Read and check a spec; every problem is a CampaignSpecError naming the file and the key."""
    path = Path(path)
    raw = read_document(path, tomllib.loads, CampaignSpecError, "no such campaign spec", "not valid TOML or unreadable")
    return parse_spec(raw, path)


def parse_spec(raw: dict, path: Path) -> CampaignSpec:
    def fail(message: str) -> CampaignSpecError:
        return CampaignSpecError(f"{path}: {message}")

    unknown = set(raw) - TOP_KEYS
    if unknown:
        raise fail(f"unknown key {sorted(unknown)[0]!r}; known keys: {', '.join(sorted(TOP_KEYS))}")
    for key in ("name", "episodes", "seeds", "algorithms"):
        if key not in raw:
            raise fail(f"missing key {key!r}")
    name = _string(raw["name"], "name", fail)
    env = _string(raw.get("env", "arm2balls"), "env", fail)
    if env not in envs.REGISTRY:
        raise fail(f"env {env!r} is unknown; known: {', '.join(envs.names())}")
    episodes = _positive(raw["episodes"], "episodes", fail)
    seeds = _seeds(raw["seeds"], fail)
    algorithms = _algorithms(raw["algorithms"], fail)
    threads = _positive(raw.get("threads", 1), "threads", fail)
    models = _models(raw.get("models", {}), algorithms, fail)
    settings = _settings(raw.get("settings", {}), "[settings]", env, fail)
    sweep = _sweep(raw.get("sweep"), env, fail)
    per_algorithm = raw.get("algorithm", {})
    if not isinstance(per_algorithm, dict):
        raise fail("[algorithm] must be a table of per-algorithm tables")
    algorithm_seeds = {}
    for algo, table in per_algorithm.items():
        if algo not in algorithms:
            raise fail(f"[algorithm.{algo}]: not one of this campaign's algorithms ({', '.join(algorithms)})")
        if isinstance(table, dict) and "seeds" in table:
            table = dict(table)
            algorithm_seeds[algo] = _seeds(table.pop("seeds"), lambda m, a=algo: fail(f"[algorithm.{a}] {m}"))
        per_algorithm[algo] = _settings(table, f"[algorithm.{algo}]", env, fail)
    spec = CampaignSpec(path, name, env, episodes, seeds, algorithms, threads, models, settings, per_algorithm,
                        str(raw.get("description", "")), algorithm_seeds, sweep)  # fmt: skip
    for algo in algorithms:  # build every config once now, so a bad value fails before any run starts
        for value in variants(spec):
            try:
                _configs(spec, algo, value)
            except (TypeError, ValueError) as exc:
                raise fail(f"settings for {algo}: {exc}") from None
    return spec


def variants(spec: CampaignSpec) -> tuple:
    """The swept setting's values, or (None,) for a campaign without a sweep."""
    return spec.sweep[1] if spec.sweep else (None,)


def _string(value: object, key: str, fail) -> str:
    if not isinstance(value, str) or not value:
        raise fail(f"{key} must be a non-empty string, got {value!r}")
    return value


def _positive(value: object, key: str, fail) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise fail(f"{key} must be a positive integer, got {value!r}")
    return value


def _seeds(value: object, fail) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool) and value > 0:
        return tuple(range(value))
    ok = isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) for s in value)
    if not ok or min(value) < 0 or len(set(value)) != len(value):
        raise fail(f"seeds must be a count or a list of distinct non-negative integers, got {value!r}")
    return tuple(value)


def _names(value: object, key: str, known: tuple[str, ...] | None, fail) -> tuple[str, ...]:
    """A non-empty list of distinct names, each in ``known`` (any, when None)."""
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise fail(f"{key} must be a non-empty list of names, got {value!r}")
    for v in value:
        if known is not None and v not in known:
            raise fail(f"{key}: unknown name {v!r}; known: {', '.join(known)}")
    if len(set(value)) != len(value):
        raise fail(f"{key}: a name appears twice in {value!r}")
    return tuple(value)


def _algorithms(value: object, fail) -> tuple[str, ...]:
    """The spec's algorithms: known names, or ALGO@TAG for a model algorithm exploring with model KIND@TAG."""
    names = _names(value, "algorithms", None, fail)
    for name in names:
        try:
            get_algorithm(name)
        except ImgepError as exc:
            raise fail(f"algorithms: {exc}") from None
    return names


def _models(value: object, algorithms: tuple[str, ...], fail) -> dict[str, str]:
    if not isinstance(value, dict):
        raise fail("[models] must be a table")
    for kind, path in value.items():
        if kind.partition("@")[0] not in MODEL_KINDS:
            raise fail(f"[models]: unknown model {kind!r}; known: {', '.join(MODEL_KINDS)} (or KIND@TAG)")
        _string(path, f"[models] {kind}", fail)
    for algo in algorithms:
        kind = get_algorithm(algo).model
        if kind is not None and kind not in value:
            raise fail(f'{algo} needs a trained model: add {kind} = "FILE" under [models]')
    return dict(value)


def _sweep(value: object, env: str, fail) -> tuple[str, tuple] | None:
    """[sweep]: one setting and the list of its values (distinct scalars), or None."""
    if value is None:
        return None
    if not isinstance(value, dict) or len(value) != 1:
        raise fail("[sweep] must be a table of one setting and its list of values")
    (key, values), known = next(iter(value.items())), envs.settings(env) | EXPLORE_SETTINGS | RUN_SETTINGS
    if key not in known:
        raise fail(f"[sweep]: unknown key {key!r}; known: {', '.join(sorted(known))}")
    scalar = lambda v: isinstance(v, bool | int | float | str)  # noqa: E731
    if not isinstance(values, list) or not values or not all(map(scalar, values)) or len(set(values)) < len(values):
        raise fail(f"[sweep] {key} must be a non-empty list of distinct values, got {values!r}")
    return key, tuple(values)


def _settings(value: object, where: str, env: str, fail) -> dict:
    if not isinstance(value, dict):
        raise fail(f"{where} must be a table")
    known = envs.settings(env) | EXPLORE_SETTINGS | RUN_SETTINGS
    for key in value:
        if key not in known:
            raise fail(f"{where}: unknown key {key!r}; known: {', '.join(sorted(known))}")
    return dict(value)


def _configs(spec: CampaignSpec, algo: str, value: object = None) -> tuple[dict, ExploreConfig, dict]:
    """The resolved environment constants and explore config of one run (of the sweep's ``value``), and its
    run-level settings."""
    merged = {**spec.settings, **spec.per_algorithm.get(algo, {})}
    if spec.sweep:
        merged[spec.sweep[0]] = value
    algorithm = get_algorithm(algo)
    names = envs.settings(spec.env)
    env = asdict(envs.environment_class(spec.env).Config(**{k: v for k, v in merged.items() if k in names}))
    explore = algorithm.explore_config(spec.episodes, **{k: v for k, v in merged.items() if k in EXPLORE_SETTINGS})
    run = {k: v for k, v in merged.items() if k in RUN_SETTINGS - RARE_SETTINGS - CONTINUAL_SETTINGS}
    run["goal_sampler"] = goal_sampler_of(algo, run.get("goal_sampler"))
    if algorithm.goal_space in ("online", "continual"):
        run.setdefault("online_epochs", ONLINE_EPOCHS)
    elif "online_epochs" in run:
        raise ValueError(f"online_epochs applies to rge-online and rge-continual only, not {algo}")
    rare = {k: v for k, v in merged.items() if k in RARE_SETTINGS}
    if run["goal_sampler"] == "rare":
        run["rare"] = asdict(RareConfig(**rare))
    continual = {k: v for k, v in merged.items() if k in CONTINUAL_SETTINGS}
    if algorithm.goal_space == "continual":
        run["continual"] = asdict(ContinualConfig(**continual))
    elif continual and algo in spec.per_algorithm and set(continual) & set(spec.per_algorithm[algo]):
        raise ValueError(f"{sorted(continual)[0]} applies to rge-continual only, not {algo}")
    return env, explore, run


def resolve(root: Path, relative: str) -> str:
    """A [models] path under ``root``, normalised lexically (``root`` itself need not exist yet)."""
    return os.path.normpath(Path(root) / relative)


def model_for(spec: CampaignSpec, algo: str) -> str | None:
    """The [models] entry algorithm ``algo`` explores with, or None."""
    kind = get_algorithm(algo).model
    return None if kind is None else spec.models[kind]


def plan(spec: CampaignSpec, root: Path, fingerprints: dict[str, str] | None = None) -> list[RunTask]:
    """Every run of the campaign, in a fixed order (variant, algorithm, seed); runs live under root/runs."""
    fingerprints = fingerprints or {}
    tasks = []
    for value in variants(spec):
        for algo in spec.algorithms:
            env, explore, run = _configs(spec, algo, value)
            variant = str(value) if spec.sweep else envs.make_env(spec.env, env).variant
            model = model_for(spec, algo)
            model_path = resolve(root, model) if model else None
            for seed in spec.seeds_of(algo):
                out = Path(root) / "runs" / variant / algo / f"seed{seed:02d}"
                tasks.append(RunTask(spec.name, algo, variant, seed, str(out), spec.env, env, asdict(explore),
                                     model_path=model_path, model_fingerprint=fingerprints.get(model_path),
                                     threads=spec.threads, **run))  # fmt: skip
    return tasks
