"""The robot episode loop on the simulated arena: every episode logged, stops and crashes resumed exactly."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from imgep.algorithms import robot_explore_config, robot_train_config
from imgep.continual import ContinualConfig
from imgep.envs import make_env
from imgep.errors import ImgepError
from imgep.formats.robotlog import read_run
from imgep.robot_results import frame_points
from imgep.robot_runner import StopFlag, capture

TIMES = ("t_start", "t_end", "t_start_ns", "t_end_ns")


CONTINUAL = ContinualConfig(retrain_every=20, retrain_epochs=1, retrain_images=40)


def run(out, algo="rge-efr", episodes=120, seed=0, *, resume=False, stop=None, progress=None, model=None, **settings):
    env = make_env("ergojr-sim")
    explore = robot_explore_config(algo, episodes, **settings)
    continual = CONTINUAL if "continual" in algo else None
    return capture(env, algo=algo, explore=explore, seed=seed, out=out, resume=resume, stop=stop, progress=progress,
                   model=model, model_path=None if model is None else "model.npz", continual=continual,
                   train_config=robot_train_config(epochs=2, batch_size=16))  # fmt: skip


def untimed(folder):
    log = read_run(folder)
    records = [{k: v for k, v in r.items() if k not in TIMES and k != "images"} for r in log.records]
    return records, [log.images(r["episode"]) for r in log.records]


def assert_same_log(a, b):
    records_a, images_a = untimed(a)
    records_b, images_b = untimed(b)
    assert len(records_a) == len(records_b)
    for ra, rb in zip(records_a, records_b, strict=True):
        assert ra == rb, f"episode {ra['episode']} differs"
    for ia, ib in zip(images_a, images_b, strict=True):
        for name in ia:
            np.testing.assert_array_equal(ia[name], ib[name])


def stop_after(n):
    stop = StopFlag()

    def progress(done):
        if done >= n:
            stop.requested = True

    return stop, progress


def test_a_run_logs_every_episode_with_its_provenance(tmp_path):
    result = run(tmp_path / "run", episodes=120, bootstrap=40)
    log = read_run(tmp_path / "run", check_images=True)
    assert result["complete"] and len(log.records) == 120
    m = log.manifest
    assert m["robot"] == "simulated-ergojr" and m["source"] == "simulator" and m["schema_version"] == 1
    assert m["dmp"]["n_params"] == 48 and m["dmp"]["paper_n_params"] == 49 and m["seed"] == 0
    assert m["explore"]["schedule"] == "episode" and m["explore"]["contextual"] and m["explore"]["noise"] == 0.4
    assert m["camera"] == {"width": 176, "height": 144} and m["tracker"]["ball_hsv_low"] == [27, 45, 70]
    assert set(m["calibration"]) == {"centre_px", "radius_px"} and m["provenance"]["git"]
    phases = {r["phase"] for r in log.records}
    assert phases <= {"bootstrap", "explore", "exploit", "random"} and {"bootstrap", "explore"} <= phases
    first = log.records[0]
    assert len(first["params"]) == 48 and len(first["measured_deg"]) == 40 and len(first["commanded_deg"][0]) == 6
    assert first["code"] is not None and len(first["context_code"]) == 2
    images = log.images(0)
    assert set(images) == {"context", "outcome"} and images["outcome"].shape == (64, 64, 3)
    detected = log.column("outcome.ball.detected").astype(bool)
    xy = np.asarray(log.column("outcome.ball.xy"), dtype=float)
    assert np.isnan(xy[~detected]).all() and np.isfinite(xy[detected]).all()
    assert [e["kind"] for e in log.events()][-1] == "finished"


def test_the_ball_is_not_reset_between_episodes(tmp_path):
    run(tmp_path / "run", algo="rpe", episodes=60)
    log = read_run(tmp_path / "run")
    after, before = log.column("sim.ball_mm")[:-1], log.column("sim.context_ball_mm")[1:]
    moved_by_reset = np.linalg.norm(after - before, axis=1) > 0.5
    assert moved_by_reset.mean() < 0.5  # the next context starts where the last outcome left the ball
    np.testing.assert_array_equal(after[~moved_by_reset], before[~moved_by_reset])


@pytest.mark.parametrize(("algo", "cut", "settings"), [("rge-efr", 70, {"bootstrap": 40}),
                                                        ("rpe", 25, {}),
                                                        ("rge-online", 50, {"bootstrap": 32}),
                                                        ("rge-efr-rare", 55, {"bootstrap": 40}),
                                                        ("rge-continual", 61, {"bootstrap": 32})])  # fmt: skip
def test_a_stopped_run_resumes_to_the_uninterrupted_one(tmp_path, algo, cut, settings):
    run(tmp_path / "whole", algo, 90, seed=3, **settings)
    stop, progress = stop_after(cut)
    part = run(tmp_path / "part", algo, 90, seed=3, stop=stop, progress=progress, **settings)
    assert not part["complete"] and part["episodes"] == cut
    assert [e["kind"] for e in read_run(tmp_path / "part").events()][-1] == "stopped"
    rest = run(tmp_path / "part", algo, 90, seed=3, resume=True, **settings)
    assert rest["complete"] and rest["ran"] == 90 - cut
    assert_same_log(tmp_path / "whole", tmp_path / "part")


def test_a_continual_run_keeps_and_logs_each_retraining_and_a_resume_reuses_them(tmp_path):
    from imgep.formats.model import load_vae

    stop, progress = stop_after(75)
    run(tmp_path / "part", "rge-continual", 90, seed=3, stop=stop, progress=progress, bootstrap=32)
    log = read_run(tmp_path / "part")
    retrained = [e for e in log.events() if e["kind"] == "goal_space_retrained"]
    assert [e["episode"] for e in retrained] == [52, 72] and not any(e["reused"] for e in retrained)
    assert log.manifest["continual"] == {"retrain_every": 20, "retrain_epochs": 1, "retrain_images": 40}
    kept = sorted(p.name for p in (tmp_path / "part" / "goal-spaces").iterdir())
    assert kept == ["episode-000052.npz", "episode-000072.npz"]
    assert load_vae(tmp_path / "part" / "goal-spaces" / kept[1]).fingerprint == retrained[1]["fingerprint"]
    # the resume loads the kept models: one that is not the retraining it stands for is refused, naming the log
    import shutil

    shutil.copy(tmp_path / "part" / "goal-spaces" / kept[0], tmp_path / "wrong.npz")
    shutil.copy(tmp_path / "part" / "goal-spaces" / kept[1], tmp_path / "part" / "goal-spaces" / kept[0])
    with pytest.raises(ImgepError, match=r"episodes.jsonl: the stored model of the retraining at episode 52"):
        run(tmp_path / "part", "rge-continual", 90, seed=3, resume=True, bootstrap=32)
    shutil.copy(tmp_path / "wrong.npz", tmp_path / "part" / "goal-spaces" / kept[0])
    assert run(tmp_path / "part", "rge-continual", 90, seed=3, resume=True, bootstrap=32)["complete"]


def test_resume_refuses_a_log_of_another_command(tmp_path):
    run(tmp_path / "run", episodes=30, bootstrap=20)
    with pytest.raises(ImgepError, match=r"manifest.json: the log was recorded with seed = 0, this command has 1"):
        run(tmp_path / "run", episodes=30, seed=1, bootstrap=20, resume=True)
    with pytest.raises(ImgepError, match="not empty|exists|already"):
        run(tmp_path / "run", episodes=30, bootstrap=20)


def test_goal_exploration_moves_the_ball_to_more_places_than_rpe(tmp_path):
    """The robot claim on a small budget: RGE-EFR's tracked ball outcomes cover more cells than RPE's."""
    from imgep.metrics import coverage

    covered = {}
    for algo in ("rpe", "rge-efr"):
        run(tmp_path / algo, algo, 600, seed=1, bootstrap=100)
        points = frame_points(read_run(tmp_path / algo), "arena-xy")
        covered[algo] = coverage(points[np.isfinite(points).all(axis=1)])
    assert covered["rge-efr"] > covered["rpe"], covered


def imgep(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "imgep", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)  # fmt: skip


def wait_for_lines(path, n, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file() and path.read_bytes().count(b"\n") >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError(f"{path} never reached {n} lines")


CLI = ("capture", "--robot", "sim", "--algo", "rge-efr", "--episodes", 160, "--bootstrap", 40, "--seed", 5)


def test_a_killed_capture_resumes_to_the_uninterrupted_run(tmp_path):
    run(tmp_path / "whole", "rge-efr", 160, seed=5, bootstrap=40)
    out = tmp_path / "killed"
    proc = imgep(*CLI, "--out", out)
    wait_for_lines(out / "episodes.jsonl", 60, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    kept = len(read_run(out).records)
    assert kept >= 60
    again = imgep(*CLI, "--out", out, "--resume")
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode == 0, stderr
    assert "160 of 160 episodes" in stdout
    assert_same_log(tmp_path / "whole", out)
    kinds = [e["kind"] for e in read_run(out).events()]
    assert "resumed" in kinds and kinds[-1] == "finished"


def test_ctrl_c_stops_after_the_current_episode(tmp_path):
    out = tmp_path / "stopped"
    proc = imgep(*CLI, "--out", out)
    wait_for_lines(out / "episodes.jsonl", 30, proc)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "--resume continues" in stderr
    log = read_run(out)
    assert log.torn is None and 30 <= len(log.records) < 160
    assert log.events()[-1]["kind"] == "stopped"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "rge-vae"], "--algo rge-vae: needs a trained model, --vae FILE"),
        (["--algo", "rpe", "--vae", "x.npz"], "--vae x.npz: --algo rpe does not use a trained model"),
        (["--algo", "rge-efr", "--online-epochs", "3"], "--online-epochs: only rge-online and rge-continual train"),
        (["--algo", "rge-efr", "--retrain-every", "3"], "--retrain-every: applies to rge-continual only"),
        (["--algo", "rge-efr-rare", "--goal-sampler", "normal"], "rge-efr-rare samples rare goals"),
        (["--algo", "rpe", "--resume"], "--resume: {out} holds no robot log"),
        (["--algo", "rpe", "--episodes", "0"], "argument --episodes: must be a positive integer"),
        (["--algo", "mge-efr"], "argument --algo: invalid choice: 'mge-efr'"),
    ],
)
def test_bad_capture_flags_fail_with_one_line(tmp_path, args, message):
    out = tmp_path / "out"
    proc = imgep("capture", "--robot", "sim", "--out", out, *args)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert message.format(out=out) in stderr and len(stderr.strip().splitlines()) == 1
    assert not (out / "episodes.jsonl").exists()


def test_a_folder_with_files_is_not_overwritten(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    proc = imgep("capture", "--robot", "sim", "--algo", "rpe", "--out", out)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "already holds files" in stderr
    assert (out / "notes.txt").read_text() == "mine"
