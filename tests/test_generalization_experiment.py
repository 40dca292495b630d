"""Tests of the generalization experiment (Sec. IV-B) and of ``neuromotor generalize``.

Most tests use a tiny trained checkpoint (a few episodes, so the reaches are far from the
targets): they check the plumbing (batching, fields, the library, the latent space, first
guesses, errors), not the accuracy. The slow test at the end checks the accuracy on the trained
run that ships with the package.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from neuromotor.cli import main
from neuromotor.generalization.experiment import (
    SearchSettings,
    generalize,
    learned_states,
    parse_basis,
)
from neuromotor.rollout import Reacher
from neuromotor.task import TARGET_NAMES
from neuromotor.training import TrainingConfig, train

TARGETS_CSV = "angle_deg,radius_m\n10,0.1\n100,0.05\n200,0.12\n"
SMALL = {"sweep": 16, "iterations": 2}


def _train(out, seed):
    config = TrainingConfig.make(
        episodes=16, eval_every=16, checkpoint_every=None, seed=seed, floor_iterations=0
    )
    train(config, out, progress=False, figures=False)
    return out


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return _train(tmp_path_factory.mktemp("ckpt"), 2)


@pytest.fixture
def targets_file(tmp_path):
    path = tmp_path / "targets.csv"
    path.write_text(TARGETS_CSV)
    return path


def test_results_json_has_the_documented_fields(checkpoint, targets_file, tmp_path):
    out = tmp_path / "gen"
    r = generalize(checkpoint, targets_file, out, **SMALL)
    assert json.loads((out / "results.json").read_text()) == json.loads(json.dumps(r))
    for name in ("fig8_trajectories.png", "fig9_latent.png", "loss_per_iteration.png",
                 "library_map.png"):  # fmt: skip
        assert (out / name).stat().st_size > 0
    m, rho = 3, SearchSettings().latent_dim
    assert (r["method"], r["init"], r["latent_dim"]) == ("gradient", "library", rho)
    assert len(r["targets"]) == m
    for t in r["targets"]:
        assert len(t["target_m"]) == 2 and len(t["w_star"]) == rho and len(t["mu0"]) == rho
        assert t["evaluations"] == 2 and t["rollouts"] == 2 * (1 + rho)
        curve = t["best_loss_per_iteration"]
        assert len(curve) == 2 and curve[1] == pytest.approx(t["final_loss"], rel=1e-4)
        assert t["final_error_mm"] >= 0 and t["final_speed_mps"] >= 0
        assert len(t["best_error_mm_per_iteration"]) == 2
        assert t["best_error_mm_per_iteration"][-1] == pytest.approx(t["final_error_mm"], rel=1e-4)
    errors = np.array([t["final_error_mm"] for t in r["targets"]])
    assert r["mean_error_mm"] == pytest.approx(errors.mean())
    assert r["std_error_mm"] == pytest.approx(errors.std())
    assert r["median_error_mm"] == pytest.approx(np.median(errors))
    assert r["max_error_mm"] == pytest.approx(errors.max())
    assert r["library_size"] == 8 + 16 and r["sweep_rollouts"] == 24
    assert r["library_size_after"] == 8 + 16 + m
    assert r["library_sources"] == {"learned": 8, "sweep": 16, "solved": m}
    assert r["rollouts"] == m * 2 * (1 + rho)
    assert r["rollouts_per_target"] == pytest.approx(2 * (1 + rho) + 24 / m)
    assert r["loss_calls"] == 2 and r["rollouts_per_call"] == m * (1 + rho)
    assert r["wall_time_s"] >= r["sweep_time_s"] > 0 and r["seed"] == 0
    lat = r["latent"]
    assert lat["basis"] == list(TARGET_NAMES)
    evr = lat["explained_variance_ratio"]
    assert len(evr) == rho and all(a >= b >= 0 for a, b in zip(evr, evr[1:], strict=False))
    assert lat["explained_variance"] == pytest.approx(sum(evr)) and lat["explained_variance"] <= 1
    assert len(lat["reconstruction_error"]) == 8
    assert len(lat["learned_error_mm"]) == len(lat["reconstructed_error_mm"]) == 8


@pytest.mark.parametrize("method", ["cmaes", "gradient", "zero-shot"])
def test_final_loss_is_the_best_loss_found(checkpoint, targets_file, tmp_path, method):
    """The reported reach (re-run from w*) scores what the search found for it."""
    r = generalize(checkpoint, targets_file, tmp_path, method=method, popsize=4, figures=False,
                   **SMALL)  # fmt: skip
    for t in r["targets"]:
        assert t["final_loss"] == pytest.approx(t["best_loss_per_iteration"][-1], rel=1e-4)


@pytest.mark.parametrize(("method", "rows"), [("cmaes", 3 * 5), ("gradient", 3 * 3)])
def test_every_iteration_is_one_batched_rollout(
    checkpoint, targets_file, tmp_path, monkeypatch, method, rows
):
    calls = []
    original = Reacher.outcome

    def counting(self, x_e0, targets):
        calls.append(x_e0.shape[0])
        assert x_e0.dtype == torch.float32
        return original(self, x_e0, targets)

    monkeypatch.setattr(Reacher, "outcome", counting)
    generalize(checkpoint, targets_file, tmp_path, method=method, init="idw", latent_dim=2,
               iterations=3, popsize=5, figures=False)  # fmt: skip
    assert calls[-4:] == [rows] * 3 + [3]  # 3 iterations, then the reported reaches


@pytest.mark.parametrize(("basis", "rho", "tol"), [("all", 8, 1e-5), ("A,C,E,G", 4, 1e-5)])
def test_full_rank_latent_space_reconstructs_the_learned_states(
    checkpoint, targets_file, tmp_path, basis, rho, tol
):
    r = generalize(
        checkpoint, targets_file, tmp_path, SearchSettings.paper(), iterations=1, popsize=2,
        latent_dim=rho, basis=basis, figures=False,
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
    r = generalize(checkpoint, path, tmp_path, SearchSettings.paper(), iterations=1, popsize=2,
                   figures=False)  # fmt: skip
    W = r["latent"]["learned_coordinates"]
    np.testing.assert_allclose(r["targets"][0]["mu0"], W[2], atol=1e-6)
    np.testing.assert_allclose(r["targets"][1]["mu0"], W[0], atol=1e-6)


def test_random_initialization_is_seeded_and_inside_the_learned_box(
    checkpoint, targets_file, tmp_path
):
    state = np.random.get_state()  # noqa: NPY002
    s = SearchSettings.paper(iterations=1, popsize=2, init="random")
    a = generalize(checkpoint, targets_file, tmp_path / "a", s, seed=3, figures=False)
    b = generalize(checkpoint, targets_file, tmp_path / "b", s, seed=3, figures=False)
    c = generalize(checkpoint, targets_file, tmp_path / "c", s, seed=4, figures=False)
    after = np.random.get_state()  # noqa: NPY002
    assert all(np.array_equal(x, y) for x, y in zip(state[1:3], after[1:3], strict=True))
    mu = lambda r: np.array([t["mu0"] for t in r["targets"]])  # noqa: E731
    w = lambda r: np.array([t["w_star"] for t in r["targets"]])  # noqa: E731
    assert np.array_equal(mu(a), mu(b)) and np.array_equal(w(a), w(b))
    assert not np.array_equal(mu(a), mu(c))
    W = np.array(a["latent"]["learned_coordinates"])
    assert (mu(a) >= W.min(0)).all() and (mu(a) <= W.max(0)).all()


def test_same_settings_give_the_same_results(checkpoint, targets_file, tmp_path):
    a = generalize(checkpoint, targets_file, tmp_path / "a", figures=False, **SMALL)
    b = generalize(checkpoint, targets_file, tmp_path / "b", figures=False, **SMALL)
    assert [t["w_star"] for t in a["targets"]] == [t["w_star"] for t in b["targets"]]


def test_learned_states_are_the_noise_free_preparation(checkpoint):
    from neuromotor.training import load_trained

    _, setup, _ = load_trained(checkpoint)
    targets, states = learned_states(setup, (0, 2))
    assert torch.equal(targets, setup.targets[[0, 2]])
    with torch.no_grad():
        x_p = setup.net(setup.task.input(setup.targets))
    torch.testing.assert_close(states, x_p[-1, [0, 2]])


def test_the_library_grows_and_is_reused(checkpoint, targets_file, tmp_path):
    lib = tmp_path / "lib.pt"
    a = generalize(checkpoint, targets_file, tmp_path / "a", library=lib, figures=False, **SMALL)
    assert lib.exists() and a["sweep_rollouts"] == 24 and a["library_size_after"] == 27
    b = generalize(checkpoint, targets_file, tmp_path / "b", library=lib, figures=False, **SMALL)
    assert b["sweep_rollouts"] == 0 and b["library_size"] == 27 and b["library_size_after"] == 30
    assert b["library_sources"] == {"learned": 8, "sweep": 16, "solved": 6}
    # the solved entries now lie on the targets: the first guesses start far closer
    start_a = [t["best_error_mm_per_iteration"][0] for t in a["targets"]]
    start_b = [t["best_error_mm_per_iteration"][0] for t in b["targets"]]
    assert np.mean(start_b) < np.mean(start_a)


def test_the_sweep_is_kept_with_the_run_and_reused(checkpoint, targets_file, tmp_path):
    """The second search reads the sweep instead of rolling it out: the same numbers, the same
    rollout count; another sweep gets another file; a damaged file is rebuilt."""
    kw = {"figures": False, "sweep": 13, "iterations": 2, "seed": 5}
    fresh = generalize(checkpoint, targets_file, tmp_path / "f", reuse_sweep=False, **kw)
    assert fresh["sweep_file"] is None and fresh["sweep_reused"] is False
    a = generalize(checkpoint, targets_file, tmp_path / "a", **kw)
    b = generalize(checkpoint, targets_file, tmp_path / "b", **kw)
    path = checkpoint / "sweeps"
    assert a["sweep_file"] == b["sweep_file"] and a["sweep_file"].startswith(str(path))
    assert (a["sweep_reused"], b["sweep_reused"]) == (False, True)
    for r in (a, b):
        assert r["mean_error_mm"] == fresh["mean_error_mm"]
        assert r["sweep_rollouts"] == fresh["sweep_rollouts"] == 8 + 13
        assert [t["w_star"] for t in r["targets"]] == [t["w_star"] for t in fresh["targets"]]
    c = generalize(checkpoint, targets_file, tmp_path / "c", **{**kw, "sweep": 14})
    assert c["sweep_file"] != a["sweep_file"] and c["sweep_reused"] is False
    Path(a["sweep_file"]).write_bytes(b"not a library")
    d = generalize(checkpoint, targets_file, tmp_path / "d", **kw)
    assert d["sweep_reused"] is False and d["mean_error_mm"] == fresh["mean_error_mm"]
    e = generalize(checkpoint, targets_file, tmp_path / "e", **kw)
    assert e["sweep_reused"] is True


def test_a_sweep_file_of_another_run_is_rebuilt(checkpoint, targets_file, tmp_path):
    other = _train(tmp_path / "other", 5)
    kw = {"figures": False, "sweep": 11, "iterations": 1}
    a = generalize(checkpoint, targets_file, tmp_path / "a", **kw)
    b = generalize(other, targets_file, tmp_path / "b", **kw)
    shutil.copy(a["sweep_file"], b["sweep_file"])  # another run's reaches under b's name
    c = generalize(other, targets_file, tmp_path / "c", **kw)
    assert c["sweep_reused"] is False and c["mean_error_mm"] == b["mean_error_mm"]
    assert generalize(other, targets_file, tmp_path / "d", **kw)["sweep_reused"] is True


def test_a_library_of_another_run_or_space_is_refused(checkpoint, targets_file, tmp_path):
    lib = tmp_path / "lib.pt"
    generalize(checkpoint, targets_file, tmp_path / "a", library=lib, figures=False, **SMALL)
    other = _train(tmp_path / "other", 5)
    with pytest.raises(ValueError, match="belongs to another run"):
        generalize(other, targets_file, tmp_path / "b", library=lib, figures=False, **SMALL)
    with pytest.raises(ValueError, match="another latent space"):
        generalize(checkpoint, targets_file, tmp_path / "c", library=lib, latent_dim=3,
                   figures=False, **SMALL)  # fmt: skip
    with pytest.raises(ValueError, match="another latent space"):
        generalize(checkpoint, targets_file, tmp_path / "d", library=lib, basis="A,C,E,G",
                   latent_dim=2, figures=False, **SMALL)  # fmt: skip
    lib.write_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt"):
        generalize(checkpoint, targets_file, tmp_path / "e", library=lib, figures=False, **SMALL)


@pytest.mark.parametrize(
    ("csv", "kwargs", "match"),
    [
        ("angle_deg,radius_m\n0,0.6\n", {}, "outside the reachable workspace"),
        ("", {}, "is empty"),
        ("angle_deg,radius_m\n", {}, "no targets"),
        (TARGETS_CSV, {"latent_dim": 5, "basis": "A,C,E,G"}, "larger than the number of learned"),
        (TARGETS_CSV, {"latent_dim": 9}, "larger than the number of learned"),
        (TARGETS_CSV, {"latent_dim": 8}, "latent_dim <= 7"),
        (TARGETS_CSV, {"latent_dim": 0}, "latent_dim must be"),
        (TARGETS_CSV, {"basis": "A,Z"}, "unknown targets"),
        (TARGETS_CSV, {"basis": "A"}, "at least 2"),
        (TARGETS_CSV, {"init": "average"}, "init must be one of"),
        (TARGETS_CSV, {"method": "newton"}, "method must be one of"),
        (TARGETS_CSV, {"iterations": 0}, "iterations must be"),
        (TARGETS_CSV, {"popsize": 1}, "popsize must be"),
        (TARGETS_CSV, {"sweep": 0}, "sweep"),
        (TARGETS_CSV, {"sigma0": -1.0}, "sigma0 must be"),
        (TARGETS_CSV, {"search_margin": -0.1}, "search_margin must be"),
        (TARGETS_CSV, {"search_margin": float("nan")}, "search_margin must be"),
        (TARGETS_CSV, {"prediction": "nearest"}, "prediction must be"),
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
    out = generalize(checkpoint, targets, tmp_path / "out", SearchSettings.paper(init="mean"),
                     iterations=1, figures=False)  # fmt: skip
    for t in out["targets"]:
        assert t["mu0"] == pytest.approx([0.0, 0.0], abs=1e-9)  # PCA coordinates are centred


@pytest.mark.parametrize("method", ["cmaes", "gradient"])
def test_the_search_stays_in_the_widened_box(checkpoint, tmp_path, method):
    targets = tmp_path / "t.csv"
    targets.write_text(TARGETS_CSV)
    out = generalize(
        checkpoint, targets, tmp_path / "out", method=method, init="mean", latent_dim=2,
        iterations=3, sigma0=3.0, search_margin=0.1, figures=False,
    )  # fmt: skip
    W = np.array(out["latent"]["learned_coordinates"])
    lo, hi = W.min(axis=0), W.max(axis=0)
    lower, upper = (np.array(c) for c in out["search_box"])
    np.testing.assert_allclose(lower, lo - 0.1 * (hi - lo), rtol=1e-12)
    np.testing.assert_allclose(upper, hi + 0.1 * (hi - lo), rtol=1e-12)
    for t in out["targets"]:
        assert (np.array(t["w_star"]) >= lower).all() and (np.array(t["w_star"]) <= upper).all()
    free = generalize(checkpoint, targets, tmp_path / "free", SearchSettings.paper(),
                      iterations=1, figures=False)  # fmt: skip
    assert free["search_box"] is None and free["search_margin"] is None


# --------------------------------------------------------------------------- the command
def _cli(checkpoint, targets_file, out, *extra):
    return main(["generalize", "--checkpoint", str(checkpoint), "--targets-file",
                 str(targets_file), "--out", str(out), *extra])  # fmt: skip


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--search-margin", "-0.5"], "--search-margin"),
        (["--search-margin", "abc"], "--search-margin"),
        (["--sweep", "0"], "--sweep"),
        (["--method", "newton"], "--method"),
        (["--init", "centre"], "--init"),
        (["--set", "neighbors=4"], "neighbors"),
        (["--latent-dim", "8"], "latent_dim <= 7"),
    ],
)
def test_cli_rejects_bad_values_with_one_line(checkpoint, targets_file, tmp_path, capsys, extra,
                                              needle):  # fmt: skip
    rc = _cli(checkpoint, targets_file, tmp_path / "out", *extra)
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1


def test_cli_pipeline_paper_is_the_papers_search(checkpoint, targets_file, tmp_path):
    out = tmp_path / "out"
    assert _cli(checkpoint, targets_file, out, "--pipeline", "paper", "--iterations", "1") == 0
    r = json.loads((out / "results.json").read_text())
    assert (r["method"], r["init"], r["latent_dim"], r["search_box"]) == ("cmaes", "idw", 2, None)
    assert r["library_size"] == 0 and r["sweep_rollouts"] == 0


def test_cli_library_flags(checkpoint, targets_file, tmp_path, capsys):
    lib = tmp_path / "lib.pt"
    args = ["--method", "zero-shot", "--init", "library", "--library", str(lib), "--sweep", "9",
            "--latent-dim", "2"]  # fmt: skip
    assert _cli(checkpoint, targets_file, tmp_path / "a", *args) == 0
    r = json.loads((tmp_path / "a" / "results.json").read_text())
    assert (r["method"], r["library_size"], r["rollouts"]) == ("zero-shot", 17, 3)
    assert "library 20 entries" in capsys.readouterr().out
    assert _cli(checkpoint, targets_file, tmp_path / "b", *args) == 0
    assert json.loads((tmp_path / "b" / "results.json").read_text())["library_size"] == 20


def test_cli_no_figures_writes_the_results_only(checkpoint, targets_file, tmp_path):
    out = tmp_path / "out"
    assert _cli(checkpoint, targets_file, out, "--iterations", "1", "--sweep", "9",
                "--no-figures", "--fresh-sweep") == 0  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == ["reaches.pt", "results.json"]
    assert json.loads((out / "results.json").read_text())["sweep_file"] is None


def test_cli_search_margin_none_searches_the_whole_space(checkpoint, targets_file, tmp_path):
    out = tmp_path / "out"
    _cli(checkpoint, targets_file, out, "--iterations", "1", "--search-margin", "none",
         "--sweep", "9")  # fmt: skip
    assert json.loads((out / "results.json").read_text())["search_box"] is None


# --------------------------------------------------------------------------- accuracy
@pytest.mark.slow
def test_on_the_shipped_run_the_search_ends_below_its_start_at_millimetre_level(tmp_path):
    """The default search on the trained run: every target ends below its start in loss
    (eq. 32, what the search minimizes), and the mean final error is at millimetre level.

    The error alone need not fall: from a library start already 0.4 mm away, eq. (32) trades
    position for a slower final hand (measured on the shipped run: 0.41 mm at the start,
    0.51 mm at the end, every loss lower)."""
    from neuromotor.pretrained import run_dir

    path = tmp_path / "t.csv"
    path.write_text("angle_deg,radius_m\n30,0.08\n200,0.11\n100,0.05\n300,0.12\n250,0.03\n")
    r = generalize(run_dir(), path, tmp_path / "out", figures=False)
    for t in r["targets"]:
        assert t["final_loss"] < t["best_loss_per_iteration"][0]
    start = sum(t["best_loss_per_iteration"][0] for t in r["targets"])
    assert sum(t["final_loss"] for t in r["targets"]) < 0.5 * start  # measured: 0.33 x
    assert r["mean_error_mm"] < 1.0
