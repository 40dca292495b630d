"""Observability Gramian of the linearized execution network (eqs. 33-38)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from neuromotor.analysis import (
    eigen_direction_sets,
    excitation_error,
    execution_system_matrix,
    linearized_execution_matrix,
    noise_along_directions,
    observability_gramian,
    output_energy,
    trajectory_gramian,
)
from neuromotor.networks import ExecutionRNN

TAU_S = 0.01  # the paper's neuron time constant
T2_S = 0.27  # the paper's execution time


def _execution_network(N: int = 200, d: int = 9, radius: float = 0.9, seed: int = 0):
    """Random J_e with spectral radius about `radius` and a sparse non-negative V_e, as Table II."""
    rng = np.random.default_rng(seed)
    J = radius * rng.standard_normal((N, N)) / math.sqrt(N)
    V = rng.uniform(0.0, 0.1, (d, N)) * (rng.random((d, N)) > 0.5)
    return J, V


@pytest.fixture(scope="module")
def system():
    J, V = _execution_network()
    A = execution_system_matrix(J, tau_s=TAU_S).numpy()
    return J, A, V


def test_linearized_matrices():
    J, _ = _execution_network(N=6, d=2)
    A = linearized_execution_matrix(J, slope=0.8)
    assert torch.allclose(A, torch.from_numpy(0.8 * J - np.eye(6)), atol=0)  # eq. (34)
    assert torch.allclose(execution_system_matrix(J, tau_s=0.02), A / 0.02, rtol=1e-15)


@pytest.mark.parametrize("horizon_s", [None, T2_S])
@pytest.mark.parametrize("rel_tol", [1e-8])
def test_gramian_solves_its_lyapunov_equation(system, horizon_s, rel_tol):
    _, A, V = system
    Q = observability_gramian(A, V, horizon_s=horizon_s).numpy()
    rhs = V.T @ V
    if horizon_s is not None:  # Q_T solves A^T Q_T + Q_T A + C^T C - E^T C^T C E = 0
        E = np.asarray(torch.linalg.matrix_exp(torch.from_numpy(A * horizon_s)))
        rhs = rhs - E.T @ rhs @ E
    residual = A.T @ Q + Q @ A + rhs
    assert np.linalg.norm(residual) / np.linalg.norm(rhs) < rel_tol


@pytest.mark.parametrize("horizon_s", [None, T2_S])
@pytest.mark.parametrize("rel_tol", [2e-13])  # measured 6.1e-14 (None), 6.2e-14 (T2_S)
def test_gramian_matches_the_eigendecomposition_closed_form(system, horizon_s, rel_tol):
    """With A = S diag(lam) S^-1 and W = S^-1, Q = W^T [(S^T C^T C S)_ij f_ij] W, where
    f_ij = -1 / (lam_i + lam_j) (T = inf) or expm1((lam_i + lam_j) T) / (lam_i + lam_j): the
    integral done mode by mode, independently of the Lyapunov solver (cond(S) = 325 here)."""
    _, A, V = system
    lam, S = np.linalg.eig(A)
    W = np.linalg.inv(S)
    L = lam[:, None] + lam[None, :]
    f = -1.0 / L if horizon_s is None else np.expm1(L * horizon_s) / L
    expected = W.T @ ((S.T @ V.T @ V @ S) * f) @ W
    assert np.abs(expected.imag).max() < 1e-15  # a real matrix, to rounding
    Q = observability_gramian(A, V, horizon_s=horizon_s).numpy()
    assert np.linalg.norm(Q - expected.real) / np.linalg.norm(Q) < rel_tol
    evals = np.linalg.eigvalsh(Q)  # positive semi-definite: an integral of squares
    assert evals.min() >= -1e-12 * evals.max()


@pytest.mark.parametrize(
    "horizon_s, dt_s, rel_tol",
    [(None, 1e-4, 1e-7), (T2_S, 1e-4, 1e-7), (0.05, 1e-4, 1e-7)],
)
def test_gramian_matches_the_integrated_output_energy(system, horizon_s, dt_s, rel_tol):
    _, A, V = system
    dx = np.random.default_rng(1).standard_normal((5, A.shape[0]))
    Q = observability_gramian(A, V, horizon_s=horizon_s).numpy()
    if horizon_s is None:  # integrate over 40 time constants of the slowest mode
        horizon = 40.0 / np.abs(np.linalg.eigvals(A).real).min()
    else:
        horizon = horizon_s
    energy = output_energy(A, V, dx, horizon_s=horizon, dt=dt_s).numpy()
    quadratic = np.einsum("bi,ij,bj->b", dx, Q, dx)
    np.testing.assert_allclose(quadratic, energy, rtol=rel_tol)


@pytest.mark.parametrize("a, c, horizon_s", [(3.0, 2.0, None), (3.0, 2.0, 0.4), (50.0, 0.5, 0.01)])
def test_scalar_gramian_closed_form(a, c, horizon_s):
    # x' = -a x, y = c x: Q = c^2 / (2a) (1 - exp(-2 a T))
    Q = observability_gramian(np.array([[-a]]), np.array([[c]]), horizon_s=horizon_s).item()
    decay = 0.0 if horizon_s is None else math.exp(-2 * a * horizon_s)
    assert Q == pytest.approx(c**2 / (2 * a) * (1 - decay), rel=1e-13)


def test_excitation_error_is_the_energy_of_the_linearized_output(system):
    # eq. (38): integral ||0.8 V_e exp(A t / tau) dx||^2 dt = 0.64 dx^T Q dx
    _, A, V = system
    dx = np.random.default_rng(2).standard_normal((3, A.shape[0]))
    Q = observability_gramian(A, V, horizon_s=T2_S)
    e = excitation_error(Q, dx, slope=0.8).numpy()
    energy = output_energy(A, 0.8 * V, dx, horizon_s=T2_S, dt=1e-4).numpy()
    np.testing.assert_allclose(e, energy, rtol=1e-7)


def test_tau_scales_the_infinite_horizon_gramian():
    J, V = _execution_network(N=40, d=3, seed=3)
    Q_dimless = observability_gramian(linearized_execution_matrix(J), V)
    Q_seconds = observability_gramian(execution_system_matrix(J, tau_s=TAU_S), V)
    assert torch.allclose(Q_seconds, TAU_S * Q_dimless, rtol=1e-9, atol=0)


@pytest.mark.parametrize("shift, message", [(0.5, "0.5"), (0.0, "stable")])
def test_unstable_system_raises_with_its_largest_real_part(shift, message):
    A = np.diag([-1.0, -2.0, shift])
    with pytest.raises(ValueError, match=message):
        observability_gramian(A, np.ones((1, 3)))


@pytest.mark.parametrize(
    "A, C, horizon_s, message",
    [
        (-np.eye(3), np.ones((2, 4)), None, "columns"),
        (-np.ones((3, 2)), np.ones((2, 2)), None, "square"),
        (-np.eye(2) * np.nan, np.ones((1, 2)), None, "non-finite"),
        (-np.eye(2), np.ones((1, 2)), 0.0, "horizon_s"),
        (-np.eye(2), np.ones((1, 2)), -1.0, "horizon_s"),
    ],
)
def test_bad_gramian_input_raises(A, C, horizon_s, message):
    with pytest.raises(ValueError, match=message):
        observability_gramian(A, C, horizon_s=horizon_s)


def test_direction_sets_partition_the_eigenvectors(system):
    _, A, V = system
    Q = observability_gramian(A, V)
    sets = eigen_direction_sets(Q, n_sets=25, set_size=8)
    assert sets.directions.shape == (25, 8, 200)
    assert sets.eigenvalues.shape == (25, 8)
    D = sets.directions.reshape(200, 200)
    lam = sets.eigenvalues.reshape(200)
    # every eigenvector exactly once: the 200 directions are orthonormal
    assert torch.allclose(D @ D.T, torch.eye(200, dtype=torch.float64), atol=1e-10)
    assert (lam[1:] <= lam[:-1]).all()  # set 0 = most observable, non-increasing across sets
    assert (sets.eigenvalues[:-1].min(dim=1).values >= sets.eigenvalues[1:].max(dim=1).values).all()
    scale = lam.abs().max()
    assert torch.allclose(D @ Q, lam[:, None] * D, atol=1e-10 * scale)  # Q e = lambda e
    assert torch.allclose(lam.sum(), torch.trace(Q), rtol=1e-10)


@pytest.mark.parametrize("n_sets, set_size", [(24, 8), (25, 7), (0, 8)])
def test_direction_sets_must_cover_all_eigenvectors(n_sets, set_size):
    with pytest.raises(ValueError, match="n_sets"):
        eigen_direction_sets(np.eye(200), n_sets=n_sets, set_size=set_size)


def test_noise_along_directions():
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(4, 10, generator=g)
    directions = torch.randn(3, 10, generator=g) * 5  # not unit length: normalized inside
    norms = torch.tensor([0.1, 0.5])
    x = noise_along_directions(x0, directions, norms)
    assert x.shape == (2, 3, 4, 10) and x.dtype == x0.dtype
    delta = x - x0[None, None]
    assert torch.allclose(delta.norm(dim=-1), norms[:, None, None].expand(2, 3, 4), atol=1e-6)
    unit = directions / directions.norm(dim=1, keepdim=True)
    assert torch.allclose(delta[1, 2, 3], 0.5 * unit[2], atol=1e-6)
    with pytest.raises(ValueError, match="zero vector"):
        noise_along_directions(x0, torch.zeros(1, 10), norms)
    with pytest.raises(ValueError, match="columns"):
        noise_along_directions(x0, torch.ones(1, 9), norms)


# ---------------------------------------------------------------------- trajectory Gramian
@pytest.fixture(scope="module")
def small_execution_network():
    net = ExecutionRNN(generator=5, n_neurons=40, dtype=torch.float64)
    x0 = torch.randn(3, 40, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    return net, x0


def test_trajectory_gramian_is_the_output_energy_of_small_deviations(small_execution_network):
    """dx^T Q dx equals the summed energy of the excitation change, by central differences."""
    net, x0 = small_execution_network
    steps, dt, eps = 60, 1e-3, 1e-6
    Q = trajectory_gramian(net, x0, steps, dt)
    torch.testing.assert_close(Q, Q.T)
    assert torch.linalg.eigvalsh(Q).min() > -1e-12 * torch.linalg.eigvalsh(Q).max()
    dx = torch.randn(4, 40, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    with torch.no_grad():
        energy = torch.zeros(4, dtype=torch.float64)
        for i in range(x0.shape[0]):  # mean over the linearization points, as Q
            plus = net.excitations(x0[i] + eps * dx, steps)
            minus = net.excitations(x0[i] - eps * dx, steps)
            dz = (plus - minus) / (2 * eps)  # (steps, 4, d)
            energy += dt * (dz**2).sum(dim=(0, 2)) / x0.shape[0]
    quad = torch.einsum("bi,ij,bj->b", dx, Q, dx)
    torch.testing.assert_close(quad, energy, rtol=1e-6, atol=1e-12)


def test_trajectory_gramian_leaves_the_network_unchanged(small_execution_network):
    net, x0 = small_execution_network
    f32 = ExecutionRNN(generator=5, n_neurons=40)
    before = f32.J_e.clone()
    Q = trajectory_gramian(f32, x0.float(), 10, 1e-3)
    assert Q.dtype == torch.float64 and f32.J_e.dtype == torch.float32
    torch.testing.assert_close(f32.J_e, before)


@pytest.mark.parametrize(
    ("x0", "steps", "dt", "match"),
    [
        (torch.zeros(40), 10, 1e-3, "x0 must have shape"),
        (torch.full((1, 40), float("nan")), 10, 1e-3, "x0 must be finite"),
        (torch.zeros(1, 40), 0, 1e-3, "steps must be a positive integer"),
        (torch.zeros(1, 40), 10, 0.0, "dt_s"),
    ],
)
def test_trajectory_gramian_bad_input(small_execution_network, x0, steps, dt, match):
    net, _ = small_execution_network
    with pytest.raises(ValueError, match=match):
        trajectory_gramian(net, x0.double(), steps, dt)
