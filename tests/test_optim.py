"""Tests of the shared Levenberg-Marquardt (neuromotor.optim) and of the floor that uses it."""

from __future__ import annotations

import math

import numpy as np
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
    # 7 iterations are needed (measured: 1.7e-9 after 6, 2.8e-11 after 7 and after 25: the
    # resolution of a loss of order 1, which decides whether a trial is an improvement)
    res = levenberg_marquardt(_linear(A, b), torch.zeros(5, 2, dtype=torch.float64),
                              LevenbergMarquardt(iterations=7))  # fmt: skip
    exact = torch.linalg.lstsq(A, b.unsqueeze(-1)).solution.squeeze(-1)
    torch.testing.assert_close(res.x, exact, rtol=0, atol=1e-10)


def test_underdetermined_linear_problems_reach_the_minimum_norm_solution():
    g = torch.Generator().manual_seed(1)
    A = torch.randn(3, 4, 9, generator=g, dtype=torch.float64)  # P = 9 > R = 4: dual form
    b = torch.randn(3, 4, generator=g, dtype=torch.float64)
    # 8 iterations are needed (measured: 1.5e-11 after 6, 5.6e-15 after 7, 2.6e-15 after 8)
    res = levenberg_marquardt(_linear(A, b), torch.zeros(3, 9, dtype=torch.float64),
                              LevenbergMarquardt(iterations=8))  # fmt: skip
    exact = (torch.linalg.pinv(A) @ b.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(res.x, exact, rtol=0, atol=1e-14)
    assert float(res.residuals.abs().max()) < 1e-15  # measured 2.2e-16


@pytest.mark.parametrize(
    ("P", "iterations", "bound"),
    # measured 2.9e-9 after 5 iterations and ever after (P = 2, the loss resolution), 3.9e-14
    # after 10 (P = 9; 3.8e-12 after 7 to 9)
    [(2, 5, 1e-8), (9, 10, 2e-13)],
)
def test_the_penalty_gives_the_ridge_solution(P, iterations, bound):
    g = torch.Generator().manual_seed(2)
    A = torch.randn(2, 4, P, generator=g, dtype=torch.float64)
    b = torch.randn(2, 4, generator=g, dtype=torch.float64)
    lam = 0.3
    opt = LevenbergMarquardt(iterations=iterations)
    res = levenberg_marquardt(_linear(A, b), torch.zeros(2, P, dtype=torch.float64), opt,
                              l2_penalty=lam)  # fmt: skip
    At = A.transpose(-1, -2)
    ridge = torch.linalg.solve(At @ A + lam * torch.eye(P, dtype=A.dtype), At @ b.unsqueeze(-1))
    torch.testing.assert_close(res.x, ridge.squeeze(-1), rtol=0, atol=bound)


def _rosenbrock(x):
    x1, x2 = x[:, 0], x[:, 1]
    r = torch.stack([10 * (x2 - x1**2), 1 - x1], -1)
    J = torch.zeros(x.shape[0], 2, 2, dtype=x.dtype)
    J[:, 0, 0], J[:, 0, 1], J[:, 1, 0] = -20 * x1, 10.0, -1.0
    return r, J


ROSENBROCK_X0 = torch.tensor([[-1.2, 1.0], [2.0, -1.0]], dtype=torch.float64)


def test_rosenbrock_valley_is_solved_and_only_improvements_are_kept():
    # 25 iterations are needed (measured: 3.1e-12 after 24, 1.2e-15 after 25)
    res = levenberg_marquardt(_rosenbrock, ROSENBROCK_X0, LevenbergMarquardt(iterations=25))
    torch.testing.assert_close(res.x, torch.ones(2, 2, dtype=torch.float64), atol=1e-14, rtol=0)
    assert torch.equal(res.loss, res.trial_loss.min(0).values)
    assert res.trial_x.shape == (25, 2, 2) and torch.equal(res.trial_x[0], ROSENBROCK_X0)


@pytest.mark.parametrize(
    ("trials", "iterations"),
    # measured: 3.1e-12 after 23 and 1.2e-15 after 24 iterations; 1.2e-12 after 21, 0 after 22
    [((1.0, 10.0), 24), ((0.1, 1.0, 10.0), 22)],
)
def test_damping_trials_side_by_side_solve_rosenbrock(trials, iterations):
    calls = []

    def fn(x):
        calls.append(x.shape[0])
        return _rosenbrock(x)

    opt = LevenbergMarquardt(iterations=iterations, trials=trials)
    res = levenberg_marquardt(fn, ROSENBROCK_X0, opt)
    torch.testing.assert_close(res.x, torch.ones(2, 2, dtype=torch.float64), atol=1e-14, rtol=0)
    # one call per iteration, every trial in it
    assert calls == [2] + [2 * len(trials)] * (iterations - 1)
    assert bool((res.trial_loss[1:] >= res.loss).all())
    with pytest.raises(ValueError, match="trials"):
        LevenbergMarquardt(trials=())


def _reference_lm(fn, x0, opt: LevenbergMarquardt, lam: float = 0.0):
    """The documented algorithm, one problem at a time in NumPy (primal form, R >= P):
    (trial points, their losses, mu after each iteration, multiplier index kept) per problem."""
    out = []
    for x in x0.numpy():
        mult = np.array(opt.trials)
        mu, best, path = opt.damping, None, ([], [], [], [])

        def evaluate(x):
            r, J = fn(torch.tensor(x)[None])
            r, J = r[0].numpy(), J[0].numpy()
            return r, J, r @ r + lam * x @ x

        def step(x, r, J, mu):
            c = lam + mu * (J**2).sum() / r.size
            return x - np.linalg.solve(J.T @ J + c * np.eye(x.size), J.T @ r + lam * x)

        for it in range(opt.iterations):
            if it == 0:
                r, J, L = evaluate(x)
                k = 0
            else:
                cand = [step(*best[:3], mu * m) for m in mult]
                ev = [evaluate(c) for c in cand]
                k = int(np.argmin([e[2] for e in ev]))
                x, (r, J, L) = cand[k], ev[k]
            if best is None or L < best[3]:
                if it > 0:
                    mu = mu * (mult[k] if len(mult) > 1 else 1.0) / opt.decrease
                best = (x, r, J, L)
            elif it > 0:
                mu = mu * (mult.max() if len(mult) > 1 else 1.0) * opt.increase
            for lst, v in zip(path, (x, L, mu, k), strict=True):
                lst.append(v)
        out.append([np.array(p) for p in path])
    return [np.stack([o[i] for o in out], 1) for i in range(4)]


@pytest.mark.parametrize("trials", [(1.0,), (0.3, 1.0, 5.0)])
def test_the_damping_follows_the_documented_sequence(trials):
    """mu / decrease after an improvement (times the winning multiplier), mu * increase after a
    rejected step (times the largest multiplier), against a one-problem NumPy reference."""
    opt = LevenbergMarquardt(iterations=16, trials=trials)
    seen = []
    res = levenberg_marquardt(
        _rosenbrock, ROSENBROCK_X0, opt, callback=lambda it, best: seen.append(best.damping.clone())
    )
    x, L, mu, k = _reference_lm(_rosenbrock, ROSENBROCK_X0, opt)
    # measured: mu equal to the last bit, trial points 1.3e-13 apart, losses (up to 2.5e3)
    # 2.2e-12 apart
    np.testing.assert_allclose(torch.stack(seen).numpy(), mu, rtol=1e-14, atol=0)
    np.testing.assert_allclose(res.trial_x.numpy(), x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.trial_loss.numpy(), L, rtol=0, atol=1e-11)
    np.testing.assert_allclose(res.damping.numpy(), mu[-1], rtol=1e-14, atol=0)
    # both branches are exercised, and with trials more than one multiplier wins
    ratios = mu[1:] / mu[:-1]
    assert (ratios < 1).any() and (ratios > 1).any()
    if len(trials) > 1:
        assert len(set(k[1:].ravel().tolist())) > 1


@pytest.mark.parametrize("trials", [(1.0,), (0.5, 2.0)])
def test_the_box_holds_every_trial_point(trials):
    b = torch.tensor([[3.0, -3.0]], dtype=torch.float64)

    def fn(x):  # r = x - b, any number of rows (the trials' too)
        return x - b, torch.eye(2, dtype=x.dtype).expand(x.shape[0], 2, 2).clone()

    lo, hi = torch.tensor([-1.0, -1.0]), torch.tensor([1.0, 1.0])
    res = levenberg_marquardt(fn, torch.zeros(1, 2, dtype=torch.float64),
                              LevenbergMarquardt(iterations=2, trials=trials),
                              bounds=(lo, hi))  # fmt: skip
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
