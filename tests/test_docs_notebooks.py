"""The notebooks the site shows are the tested ones, stored with fresh outputs.

``mkdocs-jupyter`` renders ``docs/notebooks/*.ipynb`` as stored (``execute: false``), and
``docs/notebooks`` links to ``notebooks/``, which the suite executes with nbmake: the site shows
exactly the tested notebooks, with the outputs stored in them
(``scripts/store_notebook_outputs.py`` writes notebook 01's). These tests fail when a copy
appears in place of the link and drifts, when a stored notebook lacks its plots, or when what
notebook 01 prints is no longer what its code prints.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
REGENERATE = "regenerate: OMP_NUM_THREADS=1 python scripts/store_notebook_outputs.py"


def _cells(path: Path) -> list[dict]:
    return json.loads(path.read_text())["cells"]


def _text(value) -> str:
    return value if isinstance(value, str) else "".join(value)


def _code_cells(path: Path) -> list[dict]:
    return [c for c in _cells(path) if c["cell_type"] == "code"]


def test_the_site_shows_the_tested_notebooks():
    config = (ROOT / "mkdocs.yml").read_text()
    assert "execute: false" in config
    assert NOTEBOOKS
    for nb in NOTEBOOKS:
        assert f"notebooks/{nb.name}" in config, nb.name
        shown = ROOT / "docs" / "notebooks" / nb.name
        if shown.resolve() == nb.resolve():  # the link (or the same file)
            continue
        # a copy: the same cells as the tested notebook
        a, b = _cells(nb), _cells(shown)
        assert [c["cell_type"] for c in a] == [c["cell_type"] for c in b], nb.name
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert _text(x["source"]) == _text(y["source"]), f"{shown.name} cell {k} differs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_stored_with_the_outputs_of_one_clean_run(path):
    cells = _code_cells(path)
    assert [c["execution_count"] for c in cells] == list(range(1, len(cells) + 1)), REGENERATE
    outputs = [o for c in cells for o in c["outputs"]]
    assert not [o for o in outputs if o["output_type"] == "error"], REGENERATE
    for k, cell in enumerate(cells):  # every cell that draws shows its figure
        if "plt.subplots" in _text(cell["source"]):
            kinds = [key for o in cell["outputs"] for key in o.get("data", {})]
            assert "image/png" in kinds, f"{path.name}: code cell {k} has no figure; {REGENERATE}"


def test_notebook_01_prints_what_is_stored(monkeypatch):
    """Run notebook 01's cells up to the moment arms (a few seconds; the simulations after them
    draw, their numbers are asserted by the notebook itself under nbmake) and compare what they
    print with the stored outputs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = ROOT / "notebooks" / "01_plant_tour.ipynb"
    monkeypatch.chdir(path.parent)
    namespace: dict = {"__name__": "notebook_01"}
    checked = 0
    for cell in _code_cells(path):
        source = _text(cell["source"])
        if "arm.rollout" in source or "rigid.rollout" in source:
            break  # the simulations
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(source, "notebook_01", "exec"), namespace)
        stored = "".join(_text(o["text"]) for o in cell["outputs"] if o.get("name") == "stdout")
        assert out.getvalue() == stored, REGENERATE
        checked += bool(stored)
    plt.close("all")
    assert checked == 2  # the force-velocity error and the geometry fit report
