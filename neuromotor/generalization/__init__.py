"""Rapid generalization to new targets in the latent space of learned initial states."""

from neuromotor.generalization.latent import LatentSpace
from neuromotor.generalization.search import (
    AllLearned,
    CMAESSearch,
    NearestFarthest,
    SearchResult,
    initial_latent,
    inverse_distance_weights,
    mean_initialization,
    random_initialization,
)

__all__ = [
    "LatentSpace",
    "AllLearned",
    "CMAESSearch",
    "NearestFarthest",
    "SearchResult",
    "initial_latent",
    "inverse_distance_weights",
    "mean_initialization",
    "random_initialization",
]
