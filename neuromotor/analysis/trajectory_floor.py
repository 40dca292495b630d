"""The execution network's floor under trajectory costs: the best reaches any x_e(0) can make.

``neuromotor.analysis.floor`` finds, per target, the initial state ``x_e(0)`` of the fixed
execution network with the smallest loss of eq. (32). With trajectory costs
(``neuromotor.trajectory.TrajectoryCost``) the question is the same with the task's whole loss:
can the network make straight reaches with a bell-shaped speed at all, from any initial state?
No learning rule for the preparation network can do better than this floor, so it is measured
before any training.

The loss is a sum of squared residuals plus the effort term,
``L = ||rho||^2 + E + lambda ||x||^2`` with
``rho = (sqrt(gamma1) (p - p_d), sqrt(gamma2) p_dot, tracking and jerk residuals)`` (R per
target, in mm so that L is in mm^2), so the optimizer is Levenberg-Marquardt (damped
Gauss-Newton) as for eq. (32), generalized to R residuals:

``(J^T J + (lambda + mu s) I) dx = -(J^T rho + grad(E) / 2 + lambda x)``,

with ``J = d rho / d x_e(0)`` (R x N per target) from one backward pass through a batch holding
``R + 1`` copies of every target (copy c carries the gradient of residual c, the last one the
gradient of E), ``s = trace(J^T J) / R``, the damping ``mu`` adapted per target (a step that lowers
L is kept and ``mu`` shrinks, otherwise ``mu`` grows), and the system solved in its R x R dual
form. The effort term enters by its gradient alone (its curvature is left to the damping), which
keeps the method exact for the terms it can write as residuals and convergent for the rest.

The reported reaches come from one noise-free, recorded rollout of the returned states
(``Reacher.outcome`` for the loss, ``analysis.reach`` for the measures).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from ..rollout import Reacher
from ..units import MM
from .floor import resting_state
from .reach import measure_trajectory

__all__ = ["TrajectoryLM", "trajectory_floor"]


@dataclass(frozen=True)
class TrajectoryLM:
    """Levenberg-Marquardt settings of the trajectory floor.

    Attributes:
        iterations: steps; each is one rollout and backward pass of ``(R + 1) K`` episodes.
        damping: initial ``mu``, relative to ``trace(J^T J) / R``.
        increase: factor on ``mu`` after a rejected step (> 1).
        decrease: divisor of ``mu`` after an accepted step (> 1).
        l2_penalty_mm2: lambda of ``lambda ||x_e(0)||^2``, mm^2 per unit^2 (as the eq. (32) floor).
    """

    iterations: int = 40
    damping: float = 1e-2
    increase: float = 4.0
    decrease: float = 3.0
    l2_penalty_mm2: float = 0.01

    def __post_init__(self) -> None:
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int):
            raise ValueError(f"iterations must be a positive integer, got {self.iterations!r}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be a positive integer, got {self.iterations!r}")
        if not (self.damping > 0 and math.isfinite(self.damping)):
            raise ValueError(f"damping must be positive, got {self.damping!r}")
        for name in ("increase", "decrease"):
            if not (getattr(self, name) > 1 and math.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be > 1, got {getattr(self, name)!r}")
        if not (0 <= self.l2_penalty_mm2 < math.inf):
            raise ValueError(f"l2_penalty_mm2 must be >= 0, got {self.l2_penalty_mm2!r}")


def _terms(reacher: Reacher, x: torch.Tensor, targets: torch.Tensor):
    """Residuals (batch, R) in mm and the effort term (batch,) in mm^2."""
    task = reacher.task
    if task.trajectory is None:
        p, v = reacher.final_hand(x)
        res = x.new_zeros(x.shape[0], 0)
        effort = x.new_zeros(x.shape[0])
    else:
        t = reacher.trajectory_terms(x, targets)
        p, v, res, effort = t.hand_pos, t.hand_vel, t.residuals, t.effort
    end = [math.sqrt(task.gamma1) * (p - targets), math.sqrt(task.gamma2_s2) * v]
    return torch.cat([*end, res], -1) / MM, effort / MM**2


def _linearize(reacher: Reacher, x: torch.Tensor, targets: torch.Tensor, R: int):
    """Residuals (K, R) mm, effort (K,) mm^2, Jacobian (K, R, N) and effort gradient (K, N) at x.

    One rollout and backward pass of a batch of ``R + 1`` copies of every target: copy c carries
    the gradient of residual c, the last one the gradient of the effort term.
    """
    K = x.shape[0]
    xr = x.detach().repeat(R + 1, 1).requires_grad_(True)
    rho, effort = _terms(reacher, xr, targets.repeat(R + 1, 1))
    picked = torch.stack([rho[c * K : (c + 1) * K, c] for c in range(R)], -1)
    (grad,) = torch.autograd.grad(picked.sum() + effort[R * K :].sum(), xr)
    with torch.no_grad():
        Jac = torch.stack([grad[c * K : (c + 1) * K] for c in range(R)], -2)  # (K, R, N)
        gE = grad[R * K :]  # gradient of the effort term, mm^2 per unit
        return rho[:K].detach(), effort[:K].detach(), Jac, gE


def _step(best_x, best_r, best_J, best_g, mu, lam: float) -> torch.Tensor:
    """The next trial point: ``(J^T J + c I) dx = -(J^T rho + grad(E) / 2 + lambda x)`` solved in
    its R x R dual form, ``c = lambda + mu trace(J^T J) / R``."""
    R = best_J.shape[1]
    eye = torch.eye(R, dtype=best_x.dtype, device=best_x.device)
    g = (best_J.transpose(-1, -2) @ best_r.unsqueeze(-1)).squeeze(-1)
    g = g + 0.5 * best_g + lam * best_x
    c = lam + mu * (best_J**2).sum((-1, -2)) / R
    c = torch.clamp(c, min=torch.finfo(best_x.dtype).tiny)
    JJt = best_J @ best_J.transpose(-1, -2)
    sol = torch.linalg.solve(JJt + c[:, None, None] * eye, best_J @ g.unsqueeze(-1))
    dx = -(g - (best_J.transpose(-1, -2) @ sol).squeeze(-1)) / c[:, None]
    return best_x + dx


def trajectory_floor(
    reacher: Reacher,
    targets: torch.Tensor,
    optimizer: TrajectoryLM | None = None,
    *,
    initial_states: torch.Tensor | None = None,
    progress: Callable[[int, float, float], None] | None = None,
) -> dict:
    """Optimize one x_e(0) per target under the task's whole loss (JSON-ready result).

    Args:
        reacher: the task (with or without trajectory costs), the fixed execution network and
            the arm.
        targets: (K, 2) targets, m.
        optimizer: ``TrajectoryLM()`` by default.
        initial_states: (K, N) starting states (default: the resting state ``x*`` for all).
        progress: called as ``progress(iteration, mean_error_mm, mean_loss_m2)``.

    Returns:
        dict with ``final_error_mm``, ``final_speed_mps``, ``loss`` (the task's, m^2),
        ``trajectory_loss`` (m^2, None without costs), the per-target ``measures`` and their
        ``summary`` (``analysis.reach``), ``curve`` (``[iteration, mean error mm, mean loss
        m^2]`` of the best states so far), ``iterations``, ``rollouts``, ``wall_time_s``,
        ``x0_norm`` and ``x0`` (K lists of N floats).
    """
    t0 = time.perf_counter()
    opt = TrajectoryLM() if optimizer is None else optimizer
    if not isinstance(opt, TrajectoryLM):
        raise ValueError(f"optimizer must be a TrajectoryLM, got {type(opt).__name__}")
    if not isinstance(reacher, Reacher):
        raise ValueError(f"reacher must be a Reacher, got {type(reacher).__name__}")
    ref = next(reacher.exec_net.buffers())
    if not torch.is_tensor(targets) or targets.ndim != 2 or targets.shape[1] != 2:
        raise ValueError(
            f"targets must have shape (K, 2) in m, got {getattr(targets, 'shape', targets)}"
        )
    targets = targets.to(ref)
    reacher.task.check_reachable(targets.detach().double().cpu())
    K, N = targets.shape[0], reacher.exec_net.n_neurons
    if initial_states is None:
        x = resting_state(reacher.exec_net).expand(K, N).clone()
    else:
        if not torch.is_tensor(initial_states) or initial_states.shape != (K, N):
            raise ValueError(f"initial_states must have shape ({K}, {N})")
        x = initial_states.detach().to(ref).clone()
    lam = opt.l2_penalty_mm2
    with torch.no_grad():
        R = _terms(reacher, x[:1], targets[:1])[0].shape[1]
    best_x = best_r = best_J = best_g = None
    best_L = torch.full((K,), math.inf, dtype=x.dtype, device=x.device)
    mu = torch.full((K,), opt.damping, dtype=x.dtype, device=x.device)
    curve = []
    for it in range(opt.iterations):
        r, E, Jac, gE = _linearize(reacher, x, targets, R)
        with torch.no_grad():
            L = (r**2).sum(-1) + E + lam * (x**2).sum(-1)
            accept = L < best_L
            if best_x is None:
                best_x, best_r, best_J, best_g = x.clone(), r.clone(), Jac.clone(), gE.clone()
            best_x = torch.where(accept[:, None], x, best_x)
            best_r = torch.where(accept[:, None], r, best_r)
            best_J = torch.where(accept[:, None, None], Jac, best_J)
            best_g = torch.where(accept[:, None], gE, best_g)
            best_L = torch.where(accept, L, best_L)
            if it > 0:
                mu = torch.where(accept, mu / opt.decrease, mu * opt.increase)
            x = _step(best_x, best_r, best_J, best_g, mu, lam)
            err = best_r[:, :2].norm(dim=-1) / math.sqrt(reacher.task.gamma1)
            loss_m2 = (best_L - lam * (best_x**2).sum(-1)) * MM**2
            curve.append([it, float(err.mean()), float(loss_m2.mean())])
        if progress is not None:
            progress(it, curve[-1][1], curve[-1][2])
    x_best = best_x.detach()
    with torch.no_grad():
        o = reacher.outcome(x_best, targets)
        reach = reacher.reach(x_best)
    m = measure_trajectory(reach.trajectory, targets, reacher.task.start_hand(dtype=targets.dtype))
    return {
        "target_names": list(reacher.task.target_names)
        if K == reacher.task.n_targets
        else [f"T{i + 1}" for i in range(K)],
        "targets_m": targets.double().tolist(),
        "final_error_mm": o.error_mm.double().tolist(),
        "mean_error_mm": float(o.error_mm.double().mean()),
        "final_speed_mps": o.hand_vel.norm(dim=-1).double().tolist(),
        "loss": o.loss.double().tolist(),
        "mean_loss": float(o.loss.double().mean()),
        "trajectory_loss": None
        if o.trajectory_loss is None
        else o.trajectory_loss.double().tolist(),
        "measures": m.per_reach(),
        "summary": m.summary(),
        "curve": curve,
        "iterations": opt.iterations,
        "residuals_per_target": R,
        "rollouts": opt.iterations * (R + 1) * K + 2 * K,
        "wall_time_s": time.perf_counter() - t0,
        "x0_norm": x_best.double().norm(dim=-1).tolist(),
        "x0": x_best.double().tolist(),
    }
