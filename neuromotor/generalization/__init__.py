"""Rapid generalization to new targets in the latent space of learned initial states.

- `LatentSpace`: PCA of the learned initial states (eqs. 18-20, 24, 31).
- `InitialStateLibrary`: known reaches in a latent space, the source of first guesses mu^0.
- `LatentProblem`: new targets to reach; batched reaches, residuals and Jacobians of eq. (32).
- search methods (`SEARCH_METHODS`): `CMAESSearch` (eqs. 21-30), `GradientSearch`
  (Levenberg-Marquardt), `ZeroShot`; each ``run(problem, mu0, scale, bounds) -> SearchResult``.
"""

from neuromotor.generalization.gradient import (
    SEARCH_METHODS,
    GradientSearch,
    ZeroShot,
    search_method,
)
from neuromotor.generalization.latent import LatentSpace
from neuromotor.generalization.library import (
    PREDICTIONS,
    InitialStateLibrary,
    Prediction,
    build_library,
    reach_ends,
    run_fingerprint,
    sweep_points,
)
from neuromotor.generalization.problem import JACOBIANS, LatentProblem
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
    "GradientSearch",
    "ZeroShot",
    "SEARCH_METHODS",
    "search_method",
    "InitialStateLibrary",
    "Prediction",
    "PREDICTIONS",
    "build_library",
    "reach_ends",
    "run_fingerprint",
    "sweep_points",
    "LatentProblem",
    "JACOBIANS",
    "NearestFarthest",
    "SearchResult",
    "initial_latent",
    "inverse_distance_weights",
    "mean_initialization",
    "random_initialization",
]
