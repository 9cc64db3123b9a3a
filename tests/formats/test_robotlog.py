"""The robot log format (formats/robotlog.py): round trips, crash safety (torn tails, SIGKILL), bad input, archiving."""

import gzip
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from imgep.errors import ImgepError
from imgep.formats.robotlog import (
    ARCHIVED_EPISODES,
    EPISODES,
    EVENTS,
    FRAMES,
    MANIFEST,
    SCHEMA,
    SCHEMA_VERSION,
    LogError,
    RunWriter,
    TornTailWarning,
    archive_run,
    read_events,
    read_run,
)

MANIFEST_IN = {"robot": {"kind": "simulator", "motor_limits": [[-150, 150], [-90, 125]]}, "algo": "rge-vae", "seed": 7}
EXACT = [0.1, 1 / 3, -0.0, 5e-324, 1e308, 2.0**-1074 * 3, 123456789.123456789]


def make_record(episode: int) -> dict:
    """A record like the runner's, with floats that only an exact encoding round-trips."""
    rng = np.random.default_rng(episode)
    ball = None if episode % 4 == 3 else {"px": rng.uniform(0, 176, 2).tolist(), "detected": True}
    return {
        "episode": episode,
        "params": rng.uniform(-1, 1, 48).tolist() + EXACT,
        "outcome": {"ball": ball, "eef": rng.normal(size=3).tolist()},
        "settle_wait_s": 3.0 if episode % 2 else None,
    }


def make_images(episode: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1000 + episode)
    return {name: rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for name in ("context", "outcome")}


def write_log(folder, episodes: int, start: int = 0, writer: RunWriter | None = None) -> None:
    with writer or RunWriter.create(folder, MANIFEST_IN) as w:
        for episode in range(start, episodes):
            w.append(make_record(episode), make_images(episode))


def assert_log(log, episodes: int) -> None:
    """``log`` holds exactly the first ``episodes`` episodes of make_record/make_images."""
    assert len(log.records) == episodes
    for episode, record in enumerate(log.records):
        assert {k: v for k, v in record.items() if k != "images"} == make_record(episode)
        images, expected = log.images(episode), make_images(episode)
        assert images.keys() == expected.keys()
        assert all(np.array_equal(images[name], expected[name]) for name in expected)


