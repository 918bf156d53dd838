"""Issue 16: every notebook in notebooks/ runs top to bottom (nbclient) and shows at least one picture.

Each notebook runs in a kernel of its own (a fresh process); its first cell turns the persistent compilation
cache on, which in the suite is the run's own (MORPHJAX_CACHE, scripts/test.sh), and it compiles at -O0 like
the test processes (`children_compile_as_tests`; bench_notebooks.py times them as a user runs them). The
design notebook reads the ATR 42 study's results from MORPHJAX_WINGLET_DIR: the suite's one `morphjax winglet
--quick` run (`quick_winglet_run`, tests/conftest.py)."""

import os
import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
WINGLET_DIR = "MORPHJAX_WINGLET_DIR"


@pytest.mark.usefixtures("children_compile_as_tests")
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_and_draws(path, tmp_path, monkeypatch, request):
    """Executed in a copy in a temporary folder (the files it writes stay there); a failing cell raises
    nbclient's CellExecutionError, naming the cell. The kernel imports this checkout's morphjax."""
    copy = Path(shutil.copy(path, tmp_path))
    nb = nbformat.read(copy, as_version=4)
    if WINGLET_DIR in copy.read_text():
        monkeypatch.setenv(WINGLET_DIR, str(request.getfixturevalue("quick_winglet_run")))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert images, f"{path.name}: no picture in its outputs"


def test_every_notebook_is_there():
    assert [p.stem for p in NOTEBOOKS] == ["01_quick_start", "02_validation", "03_morphing",
                                           "04_gradients_sweeps", "05_design"]
