"""Plots for the notebooks and ``make figures``: coverage curves (paper Figures 5 and 6) and reached-ball scatters.

Figures are built with ``matplotlib.figure.Figure`` directly, never pyplot, so this module neither picks nor
changes a backend: it works headless and a returned Figure displays as is in a notebook. Every plotting function
returns the figure and the numbers it plots; ``save_figure`` writes ``stem.png``, ``stem.pdf`` and a JSON
sidecar of those numbers (plus whatever provenance the caller adds, e.g. the run folders they came from).
"""

from __future__ import annotations

import io
import json
import math
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from imgep.algorithms import get_algorithm
from imgep.errors import ImgepError
from imgep.fileio import atomic_write

# seaborn "colorblind" palette, hard-coded so that plotting does not import seaborn (which imports pyplot);
# its grey (#949494) is kept for unknown algorithms, its pale pink and yellow are left out.
UNKNOWN_COLOR = "#949494"
COLORS = {
    "rpe": "#de8f05",
    "rge-efr": "#0173b2",
    "mge-efr": "#56b4e9",
    "rge-vae": "#029e73",
    "rge-online": "#cc78bc",
    "rge-betavae": "#d55e00",
    "mge-betavae": "#ca9161",
    "rge-continual": "#3b3b3b",  # beyond the paper; its rarity-biased twins share their base's colour, dotted
}
RARE_SUFFIX, RARE_LINESTYLE = "-rare", ":"
MOVED_TOL = 1e-6  # a point at least this far from the most common position counts as moved
PNG_DPI = 150


VARIANT_COLORS = ("#fbafe4", "#949494", "#ece133")  # an ALGO@TAG condition (another model), in order of its tag
VARIANT_LINESTYLE = "--"


def style(algo: str) -> dict:
    """Label (``imgep.algorithms``), colour and line style of ``algo``; an unknown name is its own label, in grey.
    ``ALGO@TAG`` (the algorithm with another model) is drawn dashed, in a colour of its own; a rarity-biased
    condition (``ALGO-rare``) dotted, in its base's colour."""
    try:
        label = get_algorithm(algo).label
    except ImgepError:
        return {"label": algo, "color": UNKNOWN_COLOR, "linestyle": "-"}
    base, _, tag = algo.partition("@")
    if not tag and base.endswith(RARE_SUFFIX):
        return {"label": label, "color": COLORS[base.removesuffix(RARE_SUFFIX)], "linestyle": RARE_LINESTYLE}
    if not tag:
        return {"label": label, "color": COLORS[base], "linestyle": "-"}
    color = VARIANT_COLORS[zlib.crc32(tag.encode()) % len(VARIANT_COLORS)]
    return {"label": label, "color": color, "linestyle": VARIANT_LINESTYLE}


def to_jsonable(obj):
    """``obj`` with numpy arrays and scalars turned into lists and Python numbers, tuples into lists, Paths into
    strings, recursively; number keys become the strings JSON would make of them (so that mixed keys still sort).
    Anything else is left as is, for ``json.dumps`` to accept or reject."""
    if isinstance(obj, Mapping):
        return {_json_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())  # tolist() of an object array may still hold numpy values
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _json_key(key):
    key = key.item() if isinstance(key, np.generic) else key
    return json.dumps(key) if isinstance(key, int | float | None) else key


def coverage_band(coverage: np.ndarray) -> dict:
    """Mean and inter-quartile range over runs of coverage curves (n_runs, K).

    Returns {"mean", "q25", "q75"}: (K,) lists of floats, and "n": n_runs.
    """
    coverage = np.asarray(coverage, dtype=float)
    if coverage.ndim != 2 or coverage.shape[0] == 0:
        raise ValueError(f"coverage must be (n_runs, K) with n_runs >= 1, got shape {coverage.shape}")
    q25, q75 = np.percentile(coverage, [25, 75], axis=0)
    return {
        "mean": coverage.mean(axis=0).tolist(),
        "q25": q25.tolist(),
        "q75": q75.tolist(),
        "n": int(coverage.shape[0]),
    }


