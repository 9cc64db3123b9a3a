"""The numerics platform: which kernels this process computes its floats with, and pinning torch's.

The same code gives different floats on different CPUs: numpy dispatches its SIMD loops by CPU feature, OpenBLAS
picks its kernels by core type, glibc's libm picks FMA or non-FMA variants, torch picks its kernels by "CPU
capability" and oneDNN by ISA, and torch's reductions depend on the thread count. :func:`numerics_platform`
names all of these (cheaply, and without importing torch unless asked), with a ``key`` that is equal for two
records exactly when the fields that change floats are equal.

:func:`pin_torch_numerics` fixes torch's capability, oneDNN's ISA and MKL's code path before torch loads (each is
read once, at first use), so that machines of different CPU kinds that all support the pinned level compute the
same bytes where those libraries compute them (numpy, OpenBLAS and libm stay the CPU's: the record names them).
``import imgep`` pins DEFAULT_PIN where it can, or the level ``IMGEP_PIN_NUMERICS`` names ("none": no pinning);
see :func:`pin_from_environment`.
OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE are only ever recorded: some machines set them to avoid wrong results.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import platform
import re
import sys
import tempfile

import numpy as np

from imgep.errors import ImgepError

SCHEMA = 1
PIN_ENV = "IMGEP_PIN_NUMERICS"
# environment variables that select kernels or thread counts, recorded as the process sees them (None: unset)
ENV_VARS = (
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
    "OPENBLAS_NUM_THREADS",
    "NPY_DISABLE_CPU_FEATURES",
    "ATEN_CPU_CAPABILITY",
    "ONEDNN_MAX_CPU_ISA",
    "DNNL_MAX_CPU_ISA",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
    "GLIBC_TUNABLES",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    PIN_ENV,
)
# the settings whose effect no library reports back: they enter the key as set
_KEYED_ENV = (
    "OPENBLAS_L2_SIZE",
    "ONEDNN_MAX_CPU_ISA",
    "DNNL_MAX_CPU_ISA",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
    "GLIBC_TUNABLES",
)
# pinning levels: torch's ATEN_CPU_CAPABILITY, the matching ONEDNN_MAX_CPU_ISA, and the MKL code path (torch's
# float32 matmuls run in its bundled MKL, which otherwise picks one by CPU model: MKL_CBWR=AVX2 changes the
# weights on an AVX2 AMD EPYC)
PINS = {
    "default": {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41", "MKL_CBWR": "COMPATIBLE"},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_CBWR": "AVX2"},
    "avx512": {"ATEN_CPU_CAPABILITY": "avx512", "ONEDNN_MAX_CPU_ISA": "AVX512_CORE", "MKL_CBWR": "AVX512"},
}
# the CPU features (numpy's names) a level's kernels need
LEVEL_FEATURES = {"default": (), "avx2": ("AVX2", "FMA3"), "avx512": ("AVX512_SKX",)}
# pinned unless IMGEP_PIN_NUMERICS says otherwise: it cost 0-7% of the training speed on an AVX2 AMD EPYC, within
# the noise of 2 shared cores; "default" (SSE4.1) cost 60-64%, over the third that would make it worth it
DEFAULT_PIN = "avx2"
NO_PIN = ("none", "off", "0")
_pinned: dict[str, str] | None = None  # what pin_torch_numerics set in this process
_UNPROBED = object()
_onednn_isa: object = _UNPROBED  # oneDNN picks its ISA once per process: probed once


class NumericsError(ImgepError):
    """Pinning that cannot take effect (torch already loaded, a conflicting setting, an unknown level)."""


# ----------------------------------------------------------------------------------------------------------
# the record
# ----------------------------------------------------------------------------------------------------------
def numerics_platform(torch: bool | None = None, *, onednn_probe: bool = False) -> dict:
    """JSON-able description of the kernels this process computes with, and its ``key``.

    ``torch``: None adds torch's fields only if torch is already imported, True imports it, False never adds them.
    ``onednn_probe`` also runs one tiny convolution under oneDNN's verbose mode to read back the ISA it uses
    (~20 ms, once per process; it briefly redirects file descriptor 1). The key leaves it out, so that records
    with and without the probe stay comparable.
    """
    with_torch = torch if torch is not None else "torch" in sys.modules
    record = {
        "schema": SCHEMA,
        "machine": platform.machine(),
        "libc": _libc(),
        "numpy": {"version": np.__version__, **numpy_simd()},
        "threadpools": threadpools(),
        "env": {name: os.environ.get(name) for name in ENV_VARS},
        "torch": torch_numerics(onednn_probe=onednn_probe) if with_torch else None,
    }
    record["key"] = platform_key(record)
    return record


def _libc() -> str | None:
    """The C library and its version, e.g. "glibc-2.36" (libm's float results vary across versions)."""
    name, version = platform.libc_ver()
    return f"{name}-{version}" if name else None


def numpy_simd() -> dict[str, list[str]]:
    """numpy's SIMD levels: the build's baseline, and the dispatch targets this CPU has (found) or lacks.

    NPY_DISABLE_CPU_FEATURES removes features from what numpy reports, so ``found`` is what numpy really uses.
    """
    umath = np._core._multiarray_umath
    features = umath.__cpu_features__
    dispatch = list(umath.__cpu_dispatch__)
    return {
        "baseline": list(umath.__cpu_baseline__),
        "found": [f for f in dispatch if features.get(f)],
        "not_found": [f for f in dispatch if not features.get(f)],
    }


def numpy_features() -> dict[str, bool]:
    """Which CPU features numpy detected, by numpy's names (e.g. AVX2, FMA3, AVX512_SKX)."""
    return dict(np._core._multiarray_umath.__cpu_features__)


def threadpools() -> list[dict]:
    """The loaded BLAS and OpenMP libraries: name, version, core type (``architecture``) and thread count.

    ``numpy`` marks the libraries numpy ships (scipy may load its own OpenBLAS beside them, or not).
    """
    from threadpoolctl import threadpool_info

    home = os.path.dirname(np.__file__)
    keep = ("user_api", "internal_api", "prefix", "version", "architecture", "threading_layer", "num_threads")
    return [
        {**{k: pool.get(k) for k in keep}, "library": os.path.basename(pool["filepath"]),
         "numpy": pool["filepath"].startswith((home + os.sep, home + ".libs" + os.sep))}
        for pool in threadpool_info()
    ]  # fmt: skip


def torch_numerics(*, onednn_probe: bool = False) -> dict:
    """torch's kernel level, thread counts and oneDNN state (imports torch)."""
    import torch

    return {
        "version": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "intra_op_threads": torch.get_num_threads(),
        "inter_op_threads": torch.get_num_interop_threads(),
        "mkldnn_available": torch.backends.mkldnn.is_available(),
        "mkldnn_enabled": bool(torch.backends.mkldnn.enabled),
        "onednn_isa": onednn_isa() if onednn_probe else None,
        "pinned": dict(_pinned) if _pinned else None,
    }


def platform_key(record: dict) -> str:
    """A short name for the fields of ``record`` that change floats, ending in a hash of all of them.

    In it: the machine, libc, numpy's version and found SIMD levels, numpy's BLAS's version and core type, the
    kernel settings no library reports back, and torch's version, capability and intra-op thread count. Not in
    it: BLAS and OpenMP thread counts (the package's runs give the same bytes whatever they are; a Dask worker
    sets them to 1) and inter-op threads (eager torch computes each op on intra-op threads).
    """
    pools = [p for p in record["threadpools"] if p["user_api"] == "blas"]
    # numpy's own BLAS when it is told apart: whether scipy loaded another one must not change the key
    pools = [p for p in pools if p.get("numpy")] or pools
    blas = [(p["internal_api"], p["version"], p["architecture"]) for p in pools]
    torch = record["torch"]
    fields = {
        "machine": record["machine"],
        "libc": record["libc"],
        "numpy": [record["numpy"]["version"], record["numpy"]["baseline"], record["numpy"]["found"]],
        "blas": blas,
        "env": {k: record["env"].get(k) for k in _KEYED_ENV},
        "torch": _torch_fields(torch),
    }
    simd = record["numpy"]["found"][-1] if record["numpy"]["found"] else "baseline"
    core = "+".join(str(arch) for _, _, arch in blas) or "noblas"
    return _short_key([record["machine"], simd, core, _torch_label(torch)], fields)


def _torch_fields(torch: dict | None) -> list | None:
    return None if torch is None else [torch["version"], torch["cpu_capability"], torch["intra_op_threads"]]


def _torch_label(torch: dict | None) -> str:
    return "notorch" if torch is None else f"{torch['cpu_capability'].lower()}-t{torch['intra_op_threads']}"


def _short_key(labels: list[str], fields: dict) -> str:
    """The readable labels joined by '-', then a hash of every field."""
    digest = hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:8]
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", "-".join(labels)) + f"-{digest}"


