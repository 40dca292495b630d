"""Musculotendon lengths and moment arms of the 9 muscles, fitted to OpenSim (MoBL-ARMS 4.1).

Each muscle's length ``L_MT(q)`` is a smooth function of the joint angles
``q = (shoulder_elv, elbow_flexion)`` (rad): a total-degree-capped Chebyshev polynomial
(:class:`~neuromotor.plant._basis.ChebyshevBasis2D`) plus, for two muscles, a few extra smooth
features that follow the OpenSim path's non-smooth events:

- BRA has conditional path points that are active only for elbow flexion in [0, 0.8131] rad,
  so its moment arm has a kink there. Two soft hinges in the elbow angle,
  ``(w softplus((q2 - q_k) / w))^p`` with ``p = 1, 2`` and width ``w`` (1 deg by default),
  follow it.
- TRIlong's path switches wrapping between the grid's shoulder angles 50 and 60 deg and between
  90 and 100 deg. The OpenSim length jumps by about 3 mm in each of these cells, more than the
  moment arms at the cell ends account for. Each jump is a C-infinity smooth step
  ``S(t) = sigmoid(1 / (1 - t) - 1 / t)``, ``t`` going from 0 to 1 across the 10 deg cell.
  ``S`` is flat to all orders at the grid points, so the moment arms there are unchanged.
  Inside the cell the step adds up to ``2 h / 10 deg`` (about 34 mm) to the shoulder moment
  arm, which is the price of a length that jumps.

The coefficients are fitted once, in float64 NumPy, by linear least squares on the lengths and
on the finite-difference moment arms of the packaged grid (shoulder 0..120 deg x elbow 0..130 deg,
step 10 deg). Lengths and moment arms come from the same coefficients, ``R = -dL_MT/dq``, so the
musculotendon velocity is ``v_MT = -R qd`` (eq. 4) and the joint torque is ``tau = R^T F``
(eq. 5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from torch import nn

from ._basis import ChebyshevBasis2D, contract, fit_linear, monomial_coefficients, powers
from ._cache import per_dtype
from .data import read_csv
from .muscle import MUSCLE_NAMES

__all__ = ["GeometryFit", "MuscleFitError", "MuscleGeometry"]

_GRID_FILE = "mobl41_grid_length_momentarm.csv"
_DEG = math.pi / 180.0

_MUSCLES = MUSCLE_NAMES

_BRA_KNOT_RAD = 0.8131
"""Upper end of the elbow range in which BRA's conditional path points are active, rad."""

_TRILONG_JUMP_CELLS_DEG = ((50.0, 60.0), (90.0, 100.0))
"""Shoulder-angle grid cells in which TRIlong's OpenSim length jumps (wrap switching), deg."""


