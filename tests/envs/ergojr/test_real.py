"""`imgep capture --robot ergojr` end to end: a real serial device (the XL-320 emulator on a pseudo-terminal) and an
OpenCV video file of simulator-rendered frames as the camera; the log is the archived format; faults stop the arm."""

import subprocess
import sys

import cv2
import numpy as np
import pytest

from imgep.envs.ergojr.camera import render_frame
from imgep.formats.robotlog import read_run
from imgep.hardware.dxl import protocol as p
from imgep.hardware.dxl.emulator import Chain, PtyEmulator
from imgep.robot_results import collect, frame_points
from imgep.vision.camera import CameraConfig


@pytest.fixture
def video(tmp_path):
    """An MJPG video of the arena with the ball at 8 places on its track."""
    path = tmp_path / "arena.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (176, 144))
    for angle in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        writer.write(render_frame(145 * np.array([np.cos(angle), np.sin(angle)]), None, CameraConfig()))
    writer.release()
    return path


def capture(emu, video, out, *extra):
    args = [
        "capture",
        "--robot",
        "ergojr",
        "--port",
        emu.port,
        "--camera",
        video,
        "--algo",
        "rge-efr",
        "--episodes",
        6,
        "--bootstrap",
        3,
        "--period",
        0.002,
        "--reset-seconds",
        0.01,
        "--settle-seconds",
        0,
        "--out",
        out,
        *extra,
    ]
    return subprocess.run([sys.executable, "-m", "imgep", *map(str, args)], capture_output=True, text=True,
                          timeout=120)  # fmt: skip


def torque_off_everywhere(emu):
    return emu.chain.writes(p.TORQUE_ENABLE_ADDR) == dict.fromkeys(range(1, 7), b"\x00")


def test_a_short_session_on_the_emulated_arm_writes_the_robot_log(tmp_path, video):
    with PtyEmulator(Chain()) as emu:
        done = capture(emu, video, tmp_path / "run")
        assert done.returncode == 0, done.stderr
        assert torque_off_everywhere(emu)  # the last thing the command did
        goals = [i for i in emu.chain.instructions if i.instruction == p.Instruction.SYNC_WRITE]
    log = read_run(tmp_path / "run", check_images=True)
    m = log.manifest
    assert m["robot"] == "poppy-ergojr" and m["source"] == "hardware" and m["port"] == emu.port
    assert [motor["model"] for motor in m["motors"]] == [350] * 6 and m["baudrate"] == 1_000_000
    assert len(log.records) == 6 and "sim" not in log.records[0] and "health" in log.records[0]
    assert len(log.records[0]["measured_deg"]) == 40 and len(goals) > 6 * 40
    assert np.isfinite(frame_points(log, "arena-xy")).all()  # the ball was found in every outcome frame
    results = collect(tmp_path)  # what make figures reads: the hardware log like the archived ones
    assert [(r["robot"], r["source"], r["episodes"]) for r in results["runs"]] == [("poppy-ergojr", "hardware", 6)]


def test_a_dry_run_moves_nothing(tmp_path, video):
    with PtyEmulator(Chain()) as emu:
        done = capture(emu, video, tmp_path / "run", "--dry-run")
        assert done.returncode == 0, done.stderr
        assert "torque off" in done.stdout and "ball found" in done.stdout
        assert not emu.chain.writes(p.GOAL_POSITION_ADDR)
    assert not (tmp_path / "run" / "episodes.jsonl").exists()


def test_an_overheating_motor_stops_the_run_with_the_torque_off_and_the_log_whole(tmp_path, video):
    with PtyEmulator(Chain()) as emu:
        emu.chain.motors[2].temperature = 70.0  # past the firmware's 65 °C: the overheating shutdown
        done = capture(emu, video, tmp_path / "run")
        assert done.returncode == 2
        assert done.stderr.strip().splitlines()[-1] == "error: imgep capture: motor 2: hardware error overheating"
        assert torque_off_everywhere(emu)
        log = read_run(tmp_path / "run")
        assert log.torn is None and log.events()[-1]["kind"] == "fault"
        emu.chain.motors[2].temperature = 30.0  # cooled down and rebooted: --resume continues the same log
        emu.chain.motors[2].reboot()
        again = capture(emu, video, tmp_path / "run", "--resume")
        assert again.returncode == 0, again.stderr
    assert len(read_run(tmp_path / "run").records) == 6


