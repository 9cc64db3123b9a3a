"""The package's floors: what importing a module loads, and who may import whom (every import counted, deferred
ones inside functions included). Each folder (subpackage) is one node, each module of the package's root another;
the graph they make must have no cycle, so the code reads top-down."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "imgep"


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def imports_of(name: str) -> set[str]:
    """The package modules ``name`` imports anywhere in its text (``from a import b`` counts a.b when b is one)."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([node.module] if node.module else [])])
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return {m for m in found if m in MODULES and m != name}


def node_of(name: str) -> str:
    """A module's node: its top subpackage (imgep.envs for imgep.envs.ergojr.sim), or itself at the root."""
    parts = name.split(".")
    if len(parts) > 2 or MODULES[name].name == "__init__.py" and len(parts) == 2:
        return ".".join(parts[:2])
    return name


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        state[node] = 2
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_no_two_modules_import_each_other():
    assert find_cycle({m: imports_of(m) for m in MODULES}) is None


def test_no_two_folders_or_root_modules_import_each_other():
    graph: dict[str, set[str]] = {}
    for name in MODULES:
        if name == "imgep":
            continue
        graph.setdefault(node_of(name), set()).update(node_of(m) for m in imports_of(name) if m != "imgep")
    for node, targets in graph.items():
        targets.discard(node)
    assert find_cycle(graph) is None


@pytest.mark.parametrize(
    ("floor", "forbidden"),
    [
        ("imgep.hardware", ("imgep.envs", "imgep.explorer", "imgep.vae")),  # the hardware imports no simulator
        ("imgep.vision", ("imgep.envs", "imgep.hardware")),
        ("imgep.formats", ("imgep.envs", "imgep.explorer", "imgep.runner", "imgep.robot_runner")),
        ("imgep.contract", ("imgep.envs", "imgep.hardware", "imgep.vision")),
    ],
)
def test_a_floor_imports_nothing_above_it(floor, forbidden):
    inside = [m for m in MODULES if m == floor or m.startswith(floor + ".")]
    for name in inside:
        bad = sorted(m for m in imports_of(name) if m.startswith(forbidden))
        assert not bad, f"{name} imports {bad}"


def test_the_engine_imports_without_a_simulator_or_torch():
    code = (
        "import sys, imgep.explorer, imgep.history, imgep.stats, imgep.contract, imgep.envs, imgep.goalspaces; "
        "print(sorted(m for m in ('pymunk', 'torch', 'cv2', 'serial') if m in sys.modules))"
    )
    shown = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert shown.strip() == "[]"
