"""The initial-state library: sweeps, prediction of mu^0, growth, files (synthetic, no rollouts)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from neuromotor.generalization import InitialStateLibrary, LatentSpace, sweep_points

G1, G2 = 1.0, 0.005


def _latent(rho: int = 2, n: int = 8, N: int = 12, seed: int = 0) -> LatentSpace:
    g = torch.Generator().manual_seed(seed)
    return LatentSpace.fit(torch.randn(n, N, generator=g, dtype=torch.float64), rho)


FP = {"training_seed": 0, "execution_network_sha256": "ab" * 32}
A = torch.tensor([[0.010, 0.004], [-0.003, 0.012]], dtype=torch.float64)  # m per latent unit
P0 = torch.tensor([0.30, 0.10], dtype=torch.float64)


def _affine_library(latent: LatentSpace, n: int = 200, seed: int = 1, vel=None):
    """Entries whose endpoint is an exact affine function of w (and whose speed is ``vel``)."""
    g = torch.Generator().manual_seed(seed)
    w = 4 * torch.rand(n, latent.rho, generator=g, dtype=torch.float64) - 2
    pos = P0 + w[:, :2] @ A.T
    v = torch.zeros(n, 2, dtype=torch.float64) if vel is None else vel(w)
    lib = InitialStateLibrary.empty(latent, FP, "ABCDEFGH", G1, G2)
    return lib.extend(w, pos, v, "sweep")


# --------------------------------------------------------------------------- sweeps
def test_sobol_sweep_fills_the_box_on_the_swept_axes_only():
    lo = torch.tensor([-1.0, -2.0, -3.0])
    hi = torch.tensor([1.0, 2.0, 3.0])
    pts = sweep_points(lo, hi, 256, "sobol", axes=2, seed=3)
    assert pts.shape == (256, 3) and pts.dtype == torch.float64
    assert bool((pts[:, :2] >= lo[:2]).all() and (pts[:, :2] <= hi[:2]).all())
    assert torch.equal(pts[:, 2], torch.zeros(256, dtype=torch.float64))
    # a (0, m, 2)-net in base 2: every cell of a 16 x 16 grid of the box holds one point
    cells = ((pts[:, :2] - lo[:2]) / (hi[:2] - lo[:2]) * 16).floor().to(torch.int64)
    assert len({tuple(c) for c in cells.tolist()}) == 256
    assert torch.equal(pts, sweep_points(lo, hi, 256, "sobol", axes=2, seed=3))
    assert not torch.equal(pts, sweep_points(lo, hi, 256, "sobol", axes=2, seed=4))


def test_grid_sweep_spans_the_corners():
    pts = sweep_points(torch.tensor([0.0, 0.0]), torch.tensor([1.0, 2.0]), 225, "grid")
    assert pts.shape == (225, 2)
    assert {tuple(p) for p in pts[[0, -1]].tolist()} == {(0.0, 0.0), (1.0, 2.0)}
    assert len(set(pts[:, 0].tolist())) == 15


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 0}, "at least 1 point"),
        ({"n": 10, "kind": "halton"}, "sobol"),
        ({"n": 10, "axes": 3}, "axes"),
    ],
)
def test_bad_sweeps_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sweep_points(torch.tensor([0.0, 0.0]), torch.tensor([1.0, 1.0]), **kwargs)


# --------------------------------------------------------------------------- prediction
@pytest.mark.parametrize("method", ["affine", "linear-model"])
def test_fits_recover_the_latent_point_of_an_affine_endpoint_map(method):
    lat = _latent()
    lib = _affine_library(lat)
    w_true = torch.tensor([[0.3, -0.7], [1.1, 0.4], [-1.5, -0.2]], dtype=torch.float64)
    targets = P0 + w_true @ A.T
    pred = lib.predict(targets, method, k=8)
    assert not pred.fallback.any()
    # measured 2.0e-15 (affine) and 2.2e-15 (linear-model)
    torch.testing.assert_close(pred.mu0, w_true, rtol=0, atol=1e-14)


Q = torch.tensor([[0.004, -0.002, 0.003], [0.001, 0.003, -0.002]], dtype=torch.float64)


def _curved(w: torch.Tensor) -> torch.Tensor:
    """A curved endpoint map: affine plus quadratic terms of several mm per latent unit^2."""
    quad = torch.stack([w[:, 0] ** 2, w[:, 0] * w[:, 1], w[:, 1] ** 2], -1)
    return P0 + w[:, :2] @ A.T + quad @ Q.T


def _curved_library(latent: LatentSpace, n: int = 300, seed: int = 5):
    """Entries on the curved map, with final speeds that vary (so eq. 32 ranks them by both)."""
    g = torch.Generator().manual_seed(seed)
    w = 4 * torch.rand(n, latent.rho, generator=g, dtype=torch.float64) - 2
    v = 0.03 * torch.stack([torch.sin(w[:, 0]), torch.cos(1.3 * w[:, 1])], -1)
    # weights of eq. (32) other than the task's 1 and 0.005, so that a dropped weight shows
    lib = InitialStateLibrary.empty(latent, FP, "ABCDEFGH", gamma1=2.0, gamma2_s2=0.02)
    return lib.extend(w, _curved(w), v, "sweep")


def _numpy_prediction(lib: InitialStateLibrary, targets: torch.Tensor, method: str, k: int):
    """The module docstring's predictions, one target at a time, in NumPy."""
    W, P, V = lib.w.numpy(), lib.hand_pos_m.numpy(), lib.hand_vel_mps.numpy()
    G1, G2 = lib.gamma1, lib.gamma2_s2
    out = []
    for pd in targets.numpy():
        s = G1 * ((P - pd) ** 2).sum(1) + G2 * (V**2).sum(1)  # eq. (32) of every entry
        nb = np.argsort(s)[:k]
        sk = np.maximum(s[nb], 1e-18)
        if method == "idw":  # eqs. (22-23), distance sqrt(eq. 32)
            a = 1 / np.sqrt(sk)
            out.append((a[:, None] * W[nb]).sum(0) / a.sum())
            continue
        weight = (1 / sk) / (1 / sk).max()  # inverse loss
        sw = np.sqrt(weight)[:, None]
        if method == "affine":  # w ~ a + B (p - p_d), weighted; the prediction is a
            X = np.c_[np.ones(k), P[nb] - pd]
            out.append(np.linalg.lstsq(sw * X, sw * W[nb], rcond=None)[0][0])
            continue
        # linear-model: r ~ c + A (w - w_c), weighted; one Gauss-Newton step, within reach
        r = np.c_[np.sqrt(G1) * (P[nb] - pd), np.sqrt(G2) * V[nb]]
        wc = (weight[:, None] * W[nb]).sum(0) / weight.sum()
        X = np.c_[np.ones(k), W[nb] - wc]
        coef = np.linalg.lstsq(sw * X, sw * r, rcond=None)[0]
        dw = np.linalg.lstsq(coef[1:].T, -coef[0], rcond=None)[0]
        reach = np.linalg.norm(W[nb] - wc, axis=1).max()
        out.append(wc + dw * min(1.0, reach / np.linalg.norm(dw)))
    return np.array(out)


