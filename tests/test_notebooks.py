"""Issue 16: every notebook in notebooks/ runs top to bottom (nbclient) and shows at least one picture.

Each notebook runs in a kernel of its own (a fresh process); its first cell turns the persistent compilation
cache on, which in the suite is the run's own (MORPHJAX_CACHE, scripts/test.sh). The
design notebook reads the ATR 42 study's results from MORPHJAX_WINGLET_DIR; the `winglet_dir` fixture runs
`morphjax winglet --quick` once for it (about two minutes)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
WINGLET_DIR = "MORPHJAX_WINGLET_DIR"


@pytest.fixture(scope="session")
def winglet_dir(tmp_path_factory):
    """A finished `morphjax winglet --quick` run's folder (results.json, report.md, figures/)."""
    out = tmp_path_factory.mktemp("winglet")
    subprocess.run([sys.executable, "-m", "morphjax.cli", "winglet", "--quick", "-o", str(out)], cwd=ROOT,
                   check=True, capture_output=True, text=True, timeout=1200)
    assert (out / "results.json").is_file()
    return out


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_and_draws(path, tmp_path, monkeypatch, request):
    """Executed in a copy in a temporary folder (the files it writes stay there); a failing cell raises
    nbclient's CellExecutionError, naming the cell. The kernel imports this checkout's morphjax."""
    copy = Path(shutil.copy(path, tmp_path))
    nb = nbformat.read(copy, as_version=4)
    if WINGLET_DIR in copy.read_text():
        monkeypatch.setenv(WINGLET_DIR, str(request.getfixturevalue("winglet_dir")))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert images, f"{path.name}: no picture in its outputs"


def test_every_notebook_is_there():
    assert [p.stem for p in NOTEBOOKS] == ["01_quick_start", "02_validation", "03_morphing",
                                           "04_gradients_sweeps", "05_design"]
