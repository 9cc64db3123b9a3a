"""The reproduction report: claims checked, verdicts decided from the data, links to the evidence."""

import json
from pathlib import Path

import numpy as np
import pytest

from imgep.metrics import reachable_ratio
from imgep.numerics import numerics_platform, platform_key, platforms_of
from imgep.report import ClaimsError, _numerics_warning, _undecided, build_report, evaluate, load_claims
from imgep.results import write_results
from imgep.stats import pairwise_tests, write_tables

ROOT = Path(__file__).parents[1]
EPISODES = list(range(100, 4001, 100))


def results_with(finals: dict[str, list[float]], online_curve=None) -> dict:
    """Synthetic aggregated results: linear coverage curves ending at the given finals."""
    groups = {}
    for algo, values in finals.items():
        coverage = [list(np.linspace(0, f, len(EPISODES))) for f in values]
        if algo == "rge-online" and online_curve is not None:
            coverage = [list(online_curve) for _ in values]
        settings = {"n_params": 56, "bootstrap": 2000 if algo == "rge-online" else 100, "noise": 0.05,
                    "goal_space": None, "model_fingerprint": None, "vae_training": None}  # fmt: skip
        groups[algo] = {"settings": settings, "seeds": list(range(len(values))), "coverage": coverage,
                        "final": [c[-1] for c in coverage], "runs": [f"runs/{algo}/{i}" for i in range(len(values))],
                        "history_sha256": ["0" * 64] * len(values)}  # fmt: skip
    return {"format": 1, "campaign": "sim", "manifest": "m.json", "manifest_sha256": "a" * 64, "root": ".",
            "grid": 30, "episodes": EPISODES, "controllers": ["dmp"], "algorithms": list(finals),
            "groups": {"dmp": groups}}  # fmt: skip


def welch_rows(results: dict, pairs) -> dict:
    final = {a: np.array(e["final"]) for a, e in results["groups"]["dmp"].items()}
    rows = pairwise_tests(final, pairs, n_boot=500)
    return {(r["a"], r["b"]): r for r in rows}


def test_the_shipped_claims_file_is_valid():
    claims = load_claims(ROOT / "paper" / "claims.toml")
    assert ("rge-vae", "rge-efr") in claims["pairs"] and len(claims["claims"]) >= 6
    assert {c["test"] for c in claims["claims"]} >= {"greater", "similar", "reachable", "slope_change", "robot"}


def test_verdicts_follow_the_data():
    rng = np.random.default_rng(0)
    efr = 0.60 + 0.01 * rng.standard_normal(8)
    rpe = 0.50 + 0.01 * rng.standard_normal(8)
    finals = {"rpe": list(rpe), "rge-efr": list(efr), "rge-vae": list(efr[::-1] + 0.001)}
    results = results_with(finals)
    welch = welch_rows(results, [("rge-efr", "rpe"), ("rpe", "rge-efr"), ("rge-vae", "rge-efr")])
    greater = {"test": "greater", "a": "rge-efr", "b": "rpe", "alpha": 0.01}
    assert evaluate(greater, results, welch, "dmp")["verdict"] == "reproduced"
    reverse = {**greater, "a": "rpe", "b": "rge-efr"}
    assert evaluate(reverse, results, welch, "dmp")["verdict"] == "not reproduced"
    similar = {"test": "similar", "a": "rge-vae", "b": "rge-efr", "alpha": 0.01}
    verdict = evaluate(similar, results, welch, "dmp")
    assert verdict["verdict"] == "reproduced" and "p = " in verdict["ours"]
    assert evaluate({**similar, "a": "rge-efr", "b": "rpe"}, results, welch, "dmp")["verdict"] == "not reproduced"
    assert evaluate({**similar, "b": "mge-efr"}, results, welch, "dmp")["verdict"] == "pending"
    assert evaluate({"test": "robot"}, results, welch, "dmp")["verdict"] == "pending"


