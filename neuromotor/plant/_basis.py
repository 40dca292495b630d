"""Smooth 2-D function bases over the joint space, used for every fitted map of the plant.

A map ``f(q) = phi(q) @ c`` is a linear combination of tensor-product Chebyshev polynomials of
the joint angles scaled to [-1, 1] over the data range. The basis gives the features and their
exact first derivatives, so that a fitted length ``L_MT(q)`` and its moment arm ``-dL_MT/dq``, or a
potential ``V(q)`` and its gravity torque ``dV/dq``, come from the same coefficients.

Fitting is done once, in float64 NumPy, by linear least squares on value rows and (optionally)
derivative rows; evaluation is torch, batched, differentiable, any dtype/device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["ChebyshevBasis2D", "fit_linear"]


def _cheb_np(s: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev T_0..T_degree and derivatives at s, shape (n, degree + 1)."""
    n = s.shape[0]
    T = np.zeros((n, degree + 1))
    dT = np.zeros((n, degree + 1))
    T[:, 0] = 1.0
    if degree >= 1:
        T[:, 1] = s
        dT[:, 1] = 1.0
    for k in range(1, degree):
        T[:, k + 1] = 2 * s * T[:, k] - T[:, k - 1]
        dT[:, k + 1] = 2 * T[:, k] + 2 * s * dT[:, k] - dT[:, k - 1]
    return T, dT


def _cheb_torch(s: torch.Tensor, degree: int) -> tuple[torch.Tensor, torch.Tensor]:
    T = [torch.ones_like(s)]
    dT = [torch.zeros_like(s)]
    if degree >= 1:
        T.append(s)
        dT.append(torch.ones_like(s))
    for k in range(1, degree):
        T.append(2 * s * T[k] - T[k - 1])
        dT.append(2 * T[k] + 2 * s * dT[k] - dT[k - 1])
    return torch.stack(T, -1), torch.stack(dT, -1)


