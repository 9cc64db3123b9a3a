"""The robot's commands: ``imgep capture`` (the episode loop into a robot log) and ``imgep robot-archive`` (the
compact logs that ship in ``robot_logs/``). Registered by ``imgep.cli``; same error conventions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROBOTS = ("sim",)  # the hardware issue adds "ergojr"


def add_parsers(sub, types) -> None:
    """The robot subcommands on ``sub``; ``types`` is imgep.cli (its argument types)."""
    from imgep.robot.capture import ROBOT_ALGORITHMS

    cp = sub.add_parser("capture", help="run the robot episode loop and write a robot log folder")
    cp.add_argument("--robot", choices=ROBOTS, required=True, help="sim: the simulated ErgoJr arena (ergojr-sim)")
    cp.add_argument("--algo", choices=ROBOT_ALGORITHMS, required=True)
    cp.add_argument("--episodes", type=types.positive_int, default=5000, help="the run's budget (default: 5000)")
    cp.add_argument("--seed", type=types.int_arg, default=0)
    cp.add_argument("--out", type=Path, required=True, help="the run's log folder (robot_logs/RUN)")
    cp.add_argument("--resume", action="store_true", help="continue the log in --out, appending")
    cp.add_argument("--vae", type=Path, help="rge-vae: the trained model file (imgep train-vae on a robot dataset)")
    cp.add_argument(
        "--bootstrap",
        type=types.non_negative_int,
        help="random episodes first (default: 100; rge-online 2000, 1000 as the paper's Discussion)",
    )
    cp.add_argument("--noise", type=types.non_negative_float, help="σ of the perturbation (default: 0.4)")
    cp.add_argument("--online-epochs", type=types.positive_int, help="rge-online: epochs of its VAE (default: 20)")
    cp.add_argument("--no-progress", action="store_true")

    ar = sub.add_parser("robot-archive", help="compact robot log folders into the archive that ships in git")
    ar.add_argument("runs", type=Path, nargs="+", help="robot log folders (complete runs)")
    ar.add_argument("--out", type=Path, required=True, help="archive folder (robot_logs/)")
    ar.add_argument(
        "--full-trials",
        type=types.int_arg,
        default=1,
        help="trials of each algorithm archived whole, parameters and trajectories included (default: 1)",
    )
    ar.add_argument(
        "--image-every",
        type=types.positive_int,
        default=25,
        help="those trials keep the images of every N-th episode (default: 25)",
    )


class _episode_bar:
    """A tqdm bar with an ETA on a terminal, counting from the episodes a resumed run already has."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled, self.bar = total, enabled and sys.stderr.isatty(), None

    def __enter__(self):
        if not self.enabled:
            return None
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, unit="ep", file=sys.stderr, leave=False)

        def update(done: int) -> None:
            if self.bar.n == 0 and done:  # a resumed run's recorded episodes do not count towards the rate
                self.bar.initial = self.bar.n = done
                self.bar.refresh()
            else:
                self.bar.update(done - self.bar.n)

        return update

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_capture(args: argparse.Namespace, types) -> int:
    from imgep.algorithms import get_algorithm
    from imgep.envs import make_env
    from imgep.errors import SettingError
    from imgep.robot.capture import StopFlag, capture, robot_explore_config, robot_train_config

    algorithm = get_algorithm(args.algo)
    if algorithm.goal_space == "vae" and args.vae is None:
        raise types.UsageError(f"--algo {args.algo}: needs a trained model, --vae FILE")
    if algorithm.goal_space != "vae" and args.vae is not None:
        raise types.UsageError(f"--vae {args.vae}: --algo {args.algo} does not use a trained model")
    if args.online_epochs is not None and algorithm.goal_space != "online":
        raise types.UsageError(f"--online-epochs: only rge-online trains a VAE during the run, not {args.algo}")
    if args.vae is not None and not args.vae.is_file():
        raise types.UsageError(f"--vae {args.vae}: no such model file")
    model = types.load_model_arg(args.vae)
    settings = {k: v for k, v in (("bootstrap", args.bootstrap), ("noise", args.noise)) if v is not None}
    try:
        explore = robot_explore_config(args.algo, args.episodes, **settings)
        train = robot_train_config(**({"epochs": args.online_epochs} if args.online_epochs else {}))
    except SettingError as exc:
        raise types.setting_flag(exc) from None
    _check_out(args.out, args.resume, types)
    env = make_env("ergojr-sim")
    stop = StopFlag()
    with stop, _episode_bar(args.episodes, not args.no_progress) as progress:
        try:
            result = capture(env, algo=args.algo, explore=explore, seed=args.seed, out=args.out, resume=args.resume,
                             model=model, model_path=args.vae, train_config=train, stop=stop, progress=progress,
                             extra_manifest={"command": sys.argv[1:]})  # fmt: skip
        except SettingError as exc:
            raise types.UsageError(f"--vae {args.vae}: {exc.reason}") if exc.setting == "model" else \
                types.setting_flag(exc) from None  # fmt: skip
    robot = result["summary"].get("robot", {})
    print(f"{args.algo} on {env.name} (seed {args.seed}): {result['episodes']} of {args.episodes} episodes "
          f"({result['ran']} now, {result['episodes_per_second']:,.0f} episodes/s); ball moved in "
          f"{robot.get('ball_moved', float('nan')):.1%} of episodes -> {args.out}")  # fmt: skip
    if not result["complete"]:
        print(f"stopped after episode {result['episodes'] - 1}; the same command with --resume continues",
              file=sys.stderr)  # fmt: skip
        return 130
    return 0


def _check_out(out: Path, resume: bool, types) -> None:
    if resume:
        if not (out / "manifest.json").is_file():
            raise types.UsageError(f"--resume: {out} holds no robot log (no manifest.json) to continue")
    elif out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise types.UsageError(f"--out {out}: already holds files (pass --resume to continue its log)")


def cmd_robot_archive(args: argparse.Namespace, types) -> int:
    from imgep.robot.archive import archive_runs

    summary = archive_runs(args.runs, args.out, full_trials=args.full_trials, image_every=args.image_every)
    print(f"{summary['runs']} runs, {summary['episodes']:,} episodes, {summary['images']:,} images: "
          f"{summary['bytes'] / 1e6:.1f} MB -> {args.out}")  # fmt: skip
    return 0
