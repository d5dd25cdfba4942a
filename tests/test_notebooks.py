"""Every notebook in notebooks/ runs top to bottom (nbclient, small settings, a timeout)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
TIMEOUT_S = int(os.environ.get("GRASP_STATION_NB_TIMEOUT", "600"))


def _kernel_name() -> str:
    """The project's kernel ("grasp-station", installed in the venv) when it is this interpreter's;
    otherwise the current interpreter's own ipykernel."""
    from jupyter_client.kernelspec import KernelSpecManager

    specs = KernelSpecManager().find_kernel_specs()
    if "grasp-station" in specs:
        return "grasp-station"
    return "python3"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("GRASP_STATION_NB_FAST", "1")
    monkeypatch.setenv("GRASP_STATION_NB_MESHCAT", os.environ.get("GRASP_STATION_NB_MESHCAT", "1"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.delenv("PYTHONPATH", raising=False)      # the notebooks import the installed package
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=TIMEOUT_S, kernel_name=_kernel_name(),
                                     resources={"metadata": {"path": str(ROOT / "notebooks")}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, errors


def test_there_are_notebooks():
    names = {p.name for p in NOTEBOOKS}
    assert {"01_detector.ipynb", "02_station_pick.ipynb", "03_trial_replay.ipynb"} <= names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebooks_import_the_installed_package(path):
    """No notebook edits sys.path or changes directory: they run wherever Jupyter starts them, on
    the installed package, and take the paths they need from it (perception.MODELS_DIR)."""
    import json

    code = "\n".join("".join(c["source"]) for c in json.loads(path.read_text())["cells"]
                     if c["cell_type"] == "code")
    for banned in ("sys.path", "os.chdir", "chdir(", "Path.cwd()"):
        assert banned not in code, f"{path.name}: {banned}"
