"""Campaign specs: parsing, every refusal naming the file and key, and the plan of runs."""

import json
from pathlib import Path

import pytest

from imgep import envs
from imgep.algorithms import ONLINE_EPOCHS
from imgep.campaign import CampaignSpecError, load_spec, plan
from imgep.executors import run_campaign
from imgep.figures import plot_coverage_curves
from imgep.formats.manifest import MANIFEST_FILE
from imgep.formats.run import RECORD_FILE
from imgep.numerics import platform_key
from imgep.results import aggregate, curves

BASE = """
name = "c"
episodes = 500
seeds = 2
sweep = { controller = ["dmp", "rbf"] }
algorithms = ["rpe", "rge-efr", "rge-online"]
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_a_spec_plans_every_run_with_its_settings(tmp_path):
    spec = load_spec(write(tmp_path, BASE + "[settings]\nnoise = 0.1\n[algorithm.rge-online]\nbootstrap = 300\n"))
    tasks = plan(spec, tmp_path / "root")
    assert [t.label for t in tasks[:3]] == ["dmp/rpe/seed00", "dmp/rpe/seed01", "dmp/rge-efr/seed00"]
    assert len(tasks) == 2 * 3 * 2
    by = {t.label: t for t in tasks}
    assert by["rbf/rge-online/seed01"].explore["bootstrap"] == 300
    assert by["rbf/rge-online/seed01"].online_epochs == ONLINE_EPOCHS  # the package default, stated in the task
    assert by["dmp/rge-efr/seed00"].explore["bootstrap"] == 100  # the family's bootstrap
    assert by["dmp/rpe/seed00"].explore["bootstrap"] == 500  # RPE: every episode is random
    assert all(t.explore["noise"] == 0.1 and t.explore["episodes"] == 500 for t in tasks)
    assert by["rbf/rpe/seed01"].env["controller"] == "rbf"
    assert {t.env_name for t in tasks} == {"arm2balls"}  # the spec's env (default arm2balls) reaches every run
    assert by["dmp/rpe/seed00"].env["object_size"] == 0.1  # every constant of the environment is stated
    assert by["dmp/rpe/seed01"].out == str(tmp_path / "root" / "runs" / "dmp" / "rpe" / "seed01")


def test_seed_lists_and_model_paths(tmp_path):
    text = BASE.replace("seeds = 2", "seeds = [3, 7]").replace('"rge-online"]', '"rge-vae"]')
    spec = load_spec(write(tmp_path, text + '[models]\nvae = "../models/v.npz"\n'))
    tasks = plan(spec, tmp_path / "root")
    assert sorted({t.seed for t in tasks}) == [3, 7]
    vae_tasks = [t for t in tasks if t.algo == "rge-vae"]
    assert {t.model_path for t in vae_tasks} == {str(tmp_path / "models" / "v.npz")}
    assert all(t.model_path is None for t in tasks if t.algo != "rge-vae")


def test_an_algorithm_may_have_its_own_seeds(tmp_path):
    spec = load_spec(write(tmp_path, BASE + "[algorithm.rge-online]\nseeds = 1\nonline_epochs = 2\n"))
    seeds = {(t.algo, t.seed) for t in plan(spec, tmp_path / "root")}
    assert {s for a, s in seeds if a == "rge-online"} == {0} and {s for a, s in seeds if a == "rpe"} == {0, 1}
    assert spec.per_algorithm["rge-online"] == {"online_epochs": 2}  # seeds is not an explorer setting
    with pytest.raises(CampaignSpecError, match=r"\[algorithm.rge-online\] seeds must be a count"):
        load_spec(write(tmp_path, BASE + "[algorithm.rge-online]\nseeds = 0\n"))


@pytest.mark.parametrize(
    "text, message",
    [
        (BASE + "colour = 3\n", "unknown key 'colour'"),
        (BASE.replace('"rpe", ', '"rpe", "rge-magic", '), "algorithms: unknown algorithm 'rge-magic'"),
        (BASE.replace('"dmp", ', '"dmp", "pid", '), "settings for rpe: controller 'pid'"),
        (BASE.replace('"dmp", ', '"dmp", "dmp", '), "[sweep] controller must be a non-empty list of distinct"),
        (BASE.replace("controller = [", "colour = ["), "[sweep]: unknown key 'colour'"),
        (BASE.replace("episodes = 500", "episodes = 0"), "episodes must be a positive integer"),
        (BASE.replace("seeds = 2", "seeds = [1, 1]"), "seeds must be a count or a list of distinct"),
        (BASE.replace('name = "c"\n', ""), "missing key 'name'"),
        (BASE + "[settings]\nsigma = 0.1\n", "[settings]: unknown key 'sigma'"),
        (BASE + "[settings]\nnoise = -1.0\n", "settings for rpe: noise -1.0: must be >= 0"),
        (BASE + "[settings]\nobject_size = 0.0\n", "settings for rpe: object_size 0.0: must be > 0"),
        ('env = "mujoco"\n' + BASE, "env 'mujoco' is unknown; known: arm2balls"),
        (BASE + "[algorithm.mge-efr]\nbootstrap = 3\n", "[algorithm.mge-efr]: not one of this campaign's"),
        (BASE + "[algorithm.rge-efr]\nonline_epochs = 3\n", "online_epochs applies to rge-online and rge-continual"),
        (BASE + "[algorithm.rge-efr]\nretrain_every = 3\n", "retrain_every applies to rge-continual only"),
        (
            BASE + "[algorithm.rge-online]\nbootstrap = 900\n",
            "settings for rge-online: bootstrap 900: must lie in [0, episodes = 500]",
        ),
        (BASE.replace('"rge-online"]', '"rge-vae"]'), "rge-vae needs a trained model: add vae"),
        (BASE + '[models]\nvea = "x.npz"\n', "[models]: unknown model 'vea'"),
        (BASE + "episodes = [", "not valid TOML"),
    ],
)
def test_bad_specs_are_refused_naming_file_and_key(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(CampaignSpecError) as err:
        load_spec(path)
    assert message in str(err.value) and str(path) in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_spec(tmp_path):
    with pytest.raises(CampaignSpecError, match="no such campaign spec"):
        load_spec(tmp_path / "nope.toml")


def test_shipped_campaign_specs_parse():
    specs = sorted(Path(__file__).parents[1].glob("campaigns/*/*.toml"))
    assert {p.parent.name for p in specs} >= {"paper", "quick", "tiny"}
    for path in specs:
        spec = load_spec(path)
        paper = {"rpe", "rge-efr", "rge-vae", "mge-efr"}
        beyond = {"rge-vae", "rge-online", "rge-continual", "rge-efr-rare", "rge-vae-rare", "rge-continual-rare"}
        assert (beyond if path.stem == "beyond" else paper) <= set(spec.algorithms)
    paper = load_spec(Path(__file__).parents[1] / "campaigns/paper/sim.toml")
    assert paper.seeds == tuple(range(20)) and paper.episodes == 10_000 and paper.settings["controller"] == "dmp"
    assert paper.seeds_of("rge-online") == tuple(range(3))  # the simulated Online extra, sized
    rbf = load_spec(Path(__file__).parents[1] / "campaigns/paper/sim-rbf.toml")
    assert rbf.seeds == tuple(range(20)) and rbf.settings["controller"] == "rbf"


def test_an_algorithm_with_another_model_is_a_tagged_condition_with_its_own_model(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(
        'name = "t"\nepisodes = 100\nseeds = 2\nalgorithms = ["rge-vae", "rge-vae@authors", "mge-betavae@authors"]\n'
        '[models]\nvae = "m/vae.npz"\n"vae@authors" = "m/authors-vae.npz"\n"betavae@authors" = "m/authors-bvae.npz"\n'
    )
    spec = load_spec(path)
    tasks = {(t.algo, t.seed): t for t in plan(spec, tmp_path / "root")}
    assert tasks[("rge-vae@authors", 1)].model_path.endswith("m/authors-vae.npz")
    assert tasks[("rge-vae", 0)].model_path.endswith("m/vae.npz")
    assert tasks[("mge-betavae@authors", 0)].explore["bootstrap"] == 100  # the base algorithm's rules, budget-capped
    assert tasks[("rge-vae@authors", 0)].out.endswith("runs/dmp/rge-vae@authors/seed00")
    for algorithms, models, message in [
        ('["rge-efr@authors"]', "", "only the algorithms of a trained model take a model tag"),
        ('["rge-vae@authors"]', 'vae = "v.npz"', 'rge-vae@authors needs a trained model: add vae@authors = "FILE"'),
        ('["rge-vae"]', '"gan@x" = "g.npz"', "unknown model 'gan@x'"),
    ]:
        path.write_text(f'name = "t"\nepisodes = 100\nseeds = 1\nalgorithms = {algorithms}\n[models]\n{models}\n')
        with pytest.raises(CampaignSpecError, match=message):
            load_spec(path)


def other_platform(numerics: dict) -> dict:
    """The numerics platform of a machine with AVX-512 (numpy finds its level; torch runs its kernels)."""
    other = json.loads(json.dumps(numerics))
    other["numpy"]["found"] = [*other["numpy"]["found"], "X86_V4"]
    other["torch"]["cpu_capability"] = "AVX512"
    other["key"] = platform_key(other)
    return other


def test_the_manifest_says_whether_the_runs_share_one_numerics_platform(tmp_path):
    spec = load_spec(write(tmp_path, 'name = "n"\nepisodes = 200\nseeds = 2\nalgorithms = ["rpe"]\n'))
    manifest = run_campaign(spec, tmp_path / "root", log=lambda line: None)
    (key, platform), = manifest["numerics"]["platforms"].items()  # fmt: skip
    paths = [r["path"] for r in manifest["runs"]]
    assert manifest["numerics"]["uniform"] is True and platform["runs"] == paths and platform["platform"]["torch"]
    assert [r["numerics_key"] for r in manifest["runs"]] == [key, key]
    # seed 1 as if another machine had computed it
    record_path = tmp_path / "root" / paths[1] / RECORD_FILE
    record = json.loads(record_path.read_text())
    record["provenance"]["numerics"] = other = other_platform(record["provenance"]["numerics"])
    record_path.write_text(json.dumps(record))
    manifest = run_campaign(spec, tmp_path / "root", log=lambda line: None)
    assert manifest["executed"] == 0 and manifest["numerics"]["uniform"] is False
    platforms = manifest["numerics"]["platforms"]
    assert {k: p["runs"] for k, p in platforms.items()} == {key: [paths[0]], other["key"]: [paths[1]]}
    assert platforms[other["key"]]["platform"] == other and manifest["runs"][1]["numerics_key"] == other["key"]
    results = aggregate(tmp_path / "root" / MANIFEST_FILE)
    assert results["campaign_numerics"] == manifest["numerics"]


@pytest.mark.parametrize(
    ("env", "source", "episodes"), [("ergojr-sim", None, 24), ("reacher", "envs.reacher:Reacher", 300)]
)
def test_a_campaign_runs_aggregates_and_draws_on_any_registered_environment(tmp_path, monkeypatch, env, source,
                                                                           episodes):  # fmt: skip
    if source:
        monkeypatch.setitem(envs.REGISTRY, env, source)  # a user's environment, registered by its import path
    text = f'name = "e"\nenv = "{env}"\nepisodes = {episodes}\nseeds = 2\nalgorithms = ["rpe", "rge-efr"]\n'
    spec = load_spec(write(tmp_path, text + "[settings]\nbootstrap = 8\n"))
    manifest = run_campaign(spec, tmp_path / "root", log=lambda line: None)
    assert manifest["variants"] == [env] and manifest["executed"] == 4  # no controller: the environment's name
    assert [r["path"] for r in manifest["runs"]][:1] == [f"runs/{env}/rpe/seed00"]
    results = aggregate(tmp_path / "root" / MANIFEST_FILE)
    assert results["variants"] == [env] and results["algorithms"] == ["rpe", "rge-efr"]
    assert {algo: g["seeds"] for algo, g in results["groups"][env].items()} == {"rpe": [0, 1], "rge-efr": [0, 1]}
    figure, numbers = plot_coverage_curves(curves(results, env), title=env)
    assert numbers["order"] == ["rpe", "rge-efr"] and len(figure.axes[0].lines) >= 2
    assert all(0 < band["mean"][-1] <= 1 for band in numbers["bands"].values())
