"""Final coverage table of a folder of runs laid out as CONTROLLER/ALGO/seedS (Markdown on stdout)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from imgep.history import load_run
from imgep.metrics import coverage


def main(root: Path) -> None:
    print("| controller | algorithm | seeds | final coverage (30x30), per seed | mean ± sd | episodes/s (mean) |")
    print("|---|---|---|---|---|---|")
    for controller in sorted(p.name for p in root.iterdir() if p.is_dir()):
        for algo_dir in sorted((root / controller).iterdir()):
            finals, rates, seeds = [], [], []
            for run in sorted(algo_dir.iterdir(), key=lambda p: int(p.name.removeprefix("seed"))):
                record, arrays = load_run(run)
                finals.append(coverage(arrays["ball"]))
                rates.append(record["episodes_per_second"])
                seeds.append(record["seed"])
            per_seed = ", ".join(f"{c:.3f}" for c in finals)
            print(
                f"| {controller} | {algo_dir.name} | {','.join(map(str, seeds))} | {per_seed} | "
                f"{np.mean(finals):.3f} ± {np.std(finals, ddof=1):.3f} | {np.mean(rates):,.0f} |"
            )


if __name__ == "__main__":
    main(Path(sys.argv[1]))
