"""Every simulated history, byte for byte: the sha256 of ``history.npz`` of every algorithm x controller x seeds 0-2
at 2,000 episodes, against the table recorded before the explorer redesign (``golden_histories.json``).

The runs go through the public front door (``imgep dataset``, ``imgep train-vae``, ``imgep campaign``), so the table
pins what a user gets, whatever the modules behind it look like. The learned algorithms use small models trained here
(512 renders, 2 epochs, one thread): their entries change only when the training recipe changes, and such a change
updates them deliberately. Regenerate with ``python tests/test_golden_histories.py --update``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from imgep.cli import main

TABLE = Path(__file__).with_name("golden_histories.json")
ENGINEERED = ("rpe", "rge-efr", "mge-efr")
LEARNED = ("rge-vae", "rge-online", "rge-betavae", "mge-betavae")
SPEC = """
name = "golden"
env = "arm2balls"
episodes = 2000
seeds = 3
controllers = ["dmp", "rbf"]
algorithms = ["rpe", "rge-efr", "mge-efr", "rge-vae", "rge-online", "rge-betavae", "mge-betavae"]
threads = 1

[models]
vae = "vae.npz"
betavae = "betavae.npz"

[algorithm.rge-online]
bootstrap = 400
online_epochs = 2
"""


def compute_table(root: Path) -> dict[str, str]:
    """{"controller/algo/seedNN": sha256 of history.npz} of the golden campaign, built under ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    data = root / "uniform.npz"
    assert main(["dataset", "--n", "512", "--seed", "0", "--out", str(data)]) == 0
    for preset in ("vae", "betavae"):
        args = ["train-vae", "--data", str(data), "--preset", preset, "--epochs", "2", "--threads", "1"]
        assert main([*args, "--seed", "0", "--out", str(root / f"{preset}.npz"), "--no-progress"]) == 0
    spec = root / "golden.toml"
    spec.write_text(SPEC)
    assert main(["campaign", str(spec), "--root", str(root)]) == 0
    manifest = json.loads((root / "campaign.json").read_text())
    return {f"{r['controller']}/{r['algo']}/seed{r['seed']:02d}": r["history_sha256"] for r in manifest["runs"]}


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> dict[str, str]:
    return compute_table(tmp_path_factory.mktemp("golden"))


@pytest.mark.parametrize("family", ["engineered", "learned"])
def test_every_simulated_history_is_bit_identical_to_the_golden_table(table, family):
    golden = json.loads(TABLE.read_text())["histories"]
    algos = ENGINEERED if family == "engineered" else LEARNED
    keys = sorted(k for k in golden if k.split("/")[1] in algos)
    assert len(keys) == 2 * len(algos) * 3
    changed = [k for k in keys if table.get(k) != golden[k]]
    assert not changed, f"{len(changed)} of {len(keys)} histories changed: {', '.join(changed[:6])}"


if __name__ == "__main__":
    if sys.argv[1:] != ["--update"]:
        sys.exit("usage: python tests/test_golden_histories.py --update")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        histories = compute_table(Path(tmp))
    note = "sha256 of history.npz per controller/algo/seed at 2,000 episodes; see tests/test_golden_histories.py"
    TABLE.write_text(json.dumps({"note": note, "histories": histories}, indent=2, sort_keys=True) + "\n")
    print(f"{len(histories)} histories -> {TABLE}")
