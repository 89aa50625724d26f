"""Execute every notebook in ``notebooks/`` at its small size and fail on any cell error.

Each notebook reads ``FOURIER_SAC_SMALL`` in its first code cell; the test sets it to 1, so
the whole set runs in well under two minutes. Where the docs can be built and their build
(``tests/test_docs.py::test_docs_build``) is part of the run, it executes the notebooks the
same way and fails on a cell error, so this run is skipped there. The kernel is started
with the interpreter running the tests (a temporary kernelspec), so the notebooks import
the same ``fourier_sac`` whatever kernels are installed on the machine.
"""

import importlib.util
import json
import os
import sys
from pathlib import Path

import pytest
from conftest import missing_docs_module

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
KERNEL_NAME = "fourier-sac-test-python"
EXPECTED = {"coupling_explorer", "uniform_orthogonality", "filters", "noise_sensitivity",
            "deep_crosscheck", "point_mass_coupling"}


@pytest.fixture(scope="module")
def jupyter_path(tmp_path_factory):
    """A JUPYTER_PATH entry holding a kernelspec that runs ``sys.executable``."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / KERNEL_NAME
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "Python 3 (fourier_sac tests)",
        "language": "python",
    }))
    return root


def test_every_notebook_is_there():
    assert {p.stem for p in NOTEBOOKS} >= EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stored_clean(path):
    """Stored without outputs; a markdown introduction; SMALL read from the environment."""
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.cells[0].cell_type == "markdown"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "a notebook without code"
    assert 'os.environ.get("FOURIER_SAC_SMALL"' in code[0].source
    for cell in code:
        assert cell.outputs == [] and cell.execution_count is None, cell.source[:60]


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, jupyter_path, tmp_path, monkeypatch, request):
    docs_build = any(item.nodeid.endswith("test_docs.py::test_docs_build")
                     for item in request.session.items)
    if docs_build and missing_docs_module() is None:
        # (that build, selected in this run, executes every notebook at the same small
        # size and fails on a cell error: running them here too doubled their cost)
        pytest.skip("executed by the docs build (tests/test_docs.py::test_docs_build)")
    nb = nbformat.read(path, as_version=4)
    for module in nb.metadata.get("fourier_sac", {}).get("requires", []):
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"{path.name} needs {module}")
    monkeypatch.setenv("FOURIER_SAC_SMALL", "1")
    extra = [p for p in os.environ.get("JUPYTER_PATH", "").split(os.pathsep) if p]
    monkeypatch.setenv("JUPYTER_PATH", os.pathsep.join([str(jupyter_path), *extra]))
    # one BLAS / torch thread per kernel: tiny problems, and no oversubscription
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name=KERNEL_NAME,
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError (with the cell and traceback) on error
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
