"""The example notebooks run top to bottom without errors.

Each notebook asserts its key numbers in its own cells (energies against the paper's closed
forms, frequency errors and convergence order, stable closed loops, residual-vibration ratio,
tracking errors, ...), so a passing run checks substance, not only that the code executes.
The notebooks are executed in a temporary working directory; the stored copies (with their
outputs) are not modified.
"""
import pathlib

import pytest

nbformat = pytest.importorskip("nbformat", reason="notebook tests need the [test] extra")
nbclient = pytest.importorskip("nbclient", reason="notebook tests need the [test] extra")

NOTEBOOK_DIR = pathlib.Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
CELL_TIMEOUT = 300  # s, per cell


def test_the_notebooks_are_there():
    names = {p.name for p in NOTEBOOKS}
    assert {"01_modeling.ipynb", "02_lqr_design.ipynb",
            "03_trajectory_planning.ipynb", "04_robust_moves.ipynb",
            "05_identification.ipynb"} <= names, names


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_and_its_checks_pass(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    before = sorted(NOTEBOOK_DIR.iterdir())
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    # raises CellExecutionError (with the failing cell and its traceback) on the first error,
    # including a failed assert inside the notebook
    client.execute()
    errors = [out for cell in nb.cells if cell.cell_type == "code"
              for out in cell.get("outputs", []) if out.get("output_type") == "error"]
    assert not errors, errors
    # generated files (figures, GIFs) go to temporary directories, never into the repository
    assert sorted(NOTEBOOK_DIR.iterdir()) == before
