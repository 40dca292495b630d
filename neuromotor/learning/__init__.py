"""Learning rules for the preparation network: node perturbation (Sec. III-B), BPTT, and
perturbation in the potent subspace of the initial state."""

from .bptt import BPTT, BPTTConfig
from .node_perturbation import (
    AdamStep,
    Eligibility,
    NodePerturbation,
    NodePerturbationConfig,
    NoiseFreeBaseline,
    PlainStep,
    RunningBaseline,
    eligibility,
    perturbed_rollout,
)
from .subspace import SubspaceConfig, SubspacePerturbation

__all__ = [
    "AdamStep",
    "BPTT",
    "BPTTConfig",
    "Eligibility",
    "NodePerturbation",
    "NodePerturbationConfig",
    "NoiseFreeBaseline",
    "PlainStep",
    "RunningBaseline",
    "SubspaceConfig",
    "SubspacePerturbation",
    "eligibility",
    "perturbed_rollout",
]
