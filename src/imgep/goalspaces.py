"""Goal spaces: how an outcome is encoded, and how the encoding splits into modules.

A goal space maps a batch of outcomes to encodings ``(N, G)``, once per episode; the meta-policy searches
nearest neighbours among encodings and the goal samplers draw goals in the same coordinates. A module is a
subset of the encoding's dimensions with its own goal sampler; a flat goal space has one module over all of
them. Learned goal spaces (VAE latents) implement the same contract.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from imgep.envs.base import Environment, Outcome
from imgep.errors import SettingError
from imgep.sampling import ClippedNormal, GoalSampler, KernelDensity, UniformBox


@dataclass(frozen=True)
class Module:
    """A named group of encoding dimensions and the sampler of goals in them."""

    name: str
    dims: tuple[int, ...]
    sampler: GoalSampler


class GoalSpace(Protocol):
    name: str
    dim: int
    modules: tuple[Module, ...]

    @property
    def fitted(self) -> bool:
        """False for a space still to be learned from the run's bootstrap (then ``fit`` is called)."""
        ...

    def encode(self, outcome: Outcome) -> np.ndarray:
        """(N,) outcomes -> (N, dim) float64 encodings."""
        ...

    def fit(self, outcome: Outcome, *, seed: int) -> None:
        """Learn the space from the bootstrap outcomes (only called when not ``fitted``)."""
        ...

    def encode_context(self, context: Outcome) -> np.ndarray:
        """(N,) contexts -> (N, C) context encodings (the contextual nearest neighbour's key prefix)."""
        ...

    def context_dim(self) -> int:
        """C, the width of ``encode_context``."""
        ...

    def start(self, codes: np.ndarray) -> None:
        """Exploration starts; ``codes`` (n, dim) are the encodings archived so far."""
        ...

    def describe(self) -> dict:
        """JSON-able description for the run record."""
        ...


class EngineeredGoalSpace:
    """The hand-designed goal space of RGE-EFR / MGE-EFR: the environment's engineered outcome fields, concatenated
    (Arm-2-Balls: s = (d_x, d_y, b_x, b_y) at the end of the episode). ``modular`` makes each of the environment's
    goal modules a module of its own; goals are uniform in each module's box."""

    fitted = True

    def __init__(self, env: Environment, *, modular: bool = False) -> None:
        self.env, self.fields, self.labels, dims, names = env, [], [], [], []
        shapes = {f.name: f.shape for f in env.outcome_fields}
        for module in env.engineered:
            start = len(self.labels)
            for name in module.fields:
                size = int(np.prod(shapes[name]))
                self.fields.append(name)
                self.labels.extend(f"{name}_{'xyzw'[i] if size <= 4 else i}" for i in range(size))
            dims.append(tuple(range(start, len(self.labels))))
            names.append(module.name)
        self.dim = len(self.labels)
        self.name = "efr-modular" if modular else "efr-flat"
        if modular:
            self.modules = tuple(
                Module(m.name, d, UniformBox(len(d), m.low, m.high)) for m, d in zip(env.engineered, dims, strict=True)
            )
        else:
            lows = [m.low for m, d in zip(env.engineered, dims, strict=True) for _ in d]
            highs = [m.high for m, d in zip(env.engineered, dims, strict=True) for _ in d]
            same = len(set(lows)) == len(set(highs)) == 1
            low, high = (lows[0], highs[0]) if same else (np.array(lows), np.array(highs))
            self.modules = (Module("+".join(names), tuple(range(self.dim)), UniformBox(self.dim, low, high)),)

    def encode(self, outcome: Outcome) -> np.ndarray:
        n, arrays = len(outcome), outcome.arrays
        return np.concatenate([arrays[name].reshape(n, -1) for name in self.fields], axis=1)

    def encode_context(self, context: Outcome) -> np.ndarray:
        """The context fields of the key, concatenated: (N, C); C = 0 for an environment with a constant start."""
        fields = self._context_fields()
        if not fields:
            return np.empty((len(context), 0))
        return np.concatenate([getattr(context, f.name).reshape(len(context), -1) for f in fields], axis=1)

    def context_dim(self) -> int:
        return sum(int(np.prod(f.shape)) for f in self._context_fields())

    def _context_fields(self) -> list:
        """The environment's ``engineered_context`` fields, or (when None) every float context field."""
        chosen = self.env.engineered_context
        if chosen is None:
            return [f for f in self.env.context_fields if np.dtype(f.dtype).kind == "f"]
        return [f for name in chosen for f in self.env.context_fields if f.name == name]

    def fit(self, outcome: Outcome, *, seed: int) -> None:
        raise TypeError("the engineered goal space is not learned")

    def start(self, codes: np.ndarray) -> None:
        pass

    def describe(self) -> dict:
        return {
            "name": self.name,
            "dim": self.dim,
            "labels": list(self.labels),
            "modules": [{"name": m.name, "dims": list(m.dims), "sampler": m.sampler.describe()} for m in self.modules],
        }


