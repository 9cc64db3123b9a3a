"""Provenance: what a run records about the code, the machine and the numerics platform it ran on."""

import json

import torch

from imgep.numerics import numerics_platform
from imgep.provenance import environment, package_versions


def test_environment_records_versions_git_and_the_numerics_platform():
    env = json.loads(json.dumps(environment(), allow_nan=False))
    assert {"python", "numpy", "torch", "imgep"} <= set(env["versions"]) and "commit" in env["git"]
    assert env["torch_threads"] == torch.get_num_threads()
    numerics = env["numerics"]
    assert numerics["torch"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert numerics["torch"]["intra_op_threads"] == env["torch_threads"]
    assert numerics["key"] == numerics_platform(torch=True)["key"]  # the same process: the same platform


def test_the_library_that_names_the_blas_core_type_is_listed():
    versions = package_versions()
    assert "threadpoolctl" in versions and all(isinstance(v, str) and v for v in versions.values())