@pytest.mark.parametrize(
    ("method", "bound"),  # measured over k = 6, 16: 4.2e-14, 4.9e-13, 4.4e-14
    [("idw", 2e-13), ("affine", 2e-12), ("linear-model", 2e-13)],
)
@pytest.mark.parametrize("k", [6, 16])
def test_predictions_on_a_curved_map_equal_numpy_weighted_least_squares(method, bound, k):
    """On a curved map the weighting matters (the fits miss the true point by 0.08-0.56), so
    the weights of the docstring are checked, not only the exactness of an affine fit."""
    lib = _curved_library(_latent())
    w_true = torch.tensor([[0.3, -0.7], [1.1, 0.4], [-1.5, -0.2]], dtype=torch.float64)
    targets = _curved(w_true)
    pred = lib.predict(targets, method, k=k)
    assert not pred.fallback.any()
    want = _numpy_prediction(lib, targets, method, k)
    np.testing.assert_allclose(pred.mu0.numpy(), want, rtol=0, atol=bound)
    assert np.abs(want - w_true.numpy()).max() > 0.05  # the map is curved at this scale


def test_idw_is_eq_23_over_the_nearest_entries():
    lat = _latent()
    lib = _affine_library(lat, n=50)
    target = torch.tensor([[0.305, 0.101]], dtype=torch.float64)
    pred = lib.predict(target, "idw", k=4)
    d = (lib.hand_pos_m - target).norm(dim=-1)
    near = torch.argsort(d)[:4]
    assert set(pred.neighbours[0].tolist()) == set(near.tolist())
    a = (1 / d[near]) / (1 / d[near]).sum()
    # measured 1.2e-14
    torch.testing.assert_close(pred.mu0[0], (a[:, None] * lib.w[near]).sum(0), rtol=0, atol=1e-13)


