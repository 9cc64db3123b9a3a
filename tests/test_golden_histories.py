"""Every simulated history: the sha256 of ``history.npz`` of every algorithm x controller x seeds 0-2 at 2,000
episodes, against the recorded table (``golden_histories.json``).

The runs go through the public front door (``imgep dataset``, ``imgep train-vae``, ``imgep campaign``), so the table
pins what a user gets, whatever the modules behind it look like. The engineered entries are the same bytes on every
machine (``tests/test_portable_numerics.py`` proves the numerics CPU-independent) and are compared byte for byte
everywhere. The learned algorithms use small models trained here (512 renders, 2 epochs, one thread), whose floats
depend on torch's kernels: their entries are compared byte for byte where the learned numerics of the models and
runs (``imgep.numerics.learned_key``: torch's version, kernels and threads, not numpy's SIMD level nor its BLAS) are
the recorded ones, and elsewhere by what they mean (each model's reconstruction and KL, each run's final coverage,
within the tolerances below); the test says which comparison ran. Either family changes
only when the science changes, and such a change updates the table deliberately:
``python tests/test_golden_histories.py --update``.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import pytest

from imgep.cli import main
from imgep.formats.model import load_vae
from imgep.numerics import learned_key

TABLE = Path(__file__).with_name("golden_histories.json")
ENGINEERED = ("rpe", "rge-efr", "mge-efr", "rge-efr-rare")
LEARNED = ("rge-vae", "rge-online", "rge-betavae", "mge-betavae", "rge-vae-rare", "rge-continual")
# by-meaning tolerances, for another numerics platform. Measured on the recording machine between its avx2 pin and
# the portable default pin (IMGEP_PIN_NUMERICS=default: every learned byte differs): the largest change in a run's
# final coverage was 0.021, in a model's final KL 0.2 % and in its reconstruction 0.02 %
COVERAGE_TOLERANCE = 0.06  # absolute, per run (2,000 episodes)
MODEL_TOLERANCE = 0.02  # relative, on a model's final reconstruction loss and KL (nats per image)
SPEC = """
name = "golden"
env = "arm2balls"
episodes = 2000
seeds = 3
algorithms = ["rpe", "rge-efr", "mge-efr", "rge-vae", "rge-online", "rge-betavae", "mge-betavae", "rge-efr-rare",
              "rge-vae-rare", "rge-continual"]
threads = 1

[sweep]
controller = ["dmp", "rbf"]

[models]
vae = "vae.npz"
betavae = "betavae.npz"

[algorithm.rge-online]
bootstrap = 400
online_epochs = 2

