"""The latent-space problem (residuals, Jacobians, cost) and the gradient and zero-shot searches."""

from __future__ import annotations

import pytest
import torch

from neuromotor.analysis.floor import resting_state
from neuromotor.generalization import (
    SEARCH_METHODS,
    CMAESSearch,
    GradientSearch,
    LatentProblem,
    LatentSpace,
    ZeroShot,
    search_method,
)
from neuromotor.networks import ExecutionInit, ExecutionRNN
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask

STEPS = 40  # short reaches keep these tests fast


@pytest.fixture(scope="module")
def reacher() -> Reacher:
    arm = Arm()
    exec_net = ExecutionRNN(ExecutionInit.default(), generator=0)
    return Reacher(CenterOutTask(arm.kinematics), exec_net, arm, STEPS)


@pytest.fixture(scope="module")
def latent(reacher) -> LatentSpace:
    g = torch.Generator().manual_seed(0)
    rest = resting_state(reacher.exec_net).double()
    states = rest + 0.5 * torch.randn(8, rest.shape[0], generator=g, dtype=torch.float64)
    return LatentSpace.fit(states, 2)


W_TRUE = torch.tensor([[1.0, -0.5], [-1.5, 0.8], [0.4, 1.2]], dtype=torch.float64)


@pytest.fixture(scope="module")
def targets(reacher, latent) -> torch.Tensor:
    """Where reaches from three latent points (W_TRUE) end: reachable in STEPS steps."""
    w = W_TRUE
    with torch.no_grad():
        p, _ = reacher.final_hand(latent.to(torch.float32).decode(w.float()))
    return p.double()


