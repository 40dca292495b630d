"""Execute notebooks of ``notebooks/`` in place, storing their outputs, for the site.

The site renders the notebooks as stored (``docs/notebooks`` links to ``notebooks/``;
``mkdocs-jupyter`` runs with ``execute: false``), so a notebook shows its plots there only if it
is stored with its outputs. The test suite executes every notebook again (nbmake), and
``tests/test_docs_notebooks.py`` checks that the stored outputs are complete and that the printed
ones are what the code prints now. After editing a notebook, run from the repository root::

    OMP_NUM_THREADS=1 python scripts/store_notebook_outputs.py                 # 01_plant_tour
    OMP_NUM_THREADS=1 python scripts/store_notebook_outputs.py 01_plant_tour   # by name

Cells are executed in order in one fresh kernel (working directory ``notebooks/``); execution
counts run from 1 and no timing metadata is recorded, so re-running an unchanged notebook changes
nothing but what the code prints or draws.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ("01_plant_tour",)
"""The notebooks this script maintains (the others are stored by their own workflow)."""


def store(name: str, timeout_s: int = 600) -> Path:
    """Execute ``notebooks/<name>.ipynb`` and write it back with its outputs."""
    import nbformat
    from nbclient import NotebookClient

    path = ROOT / "notebooks" / f"{name}.ipynb"
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    env_path = os.environ.get("PYTHONPATH", "")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env_path) if p)
    client = NotebookClient(
        nb,
        timeout=timeout_s,
        kernel_name="python3",
        record_timing=False,
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()
    nbformat.write(nb, path)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"notebook names (default: {', '.join(DEFAULT)})")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if not (ROOT / "notebooks" / f"{n}.ipynb").is_file()]
    if unknown:
        parser.error(f"no notebook {unknown} in notebooks/")
    for name in args.names or DEFAULT:
        print(f"wrote {store(name).relative_to(ROOT)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
