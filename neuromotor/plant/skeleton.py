"""The Lagrangian 2-DOF arm skeleton fitted to OpenSim (MoBL-ARMS 4.1), paper eq. (6).

``M(q) qdd + C(q, qd) qd + G(q) = tau + tau_passive``.

The mass matrix and the potential are fitted to OpenSim's effective 2x2 mass matrix and gravity
over shoulder_elv 0..120 deg x elbow_flexion 0..130 deg (packaged
``mobl41_grid_dynamics_2dof.csv``). A textbook two-link model with constant parameters cannot
reach a few percent there (the shoulder girdle moves with shoulder elevation and the two axes are
4.6 deg apart), so the form keeps only what rigid-body kinematics guarantees:

- the forearm rotates about an axis fixed in the humerus, so ``M22`` is a constant (its inertia
  about that axis), ``M11`` and ``M12`` are trigonometric polynomials of degree 2 in the elbow
  angle, and the potential ``V`` is of degree 1 in it;
- every coefficient is a smooth function of the shoulder angle (girdle rhythm), here a Chebyshev
  polynomial in ``q1``.

Positive definiteness holds for every ``q``: ``M = [[s + b^2/d, b], [b, d]]`` with ``d = M22 > 0``,
``b = M12`` and the Schur complement ``s = M11 - b^2/d`` passed through a smooth floor that is the
identity wherever ``s`` exceeds half its smallest value on the data grid (so it changes nothing on
the joint range) and keeps ``s`` positive elsewhere. Then ``det M = s d > 0``. The floor is
inactive (``M`` is exactly the fitted form) for shoulder_elv in [-120, 240] deg at any elbow
angle; the elbow dependence is periodic, while the shoulder polynomials grow far outside the
fitted range, which the joint limits keep the arm away from.

Coriolis/centrifugal terms come from the Christoffel symbols of this ``M`` (so ``M_dot - 2C`` is
skew-symmetric exactly), and gravity is the gradient of the fitted potential (conservative).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from ._basis import ChebyshevBasis2D, chebyshev_to_monomial, contract, fit_linear, powers
from ._cache import per_dtype
from .data import read_csv

__all__ = ["JointLimits", "Skeleton"]

_DATA_FILE = "mobl41_grid_dynamics_2dof.csv"
_Q1_DEGREE = 6  # Chebyshev degree in shoulder_elv
_Q2_HARMONICS = 2  # highest elbow harmonic of M (V uses harmonics <= 1)
_Q1_CENTRE_RAD = math.radians(60.0)  # maps shoulder_elv 0..120 deg to [-1, 1]
_Q1_HALF_WIDTH_RAD = math.radians(60.0)


# --------------------------------------------------------------------------- smooth switches
def _psi(u: torch.Tensor) -> torch.Tensor:
    """exp(-1/u) for u > 0, else 0: C-infinity, flat at 0 (1e-3 cut-off is exp(-1000) = 0.0)."""
    pos = u > 1e-3
    return torch.where(pos, torch.exp(-1.0 / torch.where(pos, u, torch.ones_like(u))), 0.0 * u)


def _smooth_step(u: torch.Tensor) -> torch.Tensor:
    """C-infinity step: 0 for u <= 0, 1 for u >= 1, monotone in between."""
    a, b = _psi(u), _psi(1.0 - u)
    return a / (a + b)


def _smooth_ramp(x: torch.Tensor, width: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``r = x S(x / width)`` (0 for x <= 0, x for x >= width) and ``dr/dx``."""
    u = x / width
    S = _smooth_step(u)
    # dS/du = S (1 - S) (1/u^2 + 1/(1-u)^2) on (0, 1), 0 outside
    inside = (u > 1e-3) & (u < 1.0 - 1e-3)
    u_s = torch.where(inside, u, torch.full_like(u, 0.5))
    dS = torch.where(inside, S * (1 - S) * (1 / u_s**2 + 1 / (1 - u_s) ** 2), 0.0 * u)
    return x * S, S + u * dS


