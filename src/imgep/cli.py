"""Command-line front door: ``imgep explore``, ``dataset``, ``train-vae``, ``campaign``, ... Each subcommand is a
thin call into the library.

Bad input exits with status 2 and one line on stderr naming the flag or file and what is wrong: every error the
library raises for bad input is an ``ImgepError``, and a ``SettingError`` names the setting, which becomes its flag.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import fields, replace
from pathlib import Path

from imgep import cli_robot, envs
from imgep.algorithms import ALGORITHMS, get_algorithm
from imgep.cli_args import (
    EXIT_USAGE,
    Parser,
    UsageError,
    add_beyond_flags,
    add_setting_flags,
    beyond_configs,
    given,
    int_arg,
    model_arg,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    progress_bar,
    refuse_existing,  # fmt: skip
    setting_flag,
)
from imgep.errors import ImgepError, SettingError
from imgep.explorer import ExploreConfig
from imgep.formats.run import CHECKPOINT_EVERY
from imgep.goalspaces import SAMPLERS
from imgep.metrics import DEFAULT_GRID, checkpoints, coverage_curve

ARCHITECTURES = ("cnn", "darlacnn")  # imgep.vae's, named here so that parsing does not import torch
INITS = ("pytorch", "pytorch-2018")  # imgep.vae's, likewise


def build_parser() -> Parser:
    parser = Parser(prog="imgep", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    ex = sub.add_parser("explore", help="run one exploration and write OUT/history.npz and OUT/run.json")
    ex.add_argument("--env", choices=envs.names(), default="arm2balls")
    ex.add_argument("--algo", choices=list(ALGORITHMS), required=True)
    ex.add_argument("--episodes", type=positive_int, default=10_000, help="whole budget, bootstrap included")
    ex.add_argument("--vae", type=Path, help="trained model file for rge-vae, rge-betavae, mge-betavae")
    ex.add_argument("--goal-sampler", choices=SAMPLERS, help="goals: the space's prior (normal; the box for an "
                    "engineered space), a KDE of the first encodings, or biased toward rarely reached outcomes (rare); "
                    "default: the algorithm's, else normal")  # fmt: skip
    ex.add_argument("--goal-bound", type=positive_float, default=2.5, help="latent goals are clipped to ±this")
    ex.add_argument("--seed", type=int_arg, default=0)
    ex.add_argument("--out", type=Path, required=True, help="run folder to create")
    ex.add_argument("--overwrite", action="store_true", help="replace the run already in --out")
    ex.add_argument("--resume", action="store_true", help="continue the interrupted run in --out from its last "
                    "checkpoint (with the flags that started it): the history of an uninterrupted run")  # fmt: skip
    ex.add_argument("--checkpoint-every", type=non_negative_int, default=CHECKPOINT_EVERY, metavar="N",
                    help=f"keep the episodes so far in --out every N episodes, for --resume (0: never; default "
                    f"{CHECKPOINT_EVERY})")  # fmt: skip
    ex.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")
    add_setting_flags(ex.add_argument_group("explorer settings (default: the authors' campaign values)"),
                      [ExploreConfig], skip={"episodes"})  # fmt: skip
    add_beyond_flags(ex)
    add_setting_flags(ex.add_argument_group("environment constants (default: the environment's)"),
                      [envs.environment_class(name).Config for name in envs.names()], skip=set())  # fmt: skip

    ds = sub.add_parser(
        "dataset",
        help="images to train a VAE on, made by the environment (arm2balls renders ball "
        "and distractor uniform in [-1, 1]^4, ergojr-sim collects the images of random episodes)",
    )
    ds.add_argument("--env", choices=envs.names(), default="arm2balls")
    ds.add_argument("--n", type=positive_int, default=10_000, help="number of images (default: 10000)")
    ds.add_argument("--seed", type=int_arg, default=0)
    ds.add_argument("--out", type=Path, required=True, help="dataset file to write (.npz)")
    ds.add_argument("--overwrite", action="store_true")
    add_setting_flags(ds.add_argument_group("environment constants (default: the environment's)"),
                      [envs.environment_class(name).Config for name in envs.names()], skip=set())  # fmt: skip

    tv = sub.add_parser("train-vae", help="train a VAE or β-VAE on a dataset and save the model file")
    tv.add_argument("--data", type=Path, required=True, help="dataset file from `imgep dataset`")
    tv.add_argument("--preset", choices=("vae", "betavae"), default="vae", help="defaults for the settings below")
    tv.add_argument("--beta", type=positive_float, help="weight of the KL term")
    tv.add_argument("--latents", type=positive_int, help="latent dimensions (default: 10)")
    tv.add_argument(
        "--architecture",
        choices=ARCHITECTURES,
        help="network: cnn (the simulation's, default) or darlacnn (the robot's)",
    )
    tv.add_argument("--capacity", type=non_negative_float, help="β-VAE capacity C_max in nats")
    tv.add_argument("--capacity-steps", type=positive_int, help="iterations over which the capacity ramps up")
    tv.add_argument("--capacity-start", type=non_negative_float, help="capacity C_0 the ramp starts from (nats)")
    tv.add_argument("--anneal-steps", type=positive_int, help="iterations of KL warm-up (weight 0.01 -> 1)")
    tv.add_argument(
        "--pretrain-steps",
        type=non_negative_int,
        help="iterations of the plain VAE objective before β and the capacity apply",
    )
    tv.add_argument("--precision", choices=("float32", "bfloat16"), help="compute type of the training steps")
    tv.add_argument(
        "--init",
        choices=INITS,
        help="initialisation rule: pytorch (today's default) or pytorch-2018 (the authors' PyTorch: the decoder's "
        "last layer 3.3 times narrower)",
    )
    tv.add_argument(
        "--validation",
        type=non_negative_int,
        default=0,
        help="hold out the dataset's last N images: never trained on, they give the held-out loss recorded each "
        "epoch (default: 0, train on all)",
    )
    tv.add_argument(
        "--candidates",
        type=positive_int,
        default=1,
        help="train seeds SEED .. SEED+K-1 and keep the lowest held-out loss (needs --validation; default: 1)",
    )
    tv.add_argument(
        "--select-epoch",
        type=positive_int,
        help="compare the candidates after this many epochs and finish only the chosen one (default: the last)",
    )
    tv.add_argument("--epochs", type=positive_int)
    tv.add_argument("--lr", type=positive_float)
    tv.add_argument("--batch-size", type=positive_int)
    tv.add_argument("--threads", type=positive_int, help="torch threads (default: all CPUs); weights depend on it")
    tv.add_argument(
        "--pin-numerics",
        choices=("default", "avx2", "avx512"),
        help="pin torch's CPU capability, oneDNN's ISA and MKL's code path to this level before torch loads "
        "(default: IMGEP_PIN_NUMERICS's, else avx2 where the CPU has it; the model file records what ran)",
    )
    tv.add_argument("--seed", type=int_arg, default=0)
    tv.add_argument("--out", type=Path, required=True, help="model file to write")
    tv.add_argument(
        "--checkpoint-every",
        type=non_negative_int,
        default=1,
        help="keep the training's state in OUT.training/ every N epochs, for --resume (0: never; default 1); "
        "it is removed once the model is written",
    )
    tv.add_argument(
        "--resume",
        action="store_true",
        help="go on from the state an interrupted training of these settings kept in OUT.training/ (--epochs may "
        "be raised): the same model as an uninterrupted training",
    )
    tv.add_argument("--overwrite", action="store_true", help="replace --out; without --resume, discard OUT.training/")
    tv.add_argument("--no-progress", action="store_true")

    iw = sub.add_parser("import-weights", help="convert a PyTorch state dict of the 'cnn' VAE into a model file")
    iw.add_argument("state_dict", type=Path, help="a .pth/.pt file holding the state dict (read with weights_only)")
    iw.add_argument("--kind", choices=("vae", "betavae"), required=True, help="the goal space it is for")
    iw.add_argument("--data", type=Path, required=True, help="dataset on which its per-latent KL is measured")
    iw.add_argument("--latents", type=positive_int, default=10)
    iw.add_argument("--out", type=Path, required=True, help="model file to write")
    iw.add_argument("--overwrite", action="store_true")

    cp = sub.add_parser("campaign", help="run a campaign spec's missing runs, then write ROOT/campaign.json")
    cp.add_argument("spec", type=Path, help="campaign spec (TOML)")
    cp.add_argument("--root", type=Path, help="the campaign's data folder: models and runs (default: data/NAME)")
    cp.add_argument("--workers", type=positive_int, default=1, help="local worker processes (default: 1)")
    cp.add_argument("--dask", metavar="ADDRESS", help="send runs to this Dask scheduler instead (tcp://host:port)")
    cp.add_argument("--dry-run", action="store_true", help="list the runs and their state; run nothing")
    cp.add_argument(
        "--model-free-only",
        action="store_true",
        help="run only the runs that need no trained model (e.g. while the models train); no manifest",
    )

    ag = sub.add_parser("aggregate", help="gather a finished campaign's coverage curves into one JSON file")
    ag.add_argument("manifest", type=Path, help="ROOT/campaign.json written by `imgep campaign`")
    ag.add_argument("--out", type=Path, required=True, help="results file to write (.json)")

    nb = sub.add_parser("notebook", help="execute a numbered notebook headlessly with parameters")
    nb.add_argument("notebook", type=Path)
    nb.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a parameter (repeatable)")
    nb.add_argument("--out", type=Path, help="where to write the executed copy (.ipynb)")

    rp = sub.add_parser("report", help="write the reproduction report: each claim of the paper beside this build's")
    rp.add_argument("--claims", type=Path, default=Path("paper/claims.toml"))
    rp.add_argument("--campaign", nargs=2, type=Path, action="append", required=True, metavar=("RESULTS", "STATS"),
                    help="a campaign's results file (`imgep aggregate`) and Welch table (CSV, from the statistics "
                         "notebook); repeat for each campaign, each is decided side by side")  # fmt: skip
    rp.add_argument(
        "--beyond",
        nargs=2,
        type=Path,
        metavar=("RESULTS", "STATS"),
        help="the results and Welch table of the campaign beyond the paper (section 'Beyond the paper')",
    )
    rp.add_argument("--figures", type=Path, required=True, help="the folder holding this build's figures")
    rp.add_argument("--out", type=Path, required=True, help="report file to write (.md)")

    cli_robot.add_parsers(sub)

    cov = sub.add_parser("coverage", help="print the coverage curve of a run folder")
    cov.add_argument("run", type=Path, help="run folder (holding history.npz)")
    cov.add_argument("--grid", type=positive_int, default=DEFAULT_GRID, help="cells per axis (default: 30)")
    cov.add_argument("--every", type=positive_int, default=100, help="episodes between points (default: 100)")
    return parser


def env_config_from_args(args: argparse.Namespace, reserved: frozenset[str] = frozenset()) -> dict:
    """Environment ``args.env``'s constants: its defaults with the flags given. A constant of another environment,
    or a bad value, becomes a UsageError naming its flag; ``reserved`` names the flags another config owns."""
    env_cls = envs.environment_class(args.env)
    others = set().union(*map(envs.settings, envs.names())) - envs.settings(args.env) - reserved
    foreign = sorted(n for n in others if getattr(args, n, None) is not None)
    if foreign:
        raise UsageError(f"--{foreign[0].replace('_', '-')}: not a constant of environment {args.env}")
    try:
        return dataclasses.asdict(env_cls.Config(**given(args, env_cls.Config)))
    except SettingError as exc:
        raise setting_flag(exc) from None


def configs_from_args(args: argparse.Namespace) -> tuple[dict, ExploreConfig]:
    """The environment's constants and the explore config; a bad value becomes a UsageError naming its flag."""
    algorithm = get_algorithm(args.algo)
    explorer = frozenset(f.name for f in fields(ExploreConfig))  # a flag both configs have is the explorer's
    env_config = env_config_from_args(args, reserved=explorer)
    try:
        explore = algorithm.explore_config(args.episodes, **given(args, ExploreConfig, {"episodes"}))
    except SettingError as exc:
        raise setting_flag(exc) from None
    return env_config, explore


