"""The environment contract's check (imgep.contract), on every registered environment and on broken ones, and a
new environment added as a user adds one."""

import dataclasses

import numpy as np
import pytest
from envs.reacher import Reacher  # tests/envs/reacher.py

from imgep import envs
from imgep.cli import main
from imgep.contract import ContractError, Outcome, check_env
from imgep.envs import Arm2Balls, make_env
from imgep.errors import ImgepError


@pytest.mark.parametrize("name", envs.names())
def test_every_registered_environment_passes_the_contract_check(name):
    check_env(make_env(name))


@pytest.mark.parametrize("settings", [{"controller": "rbf"}, {"random_start": True}, {"n_steps": 20}])
def test_arm2balls_variants_pass_the_contract_check(settings):
    check_env(Arm2Balls(**settings))


def test_the_toy_reacher_passes_the_contract_check():
    check_env(Reacher())


class BatchDependent(Reacher):
    """Broken on purpose: its noise is drawn per call, not per episode."""

    def rollout(self, params):
        out = super().rollout(params)
        return Outcome({"hand": out.hand + 0.01 * self._rng.standard_normal()})


class NoResume(Reacher):
    """Broken on purpose: seed(after=...) does not skip the episodes already run."""

    def seed(self, seed, *, after=None):
        return super().seed(seed)


class WrongShape(Reacher):
    def rollout(self, params):
        return Outcome({"hand": super().rollout(params).hand[:, :1]})


@pytest.mark.parametrize(
    ("env", "message"),
    [
        (BatchDependent(), "hand differs between one seed's runs batched differently"),
        (NoResume(), "after seed\\(after=first 12 episodes\\) differs from the uninterrupted run"),
        (WrongShape(), "hand has shape \\(24, 1\\)"),
    ],
)
def test_the_check_catches_broken_environments(env, message):
    with pytest.raises(ContractError, match=message):
        check_env(env)


def test_an_unknown_environment_is_named_with_the_known_ones():
    with pytest.raises(ImgepError, match="unknown environment 'reacher'; known: arm2balls"):
        make_env("reacher")


@pytest.mark.parametrize("algo", ["rpe", "rge-efr"])
def test_a_new_environment_is_one_file_and_one_registry_line(monkeypatch, tmp_path, capsys, algo):
    monkeypatch.setitem(envs.REGISTRY, "reacher", "envs.reacher:Reacher")  # the registry line
    out = tmp_path / algo
    args = ["explore", "--env", "reacher", "--algo", algo, "--episodes", "600", "--joint-noise", "0.01"]
    assert main([*args, "--seed", "3", "--out", str(out)]) == 0, capsys.readouterr().err
    assert f"{algo} (reacher, seed 3): 600 episodes" in capsys.readouterr().out
    assert main(["coverage", str(out), "--every", "300"]) == 0
    shown = capsys.readouterr().out
    assert "(hand)" in shown and shown.splitlines()[-1].startswith("600\t")
    history = np.load(out / "history.npz")
    assert sorted(history.files) == ["encoding", "goal", "hand", "module", "params", "phase", "phase_names"]
    assert history["encoding"].shape == ((600, 0) if algo == "rpe" else (600, 2))


def test_constants_of_another_environment_and_learned_goal_spaces_are_refused(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(envs.REGISTRY, "reacher", Reacher)
    args = ["explore", "--env", "reacher", "--out", str(tmp_path / "x")]
    assert main([*args, "--algo", "rpe", "--object-size", "0.2"]) == 2
    assert "--object-size: not a constant of environment reacher" in capsys.readouterr().err
    assert main([*args, "--algo", "rge-online"]) == 2
    assert "environment reacher has no observations to learn a goal space from" in capsys.readouterr().err
    assert main([*args, "--algo", "rpe", "--joint-noise", "-1"]) == 2
    assert "--joint-noise -1.0: must be >= 0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["dataset", "--env", "reacher", "--n", "10", "--out", str(tmp_path / "d.npz")]) == 2
    assert "--env 'reacher': this environment makes no observation dataset" in capsys.readouterr().err
    assert not (tmp_path / "d.npz").exists()
    assert dataclasses.asdict(Reacher().config) == {"link_lengths": (0.6, 0.4), "joint_noise": 0.02}


class BadBounds(Reacher):
    evaluated_bounds = (1.0, -1.0)


class RaisesOnSecondClose(Reacher):
    def close(self):
        if getattr(self, "closed", False):
            raise RuntimeError("closed twice")
        self.closed = True


@pytest.mark.parametrize(
    ("env", "message"),
    [
        (BadBounds(), "evaluated_bounds must be finite \\(low, high\\) with low < high"),
        (RaisesOnSecondClose(), "closed twice"),
    ],
)
def test_the_check_holds_environments_to_their_bounds_and_an_idempotent_close(env, message):
    with pytest.raises((ContractError, RuntimeError), match=message):
        check_env(env)


def test_the_registry_loads_an_environment_only_when_asked_and_names_a_bad_entry(monkeypatch):
    monkeypatch.setitem(envs.REGISTRY, "broken", "imgep.envs.nowhere:Nothing")
    with pytest.raises(ImgepError, match="environment 'broken': cannot load 'imgep.envs.nowhere:Nothing'"):
        envs.environment_class("broken")
    monkeypatch.setitem(envs.REGISTRY, "not-an-env", "imgep.errors:ImgepError")
    with pytest.raises(ImgepError, match="'imgep.errors:ImgepError' is not an Environment subclass"):
        envs.environment_class("not-an-env")
    envs.register("reacher", "envs.reacher:Reacher")
    try:
        assert envs.environment_class("reacher") is Reacher and "reacher" in envs.names()
    finally:
        envs.REGISTRY.pop("reacher")
