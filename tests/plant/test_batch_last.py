"""The batch-last step (``plant/_batch_last.py``) is the arm's step, in another layout."""

from __future__ import annotations

import pytest
import torch

from neuromotor.plant import RK4, Arm, CompliantTendon, RigidTendon, Skeleton
from neuromotor.plant import _batch_last as bl
from neuromotor.plant.geometry import GeometryFit, MuscleGeometry

F64 = torch.float64


def _start(arm: Arm, batch: int = 7, seed: int = 0):
    """Postures across the joint range, two of them past a limit, with random velocities."""
    g = torch.Generator().manual_seed(seed)
    q = torch.stack(
        [
            0.05 + 2.0 * torch.rand(batch, generator=g, dtype=F64),
            0.05 + 2.2 * torch.rand(batch, generator=g, dtype=F64),
        ],
        -1,
    )
    q[0] = torch.tensor([-0.02, 2.29], dtype=F64)  # below the shoulder's, above the elbow's
    qd = 2.0 * torch.randn(batch, 2, generator=g, dtype=F64)
    with torch.no_grad():
        state = arm.rest_state(q, 0.05, qd=qd)
    u = torch.rand(40, batch, 9, generator=g, dtype=F64)
    return state, u


def _compare(arm: Arm, steps: int = 40):
    state, u = _start(arm)
    q, qd, a = state.q.T, state.qd.T, state.activation.T
    with torch.no_grad():
        for t in range(steps):
            state = arm.step(state, u[t])
            q, qd, a = bl.step(arm, q, qd, a, u[t].T)
    torch.testing.assert_close(q.T, state.q, rtol=1e-12, atol=1e-13)
    torch.testing.assert_close(qd.T, state.qd, rtol=1e-12, atol=1e-11)
    torch.testing.assert_close(a.T, state.activation, rtol=1e-12, atol=1e-14)
    assert not torch.equal(state.q, _start(arm)[0].q)  # the arm moved


@pytest.mark.parametrize(
    "make",
    [
        lambda: Arm(tendon=RigidTendon()),
        lambda: Arm(tendon=RigidTendon(), substeps=2),
        lambda: Arm(tendon=RigidTendon(), skeleton=Skeleton(damping_Nms_per_rad=0.1)),
        lambda: Arm(tendon=RigidTendon(), skeleton=Skeleton(limits=None)),
        lambda: Arm(
            tendon=RigidTendon(), geometry=MuscleGeometry(fit=GeometryFit(jump_in_moment_arm=True))
        ),
    ],
    ids=["default", "substeps-2", "damping", "no-limits", "jump-in-moment-arm"],
)
def test_batch_last_step_is_the_arm_step(make):
    _compare(make().double())


def test_batch_last_step_is_differentiable():
    arm = Arm(tendon=RigidTendon()).double()
    state, u = _start(arm, batch=2)
    v = u[:5].transpose(1, 2).clone().requires_grad_(True)

    def final(v):
        q, qd, a = state.q.T, state.qd.T, state.activation.T
        for t in range(v.shape[0]):
            q, qd, a = bl.step(arm, q, qd, a, v[t])
        return q

    assert torch.autograd.gradcheck(final, (v,), eps=1e-6, atol=1e-6)


def test_which_arms_support_it():
    assert bl.supports(Arm(tendon=RigidTendon()))
    assert not bl.supports(Arm(tendon=CompliantTendon()))
    assert not bl.supports(Arm(tendon=RigidTendon(), integrator=RK4()))


def test_compile_rejects_an_unsupported_layout():
    with pytest.raises(ValueError, match="layout must be one of"):
        Arm().compile(layout="columns")
    with pytest.raises(ValueError, match="needs the rigid tendon.*CompliantTendon"):
        Arm(tendon=CompliantTendon()).compile(layout="batch-last")
    with pytest.raises(ValueError, match="semi-implicit Euler.*RK4"):
        Arm(tendon=RigidTendon(), integrator=RK4()).compile(layout="batch-last")
