"""The rigid-tendon step with the batch as the last dimension, for the compiled rollout.

The plant's modules work on ``(batch, features)`` tensors. Compiled by TorchInductor for the
CPU, their kernels vectorize along the last, 9- or 2-wide dimension, and at large batch most of
each vector lane is wasted. This module computes the same step on ``(features, batch)`` tensors,
so that the generated loops run along the batch:

- geometry: the (I, J, M) monomial coefficients of `MuscleGeometry` contracted with the powers of
  the scaled joint angles, (I, B) and (J, B), plus TRIlong's and BRA's extra features;
- muscles: the library's own `RigidTendon.forces` and `ThelenMuscles.activation_rate`, which are
  elementwise, through a view of the muscles whose constants have shape (M, 1);
- skeleton: `Skeleton`'s fitted M(q) and V(q), the Christoffel symbols of M, gravity, the joint
  limits and damping, written out for the two joints;
- integration: semi-implicit Euler over the arm's sub-steps.

Only what `Arm.compile(layout="batch-last")` needs: the rigid tendon with the semi-implicit Euler
integrator. Powers are repeated products here and ``pow`` there, so the two paths agree to
rounding, not bit for bit (``tests/plant/test_batch_last.py``).
"""

from __future__ import annotations

import torch

from .muscle import MuscleConstants, RigidTendon, ThelenMuscles
from .skeleton import (
    _Q1_CENTRE_RAD,
    _Q1_DEGREE,
    _Q1_HALF_WIDTH_RAD,
    _Q2_HARMONICS,
    _smooth_ramp,
)

__all__ = ["supports", "step"]


def supports(arm) -> bool:
    """Whether ``arm`` can use the batch-last step: the rigid tendon, the semi-implicit Euler
    integrator and the library's own muscle, geometry and skeleton classes."""
    from .geometry import MuscleGeometry
    from .integrators import SemiImplicitEuler
    from .skeleton import Skeleton

    return (
        isinstance(arm.tendon, RigidTendon)
        and isinstance(arm.integrator, SemiImplicitEuler)
        and type(arm.muscles) is ThelenMuscles
        and type(arm.geometry) is MuscleGeometry
        and type(arm.skeleton) is Skeleton
    )


class _LaneMuscles:
    """The arm's muscles seen with (M, 1) constants, for (M, batch) tensors."""

    def __init__(self, muscles: ThelenMuscles):
        self._m = muscles
        self.curves = muscles.curves

    def constants(self, like: torch.Tensor) -> MuscleConstants:
        return MuscleConstants(*(c.unsqueeze(-1) for c in self._m.constants(like)))

    # ThelenMuscles' elementwise methods, run against the (M, 1) constants above
    clamp_activation = ThelenMuscles.clamp_activation
    activation_rate = ThelenMuscles.activation_rate
    fiber_geometry = ThelenMuscles.fiber_geometry
    rigid_fiber_length = ThelenMuscles.rigid_fiber_length
    active_force_length = ThelenMuscles.active_force_length
    passive_force_length = ThelenMuscles.passive_force_length
    force_velocity = ThelenMuscles.force_velocity


