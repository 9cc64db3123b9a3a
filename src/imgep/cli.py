"""Command-line front door: ``imgep explore`` and ``imgep coverage``. Each subcommand is a thin call.

Bad input exits with status 2 and one line on stderr naming the flag or file and what is wrong.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from imgep.algorithms import ALGORITHMS, get_algorithm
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
    ex.add_argument(
        "--bootstrap", type=int_arg, default=None, help="random episodes first (default: 100 EFR, 400 VAE, 2000 Online)"
    )
    ex.add_argument("--noise", type=non_negative_float, default=ExploreConfig.noise, help="σ in parameter units")
    ex.add_argument("--n-explore", type=int_arg, default=ExploreConfig.n_explore, help="noisy episodes per goal")
    ex.add_argument("--n-exploit", type=int_arg, default=ExploreConfig.n_exploit, help="greedy episodes per goal")
    ex.add_argument("--module-epsilon", type=non_negative_float, default=ExploreConfig.module_epsilon)
    ex.add_argument("--interest-window", type=positive_int, default=ExploreConfig.interest_window)
    ex.add_argument("--vae", type=Path, help="trained model file for rge-vae, rge-betavae, mge-betavae")
    ex.add_argument("--goal-sampler", choices=("normal", "kde"), default="normal", help="latent goals (default: prior)")
    ex.add_argument("--goal-bound", type=positive_float, default=2.5, help="latent goals are clipped to ±this")
    ex.add_argument("--seed", type=int_arg, default=0)
    ex.add_argument("--out", type=Path, required=True, help="run folder to create")
    ex.add_argument("--overwrite", action="store_true", help="replace the run already in --out")
    ex.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")
    env = ex.add_argument_group("Arm-2-Balls constants")
    env.add_argument("--object-size", type=positive_float, default=Arm2BallsConfig.object_size, help="grasp radius")
    env.add_argument("--distractor-noise", type=non_negative_float, default=Arm2BallsConfig.distractor_noise)
    env.add_argument("--distractor-bound", type=positive_float, default=Arm2BallsConfig.distractor_bound)
    env.add_argument("--n-steps", type=positive_int, default=Arm2BallsConfig.n_steps)

    ds = sub.add_parser("dataset", help="render a dataset of observations (ball, distractor uniform in [-1, 1]^4)")
    ds.add_argument("--env", choices=sorted(ENVIRONMENTS), default="arm2balls")
    ds.add_argument("--n", type=positive_int, default=10_000, help="number of images (default: 10000)")
    ds.add_argument("--seed", type=int_arg, default=0)
    ds.add_argument("--out", type=Path, required=True, help="dataset file to write (.npz)")
    ds.add_argument("--overwrite", action="store_true")

    tv = sub.add_parser("train-vae", help="train a VAE or β-VAE on a dataset and save the model file")
    tv.add_argument("--data", type=Path, required=True, help="dataset file from `imgep dataset`")
    tv.add_argument("--preset", choices=("vae", "betavae"), default="vae", help="defaults for the settings below")
    tv.add_argument("--beta", type=positive_float, help="weight of the KL term")
    tv.add_argument("--latents", type=positive_int, help="latent dimensions (default: 10)")
    tv.add_argument("--capacity", type=non_negative_float, help="β-VAE capacity C_max in nats")
    tv.add_argument("--capacity-steps", type=positive_int, help="iterations over which the capacity ramps up")
    tv.add_argument("--epochs", type=positive_int)
    tv.add_argument("--lr", type=positive_float)
    tv.add_argument("--batch-size", type=positive_int)
    tv.add_argument("--threads", type=positive_int, help="torch threads (default: all CPUs); weights depend on it")
    tv.add_argument("--seed", type=int_arg, default=0)
    tv.add_argument("--out", type=Path, required=True, help="model file to write")
    tv.add_argument("--overwrite", action="store_true")
    tv.add_argument("--no-progress", action="store_true")

    cp = sub.add_parser("campaign", help="run a campaign spec's missing runs, then write ROOT/campaign.json")
    cp.add_argument("spec", type=Path, help="campaign spec (TOML)")
    cp.add_argument("--root", type=Path, help="the campaign's data folder: models and runs (default: data/NAME)")
    cp.add_argument("--workers", type=positive_int, default=1, help="local worker processes (default: 1)")
    cp.add_argument("--dask", metavar="ADDRESS", help="send runs to this Dask scheduler instead (tcp://host:port)")
    cp.add_argument("--dry-run", action="store_true", help="list the runs and their state; run nothing")

    ag = sub.add_parser("aggregate", help="gather a finished campaign's coverage curves into one JSON file")
    ag.add_argument("manifest", type=Path, help="ROOT/campaign.json written by `imgep campaign`")
    ag.add_argument("--out", type=Path, required=True, help="results file to write (.json)")

    nb = sub.add_parser("notebook", help="execute a numbered notebook headlessly with parameters")
    nb.add_argument("notebook", type=Path)
    nb.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a parameter (repeatable)")
    nb.add_argument("--out", type=Path, help="where to write the executed copy (.ipynb)")

    rp = sub.add_parser("report", help="write the reproduction report: each claim of the paper beside this build's")
    rp.add_argument("--claims", type=Path, default=Path("paper/claims.toml"))
    rp.add_argument("--results", type=Path, required=True, help="results file from `imgep aggregate`")
    rp.add_argument("--stats", type=Path, required=True, help="Welch table (CSV) from the statistics notebook")
    rp.add_argument("--figures", type=Path, required=True, help="the folder holding this build's figures")
    rp.add_argument("--out", type=Path, required=True, help="report file to write (.md)")

    cov = sub.add_parser("coverage", help="print the coverage curve of a run folder")
    cov.add_argument("run", type=Path, help="run folder (holding history.npz)")
    cov.add_argument("--grid", type=positive_int, default=DEFAULT_GRID, help="cells per axis (default: 30)")
    cov.add_argument("--every", type=positive_int, default=100, help="episodes between points (default: 100)")
    return parser


def configs_from_args(args: argparse.Namespace) -> tuple[Arm2BallsConfig, ExploreConfig]:
    """Validated configs; a bad value becomes a UsageError naming its flag."""
    algorithm = get_algorithm(args.algo)
    if args.bootstrap is None:
        args.bootstrap = min(algorithm.bootstrap, args.episodes) if algorithm.goal_space else args.episodes
    if algorithm.goal_space and not 0 <= args.bootstrap <= args.episodes:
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
    if algorithm.goal_space is None:
        explore["bootstrap"] = args.episodes
    if algorithm.goal_space == "vae" and args.vae is None:
        raise UsageError(f"--algo {args.algo}: needs a trained model, --vae FILE")
    if algorithm.goal_space != "vae" and args.vae is not None:
        raise UsageError(f"--vae {args.vae}: --algo {args.algo} does not use a trained model")
    if args.vae is not None and not args.vae.is_file():
        raise UsageError(f"--vae {args.vae}: no such model file")
    return env_config, ExploreConfig(**explore)


def cmd_explore(args: argparse.Namespace) -> int:
    from imgep.algorithms import build_goal_space
    from imgep.envs import Arm2Balls
    from imgep.runner import OutputFolderError, prepare_output, run_exploration

    try:
        env_config, explore_config = configs_from_args(args)
        model = load_model_arg(args.vae)
        try:  # refuse a model of the wrong kind before anything is written
            build_goal_space(args.algo, Arm2Balls(env_config), model=model, sampler=args.goal_sampler)
        except ValueError as exc:
            raise UsageError(f"--vae {args.vae}: {exc}") from None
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
            model=model,
            model_path=args.vae,
            goal_sampler=args.goal_sampler,
            goal_bound=args.goal_bound,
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

    unit = "ep"

    def __init__(self, total: int, enabled: bool = True) -> None:
        self.total, self.enabled = total, enabled and sys.stderr.isatty()
        self.bar = None

    def __enter__(self):
        if not self.enabled:
            return None
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, unit=self.unit, file=sys.stderr, leave=False)
        return lambda done: self.bar.update(done - self.bar.n)

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()


def load_model_arg(path: Path | None):
    """The trained model named by --vae, or None; a bad file becomes a UsageError naming it."""
    if path is None:
        return None
    from imgep.vae import ModelFormatError, load_vae

    try:
        return load_vae(path)
    except ModelFormatError as exc:
        raise UsageError(f"--vae {exc}") from None


def refuse_existing(path: Path, overwrite: bool, flag: str = "--out") -> None:
    """Check a single output file can be written: not there (or --overwrite), and its folder creatable."""
    if path.exists() and (path.is_dir() or not overwrite):
        raise UsageError(f"{flag} {path}: already exists (pass --overwrite to replace it)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None
    if not os.access(path.parent, os.W_OK):
        raise UsageError(f"{flag} {path}: cannot write there (folder not writable)")


def cmd_dataset(args: argparse.Namespace) -> int:
    from imgep.datasets import save_dataset, uniform_dataset

    refuse_existing(args.out, args.overwrite)
    env = ENVIRONMENTS[args.env]()
    data = uniform_dataset(env, args.n, np.random.default_rng(args.seed))
    meta = save_dataset(args.out, data, seed=args.seed, env=env)
    print(f"{args.n} observations (seed {args.seed}), fingerprint {meta['fingerprint'][:12]} -> {args.out}")
    return 0


def cmd_train_vae(args: argparse.Namespace) -> int:
    from imgep.datasets import DatasetFormatError, load_dataset
    from imgep.vae import PRESETS, save_vae, train_vae

    refuse_existing(args.out, args.overwrite)
    try:
        data, _ = load_dataset(args.data)
    except DatasetFormatError as exc:
        raise UsageError(f"imgep train-vae: --data {exc}") from None
    chosen = {
        "beta": args.beta, "latents": args.latents, "capacity_max": args.capacity,
        "capacity_steps": args.capacity_steps, "epochs": args.epochs, "lr": args.lr, "batch_size": args.batch_size,
        "threads": args.threads,
    }  # fmt: skip
    config = replace(PRESETS[args.preset], **{k: v for k, v in chosen.items() if v is not None})
    with epoch_bar(config.epochs, enabled=not args.no_progress) as progress:
        model = train_vae(data["images"], config, seed=args.seed, progress=progress)
    save_vae(args.out, model)
    last = model.training["history"][-1]
    print(
        f"{args.preset} β={config.beta} on {len(data['images'])} images, {config.epochs} epochs: "
        f"loss {last['loss']:.2f} "
        f"(reconstruction {last['reconstruction']:.2f}, KL {last['kl']:.2f}) -> {args.out}"
    )
    return 0


class epoch_bar(progress_bar):
    """A per-epoch tqdm bar showing the losses; the callback takes the epoch's dict of losses."""

    unit = "epoch"

    def __enter__(self):
        update = super().__enter__()
        if update is None:
            return None

        def on_epoch(stats: dict) -> None:
            self.bar.set_postfix(
                loss=f"{stats['loss']:.1f}", rec=f"{stats['reconstruction']:.1f}", kl=f"{stats['kl']:.2f}"
            )
            update(stats["epoch"])

        return on_epoch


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


