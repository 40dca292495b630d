"""Tests of prepare -> execute -> simulate and the Reacher (finite, batched, differentiable)."""

from __future__ import annotations

import pytest
import torch

from neuromotor.networks import EXECUTION_STEPS, ExecutionRNN, OneRNN, PreparationRNN
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher, execute, prepare, simulate
from neuromotor.task import CenterOutTask

F64 = torch.float64


@pytest.fixture(scope="module")
def arm64() -> Arm:
    return Arm().double()


@pytest.fixture(scope="module")
def task64(arm64) -> CenterOutTask:
    return CenterOutTask(arm64.kinematics)


@pytest.fixture(scope="module")
def nets64():
    return (
        PreparationRNN(generator=11, dtype=F64),
        ExecutionRNN(generator=12, dtype=F64),
    )


def test_start_state_rests_at_S(task64, nets64, arm64):
    r = Reacher(task64, nets64[1], arm64)
    s = r.start_state(3)
    assert torch.equal(s.q, task64.start_posture(dtype=F64).expand(3, 2))
    assert torch.equal(s.qd, torch.zeros(3, 2, dtype=F64))
    assert torch.equal(s.activation, torch.full((3, 9), 0.01, dtype=F64))
    p, v = arm64.hand(s)
    assert torch.allclose(p, task64.start_hand(dtype=F64).expand(3, 2), atol=1e-12)


def test_full_rollout_is_finite_and_stages_compose():
    arm = Arm()
    task = CenterOutTask(arm.kinematics)
    prep, exe = PreparationRNN(generator=1), ExecutionRNN(generator=2)
    reacher = Reacher(task, exe, arm)
    targets = task.targets()[:2]
    with torch.no_grad():
        loss, x_e0 = reacher.loss_from_inputs(prep, targets)
        assert loss.shape == (2,) and torch.isfinite(loss).all()
        # the same reach, stage by stage
        z = execute(exe, prepare(prep, task.input(targets)))
        assert z.shape == (EXECUTION_STEPS, 2, 9)
        traj = simulate(arm, z, reacher.start_state(2))
        assert traj.hand_position_m.shape == (EXECUTION_STEPS + 1, 2, 2)
        by_stage = task.loss(traj.hand_position_m[-1], traj.hand_velocity_mps[-1], targets)
        assert torch.allclose(by_stage, loss, rtol=1e-5, atol=0)
        score_loss, score_mm = reacher.score(x_e0, targets)
        assert torch.equal(score_loss, loss)
        assert torch.equal(score_mm, reacher.final_error_mm(x_e0, targets))
        assert torch.equal(score_mm, task.final_error_mm(traj.hand_position_m[-1], targets))
        reach = reacher.reach(x_e0)
        assert reach.x_e.shape == (EXECUTION_STEPS + 1, 2, 200)
        assert torch.allclose(reach.trajectory.hand_position_m[-1], traj.hand_position_m[-1])


@pytest.mark.parametrize("steps", [40])
def test_batch_equals_single_episodes(task64, nets64, arm64, steps):
    reacher = Reacher(task64, nets64[1], arm64, execution_steps=steps)
    gen = torch.Generator().manual_seed(0)
    x_e0 = 2.0 * torch.randn(3, 200, generator=gen, dtype=F64)
    targets = task64.targets(dtype=F64)[:3]
    with torch.no_grad():
        batched = reacher.loss_from_initial_states(x_e0, targets)
        single = torch.cat(
            [
                reacher.loss_from_initial_states(x_e0[i : i + 1], targets[i : i + 1])
                for i in range(3)
            ]
        )
    assert torch.allclose(batched, single, rtol=1e-12, atol=0)
    assert len(set(batched.tolist())) == 3  # the initial states make different reaches


@pytest.mark.parametrize("steps, eps, rtol", [(30, 1e-5, 1e-7)])
def test_loss_gradient_wrt_initial_state(task64, nets64, arm64, steps, eps, rtol):
    reacher = Reacher(task64, nets64[1], arm64, execution_steps=steps)
    gen = torch.Generator().manual_seed(1)
    x_e0 = torch.randn(2, 200, generator=gen, dtype=F64).requires_grad_(True)
    targets = task64.targets(dtype=F64)[[0, 4]]
    reacher.loss_from_initial_states(x_e0, targets).sum().backward()
    g = x_e0.grad
    assert torch.isfinite(g).all() and float(g.abs().max()) > 0
    # directional derivative against a central difference
    d = torch.randn(2, 200, generator=gen, dtype=F64)
    with torch.no_grad():
        fp = reacher.loss_from_initial_states(x_e0 + eps * d, targets).sum()
        fm = reacher.loss_from_initial_states(x_e0 - eps * d, targets).sum()
    fd = float((fp - fm) / (2 * eps))
    assert float((g * d).sum()) == pytest.approx(fd, rel=rtol)


