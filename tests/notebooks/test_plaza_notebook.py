"""notebooks/plaza.ipynb executes on a slice of Plaza2, prints the ATE of dead reckoning, of each
backend and of the plain-gtsam reference, and draws its two figures; it is stored without
outputs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("matplotlib")

PATH = Path(__file__).resolve().parents[2] / "notebooks" / "plaza.ipynb"
PHRASES = ("range scale", "ATE dead reckoning", "ATE ekf + ranges", "ATE isam2 + ranges",
           "ATE fixed_lag + ranges", "ATE plain gtsam iSAM2")


def test_plaza_notebook_is_stored_without_outputs():
    nb = nbformat.read(PATH, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, "strip the outputs of plaza.ipynb"


def test_plaza_notebook_executes(monkeypatch):
    monkeypatch.setenv("NB_PLAZA_ROWS", "300")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the notebook draws inline
    # the kernel imports this checkout, not whatever copy of the packages is installed
    root = str(PATH.parents[1])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
    nb = nbformat.read(PATH, as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(PATH.parent)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    text = "".join(o.get("text", "") for o in outputs)
    for phrase in PHRASES:
        assert phrase in text, f"plaza.ipynb did not print {phrase!r}"
    assert "Plaza2: 300 DR rows" in text
    assert sum("image/png" in o.get("data", {}) for o in outputs) == 2
