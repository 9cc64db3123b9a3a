"""The engineered numerics give the same bits on every CPU (the portability issue's proof, without touching
OPENBLAS_CORETYPE or OPENBLAS_L2_SIZE).

Two kinds of evidence: the vectorised code equals plain-Python scalar references of the same arithmetic exactly
(``scalar_reference``: IEEE-754 defines those bits), and fingerprints of whole computations (``numerics_probe``)
are the same in a process that runs with this machine's CPU features and in one where numpy's SIMD dispatch,
OpenCV's, torch's and the C library's FMA variants are switched off, and equal the recorded table.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scalar_reference as ref

from imgep import portable
from imgep.envs import Arm2Balls
from imgep.numerics import numpy_simd

HERE = Path(__file__).parent
PROBE = HERE / "numerics_probe.py"
GOLDEN = HERE / "golden_numerics.json"


def bits(values) -> np.ndarray:
    """The IEEE-754 bit patterns of float64 values (so that -0.0 and 0.0 differ)."""
    return np.asarray(values, dtype=np.float64).view(np.int64)


def test_array_functions_equal_their_scalar_twins_bit_for_bit():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-40.0, 40.0, 3000), np.arange(-12, 13) * (np.pi / 4), [0.0, -0.0, 1e-300, -0.3]])
    y = np.concatenate([rng.uniform(-40.0, 40.0, len(x) - 8), [0.0, -0.0, 0.0, -0.0, 1.0, -1.0, 0.0, -3.0]])
    xs = np.concatenate([x[:-8], [0.0, 0.0, -0.0, -0.0, 0.0, 0.0, -1.0, 2.0]])
    scale = rng.uniform(0.1, 2.0, len(x))
    out = np.empty((2, len(x)))
    portable.sincos_into(x, out, scale)
    expected = np.array([portable.sincos_scalar(a, s) for a, s in zip(x.tolist(), scale.tolist(), strict=True)]).T
    np.testing.assert_array_equal(bits(out), bits(expected))
    pairs = zip(y.tolist(), xs.tolist(), strict=True)
    np.testing.assert_array_equal(bits(portable.atan2(y, xs)), bits([portable.atan2_scalar(b, a) for b, a in pairs]))
    e = x / 2.0
    np.testing.assert_array_equal(bits(portable.exp(e)), bits([portable.exp_scalar(v) for v in e.tolist()]))
    for few in (x[-4:], x[:3]):  # the array functions hand a handful of values to the scalar twins
        many = np.array(portable.sincos(np.tile(few, 10)))[:, : len(few)]
        np.testing.assert_array_equal(bits(portable.sincos(few)), bits(many))
    np.testing.assert_array_equal(bits(portable.atan2(y[-8:], xs[-8:])), bits(portable.atan2(y, xs)[-8:]))


def test_portable_functions_are_accurate_to_a_few_ulps():
    x = np.random.default_rng(1).uniform(-25.0, 25.0, 200_000)
    sin, cos = portable.sincos(x)
    assert np.abs(sin - np.sin(x)).max() <= 4.5e-16 and np.abs(cos - np.cos(x)).max() <= 4.5e-16
    y = np.random.default_rng(2).uniform(-25.0, 25.0, len(x))
    assert np.abs(portable.atan2(y, x) - np.arctan2(y, x)).max() <= 9e-16
    e = x[:1000] * 20.0
    np.testing.assert_allclose(portable.exp(e), np.exp(e), rtol=5e-16)
    for special in ((0.0, -1.0), (-0.0, -1.0), (0.0, -0.0), (-0.0, 0.0)):
        assert portable.atan2(*map(np.array, special)) == math.atan2(*special)


def test_sincos_refuses_arguments_beyond_its_exact_reduction():
    with pytest.raises(ValueError, match="sincos"):
        portable.sincos(np.array([1e7]))
    with pytest.raises(ValueError, match="sincos"):
        portable.sincos(np.array([np.nan]))


@pytest.mark.parametrize("controller", ["dmp", "rbf"])
def test_arm2balls_episodes_equal_the_scalar_reference_bit_for_bit(controller):
    env = Arm2Balls(controller=controller).seed(0)
    params = np.random.default_rng(3).uniform(-1.0, 1.0, (4, env.n_params))
    params[0] *= 0.2  # a gentle movement, and three wild ones that clip
    outcome = env.rollout(params)
    basis = env.controller._basis.tolist()
    joints, k = len(env.link_lengths), env.controller._basis.shape[1]
    for i, p in enumerate(params):
        if controller == "dmp":
            coeffs = [[*p[j * (k - 1) : (j + 1) * (k - 1)], p[joints * (k - 1) + j]] for j in range(joints)]
        else:
            coeffs = p.reshape(joints, k).tolist()
        size = env.config.object_size
        ball, hand, grasp = ref.arm2balls_episode(basis, coeffs, env.link_lengths.tolist(), env.config.ball_start, size)
        np.testing.assert_array_equal(bits([*outcome.hand[i], *outcome.ball[i]]), bits([*hand, *ball]))
        assert outcome.grasp_step[i] == grasp


def test_the_dmp_basis_equals_its_scalar_reference():
    """The controller's constant table, from the portable exp and plain arithmetic (no pow, no BLAS)."""
    from imgep.primitives import DMP, canonical_phase, dmp_centres_widths

    dmp = DMP()
    n, t_steps = dmp.n_basis, dmp.n_steps
    dt = 1.0 / t_steps
    x = [1.0]
    for _ in range(t_steps - 1):
        x.append(x[-1] * (1.0 - dmp.alpha_x / t_steps))
    np.testing.assert_array_equal(canonical_phase(t_steps, dmp.alpha_x), x)
    linspace = np.linspace(0.8, 0.0, n).tolist()
    centres = [portable.exp_scalar(-v) for v in linspace]
    widths = [8.0 * n * n / (c * math.sqrt(c)) for c in centres]
    np.testing.assert_array_equal(dmp_centres_widths(n), [centres, widths])  # (these are never zero)
    rate = dmp.alpha_y * dmp.beta_y * (dt * dt)
    ya, yb, a_rows, b_col = [0.0] * n, 0.0, [], []
    for xt in x:
        psi = [portable.exp_scalar(-w * ((xt - c) * (xt - c))) for c, w in zip(centres, widths, strict=True)]
        total = psi[0]
        for v in psi[1:]:
            total += v
        ya = [y + (dt * dt) * (xt * v / total) - rate * y for y, v in zip(ya, psi, strict=True)]
        yb = yb + rate * (1.0 - yb)
        a_rows.append([y * dmp.weight_scale for y in ya])
        b_col.append(yb)
    np.testing.assert_array_equal(dmp._basis, np.column_stack([a_rows, b_col]))


