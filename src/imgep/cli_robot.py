"""The robot's commands: ``imgep capture`` (the episode loop into a robot log, simulated or on a real arm),
``imgep calibrate`` (the tracker and arena on live frames) and ``imgep robot-archive`` (the
compact logs that ship in ``robot_logs/``). Registered by ``imgep.cli``; same error conventions (``imgep.cli_args``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from imgep.cli_args import (
    UsageError,
    add_beyond_flags,
    beyond_configs,
    given,
    int_arg,
    model_arg,
    non_negative_float,
    non_negative_int,
    positive_float,  # fmt: skip
    positive_int,
    refuse_existing,
    setting_flag,
)

ROBOTS = ("sim", "ergojr")


def add_parsers(sub) -> None:
    """The robot subcommands on ``sub`` (the command line's subparsers)."""
    from imgep.algorithms import ROBOT_ALGORITHMS, ROBOT_BEYOND, ROBOT_BOOTSTRAP, ROBOT_EXPLORE, ROBOT_ONLINE_EPOCHS
    from imgep.envs.ergojr.real import ErgoJrHardwareConfig
    from imgep.hardware.ergojr import ErgoJrLimits

    cp = sub.add_parser("capture", help="run the robot episode loop and write a robot log folder")
    cp.add_argument(
        "--robot",
        choices=ROBOTS,
        required=True,
        help="sim: the simulated ErgoJr arena (ergojr-sim); ergojr: a real arm (--port, --camera)",
    )
    cp.add_argument(
        "--algo",
        choices=ROBOT_ALGORITHMS + ROBOT_BEYOND,
        required=True,
        help="the paper's robot conditions, or those beyond it (rge-continual, rarity-biased goals)",
    )
    cp.add_argument("--goal-sampler", choices=("normal", "rare"),
                    help="goals from the space's prior (normal), or biased toward rarely reached outcomes (rare); "
                         "default: the algorithm's")  # fmt: skip
    cp.add_argument("--episodes", type=positive_int, default=5000, help="the run's budget (default: 5000)")
    cp.add_argument("--seed", type=int_arg, default=0)
    cp.add_argument("--out", type=Path, required=True, help="the run's log folder (robot_logs/RUN)")
    cp.add_argument("--resume", action="store_true", help="continue the log in --out, appending")
    cp.add_argument("--vae", type=Path, help="rge-vae: the trained model file (imgep train-vae on a robot dataset)")
    bootstrap = ", ".join(f"{algo} {n}" for algo, n in ROBOT_BOOTSTRAP.items())
    cp.add_argument(
        "--bootstrap",
        type=non_negative_int,
        help=f"random episodes first (default: 100; {bootstrap}; 1000 as the paper's Discussion)",
    )
    cp.add_argument("--noise", type=non_negative_float,
                    help=f"σ of the perturbation (default: {ROBOT_EXPLORE['noise']})")  # fmt: skip
    cp.add_argument("--online-epochs", type=positive_int,
                    help=f"rge-online, rge-continual: epochs of its VAE (default: {ROBOT_ONLINE_EPOCHS})")  # fmt: skip
    cp.add_argument("--no-progress", action="store_true")
    add_beyond_flags(cp)
    hw = cp.add_argument_group("real hardware (--robot ergojr)")
    hw.add_argument("--port", help="the motors' serial port (/dev/ttyUSB0) or a pyserial URL")
    hw.add_argument("--baud", type=positive_int, default=1_000_000, help="default: 1000000")
    hw.add_argument("--camera", help="camera index (0), device or URL, or a video file to replay")
    hw.add_argument("--calibration", type=Path, help="thresholds and arena centre from imgep calibrate")
    real, limits = ErgoJrHardwareConfig(), ErgoJrLimits()
    hw.add_argument("--period", dest="control_period", type=positive_float,
                    help=f"seconds between goals (default: the authors' {real.control_period})")  # fmt: skip
    hw.add_argument(
        "--reset-seconds",
        type=non_negative_float,
        help=f"the ramp to the all-zero pose before each episode (default: {real.reset_seconds})",
    )
    hw.add_argument("--settle-seconds", type=non_negative_float,
                    help=f"the wait when the ball moved (default: {real.settle_seconds})")  # fmt: skip
    hw.add_argument("--max-temp", dest="max_temperature", type=positive_float,
                    help=f"stop at this motor °C (default: {limits.max_temperature})")  # fmt: skip
    hw.add_argument("--dry-run", action="store_true", help="check the motors and the camera without moving")

    cb = sub.add_parser("calibrate", help="measure the arena and check the ball tracker on live camera frames")
    cb.add_argument("--camera", required=True, help="camera index (0), device or URL, or a video file")
    cb.add_argument("--frames", type=positive_int, default=10, help="frames to measure on (default: 10)")
    cb.add_argument("--out", type=Path, required=True, help="calibration file to write (.json), for capture")
    cb.add_argument("--overlays", type=Path, help="also save each frame's masks and circles as PNGs in this folder")
    cb.add_argument("--overwrite", action="store_true")

    ar = sub.add_parser("robot-archive", help="compact robot log folders into the archive that ships in git")
    ar.add_argument("runs", type=Path, nargs="+", help="robot log folders (complete runs)")
    ar.add_argument("--out", type=Path, required=True, help="archive folder (robot_logs/)")
    ar.add_argument(
        "--full-trials",
        type=int_arg,
        default=1,
        help="trials of each algorithm archived whole, parameters and trajectories included (default: 1)",
    )
    ar.add_argument(
        "--image-every",
        type=positive_int,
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


def cmd_capture(args: argparse.Namespace) -> int:
    from imgep.algorithms import get_algorithm, robot_explore_config, robot_train_config
    from imgep.envs import make_env
    from imgep.errors import SettingError

    if args.online_epochs is not None and get_algorithm(args.algo).goal_space not in ("online", "continual"):
        raise UsageError(f"--online-epochs: only rge-online and rge-continual train a VAE during the run, not "
                         f"{args.algo}")  # fmt: skip
    beyond_configs(args, args.algo)  # a flag that does not apply fails before the arm moves
    model = model_arg(args.algo, args.vae)
    settings = {k: v for k, v in (("bootstrap", args.bootstrap), ("noise", args.noise)) if v is not None}
    try:
        explore = robot_explore_config(args.algo, args.episodes, **settings)
        train = robot_train_config(**({"epochs": args.online_epochs} if args.online_epochs else {}))
    except SettingError as exc:
        raise setting_flag(exc) from None
    hardware_only = ("port", "camera", "calibration", "dry_run", "control_period", "reset_seconds", "settle_seconds",
                     "max_temperature")  # fmt: skip
    if args.robot == "sim" and any(getattr(args, k) not in (None, False) for k in hardware_only):
        raise UsageError("--port, --camera, --calibration, --period, --reset-seconds, --settle-seconds, --max-temp and "
                         "--dry-run are for --robot ergojr")  # fmt: skip
    if args.robot == "ergojr":
        return _hardware(args, explore, model, train)
    _check_out(args.out, args.resume)
    env = make_env("ergojr-sim")
    result = _run(args, env, explore, model, train, {"command": sys.argv[1:]})
    return _report(args, env, result)


def _run(args, env, explore, model, train, extra: dict) -> dict:
    from imgep.errors import SettingError
    from imgep.robot_runner import StopFlag, capture

    stop = StopFlag(args.out / "STOP")
    with stop, _episode_bar(args.episodes, not args.no_progress) as progress:
        try:
            sampler, rare, continual = beyond_configs(args, args.algo)
            return capture(env, algo=args.algo, explore=explore, seed=args.seed, out=args.out, resume=args.resume,
                           model=model, model_path=args.vae, train_config=train, goal_sampler=sampler, rare=rare,
                           continual=continual, stop=stop, progress=progress, extra_manifest=extra)  # fmt: skip
        except SettingError as exc:
            raise UsageError(f"--vae {args.vae}: {exc.reason}") if exc.setting == "model" else \
                setting_flag(exc) from None  # fmt: skip


def _report(args, env, result: dict) -> int:
    moved = result["summary"].get("robot", {}).get("ball_moved")
    seen = f"; ball moved in {moved:.1%} of episodes" if moved is not None else ""
    print(f"{args.algo} on {env.name} (seed {args.seed}): {result['episodes']} of {args.episodes} episodes "
          f"({result['ran']} now, {result['episodes_per_second']:,.1f} episodes/s){seen} -> {args.out}")  # fmt: skip
    if not result["complete"]:
        print(f"stopped after episode {result['episodes'] - 1}; the same command with --resume continues",
              file=sys.stderr)  # fmt: skip
        return 130
    return 0


def _hardware(args, explore, model, train) -> int:
    """--robot ergojr: connect the arm and the camera, then run (or --dry-run) with the torque off on every exit."""
    from imgep.envs.ergojr.real import ErgoJrHardware, ErgoJrHardwareConfig
    from imgep.hardware.calibrate import load_calibration
    from imgep.hardware.dxl.bus import Bus
    from imgep.hardware.ergojr import ErgoJr, ErgoJrLimits

    if not args.port or not args.camera:
        raise UsageError("--robot ergojr: needs --port (the motors) and --camera (index, device or file)")
    if not args.dry_run:
        _check_out(args.out, args.resume)
    tracker, calibration = load_calibration(args.calibration) if args.calibration else (None, None)
    timing = given(args, ErgoJrHardwareConfig, {"camera", "tracker"})  # --camera is the source
    config = ErgoJrHardwareConfig(**timing, **({"tracker": tracker} if tracker else {}))
    try:
        bus = Bus(args.port, args.baud)
    except OSError as exc:
        raise UsageError(f"--port {args.port}: cannot open it ({exc})") from None
    arm = ErgoJr(bus, ErgoJrLimits(**given(args, ErgoJrLimits)))
    try:
        arm.connect()
        camera = _open_camera(args.camera)
        env = ErgoJrHardware(config, arm=arm, camera=camera, calibration=calibration)
        try:
            if args.dry_run:
                return _dry_run(arm, env)
            arm.torque(True)
            extra = {"command": sys.argv[1:], "port": args.port, "baudrate": args.baud, **arm.describe(),
                     "camera_source": getattr(camera, "describe", dict)()}  # fmt: skip
            result = _run(args, env, explore, model, train, extra)
        finally:
            env.close()
    finally:
        bus.close()
    return _report(args, env, result)


def _open_camera(source: str):
    from imgep.hardware.opencv_camera import OpenCVCamera, VideoFileCamera

    if source.isdigit():
        return OpenCVCamera(int(source))
    if Path(source).is_file():
        return VideoFileCamera(source, loop=True)  # a recorded session replayed
    return OpenCVCamera(source)


def _dry_run(arm, env) -> int:
    state = arm.read_state()
    calibration = env.calibration  # measured on a first frame unless a calibration file gave it
    seen = env.perception.see(env.camera.read()[1])
    print(f"motors {[m.id for m in arm.motors]} (model 350, firmware {sorted({m.firmware for m in arm.motors})}): "
          f"positions {np.round(state['position_deg'], 1).tolist()} deg, temperatures "
          f"{state['temperature'].tolist()} °C, torque off; camera: arena at {calibration.centre_px} px "
          f"(radius {calibration.radius_px:.1f}), ball {'found' if seen.detected else 'NOT found'}")  # fmt: skip
    return 0


def _check_out(out: Path, resume: bool) -> None:
    if resume:
        if not (out / "manifest.json").is_file():
            raise UsageError(f"--resume: {out} holds no robot log (no manifest.json) to continue")
    elif out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"--out {out}: already holds files (pass --resume to continue its log)")


def cmd_calibrate(args: argparse.Namespace) -> int:
    from imgep.hardware.calibrate import calibrate, save_calibration, save_overlays
    from imgep.vision.camera import CameraConfig
    from imgep.vision.perception import Calibration
    from imgep.vision.tracker import BallTracker, TrackerConfig

    refuse_existing(args.out, args.overwrite)
    camera = _open_camera(args.camera)
    try:
        frames = [camera.read()[1] for _ in range(args.frames)]
    finally:
        camera.close()
    tracker = TrackerConfig()
    calib = calibrate(frames, tracker, CameraConfig(), getattr(camera, "describe", dict)())
    save_calibration(args.out, calib)
    if args.overlays is not None:
        arena = calib["arena"]
        save_overlays(frames, args.overlays, BallTracker(tracker), Calibration(tuple(arena["centre_px"]),
                                                                               arena["radius_px"]))  # fmt: skip
    centre = [round(c, 1) for c in calib["arena"]["centre_px"]]
    print(f"arena centre {centre} px, radius {calib['arena']['radius_px']:.1f} px; ball found "
          f"in {calib['ball_found']:.0%} of {args.frames} frames -> {args.out}")  # fmt: skip
    return 0


def cmd_robot_archive(args: argparse.Namespace) -> int:
    from imgep.formats.robotarchive import archive_runs

    summary = archive_runs(args.runs, args.out, full_trials=args.full_trials, image_every=args.image_every)
    print(f"{summary['runs']} runs, {summary['episodes']:,} episodes, {summary['images']:,} images: "
          f"{summary['bytes'] / 1e6:.1f} MB -> {args.out}")  # fmt: skip
    return 0


COMMANDS = {"capture": cmd_capture, "calibrate": cmd_calibrate, "robot-archive": cmd_robot_archive}