def test_too_few_runs_decide_only_a_significant_difference():
    rng = np.random.default_rng(0)
    results = results_with({"rpe": list(0.5 + 0.01 * rng.standard_normal(5)),
                            "rge-efr": list(0.6 + 0.01 * rng.standard_normal(5)),
                            "rge-vae": list(0.6 + 0.01 * rng.standard_normal(5))})  # fmt: skip
    welch = welch_rows(results, [("rge-efr", "rpe"), ("rge-vae", "rge-efr")])
    greater = {"test": "greater", "a": "rge-efr", "b": "rpe", "alpha": 0.01}
    assert evaluate(greater, results, welch, "dmp", min_runs=20)["verdict"] == "reproduced"
    similar = {"test": "similar", "a": "rge-vae", "b": "rge-efr", "alpha": 0.01}
    few = evaluate(similar, results, welch, "dmp", min_runs=20)
    assert few["verdict"] == "undecided" and "fewer than 20 runs" in few["ours"]
    assert evaluate(similar, results, welch, "dmp", min_runs=5)["verdict"] == "reproduced"


def test_reachable_and_slope_change():
    results = results_with({"rpe": [0.5, 0.5], "rge-online": [0.6, 0.6]},
                           online_curve=np.interp(EPISODES, [0, 2000, 4000], [0, 0.2, 0.6]))  # fmt: skip
    reach = evaluate({"test": "reachable", "value": 0.785, "tolerance": 0.06}, results, {}, "dmp")
    assert reach["verdict"] == "reproduced" and f"{reachable_ratio():.3f}" in reach["ours"]
    assert evaluate({"test": "reachable", "value": 0.5, "tolerance": 0.06}, results, {}, "dmp")["verdict"] == (
        "not reproduced"
    )
    slope = {"test": "slope_change", "a": "rge-online", "b": "rpe", "window": 1000}
    assert evaluate(slope, results, {}, "dmp")["verdict"] == "reproduced"  # 0.1 -> 0.2 per 1000, RPE 0.128
    flat = results_with({"rpe": [0.5], "rge-online": [0.3]}, online_curve=np.linspace(0, 0.3, len(EPISODES)))
    assert evaluate(slope, flat, {}, "dmp")["verdict"] == "not reproduced"
    assert evaluate({**slope, "window": 3000}, results, {}, "dmp")["verdict"] == "pending"


@pytest.mark.parametrize(
    "text, message",
    [
        ('[[claim]]\nid = "x"\ntext = "t"\npaper = "p"\ntest = "bigger"\n', "unknown test 'bigger'"),
        ('[[claim]]\nid = "x"\ntext = "t"\npaper = "p"\ntest = "greater"\na = "rpe"\n', "missing key 'alpha'"),
        (
            '[[claim]]\nid = "x"\ntext = "t"\npaper = "p"\ntest = "robot_slope"\na = "a"\nb = "b"\nwindow = 5\n'
            "colour = 1\n",
            "unknown key 'colour'",
        ),
        (
            '[[claim]]\nid = "x"\ntext = "t"\npaper = "p"\ntest = "robot"\na = "rpe"\nb = "rge-vae"\nalpha = 0.01\n'
            'compare = "greater"\n',
            "pair ['rpe', 'rge-vae'] is not under [statistics] robot_pairs",
        ),
        (
            '[[claim]]\nid = "x"\ntext = "t"\npaper = "p"\ntest = "greater"\na = "rpe"\nb = "rge-vae"\nalpha = 0.01\n',
            "pair ['rpe', 'rge-vae'] is not under [statistics] pairs",
        ),  # fmt: skip
        ("[[claim]\n", "cannot read it"),
    ],
)
def test_bad_claims_files(tmp_path, text, message):
    path = tmp_path / "claims.toml"
    path.write_text(text)
    with pytest.raises(ClaimsError, match=message.replace("[", r"\[").replace("(", r"\(")):
        load_claims(path)


def write_campaign(tmp_path, finals, name="sim", controller="dmp", numerics=None):
    """A campaign's results file and Welch table; returns the (results, stats) pair build_report takes."""
    results = results_with(finals)
    results["campaign"], results["variants"] = name, [controller]
    if numerics is not None:
        results["campaign_numerics"] = numerics
    results["groups"] = {controller: results["groups"]["dmp"]}
    write_results(tmp_path / "data" / name / "results.json", results)
    pairs = [p for p in load_claims(ROOT / "paper" / "claims.toml")["pairs"] if p[0] in finals and p[1] in finals]
    rows = pairwise_tests({a: np.array(v) for a, v in finals.items()}, pairs, n_boot=500)
    stats = tmp_path / "figures" / "stats" / f"welch_{name}.csv"
    write_tables(rows, stats, stats.with_suffix(".md"))
    return tmp_path / "data" / name / "results.json", stats


