import json
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from imgep.algorithms import ALGORITHMS
from imgep.figures import (
    COLORS,
    UNKNOWN_COLOR,
    coverage_band,
    plot_coverage_curves,
    plot_reached_scatter,
    save_figure,
    style,
    to_jsonable,
)

COVERAGE = np.array(
    [
        [0.0, 0.1, 0.2],
        [0.2, 0.3, 0.4],
        [0.4, 0.5, 1.0],
        [0.6, 0.7, 0.8],
    ]
)


def test_style_covers_the_paper_algorithms_and_falls_back_to_grey():
    assert {k: style(k)["label"] for k in COLORS} == {
        "rpe": "RPE",
        "rge-efr": "RGE-EFR",
        "mge-efr": "MGE-EFR",
        "rge-vae": "RGE-VAE",
        "rge-online": "RGE-Online",
        "rge-betavae": "RGE-βVAE",
        "mge-betavae": "MGE-βVAE",
        "rge-continual": "RGE-Continual",
    }
    assert set(COLORS) == {a for a in ALGORITHMS if not a.endswith("-rare")}
    assert style("rge-vae-rare") == {"label": "RGE-VAE-rare", "color": COLORS["rge-vae"], "linestyle": ":"}
    colors = list(COLORS.values())
    assert len(set(colors)) == len(colors) and UNKNOWN_COLOR not in colors
    assert style("new-algo") == {"label": "new-algo", "color": UNKNOWN_COLOR, "linestyle": "-"}
    variant = style("rge-vae@authors")
    assert variant["label"] == "RGE-VAE (authors)" and variant["linestyle"] == "--"
    assert variant["color"] not in colors and variant == style("rge-vae@authors")


def test_coverage_band_matches_numpy():
    band = coverage_band(COVERAGE)
    assert band["n"] == 4
    np.testing.assert_allclose(band["mean"], COVERAGE.mean(axis=0))
    np.testing.assert_allclose(band["q25"], np.percentile(COVERAGE, 25, axis=0))
    np.testing.assert_allclose(band["q75"], np.percentile(COVERAGE, 75, axis=0))
    # linear interpolation by hand, first column [0, .2, .4, .6]: positions 0.75 and 2.25
    np.testing.assert_allclose([band["q25"][0], band["q75"][0]], [0.15, 0.45])
    assert all(type(v) is float for key in ("mean", "q25", "q75") for v in band[key])
    json.dumps(band, allow_nan=False)


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((0, 3))])
def test_coverage_band_rejects_wrong_shapes(bad):
    with pytest.raises(ValueError):
        coverage_band(bad)


def _curves() -> dict:
    rng = np.random.default_rng(0)
    episodes = np.array([100, 200, 300])
    return {
        "rge-vae": {"episodes": episodes, "coverage": COVERAGE},
        "rpe": {"episodes": episodes, "coverage": np.sort(rng.uniform(0, 0.5, (3, 3)), axis=1)},
        "unknown": {"episodes": episodes[:2], "coverage": rng.uniform(0, 0.5, (2, 2))},
    }


def test_coverage_curves_plot_one_mean_line_per_algorithm_with_the_input_statistics():
    curves = _curves()
    fig, numbers = plot_coverage_curves(curves, title="Arm-2-Balls")
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    lines = ax.get_lines()
    assert len(lines) == 3
    assert [line.get_label() for line in lines] == ["RGE-VAE (n=4)", "RPE (n=3)", "unknown (n=2)"]
    assert [to_hex(line.get_color()) for line in lines] == [
        COLORS["rge-vae"],
        COLORS["rpe"],
        UNKNOWN_COLOR,
    ]
    assert len(ax.collections) == 3  # one inter-quartile band each
    assert numbers["order"] == ["rge-vae", "rpe", "unknown"]
    assert numbers["reachable"] is None
    for (algo, curve), line in zip(curves.items(), lines, strict=True):
        assert numbers["episodes"][algo] == curve["episodes"].tolist()
        assert numbers["bands"][algo] == coverage_band(curve["coverage"])
        np.testing.assert_allclose(line.get_xdata(), curve["episodes"])
        np.testing.assert_allclose(line.get_ydata(), curve["coverage"].mean(axis=0))
    assert ax.get_title() == "Arm-2-Balls"
    top = max(max(band["q75"]) for band in numbers["bands"].values())
    assert ax.get_ylim()[0] == 0 and top < ax.get_ylim()[1] <= 1
    json.dumps(to_jsonable(numbers), allow_nan=False)


