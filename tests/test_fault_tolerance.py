"""Tests of the fault-tolerance experiment (Sec. IV-C, Fig. 12) on a tiny trained checkpoint."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.stats
import torch

from neuromotor import pretrained
from neuromotor.analysis.fault_tolerance import execution_weights, fault_tolerance
from neuromotor.analysis.gramian import (
    eigen_direction_sets,
    execution_system_matrix,
    observability_gramian,
    output_energy,
    trajectory_gramian,
)
from neuromotor.training import TrainingConfig, load_trained, train


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt")
    config = TrainingConfig.make(
        episodes=16,
        eval_every=16,
        checkpoint_every=None,
        seed=3,
        floor_iterations=0,
        compile_plant=False,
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
        # Spearman's rho of set index against deviation, from the ranks (no ties here)
        ranks = np.argsort(np.argsort(dev))
        d2 = ((ranks - np.arange(25)) ** 2).sum()
        assert r["spearman"][key]["rho"] == pytest.approx(1 - 6 * d2 / (25 * (25**2 - 1)))
        assert 0 < r["spearman"][key]["p_value"] <= 1
    assert np.array(r["eigenvalues"]).shape == (25, 8)
    assert r["rollouts"] == 2 * 200 * 2


def test_deviations_grow_with_the_noise_norm(small):
    _, r = small
    small_dev = np.array(r["deviation_mm"]["0.5"])
    large_dev = np.array(r["deviation_mm"]["4"])
    assert r["grows_with_norm"]
    assert (large_dev > small_dev).all()
    assert r["mean_deviation_mm"] == {"0.5": small_dev.mean(), "4": large_dev.mean()}


@pytest.mark.parametrize("rtol", [2e-7])
def test_predicted_error_is_eq38_with_its_factors(checkpoint, small, rtol):
    """predicted = slope^2 r^2 mean(eigenvalues) (0.64 r^2 here), against the energy of the
    linearized excitation change, integrated by quadrature along the set's eigenvectors."""
    _, r = small
    lam = np.array(r["eigenvalues"])
    for key, norm in (("0.5", 0.5), ("4", 4.0)):
        expected = 0.8**2 * norm**2 * lam.mean(axis=1)
        np.testing.assert_allclose(r["predicted_excitation_error"][key], expected, rtol=1e-12)
    _, setup, _ = load_trained(checkpoint)
    J, V = execution_weights(setup.reacher.exec_net)
    A = execution_system_matrix(J, tau_s=0.01)
    Q = observability_gramian(A, V)
    directions = eigen_direction_sets(Q).directions  # (25, 8, 200), unit rows
    horizon = 40.0 / float(np.abs(np.linalg.eigvals(A.numpy()).real).min())
    for k in (0, 5):
        energy = output_energy(A, 0.8 * V, 4.0 * directions[k], horizon_s=horizon, dt=2e-4)
        # measured: 3.5e-8 (set 0), 9.2e-8 (set 5) relative. Not beyond set ~8: the eigenvalues
        # there fall to the Lyapunov solver's rounding (1e-17 s against 0.03 s for set 0)
        assert float(energy.mean()) == pytest.approx(
            r["predicted_excitation_error"]["4"][k], rel=rtol
        )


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
        checkpoint, tmp_path, norms=(2.0,), n_targets=2, signs="positive", gramian="trajectory"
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
    np.testing.assert_allclose(
        r["predicted_excitation_error"]["2"], 4.0 * expected.mean(dim=1).numpy(), rtol=1e-12
    )


PLANTED_SLOPES = (0.9, 0.7, 0.5, 0.3, 0.1)  # J = diag of these, one per group of 8 neurons
PLANTED_READ = (0.1, 0.07, 0.049, 0.0343, 0.02401)  # read-out weight of each group


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    """A one-RNN run whose observability order is planted, and its fault-tolerance results.

    Neurons do not interact (``J`` diagonal). Group g (neurons 8g..8g+7, g < 5) has the self
    coupling ``PLANTED_SLOPES[g]`` and its k-th neuron drives muscle k alone with the weight
    ``PLANTED_READ[g]``; neurons 40-199 drive nothing. The Gramian is then 8 copies (one per
    muscle k) of the 5 x 5 ``B_gh = v_g v_h / (a_g + a_h)``, ``a_g = (1 - 0.8 J_g) / tau``: each
    eigenvalue of B is an eigenvector set of 8, sets 0-4 in the order of B's eigenvalues, sets
    5-24 unobservable. The checkpoint is the shipped run's with this configuration and weights.
    """
    N, d, groups = 200, 9, len(PLANTED_SLOPES)
    ckpt = torch.load(pretrained.run_dir() / "checkpoint.pt", weights_only=True)
    config = TrainingConfig.make(network="one-rnn", compile_plant=False, floor_iterations=0)
    slopes = torch.zeros(N)
    read = torch.zeros(d, N)
    for g in range(groups):
        slopes[8 * g : 8 * g + 8] = PLANTED_SLOPES[g]
        read[torch.arange(8), 8 * g + torch.arange(8)] = PLANTED_READ[g]
    ckpt["config"] = config.to_dict()
    ckpt["network"] = {
        "J_p": torch.diag(slopes),
        "B_p": torch.zeros(N, 2),
        "b_p": 1.0 - slopes * math.tanh(1.0),  # every neuron rests at x = 1
        "V_e": read,
    }
    run = tmp_path_factory.mktemp("planted")
    torch.save(ckpt, run / "checkpoint.pt")
    r = fault_tolerance(run, run / "ft", norms=(0.5,), n_targets=1, signs="positive", figures=False)
    return r


def test_a_planted_observability_order_gives_the_trend(planted):
    r = planted
    a = (1.0 - 0.8 * np.array(PLANTED_SLOPES)) / 0.01
    v = np.array(PLANTED_READ)
    B = np.outer(v, v) / (a[:, None] + a[None, :])
    expected = np.zeros((25, 8))
    expected[:5] = np.sort(np.linalg.eigvalsh(B))[::-1, None]
    np.testing.assert_allclose(np.array(r["eigenvalues"]), expected, rtol=1e-5, atol=1e-12)
    dev = np.array(r["deviation_mm"]["0.5"])
    # measured: 0.63, 0.038, 0.033, 0.031, 0.018 mm for sets 0-4, exactly 0 for sets 5-24
    assert (dev[5:] < 1e-6).all()  # noise the read-out never sees moves nothing
    assert (dev[:5] > 0.01).all()
    assert (np.diff(dev[:5]) < 0).all()  # less observable, less deviation
    # so rho is the most negative the 20 tied zeros allow (Pearson's r of the ranks): -0.699
    best = np.corrcoef(np.arange(25), scipy.stats.rankdata(-np.arange(25).clip(max=5)))[0, 1]
    assert r["spearman"]["0.5"]["rho"] == pytest.approx(best, rel=1e-9)
    assert best < -0.69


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
