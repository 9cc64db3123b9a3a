"""Goal spaces: how an outcome is encoded, and how the encoding splits into modules.

A goal space maps a batch of outcomes to encodings ``(N, G)``, once per episode; the meta-policy searches
nearest neighbours among encodings and the goal samplers draw goals in the same coordinates. A module is a
subset of the encoding's dimensions with its own goal sampler; a flat goal space has one module over all of
them. Learned goal spaces (VAE latents) implement the same contract; ``check_goal_space`` tests any goal space
against it through its public methods only. Which algorithm explores in which goal space is said in
``imgep.algorithms`` (its ``GOAL_SPACES``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from imgep.contract import Environment, Outcome
from imgep.errors import ImgepError, SettingError
from imgep.fileio import fingerprint_images
from imgep.sampling import ClippedNormal, GoalSampler, KernelDensity, RareConfig, RareGoals, UniformBox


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
    goal modules a module of its own; goals are uniform in each module's box, or with ``sampler="rare"`` biased
    toward the rarely reached outcomes in it (``RareGoals``, from the start of exploration)."""

    fitted = True

    def __init__(
        self, env: Environment, *, modular: bool = False, sampler: str = "normal", rare: RareConfig | None = None
    ) -> None:
        if sampler not in ("normal", "rare"):
            raise SettingError("goal_sampler", sampler, "the engineered goal space samples normal (its uniform box) "
                               "or rare goals")  # fmt: skip
        self.sampler_kind, self.rare = sampler, rare or RareConfig()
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
        """Exploration begins with these encodings (n, dim): rarity-biased samplers are fitted on them."""
        if self.sampler_kind == "rare":
            self.modules = _rare_modules(self.modules, codes, self.rare)

    def describe(self) -> dict:
        return {
            "name": self.name,
            "dim": self.dim,
            "labels": list(self.labels),
            "modules": [{"name": m.name, "dims": list(m.dims), "sampler": m.sampler.describe()} for m in self.modules],
        }


class StoredModelError(ImgepError):
    """A model a run kept that is not the training it stands for (other images, seed or starting model)."""


