"""Tests of the shared Levenberg-Marquardt (neuromotor.optim) and of the floor that uses it."""

from __future__ import annotations

import math

import pytest
import torch

from neuromotor.analysis import floor
from neuromotor.analysis.floor import optimize_initial_states
from neuromotor.networks import ExecutionInit, ExecutionRNN
from neuromotor.optim import LevenbergMarquardt, levenberg_marquardt
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask


def _linear(A: torch.Tensor, b: torch.Tensor):
    """Residuals r = A x - b for a batch: A (B, R, P), b (B, R)."""

    def fn(x):
        return (A @ x.unsqueeze(-1)).squeeze(-1) - b, A.clone()

    return fn


def test_overdetermined_linear_problems_reach_their_least_squares_solutions():
    g = torch.Generator().manual_seed(0)
    A = torch.randn(5, 4, 2, generator=g, dtype=torch.float64)  # P = 2 <= R = 4: primal form
    b = torch.randn(5, 4, generator=g, dtype=torch.float64)
    res = levenberg_marquardt(_linear(A, b), torch.zeros(5, 2, dtype=torch.float64),
                              LevenbergMarquardt(iterations=25))  # fmt: skip
    exact = torch.linalg.lstsq(A, b.unsqueeze(-1)).solution.squeeze(-1)
    torch.testing.assert_close(res.x, exact, rtol=1e-9, atol=1e-9)


def test_underdetermined_linear_problems_reach_the_minimum_norm_solution():
    g = torch.Generator().manual_seed(1)
    A = torch.randn(3, 4, 9, generator=g, dtype=torch.float64)  # P = 9 > R = 4: dual form
    b = torch.randn(3, 4, generator=g, dtype=torch.float64)
    res = levenberg_marquardt(_linear(A, b), torch.zeros(3, 9, dtype=torch.float64),
                              LevenbergMarquardt(iterations=12))  # fmt: skip
    exact = (torch.linalg.pinv(A) @ b.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(res.x, exact, rtol=1e-6, atol=1e-6)
    assert float(res.residuals.abs().max()) < 1e-6


@pytest.mark.parametrize("P", [2, 9])
def test_the_penalty_gives_the_ridge_solution(P):
    g = torch.Generator().manual_seed(2)
    A = torch.randn(2, 4, P, generator=g, dtype=torch.float64)
    b = torch.randn(2, 4, generator=g, dtype=torch.float64)
    lam = 0.3
    res = levenberg_marquardt(_linear(A, b), torch.zeros(2, P, dtype=torch.float64),
                              LevenbergMarquardt(iterations=40), l2_penalty=lam)  # fmt: skip
    At = A.transpose(-1, -2)
    ridge = torch.linalg.solve(At @ A + lam * torch.eye(P, dtype=A.dtype), At @ b.unsqueeze(-1))
    torch.testing.assert_close(res.x, ridge.squeeze(-1), rtol=1e-7, atol=1e-9)


def test_rosenbrock_valley_is_solved_and_only_improvements_are_kept():
    def fn(x):
        x1, x2 = x[:, 0], x[:, 1]
        r = torch.stack([10 * (x2 - x1**2), 1 - x1], -1)
        J = torch.zeros(x.shape[0], 2, 2, dtype=x.dtype)
        J[:, 0, 0], J[:, 0, 1], J[:, 1, 0] = -20 * x1, 10.0, -1.0
        return r, J

    x0 = torch.tensor([[-1.2, 1.0], [2.0, -1.0]], dtype=torch.float64)
    res = levenberg_marquardt(fn, x0, LevenbergMarquardt(iterations=60))
    torch.testing.assert_close(res.x, torch.ones(2, 2, dtype=torch.float64), atol=1e-8, rtol=0)
    best = torch.cummin(res.trial_loss, 0).values
    assert torch.equal(res.loss, best[-1])
    assert res.trial_x.shape == (60, 2, 2) and torch.equal(res.trial_x[0], x0)


@pytest.mark.parametrize("trials", [(1.0, 10.0), (0.1, 1.0, 10.0)])
def test_damping_trials_side_by_side_solve_rosenbrock(trials):
    calls = []

    def fn(x):
        calls.append(x.shape[0])
        x1, x2 = x[:, 0], x[:, 1]
        r = torch.stack([10 * (x2 - x1**2), 1 - x1], -1)
        J = torch.zeros(x.shape[0], 2, 2, dtype=x.dtype)
        J[:, 0, 0], J[:, 0, 1], J[:, 1, 0] = -20 * x1, 10.0, -1.0
        return r, J

    x0 = torch.tensor([[-1.2, 1.0], [2.0, -1.0]], dtype=torch.float64)
    res = levenberg_marquardt(fn, x0, LevenbergMarquardt(iterations=40, trials=trials))
    torch.testing.assert_close(res.x, torch.ones(2, 2, dtype=torch.float64), atol=1e-8, rtol=0)
    assert calls == [2] + [2 * len(trials)] * 39  # one call per iteration, every trial in it
    assert bool((res.trial_loss[1:] >= res.loss).all())
    with pytest.raises(ValueError, match="trials"):
        LevenbergMarquardt(trials=())


def test_the_box_holds_every_trial_point():
    A = torch.eye(2, dtype=torch.float64).expand(1, 2, 2)
    b = torch.tensor([[3.0, -3.0]], dtype=torch.float64)
    lo, hi = torch.tensor([-1.0, -1.0]), torch.tensor([1.0, 1.0])
    res = levenberg_marquardt(_linear(A, b), torch.zeros(1, 2, dtype=torch.float64),
                              LevenbergMarquardt(iterations=8), bounds=(lo, hi))  # fmt: skip
    assert bool((res.trial_x >= -1).all() and (res.trial_x <= 1).all())
    torch.testing.assert_close(res.x, torch.tensor([[1.0, -1.0]], dtype=torch.float64))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"iterations": 0}, "iterations"),
        ({"damping": 0.0}, "damping"),
        ({"increase": 1.0}, "increase"),
        ({"decrease": math.nan}, "decrease"),
    ],
)
def test_bad_settings_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LevenbergMarquardt(**kwargs)


