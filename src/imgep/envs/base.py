"""The environment contract: what the explorer, the goal spaces, the run format and the metrics may rely on.

An environment turns N parameter vectors (N, P) in [-1, 1] into N outcomes, one episode each, in order:

- ``outcome_fields``: the named per-episode arrays it reports (true state, end effector, ...), each
  (N, *shape) of a fixed dtype; ``evaluated`` names the (N, 2) field coverage is measured on.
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

``config`` is a frozen dataclass of every constant; its fields are the environment's settings.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np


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

    def summary(self, outcome: Outcome) -> dict:
        """Environment-specific statistics of a whole run's outcomes for its record (JSON-able)."""
        return {}

    def empty_outcome(self, n: int) -> Outcome:
        """An outcome of n episodes with every field allocated (uninitialised)."""
        return Outcome({f.name: np.empty((n, *f.shape), dtype=f.dtype) for f in self.outcome_fields})
