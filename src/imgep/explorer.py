"""The explorer: an IMGEP driven by ask/tell (Algorithms 1 and 3), with a loop for environments it steps itself.

``ask(context)`` returns the next proposal (parameters, phase, goal, module); ``tell(outcome)`` records what the
episodes reached, for all of the proposal or for its first episodes (the next ``ask`` then returns the rest).
``run()`` is the loop over them for an environment the package steps, and ``replay(arrays)`` rebuilds the state
after recorded episodes, so that a resumed run continues exactly as an uninterrupted one.

After a random bootstrap, one of two schedules (spec section 3):

- ``block`` (simulation): each block picks a module by learning progress, samples one goal, finds the archived
  episode nearest to it, runs ``n_explore`` noisy perturbations of its parameters together, then ``n_exploit``
  noise-free episodes with the nearest neighbour on the updated archive, and updates the module's interest with
  what the last exploit episode reached.
- ``episode`` (robot): each episode is random with probability ``random_episodes``; otherwise a module is chosen
  by learning progress, and the episode exploits (no noise, and updates the interest) with probability
  ``exploit_probability`` or when the module's interest is 0, and explores otherwise.

With ``contextual`` (episode schedule only) the nearest-neighbour key is [context encoding, outcome encoding] and
the query is [current context encoding, goal]. RPE is the bootstrap alone: every episode is random.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np

from imgep.envs.base import Environment, Outcome
from imgep.errors import ImgepError, check_settings
from imgep.goalspaces import GoalSpace
from imgep.history import History
from imgep.metapolicy import NearestNeighbourPolicy
from imgep.sampling import ModuleChooser

SCHEDULES = ("block", "episode")
PHASES = {"block": ("bootstrap", "explore", "exploit"), "episode": ("bootstrap", "explore", "exploit", "random")}
PROGRESS_EVERY = 1000  # episodes between progress reports
_NOTHING = object()


@dataclass(frozen=True)
class ExploreConfig:
    """Budget and meta-policy settings; defaults are the authors' simulated campaign (spec section 3.1)."""

    episodes: int = 10_000  # the whole budget, bootstrap included
    bootstrap: int = 100
    noise: float = 0.05  # σ of the Gaussian perturbation, in parameter units
    n_explore: int = 4
    n_exploit: int = 1
    module_epsilon: float = 0.1
    interest_window: int = 1000
    interest_init: float = 1e-5
    competence_max: float = 2.0
    chunk: int = 4096  # random episodes proposed at once
    schedule: str = "block"
    random_episodes: float = 0.1  # episode schedule: probability of a random episode after the bootstrap
    exploit_probability: float = 0.2  # episode schedule
    contextual: bool = False  # nearest neighbour on [context, outcome] (episode schedule)

    def __post_init__(self) -> None:
        check_settings(
            {
                "episodes": (self.episodes > 0, "must be a positive integer"),
                "bootstrap": (0 <= self.bootstrap <= self.episodes, f"must lie in [0, episodes = {self.episodes}]"),
                "noise": (self.noise >= 0, "must be >= 0"),
                "n_explore": (self.n_explore >= 0, "must be >= 0"),
                "n_exploit": (self.n_exploit >= 0 and self.n_explore + self.n_exploit > 0,
                              f"must be >= 0, and > 0 with n_explore = {self.n_explore}"),
                "module_epsilon": (0 <= self.module_epsilon <= 1, "must lie in [0, 1]"),
                "interest_window": (self.interest_window > 0, "must be a positive integer"),
                "chunk": (self.chunk > 0, "must be a positive integer"),
                "schedule": (self.schedule in SCHEDULES, f"choose one of {', '.join(SCHEDULES)}"),
                "random_episodes": (0 <= self.random_episodes <= 1, "must lie in [0, 1]"),
                "exploit_probability": (0 <= self.exploit_probability <= 1, "must lie in [0, 1]"),
                "contextual": (not self.contextual or self.schedule == "episode", "needs the episode schedule"),
            },
            self,
        )  # fmt: skip


@dataclass(slots=True)
class Proposal:
    """k episodes the explorer asks for, all with the same labels."""

    params: np.ndarray  # (k, P)
    phase: str
    goal: np.ndarray | None = None  # (d,) in the module's dimensions ``dims`` of the goal space
    dims: tuple[int, ...] = ()
    module: int = -1
    repeats: int | None = None  # the archived episode whose parameters these exactly are (for Environment.rerun)
    context_code: np.ndarray | None = None  # (C,) the encoding of the context it was proposed in (contextual runs)

    def __len__(self) -> int:
        return len(self.params)

    def rest(self, k: int) -> Proposal:
        """The proposal without its first k episodes."""
        return replace(self, params=self.params[k:])


