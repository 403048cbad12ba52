"""The validation notebooks execute end to end at quick size (nbclient, a real kernel)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "validation" / "notebooks").glob("*.ipynb"))

pytestmark = pytest.mark.slow


def test_notebooks_are_generated_from_make_notebooks(tmp_path, monkeypatch):
    from validation import make_notebooks

    monkeypatch.setattr(make_notebooks, "HERE", tmp_path)
    make_notebooks.main()
    assert {p.name for p in NOTEBOOKS} == {p.name for p in tmp_path.glob("*.ipynb")}
    for nb in NOTEBOOKS:
        fresh = nbformat.read(tmp_path / nb.name, as_version=4)
        stored = nbformat.read(nb, as_version=4)
        assert [c.source for c in fresh.cells] == [c.source for c in stored.cells], nb.name


# The notebooks of front_speed, roughness, morphology, brunet_derrida and work_precision run the
# computation tests/validation/test_validation_NAME.py runs; executing them in a kernel would do it
# twice, so those tests run the notebooks' cells on the result they computed (`tests.helpers.
# run_notebook_cells`), and only bramson's, which is cheap, runs here in a kernel end to end.
CHEAP = [p for p in NOTEBOOKS if p.stem == "bramson"]


@pytest.mark.parametrize("path", CHEAP, ids=[p.stem for p in CHEAP])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("PDEBACT_VALIDATION_OUT", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any(o.output_type in ("display_data", "execute_result") for o in outputs)
    assert (tmp_path / f"{path.stem}.png").is_file()
