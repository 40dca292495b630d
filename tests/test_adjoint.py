"""Tests of the fused adjoint (neuromotor.adjoint): the same gradient as eager autograd.

Each function is checked against an independent reference: eager autograd through the same
forward computation (float64, where the two differ only by the order of the operations), central
finite differences of the whole reach, and the generic step Jacobian for the structured one.
The measured differences are written beside each bound.
"""

from __future__ import annotations

import pytest
import torch

from neuromotor import adjoint
from neuromotor.learning import BPTT, BPTTConfig
from neuromotor.networks import ExecutionInit, ExecutionRNN, OneRNN, PreparationInit, PreparationRNN
from neuromotor.plant.arm import Arm, ArmState
from neuromotor.plant.muscle import CompliantTendon
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask
from neuromotor.trajectory import TrajectoryCost

F64 = torch.float64
# every trajectory term on, over a 60-step execution
COSTS = TrajectoryCost(
    duration_s=0.04,
    onset_s=0.01,
    tracking_velocity_s2=1e-3,
    effort_m2=1e-4,
    jerk_s6=1e-12,
    sample_every_steps=7,
)


def _task(arm, name):
    return CenterOutTask(arm.kinematics, trajectory=COSTS if name == "costs" else None)


N, E = 20, 60
SMALL_EXEC = ExecutionInit(spectral_radius=0.99, b_e_bound=0.08, V_e_bound=0.4)


@pytest.fixture(scope="module")
def arm64() -> Arm:
    return Arm().double()


def _setup(arm, task, one_rnn=False, n=N, steps=E, dtype=F64):
    prep = PreparationRNN(PreparationInit.table1(), generator=0, n_neurons=n, dtype=dtype)
    exe = ExecutionRNN(SMALL_EXEC, generator=1, n_neurons=n, dtype=dtype)
    net = OneRNN.from_networks(prep, exe) if one_rnn else prep
    return net, Reacher(task, net if one_rnn else exe, arm, execution_steps=steps)


def _grads(net, reacher, targets, fused: bool):
    u = reacher.task.input(targets)
    x0 = adjoint.fused_prepare(net, u) if fused else net.final_state(u)
    loss = reacher.outcome(x0, targets, fused=fused).loss.mean()
    params = [net.J_p, net.B_p, net.b_p]
    return loss.detach(), torch.autograd.grad(loss, params)


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max())


@pytest.mark.parametrize("one_rnn", [False, True])
@pytest.mark.parametrize("task_name", ["paper", "costs"])
def test_fused_gradient_equals_autograd_float64(arm64, one_rnn, task_name):
    task = _task(arm64, task_name)
    net, reacher = _setup(arm64, task, one_rnn)
    targets = task.targets(dtype=F64)[[0, 3, 6]]
    loss_e, g_e = _grads(net, reacher, targets, fused=False)
    loss_f, g_f = _grads(net, reacher, targets, fused=True)
    assert float(loss_f) == pytest.approx(float(loss_e), rel=1e-15)  # measured 0
    for a, b in zip(g_f, g_e, strict=True):
        assert _rel(a, b) < 1e-14  # measured 5e-16 .. 2.3e-15


def test_fused_gradient_of_the_trajectory_terms_alone(arm64):
    """The costs' own gradient (not eq. (32)'s) matches: a fused path dropping them fails."""
    task = _task(arm64, "costs")
    net, reacher = _setup(arm64, task)
    targets = task.targets(dtype=F64)[[1, 4]]
    out = {}
    for fused in (False, True):
        u = task.input(targets)
        x0 = adjoint.fused_prepare(net, u) if fused else net.final_state(u)
        extra = reacher.outcome(x0, targets, fused=fused).trajectory_loss.sum()
        out[fused] = torch.autograd.grad(extra, [net.B_p])[0]
    assert out[True].abs().max() > 0
    assert _rel(out[True], out[False]) < 4e-15  # measured 4.4e-16


