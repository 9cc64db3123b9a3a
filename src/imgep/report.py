"""The reproduction report: each claim of the paper (``paper/claims.toml``) beside what this build measured.

A claim names a test that decides its verdict from this build's data:

- ``greater``: algorithm a ends with more coverage than b, Welch p < alpha (the statistics table's row a-b);
- ``similar``: a and b do not differ significantly at alpha (the paper calls p = 0.04 "similar");
- ``reachable``: the largest reachable ratio of the coverage grid is about the paper's value, and no run exceeds it;
- ``slope_change``: after the bootstrap of algorithm a ends, its coverage grows faster than before, and faster than
  the reference b (random exploration) over the same episodes;
- ``goal_space``: a property of a goal-space model read from the goal-space figure's sidecar (notebook 02):
  ``property = "both-objects"`` (it passes the reconstruction and whole-code thresholds of ``diagnostics``) or
  ``"separate"`` (it also carries the ball and the distractor on separate latents);
- ``robot``: a comparison on the robot (Figure 6) from the robot Welch tables of notebook 06, one verdict per grid
  frame: ``compare = "greater"`` (a beats b, p < alpha) or ``"not_worse"`` (a is not significantly below b);
- ``robot_slope``: ``slope_change`` on the robot's coverage curves.

Robot claims are decided from whatever logs ``robot_logs/`` holds (simulated or real: the report says which), in
the frame of Figure 6 and in a second frame beside it, since the paper does not say which frame it used.

A report covers one or more campaigns (e.g. the paper's DMP controller and the authors' RBF one) and decides every
claim in each, side by side. Verdicts are ``reproduced``, ``not reproduced``, ``pending`` (no data for it in this
build) or ``undecided``: a claim comparing an algorithm whose goal-space model fails the thresholds is not decided,
since that goal space is not the paper's (a small build's undertrained model, typically); neither is a claim on an
Online run reduced below the package's bootstrap and training, nor a Welch claim whose difference is not
significant with fewer runs than ``[report] min_runs`` (the paper's 20 seeds).
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path

import numpy as np

from imgep.diagnostics import OBJECTS
from imgep.errors import ImgepError
from imgep.fileio import atomic_write, read_document
from imgep.metrics import reachable_ratio

TESTS = {
    "greater": {"a", "b", "alpha"},
    "similar": {"a", "b", "alpha"},
    "reachable": {"value", "tolerance"},
    "slope_change": {"a", "b", "window"},
    "goal_space": {"model", "figure", "property"},
    "robot": {"a", "b", "alpha", "compare"},
    "robot_slope": {"a", "b", "window"},
}
ROBOT_TESTS = ("robot", "robot_slope")
ROBOT_COMPARES = ("greater", "not_worse")
CLAIM_KEYS = {"id", "text", "section", "paper", "test", "evidence"}


class ClaimsError(ImgepError):
    """A claims file that cannot be evaluated; the message names the file and the claim."""


def load_claims(path: Path) -> dict:
    """Read and check the claims file: {"report": {...}, "statistics": {"pairs": [...]}, "claim": [...]}."""
    path = Path(path)
    raw = read_document(path, tomllib.loads, ClaimsError, "no such claims file", "cannot read it")
    unknown = set(raw) - {"report", "statistics", "claim", "beyond"}
    if unknown:
        raise ClaimsError(f"{path}: unknown table {sorted(unknown)[0]!r}")
    pairs = raw.get("statistics", {}).get("pairs", [])
    robot_pairs = raw.get("statistics", {}).get("robot_pairs", [])
    beyond = raw.get("beyond", {})
    checks = (
        ("[statistics] pairs", pairs),
        ("[statistics] robot_pairs", robot_pairs),
        ("[beyond] pairs", beyond.get("pairs", [])),
        ("[beyond] robot_pairs", beyond.get("robot_pairs", [])),
    )
    for key, value in checks:
        if not all(isinstance(p, list) and len(p) == 2 and all(isinstance(n, str) for n in p) for p in value):
            raise ClaimsError(f"{path}: {key} must be a list of [a, b] name pairs")
    alpha = beyond.get("alpha", 0.01)
    if not isinstance(alpha, float) or not 0 < alpha < 1:
        raise ClaimsError(f"{path}: [beyond] alpha must be a number in (0, 1), got {alpha!r}")
    ids = set()
    for i, claim in enumerate(raw.get("claim", [])):
        where = f"{path}: claim {claim.get('id', i)!r}"
        test = claim.get("test")
        if test not in TESTS:
            raise ClaimsError(f"{where}: unknown test {test!r}; known: {', '.join(TESTS)}")
        allowed = CLAIM_KEYS | TESTS[test] | {"source"}
        missing = (CLAIM_KEYS - {"evidence", "section"} | TESTS[test]) - set(claim)
        extra = set(claim) - allowed
        if missing or extra:
            problem = f"missing key {sorted(missing)[0]!r}" if missing else f"unknown key {sorted(extra)[0]!r}"
            raise ClaimsError(f"{where}: {problem}")
        if claim["id"] in ids:
            raise ClaimsError(f"{where}: the id appears twice")
        ids.add(claim["id"])
        if test in ("greater", "similar") and [claim["a"], claim["b"]] not in pairs:
            raise ClaimsError(f"{where}: pair [{claim['a']!r}, {claim['b']!r}] is not under [statistics] pairs")
        if test == "robot" and [claim["a"], claim["b"]] not in robot_pairs:
            raise ClaimsError(f"{where}: pair [{claim['a']!r}, {claim['b']!r}] is not under [statistics] robot_pairs")
        if test == "robot" and claim["compare"] not in ROBOT_COMPARES:
            raise ClaimsError(f"{where}: compare {claim['compare']!r}; choose one of {', '.join(ROBOT_COMPARES)}")
    return {"report": raw.get("report", {}), "pairs": [tuple(p) for p in pairs],
            "robot_pairs": [tuple(p) for p in robot_pairs], "claims": raw.get("claim", []),
            "beyond": {"pairs": [tuple(p) for p in beyond.get("pairs", [])],
                       "robot_pairs": [tuple(p) for p in beyond.get("robot_pairs", [])], "alpha": alpha,
                       "notes": list(beyond.get("notes", []))}}  # fmt: skip


def evaluate(
    claim: dict,
    results: dict | None,
    welch: dict[tuple[str, str], dict],
    controller: str,
    figures: Path | None = None,
    min_runs: int = 0,
) -> dict:
    """{"ours": text, "verdict": ...} for one claim, from the aggregated results, the Welch rows and the figures.

    With fewer than ``min_runs`` runs of a compared condition only a significant difference decides a Welch
    claim: a non-significant one is ``undecided``, too few runs to refute a difference or to call two similar.
    """
    test = claim["test"]
    if test in ROBOT_TESTS or results is None:  # robot claims are decided from the robot logs (_robot_section)
        return {"ours": "no results in this build", "verdict": "pending"}
    if test == "goal_space":
        return _goal_space(claim, figures)
    if test in ("greater", "similar"):
        return _welch_claim(claim, welch, test, min_runs)
    if test == "reachable":
        ratio = reachable_ratio(grid=results["grid"])
        best = max(max(e["final"]) for g in results["groups"].values() for e in g.values())
        ok = abs(ratio - claim["value"]) <= claim["tolerance"] and best <= ratio
        ours = f"{ratio:.3f} of the {results['grid']}×{results['grid']} cells are reachable; best run {best:.3f}"
        return {"ours": ours, "verdict": _verdict(ok)}
    return _slope_change(claim, results, controller)


def _welch_claim(claim: dict, welch: dict, compare: str, min_runs: int) -> dict:
    """greater: a above b with p < alpha; similar: not significantly different; not_worse: not significantly below."""
    row = welch.get((claim["a"], claim["b"]))
    if row is None:
        return {"ours": "no statistics for this pair", "verdict": "pending"}
    ours = (f"Δ = {row['difference']:+.3f} [{row['ci_low']:+.3f}, {row['ci_high']:+.3f}], "
            f"p = {_p(row['p'])}, g = {row['hedges_g']:.2f} (n = {row['n_a']}, {row['n_b']})")  # fmt: skip
    significant = row["p"] < claim["alpha"]
    if not significant and min(row["n_a"], row["n_b"]) < min_runs:
        return {"ours": f"{ours}: not significant with fewer than {min_runs} runs, too few to decide",
                "verdict": "undecided"}  # fmt: skip
    ok = {"greater": row["difference"] > 0 and significant, "similar": not significant,
          "not_worse": row["difference"] >= 0 or not significant}[compare]  # fmt: skip
    return {"ours": ours, "verdict": _verdict(ok)}


def _slope_change(claim: dict, results: dict, controller: str) -> dict:
    group = results["groups"].get(controller, {})
    if claim["a"] not in group or claim["b"] not in group:
        return {"ours": f"{claim['a']} or {claim['b']} not in the {controller} campaign", "verdict": "pending"}
    switch = group[claim["a"]]["settings"]["bootstrap"]
    return _slope(claim, np.asarray(results["episodes"]), {a: group[a]["coverage"] for a in (claim["a"], claim["b"])},
                  switch)  # fmt: skip


def _slope(claim: dict, episodes: np.ndarray, coverage: dict, switch: int) -> dict:
    """Coverage slopes of a before and after ``switch`` (its bootstrap's end), and b's after it."""
    window = claim["window"]
    if switch - window < 0 or switch + window > episodes[-1]:
        return {"ours": f"the budget is too small for windows of {window} around {switch}", "verdict": "pending"}

    def slope(algo: str, start: int, stop: int) -> float:
        mean = np.mean(coverage[algo], axis=0)
        return float((np.interp(stop, episodes, mean) - np.interp(start, episodes, mean)) / (stop - start) * 1000)

    before, after = slope(claim["a"], switch - window, switch), slope(claim["a"], switch, switch + window)
    reference = slope(claim["b"], switch, switch + window)
    ours = (f"{claim['a']} gains {before:.4f} → {after:.4f} of the cells per 1000 episodes across episode {switch}; "
            f"{claim['b']} {reference:.4f} after it")  # fmt: skip
    return {"ours": ours, "verdict": _verdict(after > before and after > reference)}


def _goal_space(claim: dict, figures: Path | None) -> dict:
    sidecar = Path(figures or ".") / f"{claim['figure']}.json"
    try:
        goal = json.loads(sidecar.read_text())
        content, failures = goal["content"][claim["model"]], goal["checks"][claim["model"]]
    except (OSError, ValueError, KeyError):
        return {"ours": f"no goal-space check of {claim['model']} in {sidecar}", "verdict": "pending"}
    groups, r2 = content["latents"], content["r2"]
    ours = (f"R² of the position from all latents: ball {r2['ball']:.2f}, distractor {r2['distractor']:.2f}; "
            f"informative latents {groups['ball']} follow the ball, {groups['distractor']} the distractor")  # fmt: skip
    if claim["property"] == "separate":
        own, cross = content["own_r2"], content["cross_r2"]
        ours += (f"; own latents R² {own['ball']:.2f} / {own['distractor']:.2f}, the other's "
                 f"{cross['ball']:.2f} / {cross['distractor']:.2f}")  # fmt: skip
    if failures:
        ours += "; fails: " + ", ".join(failures)
        if not goal.get("recipe_scale", {}).get(claim["model"], True):
            return {"ours": ours + "; trained on less than its recipe: too small a build to decide it",
                    "verdict": "undecided"}  # fmt: skip
    return {"ours": ours, "verdict": _verdict(not failures)}


def _undecided(claim: dict, results: dict, goal: dict | None) -> dict | None:
    """An ``undecided`` verdict when a compared algorithm explores with a model that fails the goal-space check, or
    is an Online run reduced below the package's bootstrap and training (a small build's)."""
    from imgep.algorithms import ONLINE_EPOCHS, get_algorithm

    if claim["test"] not in ("greater", "similar", "slope_change"):
        return None
    checks = {m["fingerprint"]: (name, goal["checks"].get(name)) for name, m in goal["models"].items()} if goal else {}
    for algo in (claim["a"], claim["b"]):
        for group in results["groups"].values():
            settings = group.get(algo, {}).get("settings", {})
            name, failures = checks.get(settings.get("model_fingerprint"), (None, None))
            if failures:
                return {"ours": f"{algo}'s {name} fails the goal-space check ({'; '.join(failures)}): its goal "
                                "space is not the paper's, so this build cannot decide the claim",
                        "verdict": "undecided"}  # fmt: skip
            online = settings.get("vae_training")
            bootstrap = get_algorithm(algo.split("@")[0]).bootstrap
            if online and (online["epochs"] < ONLINE_EPOCHS or settings["bootstrap"] < bootstrap):
                return {"ours": f"{algo} is reduced ({online['epochs']} epochs on {settings['bootstrap']} bootstrap "
                                f"images; the package's: {ONLINE_EPOCHS} on {bootstrap}): too small a build to "
                                "decide it", "verdict": "undecided"}  # fmt: skip
    return None


def _verdict(ok: bool) -> str:
    return "reproduced" if ok else "not reproduced"


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "n/a"
    return f"{p:.1e}" if p < 1e-3 else f"{p:.3f}"


def build_report(
    claims_path: Path,
    campaigns: list[tuple[Path, Path]],
    figures: Path,
    out: Path,
    beyond: tuple[Path, Path] | None = None,
) -> str:
    """The whole Markdown report for one build: ``campaigns`` are (results file, Welch table) pairs, one per
    campaign; each claim is decided in each of them, side by side. ``beyond`` is the (results, Welch table) of the
    campaign of the conditions beyond the paper, when the build has it (section "Beyond the paper")."""
    from imgep.results import load_results
    from imgep.stats import format_markdown, read_table

    claims = load_claims(claims_path)
    robot_claims = [c for c in claims["claims"] if c["test"] in ROBOT_TESTS]
    claims["claims"] = [c for c in claims["claims"] if c["test"] not in ROBOT_TESTS]
    figures = Path(figures)
    sidecar = figures / "fig2_goal_space.json"
    goal = json.loads(sidecar.read_text()) if sidecar.is_file() else None
    columns, sections, loaded = [], [], []
    for results_path, stats_path in campaigns:
        results = load_results(results_path)
        loaded.append(results)
        if len(results["variants"]) != 1:
            raise ClaimsError(f"{results_path}: a report campaign has one controller, this one has "
                              f"{results['variants']}")  # fmt: skip
        name, controller = results["campaign"], results["variants"][0]
        try:
            table = read_table(stats_path)
        except (OSError, ValueError) as exc:
            raise ClaimsError(f"{stats_path}: cannot read the statistics table ({exc})") from None
        welch = {(r["a"], r["b"]): r for r in table}
        decided = []
        for claim in claims["claims"]:
            verdict = _undecided(claim, results, goal) or evaluate(
                claim, results, welch, controller, figures, claims["report"].get("min_runs", 0)
            )
            evidence = [_evidence(e.format(campaign=name), figures, claims_path) for e in claim.get("evidence", [])]
            decided.append({**verdict, "evidence": evidence})
        columns.append((f"{name} ({controller})", decided))
        sections += [f"## Campaign `{name}`: {controller} controller", "", _header(results, results_path), "",
                     "Final coverage of each condition across seeds:", "", _spread_table(results), "",
                     "Welch's t-tests on final coverage:", "", format_markdown(table), "",
                     "What the runs used where the paper and the authors' code differ:", "", _settings_table(results),
                     ""]  # fmt: skip
    return "\n".join([
        "# Reproduction report",
        "",
        "Written by `make figures`; every number below was measured in this build. Each claim is decided in each "
        "campaign of the build: " + ", ".join(f"`{c}`" for c, _ in columns) + ".",
        "",
        *[line for results in loaded for line in _numerics_warning(results)],
        "## Claims",
        "",
        _claims_table(claims["claims"], columns, out),
        "",
        *_robot_section(robot_claims, claims["report"], figures, claims_path, out),
        "## Goal-space models of this build",
        "",
        _models_table(goal, loaded),
        "",
        *_selection_lines(goal),
        *sections,
        *_beyond_section(claims["beyond"], beyond, claims["report"].get("min_runs", 0)),
        *_beyond_robot(claims["beyond"], figures, claims["report"].get("robot_min_runs", 0)),
        *claims["report"].get("notes", []),
        "",
    ])  # fmt: skip


# ----------------------------------------------------------------------------------------------------------
# beyond the paper: the experiments its Discussion asks for, measured and stated as they come out
# ----------------------------------------------------------------------------------------------------------
def _beyond_section(settings: dict, campaign: tuple[Path, Path] | None, min_runs: int) -> list[str]:
    """The conditions beyond the paper: their spreads, their Welch tables, each comparison stated as measured (no
    direction expected, two-sided at ``alpha``), and what RGE-Continual's retrainings did and cost."""
    from imgep.results import load_results
    from imgep.stats import format_markdown, read_table

    head = ["## Beyond the paper", "",
            "Two experiments the paper's Discussion asks for and did not run: a goal space retrained on the run's own "
            "outcomes during exploration (RGE-Continual) and goals biased toward rarely reached outcomes (the *-rare "
            "conditions). Nothing was tuned to make them win; each comparison is two-sided.", ""]  # fmt: skip
    if campaign is None:
        return [*head, "Not built in this profile: `make figures BEYOND=beyond` adds its campaign.", ""]
    results_path, stats_path = campaign
    results = load_results(results_path)
    try:
        table = read_table(stats_path)
    except (OSError, ValueError) as exc:
        raise ClaimsError(f"{stats_path}: cannot read the statistics table ({exc})") from None
    rows = [r for r in table if (r["a"], r["b"]) in settings["pairs"]]
    controller = results["variants"][0]
    return [*head, f"Campaign `{results['campaign']}`, {controller} controller: " + _header(results, results_path), "",
            "Final coverage of each condition across seeds:", "", _spread_table(results), "",
            f"Welch's t-tests on final coverage (two-sided, α = {settings['alpha']}):", "", format_markdown(rows), "",
            *[f"- {_beyond_verdict(r, settings['alpha'], min_runs)}" for r in rows], "",
            *_retraining_lines(results, results_path), *settings["notes"], ""]  # fmt: skip


