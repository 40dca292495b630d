"""Analyses of trained networks: the observability Gramian of the execution network (Sec. IV-C)."""

from neuromotor.analysis.gramian import (
    DirectionSets,
    eigen_direction_sets,
    excitation_error,
    execution_system_matrix,
    linearized_execution_matrix,
    noise_along_directions,
    observability_gramian,
    output_energy,
    trajectory_gramian,
)

__all__ = [
    "DirectionSets",
    "eigen_direction_sets",
    "excitation_error",
    "execution_system_matrix",
    "linearized_execution_matrix",
    "noise_along_directions",
    "observability_gramian",
    "output_energy",
    "trajectory_gramian",
]
