"""Every notebook under notebooks/ executes, on small settings, without an error; the committed
files carry no outputs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("torch")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("*.ipynb"))
SMALL = {"NB_EPISODES": "1", "NB_MAX_STEPS": "25", "NB_DARK_AT": "10", "NB_SAMPLES": "150",
         "NB_PLAZA_ROWS": "300"}
# What each notebook must print and how many figures it must draw (on the small settings).
EXPECTED = {"fused_vs_raw_vo.ipynb": (("final position error fused", "VOT yaw std", "mean NEES"), 4),
            "vot_inside.ipynb": (("val pairs at", "mean NEES with RGB+depth", "layer 0:"), 3),
            "plaza.ipynb": (("Plaza2: 300 DR rows", "range scale", "ATE dead reckoning", "ATE ekf + ranges",
                             "ATE isam2 + ranges", "ATE fixed_lag + ranges", "ATE plain gtsam iSAM2"), 2)}


def test_every_notebook_is_checked():
    assert sorted(p.name for p in NOTEBOOKS) == sorted(EXPECTED)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{path.name}: strip outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes(path, monkeypatch):
    for key, value in SMALL.items():
        monkeypatch.setenv(key, value)
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the notebook draws inline
    # the kernel imports this checkout, not whatever copy of the packages is installed
    root = str(Path(__file__).resolve().parents[2])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    text = "".join(o.get("text", "") for o in outputs)
    phrases, figures = EXPECTED[path.name]
    for phrase in phrases:
        assert phrase in text, f"{path.name} did not print {phrase!r}"
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= figures
