"""The composed arm: rollouts, OpenSim's passive simulation, gradients, batching, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from neuromotor.plant import RK4, Arm, CompliantTendon, RigidTendon, SemiImplicitEuler
from neuromotor.plant.data import read_csv, read_json
from neuromotor.units import DEG


@pytest.fixture(scope="module")
def arms():
    return {
        "rigid": Arm(tendon=RigidTendon()).double(),
        "compliant": Arm(tendon=CompliantTendon()).double(),
    }


def _passive_case(arm, integrator=None, substeps=1):
    case = read_json("thelen_forward_sim_cases.json")["cases"]["passive"]
    if integrator is not None:
        arm = Arm(tendon=arm.tendon, integrator=integrator, substeps=substeps).double()
    q0 = torch.tensor([case["q0_deg"]], dtype=torch.float64) * DEG
    state = arm.rest_state(q0, case["a0_all"])
    steps = int(round(case["t_end"] / arm.dt))
    u = torch.zeros(steps, 1, 9, dtype=torch.float64)
    with torch.no_grad():
        return arm.rollout(state, u)


def _rms_deg(traj):
    ref = read_csv("thelen_forward_sim_passive.csv")
    t = traj.time_s.numpy()
    err = []
    for j, col in enumerate(["shoulder_elv_deg", "elbow_flexion_deg"]):
        ours = np.interp(ref["time_s"], t, traj.q[:, 0, j].numpy() / DEG)
        err.append(np.sqrt(np.mean((ours - ref[col]) ** 2)))
    return err


@pytest.mark.parametrize(
    "integrator, substeps, rms_deg",
    [(SemiImplicitEuler(), 1, 2.0), (SemiImplicitEuler(), 2, 2.0), (RK4(), 2, 2.0)],
    ids=["semi-implicit", "semi-implicit-x2", "rk4-x2"],
)
def test_passive_simulation_matches_opensim_compliant(arms, integrator, substeps, rms_deg):
    # the bound: joint-angle RMS error over 0.3 s at most 2 deg. Measured: 0.05/0.35
    # (semi-implicit), 0.05/0.14 (x2), 0.17/1.12 (RK4 x2; RK4 at 1 sub-step gives 2.2 deg at the
    # elbow because its stages see the fibre length held at the step's start, see docs)
    traj = _passive_case(arms["compliant"], integrator, substeps)
    rms = _rms_deg(traj)
    assert max(rms) <= rms_deg, rms


def test_initial_fibre_state_matches_opensim(arms):
    ref = read_csv("thelen_forward_sim_passive.csv")
    traj = _passive_case(arms["compliant"])
    for j, name in enumerate(arms["compliant"].muscle_names):
        f_ref = ref[f"{name}_tendon_force_N"][0]
        f = traj.tendon_force_N[0, 0, j].item()
        assert abs(f - f_ref) <= max(0.01 * abs(f_ref), 0.5), (name, f, f_ref)


def test_rigid_tendon_passive_simulation_runs_close(arms):
    # reported in the docs; here only a sanity bound (the rigid model is an approximation)
    rms = _rms_deg(_passive_case(arms["rigid"]))
    assert max(rms) < 10.0, rms


@pytest.mark.parametrize("tendon", ["rigid", "compliant"])
def test_record_false_gives_the_final_state(arms, tendon):
    arm = arms[tendon]
    q0 = torch.tensor([[0.8, 1.4], [0.6, 1.0]], dtype=torch.float64)
    s0 = arm.rest_state(q0, 0.05)
    u = torch.rand(30, 2, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    traj = arm.rollout(s0, u, record=True)
    final = arm.rollout(s0, u, record=False)
    torch.testing.assert_close(traj.final_state.q, final.q)
    torch.testing.assert_close(traj.q[-1], final.q)
    assert traj.q.shape == (31, 2, 2) and traj.tendon_force_N.shape == (31, 2, 9)


@pytest.mark.parametrize("tendon", ["rigid", "compliant"])
def test_batch_elements_are_independent(arms, tendon):
    arm = arms[tendon]
    g = torch.Generator().manual_seed(1)
    q0 = torch.tensor([[0.8, 1.4], [0.6, 1.0], [1.2, 0.5]], dtype=torch.float64)
    u = torch.rand(20, 3, 9, dtype=torch.float64, generator=g)
    s0 = arm.rest_state(q0, 0.05)
    together = arm.rollout(s0, u, record=False).q
    for b in range(3):
        alone = arm.rollout(arm.rest_state(q0[b : b + 1], 0.05), u[:, b : b + 1], record=False).q
        torch.testing.assert_close(together[b : b + 1], alone, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("tendon", ["rigid", "compliant"])
def test_gradcheck_through_a_20_step_rollout(arms, tendon):
    arm = arms[tendon]
    q0 = torch.tensor([[0.8, 1.4]], dtype=torch.float64)
    s0 = arm.rest_state(q0, 0.1)
    u0 = torch.full((20, 1, 9), 0.3, dtype=torch.float64) + 0.02 * torch.arange(9.0).double()
    u0.requires_grad_(True)
    qd0 = torch.tensor([[0.3, -0.2]], dtype=torch.float64, requires_grad=True)

    def f(u, qd):
        s = s0.replace(qd=qd)
        out = arm.rollout(s, u, record=False)
        return torch.cat([out.q, out.qd], -1)

    assert torch.autograd.gradcheck(f, (u0, qd0), eps=1e-6, atol=1e-5, rtol=1e-4, fast_mode=True)


def test_activation_settles_to_the_excitation(arms):
    arm = arms["rigid"]
    s0 = arm.rest_state(torch.tensor([[0.8, 1.4]], dtype=torch.float64), 0.05)
    u = torch.full((300, 1, 9), 0.6, dtype=torch.float64)
    final = arm.rollout(s0, u, record=False)
    torch.testing.assert_close(
        final.activation, torch.full_like(final.activation, 0.6), atol=1e-4, rtol=0
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes(dtype):
    arm = Arm().to(dtype)
    s0 = arm.rest_state(torch.tensor([[0.8, 1.4]], dtype=dtype), 0.05)
    out = arm.rollout(s0, torch.full((10, 1, 9), 0.2, dtype=dtype), record=False)
    assert out.q.dtype == dtype and torch.isfinite(out.q).all()


def test_bad_inputs(arms):
    arm = arms["rigid"]
    q0 = torch.tensor([[0.8, 1.4]], dtype=torch.float64)
    s0 = arm.rest_state(q0, 0.05)
    with pytest.raises(ValueError, match=r"u must have shape \(T, 1, 9\)"):
        arm.rollout(s0, torch.zeros(5, 1, 8, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        arm.rollout(s0, torch.full((5, 1, 9), 1.5, dtype=torch.float64))
    with pytest.raises(ValueError, match="non-finite"):
        arm.rest_state(torch.tensor([[float("nan"), 1.0]], dtype=torch.float64), 0.05)
    with pytest.raises(ValueError, match=r"q must have shape \(batch, 2\)"):
        arm.rest_state(torch.zeros(3, dtype=torch.float64), 0.05)
    with pytest.raises(ValueError, match="activation must be in"):
        arm.rest_state(q0, 1.5)
    with pytest.raises(ValueError, match="dt must be positive"):
        Arm(dt=0.0)
