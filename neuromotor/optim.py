"""Levenberg-Marquardt for batches of small least-squares problems (one per row).

Both the execution-network floor (``analysis.floor``: N = 200 unknowns per target) and the
gradient search of the latent space (``generalization.gradient``: rho = 1..7 unknowns per target)
minimize a sum of squared residuals of eq. (32), one independent problem per target, all targets
in one batch. This module holds the one implementation they share.

For a batch of B problems with P unknowns ``x`` and R residuals ``r(x)`` each, Jacobian
``J = dr/dx`` (B, R, P), and an optional L2 penalty ``lambda ||x||^2``, every iteration

1. evaluates ``r`` and ``J`` at the current trial point (one call of the caller's function, which
   batches all B problems, e.g. one rollout);
2. accepts the trial where the penalized loss ``L = ||r||^2 + lambda ||x||^2`` is lower than the
   best so far (per problem) and divides the damping ``mu`` by ``decrease``, otherwise keeps the
   best point and multiplies ``mu`` by ``increase`` (not at the first iteration);
3. solves the damped Gauss-Newton system at the best point,
   ``(J^T J + c I) dx = -(J^T r + lambda x)`` with ``c = lambda + mu trace(J^T J) / R``,
   and sets the next trial point ``x_best + dx`` (projected into a box if one is given).

The system is solved in whichever form is smaller: directly (P x P) when ``P <= R``, in its dual
(R x R) form via ``dx = -(g - J^T (J J^T + c I)^{-1} J g) / c`` when ``P > R`` (the damped
minimum-norm step). The dual form divides by ``c``, which loses precision once the damping is
small, so it is used only when the primal system is the larger one.

``iterations`` counts evaluations of ``r`` and ``J``: the step computed after the last one is not
taken.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

__all__ = ["LevenbergMarquardt", "LMResult", "levenberg_marquardt"]


@dataclass(frozen=True)
class LevenbergMarquardt:
    """Settings of `levenberg_marquardt` (damped Gauss-Newton with an adaptive damping).

    Attributes:
        iterations: evaluations of the residuals and their Jacobian (>= 1); each is one call of
            the caller's batched function.
        damping: initial ``mu``, relative to ``trace(J^T J) / R`` (> 0).
        increase: factor on ``mu`` after a rejected step (> 1).
        decrease: divisor of ``mu`` after an accepted step (> 1).
        trials: damping multipliers tried side by side from the second iteration on: each
            iteration evaluates one trial point per multiplier (``mu * trials[k]``) in the same
            call and keeps the best; ``(1.0,)`` (the default) is plain Levenberg-Marquardt.
    """

    iterations: int = 30
    damping: float = 1e-2
    increase: float = 4.0
    decrease: float = 3.0
    trials: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        it = self.iterations
        if isinstance(it, bool) or not isinstance(it, int) or it < 1:
            raise ValueError(f"iterations must be a positive integer, got {it!r}")
        if not (
            isinstance(self.damping, int | float)
            and self.damping > 0
            and math.isfinite(self.damping)
        ):
            raise ValueError(f"damping must be positive, got {self.damping!r}")
        for name in ("increase", "decrease"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 1 and math.isfinite(v)):
                raise ValueError(f"{name} must be > 1, got {v!r}")
        t = self.trials
        if (
            not isinstance(t, tuple)
            or not t
            or not all(isinstance(v, int | float) and 0 < v < math.inf for v in t)
        ):
            raise ValueError(f"trials must be a non-empty tuple of numbers > 0, got {t!r}")


@dataclass(frozen=True, eq=False)
class LMResult:
    """The best point of every problem and the path to it.

    Attributes:
        x: (B, P) best point found (lowest penalized loss among the evaluated ones).
        residuals: (B, R) residuals there.
        jacobian: (B, R, P) their Jacobian there.
        loss: (B,) penalized loss ``||r||^2 + lambda ||x||^2`` there.
        trial_x: (iterations, B, P) every evaluated point, in order.
        trial_loss: (iterations, B) the penalized loss of every evaluated point.
        damping: (B,) the final ``mu``.
    """

    x: torch.Tensor
    residuals: torch.Tensor
    jacobian: torch.Tensor
    loss: torch.Tensor
    trial_x: torch.Tensor
    trial_loss: torch.Tensor
    damping: torch.Tensor


ResidualFn = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def levenberg_marquardt(
    residuals: ResidualFn,
    x0: torch.Tensor,
    options: LevenbergMarquardt | None = None,
    *,
    l2_penalty: float = 0.0,
    bounds: tuple[torch.Tensor, torch.Tensor] | None = None,
    callback: Callable[[int, LMResult], None] | None = None,
) -> LMResult:
    """Minimize ``||r(x)||^2 + l2_penalty ||x||^2`` for a batch of independent problems.

    Args:
        residuals: ``residuals(x) -> (r, J)`` with x (B, P), r (B, R) and J (B, R, P), all B
            problems in one call; r and J need no gradient history (they are used as values).
        x0: (B, P) starting points (the first trial).
        options: the settings (``LevenbergMarquardt()`` if None).
        l2_penalty: lambda of the penalty, in the units of ``r**2`` per unit of ``x**2``, >= 0.
        bounds: optional ``(lower, upper)``, each broadcastable to (B, P): every trial point is
            projected into this box (``x0`` must lie in it).
        callback: called after every iteration as ``callback(iteration, best_so_far)`` (the
            ``trial_*`` fields hold the iterations so far).

    Returns:
        The `LMResult`.

    Raises:
        ValueError: a malformed ``x0``, a negative penalty, or residuals of the wrong shape or
            with non-finite values.
    """
    opt = LevenbergMarquardt() if options is None else options
    if not isinstance(opt, LevenbergMarquardt):
        raise ValueError(f"options must be a LevenbergMarquardt, got {type(opt).__name__}")
    if not torch.is_tensor(x0) or x0.ndim != 2 or not torch.is_floating_point(x0):
        got = tuple(x0.shape) if torch.is_tensor(x0) else type(x0).__name__
        raise ValueError(f"x0 must be a floating-point tensor of shape (B, P), got {got}")
    lam = float(l2_penalty)
    if not (lam >= 0 and math.isfinite(lam)):
        raise ValueError(f"l2_penalty must be a finite number >= 0, got {l2_penalty!r}")
    lo = hi = None
    if bounds is not None:
        lo, hi = (torch.as_tensor(b, dtype=x0.dtype, device=x0.device) for b in bounds)
    x = x0.detach()
    if len(opt.trials) > 1:
        return _with_trials(residuals, x, opt, lam, lo, hi, callback)
    B, P = x.shape
    best_x = best_r = best_J = None
    best_L = torch.full((B,), math.inf, dtype=x.dtype, device=x.device)
    mu = torch.full((B,), opt.damping, dtype=x.dtype, device=x.device)
    trial_x, trial_L = [], []
    for it in range(opt.iterations):
        r, J = residuals(x)
        R = _check_residuals(r, J, B, P, it)
        with torch.no_grad():
            eye = torch.eye(R if P > R else P, dtype=x.dtype, device=x.device)
            L = (r**2).sum(-1) + lam * (x**2).sum(-1)  # penalized loss
            accept = L < best_L
            if best_x is None:
                best_x, best_r, best_J = x.clone(), r.clone(), J.clone()
            best_x = torch.where(accept[:, None], x, best_x)
            best_r = torch.where(accept[:, None], r, best_r)
            best_J = torch.where(accept[:, None, None], J, best_J)
            best_L = torch.where(accept, L, best_L)
            if it > 0:
                mu = torch.where(accept, mu / opt.decrease, mu * opt.increase)
            trial_x.append(x.clone())
            trial_L.append(L.clone())
            # (J^T J + c I) dx = -g with c = lam + mu trace(J^T J) / R
            g = (best_J.transpose(-1, -2) @ best_r.unsqueeze(-1)).squeeze(-1) + lam * best_x
            c = lam + mu * (best_J**2).sum((-1, -2)) / R
            c = torch.clamp(c, min=torch.finfo(x.dtype).tiny)
            if P > R:  # the R x R dual form: the damped minimum-norm step
                JJt = best_J @ best_J.transpose(-1, -2)
                sol = torch.linalg.solve(JJt + c[:, None, None] * eye, best_J @ g.unsqueeze(-1))
                dx = -(g - (best_J.transpose(-1, -2) @ sol).squeeze(-1)) / c[:, None]
            else:
                JtJ = best_J.transpose(-1, -2) @ best_J
                dx = -torch.linalg.solve(JtJ + c[:, None, None] * eye, g.unsqueeze(-1)).squeeze(-1)
            x = best_x + dx
            if lo is not None:
                x = torch.minimum(torch.maximum(x, lo), hi)
        if callback is not None:
            callback(it, _result(best_x, best_r, best_J, best_L, trial_x, trial_L, mu))
    return _result(best_x, best_r, best_J, best_L, trial_x, trial_L, mu)


def _step(best_x, best_r, best_J, mu, lam, lo, hi):
    """The damped Gauss-Newton trial point from the best point (as in the plain loop)."""
    B, R, P = best_J.shape
    eye = torch.eye(R if P > R else P, dtype=best_x.dtype, device=best_x.device)
    g = (best_J.transpose(-1, -2) @ best_r.unsqueeze(-1)).squeeze(-1) + lam * best_x
    c = lam + mu * (best_J**2).sum((-1, -2)) / R
    c = torch.clamp(c, min=torch.finfo(best_x.dtype).tiny)
    if P > R:
        JJt = best_J @ best_J.transpose(-1, -2)
        sol = torch.linalg.solve(JJt + c[:, None, None] * eye, best_J @ g.unsqueeze(-1))
        dx = -(g - (best_J.transpose(-1, -2) @ sol).squeeze(-1)) / c[:, None]
    else:
        JtJ = best_J.transpose(-1, -2) @ best_J
        dx = -torch.linalg.solve(JtJ + c[:, None, None] * eye, g.unsqueeze(-1)).squeeze(-1)
    x = best_x + dx
    if lo is not None:
        x = torch.minimum(torch.maximum(x, lo), hi)
    return x


def _with_trials(residuals, x, opt, lam, lo, hi, callback) -> LMResult:
    """Levenberg-Marquardt with several damping values tried per iteration (one call)."""
    B, P = x.shape
    mult = torch.tensor(opt.trials, dtype=x.dtype, device=x.device)
    K = mult.numel()
    r, J = residuals(x)
    R = _check_residuals(r, J, B, P, 0)
    best_x, best_r, best_J = x.clone(), r.clone(), J.clone()
    best_L = (r**2).sum(-1) + lam * (x**2).sum(-1)
    mu = torch.full((B,), opt.damping, dtype=x.dtype, device=x.device)
    trial_x, trial_L = [x.clone()], [best_L.clone()]
    if callback is not None:
        callback(0, _result(best_x, best_r, best_J, best_L, trial_x, trial_L, mu))
    for it in range(1, opt.iterations):
        with torch.no_grad():
            X = torch.stack(
                [_step(best_x, best_r, best_J, mu * mult[k], lam, lo, hi) for k in range(K)], 1
            )  # (B, K, P)
        r, J = residuals(X.reshape(B * K, P))
        _check_residuals(r, J, B * K, P, it)
        with torch.no_grad():
            r, J = r.reshape(B, K, R), J.reshape(B, K, R, P)
            L = (r**2).sum(-1) + lam * (X**2).sum(-1)  # (B, K)
            Lk, k = L.min(dim=1)
            i = torch.arange(B, device=x.device)
            accept = Lk < best_L
            best_x = torch.where(accept[:, None], X[i, k], best_x)
            best_r = torch.where(accept[:, None], r[i, k], best_r)
            best_J = torch.where(accept[:, None, None], J[i, k], best_J)
            best_L = torch.where(accept, Lk, best_L)
            mu = torch.where(accept, mu * mult[k] / opt.decrease, mu * mult.max() * opt.increase)
            trial_x.append(X[i, k].clone())
            trial_L.append(Lk.clone())
        if callback is not None:
            callback(it, _result(best_x, best_r, best_J, best_L, trial_x, trial_L, mu))
    return _result(best_x, best_r, best_J, best_L, trial_x, trial_L, mu)


def _result(x, r, J, L, trial_x, trial_L, mu) -> LMResult:
    return LMResult(
        x=x,
        residuals=r,
        jacobian=J,
        loss=L,
        trial_x=torch.stack(trial_x),
        trial_loss=torch.stack(trial_L),
        damping=mu,
    )


def _check_residuals(r, J, B: int, P: int, it: int) -> int:
    if not (torch.is_tensor(r) and r.ndim == 2 and r.shape[0] == B):
        got = tuple(r.shape) if torch.is_tensor(r) else type(r).__name__
        raise ValueError(f"residuals must return r of shape ({B}, R), got {got}")
    R = r.shape[1]
    if not (torch.is_tensor(J) and J.shape == (B, R, P)):
        got = tuple(J.shape) if torch.is_tensor(J) else type(J).__name__
        raise ValueError(f"residuals must return J of shape ({B}, {R}, {P}), got {got}")
    if not (torch.isfinite(r).all() and torch.isfinite(J).all()):
        raise ValueError(f"non-finite residuals or Jacobian at iteration {it}")
    return R