def test_residuals_square_to_the_tasks_loss(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    W = torch.zeros(3, 2, dtype=torch.float64)
    r = prob.residuals(W, torch.arange(3))
    o = prob.outcome(W, torch.arange(3))
    torch.testing.assert_close(1e-6 * (r**2).sum(-1), o.loss, rtol=1e-5, atol=0)
    torch.testing.assert_close(r[:, :2].norm(dim=-1), o.error_mm, rtol=1e-5, atol=1e-6)


def test_finite_differences_match_forward_mode_autodiff(latent, targets):
    arm = Arm()  # 15-step reaches: forward mode is slow on the CPU
    short = Reacher(CenterOutTask(arm.kinematics),
                    ExecutionRNN(ExecutionInit.default(), generator=0), arm, 15)  # fmt: skip
    prob = LatentProblem(short, latent, targets)
    W = torch.tensor([[0.2, 0.1], [-0.3, 0.5], [0.0, -0.4]], dtype=torch.float64)
    idx = torch.arange(3)
    # shift 1e-2 (the search's default): float32 rounding dominates below it (measured: 0.4% at
    # 1e-2, 2% at 1e-3, 16% at 1e-4), truncation above it (2% at 1e-1)
    r_fd, J_fd = prob.residuals_and_jacobian(W, idx, "finite-difference", 1e-2)
    r_fw, J_fw = prob.residuals_and_jacobian(W, idx, "forward")
    torch.testing.assert_close(r_fd, r_fw, rtol=1e-5, atol=1e-5)
    scale = J_fw.abs().amax(dim=(1, 2), keepdim=True)
    assert float(((J_fd - J_fw).abs() / scale).max()) < 1e-2
    assert J_fw.shape == (3, 4, 2)


def test_rollouts_are_counted_and_batched_per_iteration(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    res = GradientSearch(iterations=3).run(prob, torch.zeros(3, 2, dtype=torch.float64))
    assert prob.calls == [3 * (1 + 2)] * 3  # one call per iteration: every target and shift
    torch.testing.assert_close(prob.rollouts, torch.full((3,), 9.0, dtype=torch.float64))
    assert res.candidates.shape == (3, 3, 1, 2) and res.losses.shape == (3, 3, 1)


def test_gradient_search_lowers_eq_32_and_keeps_the_best(reacher, latent, targets):
    """From 0 it ends below the loss at the points that reach the targets exactly (W_TRUE):
    eq. (32) also prices the final speed, which those points do not minimize."""
    prob = LatentProblem(reacher, latent, targets)
    mu0 = torch.zeros(3, 2, dtype=torch.float64)
    res = GradientSearch(iterations=6).run(prob, mu0)
    curve = res.best_loss_so_far
    assert bool((curve[1:] <= curve[:-1]).all())
    at_true = prob.outcome(W_TRUE, torch.arange(3)).loss
    assert bool((res.loss_best < at_true).all()), (res.loss_best, at_true)
    assert bool((res.loss_best < 0.5 * curve[0]).all())
    o = prob.outcome(res.w_best, torch.arange(3))
    torch.testing.assert_close(o.loss, res.loss_best, rtol=1e-4, atol=0)
    assert torch.equal(res.candidates[0, :, 0], mu0)


def test_gradient_search_stays_in_the_box(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    lo, hi = torch.tensor([-0.2, -0.2]), torch.tensor([0.2, 0.2])
    res = GradientSearch(iterations=3).run(prob, torch.zeros(3, 2), bounds=(lo, hi))
    c = res.candidates.to(torch.float32)
    assert bool((c >= lo).all() and (c <= hi).all())


def test_zero_shot_is_one_rollout_per_target(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    mu0 = torch.tensor([[1.0, -0.5], [0.0, 0.0], [0.4, 1.2]], dtype=torch.float64)
    res = ZeroShot().run(prob, mu0)
    assert prob.calls == [3] and torch.equal(res.w_best, mu0)
    o = prob.outcome(mu0, torch.arange(3))
    assert torch.equal(res.loss_best, o.loss)
    assert float(o.error_mm[0]) < 1e-3 and float(o.error_mm[2]) < 1e-3  # the targets' own points


def test_cmaes_runs_on_the_same_problem(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    res = CMAESSearch(popsize=4, iterations=2).run(prob, torch.zeros(3, 2, dtype=torch.float64))
    assert prob.calls == [12, 12] and res.losses.shape == (2, 3, 4)


def test_methods_are_chosen_by_name():
    assert set(SEARCH_METHODS) == {"cmaes", "gradient", "zero-shot"}
    assert search_method("gradient", iterations=4) == GradientSearch(iterations=4)
    assert search_method("cmaes", popsize=6).popsize == 6
    with pytest.raises(ValueError, match="method must be one of"):
        search_method("newton")
    with pytest.raises(ValueError, match="no setting"):
        search_method("gradient", popsize=10)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"iterations": 0}, "iterations"),
        ({"jacobian": "reverse"}, "jacobian"),
        ({"fd_step": 0.0}, "fd_step"),
        ({"damping": -1.0}, "damping"),
    ],
)
def test_bad_gradient_settings_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GradientSearch(**kwargs)


def test_bad_problem_inputs_raise(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    with pytest.raises(ValueError, match="shape"):
        prob.outcome(torch.zeros(2, 3), torch.arange(2))
    with pytest.raises(ValueError, match="target_index"):
        prob.outcome(torch.zeros(2, 2), torch.tensor([0, 5]))
    with pytest.raises(ValueError, match="non-finite"):
        prob.outcome(torch.full((1, 2), float("nan")), torch.tensor([0]))
    with pytest.raises(ValueError, match="needs a LatentProblem"):
        GradientSearch().run(lambda w, i: w.sum(-1), torch.zeros(3, 2))
    with pytest.raises(ValueError, match="dimension"):
        LatentProblem(reacher, LatentSpace.fit(torch.randn(4, 7, dtype=torch.float64), 2), targets)


def test_searches_run_together_give_what_they_give_alone(reacher, latent, targets):
    from neuromotor.generalization.lockstep import Job, run_together

    g = torch.Generator().manual_seed(4)
    states = latent.decode(torch.randn(8, 2, generator=g, dtype=torch.float64))
    states = states + 0.1 * torch.randn(states.shape, generator=g, dtype=torch.float64)
    other = LatentSpace.fit(states, 3)
    specs = [
        (CMAESSearch(popsize=4, iterations=3, seed=1), latent, torch.zeros(3, 2)),
        (CMAESSearch(popsize=6, iterations=2, seed=2), other, torch.zeros(3, 3)),
    ]
    alone, jobs = [], []
    for search, lat, mu0 in specs:
        alone.append(search.run(LatentProblem(reacher, lat, targets), mu0.double()))
        jobs.append(Job(search, LatentProblem(reacher, lat, targets), mu0.double()))
    together = run_together(jobs, batch_rows=7)
    for a, t, job in zip(alone, together, jobs, strict=True):
        assert torch.equal(a.candidates[0], t.candidates[0])
        torch.testing.assert_close(a.losses[0], t.losses[0], rtol=1e-5, atol=0)
        torch.testing.assert_close(a.loss_best, t.loss_best, rtol=1e-4, atol=0)
        assert job.problem.calls == [job.search.popsize * 3] * job.search.iterations
