"""Running campaigns: skip finished runs, re-run corrupt or stale ones, same results on every executor."""

import json
import re
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from imgep import executors
from imgep.campaign import load_spec, plan
from imgep.envs import Arm2Balls
from imgep.envs.arm2balls import uniform_dataset
from imgep.errors import ImgepError
from imgep.executors import run_campaign, run_state
from imgep.formats.manifest import LAST_RUN_FILE, MANIFEST_FILE, MANIFEST_FORMAT, load_manifest
from imgep.formats.model import ModelFormatError, save_vae
from imgep.formats.run import CHECKPOINT_RECORD, RECORD_FILE
from imgep.vae import VAEConfig, train_vae

SPEC = """
name = "t"
episodes = 300
seeds = 2
algorithms = ["rpe", "rge-efr", "mge-efr", "rge-online"]
[algorithm.rge-online]
bootstrap = 100
online_epochs = 1
"""


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(SPEC)
    return load_spec(path)


def shas(manifest: dict) -> dict[str, str]:
    return {f"{r['algo']}/{r['seed']}": r["history_sha256"] for r in manifest["runs"]}


def quiet(_line: str) -> None:
    pass


@pytest.fixture
def finished(spec, tmp_path):
    """The campaign run once, inline, under tmp_path/inline."""
    return run_campaign(spec, tmp_path / "inline", log=quiet)


def test_a_campaign_runs_everything_then_skips_what_is_finished(spec, tmp_path, finished):
    root = tmp_path / "inline"
    assert finished["executed"] == 8 and len(finished["runs"]) == 8
    on_disk = load_manifest(root / MANIFEST_FILE)
    assert on_disk["runs"] == finished["runs"] and on_disk["provenance"]["git"]["commit"]
    assert on_disk["format"] == MANIFEST_FORMAT and on_disk["env"] == "arm2balls" and on_disk["name"] == "t"
    assert json.loads((root / LAST_RUN_FILE).read_text())["executed"] == 8
    stamp = (root / MANIFEST_FILE).stat().st_mtime_ns
    lines = []
    again = run_campaign(spec, root, log=lines.append)
    assert again["executed"] == 0 and shas(again) == shas(finished)
    assert "8 already finished, 0 to run" in lines[0]
    assert lines[-1].endswith("(unchanged)") and (root / MANIFEST_FILE).stat().st_mtime_ns == stamp


def test_a_corrupt_run_is_reported_and_rerun_to_the_same_result(spec, tmp_path, finished):
    root = tmp_path / "inline"
    history = root / "runs/dmp/rge-efr/seed01/history.npz"
    history.write_bytes(history.read_bytes()[:1000])
    (root / "runs/dmp/rpe/seed00/run.json").unlink()  # an interrupted run: no record
    (root / "runs/dmp/rpe/seed00/.history.npz.x.part").write_bytes(b"half")
    states = {s.task.label: s for s in map(run_state, plan(spec, root))}
    assert states["dmp/rge-efr/seed01"].state == "invalid" and "history.npz" in states["dmp/rge-efr/seed01"].reason
    assert states["dmp/rpe/seed00"].state == "missing"
    lines = []
    again = run_campaign(spec, root, log=lines.append)
    assert again["executed"] == 2 and shas(again) == shas(finished)
    assert any(line.startswith("re-running dmp/rge-efr/seed01") for line in lines)
    assert not list((root / "runs/dmp/rpe/seed00").glob(".*.part"))