def test_an_entry_on_the_target_at_rest_is_its_own_prediction():
    lat = _latent()
    lib = _affine_library(lat, n=50)
    pred = lib.predict(lib.hand_pos_m[[7]], "idw", k=4)
    # measured 1.9e-7: the entry's weight is 1 / sqrt(1e-18 m^2), the others' 1 / (a few mm)
    torch.testing.assert_close(pred.mu0, lib.w[[7]], rtol=0, atol=1e-6)


def test_slow_entries_are_preferred():
    """Two entries end at the same point; only the one that stops there is a neighbour."""
    lat = _latent()
    lib = InitialStateLibrary.empty(lat, FP, "ABCDEFGH", G1, G2)
    p = torch.tensor([[0.3, 0.1], [0.3, 0.1], [0.31, 0.1]], dtype=torch.float64)
    v = torch.tensor([[0.2, 0.0], [0.0, 0.0], [0.0, 0.0]], dtype=torch.float64)
    lib = lib.extend(torch.arange(6.0).reshape(3, 2), p, v, "sweep")
    scores = lib.scores(p[:1])
    torch.testing.assert_close(scores[0], torch.tensor([G2 * 0.04, 0.0, 1e-4], dtype=torch.float64))
    assert lib.predict(p[:1], "idw", k=2).neighbours[0].tolist() == [1, 2]


def test_an_ill_conditioned_fit_falls_back_to_idw():
    lat = _latent()
    lib = InitialStateLibrary.empty(lat, FP, "ABCDEFGH", G1, G2)
    t = torch.linspace(0, 1, 6, dtype=torch.float64)
    pos = torch.stack([0.3 + 0.01 * t, 0.1 + 0.02 * t], -1)  # endpoints on a line
    lib = lib.extend(torch.stack([t, -t], -1), pos, torch.zeros(6, 2), "sweep")
    target = torch.tensor([[0.305, 0.11]], dtype=torch.float64)
    pred = lib.predict(target, "affine", k=6)
    assert pred.fallback.tolist() == [True]
    torch.testing.assert_close(pred.mu0, lib.predict(target, "idw", k=6).mu0)
    assert torch.isfinite(pred.mu0).all()


def test_the_linear_model_trades_position_for_speed_as_eq_32_does():
    """Speed grows along w_2: the model's optimum stops short where eq. (32) balances them."""
    lat = _latent()
    c = 0.05  # m/s per latent unit along w_2
    lib = _affine_library(lat, vel=lambda w: torch.stack([0 * w[:, 0], c * w[:, 1]], -1))
    w_on = torch.tensor([[0.2, 1.0]], dtype=torch.float64)
    target = P0 + w_on @ A.T
    got = lib.predict(target, "linear-model", k=12).mu0
    # exact minimizer of ||A (w - w_on)||^2 + G2 c^2 w_2^2 over w
    M = A.T @ A + torch.diag(torch.tensor([0.0, G2 * c**2], dtype=torch.float64))
    exact = torch.linalg.solve(M, A.T @ A @ w_on[0])
    torch.testing.assert_close(got[0], exact, rtol=0, atol=2e-15)  # measured 3.3e-16
    assert float(got[0, 1]) < 1.0


