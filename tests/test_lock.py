"""environment.lock pins every distribution with its sha256, and `make setup` installs it hash-checked.

No network and no install: the lock and the Makefile are read as text, and tools/lock.py runs on a made-up report.
"""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ENTRY = re.compile(r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)==(?P<version>\S+)(?P<hashes>(?: --hash=\S+)+)$")
HASH = re.compile(r"^--hash=sha256:[0-9a-f]{64}$")


def lock_entries(text: str) -> list[re.Match]:
    """Each distribution of a lock: its `name==version \\` line joined with the `--hash` lines that follow."""
    entries = []
    for line in text.replace("\\\n", " ").splitlines():
        line = " ".join(line.split())
        if line and not line.startswith("#"):
            entry = ENTRY.match(line)
            assert entry, f"not `name==version --hash=sha256:...`: {line!r}"
            entries.append(entry)
    return entries


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def test_every_distribution_is_pinned_once_with_sha256_hashes():
    text = (ROOT / "environment.lock").read_text()
    entries = lock_entries(text)
    assert len(entries) > 100  # the whole environment, transitive dependencies included
    for entry in entries:
        for option in entry["hashes"].split():
            assert HASH.match(option), f"{entry['name']}: malformed {option!r}"
    names = [canonical(entry["name"]) for entry in entries]
    assert sorted(n for n in set(names) if names.count(n) > 1) == []
    versions = {canonical(entry["name"]): entry["version"] for entry in entries}
    assert versions["torch"].split("+")[0] == "2.13.0"
    assert "setuptools" in versions  # `make setup`'s editable install builds imgep with the venv's setuptools
    assert re.search(r"^# Platforms: CPython 3\.11, Linux x86_64", text, re.M), "the header says what the lock covers"


def test_setup_installs_the_lock_with_hash_checking():
    makefile = (ROOT / "Makefile").read_text()
    rule = re.search(r"^\$\(STAMP\):.*\n((?:\t.*\n)+)", makefile, re.M)
    assert rule, "no $(STAMP) rule"
    recipe = rule[1].splitlines()
    installs = [line for line in recipe if "-r environment.lock" in line]
    assert len(installs) == 1 and "pip install" in installs[0]
    assert "--require-hashes" in installs[0].split()
    assert "-e ." not in installs[0]  # hash mode refuses editables: imgep is installed by a command of its own
    assert any("pip install" in line and "-e ." in line for line in recipe)
    assert re.search(r"^lock:.*\n(?:\t.*\n)*\t.*tools/lock\.py", makefile, re.M), "`make lock` regenerates the lock"


@pytest.fixture
def lock_tool(monkeypatch):
    """tools/lock.py as a module, its pip resolution replaced by a report made of (name, version, url, sha256)."""
    spec = importlib.util.spec_from_file_location("lock_tool", ROOT / "tools" / "lock.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    def use(items):
        def resolve(requirements):
            info = {"implementation_name": "cpython", "platform_python_implementation": "CPython"}
            info |= {"python_version": "3.11", "platform_system": "Linux", "platform_machine": "x86_64"}
            install = []
            for name, version, url, digest in items:
                download = {"url": url, "archive_info": {"hashes": {"sha256": digest}} if digest else {}}
                install.append({"metadata": {"name": name, "version": version}, "download_info": download})
            return {"environment": info, "install": install}

        monkeypatch.setattr(module, "resolve", resolve)
        return module

    return use


def test_lock_tool_writes_hashes_and_keeps_the_header(lock_tool, tmp_path):
    lock = tmp_path / "environment.lock"
    header = "# my header\n# Hashes: stale generated text\n# Platforms: stale\n"
    lock.write_text(header + f"torch==2.13.0 \\\n    --hash=sha256:{'0' * 64}\nJinja2==3.1.6\n")  # old hash replaced
    torch = "file:///opt/wheels/torch-2.13.0%2Bcpu-cp311-cp311-manylinux_2_28_x86_64.whl"
    wheel = "https://example.invalid/jinja2-3.1.6-py3-none-any.whl"
    debugpy = "https://example.invalid/debugpy-1.8.22-cp311-cp311-manylinux_2_34_x86_64.whl"
    tool = lock_tool(
        [
            ("torch", "2.13.0+cpu", torch, "a" * 64),
            ("Jinja2", "3.1.6", wheel, "b" * 64),
            ("debugpy", "1.8.22", debugpy, "c" * 64),  # resolved but not pinned: added
        ]
    )
    tool.main(["--lock", str(lock)])
    text = lock.read_text()
    assert text.splitlines()[0] == "# my header" and "stale" not in text
    assert "# Platforms: CPython 3.11, Linux x86_64, glibc >= 2.34 only" in text
    assert f"torch==2.13.0 \\\n    --hash=sha256:{'a' * 64}\n" in text  # a pin keeps its own spelling
    assert f"debugpy==1.8.22 \\\n    --hash=sha256:{'c' * 64}\n" in text
    assert [e["name"] for e in lock_entries(text)] == ["torch", "Jinja2", "debugpy"]
    tool.main(["--lock", str(lock)])
    assert lock.read_text() == text  # regenerating an unchanged environment changes nothing


def test_lock_tool_refuses_a_file_without_sha256(lock_tool, tmp_path):
    lock = tmp_path / "environment.lock"
    lock.write_text("six==1.17.0\n")
    tool = lock_tool([("six", "1.17.0", "https://example.invalid/six-1.17.0-py2.py3-none-any.whl", None)])
    with pytest.raises(SystemExit, match="no sha256 for six 1.17.0"):
        tool.main(["--lock", str(lock)])
    assert lock.read_text() == "six==1.17.0\n"  # left as it was