def cmd_explore(args: argparse.Namespace) -> int:
    from imgep.algorithms import build_goal_space
    from imgep.formats.run import OutputFolderError, prepare_output, prepare_resume
    from imgep.runner import run_exploration

    env_config, explore_config = configs_from_args(args)
    sampler, rare, continual = beyond_configs(args, args.algo)
    model = model_arg(args.algo, args.vae)
    try:  # refuse a model of the wrong kind, or a sampler the space has not, before anything is written
        build_goal_space(args.algo, envs.make_env(args.env, env_config), model=model, sampler=sampler, rare=rare)
    except SettingError as exc:
        raise UsageError(f"--vae {args.vae}: {exc.reason}") if exc.setting == "model" else setting_flag(exc) from None
    try:
        prepare_resume(args.out, args.overwrite) if args.resume else prepare_output(args.out, args.overwrite)
    except OutputFolderError as exc:
        raise UsageError(f"--out {exc}") from None
    with progress_bar(explore_config.episodes, enabled=not args.no_progress) as progress:
        record = run_exploration(
            algo=args.algo,
            env=args.env,
            env_config=env_config,
            explore_config=explore_config,
            seed=args.seed,
            out=args.out,
            model=model,
            model_path=args.vae,
            goal_sampler=sampler,
            goal_bound=args.goal_bound,
            rare=rare,
            continual=continual,
            progress=progress,
            resume=args.resume,
            checkpoint_every=args.checkpoint_every,
        )
    cov = record["coverage"]
    where = args.env if record["controller"] is None else f"{args.env}, {record['controller']}"
    print(
        f"{args.algo} ({where}, seed {args.seed}): {explore_config.episodes} episodes, "
        f"coverage {cov['ratio'][-1]:.4f} on {cov['grid']}x{cov['grid']}, "
        f"{record['episodes_per_second']:,.0f} episodes/s -> {args.out}"
    )
    return 0


