"""The public names of ``imgep``: each documented and loaded on use, and a whole run driven through them alone."""

import subprocess
import sys

import numpy as np

import imgep


def test_every_public_name_resolves_and_is_documented():
    for name in imgep.__all__:
        value = getattr(imgep, name)
        assert value is not None
        if callable(value):
            assert (value.__doc__ or "").strip(), f"imgep.{name} has no docstring"
    assert set(imgep.__all__) <= set(dir(imgep))


def test_importing_imgep_loads_no_simulator_and_no_torch():
    code = "import sys, imgep; print(sorted(m for m in ('pymunk', 'torch', 'cv2') if m in sys.modules))"
    shown = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert shown.strip() == "[]"


def test_a_whole_run_through_the_public_api(tmp_path):
    assert {"arm2balls", "ergojr-sim"} <= set(imgep.environments())
    config = imgep.ExploreConfig(episodes=400, bootstrap=100)
    record = imgep.run_exploration(algo="mge-efr", env="arm2balls", env_config={"controller": "rbf"},
                                   explore_config=config, seed=2, out=tmp_path / "run")  # fmt: skip
    loaded, arrays = imgep.load_run(tmp_path / "run")
    assert loaded["history_sha256"] == record["history_sha256"] and arrays["ball"].shape == (400, 2)
    env = imgep.make_env("arm2balls", {"controller": "rbf"})
    space = imgep.build_goal_space("mge-efr", env)
    history = imgep.Explorer(env, space, config, 2).run()
    np.testing.assert_array_equal(history.arrays()["ball"], arrays["ball"])  # the same run, by hand


def test_a_robot_log_captured_and_read_back_through_the_public_api(tmp_path):
    env = imgep.make_env("ergojr-sim")
    explore = imgep.get_algorithm("rge-efr").explore_config(12, bootstrap=4, schedule="episode", contextual=True,
                                                           chunk=1)  # fmt: skip
    result = imgep.capture(env, algo="rge-efr", explore=explore, seed=1, out=tmp_path / "log")
    log = imgep.read_robot_log(tmp_path / "log")
    assert result["complete"] and len(log.records) == 12 and log.manifest["robot"] == "simulated-ergojr"
    assert log.manifest["dmp"]["n_params"] == env.n_params and log.manifest["calibration"]
