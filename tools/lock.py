"""Regenerate environment.lock: every distribution pinned with the sha256 of the file pip installs.

    .venv/bin/python tools/lock.py                           # re-hash the current pins (what `make lock` runs)
    .venv/bin/python tools/lock.py --from requirements.txt   # lock whatever pip resolves for other requirements

The pins are read from the lock itself (its `name==version` lines; any `--hash` options are dropped), or, with
--from, from any pip requirements file (loose specs such as `numpy>=2` are resolved to exact versions). pip resolves
them for this interpreter's platform (`pip install --dry-run --ignore-installed --report`, wheels only), and its
installation report gives each file's sha256. A resolved distribution that was not pinned is added, so the lock is
always complete; the lock's header comments are kept, and the file is replaced only once every hash is known.
Run it with the Python the lock is for (the venv's): the hashes are those of the wheels for that platform.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)$")
# the header comments from this line on are this tool's (rewritten on each run); those above it are kept as they are
GENERATED = "# Hashes:"


def canonical(name: str) -> str:
    """PEP 503 name: `Jinja2` and `jinja2`, `jupyter_core` and `jupyter-core` are one distribution each."""
    return re.sub(r"[-_.]+", "-", name).lower()


def logical_lines(text: str) -> list[str]:
    """The lines of a requirements file with `\\` continuations joined."""
    return text.replace("\\\n", " ").splitlines()


def read_lock(path: Path) -> tuple[list[str], list[str]]:
    """(header comment lines, requirement lines without their --hash options) of a lock or requirements file."""
    header, requirements, generated = [], [], False
    for line in logical_lines(path.read_text()):
        stripped = line.strip()
        if stripped.startswith("#") and not requirements:
            generated = generated or stripped.startswith(GENERATED)
            if not generated:
                header.append(stripped)
        elif stripped and not stripped.startswith("#"):
            requirements.append(" ".join(word for word in stripped.split() if not word.startswith("--hash")))
    return header, requirements


def resolve(requirements: list[str]) -> dict:
    """pip's installation report for installing `requirements` from scratch into this interpreter."""
    with tempfile.TemporaryDirectory() as tmp:
        reqs, report = Path(tmp, "requirements.txt"), Path(tmp, "report.json")
        reqs.write_text("\n".join(requirements) + "\n")
        command = [sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--only-binary", ":all:"]
        command += ["--quiet", "--report", str(report), "-r", str(reqs)]
        print(f"lock: resolving {len(requirements)} requirements with pip (a minute or so)", file=sys.stderr)
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            sys.exit(f"lock: pip could not resolve the requirements:\n{done.stderr.strip()}")
        return json.loads(report.read_text())


def sha256_of(item: dict) -> str | None:
    archive = item["download_info"].get("archive_info", {})
    if "hashes" in archive:
        return archive["hashes"].get("sha256")
    algorithm, _, digest = archive.get("hash", "").partition("=")  # pip < 22.3 wrote "sha256=<hex>"
    return digest if algorithm == "sha256" else None


def platforms(report: dict, filenames: list[str]) -> str:
    """Which platforms the lock's wheels install on: this interpreter's, down to the newest glibc any wheel needs."""
    env = report["environment"]
    glibc = (2, 5)
    for filename in filenames:
        tags = filename[: -len(".whl")].split("-")[-1].split(".")
        needed = []
        for tag in tags:
            if m := re.fullmatch(r"manylinux_(\d+)_(\d+)_\w+", tag):
                needed.append((int(m[1]), int(m[2])))
            elif m := re.fullmatch(r"manylinux(1|2010|2014)_\w+", tag):
                needed.append({"1": (2, 5), "2010": (2, 12), "2014": (2, 17)}[m[1]])
        if needed:  # a wheel installs where any of its tags does: it needs the oldest glibc it names
            glibc = max(glibc, min(needed))
    python = f"{env['platform_python_implementation']} {env['python_version']}"
    system = f"{env['platform_system']} {env['platform_machine']}, glibc >= {glibc[0]}.{glibc[1]}"
    return f"# Platforms: {python}, {system} only (where `make lock` ran; wheels only)."


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lock", type=Path, default=ROOT / "environment.lock", help="the lock to write")
    parser.add_argument("--from", dest="source", type=Path, help="requirements to lock (default: the lock's pins)")
    args = parser.parse_args(argv)

    header, pinned = read_lock(args.lock) if args.lock.exists() else ([], [])
    requirements = read_lock(args.source)[1] if args.source else pinned
    if not requirements:
        sys.exit(f"lock: no requirements in {args.source or args.lock}")
    spelling = {canonical(m[1]): m[0] for r in requirements if (m := PIN.match(r))}

    report = resolve(requirements)
    entries, filenames = [], []
    for item in report["install"]:
        name, version = item["metadata"]["name"], item["metadata"]["version"]
        if "dir_info" in item["download_info"]:
            print(f"lock: leaving out {name} (a local directory: `make setup` installs it editable)", file=sys.stderr)
            continue
        digest = sha256_of(item)
        if not digest:
            sys.exit(f"lock: pip reports no sha256 for {name} {version} ({item['download_info']['url']})")
        pin = spelling.get(canonical(name), f"{name}=={version}")  # a pin keeps its spelling (torch==2.13.0)
        entries.append(f"{pin} \\\n    --hash=sha256:{digest}")
        filenames.append(item["download_info"]["url"].rsplit("/", 1)[-1])

    header = header + [
        f"{GENERATED} each pin carries the sha256 of the one file pip installs for it; `make setup` installs with",
        "# --require-hashes, so a file republished under the same version is refused. Regenerate: `make lock`.",
        platforms(report, filenames),
    ]
    text = "\n".join(header + entries) + "\n"
    tmp = args.lock.with_name(args.lock.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, args.lock)
    print(f"lock: wrote {args.lock} ({len(entries)} distributions)", file=sys.stderr)


if __name__ == "__main__":
    main()
