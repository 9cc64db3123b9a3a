"""Wall times of a build's steps and its critical path (``make figures`` prints it at the end).

``python -m imgep.buildtimes record LOG TARGET [PREREQUISITE ...] -- COMMAND ...`` runs COMMAND and appends one
JSON line to LOG: the target, its prerequisites, start and end (Unix seconds) and the exit status.  Steps run side
by side under ``make -j``, so each line is a single ``write`` on a file opened for appending.

``python -m imgep.buildtimes start LOG`` marks the start of a build; ``python -m imgep.buildtimes critical-path LOG
[--since SECONDS]`` prints the chain of steps of the last build (or of those started since SECONDS) that set its
wall time: from the step that ended last, back through the prerequisite that ended last, and so on.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path


def record(log: Path, target: str, prerequisites: list[str], command: list[str]) -> int:
    """Run ``command``; append its timing to ``log``; return its exit status."""
    start = time.time()
    status = subprocess.call(command)
    _append(log, {"target": target, "needs": prerequisites, "start": start, "end": time.time(), "status": status})
    return status


def mark_start(log: Path) -> None:
    """Record that a build starts now: ``read_steps`` reads the steps after the last such mark."""
    _append(log, {"build_start": time.time()})


def _append(log: Path, entry: dict) -> None:
    log.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    try:
        os.write(fd, (json.dumps(entry) + "\n").encode())
    finally:
        os.close(fd)


def read_steps(log: Path, since: float | None = None) -> dict[str, dict]:
    """The latest successful record of each target started at or after ``since`` (default: the last build start)."""
    entries = []
    for number, line in enumerate(Path(log).read_text().splitlines(), 1):
        try:
            entries.append(json.loads(line))
        except ValueError:
            raise ValueError(f"{log}: line {number} is not JSON") from None
    if since is None:
        since = max((e["build_start"] for e in entries if "build_start" in e), default=0.0)
    return {e["target"]: e for e in entries if "target" in e and e["status"] == 0 and e["start"] >= since}


def critical_path(steps: dict[str, dict]) -> list[dict]:
    """The steps, first to last, whose chain of prerequisites ends last."""
    if not steps:
        return []
    step = max(steps.values(), key=lambda s: s["end"])
    chain = [step]
    while True:
        timed = [steps[n] for n in step["needs"] if n in steps]
        if not timed:
            return chain[::-1]
        step = max(timed, key=lambda s: s["end"])
        chain.append(step)


def format_path(steps: dict[str, dict]) -> str:
    chain = critical_path(steps)
    if not chain:
        return "critical path: no timed steps"
    origin = min(s["start"] for s in steps.values())
    busy = sum(s["end"] - s["start"] for s in steps.values())
    wall = max(s["end"] for s in steps.values()) - origin
    lines = [f"critical path ({wall / 60:.1f} min wall, {busy / 60:.1f} min of steps in all, "
             f"{len(steps)} steps):"]  # fmt: skip
    for s in chain:
        lines.append(f"  {s['start'] - origin:7.0f} s -> {s['end'] - origin:7.0f} s  "
                     f"{s['end'] - s['start']:6.0f} s  {s['target']}")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if len(argv) >= 4 and argv[0] == "record" and "--" in argv:
        split = argv.index("--")
        return record(Path(argv[1]), argv[2], argv[3:split], argv[split + 1 :])
    if len(argv) == 2 and argv[0] == "start":
        mark_start(Path(argv[1]))
        return 0
    if len(argv) in (2, 4) and argv[0] == "critical-path":
        since = float(argv[3]) if len(argv) == 4 and argv[2] == "--since" else None
        print(format_path(read_steps(Path(argv[1]), since)))
        return 0
    print(__doc__.strip().splitlines()[2], file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
