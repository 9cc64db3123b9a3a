"""The numerics platform: what it records, when its key changes, and pinning torch's kernels before torch loads."""

import copy
import json
import os
import platform
import subprocess
import sys

import pytest

from imgep import numerics
from imgep.numerics import (
    DEFAULT_PIN,
    ENV_VARS,
    LEVEL_FEATURES,
    PIN_ENV,
    PINS,
    NumericsError,
    learned_key,
    numerics_platform,
    numpy_features,
    pin_from_environment,
    pin_torch_numerics,
    platform_key,
    platforms_of,
)

x86_only = pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="x86 pinning levels")
REQUIRED_ENV = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "NPY_DISABLE_CPU_FEATURES", "ATEN_CPU_CAPABILITY",
                "ONEDNN_MAX_CPU_ISA", "GLIBC_TUNABLES", "OMP_NUM_THREADS")  # fmt: skip


PINNED_VARS = {name for pin in PINS.values() for name in pin} | {PIN_ENV}


def python(code: str, **env: str) -> str:
    """Run ``code`` in a fresh interpreter with no pinning variables but ``env``'s; its stdout."""
    clean = {k: v for k, v in os.environ.items() if k not in PINNED_VARS}
    done = subprocess.run([sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True,
                          timeout=120, check=True)  # fmt: skip
    return done.stdout


@pytest.fixture
def record() -> dict:
    return numerics_platform(torch=True)


def test_the_record_names_simd_blas_libc_env_and_torch_and_is_json(record, monkeypatch):
    assert json.loads(json.dumps(record, allow_nan=False)) == record
    assert record["machine"] and record["key"].startswith(record["machine"])
    simd = record["numpy"]
    assert simd["version"] and isinstance(simd["baseline"], list)
    assert set(simd["found"]).isdisjoint(simd["not_found"]) and simd["found"] + simd["not_found"]
    blas = [p for p in record["threadpools"] if p["user_api"] == "blas" and p["numpy"]]
    assert blas and {"internal_api", "version", "architecture", "num_threads"} <= set(blas[0])
    assert set(REQUIRED_ENV) <= set(record["env"]) == set(ENV_VARS)
    torch = record["torch"]
    assert torch["cpu_capability"] and torch["intra_op_threads"] >= 1 and torch["inter_op_threads"] >= 1
    assert isinstance(torch["mkldnn_available"], bool)
    monkeypatch.delenv("OPENBLAS_CORETYPE", raising=False)
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.cpu.hwcaps=-AVX2")
    again = numerics_platform(torch=False)
    assert again["env"]["OPENBLAS_CORETYPE"] is None and again["env"]["GLIBC_TUNABLES"] == "glibc.cpu.hwcaps=-AVX2"
    assert again["torch"] is None and "notorch" in again["key"]


@pytest.mark.parametrize(
    "edit",
    [
        lambda r: r["numpy"]["found"].append("X86_V4"),
        lambda r: r.update(machine="aarch64"),
        lambda r: r.update(libc="glibc-2.31"),
        lambda r: next(p for p in r["threadpools"] if p["numpy"]).update(architecture="SkylakeX"),
        lambda r: r["env"].update(OPENBLAS_L2_SIZE="262144"),
        lambda r: r["env"].update(MKL_CBWR="COMPATIBLE"),
        lambda r: r["env"].update(ONEDNN_MAX_CPU_ISA="SSE41"),
        lambda r: r["torch"].update(cpu_capability="DEFAULT"),
        lambda r: r["torch"].update(intra_op_threads=r["torch"]["intra_op_threads"] + 1),
        lambda r: r.update(torch=None),
    ],
)
def test_the_key_changes_with_every_field_that_changes_floats(record, edit):
    other = copy.deepcopy(record)
    edit(other)
    assert platform_key(other) != record["key"]


@pytest.mark.parametrize(
    "edit",
    [
        lambda r: next(p for p in r["threadpools"] if p["numpy"]).update(num_threads=64),
        lambda r: r["torch"].update(inter_op_threads=64, onednn_isa="Intel AVX2", pinned={"MKL_CBWR": "AVX2"}),
        lambda r: r["threadpools"].append({**r["threadpools"][0], "version": "0.3.30", "numpy": False}),  # scipy's
        lambda r: r["env"].update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"),
    ],
)
def test_the_key_ignores_what_does_not_change_the_package_floats(record, edit):
    other = copy.deepcopy(record)
    edit(other)
    assert platform_key(other) == record["key"]


@pytest.mark.parametrize(
    "edit",
    [
        lambda r: r.update(machine="aarch64"),
        lambda r: r.update(libc="glibc-2.31"),
        lambda r: r["numpy"].update(version="2.0.0"),
        lambda r: r["env"].update(MKL_CBWR="COMPATIBLE"),
        lambda r: r["env"].update(GLIBC_TUNABLES="glibc.cpu.hwcaps=-AVX2"),
        lambda r: r["torch"].update(cpu_capability="DEFAULT"),
        lambda r: r["torch"].update(intra_op_threads=r["torch"]["intra_op_threads"] + 1),
        lambda r: r["torch"].update(version="2.14.1"),
        lambda r: r.update(torch=None),
    ],
)
def test_the_learned_key_changes_with_torch_kernels_threads_and_libc(record, edit):
    other = copy.deepcopy(record)
    edit(other)
    assert learned_key(other) != learned_key(record)


def test_the_learned_key_ignores_numpy_simd_and_blas_which_the_full_key_does_not(record):
    """Edits like those between the golden AVX2 machine's record and an AVX-512 one's (numpy's levels, OpenBLAS's
    settings), whose learned bytes agree."""
    other = copy.deepcopy(record)
    other["numpy"]["found"] = other["numpy"]["found"][:1] if other["numpy"]["found"] else ["X86_V3"]
    other["numpy"]["found"].append("AVX512_ICL")
    next(p for p in other["threadpools"] if p["numpy"]).update(architecture="SkylakeX", version="0.3.30")
    other["env"].update(OPENBLAS_L2_SIZE="512", OPENBLAS_CORETYPE="SkylakeX", NPY_DISABLE_CPU_FEATURES="AVX512F")
    assert platform_key(other) != record["key"]
    assert learned_key(other) == learned_key(record)
    assert learned_key(record).startswith(f"{record['machine']}-{record['torch']['cpu_capability'].lower()}-t")


def test_disabled_cpu_features_and_torch_import_in_a_fresh_process(record):
    code = ("import json, sys; from imgep.numerics import numerics_platform; from imgep import provenance; "
            "r = numerics_platform(); "
            "print(json.dumps([r['numpy']['found'], r['key'], 'torch' in sys.modules]))")  # fmt: skip
    found, key, imported = json.loads(python(code))
    assert not imported  # neither the record nor importing provenance loads torch
    assert key == numerics_platform(torch=False)["key"]
    if found:
        disabled, key_disabled, _ = json.loads(python(code, NPY_DISABLE_CPU_FEATURES=found[-1]))
        assert found[-1] not in disabled and key_disabled != key


def test_platforms_of_a_campaign():
    a, b = numerics_platform(torch=False), numerics_platform(torch=True)
    one = platforms_of([("r0", a), ("r1", a)])
    assert one == {"uniform": True, "platforms": {a["key"]: {"platform": a, "runs": ["r0", "r1"]}}}
    mixed = platforms_of([("r0", a), ("r1", b), ("r2", None)])
    assert mixed["uniform"] is False and list(mixed["platforms"]) == [a["key"], b["key"], "unrecorded"]
    assert mixed["platforms"][b["key"]]["runs"] == ["r1"] and mixed["platforms"]["unrecorded"]["platform"] is None
    assert platforms_of([("r0", a), ("r1", None)])["uniform"] is None


def test_onednn_probe_prints_nothing(capfd):
    import torch

    isa = numerics._probe_onednn()
    out, _ = capfd.readouterr()
    assert "onednn_verbose" not in out
    assert (isa is not None) == (torch.backends.mkldnn.is_available() and torch.backends.mkldnn.enabled)


@pytest.fixture
def unpinned(monkeypatch):
    """No pinning variable set and nothing pinned; afterwards, the variables as they were (pins set some). Undone
    by monkeypatch itself, last in first out, so a test's own setenv of a pinned variable cannot outlive it."""
    for name in PINNED_VARS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(numerics, "_pinned", None)


@x86_only
def test_pinning_after_torch_is_imported_is_refused(unpinned, monkeypatch):
    import torch  # noqa: F401

    with pytest.raises(NumericsError, match="torch is already imported") as info:
        pin_torch_numerics("avx2")
    assert "\n" not in str(info.value) and "ATEN_CPU_CAPABILITY" not in os.environ
    monkeypatch.setenv(PIN_ENV, "avx2")
    with pytest.raises(NumericsError, match=f"^{PIN_ENV}=avx2: cannot pin"):
        pin_from_environment()
    for name, value in PINS["avx2"].items():  # already what torch started with (e.g. a spawned worker): no-op
        monkeypatch.setenv(name, value)
    assert pin_torch_numerics("avx2") == PINS["avx2"]


@x86_only
def test_conflicting_or_unknown_pins_are_refused(unpinned, monkeypatch):
    with pytest.raises(NumericsError, match="unknown numerics level 'sse'"):
        pin_torch_numerics("sse")
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "default")
    with pytest.raises(NumericsError, match="cannot pin ATEN_CPU_CAPABILITY=avx2: it is already set to 'default'"):
        pin_torch_numerics("avx2")
    monkeypatch.delenv("ATEN_CPU_CAPABILITY")
    assert pin_from_environment() == {}  # unset, with torch loaded: the default pin is not applied, and no error
    monkeypatch.setenv(PIN_ENV, "none")
    assert pin_from_environment() == {}
    monkeypatch.setattr(numerics.platform, "machine", lambda: "aarch64")
    with pytest.raises(NumericsError, match="are x86 ones; this machine is aarch64"):
        pin_torch_numerics("avx2")


