"""Gradient search and zero-shot reaches in the latent space.

`GradientSearch` refines the latent coordinates of every new target by Levenberg-Marquardt on the
four residuals of eq. (32) (`neuromotor.optim`, the implementation the execution-network floor
uses too), all targets in one batch: each iteration is one call of
`LatentProblem.residuals_and_jacobian`, which rolls out every target's trial point and its
Jacobian together. `ZeroShot` reaches from the first guess with no search at all.

Both return a `SearchResult` like `CMAESSearch`, with one "candidate" per target and iteration
(the trial point), so the three methods are interchangeable (`SEARCH_METHODS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..optim import LevenbergMarquardt, levenberg_marquardt
from .problem import JACOBIANS, LatentProblem
from .search import CMAESSearch, SearchResult, _check_bounds, _check_points, _check_scale

__all__ = ["GradientSearch", "ZeroShot", "SEARCH_METHODS", "search_method"]

_MM2 = 1e-6  # mm^2 -> m^2


def _check_problem(problem) -> LatentProblem:
    if not isinstance(problem, LatentProblem):
        raise ValueError(
            f"this search needs a LatentProblem (residuals and Jacobians), got "
            f"{type(problem).__name__}"
        )
    return problem


@dataclass(frozen=True)
class GradientSearch:
    """Levenberg-Marquardt in the latent space on the residuals of eq. (32), batched over targets.

    Attributes:
        iterations: evaluations of the residuals and their Jacobian per target (>= 1); the
            counterpart of CMA-ES's iterations.
        damping: initial Levenberg-Marquardt damping, relative to ``trace(J^T J) / 4``.
        increase: factor on the damping after a rejected step (> 1).
        decrease: divisor of the damping after an accepted step (> 1).
        trials: damping multipliers tried side by side per iteration (`optim.LevenbergMarquardt`);
            each costs one more point and its Jacobian per target and iteration.
        jacobian: ``"finite-difference"`` or ``"forward"`` (`problem.JACOBIANS`).
        fd_step: finite-difference shift per axis, relative to the search scale (the learned
            coordinates' spread).
    """

    iterations: int = 10
    damping: float = 1e-2
    increase: float = 4.0
    decrease: float = 3.0
    trials: tuple[float, ...] = (1.0,)
    jacobian: str = "finite-difference"
    fd_step: float = 1e-3

    def __post_init__(self) -> None:
        self._lm()  # validates
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {JACOBIANS}, got {self.jacobian!r}")
        if not (
            isinstance(self.fd_step, int | float)
            and 0 < self.fd_step < 1
            and math.isfinite(self.fd_step)
        ):
            raise ValueError(f"fd_step must be a number in (0, 1), got {self.fd_step!r}")

    def _lm(self) -> LevenbergMarquardt:
        return LevenbergMarquardt(
            self.iterations, self.damping, self.increase, self.decrease, tuple(self.trials)
        )

    def run(
        self,
        problem: LatentProblem,
        mu0: torch.Tensor,
        scale: float | torch.Tensor | None = None,
        bounds: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> SearchResult:
        """Refine ``mu0`` (m, rho) for the m targets of ``problem``.

        Args:
            problem: the targets, latent space and run (`LatentProblem`).
            mu0: (m, rho) first guesses.
            scale: latent scale per axis (sets the finite-difference shifts), as for
                `CMAESSearch.run`.
            bounds: optional ``(lower, upper)`` box (each (rho,)): trial points are projected
                into it; every ``mu0`` must lie inside.

        Returns:
            The `SearchResult`: ``candidates`` (iterations, m, 1, rho) are the trial points,
            ``losses`` their eq. (32) losses (m^2), ``sigma_final`` the final damping.
        """
        problem = _check_problem(problem)
        mu0 = _check_points(mu0, "mu0").detach().to(device="cpu", dtype=torch.float64)
        m, rho = mu0.shape
        if m != problem.m or rho != problem.rho:
            raise ValueError(
                f"mu0 has shape {tuple(mu0.shape)}, the problem has {problem.m} targets in "
                f"rho = {problem.rho}"
            )
        stds = _check_scale(scale, rho)
        box = None if bounds is None else _check_bounds(bounds, mu0)
        step = self.fd_step * stds
        upper = None if box is None else box[1]

        def residuals(x):
            index = torch.arange(m).repeat_interleave(x.shape[0] // m)
            return problem.residuals_and_jacobian(x, index, self.jacobian, step, upper)

        res = levenberg_marquardt(residuals, mu0, self._lm(), bounds=box)
        losses = (res.trial_loss * _MM2).unsqueeze(-1)  # (iterations, m, 1), m^2
        return SearchResult(
            w_best=res.x,
            loss_best=res.loss * _MM2,
            mean_final=res.x.clone(),
            sigma_final=res.damping,
            mu0=mu0.clone(),
            candidates=res.trial_x.unsqueeze(2),
            losses=losses,
            evaluations=torch.full((m,), self.iterations, dtype=torch.int64),
        )


@dataclass(frozen=True)
class ZeroShot:
    """No search: every target is reached from its first guess (one rollout per target)."""

    def run(self, problem, mu0: torch.Tensor, scale=None, bounds=None) -> SearchResult:
        """Reach from ``mu0`` (m, rho); ``problem`` is a `LatentProblem` or any ``loss_fn``."""
        mu0 = _check_points(mu0, "mu0").detach().to(device="cpu", dtype=torch.float64)
        m, rho = mu0.shape
        if bounds is not None:
            _check_bounds(bounds, mu0)
        loss = torch.as_tensor(problem(mu0.clone(), torch.arange(m)), dtype=torch.float64)
        if loss.shape != (m,) or not torch.isfinite(loss).all():
            raise ValueError(f"the loss must give {m} finite values, got {tuple(loss.shape)}")
        return SearchResult(
            w_best=mu0.clone(),
            loss_best=loss.clone(),
            mean_final=mu0.clone(),
            sigma_final=torch.zeros(m, dtype=torch.float64),
            mu0=mu0.clone(),
            candidates=mu0[None, :, None, :].clone(),
            losses=loss[None, :, None].clone(),
            evaluations=torch.ones(m, dtype=torch.int64),
        )


SEARCH_METHODS = {"cmaes": CMAESSearch, "gradient": GradientSearch, "zero-shot": ZeroShot}
"""The search methods by name; each has ``run(problem, mu0, scale, bounds) -> SearchResult``."""


def search_method(name: str, **settings):
    """The search method ``name`` (a key of `SEARCH_METHODS`) with ``settings``.

    Settings a method does not have are refused (e.g. ``popsize`` for ``"gradient"``).
    """
    if name not in SEARCH_METHODS:
        raise ValueError(f"method must be one of {tuple(SEARCH_METHODS)}, got {name!r}")
    cls = SEARCH_METHODS[name]
    fields = set(getattr(cls, "__dataclass_fields__", {}))
    unknown = sorted(set(settings) - fields)
    if unknown:
        raise ValueError(
            f"method {name!r} has no setting(s) {unknown}; it takes {sorted(fields) or 'none'}"
        )
    return cls(**settings)
