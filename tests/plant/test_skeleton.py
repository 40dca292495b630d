"""The 2-DOF skeleton: OpenSim agreement, Lagrangian structure, energy, joint limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from numpy.polynomial import chebyshev as Ch

from neuromotor.plant.data import read_csv, read_json
from neuromotor.plant.skeleton import JointLimits, Skeleton

F64 = torch.float64
RANGE_DEG = ((0.0, 120.0), (0.0, 130.0))


@pytest.fixture(scope="module")
def skel() -> Skeleton:
    return Skeleton(limits=None).double()


@pytest.fixture(scope="module")
def grid():
    d = read_csv("mobl41_grid_dynamics_2dof.csv")
    q = np.radians(np.stack([d["shoulder_elv_deg"], d["elbow_flexion_deg"]], -1))
    return torch.tensor(q, dtype=F64), d


def _dense(q1_deg, q2_deg, n1=121, n2=131) -> torch.Tensor:
    q1 = torch.linspace(math.radians(q1_deg[0]), math.radians(q1_deg[1]), n1, dtype=F64)
    q2 = torch.linspace(math.radians(q2_deg[0]), math.radians(q2_deg[1]), n2, dtype=F64)
    return torch.stack(torch.meshgrid(q1, q2, indexing="ij"), -1).reshape(-1, 2)


def _random_states(n: int, seed: int, beyond_deg: float = 0.0):
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([math.radians(r[0] - beyond_deg) for r in RANGE_DEG], dtype=F64)
    hi = torch.tensor([math.radians(r[1] + beyond_deg) for r in RANGE_DEG], dtype=F64)
    q = lo + (hi - lo) * torch.rand(n, 2, generator=g, dtype=F64)
    qd = 3.0 * torch.randn(n, 2, generator=g, dtype=F64)
    return q, qd


# ---------------------------------------------------------------------------- OpenSim agreement
# Bounds near docs/validation.md's measured maxima over the 182 grid postures (float64):
# M11 4.4e-6, M12 = M21 1.3e-5 relative, M22 2e-16 (a constant); G1 0.74 mN m, G2 0.026 mN m.
@pytest.mark.parametrize(
    "entry, ij, rel_tol", [("M11", (0, 0), 1e-5), ("M12", (0, 1), 2.5e-5), ("M21", (1, 0), 2.5e-5),
                           ("M22", (1, 1), 1e-14)]
)  # fmt: skip
def test_mass_matrix_matches_opensim(skel, grid, entry, ij, rel_tol):
    q, d = grid
    M = skel.mass_matrix(q)[:, ij[0], ij[1]].numpy()
    rel = np.abs(M / d[entry] - 1.0)
    assert rel.max() < rel_tol
    assert skel.fit_report()[entry] == pytest.approx(rel.max(), rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("tol_Nm", [(1.5e-3, 5e-5)])
def test_gravity_matches_opensim(skel, grid, tol_Nm):
    q, d = grid
    g = np.stack([d["gravity_genforce_shoulder_Nm"], d["gravity_genforce_elbow_Nm"]], -1)
    G = skel.gravity(q).numpy()
    err = np.abs(G + g).max(0)  # G is the left-hand-side term, G = -g
    assert (err < np.array(tol_Nm)).all(), err
    report = skel.fit_report()
    assert report["gravity_shoulder_Nm"] == pytest.approx(err[0], rel=1e-9)
    assert report["gravity_elbow_Nm"] == pytest.approx(err[1], rel=1e-9)
    assert report["gravity_Nm"] == pytest.approx(err.max(), rel=1e-9)
    # OpenSim's second column, from finite differences of the potential energy, agrees too
    g_pe = np.stack(
        [d["gravity_genforce_shoulder_Nm_from_PE"], d["gravity_genforce_elbow_Nm_from_PE"]], -1
    )
    assert (np.abs(G + g_pe).max(0) < np.array(tol_Nm)).all()


def _potential_from_kinematics(d_kin) -> tuple[np.ndarray, np.ndarray]:
    """g * (m y_COM) of the humerus and of the forearm with the hand, on the grid, J.

    From OpenSim data other than the dynamics table: the bodies' masses
    (segments_mobl41.json) and their COM heights in the thorax frame (the kinematics table; y is
    vertical, up).
    """
    bodies = read_json("segments_mobl41.json")["bodies"]
    m_forearm = sum(bodies[b]["mass"] for b in ("ulna", "radius", "proximal_row", "hand"))
    g = 9.80665
    return (
        g * bodies["humerus"]["mass"] * d_kin["humerus_com_y"],
        g * m_forearm * d_kin["forearm_hand_com_y"],
    )


@pytest.mark.parametrize("tol_elbow_Nm, tol_shoulder_Nm", [(6e-5, 0.15)])
def test_gravity_is_the_slope_of_the_opensim_body_heights(skel, grid, tol_elbow_Nm,
                                                          tol_shoulder_Nm):  # fmt: skip
    """G = dV/dq with V from OpenSim's masses and COM positions, not from its dynamics table.

    The forearm turns about an axis fixed in the humerus, so at a fixed shoulder angle its COM
    height is exactly ``a + b cos q2 + c sin q2``: fitted per grid row and differentiated, it
    gives the elbow torque (measured: within 3.1e-5 N m of the skeleton's over the grid). Not a
    textbook pendulum: with the arm hanging (q = 0) the forearm COM is not below the elbow axis
    and the elbow torque is 0.263 N m. The shoulder torque from the humerus and forearm COMs
    (degree-8 Chebyshev fit along the shoulder angle) misses the shoulder girdle (clavicle and
    scapula, 0.86 kg, which move with shoulder_elv through coupler constraints): measured 0.099
    N m off, 0.8% of the largest shoulder torque.
    """
    q, d = grid
    kin = read_csv("mobl41_grid_kinematics_thorax_frame.csv")
    for col in ("shoulder_elv_deg", "elbow_flexion_deg"):
        assert np.array_equal(kin[col], d[col])
    q1, q2 = np.unique(kin["shoulder_elv_deg"]), np.unique(kin["elbow_flexion_deg"])
    assert kin["shoulder_elv_deg"].reshape(len(q1), len(q2))[:, 0].tolist() == q1.tolist()
    V_humerus, V_forearm = (v.reshape(len(q1), len(q2)) for v in _potential_from_kinematics(kin))
    G = skel.gravity(q).numpy().reshape(len(q1), len(q2), 2)

    x2 = np.radians(q2)
    basis = np.stack([np.ones_like(x2), np.cos(x2), np.sin(x2)], 1)
    coef = np.linalg.lstsq(basis, V_forearm.T, rcond=None)[0]
    assert np.abs(basis @ coef - V_forearm.T).max() < 1e-4  # a rotation about a fixed axis
    dV2 = (np.stack([0 * x2, -np.sin(x2), np.cos(x2)], 1) @ coef).T
    assert np.abs(dV2 - G[..., 1]).max() < tol_elbow_Nm
    assert G[0, 0, 1] == pytest.approx(dV2[0, 0], abs=tol_elbow_Nm)
    assert dV2[0, 0] > 0.25  # hanging: non-zero

    x1 = np.radians(q1)
    coef1 = Ch.chebfit(x1, V_humerus + V_forearm, 8)
    dV1 = Ch.chebval(x1, Ch.chebder(coef1)).T  # (shoulder, elbow)
    assert np.abs(dV1 - G[..., 0]).max() < tol_shoulder_Nm
    assert dV1[0, 0] > 1.0 and G[0, 0, 0] > 1.0  # hanging: non-zero


# ---------------------------------------------------------------------------- structure of M
@pytest.mark.parametrize(
    "q1_deg, q2_deg, min_eig",
    [
        (RANGE_DEG[0], RANGE_DEG[1], 0.013),  # the joint range
        ((-90.0, 210.0), (-180.0, 180.0), 0.012),  # fitted form unaltered here
        ((-180.0, 300.0), (-360.0, 360.0), 0.0),  # far out, where the Schur floor acts
    ],
)
def test_mass_matrix_positive_definite(skel, q1_deg, q2_deg, min_eig):
    # M is built symmetric (M_21 is M_12), so only its definiteness is checked
    M = skel.mass_matrix(_dense(q1_deg, q2_deg))
    eig = torch.linalg.eigvalsh(M)
    assert eig.min() > min_eig
    det = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] ** 2
    assert det.min() >= skel.schur_floor * skel.M22 * (1 - 1e-9)


@pytest.mark.parametrize("beyond_deg, seed", [(0.0, 0), (60.0, 1), (400.0, 2)])
def test_mass_matrix_derivative_matches_autograd(skel, beyond_deg, seed):
    q, _ = _random_states(16, seed, beyond_deg)
    dM = skel.mass_matrix_derivative(q)
    J = torch.autograd.functional.jacobian(lambda x: skel.mass_matrix(x).sum(0), q)  # (2,2,n,2)
    torch.testing.assert_close(dM, J.permute(2, 0, 1, 3), rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("seed, h, tol", [(0, 1e-5, 1e-8), (1, 1e-5, 1e-8)])
def test_mdot_minus_2c_is_skew_symmetric(skel, seed, h, tol):
    q, qd = _random_states(32, seed)
    Mdot_fd = (skel.mass_matrix(q + h * qd) - skel.mass_matrix(q - h * qd)) / (2 * h)
    Mdot = torch.einsum("bijk,bk->bij", skel.mass_matrix_derivative(q), qd)
    torch.testing.assert_close(Mdot, Mdot_fd, rtol=0, atol=tol)
    N = Mdot_fd - 2 * skel.coriolis_matrix(q, qd)
    assert (N + N.transpose(-1, -2)).abs().max() < tol
    N_exact = Mdot - 2 * skel.coriolis_matrix(q, qd)
    assert (N_exact + N_exact.transpose(-1, -2)).abs().max() < 1e-14


@pytest.mark.parametrize("seed", [0, 1])
def test_coriolis_term_matches_lagrange_equations(skel, seed):
    # C qd = M_dot qd - dT/dq (Euler-Lagrange with T = qd^T M qd / 2)
    q, qd = _random_states(8, seed)
    q = q.requires_grad_()
    (dT_dq,) = torch.autograd.grad(skel.kinetic_energy(q, qd).sum(), q)
    Mdot = torch.einsum("bijk,bk->bij", skel.mass_matrix_derivative(q), qd)
    expected = (Mdot @ qd.unsqueeze(-1)).squeeze(-1) - dT_dq
    Cqd = (skel.coriolis_matrix(q, qd) @ qd.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(Cqd.detach(), expected.detach(), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("beyond_deg, seed", [(0.0, 0), (90.0, 1)])
def test_gravity_is_gradient_of_potential(skel, beyond_deg, seed):
    q, _ = _random_states(16, seed, beyond_deg)
    q = q.requires_grad_()
    (dV,) = torch.autograd.grad(skel.potential_energy(q).sum(), q)
    torch.testing.assert_close(skel.gravity(q).detach(), dV, rtol=1e-10, atol=1e-12)
    assert skel.potential_energy(torch.zeros(1, 2, dtype=F64)).abs().item() < 1e-12


# ---------------------------------------------------------------------------- dynamics
def _rk4(f, q, qd, dt):
    k1q, k1v = qd, f(q, qd)
    k2q, k2v = qd + 0.5 * dt * k1v, f(q + 0.5 * dt * k1q, qd + 0.5 * dt * k1v)
    k3q, k3v = qd + 0.5 * dt * k2v, f(q + 0.5 * dt * k2q, qd + 0.5 * dt * k2v)
    k4q, k4v = qd + dt * k3v, f(q + dt * k3q, qd + dt * k3v)
    return (q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
            qd + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))  # fmt: skip


@pytest.mark.parametrize("dt, duration, rel_tol", [(1e-3, 1.0, 1e-6)])
def test_energy_conserved_without_torque(skel, dt, duration, rel_tol):
    """tau = 0, no damping, no limits: total energy drift relative to the peak kinetic energy."""
    # swings that stay within shoulder_elv -75..60 deg (free falls from higher go chaotic and
    # far outside the fitted range)
    q = torch.tensor([[40.0, 60.0], [10.0, 120.0], [30.0, 10.0]], dtype=F64).deg2rad()
    qd = torch.tensor([[0.0, 0.0], [-1.0, 4.0], [2.0, 0.0]], dtype=F64)
    tau = torch.zeros_like(q)

    def f(q, qd):
        return skel.acceleration(q, qd, tau, passive=False)

    E0 = skel.kinetic_energy(q, qd) + skel.potential_energy(q)
    drift, T_max = torch.zeros(3, dtype=F64), skel.kinetic_energy(q, qd)
    for _ in range(round(duration / dt)):
        q, qd = _rk4(f, q, qd, dt)
        T = skel.kinetic_energy(q, qd)
        drift = torch.maximum(drift, (T + skel.potential_energy(q) - E0).abs())
        T_max = torch.maximum(T_max, T)
    assert (T_max > 1.0).all()  # the arm really moved (peak kinetic energy, J)
    assert (drift / T_max).max() < rel_tol


@pytest.mark.parametrize("seed", [0, 1])
def test_acceleration_solves_equation_6(seed):
    skel = Skeleton(damping_Nms_per_rad=0.1).double()
    q, qd = _random_states(16, seed, beyond_deg=5.0)
    tau = 20.0 * torch.randn(16, 2, generator=torch.Generator().manual_seed(seed), dtype=F64)
    qdd = skel.acceleration(q, qd, tau)
    lhs = (skel.mass_matrix(q) @ qdd.unsqueeze(-1)).squeeze(-1)
    lhs = lhs + (skel.coriolis_matrix(q, qd) @ qd.unsqueeze(-1)).squeeze(-1) + skel.gravity(q)
    torch.testing.assert_close(lhs, tau + skel.passive_torque(q, qd), rtol=1e-11, atol=1e-10)


def test_gradcheck_acceleration():
    skel = Skeleton(damping_Nms_per_rad=0.1).double()
    w, (up1, up2) = skel.limits.transition_rad, skel.limits.upper_rad
    # inside the range, in the limit transitions, and beyond them
    q = torch.tensor(
        [[1.0, 1.2], [-0.4 * w, up2 + 0.6 * w], [up1 + 3 * w, -2 * w]], dtype=F64
    ).requires_grad_()
    qd = torch.tensor([[0.5, -1.0], [2.0, 1.0], [-1.5, 0.3]], dtype=F64, requires_grad=True)
    tau = torch.tensor([[3.0, -2.0], [0.0, 5.0], [10.0, 1.0]], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(skel.acceleration, (q, qd, tau), eps=1e-7, atol=1e-6)


def test_float32_and_dtype_follow_input():
    skel = Skeleton()
    q, qd = _random_states(4, 0)
    qdd32 = skel.acceleration(q.float(), qd.float(), torch.zeros(4, 2))
    qdd64 = skel.acceleration(q, qd, torch.zeros(4, 2, dtype=F64))
    assert qdd32.dtype == torch.float32 and qdd64.dtype == F64
    torch.testing.assert_close(qdd32.double(), qdd64, rtol=1e-4, atol=1e-3)


# ---------------------------------------------------------------------------- passive torques
def test_limit_torque_exactly_zero_inside_range():
    skel = Skeleton().double()
    q, qd = _random_states(256, 3)
    lim = skel.limits
    edges = torch.tensor([lim.lower_rad, lim.upper_rad], dtype=F64)  # on the limits
    q, qd = torch.cat([q, edges]), torch.cat([qd, torch.ones(2, 2, dtype=F64)])
    assert torch.equal(skel.passive_torque(q, qd), torch.zeros_like(q))


@pytest.mark.parametrize("joint, side", [(0, "lower"), (0, "upper"), (1, "lower"), (1, "upper")])
def test_limit_torque_pushes_back_outside(joint, side):
    lim = JointLimits()
    skel = Skeleton(limits=lim).double()
    sign = -1.0 if side == "lower" else 1.0  # direction out of the range
    edge = (lim.lower_rad if side == "lower" else lim.upper_rad)[joint]
    x = torch.tensor([0.2, 0.5, 1.0, 2.0, 10.0], dtype=F64) * lim.transition_rad
    q = torch.full((5, 2), 1.0, dtype=F64)
    q[:, joint] = edge + sign * x
    tau = skel.passive_torque(q, torch.zeros_like(q))
    assert (-sign * tau[:, joint] > 0).all() and (tau[:, 1 - joint] == 0).all()
    assert (torch.diff(tau[:, joint].abs()) > 0).all()  # grows with the penetration
    beyond = x >= lim.transition_rad  # linear spring once the transition is passed
    torch.testing.assert_close(
        tau[beyond, joint].abs(), lim.stiffness_Nm_per_rad * x[beyond], rtol=1e-12, atol=0
    )
    # the damper opposes motion beyond the limit
    qd = torch.zeros_like(q)
    qd[:, joint] = sign
    assert (-sign * (skel.passive_torque(q, qd) - tau)[:, joint] > 0).all()


@pytest.mark.parametrize("push_Nm, max_overshoot_deg", [(50.0, 1.0)])
def test_limits_hold_a_push_from_rest(push_Nm, max_overshoot_deg):
    """Gravity-compensated 50 N m push into each of the four limits, starting at the limit."""
    lim = JointLimits()
    skel = Skeleton(limits=lim).double()
    q, push = torch.full((4, 2), 1.0, dtype=F64), torch.zeros(4, 2, dtype=F64)
    for n, (joint, side) in enumerate([(0, -1), (0, 1), (1, -1), (1, 1)]):
        q[n, joint] = (lim.lower_rad if side < 0 else lim.upper_rad)[joint]
        push[n, joint] = side * push_Nm
    qd = torch.zeros_like(q)
    lo, hi = torch.tensor(lim.lower_rad, dtype=F64), torch.tensor(lim.upper_rad, dtype=F64)

    def f(q, qd):
        return skel.acceleration(q, qd, skel.gravity(q) + push)

    peak = torch.zeros(4, dtype=F64)
    for _ in range(300):  # 0.15 s at 0.5 ms
        q, qd = _rk4(f, q, qd, 5e-4)
        peak = torch.maximum(peak, torch.maximum(lo - q, q - hi).amax(1))
    assert math.degrees(peak.max()) < max_overshoot_deg


@pytest.mark.parametrize("damping", [0.0, 0.1, 2.0])
def test_joint_damping_inside_range(damping):
    skel = Skeleton(damping_Nms_per_rad=damping).double()
    q, qd = _random_states(8, 4)
    torch.testing.assert_close(skel.passive_torque(q, qd), -damping * qd, rtol=0, atol=0)


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "method, args, match",
    [
        ("mass_matrix", [(3,)], r"q must have shape \(batch, 2\), got \(3,\)"),
        ("gravity", [(3, 3)], r"q must have shape \(batch, 2\), got \(3, 3\)"),
        ("coriolis_matrix", [(3, 2), (4, 2)], r"qd must have shape \(3, 2\), got \(4, 2\)"),
        ("acceleration", [(3, 2), (3, 2), (3, 1)], r"tau must have shape \(3, 2\), got \(3, 1\)"),
        ("passive_torque", [(2, 2), (2, 2, 1)], r"qd must have shape \(2, 2\)"),
    ],
)
def test_bad_shapes_raise(method, args, match):
    skel = Skeleton()
    with pytest.raises(ValueError, match=match):
        getattr(skel, method)(*[torch.zeros(s) for s in args])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"lower_rad": (0.0, 2.0), "upper_rad": (1.0, 1.0)}, "lower_rad < upper_rad"),
        ({"lower_rad": (0.0,)}, "lower_rad must be two"),
        ({"stiffness_Nm_per_rad": -1.0}, "stiffness_Nm_per_rad"),
        ({"transition_rad": 0.0}, "transition_rad"),
        ({"damping_Nms_per_rad": float("nan")}, "damping_Nms_per_rad"),
    ],
)
def test_bad_limits_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        JointLimits(**kwargs)


def test_bad_skeleton_options_raise():
    with pytest.raises(ValueError, match="damping_Nms_per_rad"):
        Skeleton(damping_Nms_per_rad=-0.1)
    with pytest.raises(ValueError, match="limits must be a JointLimits"):
        Skeleton(limits="soft")