def test_gradient_reaches_preparation_weights(task64, nets64, arm64):
    prep = PreparationRNN(generator=3, dtype=F64)
    reacher = Reacher(task64, nets64[1], arm64, execution_steps=20)
    loss, _ = reacher.loss_from_inputs(prep, task64.targets(dtype=F64)[:2])
    loss.sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in prep.parameters())
    assert float(prep.B_p.grad.abs().max()) > 0


def test_one_rnn_reaches_as_a_two_rnn_pair_with_its_weights(task64, arm64):
    """A OneRNN prepares with (J_p, B_p, b_p) and executes with (J_p, b_p, V_e): the same reach
    as a PreparationRNN with (J_p, B_p, b_p) beside an ExecutionRNN with (J_p, b_p, V_e)."""
    one = OneRNN(generator=4, dtype=F64)
    prep = PreparationRNN(generator=0, dtype=F64)
    exe = ExecutionRNN(generator=0, dtype=F64)
    with torch.no_grad():
        for dst, src in ((prep.J_p, one.J_p), (prep.B_p, one.B_p), (prep.b_p, one.b_p)):
            dst.copy_(src)
        for dst, src in ((exe.J_e, one.J_p), (exe.b_e, one.b_p), (exe.V_e, one.V_e)):
            dst.copy_(src)
    steps = 20
    one_reacher = Reacher(task64, one, arm64, execution_steps=steps)
    pair = Reacher(task64, exe, arm64, execution_steps=steps)
    targets = task64.targets(dtype=F64)[:2]
    noise = torch.randn(101, 2, 200, generator=torch.Generator().manual_seed(0), dtype=F64)
    with torch.no_grad():
        for n in (None, 0.05 * noise):
            loss_one, x0_one = one_reacher.loss_from_inputs(one, targets, n)
            loss_pair, x0_pair = pair.loss_from_inputs(prep, targets, n)
            torch.testing.assert_close(x0_one, x0_pair, rtol=1e-13, atol=1e-13)
            torch.testing.assert_close(loss_one, loss_pair, rtol=1e-12, atol=0)
        clean = one_reacher.loss_from_inputs(one, targets)[0]
        assert (loss_one - clean).abs().min() > 0  # the noise changed the reaches
        # and both equal eqs. (9)-(11) written out from x_e(0)
        x_e, z = one.execute(x0_one, steps)
        x, alpha = x0_one, one.alpha
        for k in range(steps):
            r = torch.tanh(x)
            torch.testing.assert_close(z[k], (r @ one.V_e.T).clamp(0, 1), rtol=1e-13, atol=1e-14)
            x = (1 - alpha) * x + alpha * (r @ one.J_p.T + one.b_p)
            torch.testing.assert_close(x_e[k + 1], x, rtol=1e-13, atol=1e-13)


def test_bad_construction_and_inputs(task64, nets64, arm64):
    other_arm = Arm().double()
    with pytest.raises(ValueError, match="task.kinematics must be arm.kinematics"):
        Reacher(task64, nets64[1], other_arm)
    with pytest.raises(ValueError, match="dt"):
        Reacher(task64, ExecutionRNN(generator=0, dt_s=0.002, dtype=F64), arm64)
    with pytest.raises(ValueError, match="outputs"):
        Reacher(task64, ExecutionRNN(generator=0, n_outputs=8, dtype=F64), arm64)
    with pytest.raises(ValueError, match="execution_steps"):
        Reacher(task64, nets64[1], arm64, execution_steps=0)
    with pytest.raises(ValueError, match="CenterOutTask"):
        Reacher(object(), nets64[1], arm64)
    reacher = Reacher(task64, nets64[1], arm64, execution_steps=5)
    x = torch.zeros(2, 200, dtype=F64)
    with pytest.raises(ValueError, match=r"targets must have shape \(2, 2\) in m, got \(3, 2\)"):
        reacher.loss_from_initial_states(x, torch.zeros(3, 2, dtype=F64))
    with pytest.raises(ValueError, match=r"x_e0 must have shape \(batch, N\), got \(200,\)"):
        reacher.loss_from_initial_states(x[0], torch.zeros(1, 2, dtype=F64))
    with pytest.raises(ValueError, match=r"x0 must have shape \(batch, 200\)"):
        reacher.final_hand(torch.zeros(2, 100, dtype=F64))
