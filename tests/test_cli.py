"""The real command line, through a subprocess, with tiny budgets."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest


def imgep(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "imgep", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupted_once(*args, written):
    """Run ``imgep ARGS``, send it a Ctrl-C (SIGINT) once the file ``written`` exists; (exit code, stderr).

    The command starts with SIGINT at its default action: a suite launched in the background (``nohup ... &``)
    inherits SIGINT ignored, and Python then never raises KeyboardInterrupt, so the command would run to its end.
    """
    proc = subprocess.Popen([sys.executable, "-m", "imgep", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)  # fmt: skip
    deadline = time.monotonic() + 60
    while not written.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=30)
    return proc.returncode, stderr


@pytest.mark.parametrize(("algo", "controller"), [("rpe", "dmp"), ("rge-efr", "rbf"), ("mge-efr", "dmp")])
def test_explore_then_coverage(tmp_path, algo, controller):
    out = tmp_path / algo
    done = imgep("explore", "--algo", algo, "--controller", controller, "--episodes", 400, "--bootstrap", 50,
                 "--seed", 2, "--out", out)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert f"{algo} (arm2balls, {controller}, seed 2): 400 episodes" in done.stdout
    record = json.loads((out / "run.json").read_text())
    assert record["controller"] == controller and record["n_params"] == {"dmp": 56, "rbf": 49}[controller]
    assert record["env"] == "arm2balls" and record["evaluated"] == "ball" and record["format"] == 2
    assert record["config"]["bootstrap"] == (400 if algo == "rpe" else 50)
    shown = imgep("coverage", out, "--every", 200)
    assert shown.returncode == 0, shown.stderr
    rows = [line.split("\t") for line in shown.stdout.splitlines()[2:]]
    assert [int(n) for n, _ in rows] == [200, 400]
    assert float(rows[-1][1]) == pytest.approx(record["coverage"]["ratio"][-1], abs=1e-6)
    other = imgep("coverage", out, "--grid", 50)
    assert other.returncode == 0 and "50x50" in other.stdout


def test_same_seed_same_history_through_the_cli(tmp_path):
    args = ["explore", "--algo", "mge-efr", "--episodes", 300, "--seed", 9, "--object-size", 0.15]
    assert imgep(*args, "--out", tmp_path / "a").returncode == 0
    assert imgep(*args, "--out", tmp_path / "b").returncode == 0
    a, b = np.load(tmp_path / "a/history.npz"), np.load(tmp_path / "b/history.npz")
    for name in a.files:
        np.testing.assert_array_equal(a[name], b[name])
    assert json.loads((tmp_path / "a/run.json").read_text())["config"]["env"]["object_size"] == 0.15


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "rge-magic"], "argument --algo: invalid choice: 'rge-magic'"),
        (["--algo", "rpe", "--episodes", "0"], "argument --episodes: must be a positive integer, got '0'"),
        (["--algo", "rpe", "--episodes", "-5"], "argument --episodes: must be a positive integer, got '-5'"),
        (
            ["--algo", "rge-efr", "--episodes", "50", "--bootstrap", "80"],
            "--bootstrap 80: must lie in [0, episodes = 50]",
        ),
        (["--algo", "rge-efr", "--noise", "-1"], "--noise -1.0: must be >= 0"),
        (["--algo", "rge-efr", "--noise", "nan"], "argument --noise: must be a finite number, got 'nan'"),
        (["--algo", "rge-efr", "--noise", "lots"], "argument --noise: not a number: 'lots'"),
        (["--algo", "rge-efr", "--n-explore", "2.5"], "argument --n-explore: not an integer: '2.5'"),
        (["--algo", "rge-efr", "--module-epsilon", "1.5"], "--module-epsilon 1.5: must lie in [0, 1]"),
        (["--algo", "rge-efr", "--schedule", "daily"], "--schedule 'daily': choose one of block, episode"),
        (["--algo", "rge-efr", "--contextual", "maybe"], "argument --contextual: expected yes or no, got 'maybe'"),
        (["--algo", "rge-efr", "--contextual", "yes"], "--contextual True: needs the episode schedule"),
        (["--algo", "rge-efr", "--random-episodes", "2"], "--random-episodes 2.0: must lie in [0, 1]"),
        (["--algo", "rpe", "--object-size", "0"], "--object-size 0.0: must be > 0"),
        (["--algo", "rpe", "--n-steps", "0"], "--n-steps 0: must be a positive integer"),
        (["--algo", "rpe", "--random-start", "sometimes"], "argument --random-start: expected yes or no"),
        (["--algo", "rpe", "--env", "mujoco"], "argument --env: invalid choice: 'mujoco'"),
        (["--algo", "rpe", "--frobnicate"], "unrecognized arguments: --frobnicate"),
        (["--algo", "rge-efr", "--goal-sampler", "kde"], "--goal-sampler 'kde': the engineered goal space samples"),
        (["--algo", "rge-efr-rare", "--goal-sampler", "normal"], "rge-efr-rare samples rare goals"),
        (["--algo", "rge-efr", "--rare-exponent", "-2"], "--rare-exponent: applies to --goal-sampler rare only"),
        (["--algo", "rge-efr-rare", "--rare-exponent", "1"], "--rare-exponent 1.0: must be <= 0"),
        (["--algo", "rge-online", "--retrain-every", "5"], "--retrain-every: applies to rge-continual only"),
        (["--algo", "rge-continual", "--retrain-epochs", "0"], "--retrain-epochs 0: must be a positive integer"),
    ],
)
def test_bad_flags_fail_with_one_line_and_write_nothing(tmp_path, args, message):
    out = tmp_path / "out"
    done = imgep("explore", *args, "--out", out)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], done.stderr
    # the command is named, except for unknown flags, which the top-level parser reports ("error: imgep: ...")
    prefix = "error: imgep: " if "unrecognized" in message else "error: imgep explore: "
    assert lines[0].startswith(prefix), done.stderr
    assert not out.exists()


def test_rarity_biased_goals_through_the_cli_are_recorded(tmp_path):
    done = imgep("explore", "--algo", "rge-efr", "--goal-sampler", "rare", "--rare-exponent", "-0.5", "--episodes",
                 "400", "--out", tmp_path / "a")  # fmt: skip
    assert done.returncode == 0, done.stderr
    record = json.loads((tmp_path / "a" / "run.json").read_text())
    assert record["config"]["goal_sampler"] == "rare"
    assert record["config"]["rare_sampling"] == {"rare_exponent": -0.5, "rare_bandwidth": 1.0, "rare_refit": 500,
                                                 "rare_points": 2000}  # fmt: skip
    (sampler,) = [m["sampler"] for m in record["goal_space"]["modules"]]
    assert sampler["kind"] == "rare" and sampler["fits"] == 1 and sampler["fitted_on"] == 100
    same = imgep("explore", "--algo", "rge-efr-rare", "--rare-exponent", "-0.5", "--episodes", "400", "--out",
                 tmp_path / "b")  # fmt: skip
    assert same.returncode == 0, same.stderr
    a, b = (np.load(tmp_path / x / "history.npz") for x in "ab")
    # the named algorithm is the base one with the sampler (goals are NaN in the bootstrap)
    assert all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a.files)


def test_an_unknown_controller_is_a_setting_error_naming_the_flag(tmp_path):
    out = tmp_path / "out"
    done = imgep("explore", "--algo", "rpe", "--controller", "pid", "--out", out)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0].startswith("error: imgep explore: --controller 'pid': ")
    assert "dmp" in lines[0] and "rbf" in lines[0]  # the choices are named
    assert not out.exists()


def test_the_episode_schedule_with_a_random_start_through_the_cli(tmp_path):
    out = tmp_path / "run"
    done = imgep("explore", "--algo", "rge-efr", "--schedule", "episode", "--random-start", "yes", "--contextual",
                 "yes", "--random-episodes", 0.2, "--episodes", 300, "--bootstrap", 50, "--seed", 3,
                 "--out", out)  # fmt: skip
    assert done.returncode == 0, done.stderr
    record = json.loads((out / "run.json").read_text())
    config = record["config"]
    assert config["schedule"] == "episode" and config["contextual"] is True and config["random_episodes"] == 0.2
    assert config["env"]["random_start"] is True and "ball_start" in [f["name"] for f in record["outcome_fields"]]
    history = np.load(out / "history.npz")
    assert list(history["phase_names"]) == ["bootstrap", "explore", "exploit", "random"]
    assert history["ball_start"].shape == (300, 2) and history["context_encoding"].shape == (300, 2)
    assert np.bincount(history["phase"], minlength=4)[0] == 50 and np.bincount(history["phase"])[3] > 0


def test_existing_folder_is_refused_unless_overwrite(tmp_path):
    out = tmp_path / "run"
    assert imgep("explore", "--algo", "rpe", "--episodes", 100, "--out", out).returncode == 0
    before = (out / "history.npz").read_bytes()
    refused = imgep("explore", "--algo", "rpe", "--episodes", 100, "--seed", 1, "--out", out)
    expected = f"error: imgep explore: --out {out}: folder is not empty (overwrite to replace the run in it)"
    assert refused.returncode == 2 and refused.stderr.strip() == expected
    assert (out / "history.npz").read_bytes() == before
    replaced = imgep("explore", "--algo", "rpe", "--episodes", 100, "--seed", 1, "--out", out, "--overwrite")
    assert replaced.returncode == 0
    assert json.loads((out / "run.json").read_text())["seed"] == 1


def test_unwritable_output_path(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    done = imgep("explore", "--algo", "rpe", "--out", blocker / "run")
    assert done.returncode == 2 and "cannot write there" in done.stderr and f"--out {blocker}/run" in done.stderr


def test_coverage_of_a_missing_or_corrupt_run(tmp_path):
    from imgep.formats.run import write_record

    done = imgep("coverage", tmp_path / "nothing")
    assert done.returncode == 2 and "nothing/run.json: no such run record" in done.stderr  # the record is read first
    (tmp_path / "bad").mkdir()
    write_record(tmp_path / "bad", {"status": "complete", "config": {"episodes": 10}, "history_sha256": "0" * 64})
    done = imgep("coverage", tmp_path / "bad")
    assert done.returncode == 2 and "bad/history.npz: no such history file" in done.stderr
    (tmp_path / "bad/history.npz").write_bytes(b"PK\x03\x04 truncated")
    done = imgep("coverage", tmp_path / "bad")
    assert done.returncode == 2 and "bad/history.npz: unreadable or truncated" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and done.stderr.startswith("error: imgep coverage: ")
    (tmp_path / "bad/run.json").write_text('{"format": 1, "status": "complete"}')
    done = imgep("coverage", tmp_path / "bad")
    assert done.returncode == 2 and "run record format 1, expected 2" in done.stderr


def test_a_killed_run_leaves_nothing_that_looks_complete(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "imgep", "explore", "--algo", "rge-efr", "--episodes", "2000000", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert out.is_dir()
    assert not (out / "run.json").exists() and not (out / "history.npz").exists()


def test_an_interrupted_run_resumes_to_the_history_of_an_uninterrupted_one(tmp_path):
    args = ["explore", "--algo", "rge-efr", "--episodes", 20000, "--seed", 3, "--no-progress"]
    out = tmp_path / "run"
    returncode, stderr = interrupted_once(*args, "--out", out, written=out / "checkpoint.json")
    assert returncode == 130 and "--resume continues from its last checkpoint" in stderr
    assert not (out / "run.json").exists()
    other = imgep(*args[:-1], "--seed", 4, "--out", out, "--resume")
    assert other.returncode == 2 and len(other.stderr.strip().splitlines()) == 1
    assert f"{out / 'checkpoint.json'}: the run was started with another seed" in other.stderr
    resumed = imgep(*args, "--out", out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    whole = imgep(*args, "--out", tmp_path / "whole", "--checkpoint-every", 0)
    assert whole.returncode == 0 and not (tmp_path / "whole/checkpoint.json").exists()
    a, b = json.loads((out / "run.json").read_text()), json.loads((tmp_path / "whole/run.json").read_text())
    assert a["history_sha256"] == b["history_sha256"] and len(a["resumed_at"]) == 1
    assert not list(out.glob("checkpoint*"))


@pytest.mark.parametrize(
    ("make", "extra", "message"),
    [
        (False, [], "no checkpoint.json to resume from"),
        (True, [], "holds a finished run, nothing to resume"),
        (True, ["--overwrite"], "resume continues the run in it, overwrite would replace it"),
    ],
)
def test_resume_needs_an_unfinished_run(tmp_path, make, extra, message):
    args = ["explore", "--algo", "rpe", "--episodes", 100, "--out", tmp_path / "run"]
    if make:
        assert imgep(*args).returncode == 0
    (tmp_path / "run").mkdir(exist_ok=True)
    done = imgep(*args, "--resume", *extra)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and message in done.stderr


def test_help_and_module_entry_point():
    done = imgep("explore", "--help")
    assert done.returncode == 0 and "--object-size" in done.stdout and "--controller" in done.stdout
    for flag in ("--schedule", "--random-episodes", "--exploit-probability", "--contextual", "--chunk",
                 "--interest-init", "--competence-max", "--random-start", "--env"):  # fmt: skip
        assert flag in done.stdout, flag
    assert "--episodes" in done.stdout and "--link-lengths" not in done.stdout  # tuples have no flag


def test_dataset_train_and_explore_with_a_vae(tmp_path):
    data, model, run = tmp_path / "d.npz", tmp_path / "vae.npz", tmp_path / "run"
    done = imgep("dataset", "--env", "arm2balls", "--n", 300, "--seed", 1, "--out", data)
    assert done.returncode == 0, done.stderr
    done = imgep("train-vae", "--data", data, "--beta", 1, "--latents", 6, "--epochs", 2, "--seed", 0, "--out", model)
    assert done.returncode == 0, done.stderr
    assert "2 epochs" in done.stdout
    done = imgep("explore", "--algo", "rge-vae", "--vae", model, "--episodes", 450, "--out", run)
    assert done.returncode == 0, done.stderr
    record = json.loads((run / "run.json").read_text())
    assert record["config"]["bootstrap"] == 400
    assert record["model"]["path"] == str(model) and len(record["model"]["fingerprint"]) == 64
    assert record["goal_space"]["dim"] == 6
    history = np.load(run / "history.npz")
    assert history["encoding"].shape == (450, 6) and not np.isnan(history["encoding"]).any()


def test_train_vae_holds_out_images_and_chooses_among_candidates_by_their_loss(tmp_path):
    from imgep.formats.model import load_vae

    data, model = tmp_path / "d.npz", tmp_path / "vae.npz"
    assert imgep("dataset", "--n", 160, "--seed", 1, "--out", data).returncode == 0
    flags = ("--epochs", 2, "--batch-size", 64, "--threads", 1, "--validation", 32, "--candidates", 2)
    done = imgep("train-vae", "--data", data, *flags, "--select-epoch", 1, "--init", "pytorch-2018", "--seed", 4,
                 "--out", model)  # fmt: skip
    assert done.returncode == 0, done.stderr
    training = load_vae(model).training
    assert training["n_images"] == 128 and training["validation_images"] == 32
    assert [c["seed"] for c in training["selection"]["candidates"]] == [4, 5]
    assert f"chose seed {training['seed']} by held-out loss at epoch 1" in done.stdout
    assert load_vae(model).config.init == "pytorch-2018"
    bad = {
        ("--candidates", 2): "--candidates needs held-out images to choose by: give --validation N",
        ("--validation", 160): "--validation 160: the dataset",
        ("--select-epoch", 1): "--select-epoch chooses among candidates: give --candidates K",
        ("--candidates", 2, "--validation", 8, "--select-epoch", 3): "--select-epoch 3: more than the training's 1",
        ("--init", "xavier"): "argument --init: invalid choice",
    }
    for flags, message in bad.items():
        out = tmp_path / "m.npz"
        done = imgep("train-vae", "--data", data, "--epochs", 1, *flags, "--out", out)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1 and message in lines[0], (flags, done.stderr)
        assert not out.exists()


def test_train_vae_interrupted_resumes_to_the_uninterrupted_model(tmp_path):
    from imgep.formats.model import load_vae

    data, out, kept = tmp_path / "d.npz", tmp_path / "vae.npz", tmp_path / "vae.npz.training"
    assert imgep("dataset", "--n", 128, "--seed", 1, "--out", data).returncode == 0
    args = ["train-vae", "--data", data, "--latents", 4, "--epochs", 4, "--batch-size", 64, "--threads", 1,
            "--validation", 32, "--no-progress"]  # fmt: skip
    returncode, stderr = interrupted_once(*args, "--out", out, written=kept / "seed-0.npz")
    assert returncode == 130 and "no model was written; the same command with --resume continues" in stderr
    assert not out.exists() and (kept / "seed-0.npz").exists()
    again = imgep(*args, "--out", out)
    assert again.returncode == 2 and "holds the state of an interrupted training: --resume goes on" in again.stderr
    other = imgep(*args, "--lr", 5e-4, "--out", out, "--resume")
    assert other.returncode == 2 and len(other.stderr.strip().splitlines()) == 1
    assert "seed-0.npz: kept by another training (config.lr 0.001 there, 0.0005 now)" in other.stderr
    resumed = imgep(*args, "--out", out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert not kept.exists()
    whole = imgep(*args, "--out", tmp_path / "whole.npz", "--checkpoint-every", 0)
    assert whole.returncode == 0 and not (tmp_path / "whole.npz.training").exists()
    a, b = load_vae(out), load_vae(tmp_path / "whole.npz")
    assert a.fingerprint == b.fingerprint and len(a.training["resumed_at"]) == 1
    nothing = imgep(*args, "--out", tmp_path / "new.npz", "--resume")
    assert nothing.returncode == 2 and "--resume: " in nothing.stderr and "no state of an interrupted" in nothing.stderr


def test_a_dataset_is_drawn_with_the_environment_constants_given(tmp_path):
    from imgep.envs import make_env
    from imgep.formats.dataset import load_dataset

    done = imgep("dataset", "--n", 20, "--seed", 3, "--ball-render-radius", 0.1, "--out", tmp_path / "small.npz")
    assert done.returncode == 0, done.stderr
    arrays, meta = load_dataset(tmp_path / "small.npz")
    assert meta["env_config"]["ball_render_radius"] == 0.1 and meta["env_config"]["distractor_render_radius"] == 0.15
    expected = make_env("arm2balls", {"ball_render_radius": 0.1}).observation_dataset(20, 3)[1]
    np.testing.assert_array_equal(arrays["images"], expected["images"])
    assert not np.array_equal(arrays["images"], make_env("arm2balls").observation_dataset(20, 3)[1]["images"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["explore", "--algo", "rge-vae", "--out", "{tmp}/r"], "--algo rge-vae: needs a trained model, --vae FILE"),
        (["explore", "--algo", "rge-vae", "--vae", "{tmp}/none.npz", "--out", "{tmp}/r"], "none.npz: no such model"),
        (["explore", "--algo", "rge-efr", "--vae", "{tmp}/x.npz", "--out", "{tmp}/r"], "does not use a trained model"),
        (["explore", "--algo", "rge-vae", "--vae", "{tmp}/junk.npz", "--out", "{tmp}/r"], "junk.npz"),
        (["train-vae", "--data", "{tmp}/none.npz", "--out", "{tmp}/m.npz"], "none.npz: no such dataset file"),
        (["train-vae", "--data", "{tmp}/junk.npz", "--out", "{tmp}/m.npz"], "junk.npz: unreadable or truncated"),
        (["train-vae", "--data", "{tmp}/floats.npz", "--out", "{tmp}/m.npz"], "dtype float64, expected (N, 64, 64, 3)"),
        (["dataset", "--n", "0", "--out", "{tmp}/d.npz"], "argument --n: must be a positive integer"),
        (["dataset", "--n", "5", "--out", "{tmp}/junk.npz"], "junk.npz: already exists"),
        (
            ["dataset", "--n", "5", "--ball-render-radius", "0", "--out", "{tmp}/m.npz"],
            "--ball-render-radius 0.0: must be",
        ),
        (
            ["dataset", "--env", "ergojr-sim", "--object-size", "0.2", "--out", "{tmp}/m.npz"],
            "not a constant of environ",
        ),
    ],
)
def test_bad_model_and_dataset_inputs(tmp_path, args, message):
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not really")
    np.savez(tmp_path / "floats.npz", images=np.zeros((4, 64, 64, 3)))
    done = imgep(*[a.format(tmp=tmp_path) for a in args])
    assert done.returncode == 2, done.stdout
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], done.stderr
    assert not (tmp_path / "r").exists() and not (tmp_path / "m.npz").exists()