def _beyond_robot(settings: dict, figures: Path, min_runs: int) -> list[str]:
    """The beyond pairs on the simulated robot, from the robot Welch table of Figure 6's frame (notebook 06), where
    the robot logs hold both conditions of a pair."""
    from imgep.stats import format_markdown, read_table

    sidecar = figures / "fig6_robot_coverage.json"
    if not sidecar.is_file():
        return []
    frame = json.loads(sidecar.read_text())["frame"]
    table = figures / "stats" / f"welch_robot_{frame}.csv"
    rows = [r for r in read_table(table) if (r["a"], r["b"]) in settings["robot_pairs"]] if table.is_file() else []
    if not rows:
        return ["On the simulated robot: no logs of the conditions beyond the paper here.", ""]
    return [f"On the simulated robot (the logs read for Figure 6, {frame} frame; two-sided, α = {settings['alpha']}):",
            "", format_markdown(rows), "", *[f"- {_beyond_verdict(r, settings['alpha'], min_runs)}" for r in rows],
            ""]  # fmt: skip


def _beyond_verdict(row: dict, alpha: float, min_runs: int) -> str:
    a, b = (_label(row["a"]), _label(row["b"]))
    stats = (f"Δ = {row['difference']:+.3f} [{row['ci_low']:+.3f}, {row['ci_high']:+.3f}], p = {_p(row['p'])}, "
             f"g = {row['hedges_g']:.2f}, n = {row['n_a']}, {row['n_b']}")  # fmt: skip
    if row["p"] < alpha:
        word = "more" if row["difference"] > 0 else "less"
        return f"{a} covers {word} of the ball's positions than {b} ({stats})."
    few = min(row["n_a"], row["n_b"]) < min_runs
    caveat = f"; with fewer than {min_runs} runs a condition this decides nothing" if few else ""
    return f"{a} and {b}: no significant difference ({stats}){caveat}."


