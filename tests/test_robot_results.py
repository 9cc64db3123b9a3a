"""Archived robot logs, the coverage read from them in each frame, and the report's robot claims."""

import json
import shutil

import numpy as np
import pytest

from imgep.algorithms import robot_explore_config
from imgep.envs import make_env
from imgep.errors import ImgepError
from imgep.formats.robotarchive import archive_runs
from imgep.formats.robotlog import LogError, read_run
from imgep.metrics import coverage
from imgep.robot_results import FRAMES, collect, frame_points
from imgep.robot_runner import capture

EPISODES = 80


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """Complete live logs: RPE and RGE-EFR, seeds 0 and 1."""
    root = tmp_path_factory.mktemp("live")
    for algo in ("rpe", "rge-efr"):
        for seed in (0, 1):
            capture(make_env("ergojr-sim"), algo=algo, explore=robot_explore_config(algo, EPISODES, bootstrap=30),
                    seed=seed, out=root / f"{algo}-{seed}")  # fmt: skip
    return root


@pytest.fixture(scope="module")
def archive(live, tmp_path_factory):
    out = tmp_path_factory.mktemp("archive")
    summary = archive_runs(sorted(live.iterdir()), out, full_trials=1, image_every=20)
    return out, summary


def test_the_archive_keeps_what_the_figures_need_and_is_small(live, archive):
    out, summary = archive
    assert summary["runs"] == 4 and summary["episodes"] == 4 * EPISODES
    assert sorted(p.name for p in out.iterdir()) == ["sim-rge-efr-s00", "sim-rge-efr-s01", "sim-rpe-s00",
                                                     "sim-rpe-s01"]  # fmt: skip
    live_bytes = sum(f.stat().st_size for f in live.rglob("*") if f.is_file())
    assert summary["bytes"] < live_bytes / 4
    full, reduced = read_run(out / "sim-rge-efr-s00"), read_run(out / "sim-rge-efr-s01")
    original = read_run(live / "rge-efr-0")
    assert full.archived and full.manifest["archive"]["image_episodes"] == [0, 20, 40, 60]
    assert "params" in full.records[5] and "measured_deg" not in full.records[5] and "measured_deg" in full.records[20]
    assert "params" not in reduced.records[5] and "commanded_deg" not in full.records[20]
    np.testing.assert_array_equal(full.images(20)["outcome"], original.images(20)["outcome"])
    assert full.images(5) == {}
    for frame in FRAMES:  # coverage from the archive is the live log's
        np.testing.assert_array_equal(frame_points(full, frame), frame_points(original, frame))


def test_archived_logs_are_read_only_and_never_replace_hardware_logs(live, archive, tmp_path):
    from imgep.formats.robotlog import RunWriter

    out, _ = archive
    with pytest.raises(LogError, match="read-only|archived"):
        RunWriter.resume(out / "sim-rpe-s00")
    again = tmp_path / "again"
    shutil.copytree(out, again)
    manifest = json.loads((again / "sim-rpe-s00" / "manifest.json").read_text())
    manifest["source"] = "hardware"
    (again / "sim-rpe-s00" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(LogError, match="did not come from the simulator"):
        archive_runs([live / "rpe-0"], again)
    archive_runs([live / "rpe-1"], again)  # a simulated archived run is regenerated in place


def test_coverage_in_each_frame_leaves_out_lost_balls(archive):
    out, _ = archive
    results = collect(out, every=20)
    assert results["default_frame"] == "arena-xy" and results["frames"] == list(FRAMES)
    assert {r["source"] for r in results["runs"]} == {"simulator"}
    for frame in FRAMES:
        entry = results["groups"][frame]["rge-efr"]
        assert entry["seeds"] == [0, 1] and len(entry["coverage"][0]) == len(results["episodes"]["rge-efr"])
        log = read_run(out / "sim-rge-efr-s00")
        points = frame_points(log, frame)
        seen = log.column("outcome.ball.detected").astype(bool)
        assert entry["final"][0] == coverage(points[seen])
        assert np.all((points[seen] >= -1) & (points[seen] <= 1))


def test_bad_robot_log_folders(tmp_path, archive):
    with pytest.raises(ImgepError, match="no such robot log folder"):
        collect(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ImgepError, match="holds no robot logs"):
        collect(tmp_path / "empty")
    out, _ = archive
    broken = tmp_path / "broken"
    shutil.copytree(out, broken)
    manifest = json.loads((broken / "sim-rpe-s00" / "manifest.json").read_text())
    manifest["schema_version"] = 7
    (broken / "sim-rpe-s00" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(LogError, match=r"sim-rpe-s00/manifest.json.*7"):
        collect(broken)


def test_archiving_an_incomplete_run_is_refused(tmp_path):
    from imgep.robot_runner import StopFlag

    stop = StopFlag()
    stop.requested = True
    capture(make_env("ergojr-sim"), algo="rpe", explore=robot_explore_config("rpe", 20), seed=0, out=tmp_path / "r",
            stop=stop)  # fmt: skip
    with pytest.raises(LogError, match="0 of 20 episodes recorded"):
        archive_runs([tmp_path / "r"], tmp_path / "out")
