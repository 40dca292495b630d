"""Latent initialization (eqs. 22-23) and lock-step CMA-ES search (eqs. 21-30, Algorithm 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial import Delaunay

from neuromotor.generalization import (
    AllLearned,
    CMAESSearch,
    NearestFarthest,
    initial_latent,
    inverse_distance_weights,
    mean_initialization,
    random_initialization,
)

RADIUS_M = 0.14


def _circle_targets(n: int = 8) -> torch.Tensor:
    angle = torch.arange(n, dtype=torch.float64) * 2 * math.pi / n
    return RADIUS_M * torch.stack([angle.cos(), angle.sin()], dim=1)


def _inside_disc(m: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    r = RADIUS_M * torch.rand(m, generator=g, dtype=torch.float64).sqrt()
    theta = 2 * math.pi * torch.rand(m, generator=g, dtype=torch.float64)
    return torch.stack([r * theta.cos(), r * theta.sin()], dim=1)


def _learned_W(n: int = 8, rho: int = 2, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, rho, generator=g, dtype=torch.float64)


# --------------------------------------------------------------------------- initialization


@pytest.mark.parametrize(
    "selection", [NearestFarthest(), AllLearned(), NearestFarthest(3, 0), NearestFarthest(1, 4)]
)
def test_weights_are_non_negative_and_sum_to_one(selection):
    a = inverse_distance_weights(_inside_disc(200, seed=1), _circle_targets(), selection)
    assert a.shape == (200, 8)
    assert (a >= 0).all()
    assert torch.allclose(a.sum(dim=1), torch.ones(200, dtype=torch.float64), atol=1e-14)


def test_paper_selection_on_a_worked_example():
    # targets A..H at 0, 45, ..., 315 deg on a unit circle; new target at (0.5, 0.1)
    learned = _circle_targets() / RADIUS_M
    new = torch.tensor([[0.5, 0.1]], dtype=torch.float64)
    a = inverse_distance_weights(new, learned)
    # nearest: A (0 deg) and B (45 deg); farthest: E (180 deg) and F (225 deg)
    assert torch.nonzero(a[0]).flatten().tolist() == [0, 1, 4, 5]
    d = (learned[[0, 1, 4, 5]] - new).norm(dim=1)
    expected = (1 / d) / (1 / d).sum()  # eq. (23)
    assert torch.allclose(a[0, [0, 1, 4, 5]], expected, atol=1e-15)


def test_all_learned_is_plain_inverse_distance_weighting():
    learned = _circle_targets()
    new = _inside_disc(5, seed=2)
    a = inverse_distance_weights(new, learned, AllLearned())
    d = torch.cdist(new, learned)
    assert torch.allclose(a, (1 / d) / (1 / d).sum(dim=1, keepdim=True), atol=1e-15)


@pytest.mark.parametrize("selection", [NearestFarthest(), AllLearned(), NearestFarthest(1, 0)])
def test_target_at_a_learned_position_gets_its_coordinates(selection):
    learned = _circle_targets()
    W = _learned_W()
    mu0 = initial_latent(learned, learned, W, selection)  # every new target on a learned one
    assert torch.isfinite(mu0).all()
    assert torch.equal(mu0, W)


def test_initial_latent_is_the_weighted_sum_of_learned_coordinates():
    learned, W = _circle_targets(), _learned_W(rho=3)
    new = _inside_disc(10, seed=3)
    mu0 = initial_latent(new, learned, W)
    assert torch.allclose(mu0, inverse_distance_weights(new, learned) @ W, atol=1e-15)  # eq. (22)


def test_overlapping_selection_is_the_union():
    learned = _circle_targets(4)
    a = inverse_distance_weights(_inside_disc(20, seed=4), learned, NearestFarthest(2, 2))
    assert (a > 0).all()  # 2 nearest + 2 farthest of 4 = all 4


@pytest.mark.parametrize(
    "selection, low, high",
    [(NearestFarthest(2, 2), 0.85, 1.0), (NearestFarthest(4, 0), 0.0, 0.8)],
)
def test_paper_selection_usually_encloses_the_new_target(selection, low, high):
    # The paper's reason for 2 nearest + 2 farthest: the selected targets form a convex polygon
    # containing almost every new target in the circle (measured 0.90; 4 nearest: 0.74).
    learned = _circle_targets()
    new = _inside_disc(500, seed=5)
    a = inverse_distance_weights(new, learned, selection)
    inside = [
        Delaunay(learned[a[i] > 0].numpy()).find_simplex(new[i].numpy()) >= 0 for i in range(500)
    ]
    assert low <= np.mean(inside) <= high


def test_mean_initialization():
    W = _learned_W(rho=3)
    mu0 = mean_initialization(4, W)
    assert mu0.shape == (4, 3)
    assert torch.allclose(mu0, W.mean(dim=0).expand(4, 3))


def test_random_initialization_is_uniform_in_the_bounding_box_and_seeded():
    W = _learned_W(rho=2)
    lo, hi = W.min(dim=0).values, W.max(dim=0).values
    mu0 = random_initialization(4000, W, torch.Generator().manual_seed(7))
    assert ((mu0 >= lo) & (mu0 <= hi)).all()
    u = (mu0 - lo) / (hi - lo)  # U(0, 1): mean 1/2, variance 1/12, standard error ~0.005
    assert torch.allclose(u.mean(dim=0), torch.full((2,), 0.5, dtype=torch.float64), atol=0.02)
    assert torch.allclose(u.var(dim=0), torch.full((2,), 1 / 12, dtype=torch.float64), atol=0.005)
    again = random_initialization(4000, W, torch.Generator().manual_seed(7))
    other = random_initialization(4000, W, torch.Generator().manual_seed(8))
    assert torch.equal(mu0, again)
    assert not torch.equal(mu0, other)


@pytest.mark.parametrize(
    "new, learned, message",
    [
        (torch.zeros(0, 2, dtype=torch.float64), _circle_targets(), "new_targets is empty"),
        (torch.zeros(3, 3, dtype=torch.float64), _circle_targets(), "2 columns"),
        (torch.zeros(3, dtype=torch.float64), _circle_targets(), "shape"),
        (torch.full((1, 2), float("nan")), _circle_targets(), "non-finite"),
        (torch.zeros(3, 2, dtype=torch.float64), torch.zeros(0, 2), "learned_targets is empty"),
    ],
)
def test_initialization_bad_input_raises(new, learned, message):
    with pytest.raises(ValueError, match=message):
        inverse_distance_weights(new, learned)


def test_initialization_bad_options_raise():
    with pytest.raises(ValueError, match="selection"):
        inverse_distance_weights(_inside_disc(2, 0), _circle_targets(), "nearest2_farthest2")
    with pytest.raises(ValueError, match="n_nearest"):
        NearestFarthest(-1, 2)
    with pytest.raises(ValueError, match="at least one"):
        NearestFarthest(0, 0)
    with pytest.raises(ValueError, match="same learned states"):
        initial_latent(_inside_disc(2, 0), _circle_targets(), _learned_W(n=7))
    with pytest.raises(ValueError, match="positive integer"):
        mean_initialization(0, _learned_W())
    with pytest.raises(ValueError, match="torch.Generator"):
        random_initialization(3, _learned_W(), generator=0)


# --------------------------------------------------------------------------- CMA-ES


def _shifted_quadratic(centres: torch.Tensor):
    def loss(W, target_index):
        return ((W - centres[target_index]) ** 2).sum(dim=1)

    return loss


def _rosenbrock(W, target_index):
    x, y = W[:, 0], W[:, 1]
    return (1 - x) ** 2 + 100 * (y - x**2) ** 2


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("iterations, tol", [(40, 1e-4)])
def test_finds_the_minima_of_shifted_quadratics_for_several_targets(seed, iterations, tol):
    g = torch.Generator().manual_seed(100 + seed)
    centres = torch.randn(6, 2, generator=g, dtype=torch.float64)
    search = CMAESSearch(popsize=10, iterations=iterations, sigma0=1.0, seed=seed)
    result = search.run(_shifted_quadratic(centres), torch.zeros(6, 2, dtype=torch.float64))
    assert (result.w_best - centres).norm(dim=1).max() < tol
    assert torch.equal(result.evaluations, torch.full((6,), iterations * 10))


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("iterations, tol", [(100, 1e-3)])
def test_finds_the_rosenbrock_minimum(seed, iterations, tol):
    search = CMAESSearch(popsize=10, iterations=iterations, sigma0=0.5, seed=seed)
    mu0 = torch.tensor([[-1.0, 1.0], [0.0, 0.0], [2.0, 2.0]], dtype=torch.float64)
    result = search.run(_rosenbrock, mu0)
    assert (result.w_best - 1).norm(dim=1).max() < tol


def test_loss_is_called_once_per_iteration_with_the_whole_batch():
    calls = []

    def loss(W, target_index):
        calls.append((W.shape, W.dtype, target_index.clone()))
        return (W**2).sum(dim=1)

    result = CMAESSearch(popsize=7, iterations=5, seed=0).run(
        loss, torch.ones(3, 2, dtype=torch.float64)
    )
    assert len(calls) == 5
    for shape, dtype, idx in calls:
        assert shape == (21, 2) and dtype == torch.float64
        assert idx.tolist() == [0] * 7 + [1] * 7 + [2] * 7
    assert result.losses.shape == (5, 3, 7)
    assert result.candidates.shape == (5, 3, 7, 2)
    # the reported best is the lowest loss evaluated, at the candidate reported
    assert torch.allclose(result.loss_best, result.losses.amin(dim=(0, 2)))
    assert torch.allclose(result.loss_best, (result.w_best**2).sum(dim=1))
    assert torch.equal(result.best_loss_so_far[-1], result.loss_best)


def test_targets_are_independent_in_lock_step():
    centres = torch.tensor([[1.0, 0.0], [0.0, 2.0], [-1.0, -1.0]], dtype=torch.float64)
    moved = centres.clone()
    moved[1] = torch.tensor([5.0, 5.0])
    search = CMAESSearch(iterations=8, seed=4)
    mu0 = torch.zeros(3, 2, dtype=torch.float64)
    a = search.run(_shifted_quadratic(centres), mu0)
    b = search.run(_shifted_quadratic(moved), mu0)
    for j in (0, 2):
        assert torch.equal(a.candidates[:, j], b.candidates[:, j])
    assert not torch.equal(a.candidates[:, 1], b.candidates[:, 1])


def test_same_seed_same_result_and_numpy_global_state_untouched():
    loss = _shifted_quadratic(torch.tensor([[0.3, -0.2], [1.0, 1.0]], dtype=torch.float64))
    mu0 = torch.zeros(2, 2, dtype=torch.float64)
    search = CMAESSearch(iterations=6, seed=11)
    np.random.seed(123)  # noqa: NPY002 (the global generator is what this test guards)
    before = np.random.get_state()  # noqa: NPY002
    a = search.run(loss, mu0)
    after = np.random.get_state()  # noqa: NPY002
    assert before[0] == after[0] and np.array_equal(before[1], after[1])
    assert before[2:] == after[2:]
    np.random.seed(456)  # noqa: NPY002 (another global state must not change the result)
    b = search.run(loss, mu0)
    c = CMAESSearch(iterations=6, seed=12).run(loss, mu0)
    assert torch.equal(a.candidates, b.candidates) and torch.equal(a.w_best, b.w_best)
    assert not torch.equal(a.candidates, c.candidates)


@pytest.mark.parametrize(
    "sigma0, scale, rel_tol", [(0.3, (2.0, 0.1), 0.05), (1.0, (1.0, 1.0), 0.05)]
)
def test_first_candidates_spread_is_sigma0_times_scale(sigma0, scale, rel_tol):
    m = 60
    scale_t = torch.tensor(scale, dtype=torch.float64)
    mu0 = torch.zeros(m, 2, dtype=torch.float64)
    result = CMAESSearch(popsize=50, iterations=1, sigma0=sigma0, seed=0).run(
        lambda W, idx: (W**2).sum(dim=1), mu0, scale=scale_t
    )
    std = result.candidates[0].reshape(-1, 2).std(dim=0)  # 3000 samples: ~1.3% standard error
    assert torch.allclose(std, sigma0 * scale_t, rtol=rel_tol)


def test_one_dimensional_latent_space():
    result = CMAESSearch(iterations=20, seed=0).run(
        lambda W, idx: (W[:, 0] - 0.7) ** 2, torch.zeros(2, 1, dtype=torch.float64)
    )
    assert (result.w_best - 0.7).abs().max() < 1e-3


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"popsize": 1}, "popsize"),
        ({"popsize": 2.5}, "popsize"),
        ({"iterations": 0}, "iterations"),
        ({"sigma0": 0.0}, "sigma0"),
        ({"sigma0": float("inf")}, "sigma0"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_configuration_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CMAESSearch(**kwargs)


@pytest.mark.parametrize(
    "mu0, scale, message",
    [
        (torch.zeros(0, 2, dtype=torch.float64), None, "mu0 is empty"),
        (torch.zeros(2, dtype=torch.float64), None, "shape"),
        (torch.full((2, 2), float("nan")), None, "non-finite"),
        (torch.zeros(2, 2, dtype=torch.float64), 0.0, "scale"),
        (torch.zeros(2, 2, dtype=torch.float64), torch.ones(3), "scale"),
    ],
)
def test_bad_run_input_raises(mu0, scale, message):
    with pytest.raises(ValueError, match=message):
        CMAESSearch(iterations=2).run(lambda W, idx: (W**2).sum(dim=1), mu0, scale=scale)


@pytest.mark.parametrize(
    "loss, message",
    [
        (lambda W, idx: torch.full((W.shape[0],), float("nan")), "non-finite"),
        (lambda W, idx: torch.where(idx == 1, float("inf"), 0.0), "non-finite"),
        (lambda W, idx: (W**2).sum(dim=1)[:-1], "shape"),
        (lambda W, idx: W**2, "shape"),
    ],
)
def test_bad_losses_raise(loss, message):
    with pytest.raises(ValueError, match=message):
        CMAESSearch(iterations=2).run(loss, torch.zeros(2, 2, dtype=torch.float64))


def test_bounds_keep_every_candidate_in_the_box_and_find_a_minimum_on_its_edge():
    # the unconstrained minimum (3, 0) lies outside the box; the box's best point is (1, 0)
    lower = torch.tensor([-1.0, -1.0], dtype=torch.float64)
    upper = torch.tensor([1.0, 1.0], dtype=torch.float64)
    centres = torch.tensor([[3.0, 0.0], [0.2, -0.3]], dtype=torch.float64)
    search = CMAESSearch(popsize=10, iterations=60, sigma0=0.5, seed=0)
    result = search.run(
        _shifted_quadratic(centres), torch.zeros(2, 2, dtype=torch.float64), bounds=(lower, upper)
    )
    assert (result.candidates >= lower).all() and (result.candidates <= upper).all()
    torch.testing.assert_close(
        result.w_best[0], torch.tensor([1.0, 0.0], dtype=torch.float64), atol=1e-3, rtol=0
    )
    torch.testing.assert_close(result.w_best[1], centres[1], atol=1e-4, rtol=0)  # inside: found
    free = search.run(_shifted_quadratic(centres), torch.zeros(2, 2, dtype=torch.float64))
    assert (free.candidates[..., 0] > 1.0).any()  # without the box the search leaves it


@pytest.mark.parametrize(
    "bounds, message",
    [
        ((torch.zeros(2),), "pair"),
        ((torch.zeros(3), torch.ones(3)), "length rho=2"),
        ((torch.zeros(2), torch.tensor([1.0, float("inf")])), "finite"),
        ((torch.ones(2), torch.zeros(2)), "lower < upper"),
        ((torch.ones(2), 2 * torch.ones(2)), "mu0 of target 0.*outside the bounds"),
    ],
)
def test_bad_bounds_raise(bounds, message):
    with pytest.raises(ValueError, match=message):
        CMAESSearch(iterations=2).run(
            lambda W, idx: (W**2).sum(dim=1), torch.zeros(2, 2, dtype=torch.float64), bounds=bounds
        )


def test_the_gradient_search_imports_neither_pycma_nor_scipy():
    """pycma imports scipy.stats (2 s): only a CMA-ES search may pay for it."""
    import subprocess
    import sys

    code = (
        "import sys, neuromotor.cli, neuromotor.generalization.experiment, "
        "neuromotor.analysis.reach\n"
        "print(sorted(m for m in ('cma', 'scipy.stats', 'scipy.linalg') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
