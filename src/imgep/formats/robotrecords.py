"""Robot log records <-> the explorer's history: where each history column lives in an ``episodes.jsonl`` record.

A record (schema 1) is one episode: its labels (phase, module, goal, the parameters and the encodings the
explorer used) and what the robot measured, grouped as the README's "Robot logs" section lists. Environment fields
map to dotted paths (``outcome.ball.xy``); the 64×64 images go to the log's frames. A field a robot does not have
(the simulator's ``sim_*`` on hardware) is simply absent. Floats are written in full precision and NaN (a ball the
tracker did not find) as null, so that ``arrays`` gives back the history bit for bit, which resuming relies on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from imgep.contract import Field

FIELD_PATHS = {
    "ball": "outcome.ball.xy",
    "ball_px": "outcome.ball.px",
    "ball_detected": "outcome.ball.detected",
    "ball_state": "outcome.ball.state",
    "eef": "outcome.eef",
    "eef_m": "outcome.eef_m",
    "joints": "outcome.joints",
    "settle_s": "outcome.settle_s",
    "commands": "commanded_deg",
    "measured": "measured_deg",
    "context_state": "context.ball.state",
    "context_ball": "context.ball.xy",
    "context_px": "context.ball.px",
    "context_detected": "context.ball.detected",
    "max_temperature": "health.max_temperature_c",
    "min_voltage": "health.min_voltage_v",
    "overruns": "health.overruns",
    "bus_retries": "health.bus_retries",
    "sim_context_ball": "sim.context_ball_mm",
    "sim_ball": "sim.ball_mm",
    "sim_state": "sim.state",
    "sim_joints": "sim.joints",
    "sim_moved": "sim.moved",
    "sim_contact": "sim.contact",
    "sim_reseeded": "sim.reseeded",
}
IMAGE_NAMES = {"image": "outcome", "context_image": "context"}  # field -> the frame's name in the log


def _plain(value: np.ndarray) -> object:
    """An array as JSON: nested lists of Python scalars, NaN as None."""
    if value.dtype.kind == "f":
        out = value.astype(np.float64).tolist()
        return _nan_to_none(out) if np.isnan(value).any() else out
    return value.tolist()


def _nan_to_none(value: object) -> object:
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return None if isinstance(value, float) and value != value else value


def _put(record: dict, path: str, value: object) -> None:
    *parents, leaf = path.split(".")
    for key in parents:
        record = record.setdefault(key, {})
    record[leaf] = value


def get_path(record: dict, path: str) -> object:
    """The value at a dotted ``path`` of a record; KeyError naming the path when absent."""
    value: object = record
    for key in path.split("."):
        if not isinstance(value, dict) or key not in value:
            raise KeyError(path)
        value = value[key]
    return value


def to_record(episode: int, history, row: int, fields: Sequence[Field], phases: Sequence[str]) -> tuple[dict, dict]:
    """The log record of history row ``row`` (episode ``episode``) and its images {name: (64, 64, 3) uint8}."""
    record: dict = {"episode": episode, "phase": phases[history.phase[row]], "module": int(history.module[row])}
    goal, code = history.goal[row], history.encoding[row]
    record["goal"] = None if not goal.size or np.isnan(goal).all() else _plain(goal)
    record["code"] = None if not code.size or np.isnan(code).all() else _plain(code)
    if history.context_encoding is not None:
        context_code = history.context_encoding[row]
        record["context_code"] = None if np.isnan(context_code).all() else _plain(context_code)
    record["params"] = _plain(history.params[row])
    columns = {**history.outcomes, **history.contexts}
    images = {}
    for f in fields:
        if f.name in IMAGE_NAMES:
            images[IMAGE_NAMES[f.name]] = columns[f.name][row]
        else:
            _put(record, FIELD_PATHS[f.name], _plain(np.asarray(columns[f.name][row])))
    return record, images


def arrays(records: Sequence[dict], images, fields: Sequence[Field], phases: Sequence[str], goal_dim: int,
           context_dim: int = 0) -> dict[str, np.ndarray]:  # fmt: skip
    """History arrays (what ``Explorer.replay`` takes) of ``records``; ``images(episode)`` gives their frames."""
    n = len(records)
    out: dict[str, np.ndarray] = {
        "params": np.array([r["params"] for r in records], dtype=np.float64).reshape(n, -1),
        "phase": np.array([phases.index(r["phase"]) for r in records], dtype=np.uint8),
        "module": np.array([r["module"] for r in records], dtype=np.int16),
        "encoding": _stack([r.get("code") for r in records], goal_dim),
        "goal": _stack([r.get("goal") for r in records], goal_dim),
    }
    if context_dim:
        out["context_encoding"] = _stack([r.get("context_code") for r in records], context_dim)
    frames = [images(r["episode"]) for r in records] if any(f.name in IMAGE_NAMES for f in fields) else []
    for f in fields:
        if f.name in IMAGE_NAMES:
            column = [frame[IMAGE_NAMES[f.name]] for frame in frames]
            out[f.name] = np.stack(column).astype(f.dtype) if column else np.empty((0, *f.shape), f.dtype)
        else:
            values = [get_path(r, FIELD_PATHS[f.name]) for r in records]
            out[f.name] = _column(values, f)
    return out


def _column(values: list, field: Field) -> np.ndarray:
    if np.dtype(field.dtype).kind == "f":
        data = np.array(_none_to_nan(values), dtype=np.float64)
    else:
        data = np.array(values)
    return data.astype(field.dtype).reshape(len(values), *field.shape)


def _none_to_nan(value: object) -> object:
    if isinstance(value, list):
        return [_none_to_nan(v) for v in value]
    return np.nan if value is None else value


def _stack(values: list, dim: int) -> np.ndarray:
    out = np.full((len(values), dim), np.nan)
    for i, v in enumerate(values):
        if v is not None:
            out[i] = _none_to_nan(v)
    return out