def cmd_dataset(args: argparse.Namespace) -> int:
    from imgep.datasets import write_dataset

    refuse_existing(args.out, args.overwrite)
    try:
        meta = write_dataset(args.out, envs.make_env(args.env, env_config_from_args(args)), args.n, args.seed)
    except SettingError as exc:
        raise setting_flag(exc) from None
    print(f"{args.n} observations (seed {args.seed}), fingerprint {meta['fingerprint'][:12]} -> {args.out}")
    return 0


def cmd_train_vae(args: argparse.Namespace) -> int:
    if args.pin_numerics:  # before anything below imports torch
        from imgep.numerics import NumericsError, pin_torch_numerics

        try:
            pin_torch_numerics(args.pin_numerics)
        except NumericsError as exc:
            raise UsageError(f"--pin-numerics {exc}") from None
    from imgep.formats.dataset import DatasetFormatError, load_dataset
    from imgep.formats.model import save_vae
    from imgep.formats.training import TrainingCheckpoints, checkpoint_folder
    from imgep.vae import PRESETS, train_vae, train_vae_selected

    refuse_existing(args.out, args.overwrite)
    try:
        data, _ = load_dataset(args.data)
    except DatasetFormatError as exc:
        raise UsageError(f"--data {exc}") from None
    chosen = {
        "beta": args.beta, "latents": args.latents, "capacity_max": args.capacity,
        "capacity_steps": args.capacity_steps, "capacity_start": args.capacity_start,
        "anneal_steps": args.anneal_steps, "pretrain_steps": args.pretrain_steps, "precision": args.precision,
        "epochs": args.epochs, "lr": args.lr, "batch_size": args.batch_size, "threads": args.threads,
        "architecture": args.architecture, "init": args.init,
    }  # fmt: skip
    config = replace(PRESETS[args.preset], **{k: v for k, v in chosen.items() if v is not None})
    images, validation = _split_validation(data["images"], args, config.epochs)
    checkpoints = TrainingCheckpoints(checkpoint_folder(args.out), args.checkpoint_every, resume=args.resume)
    _check_kept_state(args, checkpoints)  # once the inputs are known good: --overwrite may discard a kept state
    select = args.select_epoch or config.epochs
    total = config.epochs + (args.candidates - 1) * select
    with epoch_bar(total, enabled=not args.no_progress) as progress:
        if args.candidates == 1:
            model = train_vae(
                images, config, seed=args.seed, progress=progress, validation=validation, checkpoints=checkpoints
            )
        else:
            seeds = range(args.seed, args.seed + args.candidates)
            model = train_vae_selected(
                images, config, seeds=seeds, validation=validation, select_epoch=select, progress=progress,
                checkpoints=checkpoints,
            )  # fmt: skip
    save_vae(args.out, model)
    checkpoints.drop()
    _print_training(args, config, model)
    return 0