def test_a_killed_run_resumes_from_its_checkpoint_to_the_same_result(spec, tmp_path, finished, interrupt, monkeypatch):
    tasks = {t.label: t for t in plan(spec, tmp_path / "killed")}
    task = asdict(tasks["dmp/rge-online/seed01"])
    interrupt(lambda: executors.execute(task), after=250)  # killed: a Ctrl-C once its rollouts made 250 episodes
    folder = Path(task["out"])
    kept = json.loads((folder / CHECKPOINT_RECORD).read_text())["episodes_done"]
    assert 100 < kept < 300 and (folder / "vae.npz").exists()  # every 30 episodes, a tenth of the budget
    assert run_state(tasks["dmp/rge-online/seed01"]).state == "missing"
    monkeypatch.setattr("imgep.vae.train_vae", lambda *a, **k: pytest.fail("the kept bootstrap model was retrained"))
    summary = executors.execute(asdict(tasks["dmp/rge-online/seed01"]))
    assert summary["history_sha256"] == shas(finished)["rge-online/1"]
    assert json.loads((folder / RECORD_FILE).read_text())["resumed_at"] == [kept]


def test_a_checkpoint_of_another_run_is_set_aside_and_the_run_starts_again(spec, tmp_path, finished, interrupt):
    tasks = {t.label: t for t in plan(spec, tmp_path / "mixed")}
    other = asdict(tasks["dmp/rge-efr/seed01"])
    interrupt(lambda: executors.execute(other), after=250)
    folder = Path(tasks["dmp/rge-efr/seed00"].out)
    shutil.copytree(other["out"], folder)  # a checkpoint of seed 1 where seed 0 belongs
    summary = executors.execute(asdict(tasks["dmp/rge-efr/seed00"]))
    assert summary["history_sha256"] == shas(finished)["rge-efr/0"]
    assert "resumed_at" not in json.loads((folder / RECORD_FILE).read_text())
    assert not (folder / CHECKPOINT_RECORD).exists()


def test_runs_made_with_other_settings_are_not_mistaken_for_current_ones(spec, tmp_path, finished):
    path = tmp_path / "t.toml"
    path.write_text(SPEC + "[settings]\nnoise = 0.1\n")
    changed = load_spec(path)
    states = [run_state(t) for t in plan(changed, tmp_path / "inline")]
    assert {s.state for s in states if s.task.algo != "rpe"} == {"invalid"}
    assert all("config differs" in s.reason for s in states if s.task.algo != "rpe")


def test_a_run_of_another_environment_is_not_mistaken_for_a_current_one(spec, tmp_path, finished):
    record_path = tmp_path / "inline" / "runs/dmp/rpe/seed00" / RECORD_FILE
    record = json.loads(record_path.read_text())
    record_path.write_text(json.dumps({**record, "env": "arm3balls"}))
    states = {s.task.label: s for s in map(run_state, plan(spec, tmp_path / "inline"))}
    assert states["dmp/rpe/seed00"].state == "invalid" and "env differs" in states["dmp/rpe/seed00"].reason
    assert states["dmp/rpe/seed01"].state == "finished"


def test_a_failed_run_fails_the_campaign_without_a_manifest(spec, tmp_path, monkeypatch, capsys):
    real = executors.execute

    def flaky(task):
        if task["algo"] == "mge-efr" and task["seed"] == 1:
            raise RuntimeError("motor stopped answering")
        return real(task)

    monkeypatch.setattr(executors, "execute", flaky)
    root = tmp_path / "failing"
    with pytest.raises(RuntimeError, match=r"1 run\(s\) failed: dmp/mge-efr/seed01: RuntimeError: motor stopped"):
        run_campaign(spec, root, log=quiet)
    assert not (root / MANIFEST_FILE).exists()
    assert (root / "runs/dmp/mge-efr/seed00/run.json").exists()
    from imgep.cli import main

    assert main(["campaign", str(spec.path), "--root", str(root)]) == 1  # failed runs: exit 1, not a usage error
    assert "error: imgep campaign: campaign t: 1 run(s) failed: dmp/mge-efr/seed01" in capsys.readouterr().err
    assert not (root / MANIFEST_FILE).exists()


def test_local_processes_give_the_same_results(spec, tmp_path, finished):
    pooled = run_campaign(spec, tmp_path / "pool", workers=2, log=quiet)
    assert shas(pooled) == shas(finished)


