"""The explorer: an IMGEP driven by ask/tell (Algorithms 1 and 3), with a loop for environments it steps itself.

``ask(context)`` returns the next proposal (parameters, phase, goal, module); ``tell(outcome)`` records what the
episodes reached, for all of the proposal or for its first episodes (the next ``ask`` then returns the rest).
``run()`` is the loop over them for an environment the package steps, and ``replay(arrays)`` rebuilds the state
after recorded episodes, so that a resumed run continues exactly as an uninterrupted one.

After a random bootstrap, the goal-directed episodes come from one of two schedules (``imgep.schedules``, spec
section 3): ``block`` (simulation: blocks of noisy perturbations then noise-free repeats of a goal's nearest
neighbour) and ``episode`` (robot: each episode random, explore or exploit by chance). With ``contextual`` (episode
schedule only) the nearest-neighbour key is [context encoding, outcome encoding] and the query is [current context
encoding, goal]. RPE is the bootstrap alone: every episode is random.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imgep.configs import setting
from imgep.contract import Environment, Outcome
from imgep.errors import ImgepError, check_settings
from imgep.goalspaces import GoalSpace
from imgep.history import History
from imgep.metapolicy import NearestNeighbourPolicy
from imgep.sampling import ModuleChooser
from imgep.schedules import SCHEDULES, BlockSchedule, EpisodeSchedule, Proposal, Schedule

PROGRESS_EVERY = 1000  # episodes between progress reports


@dataclass(frozen=True)
class ExploreConfig:
    """Budget and meta-policy settings; defaults are the authors' simulated campaign (spec section 3.1)."""

    episodes: int = setting(10_000, "whole budget, bootstrap included")
    bootstrap: int = setting(100, "random episodes first (default: 100 EFR, 400 VAE, 2000 Online; RPE: all)")
    noise: float = setting(0.05, "σ of the perturbation, in parameter units")
    n_explore: int = setting(4, "block schedule: noisy episodes per goal")
    n_exploit: int = setting(1, "block schedule: greedy episodes per goal")
    module_epsilon: float = setting(0.1, "probability of a uniform module choice")
    interest_window: int = setting(1000, "EMA window of the learning-progress interest")
    interest_init: float = setting(1e-5, "initial interest of every module")
    competence_max: float = setting(2.0, "competence is -min(distance, this)")
    chunk: int = setting(4096, "random episodes proposed at once")
    schedule: str = setting("block", "block (simulation) or episode (robot)")
    random_episodes: float = setting(0.1, "episode schedule: probability of a random episode")
    exploit_probability: float = setting(0.2, "episode schedule: probability of an exploit episode")
    contextual: bool = setting(False, "episode schedule: nearest neighbour on [context, outcome]")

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
        self.phases = SCHEDULES[config.schedule].phases
        self.history = History(
            config.episodes,
            env.n_params,
            dim,
            outcome_fields=env.outcome_fields,
            phases=self.phases,
            context_fields=env.context_fields,
            context_dim=self.context_dim,
        )
        self.policy = NearestNeighbourPolicy(self.history.params, self.history.keys, noise=config.noise)
        self.timings = {"rollout": 0.0, "encode": 0.0, "nearest": 0.0}
        self.n_random = config.episodes if goal_space is None else config.bootstrap  # the bootstrap's episodes
        self.chooser: ModuleChooser | None = None  # built with the schedule, once the bootstrap is done
        self.schedule: Schedule | None = None
        self._pending: Proposal | None = None
        self._parts: list[tuple[Outcome, np.ndarray | None]] = []  # what was told so far of the pending proposal
        self._start = 0  # its first row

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
            self._pending = self._propose(context)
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
        codes = self._encode(self._parts) if self.goal_space is not None else None
        self._parts, self._pending = [], None
        if codes is not None:
            self.history.encoding[self._start : self.history.size] = codes
            self.policy.grow(self.history.size)
        if self.schedule is not None:
            self.schedule.reached(codes)
            if self.schedule.idle and not self.done and self._retrain_due():
                self._retrain()
        elif self.done and self.goal_space is not None:
            self._begin()  # the bootstrap was the whole budget: the goal space is fitted and started all the same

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
    def run(
        self, progress: Callable[[int], None] | None = None, checkpoint: Callable[[int], None] | None = None
    ) -> History:
        """Step ``env`` through the rest of the budget; ``progress(n_done)`` is called now and then, and
        ``checkpoint(n_done)`` after each complete proposal (no episode pending: a replay of the history so far
        resumes the run exactly)."""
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
            if checkpoint is not None and not self.done:
                checkpoint(self.history.size)
            if progress and (p.phase == "bootstrap" or self.history.size - reported >= PROGRESS_EVERY):
                reported = self.history.size
                progress(reported)
        if progress:
            progress(self.history.size)
        return self.history

    def replay(self, arrays: dict[str, np.ndarray]) -> None:
        """Rebuild the state after recorded episodes (history arrays) by passing them through ask and tell.

        Each recorded episode must be what this explorer proposes at that point (same seed, settings and goal
        space); the first one that is not raises ResumeError naming it. A goal space retrained during the run
        (``due``) encodes the outcomes again, in the space of each episode's time, and retrains at the same
        episodes: recorded encodings may be of a later space.
        """
        reencode = hasattr(self.goal_space, "due")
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
            self.tell(outcomes.take(rows), codes=None if reencode else arrays["encoding"][rows])

    # ------------------------------------------------------------------------------------------------------
    # the bootstrap, and the start of goal exploration
    # ------------------------------------------------------------------------------------------------------
    def _propose(self, context: Outcome | None) -> Proposal:
        """A new proposal: random bootstrap episodes (in chunks), then the schedule's."""
        left = self.n_random - self.history.size
        if left > 0:
            n = min(1 if self.config.contextual else self.config.chunk, left)  # each context has its own episode
            return Proposal(self.policy.uniform(n, self.rng), "bootstrap", context_code=self._context_code(context))
        if self.schedule is None:
            self._begin()
        return self.schedule.propose(self.config.episodes - self.history.size, self._context_code(context))

    def _context_code(self, context: Outcome | None) -> np.ndarray | None:
        """The encoding (C,) of ``context``, once the goal space can encode it (contextual runs)."""
        if not self.config.contextual or self.goal_space is None or not self.goal_space.fitted:
            return None
        return self.goal_space.encode_context(context)[0]

    def _begin(self) -> None:
        """Goal exploration begins: the goal space is fitted on the bootstrap (if it learns one) and started, then
        the module chooser and the schedule are built."""
        if not self.goal_space.fitted:
            self._fit_on_bootstrap()
        self.goal_space.start(np.ascontiguousarray(self.history.encoding[: self.history.size]))
        cfg, modules = self.config, self.goal_space.modules
        self.chooser = ModuleChooser(len(modules), capacity=cfg.episodes, dims=[len(m.dims) for m in modules],
                                     epsilon=cfg.module_epsilon, window=cfg.interest_window,
                                     initial_interest=cfg.interest_init, competence_max=cfg.competence_max)  # fmt: skip
        pieces = dict(modules=modules, chooser=self.chooser, policy=self.policy, rng=self.rng, timings=self.timings)
        if cfg.schedule == "block":
            self.schedule = BlockSchedule(cfg.n_explore, cfg.n_exploit, **pieces)
        else:
            self.schedule = EpisodeSchedule(cfg.random_episodes, cfg.exploit_probability, self.context_dim, **pieces)

    def _retrain_due(self) -> bool:
        due = getattr(self.goal_space, "due", None)  # a goal space retrained during the run (imgep.continual)
        return due is not None and due(self.history.size)

    def _retrain(self) -> None:
        """Retrain the goal space on the archive (``ContinualGoalSpace.retrain``), then encode every archived outcome
        (and context) again in the new space and restart the goal samplers on the new encodings. The learning-progress
        archive keeps the goals and outcomes it measured, in the space of their time."""
        rows = slice(0, self.history.size)
        outcome = self.history.outcome(rows, copy=False)
        self.goal_space.retrain(outcome, model_seed=self.model_seed)
        started = time.perf_counter()
        self.history.encoding[rows] = self.goal_space.encode(outcome)
        if self.context_dim:
            contexts = Outcome({k: v[rows] for k, v in self.history.contexts.items()})
            self.history.context_encoding[rows] = self.goal_space.encode_context(contexts)
        self.timings["reencode"] = self.timings.get("reencode", 0.0) + time.perf_counter() - started
        self.policy.forget()
        self.goal_space.start(np.ascontiguousarray(self.history.encoding[rows]))
        self.schedule.modules = self.goal_space.modules

    def _fit_on_bootstrap(self) -> None:
        """Learn the goal space from the bootstrap outcomes alone, then encode them (and their contexts)."""
        rows = slice(0, self.history.size)
        outcome = self.history.outcome(rows)
        self.goal_space.fit(outcome, seed=self.model_seed)
        self.history.encoding[rows] = self.goal_space.encode(outcome)
        if self.context_dim:
            contexts = Outcome({k: v[rows] for k, v in self.history.contexts.items()})
            self.history.context_encoding[rows] = self.goal_space.encode_context(contexts)
        self.policy.grow(rows.stop)