FINALS = {"rpe": [0.5, 0.51, 0.49], "rge-efr": [0.6, 0.62, 0.61], "rge-vae": [0.6, 0.59, 0.63],
          "rge-online": [0.55, 0.56, 0.57], "mge-efr": [0.7, 0.72, 0.71]}  # fmt: skip


def test_build_report_decides_each_campaign_side_by_side_and_refuses_missing_figures(tmp_path):
    dmp = write_campaign(tmp_path, FINALS)
    rbf = write_campaign(tmp_path, {**FINALS, "rge-efr": [0.5, 0.52, 0.49]}, "sim-rbf", "rbf")
    figures, out = tmp_path / "figures", tmp_path / "paper" / "REPRODUCTION.md"
    claims = ROOT / "paper" / "claims.toml"
    with pytest.raises(ClaimsError, match="evidence 'fig5_coverage_sim': no such figure"):
        build_report(claims, [dmp, rbf], figures, out)
    for name in ("fig5_coverage_sim", "fig5_coverage_sim-rbf", "fig2_goal_space"):
        (figures / f"{name}.png").write_bytes(b"png")
    text = build_report(claims, [dmp, rbf], figures, out)
    assert "| sim (dmp): this build | verdict | sim-rbf (rbf): this build | verdict |" in text
    assert "[fig5_coverage_sim.png](../figures/fig5_coverage_sim.png)" in text
    assert "[fig5_coverage_sim-rbf.png](../figures/fig5_coverage_sim-rbf.png)" in text
    efr_row = next(line for line in text.splitlines() if line.startswith("| RGE-EFR explores"))
    # dmp: significant; rbf: no difference, and 3 runs are too few (claims.toml's min_runs) to refute one
    assert efr_row.count("**reproduced**") == 1 and efr_row.count("**undecided**") == 1
    assert "| rge-efr | 3 | 0.610 | 0.010 | 0.600 |" in text  # the spread table of the dmp campaign
    assert "| dmp | rge-online | 56 | 2000 |" in text and "| rbf | rge-online |" in text
    assert "no goal-space check of betavae" in text  # the goal-space sidecar is missing: that claim stays pending


def test_a_campaign_mixing_numerics_platforms_gets_a_one_line_warning(tmp_path):
    here = numerics_platform(torch=False)
    there = {**here, "machine": "aarch64"}
    there["key"] = platform_key(there)
    runs = [("runs/a", here), ("runs/b", there), ("runs/c", here)]
    mixed = write_campaign(tmp_path, FINALS, numerics=platforms_of(runs))
    uniform = write_campaign(tmp_path, FINALS, "sim-rbf", "rbf", platforms_of([("runs/a", here), ("runs/b", here)]))
    figures, out = tmp_path / "figures", tmp_path / "paper" / "REPRODUCTION.md"
    for name in ("fig5_coverage_sim", "fig5_coverage_sim-rbf", "fig2_goal_space"):
        (figures / f"{name}.png").write_bytes(b"png")
    text = build_report(ROOT / "paper" / "claims.toml", [mixed, uniform], figures, out)
    (warning,) = [line for line in text.splitlines() if "numerics platform" in line]
    assert warning.startswith("**Warning:** campaign `sim` mixes 2 numerics platforms")
    assert f"`{here['key']}` (2 runs), `{there['key']}` (1 run)" in warning and "sim-rbf" not in warning
    text = build_report(ROOT / "paper" / "claims.toml", [uniform], figures, out)
    assert "numerics platform" not in text
    older = {**results_with(FINALS), "campaign_numerics": platforms_of([("runs/a", here), ("runs/b", None)])}
    assert _numerics_warning(older) == ["Note: campaign `sim` has 1 run without a recorded numerics platform (made "
                                        "before the package recorded it).", ""]  # fmt: skip
    assert _numerics_warning(results_with(FINALS)) == []  # results from before campaigns carried it


def goal_sidecar(tmp_path, failures: dict[str, list[str]]):
    content = {"r2": {"ball": 0.97, "distractor": 0.92}, "latents": {"ball": [0, 1], "distractor": [2, 3]},
               "own_r2": {"ball": 0.96, "distractor": 0.9}, "cross_r2": {"ball": 0.01, "distractor": 0.02},
               "separate": True}  # fmt: skip
    sidecar = {"content": {"vae": content, "betavae": {**content, "separate": False}}, "checks": failures,
               "models": {"vae": {"fingerprint": "f" * 64}, "betavae": {"fingerprint": "b" * 64}},
               "reconstruction_quality": {}}  # fmt: skip
    (tmp_path / "fig2_goal_space.json").write_text(json.dumps(sidecar))
    return sidecar