def test_coverage_curves_reachable_line_and_run_identifiers():
    curves = _curves()
    curves["rpe"]["runs"] = ["runs/rpe/0", "runs/rpe/1", "runs/rpe/2"]
    fig, numbers = plot_coverage_curves(curves, reachable=np.pi / 4)
    lines = fig.axes[0].get_lines()
    assert len(lines) == 4
    assert lines[-1].get_linestyle() == "--" and list(lines[-1].get_ydata()) == [np.pi / 4] * 2
    assert "reachable" in lines[-1].get_label()
    assert numbers["reachable"] == np.pi / 4
    assert numbers["runs"] == {"rpe": ["runs/rpe/0", "runs/rpe/1", "runs/rpe/2"]}
    assert fig.axes[0].get_ylim()[1] >= np.pi / 4


def test_coverage_curves_reject_mismatched_inputs():
    with pytest.raises(ValueError, match="do not match"):
        plot_coverage_curves({"rpe": {"episodes": [100, 200], "coverage": COVERAGE}})
    curves = _curves()
    curves["rpe"]["runs"] = ["only-one"]
    with pytest.raises(ValueError, match="run identifiers"):
        plot_coverage_curves(curves)


def test_scatter_counts_points_and_moved_points():
    start = [0.6, 0.0]
    still = np.array([start] * 6 + [[0.6 + 5e-7, 0.0]])  # a sub-tolerance jitter is not a move
    moved = np.array([[0.1234567, -0.5], [0.6, 2e-6], [-0.3, 0.3]])
    ball = np.concatenate([still[:3], moved[:1], still[3:], moved[1:]])
    spread = np.random.default_rng(1).uniform(-1, 1, (5, 2))
    fig, numbers = plot_reached_scatter({"rpe": ball, "rge-efr": spread}, reach=0.9, title="scatter")
    assert numbers["rpe"]["n"] == 10 and numbers["rpe"]["n_total"] == 10 and numbers["rpe"]["moved"] == 3
    assert numbers["rge-efr"]["n"] == 5 and numbers["rge-efr"]["moved"] == 4  # all distinct: the mode is one of them
    assert numbers["rpe"]["x"][3] == 0.1235 and numbers["rpe"]["y"][3] == -0.5
    np.testing.assert_allclose(numbers["rge-efr"]["x"], spread[:, 0], atol=5e-5)
    np.testing.assert_allclose(numbers["rge-efr"]["y"], spread[:, 1], atol=5e-5)
    assert [ax.get_title() for ax in fig.axes] == ["RPE", "RGE-EFR"]
    for ax in fig.axes:
        assert ax.get_xlim() == (-1, 1) and ax.get_ylim() == (-1, 1) and ax.get_aspect() == 1
        (disk,) = [p for p in ax.patches if isinstance(p, Circle)]
        assert disk.get_radius() == 0.9
    assert fig.get_suptitle() == "scatter"

    _, first = plot_reached_scatter({"rpe": ball}, max_points=4)
    assert first["rpe"]["n"] == 4 and first["rpe"]["n_total"] == 10 and first["rpe"]["max_points"] == 4
    assert first["rpe"]["moved"] == 1 and len(first["rpe"]["x"]) == 4