def strict_read(folder, **kwargs):
    """read_run, failing on any warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return read_run(folder, **kwargs)


@pytest.fixture
def run(tmp_path):
    """A finished log of 6 episodes."""
    folder = tmp_path / "run"
    write_log(folder, 6)
    return folder


# --- round trip -------------------------------------------------------------------------------------------------


def test_round_trip(tmp_path):
    folder = tmp_path / "run"
    with RunWriter.create(folder, MANIFEST_IN) as w:
        w.event("calibrated", arena_px=[88.0, 72.5])
        for episode in range(6):
            w.append(make_record(episode), make_images(episode))
        w.append({"episode": 6, "joints": np.array([1.5, -2.25]), "temp": np.float32(41.5)})  # numpy -> JSON
        assert w.episodes == 7
        w.event("stop", reason="done")
    log = strict_read(folder, check_images=True)
    assert log.manifest == {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, **MANIFEST_IN}
    assert log.torn is None and not log.archived
    assert_log(type(log)(log.folder, log.manifest, log.records[:6]), 6)
    params = log.records[0]["params"][-len(EXACT) :]
    assert [x.hex() for x in params] == [x.hex() for x in EXACT] and math.copysign(1, params[2]) == -1
    assert log.records[6] == {"episode": 6, "joints": [1.5, -2.25], "temp": 41.5} and log.images(6) == {}
    assert [(e["kind"], e.get("reason")) for e in log.events()] == [("calibrated", None), ("stop", "done")]
    assert log.events()[0]["arena_px"] == [88.0, 72.5] and log.events()[0]["t"].endswith("+00:00")
    assert read_events(folder) == log.events()


def test_read_events_needs_a_log_but_not_its_episodes(tmp_path, run):
    with RunWriter.resume(run)[0] as w:
        w.event("stop", reason="done")
    (run / EPISODES).write_bytes(b"not json\n" + (run / EPISODES).read_bytes())  # read_run would refuse it
    assert [e["kind"] for e in read_events(run)] == ["resumed", "stop"]
    with pytest.raises(LogError, match="no such robot log folder"):
        read_events(tmp_path / "absent")
    (run / MANIFEST).unlink()
    with pytest.raises(LogError, match=MANIFEST):
        read_events(run)


def test_column(run):
    log = read_run(run)
    px = log.column("outcome.ball.px")  # episode 3 has no ball: NaN
    assert px.shape == (6, 2) and np.isnan(px[3]).all() and px[0].tolist() == make_record(0)["outcome"]["ball"]["px"]
    assert log.column("episode").tolist() == list(range(6)) and log.column("episode").dtype.kind == "i"
    assert np.isnan(log.column("settle_wait_s")[::2]).all() and (log.column("settle_wait_s")[1::2] == 3).all()
    with pytest.raises(LogError, match=r"episodes\.jsonl: no record has 'outcome\.bal'"):
        log.column("outcome.bal")


def test_channel_order_is_kept(tmp_path):
    red = np.zeros((64, 64, 3), np.uint8)
    red[..., 0] = 255
    with RunWriter.create(tmp_path / "run", MANIFEST_IN) as w:
        w.append({"episode": 0}, {"outcome": red})
    assert np.array_equal(read_run(tmp_path / "run").images(0)["outcome"], red)


# --- torn tails and resume --------------------------------------------------------------------------------------


def cut_last_line(folder) -> None:
    data = (folder / EPISODES).read_bytes()
    last = data.rstrip(b"\n").rfind(b"\n") + 1
    (folder / EPISODES).write_bytes(data[: last + (len(data) - last) // 2])


def no_newline(folder) -> None:
    (folder / EPISODES).write_bytes((folder / EPISODES).read_bytes()[:-1])


def garbage_last_line(folder) -> None:
    data = (folder / EPISODES).read_bytes()
    (folder / EPISODES).write_bytes(data[: data.rstrip(b"\n").rfind(b"\n") + 1] + b'{"episode": 5, "par\n')


def cut_frames(folder) -> None:
    with open(folder / FRAMES, "r+b") as f:
        f.truncate(os.path.getsize(folder / FRAMES) - 100)


def damage_last_image(folder) -> None:
    with open(folder / FRAMES, "r+b") as f:
        f.seek(-10, os.SEEK_END)
        f.write(b"\x00" * 10)


@pytest.mark.parametrize("crash", [cut_last_line, no_newline, garbage_last_line, cut_frames, damage_last_image])
def test_torn_last_episode_is_dropped_with_a_warning(run, crash):
    crash(run)
    with pytest.warns(TornTailWarning, match=r"episodes\.jsonl: dropped the torn last episode 5 ") as caught:
        log = read_run(run, check_images=True)
    assert log.torn == str(caught[0].message)
    assert_log(log, 5)


def test_orphan_frame_bytes_are_ignored(run):
    """Images written, then the crash before their line: whole or half, the orphan frames are not an episode."""
    with RunWriter.resume(run)[0] as w:
        w.append(make_record(6), make_images(6))
    data = (run / EPISODES).read_bytes()
    (run / EPISODES).write_bytes(data[: data.rstrip(b"\n").rfind(b"\n") + 1])
    assert_log(strict_read(run, check_images=True), 6)
    cut_frames(run)
    assert_log(strict_read(run, check_images=True), 6)


@pytest.mark.parametrize("crash", [cut_last_line, garbage_last_line, cut_frames])
def test_resume_after_a_crash_equals_an_uninterrupted_run(tmp_path, crash):
    write_log(tmp_path / "whole", 10)
    folder = tmp_path / "crashed"
    write_log(folder, 8)
    crash(folder)
    with pytest.warns(TornTailWarning, match="episode 7"):
        writer, log = RunWriter.resume(folder)
    assert len(log.records) == writer.episodes == 7
    write_log(folder, 10, start=7, writer=writer)
    resumed, whole = strict_read(folder, check_images=True), strict_read(tmp_path / "whole")
    assert resumed.records == whole.records  # image references included: the orphan bytes were cut from frames.bin
    assert (folder / FRAMES).read_bytes() == (tmp_path / "whole" / FRAMES).read_bytes()
    assert_log(resumed, 10)
    truncated, resumed_event = resumed.events()
    assert truncated["kind"] == "truncated" and truncated["episode"] == 7 and "episode 7" in truncated["reason"]
    assert set(truncated["dropped_bytes"]) <= {EPISODES, FRAMES} and resumed_event["kind"] == "resumed"


def test_resume_drops_a_torn_event(run):
    with open(run / EVENTS, "ab") as f:
        f.write(b'{"t": "2026-01-01T00:00:00+00:00", "kind": "fau')
    with pytest.warns(TornTailWarning, match=r"events\.jsonl: dropped a torn last event"):
        assert read_run(run).events() == []
    RunWriter.resume(run)[0].close()
    events = strict_read(run).events()
    assert [e["kind"] for e in events] == ["truncated", "resumed"] and EVENTS in events[0]["dropped_bytes"]


def test_a_failed_write_stops_the_writer_until_resumed(run):
    """A disk-full error halfway through a line: nothing may be glued to that half line."""
    writer, _ = RunWriter.resume(run)
    write = writer._write

    def half_then_fail(name, data):
        if name != EPISODES:
            return write(name, data)
        write(name, data[: len(data) // 2])
        raise OSError(28, "No space left on device")

    writer._write = half_then_fail
    with pytest.raises(OSError, match="No space"):
        writer.append(make_record(6), make_images(6))
    with pytest.raises(LogError, match=r"episode 6: an earlier write failed .*resume the log"):
        writer.append(make_record(6), make_images(6))
    writer.close()
    with pytest.warns(TornTailWarning, match="episode 6"):
        writer, _ = RunWriter.resume(run)
    write_log(run, 7, start=6, writer=writer)
    assert_log(strict_read(run, check_images=True), 7)


SCRIPT = """
import sys
import numpy as np
from imgep.formats.robotlog import RunWriter
folder, start = sys.argv[1], sys.argv[2]
writer = RunWriter.create(folder, {"robot": "sim", "algo": "rpe"}) if start == "create" else RunWriter.resume(folder)[0]
while True:
    rng = np.random.default_rng(writer.episodes)
    images = {name: rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for name in ("context", "outcome")}
    writer.append({"episode": writer.episodes, "x": rng.random()}, images)