def test_goal_space_claims_are_read_from_the_sidecar(tmp_path):
    goal_sidecar(tmp_path, {"vae": [], "betavae": ["ball and distractor not carried by separate latents"]})
    claim = {"test": "goal_space", "model": "vae", "figure": "fig2_goal_space", "property": "both-objects"}
    results = results_with({"rpe": [0.5, 0.5]})
    verdict = evaluate(claim, results, {}, "dmp", tmp_path)
    assert verdict["verdict"] == "reproduced" and "distractor 0.92" in verdict["ours"]
    separate = evaluate({**claim, "model": "betavae", "property": "separate"}, results, {}, "dmp", tmp_path)
    assert separate["verdict"] == "not reproduced" and "fails: ball and distractor not carried" in separate["ours"]
    assert evaluate({**claim, "model": "other"}, results, {}, "dmp", tmp_path)["verdict"] == "pending"
    sidecar = json.loads((tmp_path / "fig2_goal_space.json").read_text())
    sidecar["recipe_scale"] = {"vae": True, "betavae": False}  # a small build's beta-VAE: its failure decides nothing
    (tmp_path / "fig2_goal_space.json").write_text(json.dumps(sidecar))
    small = evaluate({**claim, "model": "betavae", "property": "separate"}, results, {}, "dmp", tmp_path)
    assert small["verdict"] == "undecided" and "trained on less than its recipe" in small["ours"]


def test_a_reduced_online_decides_nothing():
    results = results_with(FINALS)  # Online with bootstrap 2000 and no training record: not a reduced run
    slope = {"test": "slope_change", "a": "rge-online", "b": "rpe", "window": 1000}
    assert _undecided(slope, results, None) is None
    settings = results["groups"]["dmp"]["rge-online"]["settings"]
    settings["vae_training"] = {"epochs": 10}
    verdict = _undecided(slope, results, None)
    assert verdict["verdict"] == "undecided" and "rge-online is reduced (10 epochs on 2000" in verdict["ours"]


def test_claims_on_a_model_that_fails_the_check_are_undecided(tmp_path):
    goal = goal_sidecar(tmp_path, {"vae": ["distractor redrawn in 3.0% of images (needs 90%)"], "betavae": []})
    results = results_with(FINALS)
    results["groups"]["dmp"]["rge-vae"]["settings"]["model_fingerprint"] = "f" * 64
    claim = {"test": "greater", "a": "rge-vae", "b": "rpe", "alpha": 0.01}
    verdict = _undecided(claim, results, goal)
    assert verdict["verdict"] == "undecided" and "rge-vae's vae fails the goal-space check" in verdict["ours"]
    assert _undecided({**claim, "a": "rge-efr"}, results, goal) is None  # no model: decided as usual
    goal["checks"]["vae"] = []
    assert _undecided(claim, results, goal) is None


