"""Execute notebooks/*.ipynb with nbclient at the tiny scale (outputs are not kept).

The figure notebooks share one tiny reproduction per pytest session with
tests/test_reproduce.py (``JAMSHEAR_REPRODUCE_DIR``), so the runs are made once.
"""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))


def test_outputs_are_stripped_in_git():
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.get("outputs") and cell.get("execution_count") is None, path.name


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path_factory, monkeypatch):
    d = tmp_path_factory.getbasetemp() / "reproduce-tiny"
    monkeypatch.setenv("JAMSHEAR_SCALE", "tiny")
    monkeypatch.setenv("JAMSHEAR_REPRODUCE_DIR", str(d))
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path_factory.mktemp("nb"))}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    if path.stem.startswith("figures"):
        assert any(o.get("output_type") == "display_data" and "image/png" in o.get("data", {})
                   for c in nb.cells for o in c.get("outputs", [])), "no figure displayed"