# what a learned result computes with besides torch: the package's own numpy code is independent of numpy's SIMD
# level, OpenBLAS and libm variants (imgep.portable; tests/test_portable_numerics.py); torch's scalar paths call libm
_LEARNED_ENV = ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA", "MKL_CBWR", "MKL_ENABLE_INSTRUCTIONS", "GLIBC_TUNABLES")


def learned_key(record: dict) -> str:
    """A short name for the fields of ``record`` that a learned result depends on (a VAE's weights, an RGE-VAE
    history without the KDE sampler): the machine, libc, numpy's version, torch's version, capability and intra-op
    threads, and the kernel settings of torch's libraries; not numpy's SIMD levels nor its BLAS, which the package
    calls for no float such a result keeps.  Coarser than ``platform_key``: two processes with the same learned key
    train the same bytes (checked between an AVX2 and an AVX-512 machine: the README's "Reproducible on every
    machine").
    """
    torch = record["torch"]
    fields = {
        "machine": record["machine"],
        "libc": record["libc"],
        "numpy": record["numpy"]["version"],
        "env": {k: record["env"].get(k) for k in _LEARNED_ENV},
        "torch": _torch_fields(torch),
    }
    return _short_key([record["machine"], _torch_label(torch)], fields)


def onednn_isa() -> str | None:
    """The ISA oneDNN runs its kernels with, read from its verbose output; None without oneDNN."""
    global _onednn_isa
    if _onednn_isa is _UNPROBED:
        _onednn_isa = _probe_onednn()
    return _onednn_isa


