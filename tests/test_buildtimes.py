"""The build's step log and its critical path."""

import json
import sys

import pytest

from imgep.buildtimes import critical_path, format_path, main, mark_start, read_steps, record


def step(target, needs, start, end, status=0):
    return {"target": target, "needs": needs, "start": start, "end": end, "status": status}


def test_the_critical_path_follows_the_prerequisite_that_ended_last():
    steps = {s["target"]: s for s in [
        step("data", [], 0, 10), step("vae", ["data"], 10, 200), step("betavae", ["data"], 10, 400),
        step("runs", ["spec", "vae", "betavae"], 400, 500), step("fig", ["runs"], 500, 530),
        step("fig1", [], 0, 30), step("report", ["fig1", "fig"], 530, 540),
    ]}  # fmt: skip
    assert [s["target"] for s in critical_path(steps)] == ["data", "betavae", "runs", "fig", "report"]
    text = format_path(steps)
    assert text.startswith("critical path (9.0 min wall,") and "  betavae\n" in text and "  vae\n" not in text
    assert critical_path({}) == [] and format_path({}) == "critical path: no timed steps"


def test_record_runs_the_command_and_appends_one_line(tmp_path):
    log = tmp_path / "b" / "times.jsonl"
    assert record(log, "t1", ["a", "b"], [sys.executable, "-c", "pass"]) == 0
    assert record(log, "t2", [], [sys.executable, "-c", "raise SystemExit(3)"]) == 3
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(x["target"], x["needs"], x["status"]) for x in lines] == [("t1", ["a", "b"], 0), ("t2", [], 3)]
    assert set(read_steps(log)) == {"t1"}  # a failed step is not part of the build
    assert read_steps(log, since=lines[0]["start"] + 1e6) == {}
    mark_start(log)  # a new build: the earlier steps are not part of it
    assert read_steps(log) == {}
    assert record(log, "t3", [], [sys.executable, "-c", "pass"]) == 0
    assert set(read_steps(log)) == {"t3"} and set(read_steps(log, since=0)) == {"t1", "t3"}


def test_command_line(tmp_path, capsys):
    log = tmp_path / "times.jsonl"
    assert main(["record", str(log), "t", "--", sys.executable, "-c", "pass"]) == 0
    assert main(["critical-path", str(log)]) == 0 and "  t\n" in capsys.readouterr().out + "\n"
    assert main(["start", str(log)]) == 0 and main(["critical-path", str(log)]) == 0
    assert "no timed steps" in capsys.readouterr().out
    assert main(["critical-path"]) == 2
    log.write_text("not json\n")
    with pytest.raises(ValueError, match="line 1 is not JSON"):
        read_steps(log)