def test_the_modular_claims_wait_for_a_separating_beta_vae_and_are_decided_on_the_imported_one(tmp_path):
    claims = {c["id"]: c for c in load_claims(ROOT / "paper" / "claims.toml")["claims"]}
    finals = {"rge-betavae": [0.60, 0.61, 0.62], "mge-betavae": [0.70, 0.71, 0.72], "mge-efr": [0.70, 0.72, 0.71],
              "rge-betavae@authors": [0.60, 0.62, 0.61], "mge-betavae@authors": [0.78, 0.79, 0.80]}  # fmt: skip
    results = results_with(finals)
    goal = goal_sidecar(tmp_path, {"vae": [], "betavae": ["ball and distractor not carried by separate latents"],
                                   "betavae@authors": []})  # fmt: skip
    goal["models"]["betavae@authors"] = {"fingerprint": "a" * 64}  # told apart from ours by its fingerprint
    goal["content"]["betavae@authors"] = goal["content"]["vae"]
    for algo in ("rge-betavae", "mge-betavae", "rge-betavae@authors", "mge-betavae@authors"):
        results["groups"]["dmp"][algo]["settings"]["model_fingerprint"] = ("a" if "@" in algo else "b") * 64
    pairs = [(c["a"], c["b"]) for c in claims.values() if c.get("a") in finals and c.get("b") in finals]
    welch = welch_rows(results, pairs)

    def decide(claim_id):
        claim = claims[claim_id]
        return _undecided(claim, results, goal) or evaluate(claim, results, welch, "dmp", tmp_path, 3)

    for ours in ("modular-betavae-beats-flat", "modular-betavae-like-efr"):  # our beta-VAE fails the check
        verdict = decide(ours)
        assert verdict["verdict"] == "undecided" and "betavae fails the goal-space check" in verdict["ours"]
    assert decide("modular-betavae-beats-flat-authors")["verdict"] == "reproduced"
    like = decide("modular-betavae-like-efr-authors")
    assert like["verdict"] == "not reproduced" and like["ours"].startswith("Δ = +0.080")
    goal["checks"]["betavae"] = []  # a beta-VAE of ours that separates the objects: decided as the data say
    assert decide("modular-betavae-beats-flat")["verdict"] == "reproduced"
    assert decide("modular-betavae-like-efr")["verdict"] == "reproduced"
    (tmp_path / "fig2_goal_space.json").write_text(json.dumps(goal))
    imported = evaluate(claims["betavae-disentangles-authors"], results, {}, "dmp", tmp_path)
    assert imported["verdict"] == "reproduced" and "[0, 1] follow the ball" in imported["ours"]
    for key in ("checks", "content", "models"):  # a build without the published weights: nothing to decide
        del goal[key]["betavae@authors"]
    (tmp_path / "fig2_goal_space.json").write_text(json.dumps(goal))
    assert evaluate(claims["betavae-disentangles-authors"], results, {}, "dmp", tmp_path)["verdict"] == "pending"
    ours_only = results_with({k: v for k, v in finals.items() if "@" not in k})
    claim = claims["modular-betavae-beats-flat-authors"]
    assert evaluate(claim, ours_only, welch_rows(ours_only, []), "dmp", tmp_path, 3)["verdict"] == "pending"


def robot_figures(figures, finals, source="simulator"):
    """Notebook 06's outputs for synthetic robot finals: the Figure 6 sidecar and the Welch table of each frame."""
    episodes = list(range(50, 5001, 50))
    frames = ("arena-xy", "polar", "crop-px")
    groups = {f: {} for f in frames}
    runs = []
    for algo, values in finals.items():
        curves = [list(np.linspace(0, v, len(episodes))) for v in values]
        for f in frames:
            groups[f][algo] = {"seeds": list(range(len(values))), "runs": [f"{algo}-{i}" for i in range(len(values))],
                               "coverage": curves, "final": list(values)}  # fmt: skip
        runs += [{"name": f"{algo}-{i}", "algo": algo, "seed": i, "robot": "simulated-ergojr", "source": source,
                  "episodes": 5000, "detected": 0.99, "ball_moved": 0.01 if source == "simulator" else None,
                  "bootstrap": 2000 if algo == "rge-online" else 100} for i in range(len(values))]  # fmt: skip
    results = {"folder": "robot_logs", "grid": 30, "frames": list(frames), "default_frame": "arena-xy",
               "episodes": {a: episodes for a in finals}, "runs": runs, "groups": groups}  # fmt: skip
    figures.mkdir(parents=True, exist_ok=True)
    (figures / "fig6_robot_coverage.json").write_text(json.dumps({"frame": "arena-xy", "results": results}))
    (figures / "fig6_robot_coverage.png").write_bytes(b"png")
    pairs = load_claims(ROOT / "paper" / "claims.toml")["robot_pairs"]
    for f, shift in (("arena-xy", 0.0), ("polar", -0.05)):
        final = {a: np.array(v) + (shift if a == "rge-vae" else 0.0) for a, v in finals.items()}
        rows = pairwise_tests(final, pairs, n_boot=500)
        write_tables(rows, figures / "stats" / f"welch_robot_{f}.csv", figures / "stats" / f"welch_robot_{f}.md")


