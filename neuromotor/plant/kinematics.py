"""Hand forward kinematics in the sagittal plane, fitted to OpenSim (MoBL-ARMS 4.1).

The hand centre of mass ``p(q)`` (thorax frame projected on the sagittal plane: x anterior,
y superior, m) and the stick-figure points (glenohumeral centre, elbow centre, wrist centre) are
smooth functions of ``q = (shoulder_elv, elbow_flexion)`` (rad). Each is a total-degree-capped
Chebyshev polynomial fitted by least squares to the packaged OpenSim grid (shoulder 0..120 deg x
elbow 0..130 deg, step 10 deg). The fit keeps what a planar two-link model cannot: the shoulder
rhythm (the GH centre moves up to 5.4 cm), the 4.6 deg between the joint axes, and the
offsets of the COMs from the link lines.

The Jacobian ``J = dp/dq`` comes from the same coefficients, so the hand velocity is
``v = J qd``. :meth:`HandKinematics.inverse` solves ``p(q) = p_d`` within the joint ranges of the
grid (the range of the fit) by projected, damped Gauss-Newton.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from torch import nn

from ._basis import ChebyshevBasis2D, evaluate_monomial, fit_linear, monomial_coefficients
from .data import read_csv

__all__ = ["HandKinematics", "KinematicsFit"]

_GRID_FILE = "mobl41_grid_kinematics_thorax_frame.csv"
_DEG = math.pi / 180.0

_POINTS = (
    ("shoulder", "gh_centre"),
    ("elbow", "elbow_centre"),
    ("wrist", "wrist_centre"),
    ("hand", "hand_com"),
)
"""Stick-figure points: (name in this module, column prefix in the grid file)."""

_STARTS = 4
"""Number of starting postures of the inverse kinematics when no guess is given."""


@dataclass(frozen=True)
class KinematicsFit:
    """Options of the least-squares fit of the point positions.

    Attributes:
        degree: maximum Chebyshev degree per joint (shoulder, elbow).
        max_total_degree: cap on the sum of the two degrees (None = full tensor product).
    """

    degree: tuple[int, int] = (8, 8)
    max_total_degree: int | None = 8

    def __post_init__(self) -> None:
        if len(self.degree) != 2 or any(int(d) != d or d < 0 for d in self.degree):
            raise ValueError(f"degree must be two non-negative integers, got {self.degree!r}")
        if self.max_total_degree is not None and self.max_total_degree < 0:
            raise ValueError(
                f"max_total_degree must be None or >= 0, got {self.max_total_degree!r}"
            )


@lru_cache(maxsize=1)
def _grid() -> tuple[np.ndarray, np.ndarray]:
    """Grid joint angles (n, 2) rad and point positions (n, P, 2) m (x anterior, y superior)."""
    d = read_csv(_GRID_FILE)
    q = np.stack([d["shoulder_elv_deg"], d["elbow_flexion_deg"]], -1) * _DEG
    xy = np.stack([np.stack([d[c + "_x"], d[c + "_y"]], -1) for _, c in _POINTS], 1)
    return q, xy


def _basis(fit: KinematicsFit) -> ChebyshevBasis2D:
    q = _grid()[0]
    lo, hi = q.min(0), q.max(0)
    return ChebyshevBasis2D(
        degree=tuple(int(d) for d in fit.degree),
        center_rad=tuple(float(c) for c in (lo + hi) / 2),
        half_width_rad=tuple(float(h) for h in (hi - lo) / 2),
        max_total_degree=fit.max_total_degree,
    )


def _fit_points(fit: KinematicsFit, keep: np.ndarray | None = None) -> np.ndarray:
    """Coefficients (K, P, 2) of every point's (x, y), from the grid points ``keep`` (mask)."""
    q, xy = _grid()
    keep = np.ones(q.shape[0], dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    phi, _ = _basis(fit).features_np(q[keep])
    coef = fit_linear(phi, xy[keep].reshape(int(keep.sum()), -1))
    return coef.reshape(-1, len(_POINTS), 2)


@lru_cache(maxsize=8)
def _fitted(fit: KinematicsFit) -> tuple[np.ndarray, dict[str, float]]:
    """Coefficients (K, P, 2) and max grid error per point, m (cached per fit options)."""
    q, xy = _grid()
    coef = _fit_points(fit)
    phi, _ = _basis(fit).features_np(q)
    err = np.linalg.norm(np.einsum("nk,kpc->npc", phi, coef) - xy, axis=-1).max(0)
    coef.setflags(write=False)
    return coef, {name: float(e) for (name, _), e in zip(_POINTS, err, strict=True)}


class HandKinematics(nn.Module):
    """Hand position ``p(q)``, Jacobian ``J = dp/dq`` and velocity ``v = J qd`` (sagittal plane).

    Args:
        fit: options of the least-squares fit (``KinematicsFit()`` by default).
    """

    def __init__(self, fit: KinematicsFit | None = None):
        super().__init__()
        fit = KinematicsFit() if fit is None else fit
        if not isinstance(fit, KinematicsFit):
            raise ValueError(f"fit must be a KinematicsFit, got {type(fit).__name__}")
        self.fit = fit
        self._basis = _basis(fit)
        coef, errors = _fitted(fit)
        self._errors = errors
        q = _grid()[0]
        # (K, P, 2) coefficients of the points' (x, y), m
        self.register_buffer("coef", torch.tensor(coef, dtype=torch.float64))
        # the hand's (x, y) as (I, J, 2) tensor-product monomial coefficients (fast path)
        self.register_buffer(
            "hand_coef_monomial", torch.tensor(monomial_coefficients(self._basis, coef[:, -1, :]))
        )
        # joint ranges of the fit (the OpenSim grid): shoulder [0, 120] deg, elbow [0, 130] deg
        self.register_buffer("q_min", torch.tensor(q.min(0), dtype=torch.float64))
        self.register_buffer("q_max", torch.tensor(q.max(0), dtype=torch.float64))
        g1, g2 = np.meshgrid(
            np.arange(q[:, 0].min(), q[:, 0].max() + 1e-9, 5 * _DEG),
            np.arange(q[:, 1].min(), q[:, 1].max() + 1e-9, 5 * _DEG),
            indexing="ij",
        )
        # (S, 2) starting postures of the inverse kinematics, a 5 deg grid over the ranges, rad
        self.register_buffer(
            "_seeds", torch.tensor(np.stack([g1.ravel(), g2.ravel()], -1)), persistent=False
        )

    @property
    def point_names(self) -> tuple[str, ...]:
        """Names of the keys of :meth:`points`."""
        return tuple(name for name, _ in _POINTS)

    def fit_report(self) -> dict[str, float]:
        """Maximum position error of each point on the OpenSim grid, m."""
        return dict(self._errors)

    # ------------------------------------------------------------------ forward kinematics
    @staticmethod
    def _check(x: torch.Tensor, name: str) -> torch.Tensor:
        if not torch.is_tensor(x) or not x.is_floating_point():
            raise ValueError(f"{name} must be a floating-point tensor of shape (..., 2), got {x!r}")
        if x.ndim < 1 or x.shape[-1] != 2:
            raise ValueError(f"{name} must have shape (..., 2), got {tuple(x.shape)}")
        return x

    def points(self, q: torch.Tensor) -> dict[str, torch.Tensor]:
        """Stick-figure points for plots.

        Args:
            q: (batch, 2) joint angles (shoulder_elv, elbow_flexion), rad.

        Returns:
            {'shoulder' (GH centre), 'elbow', 'wrist', 'hand' (COM)}: each (batch, 2), m,
            thorax frame (x anterior, y superior).
        """
        q = self._check(q, "q")
        phi, _ = self._basis.features(q)
        xy = torch.einsum("...k,kpc->...pc", phi, self.coef.to(q.dtype))
        return {name: xy[..., i, :] for i, (name, _) in enumerate(_POINTS)}

    def position_and_jacobian(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Hand position and its Jacobian.

        Args:
            q: (batch, 2) joint angles (shoulder_elv, elbow_flexion), rad.

        Returns:
            p: (batch, 2) hand COM position (x anterior, y superior), m.
            J: (batch, 2, 2) ``J[..., i, j] = dp_i / dq_j``, m/rad.
        """
        q = self._check(q, "q")
        return evaluate_monomial(self._basis, q, self.hand_coef_monomial.to(q.dtype))

    def position(self, q: torch.Tensor) -> torch.Tensor:
        """Hand COM position (batch, 2), m, at joint angles q (batch, 2), rad."""
        return self.position_and_jacobian(q)[0]

    def velocity(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """Hand velocity ``v = J qd``.

        Args:
            q: (batch, 2) joint angles, rad.
            qd: (batch, 2) joint velocities, rad/s.

        Returns:
            (batch, 2) hand COM velocity, m/s.
        """
        qd = self._check(qd, "qd")
        if qd.shape != q.shape:
            raise ValueError(f"qd must have the shape of q {tuple(q.shape)}, got {tuple(qd.shape)}")
        J = self.position_and_jacobian(q)[1]
        return (J @ qd.unsqueeze(-1)).squeeze(-1)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """Same as :meth:`position`."""
        return self.position(q)

    # ------------------------------------------------------------------ inverse kinematics
    def solve(
        self, p: torch.Tensor, q_guess: torch.Tensor | None = None, iterations: int = 20
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint angles within the joint ranges closest to reaching ``p``, and the residual.

        Levenberg-Marquardt (damped Gauss-Newton) projected on the joint ranges, in float64, with
        a fixed number of iterations. It starts from ``q_guess``, or from the 4 postures of a
        5 deg grid over the joint ranges whose hands are nearest to ``p`` and keeps the best.
        No gradient flows through the result.

        Args:
            p: (batch, 2) hand positions (x anterior, y superior), m.
            q_guess: (batch, 2) starting joint angles, rad, or None.
            iterations: number of Gauss-Newton steps (>= 1).

        Returns:
            q: (batch, 2) joint angles in [q_min, q_max], rad, dtype of ``p``.
            residual: (batch,) ``|p(q) - p|``, m (below 1e-11 m for a reachable target).
        """
        p = self._check(p, "p")
        if int(iterations) != iterations or iterations < 1:
            raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
        shape = p.shape
        target = p.detach().reshape(-1, 2).to(self.coef.device, torch.float64)
        lo, hi = self.q_min.to(torch.float64), self.q_max.to(torch.float64)
        with torch.no_grad():
            if q_guess is None:
                # several starts: near the elbow's zero limit the nearest seed alone may lie in
                # the basin of the mirror posture (elbow < 0), which the box cuts off
                seeds = self._seeds.to(torch.float64)
                nearest = torch.cdist(target, self.position(seeds)).topk(_STARTS, largest=False)
                q = seeds[nearest.indices.reshape(-1)]
                target = target.repeat_interleave(_STARTS, 0)
            else:
                q_guess = self._check(q_guess, "q_guess")
                if q_guess.shape != shape:
                    raise ValueError(
                        f"q_guess must have the shape of p {tuple(shape)}, "
                        f"got {tuple(q_guess.shape)}"
                    )
                q = q_guess.detach().reshape(-1, 2).to(lo.device, torch.float64)
                q = torch.maximum(torch.minimum(q, hi), lo)
            # Levenberg-Marquardt: damped normal equations (J^T J + mu I) dq = -J^T r, a step
            # kept only if it lowers |r|, the damping mu adapted per target
            eye = torch.eye(2, dtype=torch.float64, device=lo.device)
            mu = torch.full(q.shape[:1] + (1, 1), 1e-4, dtype=torch.float64, device=lo.device)
            cost = (self.position(q) - target).square().sum(-1)
            for _ in range(int(iterations)):
                pq, J = self.position_and_jacobian(q)
                Jt = J.transpose(-1, -2)
                dq = -torch.linalg.solve(Jt @ J + mu * eye, Jt @ (pq - target).unsqueeze(-1))
                q_new = torch.maximum(torch.minimum(q + dq.squeeze(-1), hi), lo)
                cost_new = (self.position(q_new) - target).square().sum(-1)
                better = cost_new < cost
                q = torch.where(better.unsqueeze(-1), q_new, q)
                cost = torch.where(better, cost_new, cost)
                mu = torch.where(better[:, None, None], mu / 3, mu * 4).clamp(1e-12, 1e6)
            residual = (self.position(q) - target).norm(dim=-1)
            if q_guess is None:
                best = residual.reshape(-1, _STARTS).argmin(-1)
                rows = torch.arange(best.shape[0], device=best.device) * _STARTS + best
                q, residual = q[rows], residual[rows]
        return q.to(p.device, p.dtype).reshape(shape), residual.to(p.device, p.dtype).reshape(
            shape[:-1]
        )

    def inverse(
        self,
        p: torch.Tensor,
        q_guess: torch.Tensor | None = None,
        iterations: int = 20,
        tol_m: float = 1e-6,
    ) -> torch.Tensor:
        """Joint angles that put the hand at ``p``, within the joint ranges.

        Args:
            p: (batch, 2) hand positions (x anterior, y superior), m.
            q_guess: (batch, 2) starting joint angles, rad, or None (see :meth:`solve`).
            iterations: number of Gauss-Newton steps.
            tol_m: largest accepted residual ``|p(q) - p|``, m.

        Returns:
            (batch, 2) joint angles, rad.

        Raises:
            ValueError: if a target is outside the workspace reachable within the joint ranges
                (shoulder_elv [0, 120] deg, elbow_flexion [0, 130] deg); the message gives the
                target and its residual.
        """
        if not tol_m > 0:
            raise ValueError(f"tol_m must be positive, got {tol_m!r}")
        q, residual = self.solve(p, q_guess, iterations)
        bad = residual > tol_m
        if bool(bad.any()):
            worst = int(residual.reshape(-1).argmax())
            target = p.detach().reshape(-1, 2)[worst].tolist()
            raise ValueError(
                f"{int(bad.sum())} target(s) outside the workspace reachable within the joint "
                f"ranges (shoulder_elv [0, 120] deg, elbow_flexion [0, 130] deg): e.g. p = "
                f"{target} m, residual {float(residual.reshape(-1)[worst]):.3g} m > tol_m {tol_m}"
            )
        return q

    def reachable(
        self, p: torch.Tensor, margin_rad: float = 0.0, tol_m: float = 1e-6
    ) -> torch.Tensor:
        """Whether each target is reachable with every joint ``margin_rad`` inside its range.

        Args:
            p: (batch, 2) hand positions, m.
            margin_rad: required distance of the solution from the joint limits, rad (>= 0).
            tol_m: largest accepted residual, m.

        Returns:
            (batch,) bool.
        """
        half_range = float((self.q_max - self.q_min).min()) / 2
        if not 0.0 <= margin_rad < half_range:
            raise ValueError(f"margin_rad must be in [0, {half_range:.4f}) rad, got {margin_rad!r}")
        q, residual = self.solve(p)
        lo = self.q_min.to(q.device, q.dtype) + margin_rad
        hi = self.q_max.to(q.device, q.dtype) - margin_rad
        inside = ((q >= lo) & (q <= hi)).all(-1)
        return inside & (residual <= tol_m)

    def extra_repr(self) -> str:
        return f"fit={self.fit}"