def _label(name: str) -> str:
    from imgep.algorithms import get_algorithm

    return get_algorithm(name).label


def _retraining_lines(results: dict, results_path: Path) -> list[str]:
    """RGE-Continual's retrainings, from its run records: the goal-space check of the model at each retraining
    (mean over runs) and where a run's time went."""
    lines = []
    root = Path(results_path).parent
    for group in results["groups"].values():
        for algo, entry in group.items():
            records = [_run_record(root / path) for path in entry["runs"]]
            records = [r for r in records if r is not None and r.get("goal_space_checks")]
            if not records:
                continue
            lines += [f"Goal-space check of {_label(algo)}'s model after its bootstrap and each retraining "
                      f"(held-out renders; mean over {len(records)} runs):", "",
                      "| episode | ball redrawn | distractor redrawn | ball R² | distractor R² | runs passing |",
                      "|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
            by_episode: dict[int, list[dict]] = {}
            for record in records:
                for check in record["goal_space_checks"]:
                    by_episode.setdefault(check["episode"], []).append(check)
            for episode, checks in sorted(by_episode.items()):
                means = {(key, obj): _mean_of(checks, key, obj) for key in ("redrawn", "r2") for obj in OBJECTS}
                passing = sum(not c["failures"] for c in checks)
                lines.append(f"| {episode} | {means['redrawn', 'ball']:.1%} | {means['redrawn', 'distractor']:.1%} | "
                             f"{means['r2', 'ball']:.2f} | {means['r2', 'distractor']:.2f} | "
                             f"{passing} / {len(checks)} |")  # fmt: skip
            seconds = {k: np.mean([r["timings"].get(k, 0.0) for r in records]) for k in records[0]["timings"]}
            wall = np.mean([r["wall_seconds"] for r in records])
            split = ", ".join(f"{k} {v:.1f} s" for k, v in sorted(seconds.items(), key=lambda kv: -kv[1]))
            lines += ["", f"Its runs took {wall:.0f} s each on average: {split}.", ""]
    return lines


def _mean_of(checks: list[dict], key: str, obj: str) -> float:
    """Mean of a check's ``key`` for object ``obj`` over checks (NaN where the environment has no such object)."""
    return float(np.mean([c[key].get(obj, np.nan) for c in checks]))


def _run_record(folder: Path) -> dict | None:
    path = folder / "run.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _robot_section(claims: list[dict], settings: dict, figures: Path, claims_path: Path, out: Path) -> list[str]:
    """The robot claims, decided in Figure 6's grid frame and in a second frame beside it, and where the logs came
    from; "pending" without robot results in this build."""
    from imgep.stats import read_table

    if not claims:
        return []
    sidecar = figures / "fig6_robot_coverage.json"
    head = ["## Robot claims (Figure 6)", ""]
    if not sidecar.is_file():
        pending = [{"ours": "no robot logs read in this build", "verdict": "pending", "evidence": []}] * len(claims)
        return [*head, _claims_table(claims, [("robot", pending)], out), ""]
    side = json.loads(sidecar.read_text())
    results, min_runs = side["results"], settings.get("robot_min_runs", 0)
    frames = [side["frame"]] + [f for f in results["frames"] if f != side["frame"]
                                and (figures / "stats" / f"welch_robot_{f}.csv").is_file()]  # fmt: skip
    goal_path = figures / "fig8_robot_goal_space.json"
    goal = json.loads(goal_path.read_text()) if goal_path.is_file() else None
    columns = []
    for frame in frames[:2]:
        welch = {(r["a"], r["b"]): r for r in read_table(figures / "stats" / f"welch_robot_{frame}.csv")}
        decided = []
        for claim in claims:
            if goal and goal["failures"] and "rge-vae" in (claim["a"], claim["b"]):
                verdict = {"ours": f"the robot VAE fails its goal-space check ({'; '.join(goal['failures'])}): "
                           "this build cannot decide the claim", "verdict": "undecided"}  # fmt: skip
            elif claim["test"] == "robot":
                verdict = _welch_claim(claim, welch, claim["compare"], min_runs)
            else:
                verdict = _robot_slope(claim, results, frame)
            evidence = [_evidence(e.format(frame=frame), figures, claims_path) for e in claim.get("evidence", [])]
            decided.append({**verdict, "evidence": evidence})
        columns.append((f"robot, {frame} frame" + (" (Figure 6)" if frame == side["frame"] else ""), decided))
    runs = results["runs"]
    kinds = sorted({f"{r['robot']} ({r['source']})" for r in runs})
    moved = [r["ball_moved"] for r in runs if r["ball_moved"] is not None]
    return [*head, f"From {len(runs)} robot logs in `{results['folder']}`, from: {', '.join(kinds)}. "
            f"The tracker found the ball in {np.mean([r['detected'] for r in runs]):.1%} of the outcome frames"
            + (f"; the simulated ball moved in {np.mean(moved):.1%} of the episodes" if moved else "") + ". "
            f"A non-significant difference with fewer than {min_runs} runs is undecided.", "",
            _claims_table(claims, columns, out), "", *_robot_models(goal), ""]  # fmt: skip


def _robot_models(goal: dict | None) -> list[str]:
    """What the robot's VAEs redraw (notebook 08), or nothing without its sidecar."""
    if goal is None:
        return []
    q, training = goal["quality"]["ball"], goal["model"]["training"]
    lines = [f"The robot VAE that RGE-VAE explored with (`{goal['model']['fingerprint'][:12]}`, {training['epochs']} "
             f"epochs on {training['n_images']} images of the robot dataset) redraws the ball in {q['reconstructed']} "
             f"of {q['visible']} held-out images (median distance {q['median_px'] or float('nan'):.2f} px); all its "
             f"latents predict the ball's position with R² {goal['ball_r2']:.2f}; goal-space check: "
             + ("passes" if not goal["failures"] else "fails: " + "; ".join(goal["failures"])) + "."]  # fmt: skip
    if goal["online"]:
        share = np.mean([m["ball redrawn"] for m in goal["online"]])
        lines.append(f"The {len(goal['online'])} RGE-Online VAEs, each trained on the outcome images of its run's "
                     f"first {goal['online'][0]['trained on']} random episodes, redraw the ball in {share:.0%} of "
                     f"{goal['online'][0]['images']} of those images on average.")  # fmt: skip
    return [" ".join(lines)]


def _robot_slope(claim: dict, results: dict, frame: str) -> dict:
    group = results["groups"][frame]
    if claim["a"] not in group or claim["b"] not in group:
        return {"ours": f"{claim['a']} or {claim['b']} has no robot logs", "verdict": "pending"}
    switch = min(r["bootstrap"] for r in results["runs"] if r["algo"] == claim["a"])
    coverage = {a: group[a]["coverage"] for a in (claim["a"], claim["b"])}
    return _slope(claim, np.asarray(results["episodes"][claim["a"]]), coverage, switch)


def _header(results: dict, results_path: Path) -> str:
    runs = sum(len(e["seeds"]) for g in results["groups"].values() for e in g.values())
    git = results.get("campaign_provenance", {}).get("git", {})
    commit = f"{git.get('commit', 'unknown')[:12]}{' (with uncommitted changes)' if git.get('dirty') else ''}"
    manifest = results["manifest_sha256"][:12]
    return (f"{runs} runs, verified and listed by code at commit `{commit}`; each run's record names the commit "
            f"that produced it (results `{results_path}`, manifest sha256 `{manifest}`).")  # fmt: skip


def _numerics_warning(results: dict) -> list[str]:
    """One line (and a blank) when the campaign's runs were computed on several numerics platforms, or when some
    do not say on which; nothing when they all name one."""
    numerics = results.get("campaign_numerics") or {}
    platforms = numerics.get("platforms", {})
    runs = {key: f"{len(p['runs'])} run{'s' if len(p['runs']) > 1 else ''}" for key, p in platforms.items()}
    named = ", ".join(f"`{key}` ({n})" for key, n in runs.items())
    if numerics.get("uniform") is False:
        line = (f"**Warning:** campaign `{results['campaign']}` mixes {len(runs)} numerics platforms, whose floats may "
                f"differ for one seed: {named} (see `numerics` in its manifest).")  # fmt: skip
    elif numerics.get("uniform") is None and "unrecorded" in runs:
        line = (f"Note: campaign `{results['campaign']}` has {runs['unrecorded']} without a recorded numerics "
                "platform (made before the package recorded it).")  # fmt: skip
    else:
        return []
    return [line, ""]


def _spread_table(results: dict) -> str:
    """Mean, standard deviation, extremes and quartiles of the final coverage of each condition."""
    lines = ["| algorithm | runs | mean | sd | min | q1 | median | q3 | max |", "|---|---|---|---|---|---|---|---|---|"]
    for group in results["groups"].values():
        for algo in results["algorithms"]:
            if algo in group:
                final = np.asarray(group[algo]["final"], dtype=float)
                q = np.percentile(final, [0, 25, 50, 75, 100])
                sd = final.std(ddof=1) if len(final) > 1 else float("nan")
                lines.append(f"| {algo} | {len(final)} | {final.mean():.3f} | {sd:.3f} | "
                             + " | ".join(f"{v:.3f}" for v in q) + " |")  # fmt: skip
    return "\n".join(lines)


def _claims_table(claims: list[dict], columns: list[tuple[str, list[dict]]], out: Path) -> str:
    head = "| claim | paper | " + " | ".join(f"{name}: this build | verdict" for name, _ in columns) + " | evidence |"
    lines = [head, "|" + "---|" * (3 + 2 * len(columns))]
    for i, claim in enumerate(claims):
        cells = " | ".join(f"{decided[i]['ours']} | **{decided[i]['verdict']}**" for _, decided in columns)
        evidence = dict.fromkeys(e for _, decided in columns for e in decided[i]["evidence"])
        links = ", ".join(f"[{e.name}]({os.path.relpath(e, Path(out).parent)})" for e in evidence)
        lines.append(f"| {claim['text']} | {claim['paper']} | {cells} | {links} |")
    return "\n".join(lines)


def _evidence(name: str, figures: Path, claims_path: Path) -> Path:
    for suffix in (".png", ".md", ".csv"):
        if (figures / f"{name}{suffix}").is_file():
            return figures / f"{name}{suffix}"
    raise ClaimsError(f"{claims_path}: evidence {name!r}: no such figure or table in {figures}")


def _models_table(goal: dict | None, campaigns: list[dict]) -> str:
    """How well each goal-space model redraws each object, what its code encodes, and whether it passes."""
    lines = ["| model | trained on | ball redrawn | distractor redrawn | position R² from all latents (ball / "
             "distractor) | informative latents: ball / distractor | separate | goal-space check |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, quality in (goal or {}).get("reconstruction_quality", {}).items():
        content, failures = goal["content"][name], goal["checks"][name]
        redrawn = [f"{quality[o]['reconstructed']}/{quality[o]['visible']}" for o in ("ball", "distractor")]
        training = goal["models"][name]["training"]
        trained = (f"imported from `{training['source']}`, training unknown" if training.get("imported") else
                   f"uniform dataset, {training['n_images']} images, {training['epochs']} epochs")  # fmt: skip
        lines.append(f"| {name} | {trained} (held-out scores) | {redrawn[0]} | {redrawn[1]} | "
                     f"{content['r2']['ball']:.2f} / {content['r2']['distractor']:.2f} | "
                     f"{content['latents']['ball']} / {content['latents']['distractor']} | "
                     f"{'yes' if content['separate'] else 'no'} | "
                     f"{'passes' if not failures else 'fails: ' + '; '.join(failures)} |")  # fmt: skip
    for results in campaigns:
        for controller, group in results["groups"].items():
            for algo, entry in group.items():
                models = entry.get("online_models")
                if models:
                    ball = np.mean([m["ball_reconstructed"] for m in models])
                    distractor = np.mean([m["distractor_reconstructed"] for m in models])
                    scored = f"each run's bootstrap, {models[0]['images']} images scored"
                    lines.append(f"| {algo} ({results['campaign']}, {controller}), {len(models)} runs | {scored} | "
                                 f"{ball:.0%} (mean) | {distractor:.0%} (mean) | | | | |")  # fmt: skip
    return "\n".join(lines)


def _selection_lines(goal: dict | None) -> list[str]:
    """How each model was chosen, where it was chosen among candidate trainings: every seed tried, its held-out loss
    (images only), and the one kept."""
    lines = []
    for name, model in (goal or {}).get("models", {}).items():
        selection = model["training"].get("selection")
        if selection:
            tried = ", ".join(f"seed {c['seed']} {c['loss']:.1f}" for c in selection["candidates"])
            n, epoch, chosen = len(selection["candidates"]), selection["select_epoch"], selection["chosen_seed"]
            lines.append(f"- `{name}`: chosen among {n} trainings by the held-out loss on "
                         f"{selection['validation_images']} images never trained on, after epoch {epoch} "
                         f"({tried} nats per image): seed {chosen}.")  # fmt: skip
    return [*lines, ""] if lines else []


def _sampling(space: dict | None) -> str:
    """How goals are drawn, e.g. "uniform [-1, 1], 2 modules" or "N(0, I) clipped to ±2.5"."""
    if not space:
        return ""
    sampler = space["modules"][0]["sampler"]
    kinds = {"uniform": lambda d: f"uniform [{d['low']:g}, {d['high']:g}]",
             "normal": lambda d: f"N(0, I) clipped to ±{d['bound']:g}",
             "kde": lambda d: f"KDE of {d['fitted_on']} encodings, clipped to ±{d['bound']:g}"}  # fmt: skip
    text = kinds.get(sampler["kind"], lambda d: d["kind"])(sampler)
    n = len(space["modules"])
    return text + (f", {n} modules by learning progress" if n > 1 else "")


def _settings_table(results: dict) -> str:
    lines = ["| controller | algorithm | parameters | bootstrap | σ | goal space | goal sampling | VAE |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for controller, group in results["groups"].items():
        for algo in results["algorithms"]:
            if algo not in group:
                continue
            s = group[algo]["settings"]
            space = s["goal_space"]
            space_text = f"{space['name']} ({space['dim']}-D)" if space else "none"
            vae = s["vae_training"]
            vae_text = (f"trained on the bootstrap, {vae['epochs']} epochs" if vae else
                        f"pre-trained `{s['model_fingerprint'][:12]}`" if s["model_fingerprint"] else "")  # fmt: skip
            lines.append(f"| {controller} | {algo} | {s['n_params']} | {s['bootstrap']} | {s['noise']} | "
                         f"{space_text} | {_sampling(space)} | {vae_text} |")  # fmt: skip
    return "\n".join(lines)


def write_report(out: Path, text: str) -> None:
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(Path(out), lambda f: f.write(text.encode()))
