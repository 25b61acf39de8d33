"""docs/tutorial.ipynb runs top to bottom, and its assertions hold (they are in the notebook's cells)."""

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
NOTEBOOK = DOCS / "tutorial.ipynb"


def test_tutorial_notebook_runs(monkeypatch):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook stripped"
    # the kernel imports this checkout's prpr_nlp, whatever else is installed
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                     resources={"metadata": {"path": str(DOCS)}})
    client.execute()  # raises CellExecutionError on the first failing cell (an assertion included)
    out = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "package global:" in out and "Eq. 1, 2 and 4 check by hand" in out


def test_tutorial_pair_in_sync():
    """docs/tutorial.py (jupytext percent) and docs/tutorial.ipynb hold the same cells."""
    jupytext = pytest.importorskip("jupytext")
    paired = jupytext.read(DOCS / "tutorial.py")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    strip = lambda cells: [(c.cell_type, c.source.strip()) for c in cells]
    assert strip(paired.cells) == strip(nb.cells), "run: jupytext --sync docs/tutorial.py"