def test_fused_gradient_matches_finite_differences(arm64):
    """Central differences of the whole reach (prepare, execute, plant) along a direction of
    J_p: the fused directional derivative agrees to the differences' truncation error."""
    task = CenterOutTask(arm64.kinematics)
    net, reacher = _setup(arm64, task)
    targets = task.targets(dtype=F64)[[2, 5]]
    _, (gJ, _, _) = _grads(net, reacher, targets, fused=True)
    d = torch.randn(net.J_p.shape, generator=torch.Generator().manual_seed(3), dtype=F64)
    d /= d.norm()
    h = 1e-4  # truncation error O(h^2) above float64 rounding
    with torch.no_grad():
        J0 = net.J_p.clone()
        vals = []
        for s in (1.0, -1.0):
            net.J_p.copy_(J0 + s * h * d)
            vals.append(float(reacher.loss_from_inputs(net, targets)[0].mean()))
        net.J_p.copy_(J0)
    fd = (vals[0] - vals[1]) / (2 * h)
    exact = float((gJ * d).sum())
    assert abs(exact) > 1e-6
    assert fd == pytest.approx(exact, rel=5e-9)  # measured 7.9e-10 (h 1e-5: 2.9e-9)


def test_network_functions_pass_gradcheck():
    prep = PreparationRNN(PreparationInit.table1(), generator=0, n_neurons=6, dtype=F64)
    exe = ExecutionRNN(SMALL_EXEC, generator=1, n_neurons=6, n_outputs=3, dtype=F64)
    g = torch.Generator().manual_seed(5)
    c = (0.1 * torch.randn(2, 6, generator=g, dtype=F64)).requires_grad_(True)
    J = prep.J_p.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda c, J: adjoint._Prepare.apply(c, J, 0.1, 7), (c, J))
    x0 = (0.5 * torch.randn(2, 6, generator=g, dtype=F64)).requires_grad_(True)
    Je, be, Ve = (w.detach().clone().requires_grad_(True) for w in (exe.J_e, exe.b_e, exe.V_e))
    # V_e large enough that excitations clip at 0 and at 1 (both sides of the mask exercised)
    Ve = (8 * Ve).detach().requires_grad_(True)
    z = adjoint._Execute.apply(x0, Je, be, Ve, 0.1, 9)
    assert (z == 0).any() and (z == 1).any() and ((z > 0) & (z < 1)).any()
    assert torch.autograd.gradcheck(
        lambda x, J, b, V: adjoint._Execute.apply(x, J, b, V, 0.1, 9), (x0, Je, be, Ve)
    )


def _random_states(S, dtype, seed=0, compliant=False):
    g = torch.Generator().manual_seed(seed)
    q = torch.tensor([0.3, 1.2], dtype=dtype) + 0.4 * torch.rand(S, 2, generator=g, dtype=dtype)
    qd = torch.randn(S, 2, generator=g, dtype=dtype)
    a = 0.01 + 0.9 * torch.rand(S, 9, generator=g, dtype=dtype)
    a[:3, 0] = 0.01  # at the activation floor (the floor branch of eq. (1))
    u = torch.rand(S, 9, generator=g, dtype=dtype)
    return (q, qd, a), u


def test_structured_jacobians_equal_the_generic_ones(arm64):
    (q, qd, a), u = _random_states(64, F64)
    A0, B0 = adjoint.step_jacobians(arm64, (q, qd, a), u, structured=False)
    A1, B1 = adjoint.step_jacobians(arm64, (q, qd, a), u, structured=True, max_lanes=50)
    assert (A0 - A1).abs().max() < 4e-15  # measured 3.9e-16
    assert (B0 - B1).abs().max() < 3e-16  # measured 2.8e-17
    assert B0[:, 4:].abs().min() >= 0 and B0[:, :4].abs().max() == 0  # u enters a' only


