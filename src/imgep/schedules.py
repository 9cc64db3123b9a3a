"""The goal-directed schedules (spec section 3): what the explorer proposes once its random bootstrap is done.

The explorer drives one schedule, chosen by ``ExploreConfig.schedule``: ``propose(left, context_code)`` returns the
next proposal (at most ``left`` episodes), and ``reached(codes)`` takes in the encodings (k, G) of all k of its
episodes, once they are archived and before the next ``propose``. Every draw comes from the explorer's generator,
in a fixed order, so that a run is a function of its seed.

- ``block`` (simulation): each block picks a module by learning progress, samples one goal, finds the archived
  episode nearest to it, proposes ``n_explore`` noisy perturbations of its parameters together, then ``n_exploit``
  noise-free episodes, one at a time, of the nearest neighbour on the updated archive, and updates the module's
  interest with what the last exploit episode reached (or the block's best attempt, if it has no exploit episode).
- ``episode`` (robot): each episode is random with probability ``random_episodes``; otherwise a module is chosen
  by learning progress, and the episode exploits (no noise, and updates the interest) with probability
  ``exploit_probability`` or when the module's interest is 0, and explores otherwise. With a context dimension C
  (contextual runs) the nearest-neighbour key is [context encoding, outcome encoding] and the query is [current
  context encoding, goal].

While a module's outcomes are all identical, its nearest neighbour is undefined and the parameters are uniform.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from imgep.metapolicy import NearestNeighbourPolicy
from imgep.sampling import GoalSampler, ModuleChooser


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


class GoalModule(Protocol):
    """A goal-space module as a schedule sees it (``imgep.goalspaces.Module``)."""

    dims: tuple[int, ...]
    sampler: GoalSampler


class Schedule:
    """What both schedules draw on, all the explorer's: its generator, the interest model, the archive's policy."""

    phases: tuple[str, ...] = ("bootstrap", "explore", "exploit")  # the phases of a run with this schedule

    def __init__(
        self,
        modules: Sequence[GoalModule],
        chooser: ModuleChooser,
        policy: NearestNeighbourPolicy,
        rng: np.random.Generator,
        timings: dict[str, float],
    ) -> None:
        self.modules, self.chooser, self.policy, self.rng = modules, chooser, policy, rng
        self.timings = timings  # the explorer's; the searches' seconds are added to "nearest"

    def propose(self, left: int, context_code: np.ndarray | None) -> Proposal:
        """The next proposal, of at most ``left`` episodes; ``context_code`` (C,) in contextual runs, else None."""
        raise NotImplementedError

    def reached(self, codes: np.ndarray) -> None:
        """Take in the encodings (k, G) that the k episodes of the last proposal reached."""
        raise NotImplementedError

    @property
    def idle(self) -> bool:
        """No goal is in progress: the archive's encodings may be rewritten before the next proposal."""
        return True

    def _goal(self, m: int, rows: tuple[int, ...]) -> np.ndarray:
        """A goal of module ``m``; a sampler that follows the archive (``stale``/``fit``, e.g. ``RareGoals``) is
        refitted first when due, on the archive's keys ``rows`` (the module's outcome dimensions)."""
        sampler = self.modules[m].sampler
        stale = getattr(sampler, "stale", None)
        if stale is not None and stale(self.policy.size):
            started = time.perf_counter()
            sampler.fit(self.policy.keys[list(rows), : self.policy.size])
            self.timings["goals"] = self.timings.get("goals", 0.0) + time.perf_counter() - started
        return sampler.sample(self.rng)

    def _nearest(
        self, query: np.ndarray, dims: tuple[int, ...], start: int = 0, best: tuple[int, float] | None = None
    ) -> tuple[int, float] | None:
        """Nearest archived episode over ``dims`` (rows from ``start`` against ``best``, when there is one); None
        while the archive's keys in ``dims`` are all identical."""
        started = time.perf_counter()
        if best is None:
            found = self.policy.nearest(query, dims) if self.policy.varied(dims) else None
        else:
            found = self.policy.nearest(query, dims, start, best)
        self.timings["nearest"] += time.perf_counter() - started
        return found


@dataclass(slots=True)
class _Block:
    """The block in progress: its module and goal, its nearest neighbour so far, and what is left of it."""

    module: int
    dims: tuple[int, ...]
    goal: np.ndarray  # (d,)
    best: tuple[int, float] | None  # (archive row, squared distance)
    explore: int  # episodes of its explore proposal; 0 once they are told
    exploit: int  # exploit episodes not yet told
    start: int = 0  # the archive's size when the explore episodes were proposed


