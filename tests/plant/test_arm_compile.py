"""``Arm.compile``: the compiled rollout gives the eager numbers, and falls back when it fails."""

from __future__ import annotations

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


def test_a_failing_compiled_step_falls_back_to_eager():
    arm = Arm(tendon=RigidTendon()).double()
    s0, u = _case(arm, 7)
    with torch.no_grad():
        eager = arm.rollout(s0, u, record=False)
    arm.compile(chunk_steps=2)
    K, _, step = arm._compiled

    def broken(*args):
        raise RuntimeError("no C++ compiler")

    arm._compiled = (K, broken, step)
    with pytest.warns(UserWarning, match="torch.compile failed.*running eagerly"):
        with torch.no_grad():
            final = arm.rollout(s0, u, record=False)
    torch.testing.assert_close(final.q, eager.q, rtol=0, atol=0)
    torch.testing.assert_close(final.activation, eager.activation, rtol=0, atol=0)
    assert arm._compiled[1] is step  # later rollouts go straight to the eager chunk


@pytest.mark.slow
@pytest.mark.parametrize(
    "tendon, chunk_steps, cpp_wrapper",
    [("rigid", 3, False), ("rigid", 3, True), ("compliant", 1, False)],
    ids=["rigid-K3", "rigid-K3-cpp-wrapper", "compliant-K1"],
)
def test_compiled_rollout_matches_eager(tendon, chunk_steps, cpp_wrapper):
    # 8 steps: two compiled chunks of 3 and an eager remainder of 2 when K = 3
    arm = Arm(tendon=TENDONS[tendon]()).double()
    s0, u = _case(arm, 8)
    with torch.no_grad():
        eager = arm.rollout(s0, u, record=False)
        arm.compile(chunk_steps=chunk_steps, cpp_wrapper=cpp_wrapper)
        fast = arm.rollout(s0, u, record=False)
    assert arm._compiled[1] is not arm._compiled[2], "compilation fell back to eager"
    for name in ("q", "qd", "activation") + (("fiber_length",) if tendon == "compliant" else ()):
        torch.testing.assert_close(
            getattr(fast, name), getattr(eager, name), rtol=1e-9, atol=1e-12, msg=name
        )
    assert not torch.equal(fast.q, s0.q)  # the arm moved
