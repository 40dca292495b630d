"""``Arm.compile``: the compiled rollout gives the eager numbers, and falls back when it fails."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from neuromotor.plant import Arm, CompliantTendon, RigidTendon

TENDONS = {"rigid": RigidTendon, "compliant": CompliantTendon}


def _case(arm: Arm, steps: int):
    q0 = torch.tensor([[0.8, 1.4], [0.6, 1.0], [1.2, 0.5]], dtype=torch.float64)
    u = torch.rand(steps, 3, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        return arm.rest_state(q0, 0.05), u


def test_compile_rejects_bad_chunk_steps():
    for bad in (0, -2, 1.5):
        with pytest.raises(ValueError, match="chunk_steps must be an integer >= 1"):
            Arm().compile(chunk_steps=bad)


@pytest.mark.parametrize("layout", ["batch-first", "batch-last"])
def test_a_failing_compiled_step_falls_back_to_eager(layout):
    arm = Arm(tendon=RigidTendon()).double()
    s0, u = _case(arm, 7)
    with torch.no_grad():
        eager = arm.rollout(s0, u, record=False)
    arm.compile(chunk_steps=2, layout=layout)

    def broken(*args):
        raise RuntimeError("no C++ compiler")

    arm._compiled = dataclasses.replace(arm._compiled, fast=broken)
    with pytest.warns(UserWarning, match="torch.compile failed.*running eagerly"):
        with torch.no_grad():
            final = arm.rollout(s0, u, record=False)
    exact = layout == "batch-first"  # the same ops; batch-last: the same to rounding
    tol = {"rtol": 0, "atol": 0} if exact else {"rtol": 1e-12, "atol": 1e-13}
    torch.testing.assert_close(final.q, eager.q, **tol)
    torch.testing.assert_close(final.activation, eager.activation, **tol)
    assert arm._compiled.fast is arm._compiled.eager  # later rollouts skip the compiler


@pytest.mark.slow
@pytest.mark.parametrize(
    "tendon, chunk_steps, cpp_wrapper, layout",
    [
        ("rigid", 3, False, "batch-first"),
        ("rigid", 3, True, "batch-first"),
        ("rigid", 3, False, "batch-last"),
        ("compliant", 1, False, "batch-first"),
    ],
    ids=["rigid-K3", "rigid-K3-cpp-wrapper", "rigid-K3-batch-last", "compliant-K1"],
)
def test_compiled_rollout_matches_eager(tendon, chunk_steps, cpp_wrapper, layout):
    # 8 steps: two compiled chunks of 3 and an eager remainder of 2 when K = 3
    arm = Arm(tendon=TENDONS[tendon]()).double()
    s0, u = _case(arm, 8)
    with torch.no_grad():
        eager = arm.rollout(s0, u, record=False)
        arm.compile(chunk_steps=chunk_steps, cpp_wrapper=cpp_wrapper, layout=layout)
        fast = arm.rollout(s0, u, record=False)
    assert arm._compiled.fast is not arm._compiled.eager, "compilation fell back to eager"
    for name in ("q", "qd", "activation") + (("fiber_length",) if tendon == "compliant" else ()):
        torch.testing.assert_close(
            getattr(fast, name), getattr(eager, name), rtol=1e-9, atol=1e-12, msg=name
        )
    assert not torch.equal(fast.q, s0.q)  # the arm moved
