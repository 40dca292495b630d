"""Analyses of trained networks: the observability Gramian of the execution network (Sec. IV-C).

The Gramian's names are loaded on first use (PEP 562): ``neuromotor.analysis.gramian`` imports
SciPy (about 1 s), which the other analyses (``reach``, ``floor``, ...) do not need.
"""

import importlib

_GRAMIAN = (
    "DirectionSets",
    "eigen_direction_sets",
    "excitation_error",
    "execution_system_matrix",
    "linearized_execution_matrix",
    "noise_along_directions",
    "observability_gramian",
    "output_energy",
    "trajectory_gramian",
)

__all__ = list(_GRAMIAN)


def __getattr__(name: str):
    if name in _GRAMIAN:
        return getattr(importlib.import_module("neuromotor.analysis.gramian"), name)
    raise AttributeError(f"module 'neuromotor.analysis' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_GRAMIAN])
