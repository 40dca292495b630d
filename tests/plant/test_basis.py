"""The Chebyshev basis: exact derivatives and exact fits of functions in its span."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from neuromotor.plant._basis import ChebyshevBasis2D, fit_linear

BASIS = ChebyshevBasis2D(degree=(4, 3), center_rad=(1.0, 1.1), half_width_rad=(1.1, 1.2))


def _grid():
    q1, q2 = np.meshgrid(np.linspace(0, 2.1, 9), np.linspace(0, 2.3, 8), indexing="ij")
    return np.stack([q1.ravel(), q2.ravel()], -1)


def test_torch_matches_numpy_and_autograd():
    q = torch.tensor(_grid(), dtype=torch.float64, requires_grad=True)
    phi, dphi = BASIS.features(q)
    phi_np, dphi_np = BASIS.features_np(_grid())
    np.testing.assert_allclose(phi.detach().numpy(), phi_np, atol=1e-12)
    np.testing.assert_allclose(dphi.detach().numpy(), dphi_np, atol=1e-12)
    for k in range(BASIS.size):
        (g,) = torch.autograd.grad(phi[:, k].sum(), q, retain_graph=True)
        np.testing.assert_allclose(g.numpy(), dphi_np[:, k, :], atol=1e-10)


@pytest.mark.parametrize("use_derivatives", [False, True])
def test_fit_recovers_a_function_in_the_span(use_derivatives):
    rng = np.random.default_rng(0)
    coef = rng.normal(size=BASIS.size)
    phi, dphi = BASIS.features_np(_grid())
    y = phi @ coef
    dy = np.einsum("nkj,k->nj", dphi, coef)
    fitted = fit_linear(phi, y, dphi if use_derivatives else None, dy if use_derivatives else None)
    np.testing.assert_allclose(fitted, coef, atol=1e-9)


def test_total_degree_cap_and_bad_config():
    capped = ChebyshevBasis2D((4, 4), (0.0, 0.0), (1.0, 1.0), max_total_degree=4)
    assert all(i + j <= 4 for i, j in capped.terms) and capped.size == 15
    with pytest.raises(ValueError, match="half_width"):
        ChebyshevBasis2D((2, 2), (0.0, 0.0), (0.0, 1.0))


@pytest.mark.parametrize("cap", [None, 5])
def test_monomial_evaluation_equals_chebyshev_features(cap):
    from neuromotor.plant._basis import evaluate_monomial, monomial_coefficients

    basis = ChebyshevBasis2D((6, 5), (1.0, 1.1), (1.1, 1.2), max_total_degree=cap)
    coef = np.random.default_rng(1).normal(size=(basis.size, 3))
    q = torch.tensor(_grid(), dtype=torch.float64)
    phi, dphi = basis.features(q)
    C = torch.tensor(monomial_coefficients(basis, coef))
    f, df = evaluate_monomial(basis, q, C)
    torch.testing.assert_close(f, phi @ torch.tensor(coef), rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(
        df, torch.einsum("bkj,km->bmj", dphi, torch.tensor(coef)), rtol=1e-9, atol=1e-9
    )
    qg = q.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(evaluate_monomial(basis, qg, C)[0].sum(), qg)
    torch.testing.assert_close(g, df.sum(1), rtol=1e-9, atol=1e-9)