def plot_coverage_curves(
    curves: dict[str, dict], *, title: str = "", reachable: float | None = None
) -> tuple[Figure, dict]:
    """Coverage against episodes, one mean line and inter-quartile band per algorithm, in the order given.

    ``curves[algo] = {"episodes": (K,) ints, "coverage": (n_runs, K) ratios}``, optionally with "runs": n_runs
    identifiers of the runs (recorded in the numbers under "runs"). ``reachable`` draws a dashed line at the
    largest reachable ratio (π/4 for the arm of reach 1 in [-1, 1]²).
    Returns the figure and {"episodes": {algo: [...]}, "bands": {algo: coverage_band}, "reachable",
    "order": [algo, ...]} ("order" because the sidecar's keys are sorted).
    """
    if not curves:
        raise ValueError("no curves to plot")
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    numbers: dict = {"episodes": {}, "bands": {}, "reachable": reachable, "order": list(curves)}
    top = 0.0 if reachable is None else float(reachable)
    for algo, curve in curves.items():
        episodes = np.asarray(curve["episodes"])
        coverage = np.asarray(curve["coverage"], dtype=float)
        if episodes.ndim != 1 or coverage.ndim != 2 or coverage.shape[1] != episodes.size:
            raise ValueError(f"{algo}: episodes {episodes.shape} and coverage {coverage.shape} do not match")
        band = coverage_band(coverage)
        st = style(algo)
        ax.fill_between(episodes, band["q25"], band["q75"], color=st["color"], alpha=0.25, linewidth=0)
        ax.plot(episodes, band["mean"], color=st["color"], linestyle=st["linestyle"], linewidth=1.5,
                label=f"{st['label']} (n={band['n']})")  # fmt: skip
        numbers["episodes"][algo] = episodes.astype(int).tolist()
        numbers["bands"][algo] = band
        if "runs" in curve:
            runs = to_jsonable(list(curve["runs"]))
            if len(runs) != band["n"]:
                raise ValueError(f"{algo}: {len(runs)} run identifiers for {band['n']} curves")
            numbers.setdefault("runs", {})[algo] = runs
        top = max(top, max(band["q75"], default=0.0))
    if reachable is not None:
        ax.axhline(reachable, color="black", linestyle="--", linewidth=1, label=f"max reachable ({reachable:.3f})")
    ax.set_ylim(0.0, min(1.0, 1.08 * top) if top > 0 else 1.0)
    ax.set_xlim(left=0)
    ax.set_xlabel("episodes")
    ax.set_ylabel("ratio of cells reached")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return fig, numbers


def count_moved(points: np.ndarray) -> int:
    """How many of the (N, 2) points lie at least ``MOVED_TOL`` away from the most common point."""
    if len(points) == 0:
        return 0
    unique, counts = np.unique(points, axis=0, return_counts=True)
    mode = unique[np.argmax(counts)]
    return int(np.count_nonzero(np.linalg.norm(points - mode, axis=1) >= MOVED_TOL))


def _grid(n_panels: int) -> tuple[int, int]:
    """(rows, cols): one row up to 4 panels, two rows beyond."""
    return (1, n_panels) if n_panels <= 4 else (2, math.ceil(n_panels / 2))


