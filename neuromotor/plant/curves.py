"""Normalized Thelen (2003) muscle curves, as implemented by OpenSim's ``Thelen2003Muscle``.

All functions are elementwise torch maps of normalized quantities: fibre length ``l~ = l_M /
l_opt``, fibre velocity ``v~ = v_M / (V_max l_opt)`` (negative = shortening), tendon strain
``eps = l_T / l_slack - 1`` and force multipliers (force / F0). They are written without
``torch.where`` on unbounded expressions: every branch is evaluated on an input clamped to its own
interval and the branches are summed, so values and gradients stay finite everywhere.

Force-velocity follows OpenSim: Thelen's eqs. (6)-(7) give the fibre velocity as a function of the
force multiplier ``f_V`` (``force_velocity_inverse``); beyond ``f_V = 0`` and ``f_V =
threshold * Flen`` it is extrapolated linearly so that it stays invertible. The forward curve
``force_velocity`` is its inverse, clipped below at ``f_V = 0`` as OpenSim's ``calcfvInv`` does.
The curves do not depend on the active force-length value (only on activation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch

__all__ = [
    "ThelenCurves",
    "active_force_length",
    "active_force_length_derivative",
    "passive_force_length",
    "passive_force_length_derivative",
    "tendon_force_length",
    "tendon_force_length_derivative",
    "force_velocity",
    "force_velocity_inverse",
    "force_velocity_inverse_derivative",
]

_K_TOE = 3.0  # Thelen's tendon toe-region shape factor
_F_TOE = 0.33  # normalized tendon force at the end of the toe region


@dataclass(frozen=True)
class ThelenCurves:
    """Shape constants of the Thelen 2003 curves (OpenSim property names in brackets).

    The default is the reduced model's set (``ThelenCurves.reduced_model()``).

    Attributes:
        tendon_strain_at_max_isometric_force: eps0_T, tendon strain at which the tendon force is
            F0 [FmaxTendonStrain], dimensionless, > 0.
        fiber_strain_at_max_isometric_force: eps0_M, passive fibre strain at which the passive
            force is F0 [FmaxMuscleStrain], dimensionless, > 0.
        kshape_active: gamma, width of the Gaussian active force-length curve [KshapeActive], > 0.
        kshape_passive: k_PE, exponential shape of the passive curve [KshapePassive], > 0.
        af: Af, concentric force-velocity shape factor [Af], > 0.
        flen: Flen, maximum normalized eccentric force [Flen], > 1.
        fv_linear_extrapolation_threshold: fraction of ``Flen * a * f_L`` above which the
            force-velocity curve is extrapolated linearly [fv_linear_extrap_threshold], in
            ``(1 / Flen, 1)``.
        maximum_pennation_angle_rad: largest pennation angle; it sets the minimum fibre length
            ``l_opt sin(alpha0) / sin(alpha_max)`` [maximum_pennation_angle], rad, in (0, pi/2).
    """

    tendon_strain_at_max_isometric_force: float = 0.033
    fiber_strain_at_max_isometric_force: float = 0.6
    kshape_active: float = 0.5
    kshape_passive: float = 4.0
    af: float = 0.3
    flen: float = 1.8
    fv_linear_extrapolation_threshold: float = 0.95
    maximum_pennation_angle_rad: float = math.acos(0.1)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"ThelenCurves.{f.name} must be a finite number, got {value!r}")
        for name in (
            "tendon_strain_at_max_isometric_force",
            "fiber_strain_at_max_isometric_force",
            "kshape_active",
            "kshape_passive",
            "af",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"ThelenCurves.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.flen > 1:
            raise ValueError(f"ThelenCurves.flen must be > 1, got {self.flen!r}")
        thr = self.fv_linear_extrapolation_threshold
        if not 1.0 / self.flen < thr < 1.0:
            raise ValueError(
                "ThelenCurves.fv_linear_extrapolation_threshold must lie in "
                f"(1/flen, 1) = ({1.0 / self.flen:.6g}, 1), got {thr!r}"
            )
        if not 0 < self.maximum_pennation_angle_rad < math.pi / 2:
            raise ValueError(
                "ThelenCurves.maximum_pennation_angle_rad must lie in (0, pi/2), "
                f"got {self.maximum_pennation_angle_rad!r}"
            )

    @classmethod
    def reduced_model(cls) -> ThelenCurves:
        """Constants of ``mobl41_2dof_9musc_thelen.osim`` (arm26's Thelen values; the default)."""
        return cls()

    @classmethod
    def opensim_defaults(cls) -> ThelenCurves:
        """OpenSim 4.x ``Thelen2003Muscle`` property defaults."""
        return cls(
            tendon_strain_at_max_isometric_force=0.04,
            fiber_strain_at_max_isometric_force=0.6,
            kshape_active=0.45,
            kshape_passive=5.0,
            af=0.25,
            flen=1.4,
        )

    @property
    def tendon_toe_strain(self) -> float:
        """eps_toe = 99 eps0_T e^3 / (166 e^3 - 67): end of the exponential toe region."""
        e3 = math.exp(3.0)
        return 99.0 * self.tendon_strain_at_max_isometric_force * e3 / (166.0 * e3 - 67.0)

    @property
    def tendon_linear_stiffness(self) -> float:
        """k_lin = 0.67 / (eps0_T - eps_toe): slope of the linear tendon region, F0 per strain."""
        return 0.67 / (self.tendon_strain_at_max_isometric_force - self.tendon_toe_strain)


def active_force_length(l_norm: torch.Tensor, c: ThelenCurves) -> torch.Tensor:
    """f_L(l~) = exp(-(l~ - 1)^2 / gamma). ``l_norm``: normalized fibre length."""
    return torch.exp(torch.square(l_norm - 1.0) * (-1.0 / c.kshape_active))


def active_force_length_derivative(l_norm: torch.Tensor, c: ThelenCurves) -> torch.Tensor:
    """d f_L / d l~."""
    return -2.0 * (l_norm - 1.0) / c.kshape_active * active_force_length(l_norm, c)


def passive_force_length(l_norm: torch.Tensor, c: ThelenCurves) -> torch.Tensor:
    """f_PE(l~) = (exp(k_PE (l~ - 1) / eps0_M) - 1) / (exp(k_PE) - 1) for l~ > 1, else 0."""
    x = torch.clamp(l_norm - 1.0, min=0.0)
    k = c.kshape_passive
    return torch.expm1(x * (k / c.fiber_strain_at_max_isometric_force)) * (1.0 / math.expm1(k))


def passive_force_length_derivative(l_norm: torch.Tensor, c: ThelenCurves) -> torch.Tensor:
    """d f_PE / d l~ (0 for l~ <= 1)."""
    x = torch.clamp(l_norm - 1.0, min=0.0)
    k, e0 = c.kshape_passive, c.fiber_strain_at_max_isometric_force
    slope = k / e0 * torch.exp(k * x / e0) / math.expm1(k)
    return torch.where(l_norm > 1.0, slope, torch.zeros_like(slope))


def tendon_force_length(strain: torch.Tensor, c: ThelenCurves) -> torch.Tensor:
    """f_T(eps): exponential toe up to eps_toe, then linear; 0 for a slack tendon (eps <= 0)."""
    e_toe, k_lin = c.tendon_toe_strain, c.tendon_linear_stiffness
    x_toe = torch.clamp(strain, 0.0, e_toe)
    toe = _F_TOE / math.expm1(_K_TOE) * torch.expm1(_K_TOE * x_toe / e_toe)
    return toe + k_lin * torch.clamp(strain - e_toe, min=0.0)


def tendon_force_length_derivative(strain: torch.Tensor, c: ThelenCurves) -> torch.Tensor:
    """d f_T / d eps."""
    e_toe, k_lin = c.tendon_toe_strain, c.tendon_linear_stiffness
    x_toe = torch.clamp(strain, 0.0, e_toe)
    toe = _F_TOE / math.expm1(_K_TOE) * _K_TOE / e_toe * torch.exp(_K_TOE * x_toe / e_toe)
    zero = torch.zeros_like(toe)
    return torch.where(strain > e_toe, zero + k_lin, torch.where(strain > 0, toe, zero))


def _fv_constants(a: torch.Tensor, c: ThelenCurves):
    """Velocity scale k(a), eccentric factor, threshold f_V and the extrapolation slopes."""
    k = 0.25 + 0.75 * a  # Thelen eq. (6), in V_max l_opt / s
    c_ecc = (c.flen - 1.0) / (2.0 + 2.0 / c.af)  # Thelen eq. (7)
    fv_thr = c.fv_linear_extrapolation_threshold * c.flen
    slope_con = k * (1.0 + 1.0 / c.af)  # d v~ / d f_V at f_V = 0
    slope_ecc = k * c_ecc * (c.flen - 1.0) / (c.flen - fv_thr) ** 2  # ... at f_V = fv_thr
    v_thr = k * c_ecc * (fv_thr - 1.0) / (c.flen - fv_thr)
    return k, c_ecc, fv_thr, slope_con, slope_ecc, v_thr


def force_velocity_inverse(fv: torch.Tensor, a: torch.Tensor, c: ThelenCurves) -> torch.Tensor:
    """Normalized fibre velocity v~ producing the force-velocity multiplier ``fv``.

    Thelen 2003 eqs. (6)-(7) (OpenSim ``calcdlceN`` divided by ``a f_L``), with linear
    extrapolation for ``fv < 0`` and ``fv > threshold * Flen``.

    Args:
        fv: (...) force-velocity multiplier ``F_active / (a f_L F0)``, any real value.
        a: (...) activation in [a_min, 1] (broadcast with ``fv``).
        c: curve constants.

    Returns:
        (...) v~ = v_M / (V_max l_opt), strictly increasing in ``fv``.
    """
    k, c_ecc, fv_thr, slope_con, slope_ecc, _ = _fv_constants(a, c)
    f_con = torch.clamp(fv, 0.0, 1.0)
    f_ecc = torch.clamp(fv, 1.0, fv_thr)
    v = k * (f_con - 1.0) / (1.0 + f_con / c.af)  # concentric, eq. (6)
    v = v + k * c_ecc * (f_ecc - 1.0) / (c.flen - f_ecc)  # eccentric, eq. (7)
    v = v + slope_con * torch.clamp(fv, max=0.0)  # linear below f_V = 0
    return v + slope_ecc * torch.clamp(fv - fv_thr, min=0.0)  # linear above the threshold


def force_velocity_inverse_derivative(
    fv: torch.Tensor, a: torch.Tensor, c: ThelenCurves
) -> torch.Tensor:
    """d v~ / d f_V of ``force_velocity_inverse`` (positive everywhere)."""
    k, c_ecc, fv_thr, slope_con, slope_ecc, _ = _fv_constants(a, c)
    f_con = torch.clamp(fv, 0.0, 1.0)
    f_ecc = torch.clamp(fv, 1.0, fv_thr)
    d_con = k * (1.0 + 1.0 / c.af) / (1.0 + f_con / c.af) ** 2
    d_ecc = k * c_ecc * (c.flen - 1.0) / (c.flen - f_ecc) ** 2
    return torch.where(fv <= 0, slope_con, torch.where(fv <= 1, d_con, d_ecc))


def force_velocity(v_norm: torch.Tensor, a: torch.Tensor, c: ThelenCurves) -> torch.Tensor:
    """Force-velocity multiplier f_V(v~, a), the inverse of ``force_velocity_inverse``.

    Concentric (``-k <= v~ <= 0``, ``k = 0.25 + 0.75 a``): ``f_V = (k + v~) / (k - v~ / Af)``;
    eccentric up to the threshold velocity: ``f_V = (v~ Flen + k c) / (v~ + k c)`` with
    ``c = (Flen - 1) / (2 + 2 / Af)``; linear beyond it; ``f_V = 0`` for ``v~ < -k`` (OpenSim
    clips its inverse at 0).

    Args:
        v_norm: (...) normalized fibre velocity v~ = v_M / (V_max l_opt).
        a: (...) activation in [a_min, 1].
        c: curve constants.

    Returns:
        (...) f_V >= 0, with f_V(0) = 1.
    """
    # the constants of _fv_constants with k factored out: v_thr = k v1, slope_ecc = k s1
    c_ecc = (c.flen - 1.0) / (2.0 + 2.0 / c.af)  # Thelen eq. (7)
    fv_thr = c.fv_linear_extrapolation_threshold * c.flen
    v1 = c_ecc * (fv_thr - 1.0) / (c.flen - fv_thr)
    s1 = c_ecc * (c.flen - 1.0) / (c.flen - fv_thr) ** 2
    k = 0.25 + 0.75 * a  # Thelen eq. (6), in V_max l_opt / s
    v_con = torch.maximum(v_norm.clamp(max=0.0), -k)
    fv = (k + v_con) / (k - v_con * (1.0 / c.af))  # concentric, 0 at v~ = -k, 1 at v~ = 0
    v_thr = k * v1
    v_ecc = torch.minimum(v_norm.clamp(min=0.0), v_thr)
    # eccentric, (v Flen + k c) / (v + k c) - 1 (0 at v~ = 0), then linear beyond the threshold
    fv = fv + v_ecc * (c.flen - 1.0) / (v_ecc + k * c_ecc)
    return fv + (v_norm - v_thr).clamp(min=0.0) / (k * s1)