def _check_kept_state(args: argparse.Namespace, checkpoints) -> None:
    """--resume needs a kept state; without it, a kept state is discarded only with --overwrite."""
    folder = checkpoints.folder
    if args.resume and not folder.is_dir():
        raise UsageError(f"--resume: {folder}: no state of an interrupted training to go on from")
    if not args.resume and folder.exists():
        if not args.overwrite:
            raise UsageError(
                f"--out {args.out}: {folder} holds the state of an interrupted training: --resume goes on from it, "
                "--overwrite starts again"
            )
        checkpoints.drop()


def _split_validation(images, args: argparse.Namespace, epochs: int):
    """(training images, held-out images or None): the dataset's last ``--validation`` images are held out; the
    selection flags are checked against them and the ``epochs`` of the training."""
    n = args.validation
    if args.candidates > 1 and n == 0:
        raise UsageError("--candidates needs held-out images to choose by: give --validation N")
    if args.select_epoch is not None and args.candidates == 1:
        raise UsageError("--select-epoch chooses among candidates: give --candidates K (K > 1)")
    if args.select_epoch is not None and args.select_epoch > epochs:
        raise UsageError(f"--select-epoch {args.select_epoch}: more than the training's {epochs} epochs (--epochs)")
    if n >= len(images):
        raise UsageError(f"--validation {n}: the dataset {args.data} has only {len(images)} images")
    return (images[: len(images) - n], images[len(images) - n :]) if n else (images, None)


