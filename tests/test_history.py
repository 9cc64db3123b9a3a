import json

import numpy as np
import pytest

from imgep.envs import Arm2BallsConfig
from imgep.explorer import ExploreConfig
from imgep.history import RunFormatError, load_history, load_run, save_history
from imgep.runner import OutputFolderError, prepare_output, run_exploration


@pytest.fixture
def finished_run(tmp_path):
    out = tmp_path / "run"
    prepare_output(out, overwrite=False)
    record = run_exploration(
        algo="mge-efr", env_config=Arm2BallsConfig(), explore_config=ExploreConfig(episodes=350), seed=1, out=out
    )
    return out, record


def test_record_carries_everything_needed_to_rerun(finished_run):
    out, record = finished_run
    on_disk = json.loads((out / "run.json").read_text())
    assert on_disk == record
    assert record["status"] == "complete" and record["seed"] == 1 and record["controller"] == "dmp"
    assert record["config"]["episodes"] == 350 and record["config"]["env"]["object_size"] == 0.1
    assert {"numpy", "torch", "imgep", "python"} <= set(record["provenance"]["versions"])
    assert "commit" in record["provenance"]["git"]
    assert record["episodes_per_second"] > 0
    assert record["coverage"]["grid"] == 30 and record["coverage"]["episodes"][-1] == 350
    assert len(record["coverage"]["ratio"]) == len(record["coverage"]["episodes"])


def test_history_round_trip_and_equal_lengths(finished_run):
    out, record = finished_run
    loaded, arrays = load_run(out)
    assert {len(a) for name, a in arrays.items() if name != "phase_names"} == {350}
    assert list(arrays["phase_names"]) == ["bootstrap", "explore", "exploit"]
    assert arrays["params"].shape == (350, 56) and arrays["goal"].shape == (350, 4)


def test_truncated_history_is_refused_with_its_name(finished_run):
    out, _ = finished_run
    path = out / "history.npz"
    path.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(RunFormatError, match="history.npz: unreadable or truncated"):
        load_history(path)


def test_tampered_history_fails_the_checksum(finished_run):
    out, _ = finished_run
    arrays = dict(np.load(out / "history.npz"))
    arrays["ball"][0] += 0.1
    save_history(out / "history.npz", {k: v for k, v in arrays.items() if k != "phase_names"})
    with pytest.raises(RunFormatError, match="checksum"):
        load_run(out)


def test_incomplete_record_is_not_a_finished_run(finished_run):
    out, record = finished_run
    (out / "run.json").write_text(json.dumps({**record, "status": "running"}))
    with pytest.raises(RunFormatError, match="not complete"):
        load_run(out)
    (out / "run.json").write_text("{not json")
    with pytest.raises(RunFormatError, match="not a valid run record"):
        load_run(out)


def test_inconsistent_arrays_are_refused(tmp_path):
    path = tmp_path / "history.npz"
    good = {
        "params": np.zeros((3, 5)), "ball": np.zeros((3, 2)), "distractor": np.zeros((3, 2)),
        "hand": np.zeros((3, 2)), "grasp_step": np.zeros(3, np.int16), "encoding": np.zeros((3, 4)),
        "goal": np.zeros((3, 4)), "phase": np.zeros(3, np.uint8), "module": np.zeros(3, np.int16),
    }  # fmt: skip
    save_history(path, good)
    assert len(load_history(path)["ball"]) == 3
    save_history(path, {**good, "ball": np.zeros((2, 2))})
    with pytest.raises(RunFormatError, match="'ball' has shape"):
        load_history(path)
    save_history(path, {k: v for k, v in good.items() if k != "goal"})
    with pytest.raises(RunFormatError, match="missing arrays goal"):
        load_history(path)


def test_output_folder_rules(tmp_path, finished_run):
    out, _ = finished_run
    with pytest.raises(OutputFolderError, match="not empty"):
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