def test_bad_residuals_raise():
    x0 = torch.zeros(2, 3)
    with pytest.raises(ValueError, match="shape"):
        levenberg_marquardt(lambda x: (torch.zeros(2, 4), torch.zeros(2, 4, 2)), x0)
    with pytest.raises(ValueError, match="non-finite"):
        levenberg_marquardt(lambda x: (torch.full((2, 4), math.nan), torch.zeros(2, 4, 3)), x0)
    with pytest.raises(ValueError, match="l2_penalty"):
        levenberg_marquardt(lambda x: (torch.zeros(2, 4), torch.zeros(2, 4, 3)), x0, l2_penalty=-1)


# --------------------------------------------------------------------------- the floor
def _floor_lm_before_sharing(reacher, targets, x, opt, lam):
    """The floor's own Levenberg-Marquardt as it was before `neuromotor.optim` (reference)."""
    B = x.shape[0]
    eye4 = torch.eye(4, dtype=x.dtype, device=x.device)
    targets4 = targets.repeat(4, 1)
    best_x = best_r = best_J = None
    best_L = torch.full((B,), math.inf, dtype=x.dtype, device=x.device)
    mu = torch.full((B,), opt.damping, dtype=x.dtype, device=x.device)
    for it in range(opt.iterations):
        xr = x.detach().repeat(4, 1).requires_grad_(True)
        rho = floor._residuals(reacher, xr, targets4)
        picked = torch.stack([rho[c * B : (c + 1) * B, c] for c in range(4)], -1)
        (grad,) = torch.autograd.grad(picked.sum(), xr)
        with torch.no_grad():
            Jac = torch.stack([grad[c * B : (c + 1) * B] for c in range(4)], -2)
            r = rho[:B]
            L = (r**2).sum(-1) + lam * (x**2).sum(-1)
            accept = L < best_L
            if best_x is None:
                best_x, best_r, best_J = x.clone(), r.clone(), Jac.clone()
            best_x = torch.where(accept[:, None], x, best_x)
            best_r = torch.where(accept[:, None], r, best_r)
            best_J = torch.where(accept[:, None, None], Jac, best_J)
            best_L = torch.where(accept, L, best_L)
            if it > 0:
                mu = torch.where(accept, mu / opt.decrease, mu * opt.increase)
            g = (best_J.transpose(-1, -2) @ best_r.unsqueeze(-1)).squeeze(-1) + lam * best_x
            c = lam + mu * (best_J**2).sum((-1, -2)) / 4
            c = torch.clamp(c, min=torch.finfo(x.dtype).tiny)
            JJt = best_J @ best_J.transpose(-1, -2)
            sol = torch.linalg.solve(JJt + c[:, None, None] * eye4, best_J @ g.unsqueeze(-1))
            dx = -(g - (best_J.transpose(-1, -2) @ sol).squeeze(-1)) / c[:, None]
            x = best_x + dx
    return best_x, best_r, best_J


def test_the_floor_gives_the_same_numbers_as_its_own_levenberg_marquardt_did():
    arm = Arm()
    task = CenterOutTask(arm.kinematics)
    reacher = Reacher(task, ExecutionRNN(ExecutionInit.default(), generator=0), arm, 40)
    targets = task.circle(torch.tensor([0.0, 2.0], dtype=torch.float64), 0.01).float()
    opt = LevenbergMarquardt(iterations=4)
    x0 = floor.resting_state(reacher.exec_net).expand(2, -1).clone()
    x0 = x0 + 0.05 * torch.randn(2, x0.shape[1], generator=torch.Generator().manual_seed(3))
    before = _floor_lm_before_sharing(reacher, targets, x0.clone(), opt, 0.01)
    after = floor._levenberg_marquardt(reacher, targets, x0.clone(), opt, 0.01, None, [])
    for a, b in zip(before, after, strict=True):
        assert torch.equal(a, b)
    res = optimize_initial_states(reacher, targets, opt, initial_states=x0)
    assert torch.equal(res.x_e0, before[0])
