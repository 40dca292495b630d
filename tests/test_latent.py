"""PCA latent space of learned initial states (eqs. 18-20, 24, 31)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from neuromotor.generalization import LatentSpace


def _states(n: int, N: int, seed: int = 0, dtype=torch.float64) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    # anisotropic cloud, like learned states: a few strong directions plus small noise
    scales = torch.logspace(0, -2, N, dtype=torch.float64)
    return (torch.randn(n, N, generator=g, dtype=torch.float64) * scales + 0.3).to(dtype)


@pytest.mark.parametrize("n, N, tol", [(8, 200, 1e-10), (4, 200, 1e-10), (8, 8, 1e-10)])
def test_rho_equal_n_reconstructs_learned_states(n, N, tol):
    S = _states(n, N)
    space = LatentSpace.fit(S, rho=n)
    assert space.reconstruction_error(S).max() < tol
    assert torch.allclose(space.decode(space.encode(S)), S, atol=tol, rtol=0)
    assert torch.allclose(space.decode(space.W), S, atol=tol, rtol=0)  # eq. (20) then (24)


@pytest.mark.parametrize("n, N, rho", [(8, 200, 2), (8, 200, 8), (5, 3, 3), (30, 10, 4)])
def test_matches_numpy_covariance_eigendecomposition(n, N, rho):
    S = _states(n, N, seed=1)
    space = LatentSpace.fit(S, rho=rho)
    X = S.numpy()
    C = np.cov(X, rowvar=False, ddof=1)  # eq. (19): 1/(number of states - 1)
    evals, evecs = np.linalg.eigh(C)
    evals, evecs = evals[::-1], evecs[:, ::-1]
    k = min(rho, n - 1)  # the eigenvectors with non-zero eigenvalue are unique up to sign
    np.testing.assert_allclose(space.mean.numpy(), X.mean(axis=0), atol=1e-14)
    np.testing.assert_allclose(space.eigenvalues.numpy()[:k], evals[:k], rtol=1e-9)
    cos = np.abs(np.sum(space.V.numpy()[:, :k] * evecs[:, :k], axis=0))
    np.testing.assert_allclose(cos, 1.0, atol=1e-8)
    np.testing.assert_allclose(space.total_variance.item(), np.trace(C), rtol=1e-12)


@pytest.mark.parametrize("n, N, rho", [(8, 200, 2), (8, 200, 8), (20, 6, 6)])
def test_basis_is_orthonormal_and_coordinates_are_uncorrelated(n, N, rho):
    S = _states(n, N, seed=2)
    space = LatentSpace.fit(S, rho=rho)
    eye = torch.eye(rho, dtype=torch.float64)
    assert torch.allclose(space.V.T @ space.V, eye, atol=1e-12)
    # eq. (20): the columns of W have sample covariance diag(eigenvalues)
    cov_W = space.W.T @ space.W / (n - 1)
    assert torch.allclose(cov_W, torch.diag(space.eigenvalues), atol=1e-12)
    assert torch.allclose(space.W.std(dim=0), space.coordinate_std, atol=1e-12)


@pytest.mark.parametrize("n, N", [(8, 200), (8, 4), (3, 50)])
def test_explained_variance_is_sorted_and_at_most_one(n, N):
    S = _states(n, N, seed=3)
    full = LatentSpace.fit(S, rho=min(n, N))
    ratio = full.explained_variance_ratio
    assert (ratio[1:] <= ratio[:-1] + 1e-15).all()
    assert (ratio >= -1e-15).all()
    assert ratio.sum() <= 1 + 1e-12
    if min(n, N) >= n - 1:  # the whole rank (n - 1) is kept: all the variance
        assert ratio.sum() == pytest.approx(1.0, abs=1e-12)
    two = LatentSpace.fit(S, rho=2).explained_variance_ratio
    assert torch.allclose(two, ratio[:2], atol=1e-12)
    if min(n - 1, N) > 2:  # more than two non-zero variances: two axes keep only part
        assert two.sum() < 1 - 1e-6


def test_reconstruction_error_is_the_discarded_variance():
    S = _states(8, 200, seed=4)
    space = LatentSpace.fit(S, rho=2)
    full = LatentSpace.fit(S, rho=8)
    residual = (space.reconstruction_error(S) ** 2).sum() / (8 - 1)
    assert residual.item() == pytest.approx(full.eigenvalues[2:].sum().item(), rel=1e-10)


def test_sign_convention_is_deterministic_and_survives_flipping_the_data():
    S = _states(8, 50, seed=5)
    a = LatentSpace.fit(S, rho=3)
    b = LatentSpace.fit(S.clone(), rho=3)
    assert torch.equal(a.V, b.V)
    idx = a.V.abs().argmax(dim=0)
    assert (a.V[idx, torch.arange(3)] > 0).all()
    # reflecting the states about their mean keeps the same basis (with the sign rule)
    c = LatentSpace.fit(2 * a.mean - S, rho=3)
    assert torch.allclose(c.V, a.V, atol=1e-12)
    assert torch.allclose(c.W, -a.W, atol=1e-12)


def test_decode_is_affine_in_w_and_keeps_dtype():
    S = _states(8, 20, seed=6, dtype=torch.float32)
    space = LatentSpace.fit(S, rho=2)
    assert space.V.dtype == torch.float32
    w = torch.tensor([[0.0, 0.0], [1.0, -2.0]], dtype=torch.float32)
    s = space.decode(w)
    assert s.shape == (2, 20)
    assert torch.allclose(s[0], space.mean)  # eq. (31) at w = 0
    assert torch.allclose(s[1], space.V @ w[1] + space.mean, atol=1e-6)
    w64 = space.decode(w.double())
    assert w64.dtype == torch.float64


@pytest.mark.parametrize("n, N, rho", [(8, 200, 9), (4, 200, 5), (8, 5, 6)])
def test_rho_too_large_raises(n, N, rho):
    S = _states(n, N)
    with pytest.raises(ValueError, match=f"rho={rho}"):
        LatentSpace.fit(S, rho=rho)


def test_rho_larger_than_number_of_states_names_both():
    with pytest.raises(ValueError, match=r"rho=9 .*n=8"):
        LatentSpace.fit(_states(8, 200), rho=9)


@pytest.mark.parametrize(
    "states, rho, message",
    [
        (torch.zeros(1, 5, dtype=torch.float64), 1, "at least 2"),
        (torch.zeros(8, dtype=torch.float64), 1, "shape"),
        (torch.zeros(8, 5, dtype=torch.int64), 1, "floating"),
        (torch.full((8, 5), float("nan")), 1, "non-finite"),
        (torch.zeros(8, 5), 0, "positive integer"),
        (torch.zeros(8, 5), 1.5, "positive integer"),
    ],
)
def test_bad_input_raises(states, rho, message):
    with pytest.raises(ValueError, match=message):
        LatentSpace.fit(states, rho=rho)


def test_encode_decode_shape_errors():
    space = LatentSpace.fit(_states(8, 20), rho=2)
    with pytest.raises(ValueError, match="rho=2"):
        space.decode(torch.zeros(3, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="N=20"):
        space.encode(torch.zeros(3, 21, dtype=torch.float64))
