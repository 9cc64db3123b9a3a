"""`make figures` on the tiny profile: the whole DAG from an empty data folder to the report, as CI runs it.

Slow-ish (a few minutes on 2 cores): it trains two small VAEs, runs a 21-run campaign and the 24-run campaign beyond
the paper, and executes every notebook.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imgep.results import load_results
from imgep.stats import pairwise_tests, read_table

ROOT = Path(__file__).parents[1]


def make(tmp: Path, *extra: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    args = ["make", "--no-print-directory", "figures", "PROFILE=tiny", f"DATA={tmp}/data", f"FIGURES={tmp}/figures",
            f"REPORT={tmp}/paper/REPRODUCTION-tiny.md", *extra]  # fmt: skip
    return subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)


def outputs(tmp: Path) -> dict[Path, int]:
    """Every figure, table and report file with its modification time."""
    files = [*(tmp / "figures").rglob("*.*"), tmp / "paper" / "REPRODUCTION-tiny.md"]
    return {p: p.stat().st_mtime_ns for p in files if "notebooks" not in p.parts}


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pipeline")
    done = make(tmp)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return tmp


def test_every_figure_table_and_the_report_are_built(build):
    figures = build / "figures"
    for stem in ("fig1_environment", "fig2_goal_space", "fig5_coverage_sim", "fig7_sim_scatter_sim"):
        for ext in ("png", "pdf", "json"):
            assert (figures / f"{stem}.{ext}").stat().st_size > 0, f"{stem}.{ext}"
    assert (figures / "stats" / "welch_sim.md").exists()
    assert sorted(p.name for p in (figures / "notebooks").iterdir())[0].startswith("01_")
    report = (build / "paper" / "REPRODUCTION-tiny.md").read_text()
    assert "## Claims" in report and "fig5_coverage_sim.png" in report
    assert "**undecided**" in report  # the tiny build's models are too small to decide their claims


def test_the_conditions_beyond_the_paper_are_built_and_reported(build):
    figures = build / "figures"
    for stem in ("fig5_coverage_beyond", "fig9_beyond_beyond"):
        assert (figures / f"{stem}.png").stat().st_size > 0, stem
    rows = read_table(figures / "stats" / "welch_beyond.csv")
    assert ("rge-continual", "rge-online") in {(r["a"], r["b"]) for r in rows}
    report = (build / "paper" / "REPRODUCTION-tiny.md").read_text()
    section = report[report.index("## Beyond the paper") :]
    assert "rge-continual-rare" in section and "Goal-space check of RGE-Continual's model" in section
    assert "RGE-Continual and RGE-Online: no significant difference" in section or "than RGE-Online" in section
    sidecar = json.loads((figures / "fig9_beyond_beyond.json").read_text())
    assert sidecar["data"]["episodes"] == [200, 350, 500]  # bootstrap, then every 150 episodes


def test_sidecars_and_tables_match_the_data(build):
    results = load_results(build / "data" / "tiny" / "sim" / "results.json")
    group = results["groups"]["dmp"]
    sidecar = json.loads((build / "figures" / "fig5_coverage_sim.json").read_text())
    for algo, entry in group.items():
        np.testing.assert_allclose(sidecar["data"]["bands"][algo]["mean"], np.mean(entry["coverage"], axis=0))
    assert {r["path"] for r in sidecar["runs"]} == {p for e in group.values() for p in e["runs"]}
    scatter = json.loads((build / "figures" / "fig7_sim_scatter_sim.json").read_text())
    assert all(scatter["data"][a]["n"] == 600 for a in group)
    rows = read_table(build / "figures" / "stats" / "welch_sim.csv")
    final = {a: np.asarray(e["final"]) for a, e in group.items()}
    expected = pairwise_tests(final, [(r["a"], r["b"]) for r in rows])
    for row, want in zip(rows, expected, strict=True):
        assert row["p"] == pytest.approx(want["p"], nan_ok=True) and row["mean_a"] == pytest.approx(want["mean_a"])


def test_a_second_build_redoes_nothing_and_a_corrupt_run_is_rerun_to_the_same_data(build):
    before = outputs(build)
    history = build / "data" / "tiny" / "sim" / "runs" / "dmp" / "rge-efr" / "seed01" / "history.npz"
    history.write_bytes(history.read_bytes()[:2000])
    again = make(build)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "re-running dmp/rge-efr/seed01" in again.stderr
    assert "(unchanged)" in again.stderr
    assert outputs(build) == before  # the restored run is bit-identical, so nothing downstream was rebuilt


def test_imported_weights_are_checked_and_their_claims_decided(build, tmp_path):
    """Weights imported as models/authors-betavae.npz (here the tiny build's own, saved as a state dict) are verified
    by notebook 02 beside the build's models, and the report decides the published beta-VAE's goal-space claim."""
    import torch

    from imgep.formats.model import load_vae

    models = build / "data" / "tiny" / "models"
    state = tmp_path / "weights.pth"
    torch.save(load_vae(models / "betavae.npz").network.state_dict(), state)
    dataset = next((build / "data" / "tiny" / "datasets").glob("*.npz"))
    imported = subprocess.run([sys.executable, "-m", "imgep", "import-weights", str(state), "--kind", "betavae",
                               "--data", str(dataset), "--out", str(models / "authors-betavae.npz")],
                              capture_output=True, text=True)  # fmt: skip
    assert imported.returncode == 0, imported.stderr
    try:
        again = make(build)
        assert again.returncode == 0, again.stderr[-3000:]
        sidecar = json.loads((build / "figures" / "fig2_goal_space.json").read_text())
        assert set(sidecar["checks"]) == {"vae", "betavae", "betavae@authors"}
        assert sidecar["recipe_scale"]["betavae@authors"] is True  # imported weights are judged as they are
        report = (build / "paper" / "REPRODUCTION-tiny.md").read_text()
        row = next(line for line in report.splitlines() if line.startswith("| The published beta-VAE's"))
        assert "no goal-space check" not in row and "R² of the position from all latents" in row
        assert "| betavae@authors | imported from `weights.pth`, training unknown (held-out scores) |" in report
    finally:
        (models / "authors-betavae.npz").unlink()


def test_a_failing_step_fails_make_and_writes_no_figure_from_it(build, tmp_path):
    bad = tmp_path / "claims.toml"
    bad.write_text((ROOT / "paper" / "claims.toml").read_text() + "\n[extra]\n")
    (build / "figures" / "stats" / "welch_sim.csv").unlink()
    failed = make(build, f"CLAIMS={bad}")
    assert failed.returncode != 0
    assert "05_statistics.ipynb: a cell failed" in failed.stderr and "unknown table 'extra'" in failed.stderr
    assert not (build / "figures" / "stats" / "welch_sim.csv").exists()


def test_an_unknown_profile_is_refused():
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    done = subprocess.run(["make", "figures", "PROFILE=huge"], cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode != 0 and "PROFILE=huge: no campaigns/huge/profile.mk" in done.stderr


def test_the_robot_figures_come_from_the_archived_logs(build):
    """`make figures` reads robot_logs/ as it is: Figures 6 and 7, the robot Welch tests and the robot claims."""
    figures = build / "figures"
    for stem in ("fig6_robot_coverage", "fig6_robot_coverage_polar", "fig7_robot_scatter", "fig8_robot_goal_space"):
        assert (figures / f"{stem}.png").stat().st_size > 0, stem
    results = json.loads((figures / "fig6_robot_coverage.json").read_text())["results"]
    archived = sorted(p.name for p in (ROOT / "robot_logs").iterdir() if (p / "manifest.json").is_file())
    assert sorted(r["name"] for r in results["runs"]) == archived
    assert {r["source"] for r in results["runs"]} == {"simulator"}
    for frame in ("arena-xy", "polar"):
        rows = read_table(figures / "stats" / f"welch_robot_{frame}.csv")
        assert {(r["a"], r["b"]) for r in rows} >= {("rge-efr", "rpe"), ("rge-vae", "rpe")}
    report = (build / "paper" / "REPRODUCTION-tiny.md").read_text()
    assert "## Robot claims (Figure 6)" in report and "simulated-ergojr (simulator)" in report
    assert "[fig6_robot_coverage.png]" in report