def test_scatter_wraps_beyond_four_panels():
    pts = {algo: np.zeros((3, 2)) for algo in list(COLORS)[:5]}
    fig, numbers = plot_reached_scatter(pts)
    assert len(fig.axes) == 6  # 2 rows of 3, the last one blank
    assert [ax.axison for ax in fig.axes] == [True] * 5 + [False]
    assert all(n["moved"] == 0 for n in numbers.values())
    fig, _ = plot_reached_scatter({algo: np.zeros((3, 2)) for algo in list(COLORS)[:4]})
    assert {ax.get_subplotspec().rowspan.start for ax in fig.axes} == {0}


@pytest.mark.parametrize("bad", [np.zeros((3, 3)), np.array([[0.0, np.nan]])])
def test_scatter_rejects_bad_points(bad):
    with pytest.raises(ValueError):
        plot_reached_scatter({"rpe": bad})


def test_to_jsonable_converts_numpy_recursively():
    obj = {"a": np.arange(3), "b": (np.float32(0.5), [np.int64(2)]), np.int64(7): {"c": np.bool_(True)}}
    assert to_jsonable(obj) == {"a": [0, 1, 2], "b": [0.5, [2]], "7": {"c": True}}
    json.dumps(to_jsonable(obj), sort_keys=True)


def _small_figure() -> tuple[Figure, dict]:
    return plot_coverage_curves(_curves(), title="RGE-βVAE", reachable=np.pi / 4)


def test_save_figure_writes_png_pdf_and_sidecar_reproducibly(tmp_path, monkeypatch):
    fig, numbers = _small_figure()
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")  # matplotlib's clock for PDF dates: differs between the saves
    sidecar = {**numbers, "runs_root": tmp_path, "grid": np.int64(30)}
    paths = save_figure(fig, tmp_path / "figs" / "fig5.grid30", sidecar)
    assert [p.name for p in paths] == ["fig5.grid30.png", "fig5.grid30.pdf", "fig5.grid30.json"]
    png, pdf, side = (p.read_bytes() for p in paths)
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    assert pdf.startswith(b"%PDF")
    record = json.loads(side)
    assert record["files"] == ["fig5.grid30.png", "fig5.grid30.pdf"]
    assert record["bands"] == numbers["bands"] and record["grid"] == 30 and record["runs_root"] == str(tmp_path)
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(p.name for p in paths)

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1000000000")
    again = save_figure(fig, tmp_path / "other" / "fig5.grid30", sidecar)
    for first, second in zip(paths, again, strict=True):
        assert first.read_bytes() == second.read_bytes(), first.suffix


def test_save_figure_png_has_the_requested_resolution(tmp_path):
    fig, numbers = _small_figure()
    png_path = save_figure(fig, tmp_path / "f", numbers)[0]
    width, height = (int.from_bytes(png_path.read_bytes()[16 + 4 * i : 20 + 4 * i], "big") for i in range(2))
    assert (width, height) == (round(6.0 * 150), round(4.0 * 150))


@pytest.mark.parametrize("bad", [{"x": object()}, {"x": float("nan")}, {"files": ["other.png"]}])
def test_save_figure_writes_nothing_when_the_sidecar_is_bad(tmp_path, bad):
    fig, numbers = _small_figure()
    with pytest.raises((TypeError, ValueError)):
        save_figure(fig, tmp_path / "new" / "fig", {**numbers, **bad})
    assert not (tmp_path / "new").exists() or not any((tmp_path / "new").iterdir())

    # an earlier figure at the same stem is left exactly as it was, with no temporary files beside it
    paths = save_figure(fig, tmp_path / "old" / "fig", numbers)
    before = {p: p.read_bytes() for p in paths}
    other, _ = plot_reached_scatter({"rpe": np.zeros((2, 2))})
    with pytest.raises((TypeError, ValueError)):
        save_figure(other, tmp_path / "old" / "fig", bad)
    assert {p: p.read_bytes() for p in paths} == before
    assert sorted((tmp_path / "old").iterdir()) == sorted(paths)


def test_module_does_not_import_pyplot():
    code = "import sys, imgep.figures; sys.exit('matplotlib.pyplot' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
