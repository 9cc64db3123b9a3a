"""The run format (imgep.formats.run): a run folder's history and record, written last, checked against each other."""

import json

import numpy as np
import pytest

from imgep.errors import ImgepError
from imgep.explorer import ExploreConfig
from imgep.formats.run import (
    CHECKPOINT_RECORD,
    FORMAT_VERSION,
    HISTORY_FILE,
    RECORD_FILE,
    OutputFolderError,
    RunFormatError,
    checkpoint_name,
    drop_checkpoint,
    load_checkpoint,
    load_history,
    load_record,
    load_run,
    prepare_output,
    save_checkpoint,
    save_history,
    write_record,
)
from imgep.runner import run_exploration

PHASES = ("bootstrap", "explore", "exploit")
OUTCOME_FIELDS = [
    {"name": "ball", "shape": [2], "dtype": "float64"},
    {"name": "distractor", "shape": [2], "dtype": "float64"},
    {"name": "hand", "shape": [2], "dtype": "float64"},
    {"name": "grasp_step", "shape": [], "dtype": "int16"},
]


def explore(out, algo="mge-efr", episodes=350, env_config=None, seed=1) -> dict:
    prepare_output(out, overwrite=False)
    return run_exploration(algo=algo, env="arm2balls", env_config=env_config or {},
                           explore_config=ExploreConfig(episodes=episodes), seed=seed, out=out)  # fmt: skip


@pytest.fixture
def finished_run(tmp_path):
    out = tmp_path / "run"
    return out, explore(out)


def test_errors_are_imgep_errors():
    assert issubclass(RunFormatError, ImgepError) and issubclass(OutputFolderError, ImgepError)


def test_record_carries_everything_needed_to_rerun(finished_run):
    out, record = finished_run
    on_disk = json.loads((out / RECORD_FILE).read_text())
    assert on_disk == record
    assert record["format"] == FORMAT_VERSION == 2
    assert record["status"] == "complete" and record["seed"] == 1 and record["controller"] == "dmp"
    assert record["env"] == "arm2balls" and record["evaluated"] == "ball"
    assert [(f["name"], f["shape"], f["dtype"]) for f in record["outcome_fields"]] == [
        (f["name"], f["shape"], f["dtype"]) for f in OUTCOME_FIELDS
    ]
    assert record["config"]["episodes"] == 350 and record["config"]["env"]["object_size"] == 0.1
    assert {"numpy", "torch", "imgep", "python"} <= set(record["provenance"]["versions"])
    assert "commit" in record["provenance"]["git"]
    assert record["episodes_per_second"] > 0
    assert record["coverage"]["grid"] == 30 and record["coverage"]["episodes"][-1] == 350
    assert len(record["coverage"]["ratio"]) == len(record["coverage"]["episodes"])


def test_history_round_trip_and_equal_lengths(finished_run):
    out, record = finished_run
    loaded, arrays = load_run(out)
    assert loaded == record
    assert {len(a) for name, a in arrays.items() if name != "phase_names"} == {350}
    assert list(arrays["phase_names"]) == list(PHASES)
    assert arrays["params"].shape == (350, 56) and arrays["goal"].shape == (350, 4)
    assert arrays["grasp_step"].dtype == np.int16 and arrays["phase"].dtype == np.uint8


def test_a_varying_context_is_stored_and_declared(tmp_path):
    out = tmp_path / "run"
    record = explore(out, algo="rpe", episodes=200, env_config={"random_start": True})
    assert "ball_start" in [f["name"] for f in record["outcome_fields"]]
    _, arrays = load_run(out)
    assert arrays["ball_start"].shape == (200, 2) and np.abs(arrays["ball_start"]).max() <= 0.9
    assert len(np.unique(arrays["ball_start"], axis=0)) == 200  # a new start every episode


def test_truncated_history_is_refused_with_its_name(finished_run):
    out, _ = finished_run
    path = out / HISTORY_FILE
    path.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(RunFormatError, match="history.npz: unreadable or truncated"):
        load_history(path)
    with pytest.raises(RunFormatError, match="history.npz: unreadable or truncated"):
        load_run(out)