def cmd_campaign(args: argparse.Namespace) -> int:
    from imgep.campaign import CampaignSpecError, load_spec, plan
    from imgep.executors import model_fingerprints, run_campaign, run_state

    try:
        spec = load_spec(args.spec)
    except CampaignSpecError as exc:
        raise UsageError(f"imgep campaign: {exc}") from None
    root = args.root or Path("data") / spec.name
    try:  # loading checks every model file: a missing or corrupt one stops here, before anything runs
        fingerprints = model_fingerprints(spec, root)
    except ValueError as exc:
        raise UsageError(f"imgep campaign: {exc}") from None
    if args.dry_run:
        for state in map(run_state, plan(spec, root, fingerprints)):
            print(f"{state.task.label}\t{state.state}\t{state.reason}")
        return 0
    try:
        run_campaign(spec, root, workers=args.workers, dask=args.dask, fingerprints=fingerprints)
    except ValueError as exc:  # an unreachable scheduler
        raise UsageError(f"imgep campaign: {exc}") from None
    except RuntimeError as exc:
        print(f"error: imgep campaign: {exc}", file=sys.stderr)
        return 1
    return 0


def cmd_aggregate(args: argparse.Namespace) -> int:
    from imgep.results import ResultsError, aggregate, write_results

    try:
        results = aggregate(args.manifest)
    except ResultsError as exc:
        raise UsageError(f"imgep aggregate: {exc}") from None
    write_results(args.out, results)
    n = sum(len(e["seeds"]) for g in results["groups"].values() for e in g.values())
    print(f"{results['campaign']}: {n} runs -> {args.out}")
    return 0


