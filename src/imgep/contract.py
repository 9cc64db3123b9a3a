"""The environment contract: what the explorer, the goal spaces, the run format and the metrics may rely on, and
``check_env``, which tests an environment against it through its public methods only. It imports no simulator.

An environment turns N parameter vectors (N, P) in [-1, 1] into N outcomes, one episode each, in order:

- ``outcome_fields``: the named per-episode arrays it reports (true state, end effector, ...), each
  (N, *shape) of a fixed dtype; ``evaluated`` names the (N, 2) field coverage is measured on, and
  ``evaluated_bounds`` (low, high) the square [low, high]² the coverage grid is laid over.
- ``context_fields``: what the world looks like before an episode, read with ``context()`` before it and reported
  again in its outcome; empty when every episode starts from the same state (the start is then in the config).
- ``observe(outcome)``: the agent's images of outcomes, (N, *observation_shape) uint8.
- ``engineered``: the hand-designed goal space, as modules of outcome fields (the flat space concatenates them);
  ``engineered_context`` the context fields its contextual key starts with (None: every float context field).
- Randomness is the environment's own: ``seed(seed)`` starts its stream, and episode i of a run depends only on
  the seed, i and (for a ``stateful`` world) the episodes before it, never on how ``rollout`` calls are batched.
  ``seed(seed, after=done)`` resumes the stream after the recorded episodes ``done``, so a resumed run continues
  exactly as an uninterrupted one. Stateless environments may vectorise ``rollout``; stateful ones run the
  episodes one after another.
- ``rerun(params, previous)``: run again parameters that produced ``previous``; an environment whose outcome
  partly depends on the parameters alone may reuse that part (it must equal what ``rollout`` would give).
- ``close()``: release what the environment holds (a serial port, a camera, torque on the motors); idempotent.
- ``describe()``: the environment's facts for a run's provenance (JSON-able), beyond its config.
- ``observation_dataset(n, seed)`` (optional): the images a goal space for this environment is trained on.

``config`` is a frozen dataclass of every constant; its fields are the environment's settings.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from imgep.errors import ImgepError


@dataclass(frozen=True)
class Field:
    """One per-episode array: its name, trailing shape, storage dtype and meaning."""

    name: str
    shape: tuple[int, ...]
    dtype: str = "float64"
    doc: str = ""
    missing: bool = False  # NaN marks a value a sensor could not measure (a ball the camera did not find)


@dataclass(frozen=True)
class GoalModule:
    """A module of the engineered goal space: outcome fields concatenated, goals uniform in [low, high]^d."""

    name: str
    fields: tuple[str, ...]
    low: float = -1.0
    high: float = 1.0


class Outcome:
    """The results of N episodes: one array (N, ...) per field, read as attributes (``outcome.ball``)."""

    __slots__ = ("arrays", "_n")

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        """``arrays``: field name -> (N, ...) array, all of one length N (check_env checks environments keep it)."""
        self.arrays = arrays
        self._n = next(iter(arrays.values())).shape[0] if arrays else 0

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self.arrays[name]
        except KeyError:
            raise AttributeError(f"outcome has no field {name!r} (fields: {', '.join(self.arrays)})") from None

    def __len__(self) -> int:
        return self._n

    def take(self, rows: slice | np.ndarray) -> Outcome:
        """The outcomes of ``rows``, copied."""
        return Outcome({k: a[rows].copy() for k, a in self.arrays.items()})

    @staticmethod
    def concat(parts: Sequence[Outcome]) -> Outcome:
        return Outcome({k: np.concatenate([p.arrays[k] for p in parts]) for k in parts[0].arrays})


class Environment(ABC):
    """Base of every environment; subclasses set the class attributes and implement the abstract methods."""

    name: ClassVar[str]
    Config: ClassVar[type]
    outcome_fields: ClassVar[tuple[Field, ...]]
    context_fields: tuple[Field, ...] = ()
    evaluated: ClassVar[str]
    evaluated_bounds: ClassVar[tuple[float, float]] = (-1.0, 1.0)
    engineered: ClassVar[tuple[GoalModule, ...]]
    engineered_context: ClassVar[tuple[str, ...] | None] = None
    observation_shape: ClassVar[tuple[int, ...] | None] = (64, 64, 3)
    stateful: ClassVar[bool] = False

    def __init__(self, config: object | None = None, **overrides: object) -> None:
        base = config if config is not None else self.Config()
        self.config = dataclasses.replace(base, **overrides) if overrides else base

    @property
    @abstractmethod
    def n_params(self) -> int:
        """P, the length of a parameter vector."""

    @abstractmethod
    def seed(self, seed: int | np.random.SeedSequence, *, after: Outcome | None = None) -> Environment:
        """Start the random stream from ``seed`` (resuming after the episodes ``after``); returns self."""

    @abstractmethod
    def rollout(self, params: np.ndarray) -> Outcome:
        """Run (N, P) parameters as the next N episodes, in order."""

    def rerun(self, params: np.ndarray, previous: Outcome) -> Outcome:
        """Run again the (k, P) parameters that produced ``previous`` (k episodes, read only), as the next k."""
        return self.rollout(params)

    def context(self) -> Outcome:
        """The world before the next episode: one row of ``context_fields`` (no fields for a constant start)."""
        return Outcome({})

    @abstractmethod
    def observe(self, outcome: Outcome) -> np.ndarray:
        """The agent's observations of ``outcome``, (N, *observation_shape) uint8."""

    def observation_dataset(self, n: int, seed: int) -> tuple[str, dict[str, np.ndarray]] | None:
        """The images to train this environment's goal space on, or None: (kind, {"images": (n, *observation_shape)
        uint8, and what they show, for verification only})."""
        return None

    def summary(self, outcome: Outcome) -> dict:
        """Environment-specific statistics of a whole run's outcomes for its record (JSON-able)."""
        return {}

    @property
    def variant(self) -> str:
        """What tells this configuration's runs apart in a campaign's results (Arm-2-Balls: its controller); the
        environment's name by default."""
        return self.name

    def describe(self) -> dict:
        """Facts of this environment a run records beside its config (JSON-able): none by default."""
        return {}

    def close(self) -> None:  # noqa: B027 (optional, like describe: most environments hold nothing)
        """Release what the environment holds; safe to call more than once. Nothing to release by default."""

    def empty_outcome(self, n: int) -> Outcome:
        """An outcome of n episodes with every field allocated (uninitialised)."""
        return Outcome({f.name: np.empty((n, *f.shape), dtype=f.dtype) for f in self.outcome_fields})


