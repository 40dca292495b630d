"""Tests of the generalization experiment (Sec. IV-B) on a tiny trained checkpoint.

The checkpoint is trained on a few episodes only, so the reaches are far from the targets; the
tests check the plumbing (batching, fields, the latent space, initialization, errors), not the
paper's accuracy, which needs a well-trained run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from neuromotor.generalization.experiment import generalize, learned_states, parse_basis
from neuromotor.rollout import Reacher
from neuromotor.task import TARGET_NAMES
from neuromotor.training import TrainingConfig, train

TARGETS_CSV = "angle_deg,radius_m\n10,0.1\n100,0.05\n200,0.12\n"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt")
    config = TrainingConfig.make(
        episodes=16, eval_every=16, checkpoint_every=None, seed=2, floor_iterations=0
    )
    train(config, out, progress=False, figures=False)
    return out


@pytest.fixture
def targets_file(tmp_path):
    path = tmp_path / "targets.csv"
    path.write_text(TARGETS_CSV)
    return path


def test_results_json_has_the_documented_fields(checkpoint, targets_file, tmp_path):
    iterations, popsize = 2, 4
    out = tmp_path / "gen"
    r = generalize(checkpoint, targets_file, out, iterations=iterations, popsize=popsize)
    assert json.loads((out / "results.json").read_text()) == json.loads(json.dumps(r))
    for name in ("fig8_trajectories.png", "fig9_latent.png", "loss_per_iteration.png"):
        assert (out / name).stat().st_size > 0
    m = 3
    assert len(r["targets"]) == m
    for t in r["targets"]:
        assert len(t["target_m"]) == 2
        assert len(t["w_star"]) == 2 and len(t["mu0"]) == 2
        assert t["evaluations"] == iterations * popsize
        curve = t["best_loss_per_iteration"]
        assert len(curve) == iterations
        assert all(b <= a for a, b in zip(curve, curve[1:], strict=False))
        assert t["final_error_mm"] >= 0
    errors = np.array([t["final_error_mm"] for t in r["targets"]])
    assert r["mean_error_mm"] == pytest.approx(errors.mean())
    assert r["std_error_mm"] == pytest.approx(errors.std())
    assert r["rollouts"] == m * popsize * iterations
    assert r["loss_calls"] == iterations and r["rollouts_per_call"] == m * popsize
    assert r["wall_time_s"] > 0 and r["seed"] == 0
    lat = r["latent"]
    assert lat["basis"] == list(TARGET_NAMES)
    evr = lat["explained_variance_ratio"]
    assert len(evr) == 2 and evr[0] >= evr[1] >= 0
    assert lat["explained_variance"] == pytest.approx(sum(evr)) and lat["explained_variance"] <= 1
    assert len(lat["reconstruction_error"]) == 8
    assert len(lat["learned_error_mm"]) == len(lat["reconstructed_error_mm"]) == 8


@pytest.mark.parametrize("rtol", [1e-4])
def test_final_loss_is_the_best_loss_found(checkpoint, targets_file, tmp_path, rtol):
    """The reported reach (re-run from w*) scores what the search found for it."""
    r = generalize(checkpoint, targets_file, tmp_path, iterations=2, popsize=4, figures=False)
    for t in r["targets"]:
        assert t["final_loss"] == pytest.approx(t["best_loss_per_iteration"][-1], rel=rtol)


def test_all_candidates_of_all_targets_are_one_rollout_per_iteration(
    checkpoint, targets_file, tmp_path, monkeypatch
):
    rows = []
    original = Reacher.loss_from_initial_states

    def counting(self, x_e0, targets):
        rows.append(x_e0.shape[0])
        assert x_e0.dtype == torch.float32
        return original(self, x_e0, targets)

    monkeypatch.setattr(Reacher, "loss_from_initial_states", counting)
    generalize(checkpoint, targets_file, tmp_path, iterations=3, popsize=5, figures=False)
    assert rows == [3 * 5] * 3


@pytest.mark.parametrize(("basis", "rho", "tol"), [("all", 8, 1e-5), ("A,C,E,G", 4, 1e-5)])
def test_full_rank_latent_space_reconstructs_the_learned_states(
    checkpoint, targets_file, tmp_path, basis, rho, tol
):
    r = generalize(
        checkpoint, targets_file, tmp_path, iterations=1, popsize=2, latent_dim=rho,
        basis=basis, figures=False,
    )  # fmt: skip
    lat = r["latent"]
    idx = parse_basis(basis, tuple(TARGET_NAMES))
    assert lat["basis"] == [TARGET_NAMES[i] for i in idx] and len(idx) == rho
    assert lat["explained_variance"] == pytest.approx(1.0, abs=tol)
    assert max(lat["relative_reconstruction_error"]) < tol
    np.testing.assert_allclose(lat["reconstructed_error_mm"], lat["learned_error_mm"], atol=0.05)


def test_a_new_target_at_a_learned_target_starts_at_its_coordinates(checkpoint, tmp_path):
    path = tmp_path / "at_c.csv"
    path.write_text("angle_deg,radius_m\n90,0.14\n0,0.14\n")  # targets C and A
    r = generalize(checkpoint, path, tmp_path, iterations=1, popsize=2, figures=False)
    W = r["latent"]["learned_coordinates"]
    np.testing.assert_allclose(r["targets"][0]["mu0"], W[2], atol=1e-6)
    np.testing.assert_allclose(r["targets"][1]["mu0"], W[0], atol=1e-6)


def test_random_initialization_is_seeded_and_inside_the_learned_box(
    checkpoint, targets_file, tmp_path
):
    state = np.random.get_state()  # noqa: NPY002
    kw = {"iterations": 1, "popsize": 2, "init": "random", "figures": False}
    a = generalize(checkpoint, targets_file, tmp_path / "a", seed=3, **kw)
    b = generalize(checkpoint, targets_file, tmp_path / "b", seed=3, **kw)
    c = generalize(checkpoint, targets_file, tmp_path / "c", seed=4, **kw)
    after = np.random.get_state()  # noqa: NPY002
    assert all(np.array_equal(x, y) for x, y in zip(state[1:3], after[1:3], strict=True))
    mu = lambda r: np.array([t["mu0"] for t in r["targets"]])  # noqa: E731
    w = lambda r: np.array([t["w_star"] for t in r["targets"]])  # noqa: E731
    assert np.array_equal(mu(a), mu(b)) and np.array_equal(w(a), w(b))
    assert not np.array_equal(mu(a), mu(c))
    W = np.array(a["latent"]["learned_coordinates"])
    assert (mu(a) >= W.min(0)).all() and (mu(a) <= W.max(0)).all()


def test_learned_states_are_the_noise_free_preparation(checkpoint):
    from neuromotor.training import load_trained

    _, setup, _ = load_trained(checkpoint)
    targets, states = learned_states(setup, (0, 2))
    assert torch.equal(targets, setup.targets[[0, 2]])
    with torch.no_grad():
        x_p = setup.net(setup.task.input(setup.targets))
    torch.testing.assert_close(states, x_p[-1, [0, 2]])


@pytest.mark.parametrize(
    ("csv", "kwargs", "match"),
    [
        ("angle_deg,radius_m\n0,0.6\n", {}, "outside the reachable workspace"),
        ("", {}, "is empty"),
        ("angle_deg,radius_m\n", {}, "no targets"),
        (TARGETS_CSV, {"latent_dim": 5, "basis": "A,C,E,G"}, "larger than the number of learned"),
        (TARGETS_CSV, {"latent_dim": 9}, "larger than the number of learned"),
        (TARGETS_CSV, {"basis": "A,Z"}, "unknown targets"),
        (TARGETS_CSV, {"basis": "A"}, "at least 2"),
        (TARGETS_CSV, {"init": "average"}, "init must be one of"),
        (TARGETS_CSV, {"iterations": 0}, "iterations must be"),
        (TARGETS_CSV, {"popsize": 1}, "popsize must be"),
        (TARGETS_CSV, {"sigma0": -1.0}, "sigma0 must be"),
        (TARGETS_CSV, {"search_margin": -0.1}, "search_margin must be"),
        (TARGETS_CSV, {"search_margin": float("nan")}, "search_margin must be"),
    ],
)
def test_bad_inputs_raise_clear_errors(checkpoint, tmp_path, csv, kwargs, match):
    path = tmp_path / "bad.csv"
    path.write_text(csv)
    with pytest.raises(ValueError, match=match):
        generalize(checkpoint, path, tmp_path / "out", figures=False, **kwargs)
    assert not (tmp_path / "out" / "results.json").exists()


def test_mean_initialization_starts_every_target_at_the_learned_mean(checkpoint, tmp_path):
    targets = tmp_path / "t.csv"
    targets.write_text("angle_deg,radius_m\n10,0.1\n200,0.12\n")
    out = generalize(
        checkpoint, targets, tmp_path / "out", iterations=1, init="mean", figures=False
    )
    for t in out["targets"]:
        assert t["mu0"] == pytest.approx([0.0, 0.0], abs=1e-9)  # PCA coordinates are centred


def test_the_search_stays_in_the_widened_box_of_the_learned_coordinates(checkpoint, tmp_path):
    targets = tmp_path / "t.csv"
    targets.write_text(TARGETS_CSV)
    out = generalize(
        checkpoint, targets, tmp_path / "out", iterations=3, init="mean", sigma0=3.0,
        search_margin=0.1, figures=False,
    )  # fmt: skip
    W = np.array(out["latent"]["learned_coordinates"])
    lo, hi = W.min(axis=0), W.max(axis=0)
    lower, upper = (np.array(c) for c in out["search_box"])
    np.testing.assert_allclose(lower, lo - 0.1 * (hi - lo), rtol=1e-12)
    np.testing.assert_allclose(upper, hi + 0.1 * (hi - lo), rtol=1e-12)
    for t in out["targets"]:
        assert (np.array(t["w_star"]) >= lower).all() and (np.array(t["w_star"]) <= upper).all()
    free = generalize(
        checkpoint, targets, tmp_path / "free", iterations=1, search_margin=None, figures=False
    )
    assert free["search_box"] is None and free["search_margin"] is None


@pytest.mark.parametrize("value", ["-0.5", "abc"])
def test_cli_rejects_a_bad_search_margin(checkpoint, targets_file, tmp_path, capsys, value):
    from neuromotor.cli import main

    rc = main(
        ["generalize", "--checkpoint", str(checkpoint), "--targets-file", str(targets_file),
         "--search-margin", value, "--out", str(tmp_path / "out")]
    )  # fmt: skip
    assert rc == 2
    assert "--search-margin" in capsys.readouterr().err


def test_cli_search_margin_none_searches_the_whole_plane(checkpoint, targets_file, tmp_path):
    from neuromotor.cli import main

    out = tmp_path / "out"
    main(
        ["generalize", "--checkpoint", str(checkpoint), "--targets-file", str(targets_file),
         "--iterations", "1", "--search-margin", "none", "--out", str(out)]
    )  # fmt: skip
    assert json.loads((out / "results.json").read_text())["search_box"] is None
