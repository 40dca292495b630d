"""Tests of the fault-tolerance experiment (Sec. IV-C, Fig. 12) on a tiny trained checkpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from neuromotor.analysis.fault_tolerance import execution_weights, fault_tolerance
from neuromotor.analysis.gramian import (
    eigen_direction_sets,
    execution_system_matrix,
    observability_gramian,
    trajectory_gramian,
)
from neuromotor.training import TrainingConfig, load_trained, train


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt")
    config = TrainingConfig.make(
        episodes=16, eval_every=16, checkpoint_every=None, seed=3, floor_iterations=0
    )
    train(config, out, progress=False, figures=False)
    return out


@pytest.fixture(scope="module")
def small(checkpoint, tmp_path_factory):
    out = tmp_path_factory.mktemp("ft")
    r = fault_tolerance(
        checkpoint, out, norms=(0.5, 4.0), n_targets=2, signs="positive", chunk_rows=150
    )
    return out, r


def test_results_have_25_sets_per_norm_and_the_figure(small):
    out, r = small
    assert json.loads((out / "results.json").read_text()) == json.loads(json.dumps(r))
    assert (out / "fig12_fault_tolerance.png").stat().st_size > 0
    assert r["norms"] == [0.5, 4.0] and r["targets"] == ["A", "E"]
    assert set(r["deviation_mm"]) == set(r["spearman"]) == {"0.5", "4"}
    for key, dev in r["deviation_mm"].items():
        assert len(dev) == 25 and all(d >= 0 for d in dev)
        assert all(a <= b for a, b in zip(dev, r["deviation_max_mm"][key], strict=True))
        assert -1 <= r["spearman"][key]["rho"] <= 1
    assert np.array(r["eigenvalues"]).shape == (25, 8)
    assert r["rollouts"] == 2 * 200 * 2


def test_deviations_grow_with_the_noise_norm(small):
    _, r = small
    small_dev = np.array(r["deviation_mm"]["0.5"])
    large_dev = np.array(r["deviation_mm"]["4"])
    assert r["grows_with_norm"]
    assert (large_dev > small_dev).all()


def test_eigenvalues_are_the_gramian_of_the_linearized_execution_network(checkpoint, small):
    _, r = small
    _, setup, _ = load_trained(checkpoint)
    J, V = execution_weights(setup.reacher.exec_net)
    Q = observability_gramian(execution_system_matrix(J, tau_s=0.01), V)
    expected = eigen_direction_sets(Q).eigenvalues
    torch.testing.assert_close(torch.tensor(r["eigenvalues"], dtype=torch.float64), expected)
    flat = expected.flatten()
    assert (flat[1:] <= flat[:-1]).all()


def test_trajectory_gramian_option_uses_the_learned_reaches(checkpoint, tmp_path):
    r = fault_tolerance(
        checkpoint, tmp_path, norms=(1.0,), n_targets=2, signs="positive", gramian="trajectory"
    )
    assert r["gramian"] == "trajectory"
    assert (tmp_path / "fig12_fault_tolerance.png").exists()
    _, setup, _ = load_trained(checkpoint)
    with torch.no_grad():
        x0 = setup.net.final_state(setup.task.input(setup.targets[[0, 4]]))
    Q = trajectory_gramian(setup.reacher.exec_net, x0, 270, 1e-3)
    expected = eigen_direction_sets(Q).eigenvalues
    torch.testing.assert_close(torch.tensor(r["eigenvalues"], dtype=torch.float64), expected)
    # eq. (38) without the slope factor: the predicted energy is r^2 times the mean eigenvalue
    np.testing.assert_allclose(r["predicted_excitation_error"]["1"], expected.mean(dim=1).numpy())


@pytest.mark.parametrize(("r1", "ratio_tol"), [(0.002, 0.05)])
def test_small_deviations_are_linear_in_the_norm(checkpoint, tmp_path, r1, ratio_tol):
    """To first order the final hand deviation is proportional to the noise norm."""
    r = fault_tolerance(
        checkpoint, tmp_path, norms=(r1, 2 * r1), n_targets=1, signs="both", figures=False
    )
    assert r["rollouts"] == 2 * (2 * 200)
    ratio = np.array(r["deviation_mm"][f"{2 * r1:g}"]) / np.array(r["deviation_mm"][f"{r1:g}"])
    np.testing.assert_allclose(ratio, 2.0, rtol=ratio_tol)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_targets": 3}, "must divide the 8 circle targets"),
        ({"n_targets": 0}, "n_targets must be a positive integer"),
        ({"norms": ()}, "non-empty sequence of positive"),
        ({"norms": (1.0, -2.0)}, "non-empty sequence of positive"),
        ({"norms": (1.0, 1.0)}, "distinct"),
        ({"signs": "negative"}, "signs must be one of"),
        ({"gramian": "exact"}, "gramian must be one of"),
        ({"n_sets": 7}, "positive divisor of N=200"),
        ({"chunk_rows": 0}, "chunk_rows must be"),
        ({"horizon_s": -0.27}, "horizon_s must be"),
    ],
)
def test_bad_inputs_raise_clear_errors(checkpoint, tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        fault_tolerance(checkpoint, tmp_path / "out", figures=False, **kwargs)
    assert not (tmp_path / "out" / "results.json").exists()