def parse_params(items: list[str]) -> dict:
    """NAME=VALUE strings -> {NAME: int, float or str}."""
    params = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.isidentifier():
            raise UsageError(f"--param {item!r}: expected NAME=VALUE")
        for convert in (int, float):
            try:
                params[name] = convert(text)
                break
            except ValueError:
                continue
        else:
            params[name] = text
    return params


def cmd_notebook(args: argparse.Namespace) -> int:
    from imgep.notebooks import NotebookError, execute_notebook

    params = parse_params(args.param)
    try:
        execute_notebook(args.notebook, params, args.out)
    except NotebookError as exc:
        print(f"error: imgep notebook: {exc}", file=sys.stderr)
        return 1
    print(f"executed {args.notebook}" + (f" -> {args.out}" if args.out else ""))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from imgep.report import ClaimsError, build_report, write_report
    from imgep.results import ResultsError

    try:
        text = build_report(args.claims, args.results, args.stats, args.figures, args.out)
    except (ClaimsError, ResultsError) as exc:
        raise UsageError(f"imgep report: {exc}") from None
    write_report(args.out, text)
    print(f"report -> {args.out}")
    return 0


COMMANDS = {
    "notebook": cmd_notebook,
    "report": cmd_report,
    "explore": cmd_explore,
    "dataset": cmd_dataset,
    "train-vae": cmd_train_vae,
    "campaign": cmd_campaign,
    "aggregate": cmd_aggregate,
    "coverage": cmd_coverage,
}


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