# --------------------------------------------------------------------------- extra features
@dataclass(frozen=True)
class _SmoothStep:
    """C-infinity step from 0 to 1 as ``q[joint]`` goes from ``start_rad`` to ``end_rad``."""

    joint: int
    start_rad: float
    end_rad: float

    def np(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        width = self.end_rad - self.start_rad
        t = (q[:, self.joint] - self.start_rad) / width
        tc = np.clip(t, 1e-3, 1.0 - 1e-3)
        s = 0.5 * (1.0 + np.tanh(0.5 * (1.0 / (1.0 - tc) - 1.0 / tc)))
        ds = s * (1.0 - s) * (1.0 / (1.0 - tc) ** 2 + 1.0 / tc**2) / width
        inside = (t > 0.0) & (t < 1.0)
        f = np.where(inside, s, np.where(t >= 1.0, 1.0, 0.0))
        df = np.zeros(q.shape)
        df[:, self.joint] = np.where(inside, ds, 0.0)
        return f, df

    def torch(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        width = self.end_rad - self.start_rad
        t = (q[..., self.joint] - self.start_rad) / width
        # Outside (1e-3, 1 - 1e-3) the step is flat to below 1e-400: the clamp loses nothing.
        tc = t.clamp(1e-3, 1.0 - 1e-3)
        s = torch.sigmoid(1.0 / (1.0 - tc) - 1.0 / tc)
        ds = s * (1.0 - s) * (1.0 / (1.0 - tc) ** 2 + 1.0 / tc**2) / width
        inside = (t > 0.0) & (t < 1.0)
        f = torch.where(inside, s, (t >= 1.0).to(q.dtype))
        ds = torch.where(inside, ds, torch.zeros_like(ds))
        zero = torch.zeros_like(ds)
        df = torch.stack([ds, zero] if self.joint == 0 else [zero, ds], -1)
        return f, df


@dataclass(frozen=True)
class _SoftHinge:
    """``(w softplus((q[joint] - knot) / w))^power``: a smoothed ``max(0, q - knot)^power``."""

    joint: int
    knot_rad: float
    width_rad: float
    power: int

    def np(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = (q[:, self.joint] - self.knot_rad) / self.width_rad
        h = self.width_rad * np.logaddexp(0.0, z)
        sig = 0.5 * (1.0 + np.tanh(0.5 * z))
        df = np.zeros(q.shape)
        df[:, self.joint] = self.power * h ** (self.power - 1) * sig
        return h**self.power, df

    def torch(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = (q[..., self.joint] - self.knot_rad) / self.width_rad
        h = self.width_rad * torch.logaddexp(z, torch.zeros_like(z))
        dh = self.power * h ** (self.power - 1) * torch.sigmoid(z)
        zero = torch.zeros_like(dh)
        df = torch.stack([dh, zero] if self.joint == 0 else [zero, dh], -1)
        return h**self.power, df


# --------------------------------------------------------------------------- fit options
@dataclass(frozen=True)
class GeometryFit:
    """Options of the least-squares fit of the musculotendon lengths.

    Attributes:
        degree: maximum Chebyshev degree per joint (shoulder, elbow).
        max_total_degree: cap on the sum of the two degrees (None = full tensor product).
            The cap keeps the fit from aliasing between grid points (see the hold-out test).
        derivative_weight_rad: row weight of the moment-arm equations relative to the length
            equations, rad (a moment-arm residual of 1 mm counts as a length residual of
            ``derivative_weight_rad`` mm).
        ridge: Tikhonov regularization of the normal equations (0 = none).
        bra_hinge_width_rad: width of the soft hinges at BRA's kink, rad.
        model_path_jumps: fit TRIlong's two length jumps with smooth steps (True). With False
            TRIlong's length is one polynomial and misses the grid by up to about 2.7 mm.
        jump_in_moment_arm: let the jump steps enter TRIlong's moment arm (``r = -dL/dq`` of
            the whole fit). False (default) does what OpenSim does: the path length jumps (its
            wrap switches surfaces) but the applied torque uses a moment arm without the jump.
            With True the 3 mm steps smeared over 10 deg add a shoulder moment arm of up to
            -35 mm (peak -57.7 mm at 55 deg) that OpenSim does not apply; against OpenSim
            forward simulations crossing 56.3 deg it costs ~3 deg shoulder RMS.
    """

    degree: tuple[int, int] = (8, 8)
    max_total_degree: int | None = 8
    derivative_weight_rad: float = 1.0
    ridge: float = 0.0
    bra_hinge_width_rad: float = 1.0 * _DEG
    model_path_jumps: bool = True
    jump_in_moment_arm: bool = False

    def __post_init__(self) -> None:
        if len(self.degree) != 2 or any(int(d) != d or d < 0 for d in self.degree):
            raise ValueError(f"degree must be two non-negative integers, got {self.degree!r}")
        if self.max_total_degree is not None and self.max_total_degree < 0:
            raise ValueError(
                f"max_total_degree must be None or >= 0, got {self.max_total_degree!r}"
            )
        if not self.derivative_weight_rad >= 0:
            raise ValueError(
                f"derivative_weight_rad must be >= 0, got {self.derivative_weight_rad!r}"
            )
        if not self.ridge >= 0:
            raise ValueError(f"ridge must be >= 0, got {self.ridge!r}")
        if not self.bra_hinge_width_rad > 0:
            raise ValueError(
                f"bra_hinge_width_rad must be positive, got {self.bra_hinge_width_rad!r}"
            )


@dataclass(frozen=True)
class MuscleFitError:
    """Fit error of one muscle on the OpenSim grid.

    Attributes:
        length_max_abs_m: maximum |L_fit - L_OpenSim| over the grid, m.
        moment_arm_rms_m: RMS of R_fit - R_fd per joint (shoulder, elbow), m.
    """

    length_max_abs_m: float
    moment_arm_rms_m: tuple[float, float]


# --------------------------------------------------------------------------- fitting (numpy)
@lru_cache(maxsize=1)
def _grid() -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Grid joint angles (n, 2) rad, lengths {name: (n,)} m, fd moment arms {name: (n, 2)} m."""
    d = read_csv(_GRID_FILE)
    first = d["muscle"] == _MUSCLES[0]
    q = np.stack([d["shoulder_elv_deg"][first], d["elbow_flexion_deg"][first]], -1) * _DEG
    lengths, arms = {}, {}
    for name in _MUSCLES:
        sel = d["muscle"] == name
        q_m = np.stack([d["shoulder_elv_deg"][sel], d["elbow_flexion_deg"][sel]], -1) * _DEG
        if q_m.shape != q.shape or not np.array_equal(q_m, q):
            raise ValueError(f"{_GRID_FILE}: muscle {name} is not on the common grid")
        lengths[name] = d["mtu_length_m"][sel]
        arms[name] = np.stack(
            [d["momentarm_shoulder_elv_m_fd"][sel], d["momentarm_elbow_flexion_m_fd"][sel]], -1
        )
    return q, lengths, arms


def _basis(fit: GeometryFit) -> ChebyshevBasis2D:
    """The polynomial basis over the grid's joint ranges."""
    q = _grid()[0]
    lo, hi = q.min(0), q.max(0)
    return ChebyshevBasis2D(
        degree=tuple(int(d) for d in fit.degree),
        center_rad=tuple(float(c) for c in (lo + hi) / 2),
        half_width_rad=tuple(float(h) for h in (hi - lo) / 2),
        max_total_degree=fit.max_total_degree,
    )


def _extra_features(name: str, fit: GeometryFit) -> tuple[_SmoothStep | _SoftHinge, ...]:
    """The non-polynomial features of one muscle."""
    if name == "BRA":
        return tuple(_SoftHinge(1, _BRA_KNOT_RAD, fit.bra_hinge_width_rad, p) for p in (1, 2))
    if name == "TRIlong" and fit.model_path_jumps:
        return tuple(_SmoothStep(0, a * _DEG, b * _DEG) for a, b in _TRILONG_JUMP_CELLS_DEG)
    return ()


def _features_np(name: str, fit: GeometryFit, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Features (n, K + E) and their q-gradients (n, K + E, 2) of one muscle's length."""
    phi, dphi = _basis(fit).features_np(q)
    extras = [feature.np(q) for feature in _extra_features(name, fit)]
    if extras:
        phi = np.concatenate([phi, np.stack([f for f, _ in extras], 1)], 1)
        dphi = np.concatenate([dphi, np.stack([df for _, df in extras], 1)], 1)
    return phi, dphi


def _fit_muscle(name: str, fit: GeometryFit, keep: np.ndarray | None = None) -> np.ndarray:
    """Least-squares coefficients (K + E,) of one muscle, from the grid points ``keep`` (mask)."""
    q, lengths, arms = _grid()
    keep = np.ones(q.shape[0], dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    phi, dphi = _features_np(name, fit, q[keep])
    return fit_linear(
        phi,
        lengths[name][keep],
        dphi,
        -arms[name][keep],  # dL/dq = -R, eqs. (4)-(5)
        derivative_weight=fit.derivative_weight_rad,
        ridge=fit.ridge,
    )


def _evaluate_np(
    name: str, fit: GeometryFit, coef: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Length (n,) m and moment arms (n, 2) m of one muscle at q (n, 2) rad."""
    phi, dphi = _features_np(name, fit, q)
    return phi @ coef, -np.einsum("nkj,k->nj", dphi, coef)


@lru_cache(maxsize=8)
def _fitted(fit: GeometryFit) -> dict[str, tuple[np.ndarray, MuscleFitError]]:
    """Coefficients and grid errors of every muscle (cached per fit options)."""
    q, lengths, arms = _grid()
    out = {}
    for name in _MUSCLES:
        coef = _fit_muscle(name, fit)
        L, R = _evaluate_np(name, fit, coef, q)
        error = MuscleFitError(
            length_max_abs_m=float(np.abs(L - lengths[name]).max()),
            moment_arm_rms_m=tuple(float(e) for e in np.sqrt(((R - arms[name]) ** 2).mean(0))),
        )
        coef.setflags(write=False)
        out[name] = (coef, error)
    return out


# --------------------------------------------------------------------------- module
class MuscleGeometry(nn.Module):
    """Musculotendon lengths ``L_MT(q)`` and moment arms ``R = -dL_MT/dq`` (eqs. 4-5).

    Args:
        muscles: names of the muscles to model, in output order (all 9, in the plant's order,
            by default).
        fit: options of the least-squares fit (``GeometryFit()`` by default).

    Raises:
        ValueError: on an unknown or repeated muscle name.
    """

    def __init__(self, muscles: Sequence[str] | None = None, fit: GeometryFit | None = None):
        super().__init__()
        fit = GeometryFit() if fit is None else fit
        if not isinstance(fit, GeometryFit):
            raise ValueError(f"fit must be a GeometryFit, got {type(fit).__name__}")
        names = _MUSCLES if muscles is None else tuple(muscles)
        unknown = [n for n in names if n not in _MUSCLES]
        if unknown:
            raise ValueError(f"unknown muscle(s) {unknown}; known: {list(_MUSCLES)}")
        if len(set(names)) != len(names) or not names:
            raise ValueError(f"muscles must be distinct and non-empty, got {list(names)}")
        self.fit = fit
        self._names = names
        self._basis = _basis(fit)
        fitted = _fitted(fit)
        K = self._basis.size
        extras, extra_rows = [], []
        coef = np.zeros((K, len(names)))
        for m, name in enumerate(names):
            c = fitted[name][0]
            coef[:, m] = c[:K]
            for feature, value in zip(_extra_features(name, fit), c[K:], strict=True):
                extras.append(feature)
                extra_rows.append((m, value))
        extra_coef = np.zeros((len(extras), len(names)))
        for e, (m, value) in enumerate(extra_rows):
            extra_coef[e, m] = value
        # the extra features grouped by kind (steps first, then hinges) for one vectorized pass
        order = [e for e in range(len(extras)) if isinstance(extras[e], _SmoothStep)]
        order += [e for e in range(len(extras)) if isinstance(extras[e], _SoftHinge)]
        extras = [extras[e] for e in order]
        extra_coef = extra_coef[order] if order else extra_coef
        steps = [e for e in extras if isinstance(e, _SmoothStep)]
        hinges = [e for e in extras if isinstance(e, _SoftHinge)]
        f64 = torch.float64
        self._step_joints = [e.joint for e in steps]
        self._hinge_joints = [e.joint for e in hinges]
        for name, values in (
            ("step_start_rad", [e.start_rad for e in steps]),
            ("step_width_rad", [e.end_rad - e.start_rad for e in steps]),
            ("hinge_knot_rad", [e.knot_rad for e in hinges]),
            ("hinge_width_rad", [e.width_rad for e in hinges]),
            ("hinge_power", [float(e.power) for e in hinges]),
        ):
            self.register_buffer(name, torch.tensor(values, dtype=f64))
        joint = np.zeros((len(extras), 2))
        for e, feature in enumerate(extras):
            joint[e, feature.joint] = 1.0
        # (E, 2) one-hot joint of each extra feature
        self.register_buffer("extra_joint", torch.tensor(joint, dtype=f64))
        self._extras = tuple(extras)
        self._errors = {name: fitted[name][1] for name in names}
        # (K, M) polynomial and (E, M) extra-feature coefficients, m (per unit feature)
        self.register_buffer("coef", torch.tensor(coef, dtype=torch.float64))
        self.register_buffer("extra_coef", torch.tensor(extra_coef, dtype=torch.float64))
        # the same polynomial part as (I, J, M) tensor-product monomial coefficients, for the
        # fast evaluation path (identical values to rounding)
        self.register_buffer(
            "coef_monomial", torch.tensor(monomial_coefficients(self._basis, coef))
        )

    def _consts(self, like: torch.Tensor) -> dict:
        """The buffers cast to ``like``'s dtype and device, with derived constants (cached)."""

        def build():
            f = {"dtype": like.dtype, "device": like.device}
            basis = self._basis
            c = {
                "C": self.coef_monomial.to(**f),
                "centre": torch.tensor(basis.center_rad, **f),
                "inv_half_width": 1.0 / torch.tensor(basis.half_width_rad, **f),
            }
            if self._extras:
                Ce = self.extra_coef.to(**f)
                joint = self.extra_joint.to(**f)
                # which features have a derivative: the hinges; the jump steps only when
                # fit.jump_in_moment_arm (otherwise the jump is a path discontinuity that applies
                # no torque, as in OpenSim)
                # the features whose derivative enters the moment arms: the hinges; the jump
                # steps only with fit.jump_in_moment_arm (otherwise the jump is a path
                # discontinuity that applies no torque, as in OpenSim)
                active = [
                    e
                    for e, feature in enumerate(self._extras)
                    if isinstance(feature, _SoftHinge) or self.fit.jump_in_moment_arm
                ]
                c["extra_coef"] = Ce
                c["extra_coef_T"] = Ce.T.contiguous()
                # (E_active, M) coefficients of the active features' derivatives in dL/dq_j;
                # None where none acts on joint j
                for j in range(2):
                    D = (Ce * joint[:, j : j + 1])[active]
                    used = any(self._extras[e].joint == j for e in active)
                    c[f"extra_grad_{j}"] = D if used else None
                    c[f"extra_grad_{j}_T"] = D.T.contiguous() if used else None
                for name in (
                    "step_start_rad",
                    "step_width_rad",
                    "hinge_knot_rad",
                    "hinge_width_rad",
                    "hinge_power",
                ):
                    c[name] = getattr(self, name).to(**f)
                c["inv_step_width"] = 1.0 / c["step_width_rad"]
                c["inv_hinge_width"] = 1.0 / c["hinge_width_rad"]
                c["hinge_power_m1"] = c["hinge_power"] - 1.0
            return c

        return per_dtype(self, like, build)

    def _extra_values(
        self, q: torch.Tensor, batch_last: bool = False, k: dict | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """All extra features at once: values and derivatives along their joint.

        ``q`` is (B, 2) and the values (B, E); with ``batch_last`` ``q`` is (2, B) and the values
        (E, B). The derivatives are those of the features that enter the moment arms (the
        hinges, and the jump steps only with ``fit.jump_in_moment_arm``), in feature order.
        """
        k = self._consts(q) if k is None else k

        def joint(j):  # joint angle j, broadcast against the per-feature constants
            return q[j : j + 1] if batch_last else q[:, j : j + 1]

        def const(x):  # a per-feature constant on the features' axis
            return x[:, None] if batch_last else x

        vals, ders = [], []
        if self._step_joints:
            (j,) = set(self._step_joints)
            t = (joint(j) - const(k["step_start_rad"])) * const(k["inv_step_width"])
            # Outside (1e-3, 1 - 1e-3) the step is flat to below 1e-400 (it rounds to exactly 0
            # or 1 there, and its gradient is 0 through the clamp): the clamp loses nothing.
            tc = t.clamp(1e-3, 1.0 - 1e-3)
            st = torch.sigmoid(torch.reciprocal(1.0 - tc) - torch.reciprocal(tc))
            vals.append(st)
            if self.fit.jump_in_moment_arm:  # otherwise no torque from the jump
                ds = st * (1.0 - st) * (torch.reciprocal((1.0 - tc) ** 2) + tc ** (-2))
                inside = (t > 0.0) & (t < 1.0)
                ders.append(torch.where(inside, ds * const(k["inv_step_width"]), 0.0))
        if self._hinge_joints:
            (j,) = set(self._hinge_joints)
            z = (joint(j) - const(k["hinge_knot_rad"])) * const(k["inv_hinge_width"])
            h = torch.nn.functional.softplus(z) * const(k["hinge_width_rad"])
            p = const(k["hinge_power"])
            vals.append(h**p)
            ders.append(p * h ** const(k["hinge_power_m1"]) * torch.sigmoid(z))
        axis = 0 if batch_last else -1
        cat = lambda x: x[0] if len(x) == 1 else torch.cat(x, axis)  # noqa: E731
        return cat(vals), cat(ders)

    def _lengths_and_gradient(
        self, q: torch.Tensor, batch_last: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``L_MT`` and ``dL_MT/dq`` per joint at q, in one layout, without checks.

        Args:
            q: (B, 2) joint angles, rad ((2, B) with ``batch_last``).
            batch_last: the layout of q and of the results.

        Returns:
            L, dL/dq_1, dL/dq_2: each (B, M) (or (M, B)), m and m/rad; ``R = -dL/dq``.
        """
        k = self._consts(q)
        C = k["C"]
        if batch_last:
            s = (q - k["centre"][:, None]) * k["inv_half_width"][:, None]  # (2, B)
            P, dP = powers(s, C.shape[0] - 1, batch_last=True)  # (2, I, B)
            dP = dP * k["inv_half_width"][:, None, None]  # d/ds -> d/dq
            L, d1, d2 = contract(P[0], dP[0], P[1], dP[1], C, batch_last=True)
        else:
            s = (q - k["centre"]) * k["inv_half_width"]  # (B, 2)
            P, dP = powers(s, C.shape[0] - 1)  # (B, 2, I)
            dP = dP * k["inv_half_width"][:, None]  # d/ds -> d/dq
            L, d1, d2 = contract(P[:, 0], dP[:, 0], P[:, 1], dP[:, 1], C)
        if self._extras:
            f, df = self._extra_values(q, batch_last, k)
            if batch_last:
                L = torch.addmm(L, k["extra_coef_T"], f)
                g = [k["extra_grad_0_T"], k["extra_grad_1_T"]]
                d1 = d1 if g[0] is None else torch.addmm(d1, g[0], df)
                d2 = d2 if g[1] is None else torch.addmm(d2, g[1], df)
            else:
                L = torch.addmm(L, f, k["extra_coef"])
                g = [k["extra_grad_0"], k["extra_grad_1"]]
                d1 = d1 if g[0] is None else torch.addmm(d1, df, g[0])
                d2 = d2 if g[1] is None else torch.addmm(d2, df, g[1])
        return L, d1, d2

    @property
    def muscle_names(self) -> tuple[str, ...]:
        """The modelled muscles, in output order."""
        return self._names

    def fit_report(self) -> dict[str, MuscleFitError]:
        """Per-muscle error of the fit on the OpenSim grid (lengths, and moment arms vs fd)."""
        return dict(self._errors)

    def _check(self, q: torch.Tensor) -> torch.Tensor:
        if not torch.is_tensor(q) or not q.is_floating_point():
            raise ValueError(f"q must be a floating-point tensor of shape (..., 2), got {q!r}")
        if q.ndim < 1 or q.shape[-1] != 2:
            raise ValueError(
                "q must have shape (..., 2) (shoulder_elv, elbow_flexion), rad; "
                f"got {tuple(q.shape)}"
            )
        return q

    def length_and_moment_arms(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Musculotendon lengths and moment arms.

        Args:
            q: (batch, 2) joint angles (shoulder_elv, elbow_flexion), rad; any leading shape.

        Returns:
            L: (batch, M) musculotendon lengths, m.
            R: (batch, M, 2) moment arms ``R = -dL/dq``, m; ``v_MT = -R qd`` (eq. 4) and
            ``tau = R^T F`` (eq. 5).
        """
        q = self._check(q)
        lead = q.shape[:-1]
        L, d1, d2 = self._lengths_and_gradient(q.reshape(-1, 2))
        # eqs. (4)-(5): R = -dL/dq (of the smooth part only for TRIlong's wrap jumps, unless
        # fit.jump_in_moment_arm)
        R = -torch.stack([d1, d2], -1)
        return L.reshape(*lead, -1), R.reshape(*lead, *R.shape[1:])

    def length(self, q: torch.Tensor) -> torch.Tensor:
        """Musculotendon lengths (batch, M), m, at joint angles q (batch, 2), rad."""
        return self.length_and_moment_arms(q)[0]

    def _apply(self, fn, *args, **kwargs):
        self.__dict__.pop("_per_dtype", None)  # cached casts of the buffers
        return super()._apply(fn, *args, **kwargs)

    def forward(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Same as :meth:`length_and_moment_arms`."""
        return self.length_and_moment_arms(q)

    def extra_repr(self) -> str:
        return f"muscles={list(self._names)}, fit={self.fit}"