def test_generic_jacobian_matches_finite_differences(arm64):
    (q, qd, a), u = _random_states(4, F64, seed=1)
    A, Bu = adjoint.step_jacobians(arm64, (q, qd, a), u, structured=False)
    X = torch.cat([q, qd, a], -1)
    h = 1e-7

    def step(X, u):
        nxt = arm64._step(ArmState(X[:, :2], X[:, 2:4], X[:, 4:]), u)[0]
        return torch.cat([nxt.q, nxt.qd, nxt.activation], -1)

    for j in (0, 1, 2, 3, 4, 10):
        e = torch.zeros_like(X)
        e[:, j] = h
        fd = (step(X + e, u) - step(X - e, u)) / (2 * h)
        assert (fd - A[:, :, j]).abs().max() < 1e-6 * (1 + A[:, :, j].abs().max())
    for j in (0, 5):
        e = torch.zeros_like(u)
        e[:, j] = h
        fd = (step(X, u + e) - step(X, u - e)) / (2 * h)
        assert (fd - Bu[:, :, j]).abs().max() < 1e-6


def test_compliant_tendon_takes_the_generic_path():
    arm = Arm(tendon=CompliantTendon()).double()
    task = CenterOutTask(arm.kinematics)
    net, reacher = _setup(arm, task, steps=15)
    targets = task.targets(dtype=F64)[[0, 1]]
    _, g_e = _grads(net, reacher, targets, fused=False)
    _, g_f = _grads(net, reacher, targets, fused=True)
    for a, b in zip(g_f, g_e, strict=True):
        assert _rel(a, b) < 7e-15  # measured 3.6e-16 .. 7.0e-16
    with pytest.raises(ValueError, match="structured=True needs a rigid tendon"):
        adjoint.step_jacobians(arm, *_random_states(2, F64, compliant=True), structured=True)


def test_fused_and_autograd_bptt_steps_agree_in_float32():
    """The default float32 run: the two gradient paths give the same update to rounding."""
    arm = Arm()
    task = CenterOutTask(arm.kinematics)
    out = {}
    for gradient in ("fused", "autograd"):
        net, reacher = _setup(arm, task, n=40, steps=E, dtype=torch.float32)
        targets = task.targets()[[0, 2, 4, 6]]
        learner = BPTT(BPTTConfig(lr=1e-3, gradient=gradient), net, reacher, targets)
        info = learner.step(0.0)
        out[gradient] = (info["grad_norm"], net.J_p.detach().clone())
    assert out["fused"][0] == pytest.approx(out["autograd"][0], rel=1.5e-7)  # measured 5.3e-8
    assert (out["fused"][1] - out["autograd"][1]).abs().max() < 4e-8  # measured 1.7e-8


def test_bad_gradient_option_is_refused():
    with pytest.raises(ValueError, match="gradient must be one of"):
        BPTTConfig(gradient="adjoint")


def test_fused_states_checks_the_excitations(arm64):
    s0 = arm64.rest_state(torch.tensor([[0.3, 1.2]], dtype=F64), 0.05)
    with pytest.raises(ValueError, match=r"u must have shape \(T, 1, 9\)"):
        adjoint.fused_states(arm64, s0, torch.zeros(5, 2, 9, dtype=F64))


def test_the_compilable_core_equals_the_autograd_jacobian(arm64):
    """``_structured_core`` (torch.func, what a compiled arm compiles) gives the same passes."""
    (q, qd, a), u = _random_states(32, F64, seed=2)
    X = torch.cat([q, qd, a], -1)
    gX, gU = adjoint._structured_core(arm64, [2, 2, 9])(X, u)
    A, Bu = adjoint.step_jacobians(arm64, (q, qd, a), u, structured=False)
    h = arm64.dt
    eye = torch.eye(13, dtype=F64)
    assert (h * gX[:2].transpose(0, 1) + eye[2:4] - A[:, 2:4]).abs().max() < 1e-15  # 2.3e-16
    idx = torch.arange(9)
    assert (1 + h * gX[2, :, 4:] - A[:, 4 + idx, 4 + idx]).abs().max() < 1e-15  # 1.7e-16
    assert (h * gU[2] - Bu[:, 4 + idx, idx]).abs().max() < 2e-16  # measured 2.8e-17
