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


PASSIVE_RUNS = {
    "semi-implicit": (CompliantTendon, SemiImplicitEuler, 1),
    "semi-implicit-x2": (CompliantTendon, SemiImplicitEuler, 2),
    "rk4-x2": (CompliantTendon, RK4, 2),
    "rigid": (RigidTendon, SemiImplicitEuler, 1),
}


@pytest.fixture(scope="module")
def passive_runs():
    """OpenSim's passive case run by each arm of PASSIVE_RUNS (float64, dt = 1 ms), cached."""
    cache = {}

    def run(name, dtype=torch.float64):
        if (name, dtype) not in cache:
            tendon, integrator, substeps = PASSIVE_RUNS[name]
            arm = Arm(tendon=tendon(), integrator=integrator(), substeps=substeps).to(dtype)
            cache[name, dtype] = _passive_case(arm, dtype)
        return cache[name, dtype]

    return run


def _passive_case(arm, dtype=torch.float64):
    case = read_json("thelen_forward_sim_cases.json")["cases"]["passive"]
    q0 = torch.tensor([case["q0_deg"]], dtype=dtype) * DEG
    state = arm.rest_state(q0, case["a0_all"])
    steps = int(round(case["t_end"] / arm.dt))
    u = torch.zeros(steps, 1, 9, dtype=dtype)
    with torch.no_grad():
        return arm.rollout(state, u)


def _at_reference_times(traj, values):
    ref = read_csv("thelen_forward_sim_passive.csv")
    return np.interp(ref["time_s"], traj.time_s.double().numpy(), values.double().numpy())


def _rms_deg(traj):
    ref = read_csv("thelen_forward_sim_passive.csv")
    err = []
    for j, col in enumerate(["shoulder_elv_deg", "elbow_flexion_deg"]):
        ours = _at_reference_times(traj, traj.q[:, 0, j] / DEG)
        err.append(np.sqrt(np.mean((ours - ref[col]) ** 2)))
    return err


def _max_tendon_force_error_N(traj, names):
    ref = read_csv("thelen_forward_sim_passive.csv")
    return max(
        np.abs(
            _at_reference_times(traj, traj.tendon_force_N[:, 0, k]) - ref[f"{m}_tendon_force_N"]
        ).max()
        for k, m in enumerate(names)
    )


# Measured against OpenSim's passive run (docs/validation.md's table, float64, this machine):
# joint-angle RMS shoulder / elbow (deg) and the largest tendon-force error over the 0.3 s and
# the 9 muscles (N). The bounds are about 1.5 times these.
@pytest.mark.parametrize(
    "name, rms_bound_deg, force_bound_N",
    [
        ("semi-implicit", (0.08, 0.53), 3.5),  # 0.052 / 0.350 deg, 2.35 N (DELT1)
        ("semi-implicit-x2", (0.075, 0.21), 1.9),  # 0.049 / 0.137 deg, 1.25 N (DELT1)
        ("rk4-x2", (0.25, 1.7), 3.9),  # 0.167 / 1.119 deg, 2.60 N (DELT1); RK4's stages see
        # the fibre length held at the step's start (operator splitting, docs/validation.md)
    ],
)
def test_passive_simulation_matches_opensim_compliant(
    arms, passive_runs, name, rms_bound_deg, force_bound_N
):
    traj = passive_runs(name)
    rms = _rms_deg(traj)
    assert rms[0] <= rms_bound_deg[0] and rms[1] <= rms_bound_deg[1], rms
    assert max(rms) <= 2.0  # the project's goal for the compliant model
    force_err = _max_tendon_force_error_N(traj, arms["compliant"].muscle_names)
    assert force_err <= force_bound_N, force_err


@pytest.mark.parametrize("rtol", [5e-4])  # measured: 3.0e-4 (TRIlong, 0.034 N of 113.8 N)
def test_initial_fibre_state_matches_opensim(arms, passive_runs, rtol):
    ref = read_csv("thelen_forward_sim_passive.csv")
    traj = passive_runs("semi-implicit")
    for j, name in enumerate(arms["compliant"].muscle_names):
        f_ref = ref[f"{name}_tendon_force_N"][0]
        f = traj.tendon_force_N[0, 0, j].item()
        assert abs(f - f_ref) <= rtol * abs(f_ref), (name, f, f_ref)


@pytest.mark.parametrize("rms_bound_deg, force_bound_N", [((0.72, 1.25), 36.0)])
def test_rigid_tendon_passive_simulation_runs_close(arms, passive_runs, rms_bound_deg,
                                                    force_bound_N):  # fmt: skip
    # measured: 0.477 / 0.822 deg RMS and 24.4 N (BIClong): the rigid tendon ignores a tendon
    # stretch of a few mm, which changes the passive fibre forces
    traj = passive_runs("rigid")
    rms = _rms_deg(traj)
    assert rms[0] <= rms_bound_deg[0] and rms[1] <= rms_bound_deg[1], rms
    assert _max_tendon_force_error_N(traj, arms["rigid"].muscle_names) <= force_bound_N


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


@pytest.mark.parametrize(
    "name, q_atol_deg, force_atol_N",
    [("semi-implicit", 1.6e-4, 0.02), ("rigid", 8e-5, 1e-3)],
)  # measured on OpenSim's passive case: 8.0e-5 deg, 0.010 N (compliant); 4.0e-5 deg, 4.6e-4 N
def test_float32_follows_float64(passive_runs, name, q_atol_deg, force_atol_N):
    t32, t64 = passive_runs(name, torch.float32), passive_runs(name)
    assert t32.q.dtype == torch.float32 and t64.q.dtype == torch.float64
    dq = (t32.q.double() - t64.q).abs().max() / DEG
    df = (t32.tendon_force_N.double() - t64.tendon_force_N).abs().max()
    assert dq <= q_atol_deg and df <= force_atol_N, (float(dq), float(df))
    assert (t32.q.double() - t64.q).abs().max() > 0  # really computed in float32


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