class BlockSchedule(Schedule):
    """Blocks of one goal: ``n_explore`` perturbations of its nearest neighbour, then ``n_exploit`` repeats."""

    def __init__(self, n_explore: int, n_exploit: int, **pieces: Any) -> None:
        super().__init__(**pieces)
        self.n_explore, self.n_exploit = n_explore, n_exploit
        self._block: _Block | None = None

    @property
    def idle(self) -> bool:
        return self._block is None

    def propose(self, left: int, context_code: np.ndarray | None = None) -> Proposal:
        if self._block is None:
            self._block = self._open(left)
        b = self._block
        if b.explore:
            b.start = self.policy.size
            if b.best is None:
                return Proposal(self.policy.uniform(b.explore, self.rng), "explore", b.goal, b.dims, b.module)
            return Proposal(self.policy.perturb(b.best[0], b.explore, self.rng), "explore", b.goal, b.dims, b.module)
        if b.best is None:
            return Proposal(self.policy.uniform(1, self.rng), "exploit", b.goal, b.dims, b.module)
        return Proposal(self.policy.repeat(b.best[0]), "exploit", b.goal, b.dims, b.module, b.best[0])

    def reached(self, codes: np.ndarray) -> None:
        b = self._block
        if b.explore:  # the explore episodes: one of them may be nearer to the goal
            b.best = self._nearest(b.goal, b.dims, b.start, b.best)
            b.explore = 0
            if b.exploit:
                return
            reached = None if b.best is None else self.policy.keys[list(b.dims), b.best[0]]  # the best attempt
        else:
            b.exploit -= 1
            if b.exploit:  # the episode just archived may be nearer for the next one
                b.best = self._nearest(b.goal, b.dims, self.policy.size - 1, b.best)
                return
            reached = codes[-1][list(b.dims)]
        self._block = None
        if reached is not None:
            self.chooser.update(b.module, b.goal, reached)

    def _open(self, left: int) -> _Block:
        """A new block, of at most ``left`` episodes: its module, its goal and the goal's nearest neighbour."""
        m = self.chooser.choose(self.rng)
        module = self.modules[m]
        goal = self._goal(m, module.dims)
        explore = min(self.n_explore, left)
        exploit = min(self.n_exploit, left - explore)
        return _Block(m, module.dims, goal, self._nearest(goal, module.dims), explore, exploit)


class EpisodeSchedule(Schedule):
    """One episode at a time: random, or an explore or exploit episode towards a goal of a module."""

    phases = ("bootstrap", "explore", "exploit", "random")

    def __init__(self, random_episodes: float, exploit_probability: float, context_dim: int = 0, **pieces: Any) -> None:
        super().__init__(**pieces)
        self.random_episodes, self.exploit_probability = random_episodes, exploit_probability
        self.contextual = context_dim > 0
        c = context_dim  # each module's key dimensions: the context's, then the module's after them
        self._key_dims = [tuple(range(c)) + tuple(c + d for d in m.dims) for m in self.modules]
        self._update: tuple[int, np.ndarray, tuple[int, ...]] | None = None  # (module, goal, dims) of an exploit

    def propose(self, left: int, context_code: np.ndarray | None = None) -> Proposal:
        self._update = None
        if self.rng.random() < self.random_episodes:
            return Proposal(self.policy.uniform(1, self.rng), "random", context_code=context_code)
        m = self.chooser.choose(self.rng)
        exploit = self.rng.random() < self.exploit_probability or self.chooser.interest[m] == 0
        module = self.modules[m]
        goal = self._goal(m, self._key_dims[m][len(self._key_dims[m]) - len(module.dims) :])
        query = goal if context_code is None else np.concatenate([context_code, goal])
        best = self._nearest(query, self._key_dims[m])
        repeats = None
        if best is None:
            params = self.policy.uniform(1, self.rng)
        elif exploit:
            params = self.policy.repeat(best[0])
            repeats = None if self.contextual else best[0]  # another context makes it a new episode
        else:
            params = self.policy.perturb(best[0], 1, self.rng)
        if exploit:
            self._update = (m, goal, module.dims)
        phase = "exploit" if exploit else "explore"
        return Proposal(params, phase, goal, module.dims, m, repeats, context_code)

    def reached(self, codes: np.ndarray) -> None:
        if self._update is not None:  # an exploit episode updates its module's interest
            m, goal, dims = self._update
            self.chooser.update(m, goal, codes[-1][list(dims)])


SCHEDULES: dict[str, type[Schedule]] = {"block": BlockSchedule, "episode": EpisodeSchedule}