def test_bad_predictions_raise():
    lib = _affine_library(_latent(), n=10)
    t = torch.tensor([[0.3, 0.1]], dtype=torch.float64)
    with pytest.raises(ValueError, match="prediction must be"):
        lib.predict(t, "kriging")
    with pytest.raises(ValueError, match="k"):
        lib.predict(t, "idw", k=0)
    with pytest.raises(ValueError, match="empty"):
        InitialStateLibrary.empty(_latent(), FP, "A,B").predict(t)


# --------------------------------------------------------------------------- growth and files
def test_extend_counts_sources_and_lift_pads_new_axes():
    lat2, lat4 = _latent(2), _latent(4)
    lib = _affine_library(lat2, n=5).extend(torch.ones(2, 2), torch.ones(2, 2), torch.zeros(2, 2),
                                            "solved")  # fmt: skip
    assert lib.size == 7 and lib.count("sweep") == 5 and lib.count("solved") == 2
    big = lib.lift(lat4)
    assert big.w.shape == (7, 4) and torch.equal(big.w[:, :2], lib.w)
    assert torch.equal(big.w[:, 2:], torch.zeros(7, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="does not extend"):
        lib.lift(_latent(4, seed=5))
    with pytest.raises(ValueError, match="source must be"):
        lib.extend(torch.ones(1, 2), torch.ones(1, 2), torch.zeros(1, 2), "guessed")


def test_save_and_load_round_trip(tmp_path):
    lat = _latent()
    lib = _affine_library(lat, n=20)
    path = lib.save(tmp_path / "lib.pt")
    back = InitialStateLibrary.load(path, lat, FP)
    for name in ("w", "hand_pos_m", "hand_vel_mps", "source"):
        assert torch.equal(getattr(back, name), getattr(lib, name))
    assert back.basis == lib.basis and back.fingerprint == FP
    assert (back.gamma1, back.gamma2_s2) == (G1, G2)


def test_a_library_of_another_run_or_latent_space_is_refused(tmp_path):
    lat = _latent()
    path = _affine_library(lat, n=20).save(tmp_path / "lib.pt")
    other = {**FP, "execution_network_sha256": "cd" * 32}
    with pytest.raises(ValueError, match="belongs to another run"):
        InitialStateLibrary.load(path, lat, other)
    with pytest.raises(ValueError, match="another latent space"):
        InitialStateLibrary.load(path, _latent(seed=9), FP)
    with pytest.raises(ValueError, match="another latent space"):
        InitialStateLibrary.load(path, _latent(rho=3), FP)


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"not a torch file", "corrupt"), (None, "does not exist")],
)
def test_a_corrupt_or_missing_file_is_refused(tmp_path, content, match):
    path = tmp_path / "lib.pt"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(ValueError, match=match):
        InitialStateLibrary.load(path)