def test_dask_on_a_local_cluster_gives_the_same_results(spec, tmp_path, finished):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:  # fmt: skip
        on_dask = run_campaign(spec, tmp_path / "dask", dask=cluster.scheduler_address, log=quiet)
    assert shas(on_dask) == shas(finished)


def test_an_unreachable_scheduler_is_a_clear_error(spec, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT", "1s")
    with pytest.raises(ImgepError, match=r"^Dask scheduler tcp://127.0.0.1:9: cannot reach it \("):
        run_campaign(spec, tmp_path / "x", dask="tcp://127.0.0.1:9", log=quiet)
    from imgep.cli import main

    assert main(["campaign", str(spec.path), "--root", str(tmp_path / "x"), "--dask", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: imgep campaign: Dask scheduler tcp://127.0.0.1:9: cannot reach it"), err


def test_model_files_are_checked_before_anything_runs(tmp_path, capsys):
    path = tmp_path / "v.toml"
    text = SPEC.split("[algorithm")[0].replace('"rge-online"]', '"rge-vae"]')
    path.write_text(text + '[models]\nvae = "vae.npz"\n')
    (tmp_path / "root").mkdir()
    (tmp_path / "root" / "vae.npz").write_bytes(b"not a model")
    with pytest.raises(ModelFormatError, match="^" + re.escape(f"{path}: [models] ") + ".*vae.npz"):
        run_campaign(load_spec(path), tmp_path / "root", log=quiet)
    assert not (tmp_path / "root" / "runs").exists()
    from imgep.cli import main

    assert main(["campaign", str(path), "--root", str(tmp_path / "root")]) == 2  # a bad model is bad input
    assert f"error: imgep campaign: {path}: [models] " in capsys.readouterr().err
    assert not (tmp_path / "root" / "runs").exists()


def test_model_free_runs_go_first_and_the_full_campaign_then_runs_only_the_rest(tmp_path):
    path = tmp_path / "v.toml"
    text = SPEC.split("[algorithm")[0].replace('"mge-efr", "rge-online"]', '"rge-vae"]')
    text = text.replace("seeds = 2", "seeds = 1")
    path.write_text(text + '[models]\nvae = "vae.npz"\n')
    root = tmp_path / "root"  # no model yet: the model-free runs need none
    assert run_campaign(load_spec(path), root, model_free_only=True, log=quiet) is None
    assert sorted(p.parent.name for p in (root / "runs" / "dmp").glob("*/seed00")) == ["rge-efr", "rpe"]
    assert not (root / MANIFEST_FILE).exists()
    images = uniform_dataset(Arm2Balls(), 64, np.random.default_rng(0))["images"]
    save_vae(root / "vae.npz", train_vae(images, VAEConfig(epochs=1, threads=1), seed=0))
    lines = []
    manifest = run_campaign(load_spec(path), root, log=lines.append)
    assert manifest["executed"] == 1 and len(manifest["runs"]) == 3  # only rge-vae was left
    assert any("2 already finished, 1 to run" in line for line in lines)


def test_campaign_cli(spec, tmp_path, capsys):
    from imgep.cli import main

    assert main(["campaign", str(tmp_path / "t.toml"), "--root", str(tmp_path / "cli")]) == 0
    assert main(["campaign", str(tmp_path / "t.toml"), "--root", str(tmp_path / "cli"), "--dry-run"]) == 0
    assert capsys.readouterr().out.count("\tfinished") == 8
    assert main(["campaign", str(tmp_path / "missing.toml")]) == 2
    assert "no such campaign spec" in capsys.readouterr().err
    assert main(["aggregate", str(tmp_path / "cli" / MANIFEST_FILE), "--out", str(tmp_path / "r.json")]) == 0
    assert json.loads(Path(tmp_path / "r.json").read_text())["groups"]["dmp"]["rpe"]["seeds"] == [0, 1]