def _print_training(args: argparse.Namespace, config, model) -> None:
    training = model.training
    last = training["history"][-1]
    line = (
        f"{args.preset} β={config.beta} on {training['n_images']} images, {config.epochs} epochs: "
        f"loss {last['loss']:.2f} (reconstruction {last['reconstruction']:.2f}, KL {last['kl']:.2f})"
    )
    if "validation" in last:
        line += f", held-out loss {last['validation']['loss']:.2f}"
    if "selection" in training:
        selection = training["selection"]
        scores = ", ".join(f"seed {c['seed']}: {c['loss']:.1f}" for c in selection["candidates"])
        line += f"; chose seed {training['seed']} by held-out loss at epoch {selection['select_epoch']} ({scores})"
    print(f"{line} -> {args.out}")


class epoch_bar(progress_bar):
    """A per-epoch tqdm bar showing the seed and the losses; the callback takes the epoch's dict of losses."""

    unit = "epoch"

    def __enter__(self):
        update = super().__enter__()
        if update is None:
            return None

        def on_epoch(stats: dict) -> None:
            self.bar.set_postfix(
                seed=stats["seed"], loss=f"{stats['loss']:.1f}", rec=f"{stats['reconstruction']:.1f}",
                kl=f"{stats['kl']:.2f}", **({"held_out": f"{stats['validation']['loss']:.1f}"}
                                            if "validation" in stats else {}),
            )  # fmt: skip
            update(self.bar.n + 1)  # epochs of every candidate, in the order they run

        return on_epoch