[algorithm.rge-continual]
bootstrap = 400
online_epochs = 2
retrain_every = 500
retrain_epochs = 1
retrain_images = 400
"""


def compute_table(root: Path) -> dict:
    """The golden campaign built under ``root``: {"histories": {"controller/algo/seedNN": sha256 of history.npz},
    "coverage": {key: final coverage}, "models": {preset: reconstruction, KL}, "numerics": the sorted keys of the
    numerics platforms the models were trained and the learned runs were computed on, "learned_numerics": their
    learned keys}."""
    root.mkdir(parents=True, exist_ok=True)
    data = root / "uniform.npz"
    assert main(["dataset", "--n", "512", "--seed", "0", "--out", str(data)]) == 0
    models, keys, learned = {}, set(), set()
    for preset in ("vae", "betavae"):
        args = ["train-vae", "--data", str(data), "--preset", preset, "--epochs", "2", "--threads", "1"]
        assert main([*args, "--seed", "0", "--out", str(root / f"{preset}.npz"), "--no-progress"]) == 0
        training = load_vae(root / f"{preset}.npz").training
        last = training["history"][-1]
        models[preset] = {"reconstruction": last["reconstruction"], "kl": last["kl"]}
        keys.add(training["numerics"]["key"])
        learned.add(learned_key(training["numerics"]))
    spec = root / "golden.toml"
    spec.write_text(SPEC)
    assert main(["campaign", str(spec), "--root", str(root)]) == 0
    runs = json.loads((root / "campaign.json").read_text())["runs"]
    name = {id(r): f"{r['variant']}/{r['algo']}/seed{r['seed']:02d}" for r in runs}
    keys |= {r["numerics_key"] for r in runs if r["algo"] in LEARNED}
    for r in runs:
        if r["algo"] in LEARNED:
            record = json.loads((root / r["path"] / "run.json").read_text())
            learned.add(learned_key(record["provenance"]["numerics"]))
    return {
        "histories": {name[id(r)]: r["history_sha256"] for r in runs},
        "coverage": {name[id(r)]: r["final_coverage"] for r in runs},
        "models": models,
        "numerics": sorted(keys),
        "learned_numerics": sorted(learned),
    }


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> dict:
    return compute_table(tmp_path_factory.mktemp("golden"))


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(TABLE.read_text())


def keys_of(golden: dict, algos: tuple[str, ...]) -> list[str]:
    keys = sorted(k for k in golden["histories"] if k.split("/")[1] in algos)
    assert len(keys) == 2 * len(algos) * 3
    return keys


def test_engineered_histories_are_bit_identical_on_every_machine(table, golden):
    keys = keys_of(golden, ENGINEERED)
    changed = [k for k in keys if table["histories"].get(k) != golden["histories"][k]]
    assert not changed, f"{len(changed)} of {len(keys)} histories changed: {', '.join(changed[:6])}"


def compare_learned(table: dict, golden: dict) -> tuple[str, list[str]]:
    """("bytes" or "meaning", what differs): byte for byte where the learned numerics are the recorded ones, else
    each model's reconstruction and KL and each run's final coverage within the tolerances."""
    keys = keys_of(golden, LEARNED)
    if table["learned_numerics"] == golden["learned_numerics"]:
        return "bytes", [k for k in keys if table["histories"].get(k) != golden["histories"][k]]
    failures = [f"{preset} {name}: {table['models'][preset][name]} vs {value}"
                for preset, recorded in golden["models"].items() for name, value in recorded.items()
                if table["models"][preset][name] != pytest.approx(value, rel=MODEL_TOLERANCE)]  # fmt: skip
    failures += [f"{k}: coverage {table['coverage'][k]:.4f} vs {golden['coverage'][k]:.4f}" for k in keys
                 if abs(table["coverage"][k] - golden["coverage"][k]) > COVERAGE_TOLERANCE]  # fmt: skip
    return "meaning", failures


def test_learned_histories_are_bit_identical_on_their_platform_and_equivalent_elsewhere(table, golden):
    mode, changed = compare_learned(table, golden)
    here, recorded = table["learned_numerics"], golden["learned_numerics"]
    how = "byte for byte" if mode == "bytes" else f"by meaning ({here} is not {recorded})"
    warnings.warn(f"learned golden entries compared {how}", stacklevel=1)
    assert not changed, f"{len(changed)} learned entries changed ({mode}): {'; '.join(changed[:6])}"


def test_the_learned_comparison_falls_back_to_meaning_and_can_fail(golden):
    """Without rebuilding anything: a table on another platform passes within the tolerances and fails beyond."""
    other = json.loads(json.dumps(golden))
    other["learned_numerics"] = ["another-platform"]
    other["histories"] = {k: "0" * 64 for k in other["histories"]}
    assert compare_learned(other, golden) == ("meaning", [])
    learned = keys_of(golden, LEARNED)[0]
    other["coverage"][learned] += 2 * COVERAGE_TOLERANCE
    mode, failures = compare_learned(other, golden)
    assert mode == "meaning" and len(failures) == 1 and failures[0].startswith(f"{learned}: coverage")
    other["learned_numerics"] = golden["learned_numerics"]
    mode, failures = compare_learned(other, golden)
    assert mode == "bytes" and len(failures) == len(keys_of(golden, LEARNED))


if __name__ == "__main__":
    if sys.argv[1:] != ["--update"]:
        sys.exit("usage: python tests/test_golden_histories.py --update")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        table = compute_table(Path(tmp))
    note = "sha256 of history.npz per controller/algo/seed at 2,000 episodes; see tests/test_golden_histories.py"
    TABLE.write_text(json.dumps({"note": note, **table}, indent=2, sort_keys=True) + "\n")
    print(f"{len(table['histories'])} histories, numerics {table['numerics']} -> {TABLE}")