@x86_only
def test_a_later_pin_replaces_an_earlier_one_but_not_a_setting_of_someone_else(unpinned, monkeypatch):
    monkeypatch.delitem(sys.modules, "torch")  # as if torch were not loaded yet
    assert pin_torch_numerics("avx2") == PINS["avx2"]  # e.g. the package's default pin, then the user's level
    assert pin_torch_numerics("default") == PINS["default"] == {n: os.environ[n] for n in PINS["default"]}
    os.environ["MKL_CBWR"] = "AUTO"
    with pytest.raises(NumericsError, match="cannot pin MKL_CBWR=AVX2: it is already set to 'AUTO'"):
        pin_torch_numerics("avx2")


@x86_only
def test_a_pin_set_before_torch_loads_is_what_torch_runs():
    code = ("import json; from imgep.numerics import pin_from_environment, numerics_platform; "
            "pin_from_environment(); import torch; "
            "print(json.dumps(numerics_platform(onednn_probe=True)))")  # fmt: skip
    pinned = json.loads(python(code, **{PIN_ENV: "default"}))
    assert pinned["torch"]["cpu_capability"] == "DEFAULT" and pinned["torch"]["pinned"] == PINS["default"]
    assert pinned["env"]["ONEDNN_MAX_CPU_ISA"] == "SSE41" and pinned["env"]["MKL_CBWR"] == "COMPATIBLE"
    if pinned["torch"]["onednn_isa"] is not None:
        assert "SSE4.1" in pinned["torch"]["onednn_isa"]