def cmd_import_weights(args: argparse.Namespace) -> int:
    from imgep.formats.dataset import DatasetFormatError, load_dataset
    from imgep.formats.model import import_state_dict, save_vae

    refuse_existing(args.out, args.overwrite)
    try:
        data, _ = load_dataset(args.data)
    except DatasetFormatError as exc:
        raise UsageError(f"--data {exc}") from None
    model = import_state_dict(args.state_dict, data["images"], kind=args.kind, latents=args.latents)
    save_vae(args.out, model)
    kl = ", ".join(f"{v:.2f}" for v in sorted(model.training["kl_per_latent"], reverse=True))
    print(f"{args.state_dict} ({args.kind}): per-latent KL {kl} nats -> {args.out}")
    return 0


def cmd_coverage(args: argparse.Namespace) -> int:
    from imgep.formats.run import load_run

    record, arrays = load_run(args.run)
    points = arrays[record["evaluated"]]
    low, high = record["coverage"].get("bounds", (-1.0, 1.0))  # the environment's evaluated_bounds
    marks = checkpoints(len(points), args.every)
    ratios = coverage_curve(points, marks, args.grid, low, high)
    grid = f"{args.grid}x{args.grid} grid over [{low:g}, {high:g}]^2"
    print(f"# coverage of {args.run} ({record['evaluated']}) on a {grid}")
    print("episodes\tratio")
    for n, r in zip(marks, ratios, strict=True):
        print(f"{n}\t{r:.6f}")
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    from imgep.campaign import load_spec, plan
    from imgep.executors import model_fingerprints, run_campaign, run_state

    spec = load_spec(args.spec)
    root = args.root or Path("data") / spec.name
    fingerprints = {}  # model-free runs need no model, which may still be training
    if not args.model_free_only:
        fingerprints = model_fingerprints(spec, root)  # loading checks every model: a bad one stops it here
    if args.dry_run:
        for state in map(run_state, plan(spec, root, fingerprints)):
            print(f"{state.task.label}\t{state.state}\t{state.reason}")
        return 0
    try:
        run_campaign(spec, root, workers=args.workers, dask=args.dask, fingerprints=fingerprints,
                     model_free_only=args.model_free_only)  # fmt: skip
    except RuntimeError as exc:  # runs failed: the finished ones stay, and the next call skips them
        print(f"error: imgep campaign: {exc}", file=sys.stderr)
        return 1
    return 0


def cmd_aggregate(args: argparse.Namespace) -> int:
    from imgep.results import aggregate, write_results

    results = aggregate(args.manifest)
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
    from imgep.notebooks import execute_notebook

    execute_notebook(args.notebook, parse_params(args.param), args.out)
    print(f"executed {args.notebook}" + (f" -> {args.out}" if args.out else ""))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from imgep.report import build_report, write_report

    text = build_report(args.claims, [tuple(c) for c in args.campaign], args.figures, args.out,
                        beyond=tuple(args.beyond) if args.beyond else None)  # fmt: skip
    write_report(args.out, text)
    print(f"report -> {args.out}")
    return 0


COMMANDS = {
    "notebook": cmd_notebook,
    "report": cmd_report,
    "explore": cmd_explore,
    "dataset": cmd_dataset,
    "train-vae": cmd_train_vae,
    "import-weights": cmd_import_weights,
    "campaign": cmd_campaign,
    "aggregate": cmd_aggregate,
    "coverage": cmd_coverage,
    **cli_robot.COMMANDS,
}


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:  # argparse's message already names the command
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        return COMMANDS[args.command](args)
    except ImgepError as exc:
        print(f"error: imgep {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"error: interrupted; {_interrupted(args)}", file=sys.stderr)
        return 130


def _interrupted(args: argparse.Namespace) -> str:
    """What an interrupted command left, and how to go on."""
    hint = "; the same command with --resume continues from its last checkpoint"
    if args.command == "train-vae":
        from imgep.formats.training import checkpoint_folder

        return f"no model was written{hint if checkpoint_folder(args.out).is_dir() else ''}"
    return f"the run folder holds no complete run{hint if args.command == 'explore' else ''}"


if __name__ == "__main__":
    sys.exit(main())