def test_a_file_that_is_not_a_library_is_refused(tmp_path):
    torch.save({"format": "something else"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not an initial-state library"):
        InitialStateLibrary.load(tmp_path / "x.pt")
    lib = _affine_library(_latent(), n=3)
    lib.save(tmp_path / "y.pt")
    data = torch.load(tmp_path / "y.pt", weights_only=True)
    data["w"] = data["w"][:, :1]
    torch.save(data, tmp_path / "y.pt")
    with pytest.raises(ValueError, match="corrupt"):
        InitialStateLibrary.load(tmp_path / "y.pt")
    data["w"] = torch.full((3, 2), math.nan, dtype=torch.float64)
    torch.save(data, tmp_path / "y.pt")
    with pytest.raises(ValueError, match="corrupt"):
        InitialStateLibrary.load(tmp_path / "y.pt")


def test_local_keeps_the_fold_of_the_best_entry():
    """Two folds of the map end near the target; averaging them lands between the folds."""
    lat = _latent()
    fold_a = _affine_library(lat, n=300, seed=2)
    g = torch.Generator().manual_seed(3)
    w_b = 4 * torch.rand(300, 2, generator=g, dtype=torch.float64) + 6  # far in the latent plane
    pos_b = P0 + (w_b - 8) @ A.T + 1e-4  # ends at nearly the same points as fold a
    lib = fold_a.extend(w_b, pos_b, torch.zeros(300, 2), "sweep")
    w_true = torch.tensor([[0.3, -0.2]], dtype=torch.float64)
    target = P0 + w_true @ A.T
    mixed = lib.predict(target, "affine", k=8)
    local = lib.predict(target, "affine", k=8, local=3.0)
    assert float((mixed.mu0 - w_true).norm()) > 1.0  # an average of the two folds
    torch.testing.assert_close(local.mu0, w_true, rtol=0, atol=1e-14)  # measured 8.9e-16
    assert lib.spacing() > 0
    with pytest.raises(ValueError, match="local"):
        lib.predict(target, "affine", local=0.0)


# --------------------------------------------------------------------------- the fold prediction
A2 = torch.tensor([[0.008, -0.005], [0.006, 0.009]], dtype=torch.float64)  # another fold's map
P2 = torch.tensor([0.31, 0.09], dtype=torch.float64)


def _two_fold_library(n_solved: int = 60):
    """Sweep entries on the plane w_2 = 0 (endpoints on one affine map, moving at 3 cm/s) and
    solved entries off it (w_2 = 1.5, another affine map, at rest) that end in the same place."""
    lat = _latent(rho=3)
    g = torch.Generator().manual_seed(2)
    w = torch.zeros(300, 3, dtype=torch.float64)
    w[:, :2] = 4 * torch.rand(300, 2, generator=g, dtype=torch.float64) - 2
    lib = InitialStateLibrary.empty(lat, FP, "ABCDEFGH", G1, G2)
    lib = lib.extend(w, P0 + w[:, :2] @ A.T, torch.full((300, 2), 0.03 / 2**0.5), "sweep")
    ws = torch.full((n_solved, 3), 1.5, dtype=torch.float64)
    ws[:, :2] = 2 * torch.rand(n_solved, 2, generator=g, dtype=torch.float64) - 1
    return lib.extend(ws, P2 + ws[:, :2] @ A2.T, torch.zeros(n_solved, 2), "solved"), ws


def test_fold_is_the_affine_fit_without_solved_entries():
    lib, _ = _two_fold_library(0)
    targets = P0 + torch.tensor([[0.3, -0.7], [1.1, 0.4]], dtype=torch.float64) @ A.T
    a = lib.predict(targets, "affine", k=4, local=2.0)
    f = lib.predict(targets, "fold", k=4, local=2.0)
    assert torch.equal(a.neighbours, f.neighbours)
    torch.testing.assert_close(f.mu0, a.mu0, rtol=0, atol=1e-12)


def test_fold_predicts_from_the_solved_entries_of_one_fold_near_the_target():
    lib, ws = _two_fold_library()
    w_true = torch.tensor([[0.2, -0.3, 1.5], [-0.4, 0.5, 1.5]], dtype=torch.float64)
    near = P2 + w_true[:, :2] @ A2.T  # inside the solved entries' endpoints
    far = near + torch.tensor([0.05, 0.0], dtype=torch.float64)  # 5 cm from every solved one
    assert float(torch.cdist(far, lib.hand_pos_m[lib.source == 2]).min()) > 0.01
    f = lib.predict(torch.cat([near, far]), "fold", k=4, local=2.0)
    torch.testing.assert_close(f.mu0[:2], w_true, rtol=0, atol=1e-10)  # an exact affine fold
    assert bool((lib.source[f.neighbours[:2]] == 2).all())
    sweep_only = lib._subset(lib.source != 2).predict(far, "affine", k=4, local=2.0)
    # no solved entry near: the sweep's fit
    torch.testing.assert_close(f.mu0[2:], sweep_only.mu0, rtol=0, atol=1e-12)
    # the plain fit ranks the solved entries first (at rest) and mixes in sweep entries
    mixed = lib.predict(near, "affine", k=8, local=None).mu0
    assert float((mixed - w_true).norm(dim=-1).min()) > 0.1