def test_missing_history_is_refused_with_its_name(finished_run):
    out, _ = finished_run
    (out / HISTORY_FILE).unlink()
    with pytest.raises(RunFormatError, match="history.npz: no such history file"):
        load_run(out)


def test_tampered_history_fails_the_checksum(finished_run):
    out, _ = finished_run
    arrays = dict(np.load(out / HISTORY_FILE))
    arrays["ball"][0] += 0.1
    phases = tuple(arrays.pop("phase_names"))
    save_history(out / HISTORY_FILE, arrays, phases)
    with pytest.raises(RunFormatError, match="checksum does not match the run record"):
        load_run(out)


def test_a_history_shorter_than_the_record_says_is_refused(finished_run):
    out, record = finished_run
    arrays = dict(np.load(out / HISTORY_FILE))
    phases = tuple(arrays.pop("phase_names"))
    sha = save_history(out / HISTORY_FILE, {k: v[:300] for k, v in arrays.items()}, phases)
    write_record(out, {**record, "history_sha256": sha})
    with pytest.raises(RunFormatError, match="300 episodes, record says otherwise"):
        load_run(out)


def test_incomplete_record_is_not_a_finished_run(finished_run):
    out, record = finished_run
    (out / RECORD_FILE).write_text(json.dumps({**record, "status": "running"}))
    with pytest.raises(RunFormatError, match="not complete"):
        load_run(out)
    (out / RECORD_FILE).write_text("{not json")
    with pytest.raises(RunFormatError, match="not a valid run record"):
        load_run(out)
    (out / RECORD_FILE).unlink()
    with pytest.raises(RunFormatError, match="run.json: no such run record"):
        load_run(out)


@pytest.mark.parametrize("found", [1, None, "2"])
def test_a_record_of_another_format_is_refused(finished_run, found):
    out, record = finished_run
    other = {k: v for k, v in record.items() if k != "format"}
    if found is not None:
        other["format"] = found
    (out / RECORD_FILE).write_text(json.dumps(other))
    with pytest.raises(RunFormatError, match=rf"run.json: run record format {found!r}, expected 2 \(re-run it\)"):
        load_record(out / RECORD_FILE)
    with pytest.raises(RunFormatError, match="run record format"):
        load_run(out)
    (out / RECORD_FILE).write_text("[]")
    with pytest.raises(RunFormatError, match="run record format None, expected 2"):
        load_record(out / RECORD_FILE)


def test_write_record_adds_the_format_and_returns_what_reads_back(tmp_path):
    record = write_record(tmp_path, {"status": "complete", "dims": (1, 2), 3: "x"})
    assert record == {"format": FORMAT_VERSION, "status": "complete", "dims": [1, 2], "3": "x"}
    assert load_record(tmp_path / RECORD_FILE) == record
    assert [p.name for p in tmp_path.iterdir()] == [RECORD_FILE]  # no temporary left beside it


def good_arrays(n: int = 3) -> dict[str, np.ndarray]:
    return {
        "params": np.zeros((n, 5)), "ball": np.zeros((n, 2)), "distractor": np.zeros((n, 2)),
        "hand": np.zeros((n, 2)), "grasp_step": np.zeros(n, np.int16), "encoding": np.zeros((n, 4)),
        "goal": np.zeros((n, 4)), "phase": np.zeros(n, np.uint8), "module": np.zeros(n, np.int16),
    }  # fmt: skip