def plot_reached_scatter(
    points: dict[str, np.ndarray], *, reach: float = 1.0, title: str = "", max_points: int | None = None
) -> tuple[Figure, dict]:
    """Final ball positions of one run per algorithm, one square panel each, with the arm's reachable disk.

    ``points[algo]``: (N, 2) positions in [-1, 1]². ``max_points`` keeps only the first max_points of each.
    Returns the figure and {algo: {"n": points plotted, "n_total": N, "max_points", "moved": plotted points
    away from the most common one, "x": [...], "y": [...]}}, coordinates rounded to 4 decimals.
    """
    if not points:
        raise ValueError("no points to plot")
    if max_points is not None and max_points < 0:
        raise ValueError(f"max_points must be >= 0, got {max_points}")
    rows, cols = _grid(len(points))
    fig = Figure(figsize=(2.6 * cols, 2.6 * rows + (0.3 if title else 0.0)), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    numbers: dict = {}
    for ax, (algo, pts) in zip(axes, points.items(), strict=False):
        pts = np.asarray(pts, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"{algo}: points must be (N, 2), got shape {pts.shape}")
        if not np.isfinite(pts).all():
            raise ValueError(f"{algo}: points must be finite")
        kept = pts if max_points is None else pts[:max_points]
        st = style(algo)
        # rasterized: a vector PDF of 10,000 markers per panel is large and slow to display
        ax.scatter(kept[:, 0], kept[:, 1], s=2, color=st["color"], linewidths=0, rasterized=True)
        ax.add_patch(Circle((0.0, 0.0), reach, fill=False, color="black", linestyle="--", linewidth=0.8))
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        ax.set_title(st["label"])
        numbers[algo] = {
            "n": len(kept),
            "n_total": len(pts),
            "max_points": max_points,
            "moved": count_moved(kept),
            "x": np.round(kept[:, 0], 4).tolist(),
            "y": np.round(kept[:, 1], 4).tolist(),
        }
    for ax in axes[len(points) :]:
        ax.set_axis_off()
    if title:
        fig.suptitle(title)
    return fig, numbers


def plot_robot_outcomes(
    ball: dict[str, np.ndarray], eef: dict[str, np.ndarray], *, title: str = "", frame: str = "arena-xy"
) -> tuple[Figure, dict]:
    """Figure 7: the ball's tracked end positions (top row, in ``frame``, [-1, 1]²) and the end effector's (bottom
    row, x and y in metres) of every episode of one robot run per algorithm.

    ``ball[algo]`` (N, 2) with NaN rows where the tracker lost the ball (left out, and counted); ``eef[algo]``
    (N, 2). Returns the figure and {algo: {"ball": {"n", "lost", "x", "y"}, "eef": {"n", "x", "y"}}}, coordinates
    rounded to 4 decimals.
    """
    if not ball or set(ball) != set(eef):
        raise ValueError("ball and eef must hold the same, non-empty, algorithms")
    n = len(ball)
    fig = Figure(figsize=(2.6 * n, 5.6 + (0.3 if title else 0.0)), layout="constrained")
    axes = fig.subplots(2, n, squeeze=False)
    numbers: dict = {}
    for col, algo in enumerate(ball):
        pts, arm = np.asarray(ball[algo], dtype=float), np.asarray(eef[algo], dtype=float)
        seen = np.isfinite(pts).all(axis=1)
        st = style(algo)
        top, bottom = axes[0, col], axes[1, col]
        top.scatter(pts[seen, 0], pts[seen, 1], s=2, color=st["color"], linewidths=0, rasterized=True)
        top.set(xlim=(-1, 1), ylim=(-1, 1), aspect="equal", title=st["label"])
        bottom.scatter(arm[:, 0], arm[:, 1], s=2, color=st["color"], linewidths=0, rasterized=True)
        bottom.set(xlim=(-0.25, 0.25), ylim=(-0.25, 0.25), aspect="equal")
        if col == 0:
            top.set_ylabel(f"ball ({frame})")
            bottom.set_ylabel("end effector y (m)")
        bottom.set_xlabel("x (m)")
        numbers[algo] = {
            "ball": {"n": int(seen.sum()), "lost": int((~seen).sum()), "x": np.round(pts[seen, 0], 4).tolist(),
                     "y": np.round(pts[seen, 1], 4).tolist()},
            "eef": {"n": len(arm), "x": np.round(arm[:, 0], 4).tolist(), "y": np.round(arm[:, 1], 4).tolist()},
        }  # fmt: skip
    if title:
        fig.suptitle(title)
    return fig, numbers


def plot_environment(hand_paths: dict[str, np.ndarray], observations: dict[str, np.ndarray], *, reach: float = 1.0):
    """Per controller, a row: hand paths of a few random episodes, then their final observations side by side.

    ``hand_paths[c]``: (N, T, 2) hand positions; ``observations[c]``: (M, 64, 64, 3) uint8 renders.
    Returns the figure and {c: {"episodes": N, "steps": T, "path_length_mean": mean hand path length}}.
    """
    fig = Figure(figsize=(9.0, 2.8 * len(hand_paths)), layout="constrained")
    axes = fig.subplots(len(hand_paths), 2, squeeze=False, width_ratios=[1, 2.5])
    numbers = {}
    for (ax_path, ax_obs), (name, paths) in zip(axes, hand_paths.items(), strict=True):
        for path in paths:
            ax_path.plot(path[:, 0], path[:, 1], linewidth=0.8)
        ax_path.add_patch(Circle((0.0, 0.0), reach, fill=False, color="black", linestyle="--", linewidth=0.8))
        ax_path.set(xlim=(-1, 1), ylim=(-1, 1), aspect="equal", title=f"{name}: hand paths")
        ax_obs.imshow(np.concatenate(list(observations[name]), axis=1), interpolation="nearest")
        ax_obs.set_axis_off()
        ax_obs.set_title(f"{name}: final observations (64×64, as the VAE sees them)")
        lengths = np.linalg.norm(np.diff(paths, axis=1), axis=2).sum(axis=1)
        numbers[name] = {"episodes": len(paths), "steps": paths.shape[1], "path_length_mean": float(lengths.mean())}
    return fig, numbers


def plot_goal_space(strips: dict[str, np.ndarray], kl: dict[str, np.ndarray], correlations: dict[str, np.ndarray]):
    """Per model, a row: originals above reconstructions, per-latent KL (nats), and |correlation| of each latent
    with the true ball x, y and distractor x, y.

    ``strips[m]``: (2·64, N·64, 3) uint8; ``kl[m]``: (L,); ``correlations[m]``: (L, 4). Returns the figure and
    {m: {"kl": [...], "correlation": [[...]]}}.
    """
    fig = Figure(figsize=(12.0, 2.6 * len(strips)), layout="constrained")
    axes = fig.subplots(len(strips), 3, squeeze=False, width_ratios=[3, 1, 1])
    numbers = {}
    for (ax_img, ax_kl, ax_corr), name in zip(axes, strips, strict=True):
        ax_img.imshow(strips[name], interpolation="nearest")
        ax_img.set_axis_off()
        ax_img.set_title(f"{name}: originals (top), reconstructions (bottom)")
        values = np.asarray(kl[name], dtype=float)
        ax_kl.bar(np.arange(len(values)), values, color="#0173b2")
        ax_kl.set(xlabel="latent", ylabel="KL (nats)", xticks=np.arange(len(values)), title="per-latent KL")
        corr = np.abs(np.asarray(correlations[name], dtype=float))
        ax_corr.imshow(corr, vmin=0, vmax=1, cmap="viridis", aspect="auto")
        ax_corr.set(xticks=range(4), xticklabels=["ball x", "ball y", "dist x", "dist y"], ylabel="latent",
                    yticks=range(len(corr)), title="|correlation|")  # fmt: skip
        ax_corr.tick_params(axis="x", labelrotation=45)
        numbers[name] = {"kl": values.tolist(), "correlation": np.asarray(correlations[name]).tolist()}
    return fig, numbers


def _render(fig: Figure, fmt: str) -> bytes:
    """The figure as PNG or PDF bytes, without the timestamps and version strings that vary between saves."""
    buf = io.BytesIO()
    if fmt == "png":
        fig.savefig(buf, format="png", dpi=PNG_DPI, metadata={"Software": None})
    else:
        fig.savefig(buf, format="pdf", metadata={"CreationDate": None, "ModDate": None})
    return buf.getvalue()


def save_figure(fig: Figure, stem: Path, sidecar: dict) -> list[Path]:
    """Write ``stem.png`` (dpi 150), ``stem.pdf`` and ``stem.json`` (``sidecar`` plus "files": the png and pdf
    names); returns the three paths. Same figure and sidecar, same bytes.

    All three payloads are built in memory first, so a figure that does not render or a sidecar that is not
    JSON-able leaves no file written. Each file is written atomically; an old ``stem.json`` is removed before
    the images are replaced and the new one written last, so a sidecar always describes the images beside it.
    """
    stem = Path(stem)
    paths = [stem.with_name(f"{stem.name}.{ext}") for ext in ("png", "pdf", "json")]
    names = [p.name for p in paths[:2]]
    record = to_jsonable(sidecar)
    if not isinstance(record, dict):
        raise TypeError(f"sidecar must be a dict, got {type(sidecar).__name__}")
    if record.get("files", names) != names:
        raise ValueError(f"sidecar already has 'files' = {record['files']!r}, which save_figure sets to {names!r}")
    record = {**record, "files": names}
    payloads = [
        _render(fig, "png"),
        _render(fig, "pdf"),
        (json.dumps(record, indent=1, sort_keys=True, allow_nan=False) + "\n").encode(),
    ]
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths[2].unlink(missing_ok=True)
    for path, payload in zip(paths, payloads, strict=True):
        atomic_write(path, lambda f, payload=payload: f.write(payload))
    return paths
