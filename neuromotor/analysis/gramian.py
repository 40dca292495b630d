"""Observability Gramian of the linearized execution network (Sec. IV-C, eqs. 33-38).

Linearizing ``tanh(x) ~ slope * x`` (the paper's slope 0.8) turns the execution dynamics
``tau dx/dt = -x + J_e tanh(x) + b_e`` (eq. 33) into ``tau dx/dt = A x + b_e`` with
``A = slope * J_e - I`` (eq. 34, dimensionless). A deviation ``dx`` of the initial state then
changes the excitations by ``slope * V_e exp(A t / tau) dx`` (eqs. 35-37), whose energy is

    e = integral_0^T ||slope V_e exp(A t / tau) dx||^2 dt = slope^2 dx^T Q dx      (eq. 38)

Convention implemented here. ``Q`` is the observability Gramian of the pair ``(A / tau, V_e)``
with time in seconds:

    Q = integral_0^T exp((A/tau)^T t) V_e^T V_e exp((A/tau) t) dt          (units: s),

which for ``T = inf`` solves ``(A/tau)^T Q + Q (A/tau) + V_e^T V_e = 0`` and for finite T is
``Q_T = Q - exp((A/tau)^T T) Q exp((A/tau) T)``. The factor ``slope^2 = 0.64`` stays outside
``Q`` (`excitation_error`), as in eq. (38). Using ``A`` instead of ``A / tau`` would give
``Q / tau`` (for T = inf): the same eigenvectors and eigenvalue order, scaled eigenvalues.

Trajectory Gramian (option). The uniform slope is a poor model of a learned state, where many
neurons sit far from 0 (``tanh'`` between 0 and 1) and some excitations are clipped at 0 or 1.
`trajectory_gramian` linearizes the network along its actual reaches instead: with
``J_t = dz(t) / dx_e(0)`` (autograd through ``tanh``, the recurrence and the clip; a clipped
excitation has zero derivative),

    Q_traj = mean over the learned states of  sum_k dt J_{t_k}^T J_{t_k}      (units: s),

the empirical observability Gramian of the execution network around those reaches over the
execution horizon. The exact slopes are inside it, so eq. (38) reads ``e = dx^T Q_traj dx``
without the ``slope^2`` factor.

Numerics are float64 NumPy/SciPy; inputs may be torch tensors or NumPy arrays, outputs are
float64 CPU torch tensors.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import scipy.integrate
import scipy.linalg
import torch

__all__ = [
    "linearized_execution_matrix",
    "execution_system_matrix",
    "observability_gramian",
    "excitation_error",
    "trajectory_gramian",
    "output_energy",
    "DirectionSets",
    "eigen_direction_sets",
    "noise_along_directions",
]


def _as_matrix(x, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().to(torch.float64).numpy()
    try:
        x = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a real matrix, got {type(x)!r}") from err
    if x.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix, got shape {x.shape}")
    if x.size == 0:
        raise ValueError(f"{name} is empty (shape {x.shape})")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    return x


def _as_square(x, name: str) -> np.ndarray:
    x = _as_matrix(x, name)
    if x.shape[0] != x.shape[1]:
        raise ValueError(f"{name} must be square, got shape {x.shape}")
    return x


def _check_positive(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def _require_stable(A: np.ndarray, name: str) -> None:
    max_real = float(np.linalg.eigvals(A).real.max())
    if max_real >= 0:
        raise ValueError(
            f"{name} must be stable (all eigenvalues with negative real part); its largest "
            f"real part is {max_real:.6g}"
        )


def linearized_execution_matrix(J_e, slope: float = 0.8) -> torch.Tensor:
    """The linearized execution-network matrix ``A = slope * J_e - I`` (eq. 34).

    Args:
        J_e: (N, N) recurrent weights of the execution network.
        slope: linear approximation of tanh near 0 (the paper's 0.8).

    Returns:
        (N, N) float64 ``A``, dimensionless (the dynamics are ``tau dx/dt = A x + b_e``).
    """
    J = _as_square(J_e, "J_e")
    slope = _check_positive(slope, "slope")
    A = slope * J - np.eye(J.shape[0])  # eq. (34)
    return torch.from_numpy(A)


def execution_system_matrix(J_e, tau_s: float = 0.01, slope: float = 0.8) -> torch.Tensor:
    """The system matrix ``A / tau`` of the linearized execution network, 1/s (eq. 35).

    Args:
        J_e: (N, N) recurrent weights of the execution network.
        tau_s: neuron time constant tau, s (the paper's 10 ms).
        slope: linear approximation of tanh near 0 (the paper's 0.8).

    Returns:
        (N, N) float64 ``(slope * J_e - I) / tau``, 1/s.
    """
    tau_s = _check_positive(tau_s, "tau_s")
    return linearized_execution_matrix(J_e, slope) / tau_s


def observability_gramian(A_over_tau, C, horizon_s: float | None = None) -> torch.Tensor:
    """Observability Gramian ``Q`` of the pair ``(A/tau, C)`` (eq. 38).

    Infinite horizon: ``Q`` solves ``(A/tau)^T Q + Q (A/tau) + C^T C = 0``
    (``scipy.linalg.solve_continuous_lyapunov``). Finite horizon T:
    ``Q_T = Q - exp((A/tau)^T T) Q exp((A/tau) T)``, the same integral cut at T.

    Args:
        A_over_tau: (N, N) stable system matrix, 1/s (`execution_system_matrix`).
        C: (d, N) output matrix (the execution network's ``V_e``).
        horizon_s: integration horizon T, s; None for T = inf (the paper's choice; its
            execution stage lasts t2 = 0.27 s).

    Returns:
        (N, N) float64 symmetric positive semi-definite ``Q``, in s (output units^2 * s).

    Raises:
        ValueError: if ``A_over_tau`` is not a finite, stable square matrix, ``C`` does not have
            N columns, or ``horizon_s`` is not positive.
    """
    A = _as_square(A_over_tau, "A_over_tau")
    C = _as_matrix(C, "C")
    if C.shape[1] != A.shape[0]:
        raise ValueError(f"C must have N={A.shape[0]} columns, got shape {C.shape}")
    _require_stable(A, "A_over_tau")
    Q = scipy.linalg.solve_continuous_lyapunov(A.T, -C.T @ C)
    if horizon_s is not None:
        T = _check_positive(horizon_s, "horizon_s")
        E = scipy.linalg.expm(A * T)
        Q = Q - E.T @ Q @ E
    Q = 0.5 * (Q + Q.T)  # remove the solver's round-off asymmetry
    return torch.from_numpy(Q)


def trajectory_gramian(exec_net, x0, steps: int, dt_s: float) -> torch.Tensor:
    """Empirical observability Gramian of an execution network along its reaches from ``x0``.

    ``Q = mean_i sum_{k < steps} dt J_ik^T J_ik`` with ``J_ik = dz(t_k) / dx_e(0)`` at
    ``x_e(0) = x0[i]`` (forward-mode autograd through ``exec_net.excitations`` in float64, the
    k-th excitation read out from ``x_e[k]``); see the module docstring.

    Args:
        exec_net: an ``ExecutionRNN`` or ``OneRNN`` (anything with ``excitations(x0, steps)``
            and buffers/parameters that ``.double()`` converts); it is copied, not changed.
        x0: (k, N) initial states the network is linearized around (the learned states).
        steps: execution steps of the horizon (270: t2 = 0.27 s).
        dt_s: network time step, s.

    Returns:
        (N, N) float64 symmetric positive semi-definite ``Q_traj``, s.
    """
    x0 = torch.as_tensor(x0)
    if x0.ndim != 2 or x0.shape[0] < 1:
        raise ValueError(f"x0 must have shape (k, N) with k >= 1, got {tuple(x0.shape)}")
    if not torch.isfinite(x0).all():
        raise ValueError("x0 must be finite")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    dt = _check_positive(dt_s, "dt_s")
    net = copy.deepcopy(exec_net).to(device="cpu", dtype=torch.float64)

    def outputs(x: torch.Tensor) -> torch.Tensor:  # (N,) -> (steps, d)
        return net.excitations(x[None], steps)[:, 0, :]

    with torch.no_grad():
        jac = torch.func.vmap(torch.func.jacfwd(outputs))(x0.detach().cpu().double())
    jac = jac.reshape(x0.shape[0], -1, x0.shape[1])  # (k, steps * d, N)
    Q = dt * torch.einsum("kon,kom->nm", jac, jac) / x0.shape[0]
    return 0.5 * (Q + Q.T)


def excitation_error(Q, dx, slope: float = 0.8) -> torch.Tensor:
    """Energy of the excitation change caused by initial-state deviations (eq. 38).

    Args:
        Q: (N, N) observability Gramian of ``(A/tau, V_e)``, s.
        dx: (batch, N) initial-state deviations ``x_0 - x_0*``.
        slope: linear approximation of tanh (the paper's 0.8).

    Returns:
        (batch,) float64 ``slope^2 dx^T Q dx``, (excitation)^2 * s.
    """
    Q = _as_square(Q, "Q")
    dx = _as_matrix(dx, "dx")
    if dx.shape[1] != Q.shape[0]:
        raise ValueError(f"dx must have N={Q.shape[0]} columns, got shape {dx.shape}")
    slope = _check_positive(slope, "slope")
    return torch.from_numpy(slope**2 * np.einsum("bi,ij,bj->b", dx, Q, dx))  # eq. (38)


def output_energy(A_over_tau, C, dx, horizon_s: float, dt: float) -> torch.Tensor:
    """Output energy ``integral_0^T ||C exp((A/tau) t) dx||^2 dt`` by quadrature.

    The free response is propagated exactly on the grid ``t_k = k * dt`` (repeated products with
    ``expm((A/tau) dt)``) and its squared norm integrated by Simpson's rule. This is the
    independent check of `observability_gramian`: ``dx^T Q_T dx`` should equal it.

    Args:
        A_over_tau: (N, N) system matrix, 1/s.
        C: (d, N) output matrix.
        dx: (batch, N) initial states (or deviations).
        horizon_s: horizon T, s; use several of the slowest decay times for T = inf.
        dt: quadrature step, s; T / dt is rounded to the nearest integer.

    Returns:
        (batch,) float64 output energies, output units^2 * s.
    """
    A = _as_square(A_over_tau, "A_over_tau")
    C = _as_matrix(C, "C")
    dx = _as_matrix(dx, "dx")
    N = A.shape[0]
    if C.shape[1] != N or dx.shape[1] != N:
        raise ValueError(f"C and dx must have N={N} columns, got shapes {C.shape} and {dx.shape}")
    T = _check_positive(horizon_s, "horizon_s")
    dt = _check_positive(dt, "dt")
    steps = max(2, round(T / dt))
    h = T / steps
    step = scipy.linalg.expm(A * h)
    x = dx.T.copy()  # (N, batch)
    power = np.empty((steps + 1, dx.shape[0]))
    for k in range(steps + 1):
        power[k] = ((C @ x) ** 2).sum(axis=0)
        x = step @ x
    return torch.from_numpy(scipy.integrate.simpson(power, dx=h, axis=0))


@dataclass(frozen=True, eq=False)
class DirectionSets:
    """Eigenvectors of ``Q`` sorted by descending eigenvalue and grouped into sets.

    Attributes:
        eigenvalues: (n_sets, set_size) eigenvalues; set 0 holds the largest (most observable).
        directions: (n_sets, set_size, N) unit eigenvectors, one per row.
    """

    eigenvalues: torch.Tensor
    directions: torch.Tensor


def eigen_direction_sets(Q, n_sets: int = 25, set_size: int = 8) -> DirectionSets:
    """Sort the eigenvectors of ``Q`` by eigenvalue and split them into sets (Sec. IV-C, Fig. 12).

    The paper's 200 eigenvectors in 25 sets of 8: set 0 has the 8 largest eigenvalues. Each
    eigenvector's largest-magnitude component is made positive.

    Args:
        Q: (N, N) symmetric matrix (an observability Gramian).
        n_sets: number of sets; ``n_sets * set_size`` must equal N.
        set_size: eigenvectors per set.

    Returns:
        The `DirectionSets`, float64.
    """
    Q = _as_square(Q, "Q")
    N = Q.shape[0]
    for name, value in (("n_sets", n_sets), ("set_size", set_size)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if n_sets * set_size != N:
        raise ValueError(
            f"n_sets * set_size must equal N={N} so that every eigenvector is used once, got "
            f"n_sets={n_sets}, set_size={set_size}"
        )
    evals, evecs = np.linalg.eigh(0.5 * (Q + Q.T))  # ascending
    order = np.argsort(-evals, kind="stable")
    evals, evecs = evals[order], evecs[:, order]
    idx = np.abs(evecs).argmax(axis=0)
    signs = np.sign(evecs[idx, np.arange(N)])
    evecs = evecs * np.where(signs == 0, 1.0, signs)
    return DirectionSets(
        eigenvalues=torch.from_numpy(evals.reshape(n_sets, set_size).copy()),
        directions=torch.from_numpy(evecs.T.reshape(n_sets, set_size, N).copy()),
    )


def noise_along_directions(
    x0: torch.Tensor, directions: torch.Tensor, norms: torch.Tensor
) -> torch.Tensor:
    """Initial states perturbed by fixed-norm noise along given directions (Fig. 12 experiment).

    Args:
        x0: (m, N) initial states (e.g. the learned states of the circle's targets).
        directions: (k, N) directions; each is normalized to unit length.
        norms: (p,) Euclidean norms of the perturbation.

    Returns:
        (p, k, m, N) ``x0[i] + norms[a] * directions[b] / ||directions[b]||`` at ``[a, b, i]``,
        in ``x0``'s dtype and device.
    """
    for name, x, nd in (("x0", x0, 2), ("directions", directions, 2), ("norms", norms, 1)):
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"{name} must be a torch.Tensor, got {type(x)!r}")
        if x.ndim != nd or x.shape[0] == 0:
            raise ValueError(f"{name} must be a non-empty {nd}-D tensor, got {tuple(x.shape)}")
        if not torch.isfinite(x).all():
            raise ValueError(f"{name} contains non-finite values")
    if directions.shape[1] != x0.shape[1]:
        raise ValueError(
            f"directions must have N={x0.shape[1]} columns, got shape {tuple(directions.shape)}"
        )
    d = directions.to(dtype=x0.dtype, device=x0.device)
    length = d.norm(dim=1, keepdim=True)
    if (length == 0).any():
        raise ValueError("directions contains a zero vector; directions must be non-zero")
    unit = d / length
    r = norms.to(dtype=x0.dtype, device=x0.device)
    return x0[None, None] + r[:, None, None, None] * unit[None, :, None, :]