def _probe(extra_env: dict[str, str]) -> dict:
    env = {
        **os.environ,
        **extra_env,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")])),
    }
    done = subprocess.run([sys.executable, str(PROBE)], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def older_cpu_environment() -> dict[str, str]:
    """Switch off every optional CPU feature numpy, OpenCV, torch and glibc's libm would dispatch on here."""
    found = numpy_simd()["found"]
    env = {"ATEN_CPU_CAPABILITY": "default", "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX,-AVX512F",
           "OPENCV_CPU_DISABLE": "AVX512_SKX,AVX512_COMMON,AVX2,FMA3,AVX,FP16,POPCNT,SSE4_2"}  # fmt: skip
    if found:
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(found)
    return env


@pytest.fixture(scope="module")
def fingerprints() -> dict[str, dict]:
    return {"native": _probe({}), "older CPU": _probe(older_cpu_environment())}


def test_engineered_numerics_do_not_depend_on_the_cpu_features_dispatched(fingerprints):
    native, older = fingerprints["native"], fingerprints["older CPU"]
    assert sorted(native) == sorted(older)
    changed = [name for name in native if native[name] != older[name]]
    assert not changed, f"with the CPU features off these changed: {changed}"


def test_engineered_numerics_equal_the_recorded_table(fingerprints):
    recorded = json.loads(GOLDEN.read_text())["fingerprints"]
    changed = [name for name in recorded if fingerprints["native"].get(name) != recorded[name]]
    assert not changed, f"{changed} differ from {GOLDEN.name}: the science changed (or regenerate it deliberately)"


if __name__ == "__main__":
    if sys.argv[1:] != ["--update"]:
        sys.exit("usage: python tests/test_portable_numerics.py --update")
    note = "sha256 fingerprints of tests/numerics_probe.py; identical on every machine (see the README)"
    GOLDEN.write_text(json.dumps({"note": note, "fingerprints": _probe({})}, indent=2, sort_keys=True) + "\n")
    print(f"-> {GOLDEN}")
