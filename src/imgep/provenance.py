"""What a run records about where it came from: package versions, git commit, machine, numerics platform, threads.

Importing this module does not import torch (so that torch's numerics can still be pinned); :func:`environment`
does.
"""

from __future__ import annotations

import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from imgep.numerics import numerics_platform

PACKAGES = ("imgep", "numpy", "scipy", "torch", "tqdm", "matplotlib", "threadpoolctl")


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a result depends on ("not installed" for a missing one)."""
    versions = {"python": sys.version.split()[0]}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def git_commit(path: Path | None = None) -> dict[str, str | bool]:
    """Commit of the source tree the package runs from, and whether it had uncommitted changes."""
    where = Path(path or Path(__file__).resolve().parent)
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        return {"commit": commit, "dirty": bool(dirty)}
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown", "dirty": True}


def environment() -> dict:
    """Provenance of a result computed by this process now; ``numerics`` (with torch's fields) names its kernels."""
    import torch

    return {
        "versions": package_versions(),
        "git": git_commit(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "torch_threads": torch.get_num_threads(),
        "numpy_float": str(np.dtype(np.float64)),
        "numerics": numerics_platform(torch=True),
    }