"""


def check_killed_log(log) -> None:
    for episode, record in enumerate(log.records):
        rng = np.random.default_rng(episode)
        images = [rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in range(2)]
        assert record["x"] == rng.random()
        assert all(np.array_equal(a, b) for a, b in zip(log.images(episode).values(), images, strict=True))


def test_sigkill_at_a_random_moment_loses_at_most_the_episode_in_progress(tmp_path):
    folder, committed = tmp_path / "run", 0
    for round_ in range(3):
        proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(folder), "resume" if round_ else "create"])
        deadline = time.monotonic() + 30
        while not (folder / EPISODES).exists() or (folder / EPISODES).read_bytes().count(b"\n") < committed + 5:
            assert proc.poll() is None and time.monotonic() < deadline, "the writer died or stalled"
            time.sleep(0.002)
        time.sleep(random.uniform(0, 0.005))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TornTailWarning)  # a kill mid-line tears it: that is the point
            log = read_run(folder, check_images=True)
        assert len(log.records) >= committed + 5
        check_killed_log(log)
        committed = len(log.records)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TornTailWarning)
        writer, log = RunWriter.resume(folder)
    with writer:
        for _ in range(2):
            writer.append({"episode": writer.episodes, "x": np.random.default_rng(writer.episodes).random()})
    final = strict_read(folder, check_images=True)
    assert len(final.records) == len(log.records) + 2 >= committed + 2
    check_killed_log(type(final)(final.folder, final.manifest, final.records[:-2]))
    assert [e["kind"] for e in final.events()].count("resumed") == 3


# --- bad input --------------------------------------------------------------------------------------------------


def edit_manifest(folder, **changes) -> None:
    manifest = json.loads((folder / MANIFEST).read_text())
    (folder / MANIFEST).write_text(json.dumps(manifest | changes))


def edit_line(folder, index: int, edit) -> None:
    lines = (folder / EPISODES).read_text().splitlines(keepends=True)
    lines[index] = edit(lines[index])
    (folder / EPISODES).write_text("".join(lines))


def swap_lines(folder) -> None:
    lines = (folder / EPISODES).read_text().splitlines(keepends=True)
    lines[1], lines[2] = lines[2], lines[1]
    (folder / EPISODES).write_text("".join(lines))


BAD_LOGS = {
    "missing folder": (lambda f: os.rename(f, f.with_name("elsewhere")), "run: no such robot log folder"),
    "missing manifest": (lambda f: (f / MANIFEST).unlink(), "manifest.json: no such robot log manifest"),
    "manifest not JSON": (lambda f: (f / MANIFEST).write_text("{"), "manifest.json: not a valid"),
    "wrong schema": (lambda f: edit_manifest(f, schema="apex"), "manifest.json: schema 'apex'"),
    "schema_version 2": (lambda f: edit_manifest(f, schema_version=2), "manifest.json: schema_version 2; .* knows 1"),
    "missing episodes": (lambda f: (f / EPISODES).unlink(), r"episodes\.jsonl: missing"),
    "missing frames": (lambda f: (f / FRAMES).unlink(), r"frames\.bin: missing"),
    "middle line not JSON": (
        lambda f: edit_line(f, 2, lambda s: s[:40] + "\n"),
        r"episodes\.jsonl: line 3 is not JSON",
    ),
    "blank middle line": (lambda f: edit_line(f, 2, lambda s: "\n" + s), r"episodes\.jsonl: line 3 is not JSON"),
    "episodes out of order": (swap_lines, r"episodes\.jsonl: line 2 holds episode 2, expected 1"),
    "bad image refs": (
        lambda f: edit_line(f, 1, lambda s: s.replace('"images":{"context":[', '"images":{"context":[-')),
        r"episodes\.jsonl: episode 1: image references",
    ),
}


@pytest.mark.parametrize("case", BAD_LOGS)
def test_a_bad_log_is_a_one_line_error_naming_the_file(run, case):
    damage, message = BAD_LOGS[case]
    damage(run)
    with pytest.raises(LogError, match=message) as caught:
        read_run(run)
    assert "\n" not in str(caught.value) and isinstance(caught.value, ImgepError)


def damage_image_2(folder) -> None:
    offset = read_run(folder).records[2]["images"]["outcome"][0]
    with open(folder / FRAMES, "r+b") as f:
        f.seek(offset + 50)
        f.write(b"\xff\x00\xff")


def point_image_2_beyond_the_end(folder) -> None:
    edit_line(folder, 2, lambda s: json.dumps(json.loads(s) | {"images": {"context": [10**9, 300, 1]}}) + "\n")


@pytest.mark.parametrize(
    ("damage", "message"),
    [(damage_image_2, "crc32 mismatch"), (point_image_2_beyond_the_end, "beyond the end of the file")],
)
def test_a_bad_image_before_the_last_is_an_error_when_read(run, damage, message):
    damage(run)
    log = strict_read(run)  # the records themselves are intact: figures can still use them
    assert len(log.records) == 6
    pattern = rf"frames\.bin: episode 2 image '(context|outcome)': .*{message}"
    with pytest.raises(LogError, match=pattern):
        read_run(run, check_images=True)
    with pytest.raises(LogError, match=pattern):
        log.images(2)
    assert len(log.images(3)) == 2


def test_the_writer_refuses_bad_input(tmp_path, run):
    for manifest, message in [({"robot": "sim"}, r"lacks \['algo'\]"), ({**MANIFEST_IN, "schema": "x"}, "sets")]:
        with pytest.raises(LogError, match=f"manifest.json: the manifest {message}"):
            RunWriter.create(tmp_path / "new", manifest)
    assert not (tmp_path / "new").exists()
    with pytest.raises(LogError, match="run: exists and is not an empty folder"):
        RunWriter.create(run, MANIFEST_IN)
    with pytest.raises(LogError, match=r"episodes\.jsonl: another RunWriter"), RunWriter.resume(run)[0]:
        RunWriter.resume(run)
    writer, _ = RunWriter.resume(run)
    bad = [
        (({"episode": 7},), "the record's 'episode' must be 6 .*, got 7"),
        (({"episode": True},), "must be 6"),
        (({"episode": 6, "x": math.nan},), r"not JSON-able .*use None"),
        (({"episode": 6, "images": {}},), "'images' is the writer's key"),
        (({"episode": 6}, {"outcome": np.zeros((64, 64, 3))}), "image 'outcome' must be an H×W×3 uint8 RGB array"),
        (({"episode": 6}, {"": np.zeros((64, 64, 3), np.uint8)}), "image name '' must be"),
    ]
    for args, message in bad:
        with pytest.raises(LogError, match=rf"episodes\.jsonl: episode 6: .*{message}"):
            writer.append(*args)
    with pytest.raises(LogError, match=r"events\.jsonl: event 'x': 't' is the writer's key"):
        writer.event("x", t=1)
    writer.append({"episode": 6})  # nothing refused was written
    writer.close()
    with pytest.raises(LogError, match="the writer is closed"):
        writer.append({"episode": 7})
    log = strict_read(run)
    assert len(log.records) == 7 and log.records[6] == {"episode": 6}
    assert_log(type(log)(run, log.manifest, log.records[:6]), 6)


def test_resume_of_a_missing_log_names_it(tmp_path):
    with pytest.raises(LogError, match="nothing: no such robot log folder"):
        RunWriter.resume(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogError, match="manifest.json: no such robot log manifest"):
        RunWriter.resume(tmp_path / "empty")


# --- archiving --------------------------------------------------------------------------------------------------


def keep_ball(record: dict) -> dict:
    """What the shipped archives keep: the ball outcome, rounded (the figures' input)."""
    ball = record["outcome"]["ball"]
    return {"ball": None if ball is None else [round(v, 2) for v in ball["px"]]}


def test_archive(tmp_path):
    src, dst = tmp_path / "run", tmp_path / "archive"
    write_log(src, 40)
    summary = archive_run(src, dst, keep=keep_ball, image_episodes=[0, 39, 20], note="figure 6 input")
    assert summary["episodes"] == 40 and summary["images"] == 6
    source_bytes = sum(os.path.getsize(src / name) for name in (MANIFEST, EPISODES, FRAMES, EVENTS))
    assert summary["bytes"] == sum(os.path.getsize(p) for p in dst.iterdir()) < source_bytes / 10
    log = strict_read(dst, check_images=True)
    assert log.archived and sorted(p.name for p in dst.iterdir()) == sorted(
        [MANIFEST, ARCHIVED_EPISODES, FRAMES, EVENTS]
    )
    assert log.manifest["algo"] == "rge-vae" and log.manifest["schema_version"] == SCHEMA_VERSION
    block = log.manifest["archive"]
    assert block["fields"] == "reduced" and block["note"] == "figure 6 input" and block["image_episodes"] == [0, 20, 39]
    source = read_run(src)
    assert [{k: v for k, v in r.items() if k != "images"} for r in log.records] == [
        {"episode": r["episode"], **keep_ball(r)} for r in source.records
    ]
    for episode in range(40):
        images = log.images(episode)
        if episode in (0, 20, 39):
            assert all(np.array_equal(images[n], make_images(episode)[n]) for n in ("context", "outcome"))
        else:
            assert images == {} and "images" not in log.records[episode]
    assert np.isnan(log.column("ball")[3]).all()
    with pytest.raises(LogError, match="archive: archived logs are read-only"):
        RunWriter.resume(dst)
    with pytest.raises(LogError, match="archive: already archived"):
        archive_run(dst, tmp_path / "archive2", keep=keep_ball)


def test_archive_refuses_and_detects_damage(tmp_path, run):
    with pytest.raises(LogError, match=r"episodes\.jsonl: no episode 9"):
        archive_run(run, tmp_path / "a", keep=keep_ball, image_episodes=[9])
    with pytest.raises(LogError, match="keep must return a dict"):
        archive_run(run, tmp_path / "a", keep=lambda r: {"episode": 0})
    archive_run(run, tmp_path / "a", keep=keep_ball, fields="ball px rounded to 0.01")
    assert read_run(tmp_path / "a").manifest["archive"]["fields"] == "ball px rounded to 0.01"
    data = (tmp_path / "a" / ARCHIVED_EPISODES).read_bytes()
    (tmp_path / "a" / ARCHIVED_EPISODES).write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match=r"episodes\.jsonl\.gz: unreadable or damaged"):
        read_run(tmp_path / "a")
    (tmp_path / "a" / ARCHIVED_EPISODES).write_bytes(gzip.compress(b'{"episode": 0}\n{"epi'))
    with pytest.raises(LogError, match=r"episodes\.jsonl\.gz: damaged archive"):
        read_run(tmp_path / "a")