def _probe_onednn() -> str | None:
    import torch

    if not (torch.backends.mkldnn.is_available() and torch.backends.mkldnn.enabled):
        return None
    x, w = torch.zeros(1, 3, 64, 64), torch.zeros(8, 3, 4, 4)  # large enough for torch to hand it to oneDNN
    libc = ctypes.CDLL(None)
    with tempfile.TemporaryFile() as sink:
        sys.stdout.flush()
        saved = os.dup(1)
        os.dup2(sink.fileno(), 1)
        try:
            with torch.no_grad(), torch.backends.mkldnn.verbose(torch.backends.mkldnn.VERBOSE_ON):
                torch.nn.functional.conv2d(x, w, stride=2)
        finally:
            libc.fflush(None)  # oneDNN prints through C's stdout: flush it into the sink, not the terminal
            os.dup2(saved, 1)
            os.close(saved)
        sink.seek(0)
        text = sink.read().decode(errors="replace")
    found = re.search(r"info,cpu,isa:([^\n]+)", text) or re.search(r"convolution,([a-z0-9_:]+),", text)
    return found.group(1).strip() if found else None


# ----------------------------------------------------------------------------------------------------------
# campaigns: one platform or several
# ----------------------------------------------------------------------------------------------------------
def platforms_of(runs: list[tuple[str, dict | None]]) -> dict:
    """Which numerics platforms (path, numerics record or None) runs were computed on.

    ``uniform`` is True when every run records the same key, False when recorded keys differ, and None when
    they agree but some runs record none (made before the package recorded it). ``platforms`` maps each key
    ("unrecorded" for those runs) to one run's record and the runs it covers.
    """
    platforms: dict[str, dict] = {}
    for path, numerics in runs:
        key = numerics["key"] if numerics else "unrecorded"
        entry = platforms.setdefault(key, {"platform": numerics, "runs": []})
        entry["runs"].append(path)
    recorded = [k for k in platforms if k != "unrecorded"]
    uniform = False if len(recorded) > 1 else (None if "unrecorded" in platforms else True)
    return {"uniform": uniform, "platforms": platforms}


