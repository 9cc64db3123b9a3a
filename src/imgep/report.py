"""The reproduction report: each claim of the paper (``paper/claims.toml``) beside what this build measured.

A claim names a test that decides its verdict from this build's data:

- ``greater``: algorithm a ends with more coverage than b, Welch p < alpha (the statistics table's row a-b);
- ``similar``: a and b do not differ significantly at alpha (the paper calls p = 0.04 "similar");
- ``reachable``: the largest reachable ratio of the coverage grid is about the paper's value, and no run exceeds it;
- ``slope_change``: after the bootstrap of algorithm a ends, its coverage grows faster than before, and faster than
  the reference b (random exploration) over the same episodes;
- ``latent_roles``: the model's informative latents split between the ball and the distractor, each object having
  latents of its own (read from the goal-space figure's sidecar, where notebook 02 records each latent's role);
- ``robot``: a claim about the robot experiment, decided once results from robot logs exist.

Verdicts are ``reproduced``, ``not reproduced`` or ``pending`` (no data for it in this build).
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path

import numpy as np

from imgep.errors import ImgepError
from imgep.fileio import atomic_write, read_document
from imgep.metrics import reachable_ratio

TESTS = {
    "greater": {"a", "b", "alpha"},
    "similar": {"a", "b", "alpha"},
    "reachable": {"value", "tolerance"},
    "slope_change": {"a", "b", "window"},
    "latent_roles": {"model", "figure"},
    "robot": set(),
}
CLAIM_KEYS = {"id", "text", "section", "paper", "test", "evidence"}


class ClaimsError(ImgepError):
    """A claims file that cannot be evaluated; the message names the file and the claim."""


def load_claims(path: Path) -> dict:
    """Read and check the claims file: {"report": {...}, "statistics": {"pairs": [...]}, "claim": [...]}."""
    path = Path(path)
    raw = read_document(path, tomllib.loads, ClaimsError, "no such claims file", "cannot read it")
    unknown = set(raw) - {"report", "statistics", "claim"}
    if unknown:
        raise ClaimsError(f"{path}: unknown table {sorted(unknown)[0]!r}")
    pairs = raw.get("statistics", {}).get("pairs", [])
    if not all(isinstance(p, list) and len(p) == 2 and all(isinstance(n, str) for n in p) for p in pairs):
        raise ClaimsError(f"{path}: [statistics] pairs must be a list of [a, b] name pairs")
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
    return {"report": raw.get("report", {}), "pairs": [tuple(p) for p in pairs], "claims": raw.get("claim", [])}


def evaluate(
    claim: dict, results: dict | None, welch: dict[tuple[str, str], dict], controller: str, figures: Path | None = None
) -> dict:
    """{"ours": text, "verdict": ...} for one claim, from the aggregated results, the Welch rows and the figures."""
    test = claim["test"]
    if test == "robot" or results is None:
        return {"ours": "no results in this build", "verdict": "pending"}
    if test == "latent_roles":
        return _latent_roles(claim, figures)
    if test in ("greater", "similar"):
        row = welch.get((claim["a"], claim["b"]))
        if row is None:
            return {"ours": "no statistics for this pair", "verdict": "pending"}
        ours = (f"Δ = {row['difference']:+.3f} [{row['ci_low']:+.3f}, {row['ci_high']:+.3f}], "
                f"p = {_p(row['p'])}, g = {row['hedges_g']:.2f} (n = {row['n_a']}, {row['n_b']})")  # fmt: skip
        if test == "greater":
            ok = row["difference"] > 0 and row["p"] < claim["alpha"]
        else:
            ok = not row["p"] < claim["alpha"]
        return {"ours": ours, "verdict": _verdict(ok)}
    if test == "reachable":
        ratio = reachable_ratio(grid=results["grid"])
        best = max(max(e["final"]) for g in results["groups"].values() for e in g.values())
        ok = abs(ratio - claim["value"]) <= claim["tolerance"] and best <= ratio
        ours = f"{ratio:.3f} of the {results['grid']}×{results['grid']} cells are reachable; best run {best:.3f}"
        return {"ours": ours, "verdict": _verdict(ok)}
    return _slope_change(claim, results, controller)


def _slope_change(claim: dict, results: dict, controller: str) -> dict:
    group = results["groups"].get(controller, {})
    if claim["a"] not in group or claim["b"] not in group:
        return {"ours": f"{claim['a']} or {claim['b']} not in the {controller} campaign", "verdict": "pending"}
    switch = group[claim["a"]]["settings"]["bootstrap"]
    episodes = np.asarray(results["episodes"])
    window = claim["window"]
    if switch - window < 0 or switch + window > episodes[-1]:
        return {"ours": f"the budget is too small for windows of {window} around {switch}", "verdict": "pending"}

    def slope(algo: str, start: int, stop: int) -> float:
        mean = np.mean(group[algo]["coverage"], axis=0)
        return float((np.interp(stop, episodes, mean) - np.interp(start, episodes, mean)) / (stop - start) * 1000)

    before, after = slope(claim["a"], switch - window, switch), slope(claim["a"], switch, switch + window)
    reference = slope(claim["b"], switch, switch + window)
    ours = (f"{claim['a']} gains {before:.4f} → {after:.4f} of the cells per 1000 episodes across episode {switch}; "
            f"{claim['b']} {reference:.4f} after it")  # fmt: skip
    return {"ours": ours, "verdict": _verdict(after > before and after > reference)}


def _latent_roles(claim: dict, figures: Path | None) -> dict:
    sidecar = Path(figures or ".") / f"{claim['figure']}.json"
    try:
        roles = json.loads(sidecar.read_text())["roles"][claim["model"]]
    except (OSError, ValueError, KeyError):
        return {"ours": f"no latent roles of {claim['model']} in {sidecar}", "verdict": "pending"}
    counts = {obj: sum(r["follows"] == obj for r in roles) for obj in ("ball", "distractor", "nothing")}
    ours = (f"{counts['ball']} latents follow the ball, {counts['distractor']} the distractor, "
            f"{counts['nothing']} nothing (of {len(roles)})")  # fmt: skip
    return {"ours": ours, "verdict": _verdict(counts["ball"] > 0 and counts["distractor"] > 0)}


def _verdict(ok: bool) -> str:
    return "reproduced" if ok else "not reproduced"


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "n/a"
    return f"{p:.1e}" if p < 1e-3 else f"{p:.3f}"


def build_report(claims_path: Path, results_path: Path, stats_path: Path, figures: Path, out: Path) -> str:
    """The whole Markdown report for one build."""
    from imgep.results import load_results
    from imgep.stats import format_markdown, read_table

    claims = load_claims(claims_path)
    results = load_results(results_path)
    controller = claims["report"].get("controller", results["controllers"][0])
    if controller not in results["groups"]:
        raise ClaimsError(f"{claims_path}: [report] controller {controller!r} is not in {results_path}")
    try:
        table = read_table(stats_path)
    except (OSError, ValueError) as exc:
        raise ClaimsError(f"{stats_path}: cannot read the statistics table ({exc})") from None
    welch = {(r["a"], r["b"]): r for r in table}
    rows = []
    for claim in claims["claims"]:
        evidence = [_evidence(name, Path(figures), claims_path) for name in claim.get("evidence", [])]
        rows.append({**claim, **evaluate(claim, results, welch, controller, Path(figures)), "evidence": evidence})
    return "\n".join([
        f"# Reproduction report: campaign `{results['campaign']}`",
        "",
        _header(results, results_path, controller),
        "",
        "## Claims",
        "",
        _claims_table(rows, out),
        "",
        f"## Welch's t-tests on final coverage ({controller})",
        "",
        format_markdown(table),
        "",
        "## Goal-space models of this build",
        "",
        _models_table(results, Path(figures)),
        "",
        "## What this build used where the paper and the authors' code differ",
        "",
        _settings_table(results),
        "",
        *claims["report"].get("notes", []),
        "",
    ])  # fmt: skip


def _header(results: dict, results_path: Path, controller: str) -> str:
    runs = sum(len(e["seeds"]) for g in results["groups"].values() for e in g.values())
    git = results.get("campaign_provenance", {}).get("git", {})
    commit = f"{git.get('commit', 'unknown')[:12]}{' (with uncommitted changes)' if git.get('dirty') else ''}"
    return (f"Written by `make figures` from {runs} runs of code at commit `{commit}` (results `{results_path}`, "
            f"manifest sha256 `{results['manifest_sha256'][:12]}`). Verdicts use the `{controller}` controller; "
            f"every number below was measured in this build.")  # fmt: skip


def _claims_table(rows: list[dict], out: Path) -> str:
    lines = ["| claim | paper | this build | verdict | evidence |", "|---|---|---|---|---|"]
    for row in rows:
        links = ", ".join(f"[{e.name}]({os.path.relpath(e, Path(out).parent)})" for e in row["evidence"])
        lines.append(f"| {row['text']} | {row['paper']} | {row['ours']} | **{row['verdict']}** | {links} |")
    return "\n".join(lines)


def _evidence(name: str, figures: Path, claims_path: Path) -> Path:
    for suffix in (".png", ".md", ".csv"):
        if (figures / f"{name}{suffix}").is_file():
            return figures / f"{name}{suffix}"
    raise ClaimsError(f"{claims_path}: evidence {name!r}: no such figure or table in {figures}")


def _models_table(results: dict, figures: Path) -> str:
    """How well each goal-space model redraws the ball and the distractor, and what its latents follow."""
    lines = ["| model | trained on | ball redrawn | distractor redrawn | latents: ball / distractor / nothing |",
             "|---|---|---|---|---|"]  # fmt: skip
    sidecar = figures / "fig2_goal_space.json"
    if sidecar.is_file():
        goal = json.loads(sidecar.read_text())
        for name, quality in goal["reconstruction_quality"].items():
            roles = [r["follows"] for r in goal["roles"][name]]
            counts = " / ".join(str(roles.count(k)) for k in ("ball", "distractor", "nothing"))
            redrawn = [f"{quality[o]['reconstructed']}/{quality[o]['visible']}" for o in ("ball", "distractor")]
            lines.append(f"| {name} | uniform dataset, {goal['models'][name]['training']['n_images']} images "
                         f"(held-out scores) | {redrawn[0]} | {redrawn[1]} | {counts} |")  # fmt: skip
    for controller, group in results["groups"].items():
        for algo, entry in group.items():
            models = entry.get("online_models")
            if models:
                ball = np.mean([m["ball_reconstructed"] for m in models])
                distractor = np.mean([m["distractor_reconstructed"] for m in models])
                scored = f"each run's bootstrap, {models[0]['images']} images scored"
                lines.append(f"| {algo} ({controller}), {len(models)} runs | {scored} | {ball:.0%} (mean) | "
                             f"{distractor:.0%} (mean) | |")  # fmt: skip
    return "\n".join(lines)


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
