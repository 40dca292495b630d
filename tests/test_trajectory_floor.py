"""The floor under trajectory costs: Levenberg-Marquardt with R residuals and the effort term."""

from __future__ import annotations

import pytest
import torch

from neuromotor import optim
from neuromotor.analysis.floor import LevenbergMarquardt, optimize_initial_states, resting_state
from neuromotor.analysis.trajectory_floor import (
    TrajectoryLM,
    _linearize,
    _step,
    _terms,
    trajectory_floor,
)
from neuromotor.networks import ExecutionRNN
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask
from neuromotor.trajectory import TrajectoryCost

F64 = torch.float64
STEPS = 60  # a short execution keeps the test fast


@pytest.fixture(scope="module")
def arm64() -> Arm:
    return Arm().double()


def _reacher(arm, cost=None):
    task = CenterOutTask(arm.kinematics, radius_m=0.03, trajectory=cost)
    return Reacher(task, ExecutionRNN(generator=0, dtype=F64), arm, STEPS)


def test_without_costs_it_is_the_eq32_floor(arm64):
    r = _reacher(arm64)
    targets = r.task.targets(dtype=F64)[:2]
    ours = trajectory_floor(r, targets, TrajectoryLM(iterations=4))
    ref = optimize_initial_states(r, targets, LevenbergMarquardt(iterations=4))
    assert ours["residuals_per_target"] == 4 and ours["trajectory_loss"] is None
    got = torch.tensor([c[1] for c in ours["curve"]], dtype=F64)
    want = torch.tensor([c[0] for c in ref.curve], dtype=F64)
    # measured 0 and 0: the same arithmetic (float64)
    torch.testing.assert_close(got, want, rtol=1e-13, atol=0)
    torch.testing.assert_close(torch.tensor(ours["x0"], dtype=F64), ref.x_e0, rtol=0, atol=1e-13)


