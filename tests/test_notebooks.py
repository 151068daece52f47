"""Every notebook in notebooks/ runs top to bottom (small size) and is stored without outputs.

Each ``notebooks/*.ipynb`` is executed with nbclient on the ``python3`` kernel, with the
notebooks directory as working directory and ``ILC_OPT_NOTEBOOK_SIZE=small`` (notebooks
read it to shrink trials and sweeps); a cell that raises fails the test with the cell's
error. The notebooks are independent, each in its own kernel: the selected ones run two
at a time (:mod:`concurrent_cases`), so the first case's time is that of them all. The
stored ``.ipynb`` must carry no outputs or execution counts (they are generated from the
jupytext ``.py`` sources).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from concurrent_cases import run_selected

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

REPO = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = REPO / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
CELL_TIMEOUT = 300  # seconds per cell


def _ids(path: Path) -> str:
    return path.stem


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_notebook_has_no_stored_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for k, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert not cell.get("outputs"), f"{path.name}: cell {k} has stored outputs"
            assert cell.get("execution_count") is None, (
                f"{path.name}: cell {k} has an execution count")


def _execute(path: Path) -> str | None:
    """Run the notebook top to bottom: None, or the error of the cell that raised."""
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, kernel_name="python3", timeout=CELL_TIMEOUT,
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}})
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        return str(exc)
    return None


@pytest.fixture(scope="module")
def executed(request) -> dict[Path, str | None]:
    """The selected notebooks, executed (small size, no figures saved): path -> None or
    the error of the cell that raised."""
    with pytest.MonkeyPatch.context() as env:  # the kernels inherit it
        env.setenv("ILC_OPT_NOTEBOOK_SIZE", "small")
        env.setenv("MPLBACKEND", "Agg")
        env.delenv("ILC_OPT_NOTEBOOK_FIGDIR", raising=False)
        return run_selected(request, "test_notebook_executes", lambda p: p["path"], _execute)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_notebook_executes(path, executed):
    if executed[path] is not None:
        pytest.fail(f"{path.name}: a cell raised\n{executed[path]}")
