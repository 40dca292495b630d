"""Learning rules for the preparation network: node perturbation (Sec. III-B) and BPTT."""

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
    "eligibility",
    "perturbed_rollout",
]