def test_inconsistent_arrays_are_refused(tmp_path):
    path = tmp_path / HISTORY_FILE
    good = good_arrays()
    sha = save_history(path, good, PHASES)
    assert len(sha) == 64
    loaded = load_history(path, OUTCOME_FIELDS)
    assert len(loaded["ball"]) == 3 and list(loaded["phase_names"]) == list(PHASES)
    save_history(path, {**good, "ball": np.zeros((2, 2))}, PHASES)
    with pytest.raises(RunFormatError, match="'ball' has shape"):
        load_history(path, OUTCOME_FIELDS)
    save_history(path, {**good, "grasp_step": np.zeros(3)}, PHASES)  # floats where the field says int16
    with pytest.raises(RunFormatError, match="'grasp_step' has shape"):
        load_history(path, OUTCOME_FIELDS)
    save_history(path, {**good, "encoding": np.zeros((3, 5))}, PHASES)  # encoding and goal disagree on G
    with pytest.raises(RunFormatError, match="'encoding' has shape"):
        load_history(path)
    save_history(path, {k: v for k, v in good.items() if k != "goal"}, PHASES)
    with pytest.raises(RunFormatError, match="missing arrays goal"):
        load_history(path)
    save_history(path, {k: v for k, v in good.items() if k != "hand"}, PHASES)
    with pytest.raises(RunFormatError, match="missing arrays hand"):
        load_history(path, OUTCOME_FIELDS)
    save_history(path, {**good, "phase": np.array([0, 1, 3], np.uint8)}, PHASES)
    with pytest.raises(RunFormatError, match=r"'phase' holds codes outside 0..2"):
        load_history(path)


def test_output_folder_rules(tmp_path, finished_run):
    out, _ = finished_run
    with pytest.raises(OutputFolderError, match="folder is not empty \\(overwrite to replace the run in it\\)"):
        prepare_output(out, overwrite=False)
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    with pytest.raises(OutputFolderError, match="not a run folder"):
        prepare_output(other, overwrite=True)
    assert (other / "thesis.tex").read_text() == "precious"
    prepare_output(out, overwrite=True)
    assert list(out.iterdir()) == []
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(OutputFolderError, match="not a folder"):
        prepare_output(afile, overwrite=False)
    with pytest.raises(OutputFolderError, match="cannot write there"):
        prepare_output(afile / "run", overwrite=False)


def _partial(arrays: dict, n: int) -> dict:
    return {k: v[:n] for k, v in arrays.items() if k != "phase_names"}


def test_a_checkpoint_killed_mid_write_leaves_the_one_before(finished_run):
    out, record = finished_run
    arrays = load_history(out / HISTORY_FILE, OUTCOME_FIELDS)
    identity = {"algo": "mge-efr", "seed": 1}
    save_checkpoint(out, _partial(arrays, 100), PHASES, identity)
    save_history(out / checkpoint_name(200), _partial(arrays, 200), PHASES)  # killed before its record was written
    kept, history = load_checkpoint(out, OUTCOME_FIELDS)
    assert kept["episodes_done"] == 100 and kept["seed"] == 1 and len(history["params"]) == 100
    np.testing.assert_array_equal(history["params"], arrays["params"][:100])
    save_checkpoint(out, _partial(arrays, 300), PHASES, identity)
    assert sorted(p.name for p in out.glob("checkpoint-*.npz")) == [checkpoint_name(300)]  # the older ones dropped
    (out / RECORD_FILE).unlink()
    (out / HISTORY_FILE).unlink()
    prepare_output(out, overwrite=True)  # a folder holding only a checkpoint is a run folder
    assert list(out.iterdir()) == []


def test_a_checkpoint_record_without_its_history_is_refused(finished_run):
    out, _ = finished_run
    arrays = load_history(out / HISTORY_FILE, OUTCOME_FIELDS)
    save_checkpoint(out, _partial(arrays, 100), PHASES, {})
    (out / checkpoint_name(100)).unlink()
    with pytest.raises(RunFormatError, match=checkpoint_name(100)):
        load_checkpoint(out, OUTCOME_FIELDS)
    (out / CHECKPOINT_RECORD).write_text("{")
    with pytest.raises(RunFormatError, match="checkpoint record"):
        load_checkpoint(out, OUTCOME_FIELDS)
    drop_checkpoint(out)
    assert not (out / CHECKPOINT_RECORD).exists()