@dataclass(frozen=True)
class ChebyshevBasis2D:
    """Tensor-product Chebyshev basis in two joint angles.

    Terms ``T_i(s1) T_j(s2)`` with ``i <= degree[0]``, ``j <= degree[1]`` and, when
    ``max_total_degree`` is set, ``i + j <= max_total_degree``;
    ``s_k = (q_k - center_k) / half_width_k``.

    Attributes:
        degree: maximum degree per joint (shoulder, elbow).
        center_rad: centre of the scaled interval per joint, rad.
        half_width_rad: half width of the scaled interval per joint, rad.
        max_total_degree: optional cap on i + j.
    """

    degree: tuple[int, int]
    center_rad: tuple[float, float]
    half_width_rad: tuple[float, float]
    max_total_degree: int | None = None

    def __post_init__(self) -> None:
        if any(d < 0 for d in self.degree):
            raise ValueError(f"degree must be non-negative, got {self.degree}")
        if any(h <= 0 for h in self.half_width_rad):
            raise ValueError(f"half_width_rad must be positive, got {self.half_width_rad}")

    @property
    def terms(self) -> list[tuple[int, int]]:
        """The (i, j) degree pairs of the basis, in feature order."""
        out = []
        for i in range(self.degree[0] + 1):
            for j in range(self.degree[1] + 1):
                if self.max_total_degree is None or i + j <= self.max_total_degree:
                    out.append((i, j))
        return out

    @property
    def size(self) -> int:
        """Number of features."""
        return len(self.terms)

    # ----------------------------------------------------------------- numpy (fitting)
    def features_np(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features and their q-gradients in float64 NumPy.

        Args:
            q: (n, 2) joint angles, rad.

        Returns:
            phi (n, K) and dphi (n, K, 2), d phi / d q in 1/rad.
        """
        q = np.asarray(q, dtype=np.float64)
        s1 = (q[:, 0] - self.center_rad[0]) / self.half_width_rad[0]
        s2 = (q[:, 1] - self.center_rad[1]) / self.half_width_rad[1]
        T1, dT1 = _cheb_np(s1, self.degree[0])
        T2, dT2 = _cheb_np(s2, self.degree[1])
        idx = self.terms
        ii = np.array([i for i, _ in idx])
        jj = np.array([j for _, j in idx])
        phi = T1[:, ii] * T2[:, jj]
        d1 = dT1[:, ii] * T2[:, jj] / self.half_width_rad[0]
        d2 = T1[:, ii] * dT2[:, jj] / self.half_width_rad[1]
        return phi, np.stack([d1, d2], -1)

    # ----------------------------------------------------------------- torch (evaluation)
    def features(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features and their q-gradients, batched torch.

        Args:
            q: (batch, 2) joint angles, rad.

        Returns:
            phi (batch, K) and dphi (batch, K, 2), d phi / d q in 1/rad.
        """
        s1 = (q[..., 0] - self.center_rad[0]) / self.half_width_rad[0]
        s2 = (q[..., 1] - self.center_rad[1]) / self.half_width_rad[1]
        T1, dT1 = _cheb_torch(s1, self.degree[0])
        T2, dT2 = _cheb_torch(s2, self.degree[1])
        flat = _flat_index(tuple(self.terms), self.degree[1] + 1, q.device)
        lead = q.shape[:-1]

        def outer(a, b):  # (..., I), (..., J) -> (..., K) on the selected terms
            full = (a.unsqueeze(-1) * b.unsqueeze(-2)).reshape(*lead, -1)
            return full if flat is None else full.index_select(-1, flat)

        phi = outer(T1, T2)
        d1 = outer(dT1, T2) / self.half_width_rad[0]
        d2 = outer(T1, dT2) / self.half_width_rad[1]
        return phi, torch.stack([d1, d2], -1)


_INDEX_CACHE: dict = {}


def _flat_index(terms: tuple, n_cols: int, device) -> torch.Tensor | None:
    """Flat indices of ``terms`` in the full (I x J) product, or None when all are kept."""
    key = (terms, n_cols, str(device))
    if key not in _INDEX_CACHE:
        flat = [i * n_cols + j for i, j in terms]
        full = flat == list(range(len(flat))) and (max(i for i, _ in terms) + 1) * n_cols == len(
            flat
        )
        _INDEX_CACHE[key] = None if full else torch.tensor(flat, device=device)
    return _INDEX_CACHE[key]


def fit_linear(
    phi: np.ndarray,
    y: np.ndarray,
    dphi: np.ndarray | None = None,
    dy: np.ndarray | None = None,
    derivative_weight: float = 1.0,
    ridge: float = 0.0,
) -> np.ndarray:
    """Least-squares coefficients of ``y ~ phi @ c`` (and optionally ``dy ~ dphi @ c``).

    Args:
        phi: (n, K) features at the data points.
        y: (n, m) or (n,) values, or None to fit derivatives only (the constant is then
            undetermined and set by the minimum-norm solution).
        dphi: (n, K, 2) feature gradients, or None.
        dy: (n, 2, m) or (n, 2) derivative data matching ``dphi``, or None.
        derivative_weight: row weight of the derivative equations relative to values.
        ridge: Tikhonov regularization added to the normal equations (0 = none).

    Returns:
        (K, m) or (K,) coefficients, float64.
    """
    rows, rhs = [], []
    squeeze = False
    if y is not None:
        y = np.asarray(y, dtype=np.float64)
        squeeze = y.ndim == 1
        rows.append(phi)
        rhs.append(y[:, None] if squeeze else y)
    if dphi is not None and dy is not None:
        dy = np.asarray(dy, dtype=np.float64)
        if dy.ndim == 2:
            squeeze = y is None or squeeze
            dy = dy[..., None]
        n, K, _ = dphi.shape
        rows.append(derivative_weight * dphi.transpose(0, 2, 1).reshape(n * 2, K))
        rhs.append(derivative_weight * dy.reshape(n * 2, -1))
    A = np.concatenate(rows, 0)
    b = np.concatenate(rhs, 0)
    if ridge > 0:
        K = A.shape[1]
        A = np.concatenate([A, np.sqrt(ridge) * np.eye(K)], 0)
        b = np.concatenate([b, np.zeros((K, b.shape[1]))], 0)
    coef, *_ = np.linalg.lstsq(A, b, rcond=None)
    return coef[:, 0] if squeeze else coef


# --------------------------------------------------------------------------- fast evaluation
def chebyshev_to_monomial(degree: int) -> np.ndarray:
    """(degree + 1, degree + 1) matrix A with ``T_i(s) = sum_p A[i, p] s^p``."""
    A = np.zeros((degree + 1, degree + 1))
    A[0, 0] = 1.0
    if degree >= 1:
        A[1, 1] = 1.0
    for k in range(1, degree):
        A[k + 1, 1:] = 2 * A[k, :-1]
        A[k + 1] -= A[k - 1]
    return A


def monomial_coefficients(basis: ChebyshevBasis2D, coef: np.ndarray) -> np.ndarray:
    """Coefficients of a fitted map in the tensor-product monomials of the scaled angles.

    Args:
        basis: the basis the coefficients were fitted in.
        coef: (K,) or (K, M) coefficients of ``basis``'s features.

    Returns:
        (I, J, M) array ``C`` with ``f_m(q) = sum_ij C[i, j, m] s1^i s2^j``.
    """
    coef = np.asarray(coef, dtype=np.float64)
    coef = coef[:, None] if coef.ndim == 1 else coef
    I, J = basis.degree[0] + 1, basis.degree[1] + 1
    dense = np.zeros((I, J, coef.shape[1]))
    for k, (i, j) in enumerate(basis.terms):
        dense[i, j] += coef[k]
    A1, A2 = chebyshev_to_monomial(I - 1), chebyshev_to_monomial(J - 1)
    return np.einsum("ijm,ip,jr->prm", dense, A1, A2)


_EXPONENTS: dict = {}


def _exponents(degree: int, like: torch.Tensor, batch_last: bool) -> torch.Tensor:
    """Cached exponents ``p = 1..degree`` as a tensor shaped for the layout."""
    if torch.compiler.is_compiling():  # a constant of the graph (a cached one would be guarded)
        p = torch.arange(1, degree + 1, dtype=like.dtype, device=like.device)
        return p[:, None] if batch_last else p
    key = (degree, like.dtype, like.device, batch_last)
    hit = _EXPONENTS.get(key)
    if hit is None:
        p = torch.arange(1, degree + 1, dtype=like.dtype, device=like.device)
        hit = _EXPONENTS[key] = p[:, None] if batch_last else p
    return hit


def powers(
    s: torch.Tensor, degree: int, batch_last: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """``s^p`` and ``p s^(p-1)`` for p = 0..degree, by repeated products.

    The one polynomial evaluator of the plant, for both tensor layouts, eager and compiled.

    Args:
        s: (..., batch) scaled variable(s).
        degree: highest power (>= 1).
        batch_last: put the new power axis last (False: ``(..., degree + 1)``) or just before
            the last, batch axis (True: ``(..., degree + 1, batch)``).

    Returns:
        P and dP, each with the power axis added. Eager: one ``cumprod`` over copies of s (a
        ``pow`` by a tensor exponent costs a libm call per element); under ``torch.compile``:
        the same products unrolled, which Inductor fuses into their consumer. Both multiply
        ``s`` in the same order, so they round alike.
    """
    dim = -2 if batch_last else -1
    if torch.compiler.is_compiling():
        P = [torch.ones_like(s), s]
        for _ in range(2, degree + 1):
            P.append(P[-1] * s)
        P = torch.stack(P, dim)
    else:
        x = s.unsqueeze(dim)
        P = torch.cat(
            [
                torch.ones_like(x),
                x.expand(*s.shape[:-1], degree, s.shape[-1])
                if batch_last
                else x.expand(*s.shape, degree),
            ],
            dim,
        ).cumprod(dim)
    lower = P.narrow(dim, 0, degree)  # s^(p-1), p = 1..degree
    dP = torch.cat(
        [torch.zeros_like(lower.narrow(dim, 0, 1)), lower * _exponents(degree, s, batch_last)], dim
    )
    return P, dP


def contract(
    P1: torch.Tensor,
    dP1: torch.Tensor,
    P2: torch.Tensor,
    dP2: torch.Tensor,
    C: torch.Tensor,
    batch_last: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``f = sum_ij C_ijm P1_i P2_j`` and its derivatives through ``dP1`` and ``dP2``.

    Args:
        P1, dP1: (batch, I) factor features of the first variable and their derivatives
            ((I, batch) with ``batch_last``).
        P2, dP2: (batch, J) factor features of the second variable (or (J, batch)).
        C: (I, J, M) coefficients.
        batch_last: the layout of the factors and of the results.

    Returns:
        f, df/dx1, df/dx2: each (batch, M) (or (M, batch)). The three tensor products are
        formed at once and contracted with ``C`` in one matrix product.
    """
    I, J, M = C.shape
    if batch_last:  # (I, 3, B) x (J, 3, B) -> (I J, 3 B), then (M, I J) @ that
        A = torch.stack([P1, dP1, P1], 1)
        Bf = torch.stack([P2, P2, dP2], 1)
        X = (A.unsqueeze(1) * Bf.unsqueeze(0)).flatten(0, 1).flatten(1)
        out = (C.reshape(I * J, M).T @ X).unflatten(1, (3, -1))
        return out[:, 0], out[:, 1], out[:, 2]
    A = torch.stack([P1, dP1, P1])  # (3, B, I)
    Bf = torch.stack([P2, P2, dP2])  # (3, B, J)
    X = (A.unsqueeze(-1) * Bf.unsqueeze(-2)).flatten(-2)  # (3, B, I J)
    f, d1, d2 = (X @ C.reshape(I * J, M)).unbind(0)
    return f, d1, d2


def evaluate_monomial(
    basis: ChebyshevBasis2D, q: torch.Tensor, C: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """A fitted map and its q-gradient from its monomial coefficients (a dozen tensor ops).

    Args:
        basis: the basis (gives the scaling of q).
        q: (..., 2) joint angles, rad.
        C: (I, J, M) from :func:`monomial_coefficients`, in q's dtype and device.

    Returns:
        f (..., M) and df/dq (..., M, 2), per rad.
    """
    lead = q.shape[:-1]
    q = q.reshape(-1, 2)
    s1 = (q[:, 0] - basis.center_rad[0]) / basis.half_width_rad[0]
    s2 = (q[:, 1] - basis.center_rad[1]) / basis.half_width_rad[1]
    P1, dP1 = powers(s1, C.shape[0] - 1)
    P2, dP2 = powers(s2, C.shape[1] - 1)
    f, d1, d2 = contract(P1, dP1, P2, dP2, C)
    df = torch.stack([d1 / basis.half_width_rad[0], d2 / basis.half_width_rad[1]], -1)
    return f.reshape(*lead, -1), df.reshape(*lead, *df.shape[1:])
