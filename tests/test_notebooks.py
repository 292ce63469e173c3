"""The research notebooks run top to bottom: each is executed (outputs not
written back) and fails the test on any error. `notebooks/execute.py` stores the outputs."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))

pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")


def _execute():
    spec = importlib.util.spec_from_file_location("nb_execute", ROOT / "notebooks" / "execute.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.execute


def test_every_notebook_has_a_source_and_stored_outputs():
    assert len(NOTEBOOKS) == 6
    import nbformat

    for nb_path in NOTEBOOKS:
        assert (ROOT / "notebooks" / "src" / (nb_path.stem + ".py")).exists(), nb_path.name
        nb = nbformat.read(nb_path, as_version=4)
        assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ")
        assert "jax_enable_x64" in nb.cells[1].source
        outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{nb_path.name}: no stored figure"
        assert not any(o.output_type == "error" for o in outputs), f"{nb_path.name}: stored an error"


@pytest.mark.slow
@pytest.mark.parametrize("nb_path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(nb_path):
    _execute()(nb_path, write=False)
