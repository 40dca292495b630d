"""Gradient search and zero-shot reaches in the latent space.

`GradientSearch` refines the latent coordinates of every new target by Levenberg-Marquardt on the
four residuals of eq. (32) (`neuromotor.optim`, the implementation the execution-network floor
uses too), all targets in one batch: each iteration is one call of
`LatentProblem.residuals_and_jacobian`, which rolls out every target's trial point and its
Jacobian together. `ZeroShot` reaches from the first guess with no search at all.

Between Jacobians. With ``jacobian_every > 1`` (or ``refresh_on_reject``), an iteration without
a fresh Jacobian rolls out only the trial point of each target (1 rollout instead of 1 + rho) and
carries the Jacobian by Broyden's rank-one update (Broyden 1965; Madsen, Nielsen & Tingleff,
*Methods for non-linear least squares problems*, 2004, Sec. 3.4): from the best point ``w_b``
and a trial ``w_t = w_b + dw``,

    J+ = J + ((r(w_t) - r(w_b)) - J dw) dw^T / (dw^T dw),

the smallest change of J that satisfies the secant condition ``J+ dw = r(w_t) - r(w_b)``. It
becomes the trial's Jacobian where the step is accepted and the best point's where it is not (the
secant holds either way), so no rollout is wasted.

Both return a `SearchResult` like `CMAESSearch`, with one "candidate" per target and iteration
(the trial point), so the three methods are interchangeable (`SEARCH_METHODS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..optim import LevenbergMarquardt, _step, levenberg_marquardt
from .problem import JACOBIANS, LatentProblem
from .search import CMAESSearch, SearchResult, _check_bounds, _check_points, _check_scale

__all__ = ["GradientSearch", "ZeroShot", "SEARCH_METHODS", "broyden_update", "search_method"]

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
        jacobian_every: a fresh Jacobian (``jacobian``) at every ``jacobian_every``-th iteration
            (1: every iteration, plain Levenberg-Marquardt); in between, Broyden's update (see
            the module docstring) and one rollout per target.
        refresh_on_reject: with Broyden's update, a target whose last trial was rejected gets a
            fresh Jacobian at its next trial (the update's model failed there).
    """

    iterations: int = 10
    damping: float = 1e-2
    increase: float = 4.0
    decrease: float = 3.0
    trials: tuple[float, ...] = (1.0,)
    jacobian: str = "finite-difference"
    fd_step: float = 1e-3
    jacobian_every: int = 1
    refresh_on_reject: bool = False

    def __post_init__(self) -> None:
        self._lm()  # validates
        k = self.jacobian_every
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"jacobian_every must be an integer >= 1, got {k!r}")
        if not isinstance(self.refresh_on_reject, bool):
            raise ValueError(
                f"refresh_on_reject must be True or False, got {self.refresh_on_reject!r}"
            )
        if self.uses_broyden and len(self.trials) > 1:
            raise ValueError(
                "Broyden's update (jacobian_every > 1 or refresh_on_reject) takes one trial per "
                f"iteration, got trials={self.trials!r}"
            )
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {JACOBIANS}, got {self.jacobian!r}")
        if not (
            isinstance(self.fd_step, int | float)
            and 0 < self.fd_step < 1
            and math.isfinite(self.fd_step)
        ):
            raise ValueError(f"fd_step must be a number in (0, 1), got {self.fd_step!r}")

    @property
    def uses_broyden(self) -> bool:
        """Whether some iterations carry the Jacobian by Broyden's update."""
        return self.jacobian_every > 1 or self.refresh_on_reject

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

        if self.uses_broyden:
            x, loss, trial_x, trial_loss, damping = self._broyden(problem, mu0, step, box)
        else:

            def residuals(x):
                index = torch.arange(m).repeat_interleave(x.shape[0] // m)
                return problem.residuals_and_jacobian(x, index, self.jacobian, step, upper)

            res = levenberg_marquardt(residuals, mu0, self._lm(), bounds=box)
            x, loss, trial_x, trial_loss, damping = (
                res.x, res.loss, res.trial_x, res.trial_loss, res.damping
            )  # fmt: skip
        return SearchResult(
            w_best=x,
            loss_best=loss * _MM2,
            mean_final=x.clone(),
            sigma_final=damping,
            mu0=mu0.clone(),
            candidates=trial_x.unsqueeze(2),
            losses=(trial_loss * _MM2).unsqueeze(-1),  # (iterations, m, 1), m^2
            evaluations=torch.full((m,), self.iterations, dtype=torch.int64),
        )

    def _broyden(self, problem: LatentProblem, mu0, step, box):
        """Levenberg-Marquardt (as `optim.levenberg_marquardt`) with Broyden's update between
        fresh Jacobians; one batched rollout per iteration (trial points, then the shifted rows of
        the targets that get a fresh Jacobian)."""
        m, rho = mu0.shape
        lo, hi = (None, None) if box is None else box
        every = torch.arange(m)
        x = mu0
        r, J = problem.residuals_and_jacobian(x, every, self.jacobian, step, hi)
        best_x, best_r, best_J = x.clone(), r, J
        best_L = (r**2).sum(-1)
        mu = torch.full((m,), float(self.damping), dtype=torch.float64)
        trial_x, trial_L = [x.clone()], [best_L.clone()]
        rejected = torch.zeros(m, dtype=torch.bool)
        for it in range(1, self.iterations):
            x = _step(best_x, best_r, best_J, mu, 0.0, lo, hi)
            fresh = rejected.clone() if self.refresh_on_reject else torch.zeros(m, dtype=torch.bool)
            if it % self.jacobian_every == 0:
                fresh[:] = True
            r, J_new = problem.residuals_and_some_jacobians(
                x, every, fresh, self.jacobian, step, hi
            )  # one rollout: every trial point and the shifted rows of the fresh ones
            J_broyden = broyden_update(best_J, x - best_x, r - best_r)
            L = (r**2).sum(-1)
            accept = L < best_L
            J_trial = torch.where(fresh[:, None, None], J_new, J_broyden)
            best_J = torch.where(accept[:, None, None], J_trial, J_broyden)
            best_x = torch.where(accept[:, None], x, best_x)
            best_r = torch.where(accept[:, None], r, best_r)
            best_L = torch.where(accept, L, best_L)
            mu = torch.where(accept, mu / self.decrease, mu * self.increase)
            rejected = ~accept
            trial_x.append(x.clone())
            trial_L.append(L.clone())
        return best_x, best_L, torch.stack(trial_x), torch.stack(trial_L), mu


def broyden_update(J: torch.Tensor, dx: torch.Tensor, dr: torch.Tensor) -> torch.Tensor:
    """Broyden's rank-one update of Jacobians from a step and the change of the residuals.

    ``J+ = J + (dr - J dx) dx^T / (dx^T dx)``: the smallest change of J (in the Frobenius norm)
    with ``J+ dx = dr`` (the secant condition); ``J+ v = J v`` for every v orthogonal to dx.

    Args:
        J: (B, R, P) Jacobians; dx: (B, P) steps; dr: (B, R) changes of the residuals.

    Returns:
        (B, R, P) the updated Jacobians (unchanged where dx = 0).
    """
    den = (dx**2).sum(-1)
    miss = dr - (J @ dx.unsqueeze(-1)).squeeze(-1)  # (B, R)
    upd = (
        miss[:, :, None] * dx[:, None, :] / den.clamp_min(torch.finfo(dx.dtype).tiny)[:, None, None]
    )
    return torch.where((den > 0)[:, None, None], J + upd, J)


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
