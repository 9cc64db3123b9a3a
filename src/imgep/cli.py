"""Command-line front door: ``imgep explore`` and ``imgep coverage``. Each subcommand is a thin call.

Bad input exits with status 2 and one line on stderr naming the flag or file and what is wrong.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np

from imgep.algorithms import ALGORITHMS
from imgep.envs import ENVIRONMENTS, Arm2BallsConfig
from imgep.explorer import ExploreConfig
from imgep.history import HISTORY_FILE, RunFormatError, load_history
from imgep.metrics import DEFAULT_GRID, checkpoints, coverage_curve
from imgep.primitives import CONTROLLERS

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: reported as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse, but errors are one line (no usage dump) and leave through UsageError."""

    def error(self, message: str) -> None:
        raise UsageError(f"{self.prog}: {message}")


def positive_int(text: str) -> int:
    value = int_arg(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def int_arg(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def positive_float(text: str) -> float:
    value = non_negative_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def build_parser() -> Parser:
    parser = Parser(prog="imgep", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    ex = sub.add_parser("explore", help="run one exploration and write OUT/history.npz and OUT/run.json")
    ex.add_argument("--env", choices=sorted(ENVIRONMENTS), default="arm2balls")
    ex.add_argument("--algo", choices=list(ALGORITHMS), required=True)
    ex.add_argument("--controller", choices=CONTROLLERS, default="dmp", help="motion primitive (default: dmp)")
    ex.add_argument("--episodes", type=positive_int, default=10_000, help="whole budget, bootstrap included")
    ex.add_argument("--bootstrap", type=int_arg, default=ExploreConfig.bootstrap, help="random episodes first")
    ex.add_argument("--noise", type=non_negative_float, default=ExploreConfig.noise, help="σ in parameter units")
    ex.add_argument("--n-explore", type=int_arg, default=ExploreConfig.n_explore, help="noisy episodes per goal")
    ex.add_argument("--n-exploit", type=int_arg, default=ExploreConfig.n_exploit, help="greedy episodes per goal")
    ex.add_argument("--module-epsilon", type=non_negative_float, default=ExploreConfig.module_epsilon)
    ex.add_argument("--interest-window", type=positive_int, default=ExploreConfig.interest_window)
    ex.add_argument("--seed", type=int_arg, default=0)
    ex.add_argument("--out", type=Path, required=True, help="run folder to create")
    ex.add_argument("--overwrite", action="store_true", help="replace the run already in --out")
    ex.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")
    env = ex.add_argument_group("Arm-2-Balls constants")
    env.add_argument("--object-size", type=positive_float, default=Arm2BallsConfig.object_size, help="grasp radius")
    env.add_argument("--distractor-noise", type=non_negative_float, default=Arm2BallsConfig.distractor_noise)
    env.add_argument("--distractor-bound", type=positive_float, default=Arm2BallsConfig.distractor_bound)
    env.add_argument("--n-steps", type=positive_int, default=Arm2BallsConfig.n_steps)

    cov = sub.add_parser("coverage", help="print the coverage curve of a run folder")
    cov.add_argument("run", type=Path, help="run folder (holding history.npz)")
    cov.add_argument("--grid", type=positive_int, default=DEFAULT_GRID, help="cells per axis (default: 30)")
    cov.add_argument("--every", type=positive_int, default=100, help="episodes between points (default: 100)")
    return parser


def configs_from_args(args: argparse.Namespace) -> tuple[Arm2BallsConfig, ExploreConfig]:
    """Validated configs; a bad value becomes a UsageError naming its flag."""
    if args.algo != "rpe" and not 0 <= args.bootstrap <= args.episodes:
        raise UsageError(f"--bootstrap {args.bootstrap}: must be between 0 and --episodes ({args.episodes})")
    if args.n_explore < 0 or args.n_exploit < 0 or args.n_explore + args.n_exploit == 0:
        raise UsageError(f"--n-explore {args.n_explore} --n-exploit {args.n_exploit}: need >= 0 each, > 0 in all")
    if args.module_epsilon > 1:
        raise UsageError(f"--module-epsilon {args.module_epsilon}: must lie in [0, 1]")
    env_names = {f.name for f in fields(Arm2BallsConfig)}
    explore_names = {f.name for f in fields(ExploreConfig)}
    values = vars(args)
    env_config = Arm2BallsConfig(**{k: v for k, v in values.items() if k in env_names})
    explore = {k: v for k, v in values.items() if k in explore_names}
    if args.algo == "rpe":
        explore["bootstrap"] = args.episodes
    return env_config, ExploreConfig(**explore)


def cmd_explore(args: argparse.Namespace) -> int:
    from imgep.runner import OutputFolderError, prepare_output, run_exploration

    try:
        env_config, explore_config = configs_from_args(args)
        prepare_output(args.out, args.overwrite)
    except (UsageError, OutputFolderError) as exc:
        raise UsageError(f"imgep explore: {exc}") from None
    with progress_bar(explore_config.episodes, enabled=not args.no_progress) as progress:
        record = run_exploration(
            algo=args.algo,
            env_config=env_config,
            explore_config=explore_config,
            seed=args.seed,
            out=args.out,
            progress=progress,
        )
    cov = record["coverage"]
    print(
        f"{args.algo} ({record['controller']}, seed {args.seed}): {explore_config.episodes} episodes, "
        f"coverage {cov['ratio'][-1]:.4f} on {cov['grid']}x{cov['grid']}, "
        f"{record['episodes_per_second']:,.0f} episodes/s -> {args.out}"
    )
    return 0


class progress_bar:
    """A tqdm bar on a terminal (stderr), nothing otherwise; yields a callback taking the episodes done."""

    def __init__(self, total: int, enabled: bool = True) -> None:
        self.total, self.enabled = total, enabled and sys.stderr.isatty()
        self.bar = None

    def __enter__(self):
        if not self.enabled:
            return None
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, unit="ep", file=sys.stderr, leave=False)
        return lambda done: self.bar.update(done - self.bar.n)

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_coverage(args: argparse.Namespace) -> int:
    try:
        arrays = load_history(args.run / HISTORY_FILE)
    except RunFormatError as exc:
        raise UsageError(f"imgep coverage: {exc}") from None
    ball = arrays["ball"]
    marks = checkpoints(len(ball), args.every)
    ratios = coverage_curve(ball, marks, args.grid)
    print(f"# coverage of {args.run} on a {args.grid}x{args.grid} grid over [-1, 1]^2")
    print("episodes\tratio")
    for n, r in zip(marks, ratios, strict=True):
        print(f"{n}\t{r:.6f}")
    return 0


COMMANDS = {"explore": cmd_explore, "coverage": cmd_coverage}


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("error: interrupted; the run folder holds no complete run", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
