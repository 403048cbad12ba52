"""docs/tutorial.ipynb executes end to end (nbclient, a real kernel) and shows its pictures."""

import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parent.parent
TUTORIAL = ROOT / "docs" / "tutorial.ipynb"

pytestmark = pytest.mark.slow


def test_tutorial_runs(tmp_path):
    nb = nbformat.read(TUTORIAL, as_version=4)
    assert not [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])], (
        "the stored tutorial carries outputs; store it cleared"
    )
    shutil.copy(TUTORIAL, tmp_path)  # it writes runs/ and sweeps/ next to itself
    client = NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 5
    assert (tmp_path / "runs" / "tutorial" / "observables.csv").is_file()
    assert (tmp_path / "sweeps" / "tutorial" / "asymptotic.csv").is_file()
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "refused: domain.nxx: unknown key" in text
