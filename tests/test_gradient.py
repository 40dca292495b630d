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
from neuromotor.generalization.gradient import broyden_update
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
    # float32 rollouts: measured 1.9e-7 (loss) and 4.7e-8 (error), relative
    torch.testing.assert_close(1e-6 * (r**2).sum(-1), o.loss, rtol=1e-6, atol=0)
    torch.testing.assert_close(r[:, :2].norm(dim=-1), o.error_mm, rtol=3e-7, atol=0)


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


@pytest.fixture(scope="module")
def problem64(latent):
    """A float64 run of 15-step reaches: finite differences limited by truncation alone."""
    arm = Arm().double()
    net = ExecutionRNN(ExecutionInit.default(), generator=0, dtype=torch.float64)
    short = Reacher(CenterOutTask(arm.kinematics), net, arm, 15)
    with torch.no_grad():
        p, _ = short.final_hand(latent.decode(W_TRUE))
    return LatentProblem(short, latent, p)


# rows: inside the box, at its upper face on axis 0, on axis 1, on both (upper = (0.3, 0.5))
W_FACES = torch.tensor([[0.0, -0.4], [0.3, 0.1], [-0.3, 0.5], [0.3, 0.5]], dtype=torch.float64)
UPPER = torch.tensor([0.3, 0.5], dtype=torch.float64)
BACKWARD = torch.tensor([[0, 0], [1, 0], [0, 1], [1, 1]], dtype=torch.bool)  # shifted backwards


def test_every_finite_difference_branch_matches_forward_mode_in_float64(problem64):
    """Forward and backward differences (the box's upper face) against forward-mode autodiff.

    Both are first order: error ~ (h / 2) d2r/dw2, of opposite signs, so their mean is second
    order; a backward shift divided by +h (or not taken) fails by 100 % on its column."""
    prob, idx, h = problem64, torch.tensor([0, 1, 2, 0]), 1e-3
    r_fw, J_fw = prob.residuals_and_jacobian(W_FACES, idx, "forward")
    r_f, J_f = prob.residuals_and_jacobian(W_FACES, idx, "finite-difference", h)
    r_b, J_b = prob.residuals_and_jacobian(W_FACES, idx, "finite-difference", h, UPPER)
    torch.testing.assert_close(r_f, r_fw, rtol=0, atol=1e-12)  # measured 0
    torch.testing.assert_close(r_b, r_fw, rtol=0, atol=1e-12)
    scale = J_fw.abs().amax(dim=(1, 2), keepdim=True)
    err_f = ((J_f - J_fw).abs() / scale).amax(1)  # (rows, axes)
    err_b = ((J_b - J_fw).abs() / scale).amax(1)
    # measured at h = 1e-3: 1.4e-4 to 2.0e-4 on every row and column, either direction
    assert float(err_f.max()) < 4e-4 and float(err_b.max()) < 4e-4
    assert torch.equal(J_b[~BACKWARD[:, None, :].expand_as(J_b)],
                       J_f[~BACKWARD[:, None, :].expand_as(J_f)])  # fmt: skip
    central = ((J_f + J_b) / 2 - J_fw).abs() / scale
    # the backward columns: central differences, measured 6.7e-8
    assert float(central.amax(1)[BACKWARD].max()) < 3e-7
    # every evaluated row lies in the box
    rows = torch.cat([W for _, W, _ in prob._log[-1:]])
    assert bool((rows <= UPPER).all())


def _central_jacobian(prob, W, h=1e-5):
    """Residuals and central-difference Jacobian (every shift forward, then every one back)."""
    idx = torch.arange(W.shape[0])
    r, J_f = prob.residuals_and_jacobian(W, idx, "finite-difference", h)
    _, J_b = prob.residuals_and_jacobian(W, idx, "finite-difference", h, W.min(0).values - 1)
    return r, (J_f + J_b) / 2


def test_gradient_search_ends_at_a_stationary_point():
    """||J^T r|| / (||J|| ||r||) at the returned points, J by central differences (float64).

    The default search (finite differences, 20 iterations) ends within the error of its
    forward-difference Jacobian of a stationary point; the loss there (7 mm-scale residuals) is
    not 0: eq. (32) prices the final speed too."""
    arm = Arm().double()
    net = ExecutionRNN(ExecutionInit.default(), generator=0, dtype=torch.float64)
    reacher = Reacher(CenterOutTask(arm.kinematics), net, arm, STEPS)
    g = torch.Generator().manual_seed(0)
    rest = resting_state(net).double()
    lat = LatentSpace.fit(rest + 0.5 * torch.randn(8, rest.shape[0], generator=g,
                                                   dtype=torch.float64), 2)  # fmt: skip
    with torch.no_grad():
        p, _ = reacher.final_hand(lat.decode(W_TRUE))
    prob = LatentProblem(reacher, lat, p)
    res = GradientSearch(iterations=20).run(prob, torch.zeros(3, 2, dtype=torch.float64))
    r, J = _central_jacobian(prob, res.w_best)
    grad = (J.transpose(1, 2) @ r[..., None])[..., 0]
    ratio = grad.norm(dim=-1) / (J.norm(dim=(1, 2)) * r.norm(dim=-1))
    # measured 1.4e-4, 2.7e-4, 4.7e-5 (the start: 0.35, 0.26, 0.023 after 6 iterations)
    assert float(ratio.max()) < 6e-4, ratio
    torch.testing.assert_close(1e-6 * (r**2).sum(-1), res.loss_best, rtol=1e-12, atol=0)


