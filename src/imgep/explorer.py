"""The exploration loop: random bootstrap, then blocks of goal-directed episodes (Algorithms 1 and 3).

Each block picks a module (learning progress), samples one goal in it, finds the archived episode whose encoding
is nearest to the goal, runs ``n_explore`` noisy perturbations of its parameters, then ``n_exploit`` noise-free
episodes with the nearest neighbour on the updated archive, and updates the chosen module's interest with what
the last exploit episode reached. RPE is the same loop with no goal space: every episode is random.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imgep.envs.arm2balls import Arm2Balls, Outcome, repeat_outcome
from imgep.goalspaces import GoalSpace
from imgep.history import History
from imgep.metapolicy import NearestNeighbourPolicy
from imgep.sampling import ModuleChooser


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
    chunk: int = 4096  # random episodes rolled out per batch

    def __post_init__(self) -> None:
        checks = {
            "episodes": self.episodes > 0,
            "bootstrap": 0 <= self.bootstrap <= self.episodes,
            "noise": self.noise >= 0,
            "n_explore": self.n_explore >= 0,
            "n_exploit": self.n_exploit >= 0 and self.n_explore + self.n_exploit > 0,
            "module_epsilon": 0 <= self.module_epsilon <= 1,
            "interest_window": self.interest_window > 0,
            "chunk": self.chunk > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"invalid {name}: {getattr(self, name)!r}")


class EpisodeSource:
    """Runs episodes in order, handing episode i the i-th distractor walk of one seeded stream.

    Walks are drawn ahead in fixed chunks, so an episode's distractor depends only on the seed and its index,
    never on how the explorer batches its rollouts.
    """

    def __init__(self, env: Arm2Balls, rng: np.random.Generator, chunk: int = 1024) -> None:
        self.env, self.rng, self.chunk = env, rng, chunk
        self._paths = np.empty((0, env.n_steps, 2))
        self._next = 0

    def rollout(self, params: np.ndarray) -> Outcome:
        return self.env.rollout(params, distractor=self._take(len(params)))

    def repeat(self, previous: Outcome) -> Outcome:
        """Re-run the parameters behind ``previous``, reusing their arm/ball outcome (see Arm2Balls)."""
        return repeat_outcome(previous, self._take(len(previous)))

    def _take(self, n: int) -> np.ndarray:
        if self._next + n > len(self._paths):
            n_chunks = -(-(self._next + n - len(self._paths)) // self.chunk)
            fresh = [self.env.distractor_paths(self.chunk, self.rng) for _ in range(n_chunks)]
            self._paths = np.concatenate([self._paths[self._next :], *fresh])
            self._next = 0
        out = self._paths[self._next : self._next + n]
        self._next += n
        return out


class Explorer:
    """One run: ``run()`` fills and returns a History of ``config.episodes`` episodes."""

    def __init__(self, env: Arm2Balls, goal_space: GoalSpace | None, config: ExploreConfig, seed: int) -> None:
        self.env, self.goal_space, self.config = env, goal_space, config
        policy_seq, env_seq, model_seq = np.random.SeedSequence(seed).spawn(3)
        self.rng, env_rng = np.random.default_rng(policy_seq), np.random.default_rng(env_seq)
        self.model_seed = int(model_seq.generate_state(1)[0])  # seeds a goal space trained during the run
        self.source = EpisodeSource(env, env_rng)
        dim = goal_space.dim if goal_space is not None else 0
        self.history = History(config.episodes, env.n_params, dim)
        self.policy = NearestNeighbourPolicy(
            capacity=config.episodes, n_params=env.n_params, dim=dim, noise=config.noise
        )
        self.timings = {"rollout": 0.0, "encode": 0.0, "nearest": 0.0}
        self.chooser: ModuleChooser | None = None  # built once the goal space's modules are known

    def run(self, progress: Callable[[int], None] | None = None) -> History:
        """Run the whole budget; ``progress(n_done)`` is called now and then with the episode count."""
        cfg = self.config
        n_random = cfg.episodes if self.goal_space is None else cfg.bootstrap
        for start in range(0, n_random, cfg.chunk):
            self._run_batch(self._uniform(min(cfg.chunk, n_random - start)), phase="bootstrap")
            if progress:
                progress(self.history.size)
        if self.goal_space is not None:
            if not self.goal_space.fitted:
                self._fit_on_bootstrap()
            self.goal_space.start(self.history.encoding[: self.history.size])
            self.chooser = self._make_chooser()
        blocks = 0
        while self.history.size < cfg.episodes:
            self._run_block()
            blocks += 1
            if progress and blocks % 200 == 0:
                progress(self.history.size)
        if progress:
            progress(self.history.size)
        return self.history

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
        self.policy.add(self.history.params[rows], codes)

    def _uniform(self, n: int) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, (n, self.env.n_params))

    def _run_batch(self, params: np.ndarray, repeats: int | None = None, **labels) -> np.ndarray | None:
        """Run and record ``params``; ``repeats`` names the archived episode they are an exact copy of.
        Returns the encodings (k, G), or None while there is no goal space to encode in."""
        started = time.perf_counter()
        if repeats is not None and self.env.deterministic_arm:
            outcome = self.source.repeat(self.history.outcome(slice(repeats, repeats + 1)))
        else:
            outcome = self.source.rollout(params)
        self.timings["rollout"] += time.perf_counter() - started
        codes = None
        if self.goal_space is not None and self.goal_space.fitted:
            started = time.perf_counter()
            codes = self.goal_space.encode(outcome)
            self.timings["encode"] += time.perf_counter() - started
        self.history.record(params, outcome, codes, **labels)
        if codes is not None:
            self.policy.add(params, codes)
        return codes

    def _run_block(self) -> None:
        cfg = self.config
        m = self.chooser.choose(self.rng)
        module = self.goal_space.modules[m]
        goal = module.sampler.sample(self.rng)
        labels = {"goal": goal, "dims": module.dims, "module": m}
        left = cfg.episodes - self.history.size
        n_explore = min(cfg.n_explore, left)
        best = self._nearest(goal, module.dims)
        if n_explore:
            params = self._uniform(n_explore) if best is None else self.policy.perturb(best[0], n_explore, self.rng)
            start = self.policy.size
            codes = self._run_batch(params, phase="explore", **labels)
            best = self._nearest(goal, module.dims, start, best)
        n_exploit = min(cfg.n_exploit, left - n_explore)
        for i in range(n_exploit):
            if best is None:
                codes = self._run_batch(self._uniform(1), phase="exploit", **labels)
            else:
                params = self.policy.params[best[0]][None]
                codes = self._run_batch(params, repeats=best[0], phase="exploit", **labels)
            if i + 1 < n_exploit:
                best = self._nearest(goal, module.dims, self.policy.size - 1, best)
        # competence is judged on the last exploit episode, or on the block's best attempt if it had none
        reached = codes[-1] if n_exploit else None if best is None else self.history.encoding[best[0]]
        if reached is not None:
            self.chooser.update(m, goal, reached[list(module.dims)])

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
