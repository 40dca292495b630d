"""The experiments of the paper's Section IV (and ours beside them), one module each.

Each module holds its settings, its run, its summary rows and its figures (see
``experiments._context``); ``neuromotor.reproduce`` orders them, resumes them and writes the
summary.
"""

from . import (
    execution_floor,
    fault_tolerance,
    generalization,
    human_like,
    learner_comparison,
    motion_learning,
    network_comparison,
    untrained_targets,
)

EXPERIMENTS = (
    motion_learning,
    untrained_targets,
    generalization,
    fault_tolerance,
    execution_floor,
    network_comparison,
    learner_comparison,
    human_like,
)
"""The experiments in the order they run: the comparisons' training runs go last, so that with
worker processes they train while the main process runs the analyses of the main runs."""

__all__ = [
    "EXPERIMENTS",
    "execution_floor",
    "fault_tolerance",
    "generalization",
    "human_like",
    "learner_comparison",
    "motion_learning",
    "network_comparison",
    "untrained_targets",
]