class LearnedGoalSpace:
    """A goal space learned from images (Algorithms 2 and 3): the encoding is the VAE posterior mean μ(o).

    The outcome is rendered as the agent sees it and encoded once per episode. Goals come from the prior N(0, I)
    clipped to ±``bound`` or, with ``sampler="kde"``, from a kernel density of the encodings available when
    exploration starts. ``modular`` sorts the latents by decreasing KL and makes consecutive pairs the modules;
    the encoding's columns are then stored in that sorted order (``latent_order``).

    Without a model the space is fitted on the run's own bootstrap observations (``fit``, the "Online" variant).
    """

    def __init__(
        self,
        env: Environment,
        model=None,
        *,
        modular: bool = False,
        sampler: str = "normal",
        bound: float = 2.5,
        train_config=None,
        name: str = "vae",
    ) -> None:
        if sampler not in ("normal", "kde"):
            raise SettingError("goal_sampler", sampler, "choose normal or kde")
        self.env, self.modular, self.sampler_kind, self.bound = env, modular, sampler, bound
        self.train_config, self.name = train_config, name
        self.model = None
        self.modules: tuple[Module, ...] = ()
        self.trained_on: int | None = None
        self.timings = {"render": 0.0, "encode": 0.0, "train": 0.0}
        if model is not None:
            self._use(model)

    @property
    def fitted(self) -> bool:
        return self.model is not None

    @property
    def dim(self) -> int:
        return self.model.latents if self.model is not None else self.train_config.latents

    def fit(self, outcome: Outcome, *, seed: int, progress=None) -> None:
        """Train the VAE on the observations of ``outcome`` (the bootstrap episodes), then use it."""
        from imgep.vae import train_vae

        images = self._observe(outcome)
        started = time.perf_counter()
        model = train_vae(images, self.train_config, seed=seed, progress=progress)
        self.timings["train"] += time.perf_counter() - started
        self.trained_on = len(images)
        self._use(model)

    def encode(self, outcome: Outcome) -> np.ndarray:
        images = self._observe(outcome)
        started = time.perf_counter()
        codes = self.model.encode(images)
        self.timings["encode"] += time.perf_counter() - started
        return codes[:, self.latent_order] if self.modular else codes

    def encode_context(self, context: Outcome) -> np.ndarray:
        """μ of the context's image field (N, dim); an environment whose context has no image cannot use it."""
        field = self._context_image()
        if not len(context):
            return np.empty((0, self.dim))
        codes = self.model.encode(getattr(context, field))
        return codes[:, self.latent_order] if self.modular else codes

    def context_dim(self) -> int:
        self._context_image()
        return self.dim

    def _context_image(self) -> str:
        images = [f.name for f in self.env.context_fields if f.dtype == "uint8" and len(f.shape) == 3]
        if not images:
            raise SettingError("contextual", True, f"a learned goal space encodes context images, and the context "
                               f"of {self.env.name} has none")  # fmt: skip
        return images[0]

    def start(self, codes: np.ndarray) -> None:
        """Exploration begins with these encodings (n, dim): the moment a KDE goal sampler is fitted."""
        if self.sampler_kind == "kde":
            self.modules = tuple(
                Module(m.name, m.dims, _fit_kde(codes[:, list(m.dims)], self.bound, m.name)) for m in self.modules
            )

    def describe(self) -> dict:
        return {
            "name": self.name,
            "dim": self.dim,
            "model": self.model.describe() if self.model is not None else None,
            "trained_on_bootstrap": self.trained_on,
            "latent_order": self.latent_order.tolist() if self.modular else None,
            "modules": [{"name": m.name, "dims": list(m.dims), "sampler": m.sampler.describe()} for m in self.modules],
        }

    def _observe(self, outcome: Outcome) -> np.ndarray:
        started = time.perf_counter()
        images = self.env.observe(outcome)
        self.timings["render"] += time.perf_counter() - started
        return images

    def _use(self, model) -> None:
        self.model = model
        latents = model.latents
        self.latent_order = np.argsort(-np.asarray(model.training["kl_per_latent"], dtype=np.float64), kind="stable")
        if self.modular:
            pairs = [tuple(range(i, min(i + 2, latents))) for i in range(0, latents, 2)]
            names = [f"latents {'+'.join(str(self.latent_order[d]) for d in dims)}" for dims in pairs]
            self.modules = tuple(
                Module(n, d, ClippedNormal(len(d), self.bound)) for n, d in zip(names, pairs, strict=True)
            )
        else:
            self.modules = (Module("all latents", tuple(range(latents)), ClippedNormal(latents, self.bound)),)


def _fit_kde(codes: np.ndarray, bound: float, module: str) -> KernelDensity:
    try:
        return KernelDensity(codes, bound)
    except np.linalg.LinAlgError:
        raise SettingError("goal_sampler", "kde", f"the encodings of module '{module}' are degenerate") from None
