"""The BLAS-kernel check (``make bench``): the engineered fingerprints under OpenBLAS's older core types.

The engineered numerics call no BLAS, so ``tests/numerics_probe.py`` must print one table whatever kernels
OpenBLAS runs. This runs it with OPENBLAS_CORETYPE set to Prescott (SSE3), Sandybridge (AVX) and Haswell (AVX2,
FMA), each with OPENBLAS_L2_SIZE beside it, and prints which kernel each run reported and whether its table
equals the recorded one. It does so only where the machine set neither variable itself: some machines set both
because older OpenBLAS kernels compute wrong results on their processors, and those are never changed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBE = ROOT / "tests" / "numerics_probe.py"
GOLDEN = ROOT / "tests" / "golden_numerics.json"
CORE_TYPES = ("Prescott", "Sandybridge", "Haswell")
KERNEL = (  # the kernel OpenBLAS reports once numpy has loaded it
    "import numpy, threadpoolctl, json; "
    "print(json.dumps([p.get('architecture') for p in threadpoolctl.threadpool_info() if p['user_api'] == 'blas']))"
)


def l2_size_bytes() -> int:
    """This machine's L2 cache per core, in bytes (256 KiB if the system does not say)."""
    text = Path("/sys/devices/system/cpu/cpu0/cache/index2/size")
    if not text.exists():
        return 262_144
    value = text.read_text().strip().upper()
    return int(value[:-1]) * 1024 if value.endswith("K") else int(value)


def run(extra: dict[str, str], code: list[str]) -> str:
    env = {**os.environ, **extra}
    done = subprocess.run([sys.executable, *code], env=env, capture_output=True, text=True, timeout=600, cwd=ROOT)
    if done.returncode:
        raise SystemExit(f"blas check: {' '.join(code)} failed under {extra}: {done.stderr.strip()[-300:]}")
    return done.stdout.strip().splitlines()[-1]


def main() -> None:
    preset = [name for name in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") if name in os.environ]
    if preset:
        print(f"BLAS-kernel check skipped: this machine sets {', '.join(preset)} (never changed here)")
        return
    recorded = json.loads(GOLDEN.read_text())["fingerprints"]
    print(f"{'OPENBLAS_CORETYPE':18s} {'kernel reported':16s} table")
    for core in CORE_TYPES:
        extra = {"OPENBLAS_CORETYPE": core, "OPENBLAS_L2_SIZE": str(l2_size_bytes())}
        kernel = ", ".join(json.loads(run(extra, ["-c", KERNEL])))
        table = json.loads(run({**extra, "PYTHONPATH": str(ROOT / "tests")}, [str(PROBE)]))
        differ = [name for name in recorded if table.get(name) != recorded[name]]
        print(f"{core:18s} {kernel:16s} {'= recorded' if not differ else 'DIFFERS: ' + ', '.join(differ)}")


if __name__ == "__main__":
    main()