class ContractError(ImgepError):
    """An environment that breaks a promise of the contract; the message names the environment and the promise."""


def check_env(env: Environment, *, n: int = 24, seed: int = 0) -> None:
    """Raise ContractError naming the first broken promise of ``env`` (a fresh, default-configured instance)."""
    name = type(env).__name__
    _require(env.n_params > 0, f"{name}: n_params must be positive")
    params = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, env.n_params))
    contexts = [env.seed(seed).context()]
    first = env.rollout(params[:1])
    contexts.append(env.context())
    whole = Outcome.concat([first, env.rollout(params[1:])])
    _check_fields(name, whole, (*env.outcome_fields, *env.context_fields), n)
    for row, context in enumerate(contexts):
        _check_fields(f"{name} context", context, env.context_fields, 1)
        for field in env.context_fields:
            same = np.array_equal(getattr(context, field.name)[0], getattr(whole, field.name)[row])
            _require(same, f"{name}: context() before episode {row} differs from the {field.name} its outcome reports")
    _check_determinism(env, name, params, whole, seed)
    _check_declarations(env, name)
    if env.observation_shape is not None:
        images = env.observe(whole)
        _require(
            images.shape == (n, *env.observation_shape) and images.dtype == np.uint8,
            f"{name}: observations {images.shape} {images.dtype}, expected {(n, *env.observation_shape)} uint8",
        )
    _require(isinstance(env.summary(whole), dict), f"{name}: summary must be a dict")
    _require(isinstance(env.describe(), dict), f"{name}: describe must be a dict")
    env.close()
    env.close()  # idempotent


def _check_determinism(env: Environment, name: str, params: np.ndarray, whole: Outcome, seed: int) -> None:
    """One seed gives the same episodes however they are batched, resumed after k, or rerun."""
    fresh = lambda: type(env)(env.config).seed(seed)  # noqa: E731
    again = fresh().rollout(params)
    for field in (*env.outcome_fields, *env.context_fields):
        same = np.array_equal(getattr(whole, field.name), getattr(again, field.name), equal_nan=True)
        _require(same, f"{name}: {field.name} differs between one seed's runs batched differently")
    k = len(params) // 2
    resumed = type(env)(env.config).seed(seed, after=whole.take(slice(0, k))).rollout(params[k:])
    for field in env.outcome_fields:
        same = np.array_equal(getattr(resumed, field.name), getattr(whole, field.name)[k:], equal_nan=True)
        _require(same, f"{name}: {field.name} after seed(after=first {k} episodes) differs from the uninterrupted run")
    replayed = fresh()
    replayed.rollout(params[:k])
    rerun = replayed.rerun(params[:1], whole.take(slice(0, 1)))
    _check_fields(f"{name} rerun", rerun, env.outcome_fields, 1)


def _check_declarations(env: Environment, name: str) -> None:
    """The evaluated field, its bounds and the engineered modules name what the environment reports."""
    evaluated = {f.name: f for f in env.outcome_fields}.get(env.evaluated)
    _require(evaluated is not None and evaluated.shape == (2,), f"{name}: evaluated field must be an outcome (N, 2)")
    low, high = env.evaluated_bounds
    _require(
        bool(np.isfinite([low, high]).all()) and low < high,
        f"{name}: evaluated_bounds must be finite (low, high) with low < high, got {env.evaluated_bounds}",
    )
    for module in env.engineered:
        for field in module.fields:
            _require(field in {f.name for f in env.outcome_fields}, f"{name}: goal module {module.name}: no {field}")


def _check_fields(name: str, outcome: Outcome, fields, n: int) -> None:
    _require(len(outcome) == (n if fields else 0), f"{name}: {len(outcome)} rows, expected {n}")
    for field in fields:
        value = getattr(outcome, field.name)
        _require(value.shape == (n, *field.shape), f"{name}: {field.name} has shape {value.shape}")
        _require(np.can_cast(value.dtype, field.dtype, "same_kind"), f"{name}: {field.name} is {value.dtype}")
        if value.dtype.kind == "f":
            finite = np.isfinite(value) | (field.missing & np.isnan(value))
            _require(bool(finite.all()), f"{name}: {field.name} has non-finite values")


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ContractError(message)
