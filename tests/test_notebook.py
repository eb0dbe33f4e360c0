"""notebooks/analysis.ipynb: stored clean, and runs top to bottom on a run folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.report.test_report import write_fake_run

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "analysis.ipynb"


def _with_parameters(nb, **values):
    """Papermill's convention: a cell setting ``values`` right after the cell tagged ``parameters``."""
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1, "the notebook needs exactly one cell tagged 'parameters'"
    source = "\n".join(f"{name} = {value!r}" for name, value in values.items())
    nb.cells.insert(tagged[0] + 1, nbformat.v4.new_code_cell(source))
    return nb


def test_the_notebook_is_stored_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(not c.outputs and c.execution_count is None for c in code)
    tagged = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1 and "run_dir =" in tagged[0].source and "recompute =" in tagged[0].source


def _code_outputs(nb, key: str) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if key in o]


def test_the_notebook_runs_on_a_run_folder(tmp_path):
    run = tmp_path / "run"
    write_fake_run(run, "tap", "vision", ["vision"], seed=3)
    nb = _with_parameters(nbformat.read(NOTEBOOK, as_version=4), run_dir=str(run), recompute=False)
    client = nbclient.NotebookClient(
        nb, kernel_name="python3", timeout=120, resources={"metadata": {"path": str(tmp_path)}}
    )
    with client.setup_kernel():
        for index, cell in enumerate(nb.cells):
            client.execute_cell(cell, index)
        text = "".join(o["text"] for o in _code_outputs(nb, "text"))
        assert "vision on tap (fake), 2 folds" in text
        assert "fold 0: 12 test examples" in text
        assert "recompute = False" in text
        images = [o for o in _code_outputs(nb, "data") if "image/png" in o["data"]]
        assert len(images) == 2  # the confusion matrix and the accuracy curve

        # the same kernel, asked to recompute from a run without checkpoints: a clear error
        recompute = next(i for i, c in enumerate(nb.cells) if c.source.startswith("if recompute:"))
        nb.cells.append(nbformat.v4.new_code_cell("recompute = True"))
        client.execute_cell(nb.cells[-1], len(nb.cells) - 1)
        with pytest.raises(nbclient.exceptions.CellExecutionError, match="no checkpoint .*best.ckpt"):
            client.execute_cell(nb.cells[recompute], recompute)