@x86_only
def test_the_train_vae_flag_refuses_a_pin_it_cannot_apply(unpinned, tmp_path, capsys):
    import torch  # noqa: F401 (loaded: too late to pin)

    from imgep.cli import main

    code = main(["train-vae", "--data", str(tmp_path / "d.npz"), "--out", str(tmp_path / "m.npz"),
                 "--pin-numerics", "avx2"])  # fmt: skip
    assert code == 2 and "--pin-numerics cannot pin torch's numerics" in capsys.readouterr().err


@x86_only
@pytest.mark.parametrize("setting", ["", "none"])
def test_the_package_pins_its_default_level_unless_told_not_to(setting):
    if not all(numpy_features().get(f) for f in LEVEL_FEATURES[DEFAULT_PIN]):
        pytest.skip(f"this CPU lacks the {DEFAULT_PIN} level: the package pins nothing here")
    code = ("import json; from imgep.numerics import pin_from_environment, numerics_platform; "
            "pin_from_environment(); print(json.dumps(numerics_platform(torch=True)))")  # fmt: skip
    record = json.loads(python(code, **({PIN_ENV: setting} if setting else {})))
    if setting:
        assert record["torch"]["pinned"] is None and record["env"]["MKL_CBWR"] is None
    else:
        assert record["torch"]["pinned"] == PINS[DEFAULT_PIN] and record["env"]["MKL_CBWR"] == "AVX2"
        assert record["torch"]["cpu_capability"] == DEFAULT_PIN.upper()
