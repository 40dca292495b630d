"""The compiled plant step against the eager one, small enough for the default suite.

The full ``Arm.compile`` comparison (Inductor, chunks, both tendons) is in
``test_arm_compile.py`` (slow). Here: the whole step traced as ``torch.compile`` traces it
(its compiled branches: the unrolled powers, the Schur floor and the joint limits always
evaluated) run by the ``aot_eager`` backend, in both layouts; and one Inductor compilation of
the geometry, the largest part of the step. Neither depends on a warm cache.
"""

from __future__ import annotations

import pytest
import torch

from neuromotor.plant import Arm, CompliantTendon, RigidTendon

F64 = torch.float64


def _case(arm: Arm, batch: int = 3, steps: int = 4):
    g = torch.Generator().manual_seed(5)
    q0 = torch.tensor([[0.8, 1.4], [-0.01, 1.0], [1.2, 2.28]], dtype=F64)[:batch]  # 2 limits
    u = torch.rand(steps, batch, 9, generator=g, dtype=F64)
    with torch.no_grad():
        return arm.rest_state(q0, 0.05), u


@pytest.mark.parametrize(
    "layout, tendon, chunk_steps",
    [
        ("batch-last", RigidTendon, 1),  # the default training path
        pytest.param("batch-first", RigidTendon, 2, marks=pytest.mark.slow),
        pytest.param("batch-first", CompliantTendon, 1, marks=pytest.mark.slow),
        pytest.param("batch-last", CompliantTendon, 1, marks=pytest.mark.slow),
    ],
)
def test_traced_step_equals_the_eager_step(layout, tendon, chunk_steps):
    arm = Arm(tendon=tendon()).double()
    s0, u = _case(arm)
    with torch.no_grad():
        eager = arm.rollout(s0, u, record=False)
        arm.compile(chunk_steps=chunk_steps, layout=layout, backend="aot_eager")
        traced = arm.rollout(s0, u, record=False)
    assert arm._compiled.fast is not arm._compiled.eager, "tracing fell back to eager"
    names = ("q", "qd", "activation") + (("fiber_length",) if tendon is CompliantTendon else ())
    for name in names:
        torch.testing.assert_close(
            getattr(traced, name), getattr(eager, name), rtol=1e-11, atol=1e-13, msg=name
        )
    assert not torch.equal(traced.q, s0.q)


def test_inductor_muscle_forces_equal_eager():
    # Inductor's code for the muscles' elementwise chain (the polynomial parts are compared,
    # compiled by Inductor, in the slow test_arm_compile.py)
    from neuromotor.plant._batch_last import LaneMuscles

    torch._dynamo.reset()
    arm = Arm().double()
    m = LaneMuscles(arm.muscles)
    g = torch.Generator().manual_seed(2)
    k = arm.muscles.constants(torch.zeros(1, dtype=F64), batch_last=True)
    L = k.tendon_slack_length_m + k.optimal_fiber_length_m * (
        0.6 + 0.8 * torch.rand(9, 4, generator=g, dtype=F64)
    )
    v, a = 0.5 * torch.randn(9, 4, generator=g, dtype=F64), torch.rand(9, 4, generator=g, dtype=F64)

    def forces(a, L, v):
        return arm.tendon.forces(m, a, None, L, v).tendon_force_N

    eager = forces(a, L, v)
    compiled = torch.compile(forces, dynamic=False)(a, L, v)
    torch.testing.assert_close(compiled, eager, rtol=1e-12, atol=1e-12)
    assert (eager > 0).any()