def test_a_missing_motor_is_a_one_line_error_naming_it(tmp_path, video):
    chain = Chain()
    chain.unplug(4)
    with PtyEmulator(chain) as emu:
        done = capture(emu, video, tmp_path / "run")
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert "motor 4: ping" in done.stderr


def imgep(*args):
    return subprocess.run([sys.executable, "-m", "imgep", *map(str, args)], capture_output=True, text=True,
                          timeout=120)  # fmt: skip


def test_calibrate_writes_the_file_capture_uses(tmp_path, video):
    done = imgep("calibrate", "--camera", video, "--frames", 6, "--out", tmp_path / "calib.json",
                 "--overlays", tmp_path / "overlays")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "arena centre [88.0, 72.0] px" in done.stdout and "ball found in 100% of 6 frames" in done.stdout
    assert len(list((tmp_path / "overlays").glob("overlay_*.png"))) == 6
    with PtyEmulator(Chain()) as emu:
        run = capture(emu, video, tmp_path / "run", "--calibration", tmp_path / "calib.json")
        assert run.returncode == 0, run.stderr
    assert read_run(tmp_path / "run").manifest["calibration"]["centre_px"] == pytest.approx([88.0, 72.0], abs=0.1)
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with PtyEmulator(Chain()) as emu:
        refused = capture(emu, video, tmp_path / "other", "--calibration", bad)
    assert refused.returncode == 2 and f"calibration file {bad}" in refused.stderr


def long_run_started(emu, video, out, episodes: int) -> subprocess.Popen:
    """A 500-episode RPE capture in a subprocess, once its log holds ``episodes`` episodes."""
    import time

    args = ["capture", "--robot", "ergojr", "--port", emu.port, "--camera", video, "--algo", "rpe", "--episodes", 500,
            "--period", 0.002, "--reset-seconds", 0.01, "--settle-seconds", 0, "--out", out]  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "imgep", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while not (out / "episodes.jsonl").is_file() or (out / "episodes.jsonl").read_bytes().count(b"\n") < episodes:
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    return proc


def test_a_stop_file_ends_the_run_after_the_episode_with_the_torque_off(tmp_path, video):
    out = tmp_path / "run"
    with PtyEmulator(Chain()) as emu:
        proc = long_run_started(emu, video, out, episodes=2)
        (out / "STOP").write_text("")  # the e-stop of the README: from another terminal
        _, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 130 and "--resume continues" in stderr
        assert torque_off_everywhere(emu)
    log = read_run(out)
    assert log.events()[-1]["kind"] == "stopped" and 2 <= len(log.records) < 500


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        (lambda chain: chain.faults.drop_ids.add(3), "motor 3: "),  # stops answering
        (lambda chain: chain.faults.corrupt_ids.add(5), "motor 5: "),  # every reply garbled
        (lambda chain: setattr(chain.motors[6], "forced_error", 0x01), "motor 6: "),  # an error bit in its status
    ],
)
def test_a_fault_mid_run_stops_it_with_the_torque_off_and_nothing_recorded_lost(tmp_path, video, fault, message):
    out = tmp_path / "run"
    with PtyEmulator(Chain()) as emu:
        proc = long_run_started(emu, video, out, episodes=3)
        fault(emu.chain)
        _, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 2
        assert stderr.strip().splitlines()[-1].startswith(f"error: imgep capture: {message}")
        assert torque_off_everywhere(emu)
    log = read_run(out, check_images=True)
    assert log.torn is None and len(log.records) >= 3 and log.events()[-1]["kind"] == "fault"