def test_robot_claims_are_decided_in_two_frames_from_the_logs(tmp_path):
    dmp = write_campaign(tmp_path, FINALS)
    figures, out = tmp_path / "figures", tmp_path / "paper" / "REPRODUCTION.md"
    for name in ("fig5_coverage_sim", "fig2_goal_space"):
        (figures / f"{name}.png").write_bytes(b"png")
    claims = ROOT / "paper" / "claims.toml"
    text = build_report(claims, [dmp], figures, out)
    assert "## Robot claims (Figure 6)" in text and "no robot logs read in this build" in text
    rng = np.random.default_rng(1)
    finals = {
        "rpe": 0.04 + 0.002 * rng.standard_normal(8),
        "rge-efr": 0.08 + 0.005 * rng.standard_normal(8),
        "rge-vae": 0.09 + 0.005 * rng.standard_normal(8),
        "rge-online": 0.045 + 0.005 * rng.standard_normal(8),
    }
    robot_figures(figures, finals)
    text = build_report(claims, [dmp], figures, out)
    assert (
        "| robot, arena-xy frame (Figure 6): this build | verdict | robot, polar frame: this build | verdict |" in text
    )
    assert "simulated-ergojr (simulator)" in text and "moved in 1.0% of the episodes" in text
    rows = {line.split(" | ")[0]: line for line in text.splitlines() if line.startswith("| On the robot")}
    assert rows["| On the robot, RGE-EFR explores the ball's positions better than RPE"].count("**reproduced**") == 2
    online = rows["| On the robot, RGE-Online explores the ball's positions better than RPE"]
    assert online.count("**not reproduced**") == 2 or "**undecided**" in online
    vae_efr = rows["| On the robot, RGE-VAE (representation learned before exploration) is at least as good as RGE-EFR"]
    assert vae_efr.count("**reproduced**") == 1 and vae_efr.count("**not reproduced**") == 1  # worse in polar
    assert "[welch_robot_arena-xy.md]" in text and "[welch_robot_polar.md]" in text


def test_robot_claims_on_a_failing_robot_vae_are_undecided(tmp_path):
    dmp = write_campaign(tmp_path, FINALS)
    figures, out = tmp_path / "figures", tmp_path / "paper" / "REPRODUCTION.md"
    for name in ("fig5_coverage_sim", "fig2_goal_space"):
        (figures / f"{name}.png").write_bytes(b"png")
    rng = np.random.default_rng(2)
    robot_figures(figures, {a: 0.05 + 0.01 * rng.standard_normal(8) for a in ("rpe", "rge-efr", "rge-vae",
                                                                             "rge-online")})  # fmt: skip
    goal = {
        "quality": {"ball": {"reconstructed": 400, "visible": 1000, "median_px": 0.8}},
        "ball_r2": 0.3,
        "model": {"fingerprint": "f" * 64, "training": {"epochs": 10, "n_images": 10000}},
        "failures": ["ball redrawn in 400/1000 (< 98%)"],
        "online": [{"ball redrawn": 0.5, "images": 1000, "trained on": 2000}],
    }
    (figures / "fig8_robot_goal_space.json").write_text(json.dumps(goal))
    text = build_report(ROOT / "paper" / "claims.toml", [dmp], figures, out)
    vae_row = next(line for line in text.splitlines() if line.startswith("| On the robot, RGE-VAE explores"))
    assert vae_row.count("**undecided**") == 2 and "the robot VAE fails its goal-space check" in vae_row
    efr_row = next(line for line in text.splitlines() if line.startswith("| On the robot, RGE-EFR explores"))
    assert "**undecided**" not in efr_row or "fewer than 8 runs" in efr_row
    assert "redraws the ball in 400 of 1000 held-out images" in text
    assert "redraw the ball in 50% of 1000 of those images" in text


def test_the_report_says_how_a_model_was_chosen_among_candidates():
    from imgep.report import _selection_lines

    selection = {"candidates": [{"seed": 0, "loss": 431.2}, {"seed": 1, "loss": 176.9}], "select_epoch": 20,
                 "validation_images": 1000, "chosen_seed": 1}  # fmt: skip
    goal = {"models": {"vae": {"training": {"selection": selection}}, "betavae": {"training": {}}}}
    lines = _selection_lines(goal)
    assert lines[-1] == "" and len(lines) == 2
    assert lines[0] == ("- `vae`: chosen among 2 trainings by the held-out loss on 1000 images never trained on, "
                        "after epoch 20 (seed 0 431.2, seed 1 176.9 nats per image): seed 1.")  # fmt: skip
    assert _selection_lines({"models": {"betavae": {"training": {}}}}) == [] == _selection_lines(None)
