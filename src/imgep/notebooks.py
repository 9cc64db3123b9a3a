"""Executing the numbered notebooks headlessly, with parameters, the way `make figures` does.

A notebook's parameters live in its cell tagged ``parameters`` (plain assignments with defaults for a reader who
opens it by hand).  Executing inserts a cell right after it that assigns the given values, runs every cell with
nbclient on a fresh kernel, and writes the executed copy atomically.  A failing cell raises NotebookError naming
the notebook and the error; nothing is written then.
"""

from __future__ import annotations

from pathlib import Path

from imgep.errors import ImgepError
from imgep.fileio import atomic_write

PARAMETERS_TAG = "parameters"
TIMEOUT_S = 1800


class NotebookError(ImgepError):
    """A notebook that could not be read or failed while running; the message names it."""


def parameter_source(params: dict) -> str:
    """Python assignments for ``params`` (str, numbers, bools, None, lists of them), one per line."""
    for name in params:
        if not name.isidentifier():
            raise NotebookError(f"parameter {name!r}: not a Python identifier")
    return "\n".join(f"{name} = {value!r}" for name, value in params.items())


def inject_parameters(nb, params: dict) -> None:
    """Insert a cell assigning ``params`` after the cell tagged ``parameters`` (or first, if none is tagged)."""
    import nbformat

    cell = nbformat.v4.new_code_cell(parameter_source(params))
    cell.metadata["tags"] = ["injected-parameters"]
    tagged = [i for i, c in enumerate(nb.cells) if PARAMETERS_TAG in c.get("metadata", {}).get("tags", [])]
    nb.cells.insert(tagged[0] + 1 if tagged else 0, cell)


def execute_notebook(path: Path, params: dict, out: Path | None = None) -> None:
    """Run notebook ``path`` with ``params`` on a fresh kernel in the current folder; write the executed copy to
    ``out`` if given."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

    path = Path(path)
    try:
        nb = nbformat.read(path, as_version=4)
    except FileNotFoundError:
        raise NotebookError(f"{path}: no such notebook") from None
    except Exception as exc:  # noqa: BLE001 (nbformat raises several unrelated types for a bad file)
        raise NotebookError(f"{path}: not a readable notebook ({type(exc).__name__}: {exc})") from None
    inject_parameters(nb, params)
    client = NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(Path.cwd())}})  # fmt: skip
    try:
        client.execute()
    except CellExecutionError as exc:
        raise NotebookError(f"{path}: a cell failed: {_error_line(exc)}") from None
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        atomic_write(Path(out), lambda f: f.write(nbformat.writes(nb).encode()))


def _error_line(exc: Exception) -> str:
    """``ename: evalue`` of a cell error, on one line."""
    ename, evalue = getattr(exc, "ename", type(exc).__name__), getattr(exc, "evalue", str(exc))
    return " ".join(f"{ename}: {evalue}".split())