# ----------------------------------------------------------------------------------------------------------
# pinning torch
# ----------------------------------------------------------------------------------------------------------
def pin_torch_numerics(capability: str = "avx2", isa: str | None = None) -> dict[str, str]:
    """Set torch's CPU capability, oneDNN's ISA and MKL's path for this process and its children; returns them.

    ``capability`` is a level of ``PINS`` ("default", "avx2", "avx512"); ``isa`` overrides its ONEDNN_MAX_CPU_ISA.
    Must run before torch is imported, since torch and oneDNN read these once; raises NumericsError when torch is
    already loaded (unless the values are already the pinned ones), when one of them is already set to another
    value (except by an earlier pin, e.g. the package's default), or on a CPU that is not x86. On a CPU without
    the level's instructions torch and oneDNN run the best level it has (the records say which): pin one it has.
    """
    global _pinned
    if capability not in PINS:
        raise NumericsError(f"unknown numerics level {capability!r}; choose one of {', '.join(PINS)}")
    if platform.machine().lower() not in ("x86_64", "amd64"):
        raise NumericsError(f"numerics levels {', '.join(PINS)} are x86 ones; this machine is {platform.machine()}")
    wanted = {**PINS[capability], **({"ONEDNN_MAX_CPU_ISA": isa} if isa else {})}
    ours = _pinned or {}
    for name, value in wanted.items():
        current = os.environ.get(name, value)
        if current != value and ours.get(name) != current:  # a pin of ours (the default) may be replaced
            raise NumericsError(f"cannot pin {name}={value}: it is already set to {current!r}")
    if "torch" in sys.modules and any(os.environ.get(n) != v for n, v in wanted.items()):
        raise NumericsError(f"cannot pin torch's numerics to {capability!r}: torch is already imported "
                            f"(pin before importing torch, e.g. {PIN_ENV}={capability})")  # fmt: skip
    os.environ.update(wanted)
    _pinned = dict(wanted)
    return wanted


def pin_from_environment() -> dict[str, str]:
    """The hook ``import imgep`` runs; returns what it set.

    IMGEP_PIN_NUMERICS names a level (pinned, or NumericsError), or "none" (nothing pinned). Unset, the package
    pins DEFAULT_PIN where that can take effect unasked: an x86 CPU with the level's instructions, torch not yet
    loaded, and none of the level's variables already set otherwise (whoever set them keeps them). Where it cannot,
    nothing is pinned, and the records say what ran.
    """
    level = os.environ.get(PIN_ENV, "").strip().lower()
    if level in NO_PIN:
        return {}
    if level:
        try:
            return pin_torch_numerics(level)
        except NumericsError as exc:
            raise NumericsError(f"{PIN_ENV}={level}: {exc}") from None
    return pin_torch_numerics(DEFAULT_PIN) if _pins_quietly(DEFAULT_PIN) else {}


def _pins_quietly(level: str) -> bool:
    """Whether pinning ``level`` unasked would take effect and override no one's setting."""
    features = numpy_features()
    return (
        platform.machine().lower() in ("x86_64", "amd64")
        and all(features.get(f) for f in LEVEL_FEATURES[level])
        and "torch" not in sys.modules
        and all(os.environ.get(name, value) == value for name, value in PINS[level].items())
    )
