"""The numbered notebooks: stored without outputs, parameterised, executed headlessly with clear failures."""

from pathlib import Path

import nbformat
import pytest

from imgep.cli import main
from imgep.errors import ImgepError
from imgep.notebooks import NotebookError, execute_notebook, inject_parameters, parameter_source

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))


def test_the_numbered_notebooks_are_stored_clean_with_a_parameters_cell():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06", "07", "08", "09"]
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(not c.outputs and c.execution_count is None for c in code), f"{path.name} has outputs"
        tagged = [c for c in code if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1 and "profile = " in tagged[0].source, path.name


def notebook(tmp_path: Path, *sources: str, tag_first: bool = True) -> Path:
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(s) for s in sources]
    if tag_first:
        nb.cells[0].metadata["tags"] = ["parameters"]
    path = tmp_path / "n.ipynb"
    nbformat.write(nb, path)
    return path


def test_notebook_errors_are_imgep_errors():
    assert issubclass(NotebookError, ImgepError)


def test_parameters_are_injected_after_the_tagged_cell(tmp_path):
    nb = nbformat.read(notebook(tmp_path, "x = 1", "y = x + 1"), as_version=4)
    inject_parameters(nb, {"x": 5, "name": "a'b"})
    assert [c.source for c in nb.cells] == ["x = 1", 'x = 5\nname = "a\'b"', "y = x + 1"]
    with pytest.raises(NotebookError, match="not a Python identifier"):
        parameter_source({"a-b": 1})


def test_execution_writes_the_executed_copy(tmp_path):
    path = notebook(tmp_path, "x = 1", "from pathlib import Path\nPath(out).write_text(str(x * 2))")
    execute_notebook(path, {"x": 21, "out": str(tmp_path / "answer.txt")}, tmp_path / "done" / "n.ipynb")
    assert (tmp_path / "answer.txt").read_text() == "42"
    executed = nbformat.read(tmp_path / "done" / "n.ipynb", as_version=4)
    assert executed.cells[1].source == f"x = 21\nout = {str(tmp_path / 'answer.txt')!r}"


def test_a_failing_notebook_names_itself_and_the_error_and_writes_nothing(tmp_path, capsys):
    path = notebook(tmp_path, "x = 1", "raise FileNotFoundError('data/paper/sim/results.json')")
    out = tmp_path / "done.ipynb"
    with pytest.raises(NotebookError, match=r"n.ipynb: a cell failed: FileNotFoundError: data/paper/sim/results"):
        execute_notebook(path, {}, out)
    assert not out.exists()
    assert main(["notebook", str(path), "--out", str(out)]) == 2  # a NotebookError is an ImgepError: exit 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"error: imgep notebook: {path}: a cell failed: FileNotFoundError"), err
    assert not out.exists()
    assert main(["notebook", str(tmp_path / "missing.ipynb")]) == 2
    missing = f"error: imgep notebook: {tmp_path / 'missing.ipynb'}: no such notebook"
    assert capsys.readouterr().err.strip().splitlines()[-1] == missing
    assert main(["notebook", str(path), "--param", "novalue"]) == 2
    assert "--param 'novalue': expected NAME=VALUE" in capsys.readouterr().err