def test_rollouts_are_counted_and_batched_per_iteration(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    scale = torch.tensor([0.5, 2.0], dtype=torch.float64)
    mu0 = torch.zeros(3, 2, dtype=torch.float64)
    res = GradientSearch(iterations=3, fd_step=1e-2).run(prob, mu0, scale)
    assert prob.calls == [3 * (1 + 2)] * 3  # one call per iteration: every target and shift
    # the first call: the starts, then each start shifted by fd_step * scale along each axis
    _, rows, _ = prob._log[0]
    shifts = (rows[3:] - mu0.repeat_interleave(2, 0)).reshape(3, 2, 2)
    torch.testing.assert_close(shifts, torch.diag(1e-2 * scale).expand(3, 2, 2), rtol=0, atol=0)
    torch.testing.assert_close(prob.rollouts, torch.full((3,), 9.0, dtype=torch.float64))
    assert res.candidates.shape == (3, 3, 1, 2) and res.losses.shape == (3, 3, 1)


def test_gradient_search_lowers_eq_32_and_keeps_the_best(reacher, latent, targets):
    """From 0 it ends below the loss at the points that reach the targets exactly (W_TRUE):
    eq. (32) also prices the final speed, which those points do not minimize."""
    prob = LatentProblem(reacher, latent, targets)
    mu0 = torch.zeros(3, 2, dtype=torch.float64)
    res = GradientSearch(iterations=6).run(prob, mu0)
    at_true = prob.outcome(W_TRUE, torch.arange(3)).loss
    assert bool((res.loss_best < at_true).all()), (res.loss_best, at_true)
    assert bool((res.loss_best < 0.5 * res.losses[0, :, 0]).all())
    start = prob.outcome(mu0, torch.arange(3)).loss  # the losses are eq. (32)'s, in m^2
    torch.testing.assert_close(res.losses[0, :, 0], start, rtol=2e-5, atol=0)  # measured 4.1e-6
    o = prob.outcome(res.w_best, torch.arange(3))
    # float32, another batch size: measured 4.1e-6
    torch.testing.assert_close(o.loss, res.loss_best, rtol=2e-5, atol=0)
    assert torch.equal(res.candidates[0, :, 0], mu0)


def test_gradient_search_stays_in_the_box(reacher, latent, targets):
    """Trial points and finite-difference shifts alike: a start on the upper face is shifted
    backwards (every rolled-out row is checked, not only the trial points)."""
    prob = LatentProblem(reacher, latent, targets)
    lo = torch.tensor([-0.2, -0.2], dtype=torch.float64)
    hi = torch.tensor([0.2, 0.2], dtype=torch.float64)
    mu0 = torch.tensor([[0.2, 0.2], [0.2, 0.0], [0.0, 0.2]], dtype=torch.float64)
    res = GradientSearch(iterations=3).run(prob, mu0, bounds=(lo, hi))
    c = res.candidates
    assert bool((c >= lo).all() and (c <= hi).all())
    rows = torch.cat([W for _, W, _ in prob._log])
    assert rows.shape == (3 * 3 * (1 + 2), 2)
    assert bool((rows >= lo).all() and (rows <= hi).all())


def test_zero_shot_is_one_rollout_per_target(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    mu0 = torch.tensor([[1.0, -0.5], [0.0, 0.0], [0.4, 1.2]], dtype=torch.float64)
    res = ZeroShot().run(prob, mu0)
    assert prob.calls == [3] and torch.equal(res.w_best, mu0)
    o = prob.outcome(mu0, torch.arange(3))
    assert torch.equal(res.loss_best, o.loss)
    # the targets' own points, the same float32 rollout: measured 0
    assert float(o.error_mm[0]) < 1e-4 and float(o.error_mm[2]) < 1e-4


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
        ({"jacobian_every": 0}, "jacobian_every"),
        ({"jacobian_every": 2.0}, "jacobian_every"),
        ({"refresh_on_reject": 1}, "refresh_on_reject"),
        ({"jacobian_every": 3, "trials": (1.0, 0.1)}, "one trial"),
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
    # one thread: how float32 rollouts round in batches of other sizes depends on how MKL splits
    # them over threads (at two threads the losses below differ by 1.2e-5)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _searches_together(reacher, latent, targets)
    finally:
        torch.set_num_threads(threads)


def _searches_together(reacher, latent, targets):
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
        # float32 rollouts in other batches: measured 7.5e-7 and 5.1e-7
        torch.testing.assert_close(a.losses[0], t.losses[0], rtol=4e-6, atol=0)
        torch.testing.assert_close(a.loss_best, t.loss_best, rtol=4e-6, atol=0)
        assert job.problem.calls == [job.search.popsize * 3] * job.search.iterations


def test_broyden_update_meets_the_secant_and_changes_nothing_across_the_step():
    g = torch.Generator().manual_seed(0)
    J = torch.randn(5, 4, 3, generator=g, dtype=torch.float64)
    dx = torch.randn(5, 3, generator=g, dtype=torch.float64)
    dr = torch.randn(5, 4, generator=g, dtype=torch.float64)
    dx[4] = 0.0  # no step: no update
    J1 = broyden_update(J, dx, dr)
    secant = (J1[:4] @ dx[:4, :, None]).squeeze(-1)
    torch.testing.assert_close(secant, dr[:4], rtol=1e-12, atol=1e-12)
    v = torch.linalg.cross(dx[:4], torch.randn(4, 3, generator=g, dtype=torch.float64))
    torch.testing.assert_close(J1[:4] @ v[..., None], J[:4] @ v[..., None], rtol=0, atol=1e-12)
    assert torch.equal(J1[4], J[4])


def test_some_jacobians_are_the_full_ones_of_their_rows_in_one_call(reacher, latent, targets):
    W = torch.tensor([[0.2, 0.1], [-0.3, 0.5], [0.0, -0.4]], dtype=torch.float64)
    idx = torch.arange(3)
    full = LatentProblem(reacher, latent, targets)
    r_all, J_all = full.residuals_and_jacobian(W, idx, "finite-difference", 1e-2)
    part = LatentProblem(reacher, latent, targets)
    fresh = torch.tensor([True, False, True])
    r, J = part.residuals_and_some_jacobians(W, idx, fresh, "finite-difference", 1e-2)
    assert part.calls == [3 + 2 * 2]  # every row, then the shifts of the two fresh ones
    torch.testing.assert_close(part.rollouts, torch.tensor([3.0, 1.0, 3.0], dtype=torch.float64))
    torch.testing.assert_close(r, r_all, rtol=0, atol=0)  # the same rows, the same batch size
    # the shifted rows ran in a batch of 7, not 9: float32 rounding, measured 3.1e-5 relative
    torch.testing.assert_close(J[fresh], J_all[fresh], rtol=1e-4, atol=0)
    assert not J[1].any()
    with pytest.raises(ValueError, match="fresh"):
        part.residuals_and_some_jacobians(W, idx, torch.tensor([True, False]))


def test_broyden_search_costs_one_rollout_per_iteration_between_jacobians(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    mu0 = torch.zeros(3, 2, dtype=torch.float64)
    res = GradientSearch(iterations=6, jacobian_every=3).run(prob, mu0)
    # iterations 0 and 3 take finite differences (1 + rho rows per target), the others 1 row
    assert prob.calls == [9, 3, 3, 9, 3, 3]
    torch.testing.assert_close(prob.rollouts, torch.full((3,), 10.0, dtype=torch.float64))
    best = res.losses[:, :, 0].cummin(dim=0).values[-1]
    torch.testing.assert_close(res.loss_best, best, rtol=0, atol=0)  # the best trial is kept
    assert bool((res.loss_best < 0.5 * res.losses[0, :, 0]).all())
    o = prob.outcome(res.w_best, torch.arange(3))
    torch.testing.assert_close(o.loss, res.loss_best, rtol=2e-5, atol=0)


def test_broyden_search_refreshes_a_rejected_target_only(reacher, latent, targets):
    prob = LatentProblem(reacher, latent, targets)
    mu0 = torch.zeros(3, 2, dtype=torch.float64)
    res = GradientSearch(iterations=8, jacobian_every=100, refresh_on_reject=True).run(prob, mu0)
    L = res.losses[:, :, 0]
    rejected = L[1:] >= L.cummin(dim=0).values[:-1]  # (7, 3) the trials that did not improve
    # after a rejection at iteration i, that target's next trial takes rho = 2 shifted rows
    expected = [9, 3] + [3 + 2 * int(rejected[i - 2].sum()) for i in range(2, 8)]
    assert prob.calls == expected
    assert int(rejected[:-1].sum()) > 0  # the test sees a refresh (measured: 6 of 18)
