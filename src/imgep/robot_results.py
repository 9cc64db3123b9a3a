"""Robot results: every log in a folder (archived or live, simulated or real) read into coverage curves per frame.

Coverage on the robot is the fraction of cells of a 30×30 grid reached by the ball's tracked end positions,
bootstrap included, leaving out the episodes where the tracker did not find the ball (spec robot.md section 3.3).
The paper does not say in which frame it cut the grid, so the frame is a parameter (``FRAMES``), each mapped to
[-1, 1]² before the grid is laid:

- ``arena-xy`` (the default, Figure 6's): the ball's centre about the arena centre in arena radii, both measured
  by the tracker (the run's calibration), x right and y up;
- ``polar``: the ball's distance from the arena centre in arena radii (0..1 -> -1..1) and its angle (-π..π ->
  -1..1), the authors' own state variables;
- ``crop-px``: the ball's pixel centre over the VAE's 128×128 crop window (spec reference-experiments section 6).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imgep.errors import ImgepError
from imgep.formats.robotlog import MANIFEST, read_run
from imgep.metrics import DEFAULT_GRID, checkpoints, coverage_curve
from imgep.portable import atan2, hypot

FRAMES = ("arena-xy", "polar", "crop-px")
DEFAULT_FRAME = "arena-xy"
EVERY = 50  # episodes between the curves' points
ORDER = ("rpe", "rge-efr", "rge-vae", "rge-online")  # the paper's robot conditions, in its order


def frame_points(log, frame: str) -> np.ndarray:
    """The outcome ball of every episode of ``log`` in ``frame``, (N, 2) in [-1, 1]²; NaN where it was not found."""
    if frame == "arena-xy":
        return floats(log, "outcome.ball.xy")
    px = floats(log, "outcome.ball.px")
    if frame == "crop-px":
        rows, cols = log.manifest["env"]["camera"]["crop_rows"], log.manifest["env"]["camera"]["crop_cols"]
        low, size = np.array([cols[0], rows[0]]), np.array([cols[1] - cols[0], rows[1] - rows[0]])
        return (px - low) / size * 2.0 - 1.0
    if frame == "polar":
        calibration = log.manifest["calibration"]
        v = px - np.asarray(calibration["centre_px"])
        r = hypot(v[:, 0], v[:, 1]) / calibration["radius_px"]
        return np.stack([2.0 * r - 1.0, atan2(v[:, 1], v[:, 0]) / np.pi], axis=1)
    raise ImgepError(f"unknown robot coverage frame {frame!r}; choose one of {', '.join(FRAMES)}")


def floats(log, path: str) -> np.ndarray:
    """A numeric column of a log as float64, missing values (a ball not found) NaN."""
    return np.asarray(log.column(path), dtype=np.float64)


def find_logs(folder: Path) -> list[Path]:
    """Every robot log folder directly under ``folder`` (those holding a manifest.json), sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ImgepError(f"{folder}: no such robot log folder")
    return sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".") and (p / MANIFEST).is_file())


def collect(folder: Path, *, grid: int = DEFAULT_GRID, every: int = EVERY) -> dict:
    """Coverage curves of every log under ``folder``, grouped by algorithm, in each frame; JSON-able.

    Runs of one algorithm must share the budget; the curves stop at it. Each run's entry names where it came
    from (``robot``, ``source``: simulator or hardware).
    """
    paths = find_logs(folder)
    if not paths:
        raise ImgepError(f"{folder}: holds no robot logs (folders with a manifest.json)")
    runs, groups = [], {frame: {} for frame in FRAMES}
    budgets: dict[str, int] = {}
    for path in paths:
        log = read_run(path)
        m = log.manifest
        n = len(log.records)
        if budgets.setdefault(m["algo"], n) != n:
            raise ImgepError(f"{path}: {n} episodes, other {m['algo']} runs have {budgets[m['algo']]}; compare runs "
                             "of one budget")  # fmt: skip
        marks = checkpoints(n, every)
        detected = log.column("outcome.ball.detected").astype(bool)
        moved = _sim_moved(log)
        runs.append({"name": path.name, "algo": m["algo"], "seed": m["seed"], "robot": m["robot"],
                     "source": m.get("source"), "episodes": n, "archived": "archive" in m,
                     "bootstrap": m["explore"]["bootstrap"],
                     "detected": float(detected.mean()), "ball_moved": moved,
                     "calibration": m.get("calibration")})  # fmt: skip
        for frame in FRAMES:
            points = frame_points(log, frame)
            entry = groups[frame].setdefault(m["algo"], {"seeds": [], "runs": [], "coverage": [], "final": []})
            curve = coverage_curve(np.where(detected[:, None], points, np.nan), marks, grid)
            entry["seeds"].append(m["seed"])
            entry["runs"].append(path.name)
            entry["coverage"].append(curve.tolist())
            entry["final"].append(float(curve[-1]))
        groups.setdefault("_episodes", {})[m["algo"]] = marks.tolist()
    episodes = groups.pop("_episodes")
    return {"folder": str(folder), "grid": grid, "frames": list(FRAMES), "default_frame": DEFAULT_FRAME,
            "episodes": episodes, "runs": runs, "groups": groups}  # fmt: skip


def _sim_moved(log) -> float | None:
    """The fraction of episodes in which the simulated ball moved (None for hardware logs: no ground truth)."""
    if log.manifest.get("source") != "simulator":
        return None
    return float(log.column("sim.moved").astype(bool).mean())


def final_coverage(results: dict, frame: str) -> dict[str, np.ndarray]:
    """Final coverage per algorithm in ``frame``: {algo: (n_runs,)}."""
    return {algo: np.asarray(e["final"]) for algo, e in results["groups"][frame].items()}


def curves(results: dict, frame: str) -> dict[str, dict]:
    """The Figure 6 curves of ``frame``, RPE, RGE-EFR, RGE-VAE, RGE-Online first:
    {algo: {"episodes", "coverage" (n_runs, K), "runs"}}."""
    group = results["groups"][frame]
    order = [a for a in ORDER if a in group] + sorted(set(group) - set(ORDER))
    return {a: {"episodes": results["episodes"][a], "coverage": np.asarray(group[a]["coverage"]),
                "runs": group[a]["runs"]} for a in order}  # fmt: skip


def sources(results: dict) -> str:
    """Which kind of robot the logs came from, in words (the report names it)."""
    kinds = sorted({f"{r['robot']} ({r['source']})" for r in results["runs"]})
    return ", ".join(kinds)
