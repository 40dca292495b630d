"""The batch-last step (``plant/_batch_last.py``) is the arm's step, in another layout.

Both layouts run the same code (``Arm._step``), with one polynomial evaluator
(``_basis.powers``/``_basis.contract``) and one mass-matrix floor (``skeleton._schur_floor``);
these tests hold the two layouts to the same numbers, and the eager shortcuts (the floor and
joint-limit checks) to the full evaluation.
"""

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
    x = [state.q.T, state.qd.T, state.activation.T]
    if arm.tendon.has_state:
        x.append(state.fiber_length.T)
    with torch.no_grad():
        for t in range(steps):
            state = arm.step(state, u[t])
            x = bl.step(arm, *x[:3], u[t].T, *x[3:])
    torch.testing.assert_close(x[0].T, state.q, rtol=1e-12, atol=1e-13)
    torch.testing.assert_close(x[1].T, state.qd, rtol=1e-12, atol=1e-11)
    torch.testing.assert_close(x[2].T, state.activation, rtol=1e-12, atol=1e-14)
    if arm.tendon.has_state:
        torch.testing.assert_close(x[3].T, state.fiber_length, rtol=1e-12, atol=1e-15)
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
        lambda: Arm(tendon=CompliantTendon()),
        lambda: Arm(tendon=RigidTendon(), integrator=RK4()),
    ],
    ids=[
        "default",
        "substeps-2",
        "damping",
        "no-limits",
        "jump-in-moment-arm",
        "compliant",
        "rk4",
    ],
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
    assert bl.supports(Arm(tendon=CompliantTendon()))
    assert bl.supports(Arm(tendon=RigidTendon(), integrator=RK4()))

    class OwnSkeleton(Skeleton):
        pass

    assert not bl.supports(Arm(skeleton=OwnSkeleton()))


def test_compile_rejects_an_unsupported_layout():
    with pytest.raises(ValueError, match="layout must be one of"):
        Arm().compile(layout="columns")

    class OwnGeometry(MuscleGeometry):
        pass

    with pytest.raises(ValueError, match="batch-last.*OwnGeometry"):
        Arm(geometry=OwnGeometry()).compile(layout="batch-last")


def test_eager_batch_last_rollout_is_the_batch_first_one():
    arm = Arm().double()
    state, u = _start(arm, batch=20)
    with torch.no_grad():
        arm.EAGER_BATCH_LAST_MIN = 10**9
        first = arm.rollout(state, u, record=False)
        arm.EAGER_BATCH_LAST_MIN = 1
        last = arm.rollout(state, u, record=False)
    torch.testing.assert_close(last.q, first.q, rtol=1e-12, atol=1e-13)
    torch.testing.assert_close(last.activation, first.activation, rtol=1e-12, atol=1e-14)
    assert last.q.is_contiguous() and last.q.shape == first.q.shape


def test_powers_eager_and_compiled_branches_agree(monkeypatch):
    from neuromotor.plant._basis import powers

    s = torch.rand(3, 5, generator=torch.Generator().manual_seed(1), dtype=F64) * 2 - 1
    for batch_last in (False, True):
        eager = powers(s, 8, batch_last)
        with monkeypatch.context() as m:
            m.setattr(torch.compiler, "is_compiling", lambda: True)
            traced = powers(s, 8, batch_last)
        for e, t in zip(eager, traced, strict=True):
            assert torch.equal(e, t)  # the same products in the same order
        p = torch.arange(9, dtype=F64)
        want = s.unsqueeze(-2 if batch_last else -1) ** (p[:, None] if batch_last else p)
        torch.testing.assert_close(eager[0], want, rtol=1e-15, atol=0)


@pytest.mark.parametrize("batch_last", [False, True])
def test_eager_shortcuts_equal_the_full_evaluation(monkeypatch, batch_last):
    # the eager step skips the Schur floor and the joint limits where they are exactly inactive
    arm = Arm(skeleton=Skeleton(damping_Nms_per_rad=0.1)).double()
    state, u = _start(arm, batch=6)
    q = state.q.clone()
    q[1:] = q[1:].clamp(0.05, 2.0)  # inside the range; q[0] is beyond two limits
    for rows in (slice(1, None), slice(None)):  # all inside (shortcut taken), or not
        x = [t[rows] for t in (q, state.qd, 30.0 * torch.randn_like(state.qd))]
        if batch_last:
            x = [t.T.contiguous() for t in x]
        quick = arm.skeleton._acceleration(*x, batch_last)
        with monkeypatch.context() as m:
            m.setattr(torch.compiler, "is_compiling", lambda: True)
            full = arm.skeleton._acceleration(*x, batch_last)
        torch.testing.assert_close(quick, full, rtol=1e-13, atol=1e-12)
