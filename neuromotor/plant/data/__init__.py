"""Packaged reference data from OpenSim 4.6 and the MoBL-ARMS 4.1 model.

The files are copies of the project's OpenSim reference set (see ``docs/validation.md``):
muscle parameters, the geometry/dynamics/kinematics grids the plant is fitted to, and the
OpenSim outputs the tests compare against.
"""

from __future__ import annotations

import csv
import json
from functools import cache
from importlib import resources

import numpy as np

__all__ = ["data_path", "read_csv", "read_json"]


def data_path(name: str):
    """Path-like handle of a packaged data file (``importlib.resources`` traversable)."""
    path = resources.files(__name__).joinpath(name)
    if not path.is_file():
        available = sorted(p.name for p in resources.files(__name__).iterdir() if p.is_file())
        raise FileNotFoundError(f"no packaged data file {name!r}; available: {available}")
    return path


@cache
def _read_csv_cached(name: str) -> tuple[tuple[str, ...], tuple[tuple[str, ...], ...]]:
    with data_path(name).open("r", newline="") as fh:
        rows = list(csv.reader(fh))
    return tuple(rows[0]), tuple(tuple(r) for r in rows[1:] if r)


def read_csv(name: str) -> dict[str, np.ndarray]:
    """Read a packaged CSV into a dict of column arrays (float64 where numeric, else str)."""
    header, rows = _read_csv_cached(name)
    out: dict[str, np.ndarray] = {}
    for j, col in enumerate(header):
        values = [r[j] for r in rows]
        try:
            out[col] = np.array([float(v) for v in values], dtype=np.float64)
        except ValueError:
            out[col] = np.array(values, dtype=object)
    return out


def read_json(name: str) -> dict:
    """Read a packaged JSON file."""
    with data_path(name).open("r") as fh:
        return json.load(fh)