class LearnedGoalSpace:
    """A goal space learned from images (Algorithms 2 and 3): the encoding is the VAE posterior mean μ(o).

    The outcome is rendered as the agent sees it and encoded once per episode. Goals come from the prior N(0, I)
    clipped to ±``bound`` or, with ``sampler="kde"``, from a kernel density of the encodings available when
    exploration starts, or with ``sampler="rare"`` from the archive's density raised to a negative power, refitted as
    it grows (``RareGoals``). ``modular`` sorts the latents by decreasing KL and makes consecutive pairs the modules;
    the encoding's columns are then stored in that sorted order (``latent_order``).

    Without a model the space is fitted on the run's own bootstrap observations (``fit``, the "Online" variant); a
    model in ``stored`` (the models a run kept, by the episode they were trained at) is used instead of training it
    again, once checked to be that training's.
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
        rare: RareConfig | None = None,
        stored: dict[int, object] | None = None,
    ) -> None:
        if sampler not in SAMPLERS:
            raise SettingError("goal_sampler", sampler, f"choose {', '.join(SAMPLERS)}")
        self.env, self.modular, self.sampler_kind, self.bound = env, modular, sampler, bound
        self.rare = rare or RareConfig()
        self.train_config, self.name = train_config, name
        self.stored = dict(stored or {})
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
        model = self.stored.get(len(images))
        if model is None:
            model = train_vae(images, self.train_config, seed=seed, progress=progress)
        elif (model.training.get("images_sha256"), model.training.get("seed")) != (fingerprint_images(images), seed):
            raise StoredModelError(f"the stored model of the bootstrap ({len(images)} episodes) was trained on other "
                                   "images or with another seed than this run's")  # fmt: skip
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
        """Exploration begins with these encodings (n, dim): the moment a KDE or rarity-biased sampler is fitted."""
        if self.sampler_kind == "kde":
            self.modules = tuple(
                Module(m.name, m.dims, _fit_kde(codes[:, list(m.dims)], self.bound, m.name)) for m in self.modules
            )
        elif self.sampler_kind == "rare":
            bounded = tuple(Module(m.name, m.dims, UniformBox(len(m.dims), -self.bound, self.bound))
                            for m in self.modules)  # fmt: skip
            self.modules = _rare_modules(bounded, codes, self.rare)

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


SAMPLERS = ("normal", "kde", "rare")  # a learned space's goal samplers: its prior, a KDE, rarity-biased


def _rare_modules(modules: tuple[Module, ...], codes: np.ndarray, config: RareConfig) -> tuple[Module, ...]:
    """Each module's sampler replaced by a ``RareGoals`` in its box (the uniform sampler's bounds), fitted on the
    encodings (n, dim) archived so far."""
    out = []
    for m in modules:
        sampler = RareGoals(len(m.dims), m.sampler.low, m.sampler.high, config)
        sampler.fit(np.ascontiguousarray(codes[:, list(m.dims)].T))
        out.append(Module(m.name, m.dims, sampler))
    return tuple(out)


def _fit_kde(codes: np.ndarray, bound: float, module: str) -> KernelDensity:
    try:
        return KernelDensity(codes, bound)
    except np.linalg.LinAlgError:
        raise SettingError("goal_sampler", "kde", f"the encodings of module '{module}' are degenerate") from None


# ----------------------------------------------------------------------------------------------------------
# the check
# ----------------------------------------------------------------------------------------------------------
class GoalSpaceError(ImgepError):
    """A goal space breaking a promise of the GoalSpace protocol; the message names the goal space and the promise."""


_GOALS_PER_MODULE = 64
_BATCH_ATOL = 1e-5  # a learned encoder's floats may depend on the batch (imgep.vae: test_encode_is_batch_consistent)


def check_goal_space(goal_space: GoalSpace, env: Environment, *, n: int = 32, seed: int = 0) -> None:
    """Raise GoalSpaceError naming the first broken promise of ``goal_space`` (a fresh instance: it is fitted when
    not ``fitted``, then started), through its public methods only, on ``n`` episodes of ``env`` (random parameters
    from ``seed``): its dimensions and modules, its encodings (N, dim), its goals, its context encodings (unless it
    refuses the environment's context with a SettingError) and its description."""
    who = f"goal space {getattr(goal_space, 'name', None)!r} ({type(goal_space).__name__})"
    _require(isinstance(goal_space.name, str) and bool(goal_space.name), f"{who}: name must be a non-empty string")
    outcome = env.seed(seed).rollout(np.random.default_rng(seed).uniform(-1.0, 1.0, (n, env.n_params)))
    dim = goal_space.dim
    _require(_is_count(dim), f"{who}: dim must be a positive integer, got {dim!r}")
    if not goal_space.fitted:
        goal_space.fit(outcome, seed=seed)
        _require(goal_space.fitted is True, f"{who}: fitted is still {goal_space.fitted!r} after fit()")
        _require(goal_space.dim == dim, f"{who}: dim changed from {dim} to {goal_space.dim} in fit()")
    _check_modules(goal_space, who)
    codes = _check_encode(goal_space, who, outcome)
    goal_space.start(codes)
    _check_modules(goal_space, who)  # start may replace the samplers (a KDE is fitted then)
    _check_goals(goal_space, who, seed)
    _check_context(goal_space, env, who)
    _check_describe(goal_space, who)


def _check_modules(space: GoalSpace, who: str) -> None:
    """Modules: a non-empty tuple of distinctly named modules whose dims partition range(dim), each with a sampler
    drawing goals of its width."""
    modules = space.modules
    _require(isinstance(modules, tuple) and len(modules) > 0, f"{who}: modules must be a non-empty tuple")
    names = [m.name for m in modules]
    _require(len(set(names)) == len(names), f"{who}: module names {names} are not distinct")
    dims = [list(m.dims) for m in modules]
    flat = sorted(d for m in dims for d in m)
    partition = all(m for m in dims) and flat == list(range(space.dim))
    _require(partition, f"{who}: the modules' dims {dims} do not partition the {space.dim} dimensions")
    for m in modules:
        _require(m.sampler.dim == len(m.dims), f"{who}: module {m.name!r} has {len(m.dims)} dims, its sampler "
                 f"draws {m.sampler.dim}")  # fmt: skip


def _check_encode(space: GoalSpace, who: str, outcome: Outcome) -> np.ndarray:
    """encode: (N, dim) float64, finite, the same twice, and (to _BATCH_ATOL) the same for an outcome alone."""
    n, dim = len(outcome), space.dim
    codes = space.encode(outcome)
    _require(_is_array(codes, (n, dim), np.float64), f"{who}: encode gave {_shape_of(codes)}, expected ({n}, {dim}) "
             "float64")  # fmt: skip
    _require(bool(np.isfinite(codes).all()), f"{who}: encode gave non-finite values")
    _require(np.array_equal(space.encode(outcome), codes), f"{who}: encode is not deterministic: the same outcomes "
             "encode differently")  # fmt: skip
    alone = space.encode(outcome.take(slice(n - 1, n)))
    same = _is_array(alone, (1, dim), np.float64) and np.allclose(alone, codes[-1:], rtol=0, atol=_BATCH_ATOL)
    _require(same, f"{who}: an outcome encodes differently alone and in a batch (beyond {_BATCH_ATOL})")
    return codes


def _check_goals(space: GoalSpace, who: str, seed: int) -> None:
    """Each module's goals: (len(dims),) finite floats, one per generator state, within the sampler's declared
    bounds ("low"/"high" or "bound" in its description)."""
    for index, module in enumerate(space.modules):
        what = f"{who}: module {module.name!r}"
        described = module.sampler.describe()
        _require(isinstance(described, dict), f"{what}: its sampler's describe() must be a dict")
        low, high = _declared_bounds(described)
        for i in range(_GOALS_PER_MODULE):
            goal = module.sampler.sample(np.random.default_rng([seed, index, i]))
            _require(_is_array(goal, (len(module.dims),), np.float64), f"{what}: sampled {_shape_of(goal)}, "
                     f"expected ({len(module.dims)},) float64")  # fmt: skip
            _require(bool(np.isfinite(goal).all()), f"{what}: sampled a non-finite goal {goal.tolist()}")
            inside = bool(np.all(goal >= low) and np.all(goal <= high))
            _require(inside, f"{what}: goal {goal.tolist()} is outside the declared bounds [{low}, {high}]")
            again = module.sampler.sample(np.random.default_rng([seed, index, i]))
            _require(np.array_equal(again, goal), f"{what}: one generator state samples different goals")


def _declared_bounds(described: dict) -> tuple[np.ndarray | float, np.ndarray | float]:
    """(low, high) a sampler's description declares: its "low" and "high", ±"bound", or unbounded."""
    if "low" in described and "high" in described:
        return np.asarray(described["low"], dtype=np.float64), np.asarray(described["high"], dtype=np.float64)
    if "bound" in described:
        return -float(described["bound"]), float(described["bound"])
    return -np.inf, np.inf


def _check_context(space: GoalSpace, env: Environment, who: str) -> None:
    """encode_context of the environment's next context: (len(context), context_dim()) finite floats."""
    try:
        width = space.context_dim()
    except SettingError:
        return  # the space refuses this environment's context (a learned space without a context image)
    _require(_is_count(width) or width == 0, f"{who}: context_dim() must be an integer >= 0, got {width!r}")
    context = env.context()
    codes = space.encode_context(context)
    expected = (len(context), width)
    _require(_is_array(codes, expected, None), f"{who}: encode_context gave {_shape_of(codes)}, expected {expected}")
    _require(codes.dtype.kind == "f" and bool(np.isfinite(codes).all()), f"{who}: encode_context gave non-finite or "
             f"non-float values ({codes.dtype})")  # fmt: skip


def _check_describe(space: GoalSpace, who: str) -> None:
    described = space.describe()
    _require(isinstance(described, dict), f"{who}: describe() must be a dict, got {type(described).__name__}")
    try:
        json.dumps(described, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise GoalSpaceError(f"{who}: describe() is not JSON-able ({exc})") from None


def _is_count(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value > 0


def _is_array(value: object, shape: tuple[int, ...], dtype: type | None) -> bool:
    ok = isinstance(value, np.ndarray) and value.shape == shape
    return ok and (dtype is None or value.dtype == dtype)


def _shape_of(value: object) -> str:
    return f"{value.shape} {value.dtype}" if isinstance(value, np.ndarray) else type(value).__name__


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise GoalSpaceError(message)
