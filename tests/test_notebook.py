"""notebooks/quickstart.ipynb: stored without outputs, and it runs end to end in a kernel."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "quickstart.ipynb"


def test_the_notebook_is_stored_without_outputs():
    nb = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    assert nb["nbformat"] == 4
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code, "the notebook has no code cells"
    for i, cell in enumerate(code):
        first = "".join(cell["source"]).splitlines()[:1]
        assert cell["outputs"] == [], f"code cell {i} {first} has stored outputs"
        assert cell["execution_count"] is None, f"code cell {i} {first} has an execution count"
        assert "execution" not in cell.get("metadata", {}), f"code cell {i} has timings"


def test_the_notebook_runs_end_to_end(tmp_path):
    nbformat = pytest.importorskip("nbformat", reason="executing the notebook needs nbformat")
    nbclient = pytest.importorskip("nbclient", reason="executing the notebook needs nbclient")
    pytest.importorskip("ipykernel", reason="executing the notebook needs ipykernel")
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        pytest.skip("no Jupyter kernel named python3 (python -m ipykernel install --sys-prefix)")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    # the kernel must import the package of this checkout (the editable install)
    nb.cells.append(nbformat.v4.new_code_cell("import distill\nprint(distill.__file__)"))
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    t0 = time.perf_counter()
    client.execute()   # raises CellExecutionError, naming the cell, on any error
    seconds = time.perf_counter() - t0
    print(f"notebooks/quickstart.ipynb executed in {seconds:.1f} s")
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    figures = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(figures) >= 6, f"expected the notebook's figures, got {len(figures)}"
    markdown = "".join(o["data"].get("text/markdown", "") for o in outputs if "data" in o)
    assert "| L+D |" in markdown and "| Ground truth |" in markdown   # the two tables
    printed = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
    assert Path(printed.strip()).resolve().is_relative_to(ROOT / "distill")
    assert list(tmp_path.iterdir()) == []   # the notebook writes only into its own temp dir