class ResumeError(ImgepError):
    """Recorded episodes that this explorer (seed, settings, goal space) would not have proposed."""


class Explorer:
    """One run of ``config.episodes`` episodes on ``env`` (its declared fields; ``run`` also steps it)."""

    def __init__(self, env: Environment, goal_space: GoalSpace | None, config: ExploreConfig, seed: int) -> None:
        self.env, self.goal_space, self.config, self.seed = env, goal_space, config, seed
        policy_seq, self.env_seed, model_seq = np.random.SeedSequence(seed).spawn(3)
        self.rng = np.random.default_rng(policy_seq)
        self.model_seed = int(model_seq.generate_state(1)[0])  # seeds a goal space trained during the run
        dim = goal_space.dim if goal_space is not None else 0
        self.context_dim = goal_space.context_dim() if goal_space is not None and config.contextual else 0
        self.phases = PHASES[config.schedule]
        self.history = History(
            config.episodes,
            env.n_params,
            dim,
            outcome_fields=env.outcome_fields,
            phases=self.phases,
            context_fields=env.context_fields,
            context_dim=self.context_dim,
        )
        self.policy = NearestNeighbourPolicy(capacity=config.episodes, n_params=env.n_params,
                                             dim=self.context_dim + dim, noise=config.noise)  # fmt: skip
        self.timings = {"rollout": 0.0, "encode": 0.0, "nearest": 0.0}
        self.chooser: ModuleChooser | None = None  # built once the goal space's modules are known
        self._steps = self._schedule()
        self._pending: Proposal | None = None
        self._parts: list[tuple[Outcome, np.ndarray | None]] = []  # what was told so far of the pending proposal
        self._start = 0  # its first row
        self._result: object = _NOTHING  # codes of the last completed proposal, not yet given to the schedule
        self._context: Outcome | None = None

    @property
    def done(self) -> bool:
        return self.history.size >= self.config.episodes

    # ------------------------------------------------------------------------------------------------------
    # ask / tell
    # ------------------------------------------------------------------------------------------------------
    def ask(self, context: Outcome | None = None) -> Proposal:
        """The next proposal; ``context`` (one row) is the world before it, needed by contextual runs."""
        if self.done:
            raise RuntimeError(f"the budget of {self.config.episodes} episodes is spent")
        if self._pending is None:
            if self.config.contextual and context is None:
                raise ValueError("a contextual explorer needs the current context to propose an episode")
            self._context = context
            result, self._result = self._result, _NOTHING
            self._pending = next(self._steps) if result is _NOTHING else self._steps.send(result)
        return self._pending

    def tell(self, outcome: Outcome, codes: np.ndarray | None = None) -> None:
        """Record the outcomes of the first k = len(outcome) episodes of the pending proposal.

        ``codes`` (k, G) are their encodings when already known (a replayed log). The episodes of a proposal are
        encoded together once it is complete, as one batch whatever pieces they were told in: a learned
        encoder's floats may depend on the batch, and a resumed run must encode exactly as the uninterrupted one.
        """
        p, k = self._pending, len(outcome)
        n = 0 if p is None else p.params.shape[0]
        if not 0 < k <= n:
            raise ValueError(f"tell: {k} outcomes for a pending proposal of {n}")
        if not self._parts:
            self._start = self.history.size
        self.history.record(p.params[:k], outcome, None, phase=p.phase, goal=p.goal, dims=p.dims, module=p.module,
                            context_code=p.context_code)  # fmt: skip
        self._parts.append((outcome, codes))
        if k < n:
            self._pending = p.rest(k)
            return
        rows = slice(self._start, self.history.size)
        codes = self._encode(self._parts) if self.goal_space is not None else None
        self._parts, self._pending = [], None
        if codes is not None:
            self.history.encoding[rows] = codes
            self.policy.add(self.history.params[rows], self._key(codes, p.context_code))
        self._result = codes
        if self.done:  # the schedule takes in the last result (the final interest update), then ends
            try:
                self._steps.send(codes)
            except StopIteration:
                return
            raise RuntimeError("the schedule proposed episodes beyond the budget")

    def _encode(self, parts: list[tuple[Outcome, np.ndarray | None]]) -> np.ndarray | None:
        """Encodings (k, G) of a complete proposal's outcomes; None while the goal space is still to be fitted."""
        if not self.goal_space.fitted:
            return None
        if len(parts) == 1:
            outcome, codes = parts[0]
            if codes is not None:
                return codes
        elif all(codes is not None for _, codes in parts):
            return np.concatenate([codes for _, codes in parts])
        else:
            outcome = Outcome.concat([outcome for outcome, _ in parts])
        started = time.perf_counter()
        codes = self.goal_space.encode(outcome)
        self.timings["encode"] += time.perf_counter() - started
        return codes

    # ------------------------------------------------------------------------------------------------------
    # the loop and the replay
    # ------------------------------------------------------------------------------------------------------
    def run(self, progress: Callable[[int], None] | None = None) -> History:
        """Step ``env`` through the rest of the budget; ``progress(n_done)`` is called now and then."""
        env = self.env
        done = self.history.outcome(slice(0, self.history.size)) if self.history.size else None
        env.seed(self.env_seed, after=done)
        reported, contextual, timings = self.history.size, self.config.contextual, self.timings
        while not self.done:
            p = self.ask(env.context() if contextual else None)
            started = time.perf_counter()
            if p.repeats is None:
                outcome = env.rollout(p.params)
            else:
                outcome = env.rerun(p.params, self.history.outcome(slice(p.repeats, p.repeats + 1), copy=False))
            timings["rollout"] += time.perf_counter() - started
            self.tell(outcome)
            if progress and (p.phase == "bootstrap" or self.history.size - reported >= PROGRESS_EVERY):
                reported = self.history.size
                progress(reported)
        if progress:
            progress(self.history.size)
        return self.history

    def replay(self, arrays: dict[str, np.ndarray]) -> None:
        """Rebuild the state after recorded episodes (history arrays) by passing them through ask and tell.

        Each recorded episode must be what this explorer proposes at that point (same seed, settings and goal
        space); the first one that is not raises ResumeError naming it.
        """
        n = len(arrays["params"])
        if n > self.config.episodes:
            raise ResumeError(f"{n} recorded episodes exceed the budget of {self.config.episodes}")
        fields = [f.name for f in (*self.env.outcome_fields, *self.env.context_fields)]
        outcomes = Outcome({name: arrays[name] for name in fields})
        contexts = Outcome({f.name: arrays[f.name] for f in self.env.context_fields})
        while self.history.size < n:
            i = self.history.size
            p = self.ask(contexts.take(slice(i, i + 1)) if self.config.contextual else None)
            rows = slice(i, i + min(len(p), n - i))
            k = rows.stop - i
            phases = [self.phases[c] for c in arrays["phase"][rows]]
            if not np.array_equal(p.params[:k], arrays["params"][rows]) or set(phases) != {p.phase}:
                raise ResumeError(f"episode {i}: the recorded {phases[0]} episode is not what seed {self.seed} with "
                                  f"these settings proposes ({p.phase}); it was recorded by another run")  # fmt: skip
            self.tell(outcomes.take(rows), codes=arrays["encoding"][rows])

    # ------------------------------------------------------------------------------------------------------
    # the schedules: generators of proposals, each receiving the codes its last proposal reached
    # ------------------------------------------------------------------------------------------------------
    def _schedule(self) -> Iterator[Proposal]:
        cfg = self.config
        n_random = cfg.episodes if self.goal_space is None else cfg.bootstrap
        batch = 1 if cfg.contextual else cfg.chunk  # each contextual episode has its own context
        while self.history.size < n_random:
            yield self._propose(self._uniform(min(batch, n_random - self.history.size)), "bootstrap")
        if self.goal_space is None:
            return
        if not self.goal_space.fitted:
            self._fit_on_bootstrap()
        self.goal_space.start(self.history.encoding[: self.history.size])
        self.chooser = self._make_chooser()
        yield from self._blocks() if cfg.schedule == "block" else self._episodes()

    def _blocks(self) -> Iterator[Proposal]:
        cfg = self.config
        while self.history.size < cfg.episodes:
            m = self.chooser.choose(self.rng)
            module = self.goal_space.modules[m]
            goal = module.sampler.sample(self.rng)
            left = cfg.episodes - self.history.size
            n_explore = min(cfg.n_explore, left)
            best = self._nearest(goal, module.dims)
            codes = None
            if n_explore:
                params = self._uniform(n_explore) if best is None else self.policy.perturb(best[0], n_explore, self.rng)
                start = self.policy.size
                codes = yield Proposal(params, "explore", goal, module.dims, m)
                best = self._nearest(goal, module.dims, start, best)
            n_exploit = min(cfg.n_exploit, left - n_explore)
            for i in range(n_exploit):
                if best is None:
                    codes = yield Proposal(self._uniform(1), "exploit", goal, module.dims, m)
                else:
                    params = self.policy.params[best[0]][None].copy()
                    codes = yield Proposal(params, "exploit", goal, module.dims, m, best[0])
                if i + 1 < n_exploit:
                    best = self._nearest(goal, module.dims, self.policy.size - 1, best)
            # competence is judged on the last exploit episode, or on the block's best attempt if it had none
            reached = codes[-1] if n_exploit else None if best is None else self.history.encoding[best[0]]
            if reached is not None:
                self.chooser.update(m, goal, reached[list(module.dims)])

    def _episodes(self) -> Iterator[Proposal]:
        cfg, c = self.config, self.context_dim
        while self.history.size < cfg.episodes:
            if self.rng.random() < cfg.random_episodes:
                yield self._propose(self._uniform(1), "random")
                continue
            m = self.chooser.choose(self.rng)
            exploit = self.rng.random() < cfg.exploit_probability or self.chooser.interest[m] == 0
            module = self.goal_space.modules[m]
            goal = module.sampler.sample(self.rng)
            context_code = self._context_code()
            key_dims = tuple(range(c)) + tuple(c + d for d in module.dims)
            query = goal if context_code is None else np.concatenate([context_code, goal])
            best = self._nearest(query, key_dims)
            repeats = None
            if best is None:
                params = self._uniform(1)
            elif exploit:
                params = self.policy.params[best[0]][None].copy()
                repeats = None if cfg.contextual else best[0]  # another context makes it a new episode
            else:
                params = self.policy.perturb(best[0], 1, self.rng)
            codes = yield Proposal(params, "exploit" if exploit else "explore", goal, module.dims, m, repeats,
                                   context_code)  # fmt: skip
            if exploit:
                self.chooser.update(m, goal, codes[-1][list(module.dims)])

    # ------------------------------------------------------------------------------------------------------
    # pieces
    # ------------------------------------------------------------------------------------------------------
    def _propose(self, params: np.ndarray, phase: str) -> Proposal:
        return Proposal(params, phase, context_code=self._context_code())

    def _context_code(self) -> np.ndarray | None:
        """The encoding (C,) of the context given to ``ask``, once the goal space can encode it (contextual runs)."""
        if not self.config.contextual or self.goal_space is None or not self.goal_space.fitted:
            return None
        return self.goal_space.encode_context(self._context)[0]

    def _key(self, codes: np.ndarray, context_codes: np.ndarray | None) -> np.ndarray:
        """Nearest-neighbour keys (k, C + G): the encodings, after the context encodings when contextual."""
        if not self.context_dim:
            return codes
        return np.hstack([np.broadcast_to(context_codes, (len(codes), self.context_dim)), codes])

    def _make_chooser(self) -> ModuleChooser:
        cfg, modules = self.config, self.goal_space.modules
        return ModuleChooser(
            len(modules),
            capacity=cfg.episodes,
            dims=[len(m.dims) for m in modules],
            epsilon=cfg.module_epsilon,
            window=cfg.interest_window,
            initial_interest=cfg.interest_init,
            competence_max=cfg.competence_max,
        )

    def _fit_on_bootstrap(self) -> None:
        """Learn the goal space from the bootstrap outcomes alone, then encode them into the archive."""
        rows = slice(0, self.history.size)
        outcome = self.history.outcome(rows)
        self.goal_space.fit(outcome, seed=self.model_seed)
        codes = self.goal_space.encode(outcome)
        self.history.encoding[rows] = codes
        context_codes = None
        if self.context_dim:
            contexts = Outcome({k: v[rows] for k, v in self.history.contexts.items()})
            context_codes = self.history.context_encoding[rows] = self.goal_space.encode_context(contexts)
        self.policy.add(self.history.params[rows], self._key(codes, context_codes))

    def _uniform(self, n: int) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, (n, self.env.n_params))

    def _nearest(
        self, goal: np.ndarray, dims: tuple[int, ...], start: int = 0, best: tuple[int, float] | None = None
    ) -> tuple[int, float] | None:
        """Nearest archived episode over ``dims``; None while the module's outcomes are all identical."""
        started = time.perf_counter()
        if best is None:
            found = self.policy.nearest(goal, dims) if self.policy.varied(dims) else None
        else:
            found = self.policy.nearest(goal, dims, start, best)
        self.timings["nearest"] += time.perf_counter() - started
        return found