# --------------------------------------------------------------------------- basis
@dataclass(frozen=True)
class _ShoulderChebyshevElbowFourier:
    """Features ``T_i(s1) h_m(q2)``, ``h = (1, cos q2, sin q2, cos 2 q2, sin 2 q2, ...)``."""

    q1_degree: int
    q2_harmonics: int

    @property
    def _q1(self) -> ChebyshevBasis2D:
        return ChebyshevBasis2D(
            (self.q1_degree, 0), (_Q1_CENTRE_RAD, 0.0), (_Q1_HALF_WIDTH_RAD, 1.0)
        )

    @property
    def harmonic(self) -> np.ndarray:
        """Elbow harmonic of each feature, (K,)."""
        h = [0] + [k for k in range(1, self.q2_harmonics + 1) for _ in range(2)]
        return np.tile(np.array(h), self.q1_degree + 1)

    def features_np(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T, dT = self._q1.features_np(q)
        h, dh = [np.ones_like(q[:, 1])], [np.zeros_like(q[:, 1])]
        for k in range(1, self.q2_harmonics + 1):
            c, s = np.cos(k * q[:, 1]), np.sin(k * q[:, 1])
            h += [c, s]
            dh += [-k * s, k * c]
        return self._combine(T, dT[..., 0], np.stack(h, -1), np.stack(dh, -1), np.stack)

    def features(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        T, dT = self._q1.features(q)
        q2 = q[:, 1]
        h, dh = [torch.ones_like(q2)], [torch.zeros_like(q2)]
        for k in range(1, self.q2_harmonics + 1):
            c, s = torch.cos(k * q2), torch.sin(k * q2)
            h += [c, s]
            dh += [-k * s, k * c]
        return self._combine(T, dT[..., 0], torch.stack(h, -1), torch.stack(dh, -1), torch.stack)

    @staticmethod
    def _combine(T, dT1, h, dh, stack):
        n = T.shape[0]
        phi = (T[:, :, None] * h[:, None, :]).reshape(n, -1)
        d1 = (dT1[:, :, None] * h[:, None, :]).reshape(n, -1)
        d2 = (T[:, :, None] * dh[:, None, :]).reshape(n, -1)
        return phi, stack([d1, d2], -1)


_BASIS = _ShoulderChebyshevElbowFourier(_Q1_DEGREE, _Q2_HARMONICS)


def _grid_data() -> tuple[np.ndarray, dict[str, np.ndarray]]:
    d = read_csv(_DATA_FILE)
    q = np.radians(np.stack([d["shoulder_elv_deg"], d["elbow_flexion_deg"]], -1))
    return q, d


@cache
def _fit() -> tuple[np.ndarray, float, float]:
    """Fit once (float64 NumPy): coefficients (K, 3) of [M11, M12, V], M22, Schur floor."""
    q, d = _grid_data()
    phi, dphi = _BASIS.features_np(q)
    M22 = float(np.mean(d["M22"]))
    c_M = fit_linear(phi, np.stack([d["M11"], 0.5 * (d["M12"] + d["M21"])], -1))
    # G = dV/dq = -g: the data's g is the right-hand-side generalized force (M qdd = tau + g).
    G = -np.stack([d["gravity_genforce_shoulder_Nm"], d["gravity_genforce_elbow_Nm"]], -1)
    low = _BASIS.harmonic <= 1  # the potential of a body turning about a fixed axis
    c_V = np.zeros(phi.shape[1])
    c_V[low] = fit_linear(phi[:, low], None, dphi[:, low], G)
    c_V[0] -= _BASIS.features_np(np.zeros((1, 2)))[0][0] @ c_V  # V(0, 0) = 0
    schur = d["M11"] - d["M12"] ** 2 / M22
    return np.concatenate([c_M, c_V[:, None]], -1), M22, 0.25 * float(schur.min())


# --------------------------------------------------------------------------- joint limits
@dataclass(frozen=True)
class JointLimits:
    """Smooth passive joint-limit torques: a ligament-like spring and damper beyond each limit.

    For a penetration ``x`` rad beyond a limit the joint gets a restoring torque ``k x S(x / w)``
    and a damping torque ``-c S(x / w) qd``, where ``S`` is a C-infinity step (0 for x <= 0,
    1 for x >= w, built from exp(-1/u)). The torque is therefore
    exactly zero inside the range (the plant equals the OpenSim reference there), a linear spring
    of stiffness ``k`` from ``w`` beyond the limit, and infinitely differentiable everywhere, so
    gradients pass through it. The damper is phased in with the spring (as in OpenSim's
    CoordinateLimitForce) and always dissipates.

    Defaults: ``k`` = 100 N m/deg (5730 N m/rad, the stiffness of MoBL-ARMS 4.1's ligament
    CoordinateLimitForces), ``w`` = 0.5 deg, ``c`` = 10 N m s/rad. A steady 50 N m push settles
    0.50 deg beyond a limit, a 50 N m push from rest at the limit peaks at 0.7-0.9 deg, and a
    50 N m push from rest 20 deg inside (hitting the limit at speed) peaks at 2.8-4.1 deg. The
    local stiffness peaks at 1.94 k inside the transition; with the smallest eigenvalue of M on
    the range (0.0132 kg m^2) the fastest limit mode is about 920 rad/s, stable for
    semi-implicit Euler and RK4 at dt = 1 ms.

    Attributes:
        lower_rad: lower limits (shoulder_elv, elbow_flexion), rad (0, 0 deg).
        upper_rad: upper limits, rad (120, 130 deg).
        stiffness_Nm_per_rad: spring stiffness k beyond the limit, N m/rad.
        transition_rad: smoothing width w over which spring and damper phase in, rad.
        damping_Nms_per_rad: damping c beyond the limit, N m s/rad.
    """

    lower_rad: tuple[float, float] = (0.0, 0.0)
    upper_rad: tuple[float, float] = (math.radians(120.0), math.radians(130.0))
    stiffness_Nm_per_rad: float = 100.0 * 180.0 / math.pi
    transition_rad: float = math.radians(0.5)
    damping_Nms_per_rad: float = 10.0

    def __post_init__(self) -> None:
        for name in ("lower_rad", "upper_rad"):
            v = getattr(self, name)
            if len(v) != 2 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{name} must be two finite angles (rad), got {v!r}")
        if not all(lo < hi for lo, hi in zip(self.lower_rad, self.upper_rad, strict=True)):
            raise ValueError(f"need lower_rad < upper_rad, got {self.lower_rad}, {self.upper_rad}")
        if not (self.stiffness_Nm_per_rad >= 0 and math.isfinite(self.stiffness_Nm_per_rad)):
            raise ValueError(f"stiffness_Nm_per_rad must be >= 0, got {self.stiffness_Nm_per_rad}")
        if not (self.transition_rad > 0 and math.isfinite(self.transition_rad)):
            raise ValueError(f"transition_rad must be > 0, got {self.transition_rad}")
        if not (self.damping_Nms_per_rad >= 0 and math.isfinite(self.damping_Nms_per_rad)):
            raise ValueError(f"damping_Nms_per_rad must be >= 0, got {self.damping_Nms_per_rad}")


# --------------------------------------------------------------------------- skeleton
def _check(x: torch.Tensor, name: str, batch: int | None = None) -> torch.Tensor:
    if not torch.is_tensor(x):
        raise ValueError(f"{name} must be a tensor of shape (batch, 2), got {type(x).__name__}")
    if x.ndim != 2 or x.shape[1] != 2 or (batch is not None and x.shape[0] != batch):
        want = f"({'batch' if batch is None else batch}, 2)"
        raise ValueError(f"{name} must have shape {want}, got {tuple(x.shape)}")
    return x


class _Terms(NamedTuple):
    """The fitted terms of eq. (6) at a batch of postures, entry by entry (each (batch,)).

    ``M = [[m11, m12], [m12, m22]]`` (m22 a constant, broadcast), ``dm11``/``dm12``: their
    derivatives by (q1, q2) (dM22/dq = 0), ``det = det M``, ``V`` the potential, ``G`` its
    gradient (q1, q2).
    """

    m11: torch.Tensor
    m12: torch.Tensor
    m22: torch.Tensor
    dm11: tuple[torch.Tensor, torch.Tensor]
    dm12: tuple[torch.Tensor, torch.Tensor]
    det: torch.Tensor
    V: torch.Tensor
    G: tuple[torch.Tensor, torch.Tensor]


def _schur_floor(
    s_fit: torch.Tensor, floor: torch.Tensor, identity_from: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The floored Schur complement ``s = floor + r(s_fit - floor)`` and ``ds / ds_fit``.

    The identity (``ds/ds_fit = 1``) wherever ``s_fit >= (2 - 1e-3) floor``: on and near the
    joint range. The eager step checks that once per call and then skips the ramp (the same
    numbers to rounding: the ramp is exactly the identity there), returning None for the
    derivative; under ``torch.compile`` or off the CPU the ramp is always evaluated.
    ``identity_from``: ``(2 - 1e-3) floor``, if the caller has it.
    """
    if identity_from is None:
        identity_from = (2.0 - 1e-3) * floor
    if (
        not torch.compiler.is_compiling()
        and s_fit.device.type == "cpu"
        and torch.equal(s_fit.clamp(min=identity_from), s_fit)
    ):
        return s_fit, None
    r, dr = _smooth_ramp(s_fit - floor, floor)
    return floor + r, dr


class Skeleton(nn.Module):
    """Rigid-body dynamics of the 2-DOF arm (shoulder_elv, elbow_flexion), eq. (6).

    ``M(q) qdd + C(q, qd) qd + G(q) = tau + tau_passive``, with ``M`` and ``V`` fitted to OpenSim
    at construction (see the module docstring; ``fit_report()`` gives the residuals).

    Args:
        limits: passive joint-limit torques, or None for none.
        damping_Nms_per_rad: viscous joint damping at both joints, N m s/rad. Default 0: the
            reduced OpenSim reference model has no joint damping (its CoordinateLimitForces were
            removed) and the muscles' force-velocity relation already dissipates; the full
            MoBL-ARMS 4.1 model uses 0.001745 N m s/deg = 0.1 N m s/rad.
    """

    def __init__(
        self,
        limits: JointLimits | None = JointLimits(),
        damping_Nms_per_rad: float = 0.0,
    ) -> None:
        super().__init__()
        if limits is not None and not isinstance(limits, JointLimits):
            raise ValueError(f"limits must be a JointLimits or None, got {type(limits).__name__}")
        if not (damping_Nms_per_rad >= 0 and math.isfinite(damping_Nms_per_rad)):
            raise ValueError(f"damping_Nms_per_rad must be >= 0, got {damping_Nms_per_rad!r}")
        coef, M22, floor = _fit()
        f64 = torch.float64
        self.register_buffer("coef", torch.tensor(coef, dtype=f64))  # (K, 3): M11, M12, V
        # the same coefficients with the shoulder factor in monomials of s1: (I, H, 3), the
        # fast evaluation path (H = 1 + 2 x harmonics elbow factors)
        n_h = 1 + 2 * _Q2_HARMONICS
        cheb = coef.reshape(_Q1_DEGREE + 1, n_h, 3)
        mono = np.einsum("ihc,ip->phc", cheb, chebyshev_to_monomial(_Q1_DEGREE))
        self.register_buffer("coef_monomial", torch.tensor(mono, dtype=f64))
        self.register_buffer("M22", torch.tensor(M22, dtype=f64))  # kg m^2
        self.register_buffer("schur_floor", torch.tensor(floor, dtype=f64))  # kg m^2
        self.limits = limits
        self.damping_Nms_per_rad = float(damping_Nms_per_rad)
        if limits is not None:
            self.register_buffer("lower_rad", torch.tensor(limits.lower_rad, dtype=f64))
            self.register_buffer("upper_rad", torch.tensor(limits.upper_rad, dtype=f64))

    # ------------------------------------------------------------------ fitted terms
    def _consts(self, like: torch.Tensor) -> dict:
        """The buffers in ``like``'s dtype and device, with derived constants (cached)."""

        def build():
            f = {"dtype": like.dtype, "device": like.device}
            d = self.M22.to(**f)
            # elbow factors h = (1, cos q2, sin q2, cos 2 q2, ...) as cos(k q2 + phase)
            k = [0.0] + [float(m) for m in range(1, _Q2_HARMONICS + 1) for _ in range(2)]
            phase = [0.0] + [p for _ in range(_Q2_HARMONICS) for p in (0.0, -math.pi / 2)]
            c = {
                "C": self.coef_monomial.to(**f),
                "d": d,
                "inv_d": 1.0 / d,
                "floor": self.schur_floor.to(**f),
                "identity_from": (2.0 - 1e-3) * self.schur_floor.to(**f),
                "k": torch.tensor(k, **f),
                "-k": -torch.tensor(k, **f),
                "phase": torch.tensor(phase, **f),
            }
            if self.limits is not None:
                c["lower"], c["upper"] = self.lower_rad.to(**f), self.upper_rad.to(**f)
            return c

        return per_dtype(self, like, build)

    def _apply(self, fn, *args, **kwargs):
        self.__dict__.pop("_per_dtype", None)  # cached casts of the buffers
        return super()._apply(fn, *args, **kwargs)

    def _fields(self, q1: torch.Tensor, q2: torch.Tensor, batch_last: bool = False) -> _Terms:
        """The fitted terms at joint angles q1, q2 (each (batch,)), entry by entry.

        One evaluation of the fitted polynomials (features ``T_i(s1) h_m(q2)`` as monomials in
        s1 times elbow harmonics, contracted in the ``batch_last`` layout), then the floored
        Schur complement (``_schur_floor``): the one evaluation behind every public method and
        both layouts of the step.
        """
        k = self._consts(q1)
        C, d, inv_d = k["C"], k["d"], k["inv_d"]
        P1, dP1 = powers((q1 - _Q1_CENTRE_RAD) * (1.0 / _Q1_HALF_WIDTH_RAD), _Q1_DEGREE, batch_last)
        if batch_last:  # (H, B)
            angle = torch.addcmul(k["phase"][:, None], k["k"][:, None], q2)
            P2, dP2 = torch.cos(angle), torch.sin(angle) * k["-k"][:, None]
        else:  # (B, H)
            angle = torch.addcmul(k["phase"], q2[:, None], k["k"])
            P2, dP2 = torch.cos(angle), torch.sin(angle) * k["-k"]
        val, g1, g2 = contract(P1, dP1, P2, dP2, C, batch_last)  # (B, 3) or (3, B) each
        g1 = g1 * (1.0 / _Q1_HALF_WIDTH_RAD)
        axis = 0 if batch_last else -1
        (m11_fit, b, V), (dm11_1, db_1, G1), (dm11_2, db_2, G2) = (
            t.unbind(axis) for t in (val, g1, g2)
        )
        # Schur complement s = M11 - b^2/d, kept positive by a floor that is the identity for
        # s >= 2 floor (everywhere on and near the joint range).
        b2 = b * b * inv_d
        s, dr = _schur_floor(m11_fit - b2, k["floor"], k["identity_from"])
        if dr is None:  # the identity: M11 is the fitted one
            m11, dm11 = m11_fit, (dm11_1, dm11_2)
        else:
            m11 = s + b2
            dm11 = []
            for g, db in ((dm11_1, db_1), (dm11_2, db_2)):
                t = (2.0 * b) * db * inv_d  # d(b^2/d)
                dm11.append(dr * (g - t) + t)
        return _Terms(m11, b, d.expand_as(b), tuple(dm11), (db_1, db_2), s * d, V, (G1, G2))

    def _terms(self, q: torch.Tensor):
        """M (b, 2, 2), dM/dq (b, 2, 2, 2), det M (b,), V (b,), G (b, 2) at q (b, 2)."""
        t = self._fields(q[:, 0], q[:, 1])
        M = torch.stack([torch.stack([t.m11, t.m12], -1), torch.stack([t.m12, t.m22], -1)], -2)
        dm11, db = torch.stack(t.dm11, -1), torch.stack(t.dm12, -1)
        zero = torch.zeros_like(db)
        dM = torch.stack([torch.stack([dm11, db], -2), torch.stack([db, zero], -2)], -3)
        return M, dM, t.det, t.V, torch.stack(t.G, -1)

    def mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        """Mass matrix M(q) of eq. (6), symmetric positive definite for every q.

        Args:
            q: (batch, 2) joint angles, rad.

        Returns:
            (batch, 2, 2) M, kg m^2.
        """
        return self._terms(_check(q, "q"))[0]

    def mass_matrix_derivative(self, q: torch.Tensor) -> torch.Tensor:
        """Analytic dM/dq.

        Args:
            q: (batch, 2) joint angles, rad.

        Returns:
            (batch, 2, 2, 2) with ``[b, i, j, k] = d M_ij / d q_k``, kg m^2/rad.
        """
        return self._terms(_check(q, "q"))[1]

    @staticmethod
    def _christoffel(dM: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        # C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k
        return 0.5 * (
            torch.einsum("bijk,bk->bij", dM, qd)
            + torch.einsum("bikj,bk->bij", dM, qd)
            - torch.einsum("bjki,bk->bij", dM, qd)
        )

    def coriolis_matrix(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """Coriolis/centrifugal matrix C(q, qd) of eq. (6) from the Christoffel symbols of M.

        ``M_dot - 2 C`` is skew-symmetric.

        Args:
            q: (batch, 2) joint angles, rad.
            qd: (batch, 2) joint velocities, rad/s.

        Returns:
            (batch, 2, 2) C, kg m^2/s (``C qd`` in N m).
        """
        q = _check(q, "q")
        qd = _check(qd, "qd", q.shape[0])
        return self._christoffel(self._terms(q)[1], qd)

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """Gravity term G(q) = dV/dq of eq. (6) (left-hand side; OpenSim's g is -G).

        Args:
            q: (batch, 2) joint angles, rad.

        Returns:
            (batch, 2) G, N m.
        """
        return self._terms(_check(q, "q"))[4]

    def potential_energy(self, q: torch.Tensor) -> torch.Tensor:
        """Gravitational potential energy V(q), zero at q = 0.

        Args:
            q: (batch, 2) joint angles, rad.

        Returns:
            (batch,) V, J.
        """
        return self._terms(_check(q, "q"))[3]

    def kinetic_energy(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """Kinetic energy ``qd^T M(q) qd / 2``.

        Args:
            q: (batch, 2) joint angles, rad.
            qd: (batch, 2) joint velocities, rad/s.

        Returns:
            (batch,) T, J.
        """
        M = self.mass_matrix(q)
        qd = _check(qd, "qd", q.shape[0])
        return 0.5 * torch.einsum("bi,bij,bj->b", qd, M, qd)

    def passive_torque(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """Passive joint torque: joint-limit springs/dampers plus viscous joint damping.

        Args:
            q: (batch, 2) joint angles, rad.
            qd: (batch, 2) joint velocities, rad/s.

        Returns:
            (batch, 2) tau_passive, N m (added to the right-hand side of eq. 6).
        """
        q = _check(q, "q")
        qd = _check(qd, "qd", q.shape[0])
        tau = self._passive_torque(q, qd)
        return torch.zeros_like(q) if tau is None else tau

    def _passive_torque(self, q, qd, batch_last: bool = False) -> torch.Tensor | None:
        """`passive_torque` without the checks; ``batch_last``: q, qd and the result (2, B).

        None where the torque is exactly zero: no damping and (in the eager step on the CPU,
        checked once per call) every joint inside its range, where the smooth switches are
        exactly 0. Under ``torch.compile`` or off the CPU the limits are always evaluated.
        """
        lim = self.limits
        c = self.damping_Nms_per_rad
        tau = -c * qd if c else None
        if lim is None:
            return tau
        k = self._consts(q)
        lower, upper = k["lower"], k["upper"]
        if batch_last:
            lower, upper = lower[:, None], upper[:, None]
        if (
            not torch.compiler.is_compiling()
            and q.device.type == "cpu"
            and torch.equal(q.clamp(lower, upper), q)
        ):
            return tau
        w = lim.transition_rad
        x_lo = lower - q  # penetration beyond each limit, rad
        x_hi = q - upper
        S_lo, S_hi = _smooth_step(x_lo * (1.0 / w)), _smooth_step(x_hi * (1.0 / w))
        spring = lim.stiffness_Nm_per_rad * (x_lo * S_lo - x_hi * S_hi)
        limit = spring - lim.damping_Nms_per_rad * (S_lo + S_hi) * qd
        return limit if tau is None else tau + limit

    def acceleration(
        self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor, passive: bool = True
    ) -> torch.Tensor:
        """Joint accelerations from eq. (6), the 2x2 system solved in closed form.

        Args:
            q: (batch, 2) joint angles, rad.
            qd: (batch, 2) joint velocities, rad/s.
            tau: (batch, 2) applied joint torques (muscles), N m.
            passive: add ``passive_torque(q, qd)`` (joint limits and damping).

        Returns:
            (batch, 2) qdd, rad/s^2.
        """
        q = _check(q, "q")
        qd = _check(qd, "qd", q.shape[0])
        tau = _check(tau, "tau", q.shape[0])
        return self._acceleration(q, qd, tau, passive=passive)

    def _acceleration(
        self,
        q: torch.Tensor,
        qd: torch.Tensor,
        tau: torch.Tensor,
        batch_last: bool = False,
        passive: bool = True,
    ) -> torch.Tensor:
        """`acceleration` without the checks, in either layout ((2, B) tensors with
        ``batch_last``): eq. (6) with the Christoffel terms of the 2x2 M written out."""
        axis = 0 if batch_last else -1
        (q1, q2), (qd1, qd2), (tau1, tau2) = (x.unbind(axis) for x in (q, qd, tau))
        t = self._fields(q1, q2, batch_last)
        # (C qd)_i = sum_jk 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_j qd_k, M22 constant
        (m11_1, m11_2), (m12_1, m12_2) = t.dm11, t.dm12
        w11, w12, w22 = qd1 * qd1, qd1 * qd2, qd2 * qd2
        c1 = torch.addcmul(torch.addcmul(m12_2 * w22, m11_2, w12), m11_1, w11, value=0.5)
        c2 = torch.sub(m12_1, m11_2, alpha=0.5) * w11
        r1 = tau1 - c1 - t.G[0]  # eq. (6)
        r2 = tau2 - c2 - t.G[1]
        if passive:
            tp = self._passive_torque(q, qd, batch_last)
            if tp is not None:
                tp1, tp2 = tp.unbind(axis)
                r1, r2 = r1 + tp1, r2 + tp2
        inv_det = torch.reciprocal(t.det)
        qdd1 = torch.addcmul(t.m22 * r1, t.m12, r2, value=-1.0) * inv_det
        qdd2 = torch.addcmul(t.m11 * r2, t.m12, r1, value=-1.0) * inv_det
        return torch.stack([qdd1, qdd2], axis)

    # ------------------------------------------------------------------ report
    def fit_report(self) -> dict[str, float]:
        """Residuals of the fitted M and G on the OpenSim grid (float64).

        Returns:
            ``M11``, ``M12``, ``M21``, ``M22``: max relative error of each entry (fraction);
            ``gravity_shoulder_Nm``, ``gravity_elbow_Nm``, ``gravity_Nm``: max absolute error of
            G against ``-g``, N m.
        """
        q, d = _grid_data()
        qt = torch.tensor(q, dtype=torch.float64, device=self.coef.device)
        with torch.no_grad():
            M, _, _, _, G = self._terms(qt)
        M, G = M.cpu().numpy(), G.cpu().numpy()
        out = {}
        for name, (i, j) in {"M11": (0, 0), "M12": (0, 1), "M21": (1, 0), "M22": (1, 1)}.items():
            out[name] = float(np.max(np.abs(M[:, i, j] / d[name] - 1.0)))
        g = np.stack([d["gravity_genforce_shoulder_Nm"], d["gravity_genforce_elbow_Nm"]], -1)
        err = np.abs(G + g).max(0)
        out["gravity_shoulder_Nm"], out["gravity_elbow_Nm"] = float(err[0]), float(err[1])
        out["gravity_Nm"] = float(err.max())
        return out