def test_with_costs_the_loss_falls_and_is_the_tasks(arm64):
    cost = TrajectoryCost(tracking=1.0, duration_s=0.04, onset_s=0.01, effort_m2=1e-5)
    r = _reacher(arm64, cost)
    targets = r.task.targets(dtype=F64)[:2]
    res = trajectory_floor(r, targets, TrajectoryLM(iterations=5))
    loss = [c[2] for c in res["curve"]]
    assert loss[-1] < 0.5 * loss[0]
    # residuals: 4 of eq. (32) and 2 per hand sample after the start (every 10 steps)
    assert res["residuals_per_target"] == 4 + 2 * (STEPS // 10)
    x0 = torch.tensor(res["x0"], dtype=F64)
    with torch.no_grad():
        o = r.outcome(x0, targets)
    # measured 0 and 2.2e-16: the curve's last loss is the reported reaches' (no penalty)
    assert torch.allclose(o.loss, torch.tensor(res["loss"], dtype=F64), rtol=1e-14, atol=0)
    assert res["curve"][-1][2] == pytest.approx(float(o.loss.mean()), rel=1e-13)
    assert set(res["measures"]) >= {"linearity", "speed_profile_r2", "speed_peaks"}


def test_bad_arguments(arm64):
    r = _reacher(arm64)
    targets = r.task.targets(dtype=F64)[:2]
    with pytest.raises(ValueError, match="optimizer must be a TrajectoryLM"):
        trajectory_floor(r, targets, LevenbergMarquardt())
    with pytest.raises(ValueError, match="initial_states must have shape"):
        trajectory_floor(r, targets, initial_states=torch.zeros(3, 200, dtype=F64))
    with pytest.raises(ValueError, match="iterations must be"):
        TrajectoryLM(iterations=0)


COST = TrajectoryCost(tracking=1.0, duration_s=0.04, onset_s=0.01, effort_m2=1e-2)
R16 = 4 + 2 * (STEPS // 10)  # residuals per target with COST


def _start(r, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = resting_state(r.exec_net).expand(2, -1)
    return x + 0.1 * torch.randn(2, x.shape[1], generator=g, dtype=F64)


def test_jacobian_and_effort_gradient_match_central_differences(arm64):
    """J d and grad(E) . d along random directions d against central differences of the
    residuals and of the effort term (float64, eps = 1e-6: the plant's kinks make larger
    shifts first order, 1.4e-3 at 1e-4)."""
    r = _reacher(arm64, COST)
    targets = r.task.targets(dtype=F64)[:2]
    x = _start(r)
    res, E, J, gE = _linearize(r, x, targets, R16)
    assert J.shape == (2, R16, 200) and gE.shape == (2, 200)
    g = torch.Generator().manual_seed(1)
    d = torch.randn(3, 2, 200, generator=g, dtype=F64)
    eps = 1e-6
    shifted = torch.cat([x + eps * d[i] for i in range(3)] + [x - eps * d[i] for i in range(3)])
    with torch.no_grad():
        rho, effort = _terms(r, shifted, targets.repeat(6, 1))
        res0, E0 = _terms(r, x, targets)
    # the batch of R + 1 copies rounds differently: measured 5.7e-14 mm on residuals of ~50 mm
    torch.testing.assert_close(res, res0, rtol=0, atol=1e-12)
    torch.testing.assert_close(E, E0, rtol=1e-13, atol=0)
    rho, effort = rho.reshape(2, 3, 2, R16), effort.reshape(2, 3, 2)
    fd_J = (rho[0] - rho[1]) / (2 * eps)
    fd_E = (effort[0] - effort[1]) / (2 * eps)
    Jd = torch.einsum("krn,ikn->ikr", J, d)
    gd = torch.einsum("kn,ikn->ik", gE, d)
    # measured 9.3e-10 (J, relative to its largest entry) and 3.3e-10 (grad E, relative)
    assert float((fd_J - Jd).abs().max() / Jd.abs().max()) < 3e-9
    assert float(((fd_E - gd).abs() / gd.abs()).max()) < 2e-9
    assert bool((E > 0).all())


@pytest.mark.parametrize("mu", [1e-2, 1.0])
def test_the_step_is_damped_gauss_newton_on_the_whole_loss(arm64, mu):
    """The step against the primal N x N system with the gradient of the whole loss
    ``||rho||^2 + E + lambda ||x||^2`` from autograd (not from the residual trick): the effort
    term enters through grad(E) / 2, with its sign."""
    r = _reacher(arm64, COST)
    targets = r.task.targets(dtype=F64)[:2]
    x = _start(r)
    res, _, J, gE = _linearize(r, x, targets, R16)
    lam = 0.01
    xx = x.clone().requires_grad_(True)
    rho, E = _terms(r, xx, targets)
    (grad,) = torch.autograd.grad(((rho**2).sum(-1) + E + lam * (xx**2).sum(-1)).sum(), xx)
    mus = torch.full((2,), mu, dtype=F64)
    c = lam + mus * (J**2).sum((1, 2)) / R16
    A = J.transpose(1, 2) @ J + c[:, None, None] * torch.eye(200, dtype=F64)
    want = -torch.linalg.solve(A, grad / 2)
    got = _step(x, res, J, gE, mus, lam) - x
    # measured 3.4e-14 (mu = 1e-2) and 1.8e-15 (mu = 1) of the largest step component
    assert float((got - want).abs().max() / want.abs().max()) < 2e-13
    assert float((gE / 2).norm()) > 0.1 * float(grad.norm())  # 0.24: the effort term matters


def test_without_effort_it_is_levenberg_marquardt_on_the_trajectory_residuals(arm64):
    """Tracking costs, no effort: the floor is `optim.levenberg_marquardt` on its R residuals."""
    cost = TrajectoryCost(tracking=1.0, duration_s=0.04, onset_s=0.01)
    r = _reacher(arm64, cost)
    targets = r.task.targets(dtype=F64)[:2]
    x0 = _start(r)
    ours = trajectory_floor(r, targets, TrajectoryLM(iterations=4), initial_states=x0)

    def fn(x):
        res, _, J, _ = _linearize(r, x, targets, R16)
        return res, J

    ref = optim.levenberg_marquardt(fn, x0, optim.LevenbergMarquardt(iterations=4),
                                    l2_penalty=TrajectoryLM().l2_penalty_mm2)  # fmt: skip
    # measured 0: the same arithmetic
    torch.testing.assert_close(torch.tensor(ours["x0"], dtype=F64), ref.x, rtol=0, atol=1e-12)
    lam = TrajectoryLM().l2_penalty_mm2
    want = float(((ref.loss - lam * (ref.x**2).sum(-1)) * 1e-6).mean())  # m^2, no penalty
    assert ours["curve"][-1][2] == pytest.approx(want, rel=1e-12)


def _reference_floor(r, targets, x, opt: TrajectoryLM):
    """The documented loop: keep the best point and its linearization, step from it; the
    points, losses and acceptances of every iteration."""
    lam, best, path = opt.l2_penalty_mm2, None, []
    mu = torch.full((x.shape[0],), opt.damping, dtype=F64)
    for it in range(opt.iterations):
        res, E, J, gE = _linearize(r, x, targets, R16)
        L = (res**2).sum(-1) + E + lam * (x**2).sum(-1)
        accept = torch.ones_like(L, dtype=torch.bool) if best is None else L < best[-1]
        new = (x, res, J, gE, L)
        if best is None:
            best = new
        else:
            keep = [accept.reshape(-1, *[1] * (a.ndim - 1)) for a in new]
            best = tuple(torch.where(k, a, b) for k, a, b in zip(keep, new, best, strict=True))
        if it > 0:
            mu = torch.where(accept, mu / opt.decrease, mu * opt.increase)
        path.append((x, L, accept))
        x = _step(*best[:4], mu, lam)
    return best[0], path


def test_steps_are_taken_from_the_best_point_with_its_effort_gradient(arm64):
    """With this effort weight the steps of iterations 1 and 2 overshoot and are rejected: the
    next step starts again from the best point, with that point's Jacobian and effort gradient."""
    r = _reacher(arm64, COST)
    targets = r.task.targets(dtype=F64)[:2]
    x0 = _start(r)
    opt = TrajectoryLM(iterations=4, damping=1e-1)
    ours = trajectory_floor(r, targets, opt, initial_states=x0)
    x_ref, path = _reference_floor(r, targets, x0, opt)
    accepted = torch.stack([a for _, _, a in path[1:]])
    assert bool((~accepted).any()) and bool(accepted.any())  # both branches
    # measured 0: the same arithmetic
    torch.testing.assert_close(torch.tensor(ours["x0"], dtype=F64), x_ref, rtol=0, atol=1e-12)