def _powers(s: torch.Tensor, degree: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``s^p`` and ``p s^(p-1)``, p = 0..degree, as (degree + 1, B), by repeated products."""
    P = [torch.ones_like(s), s][: degree + 1]
    for _ in range(2, degree + 1):
        P.append(P[-1] * s)
    dP = [torch.zeros_like(s)] + [p * P[p - 1] for p in range(1, degree + 1)]
    return torch.stack(P), torch.stack(dP)


def _contract(P1, dP1, P2, dP2, C: torch.Tensor):
    """``f_m = sum_ij C_ijm P1_i P2_j`` and its two derivatives, each (M, B)."""
    I, J, M = C.shape
    flat = C.permute(1, 2, 0).reshape(J * M, I)
    A = (flat @ P1).view(J, M, -1)
    dA = (flat @ dP1).view(J, M, -1)
    return (A * P2[:, None]).sum(0), (dA * P2[:, None]).sum(0), (A * dP2[:, None]).sum(0)


def _geometry(geo, q: torch.Tensor):
    """Lengths L (M, B) and dL/dq per joint, two (M, B) tensors, at q (2, B)."""
    basis = geo._basis
    C = geo.coef_monomial.to(q.dtype)
    s1 = (q[0] - basis.center_rad[0]) / basis.half_width_rad[0]
    s2 = (q[1] - basis.center_rad[1]) / basis.half_width_rad[1]
    P1, dP1 = _powers(s1, C.shape[0] - 1)
    P2, dP2 = _powers(s2, C.shape[1] - 1)
    L, d1, d2 = _contract(P1, dP1, P2, dP2, C)
    dL = [d1 / basis.half_width_rad[0], d2 / basis.half_width_rad[1]]
    if geo._extras:
        f, df = geo._extra_values(q, batch_last=True)  # (E, B)
        Ce = geo.extra_coef.to(q.dtype).T  # (M, E)
        joint = geo.extra_joint.to(q.dtype)  # (E, 2)
        L = L + Ce @ f
        dL = [dL[j] + Ce @ (joint[:, j : j + 1] * df) for j in range(2)]
    return L, dL


def _acceleration(sk, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """Joint accelerations (2, B) of eq. (6) at q, qd, tau (each (2, B))."""
    C = sk.coef_monomial.to(q.dtype)  # (I, H, 3): M11, M12, V
    d, floor = sk.M22.to(q.dtype), sk.schur_floor.to(q.dtype)
    P1, dP1 = _powers((q[0] - _Q1_CENTRE_RAD) / _Q1_HALF_WIDTH_RAD, _Q1_DEGREE)
    k = torch.arange(1, _Q2_HARMONICS + 1, dtype=q.dtype, device=q.device)[:, None]
    kq = k * q[1]
    c, s_ = torch.cos(kq), torch.sin(kq)
    one, zero = torch.ones_like(q[1:2]), torch.zeros_like(q[1:2])
    P2 = torch.cat([one, torch.stack([c, s_], 1).flatten(0, 1)])  # 1, cos q2, sin q2, ...
    dP2 = torch.cat([zero, torch.stack([-k * s_, k * c], 1).flatten(0, 1)])
    val, g1, g2 = _contract(P1, dP1, P2, dP2, C)  # (3, B) each
    g1 = g1 / _Q1_HALF_WIDTH_RAD
    m11_fit, b, _ = val
    db = (g1[1], g2[1])
    s_fit = m11_fit - b**2 / d
    r, dr = _smooth_ramp(s_fit - floor, floor)
    s = floor + r
    m11 = s + b**2 / d
    dm11 = tuple(
        dr * (g - 2 * b * dbk / d) + 2 * b * dbk / d
        for g, dbk in zip((g1[0], g2[0]), db, strict=True)
    )

    def dM(i: int, j: int, kk: int):  # d M_ij / d q_kk; M22 is constant
        if i == 0 and j == 0:
            return dm11[kk]
        return db[kk] if i != j else None

    Cqd = []
    for i in range(2):  # (C qd)_i = sum_jk 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k qd_j
        acc = torch.zeros_like(b)
        for j in range(2):
            for kk in range(2):
                for sign, term in ((1, dM(i, j, kk)), (1, dM(i, kk, j)), (-1, dM(j, kk, i))):
                    if term is not None:
                        acc = acc + (0.5 * sign) * term * qd[kk] * qd[j]
        Cqd.append(acc)
    rhs = [tau[i] - Cqd[i] - (g1[2] if i == 0 else g2[2]) for i in range(2)]  # eq. (6)
    tau_p = sk._passive_torque(q, qd, batch_last=True)
    r1, r2 = rhs[0] + tau_p[0], rhs[1] + tau_p[1]
    det = s * d
    return torch.stack([(d * r1 - b * r2) / det, (m11 * r2 - b * r1) / det])


def step(arm, q: torch.Tensor, qd: torch.Tensor, a: torch.Tensor, u: torch.Tensor):
    """One step of ``arm`` (dt, over its sub-steps) on (2, B), (2, B), (M, B), (M, B) tensors.

    The same recipe as ``Arm.step``: geometry -> activation -> muscle force -> joint torques ->
    skeleton -> semi-implicit Euler. Returns the new (q, qd, a).
    """
    muscles = _LaneMuscles(arm.muscles)
    h = arm.dt / arm.substeps
    for _ in range(arm.substeps):
        L, dL = _geometry(arm.geometry, q)
        v_mt = dL[0] * qd[0] + dL[1] * qd[1]  # eq. (4): v = -R qd with R = -dL/dq
        da = muscles.activation_rate(u, a)  # eq. (1)
        F = arm.tendon.forces(muscles, a, None, L, v_mt).tendon_force_N  # eqs. (2)-(3)
        tau = -torch.stack([(dL[0] * F).sum(0), (dL[1] * F).sum(0)])  # eq. (5): R^T F
        qdd = _acceleration(arm.skeleton, q, qd, tau)
        qd = qd + h * qdd
        a = a + h * da
        q = q + h * qd
    return q, qd, a
