"""The archive of robot logs that ships in git (``robot_logs/``): complete runs, compacted by ``robotlog.archive_run``.

What each archived run keeps (the README's "Robot logs" section says the same):

- every run: each episode's labels (phase, module), timestamps, the context and outcome ball as tracked (pixels,
  arena frame, polar state, detected flag), the end effector and final joints from the measured angles, the settle
  wait, and the simulator's truth (ball centres, moved, contact, re-seeded): all that the figures, the tests and
  an audit of the coverage need;
- seeds below ``full_trials`` (seed 0 by default) also keep the 48 parameters, goals and encodings of every
  episode, and the measured joint trajectories and 64×64 context/outcome images of every ``image_every``-th one;
- left out everywhere: the commanded joint trajectories (the DMP of the parameters recomputes them exactly), the
  simulator's ball velocity and final joints (only a resumed live run needs them), and the other runs' parameters,
  encodings, trajectories and images.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from imgep.formats.robotlog import MANIFEST, LogError, archive_run, read_run

FULL_ONLY = ("params", "goal", "code", "context_code")  # kept in the full trials only
NEVER = ("commanded_deg",)  # recomputed from the parameters
SIM_LIVE_ONLY = ("state", "joints")  # of the "sim" block: what resuming a live run needs, nothing else


def keep_record(full: bool, trajectories: bool):
    """The ``keep`` of ``archive_run``: drops what the archive leaves out of a record (edits it in place)."""

    def keep(record: dict) -> dict:
        for key in NEVER + (() if full else FULL_ONLY):
            record.pop(key, None)
        if not trajectories:
            record.pop("measured_deg", None)
        for key in SIM_LIVE_ONLY:
            record.get("sim", {}).pop(key, None)
        return record

    return keep


def run_name(manifest: dict) -> str:
    """The archived folder's name: robot kind, algorithm and seed (``sim-rge-vae-s03``)."""
    robot = "sim" if manifest.get("source") == "simulator" else manifest["robot"]
    return f"{robot}-{manifest['algo']}-s{manifest['seed']:02d}"


def archive_runs(runs: list[Path], out: Path, *, full_trials: int = 1, image_every: int = 25) -> dict:
    """Archive complete live logs ``runs`` into ``out``, each on its own (``make robot-logs`` archives each run as
    soon as it ends). An archived run of the same name is replaced only when it came from the simulator (make
    robot-logs regenerates those); a hardware log is never overwritten."""
    out = Path(out)
    logs = [read_run(r) for r in runs]
    for log in logs:
        if len(log.records) != log.manifest.get("episodes"):
            raise LogError(f"{log.folder}: {len(log.records)} of {log.manifest.get('episodes')} episodes recorded; "
                           "archive complete runs only (finish it with imgep capture --resume)")  # fmt: skip
    total = {"runs": 0, "episodes": 0, "images": 0, "bytes": 0}
    out.mkdir(parents=True, exist_ok=True)
    for log in logs:
        summary = _archive_one(log, out, log.manifest["seed"] < full_trials, image_every)
        for key in ("episodes", "images", "bytes"):
            total[key] += summary[key]
        total["runs"] += 1
    return total


def _archive_one(log, out: Path, full: bool, image_every: int) -> dict:
    name = run_name(log.manifest)
    target, staging = out / name, out / f".{name}.staging"
    if target.exists():
        old = read_run(target).manifest if (target / MANIFEST).is_file() else {}
        if old.get("source") != "simulator":
            raise LogError(f"{target}: holds a log that did not come from the simulator; it is never replaced")
    shutil.rmtree(staging, ignore_errors=True)
    episodes = list(range(0, len(log.records), image_every)) if full else []
    trajectories = set(episodes)
    keep_full, keep_reduced = keep_record(full, True), keep_record(full, False)
    keep = lambda r: (keep_full if r["episode"] in trajectories else keep_reduced)(r)  # noqa: E731
    what = "reduced: no parameters, encodings, trajectories or images"
    if full:
        what = f"whole but the commanded trajectories; measured trajectories and images every {image_every} episodes"
    summary = archive_run(log.folder, staging, keep=keep, image_episodes=episodes, fields=what,
                          note="see imgep.formats.robotarchive and the README's Robot logs section")  # fmt: skip
    if target.exists():
        shutil.rmtree(target)
    staging.rename(target)
    return summary
