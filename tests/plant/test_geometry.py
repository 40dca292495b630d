"""Musculotendon lengths and moment arms against the OpenSim grid (MoBL-ARMS 4.1)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

from neuromotor.plant.geometry import (
    GeometryFit,
    MuscleGeometry,
    _evaluate_np,
    _fit_muscle,
    _grid,
)
from neuromotor.plant.muscle import MUSCLE_NAMES

DEG = math.pi / 180
MM = 1e-3
SHOULDER = np.arange(0.0, 121.0, 10.0)
ELBOW = np.arange(0.0, 131.0, 10.0)

# moment-arm RMS tolerance per muscle (m); TRIlong (wrap switching) and BRA (kink) get 3 mm
RMS_TOL = {m: (3 * MM if m in ("TRIlong", "BRA") else 1 * MM) for m in MUSCLE_NAMES}


@pytest.fixture(scope="module")
def geometry():
    return MuscleGeometry().double()


def _on_grid(name, column_values):
    """Reshape a column of the grid (ordered like ``_grid()[0]``) to (shoulder, elbow)."""
    q = _grid()[0]
    out = np.full((SHOULDER.size, ELBOW.size), np.nan)
    i = np.rint(q[:, 0] / DEG / 10).astype(int)
    j = np.rint(q[:, 1] / DEG / 10).astype(int)
    out[i, j] = column_values
    assert not np.isnan(out).any(), name
    return out


def _grid_model(geometry):
    q, lengths, arms = _grid()
    L, R = geometry.length_and_moment_arms(torch.tensor(q))
    return q, lengths, arms, L.numpy(), R.numpy()


@pytest.mark.parametrize("name", MUSCLE_NAMES)
@pytest.mark.parametrize("tol_m", [0.5 * MM])
def test_lengths_match_grid(geometry, name, tol_m):
    q, lengths, _, L, _ = _grid_model(geometry)
    m = MUSCLE_NAMES.index(name)
    err = np.abs(L[:, m] - lengths[name]).max()
    assert err < tol_m
    assert geometry.fit_report()[name].length_max_abs_m == pytest.approx(err, abs=1e-12)


@pytest.mark.parametrize("joint", [0, 1])
@pytest.mark.parametrize("name", MUSCLE_NAMES)
def test_moment_arms_match_fd(geometry, name, joint):
    _, _, arms, _, R = _grid_model(geometry)
    m = MUSCLE_NAMES.index(name)
    rms = np.sqrt(np.mean((R[:, m, joint] - arms[name][:, joint]) ** 2))
    assert rms < RMS_TOL[name]
    assert geometry.fit_report()[name].moment_arm_rms_m[joint] == pytest.approx(rms, abs=1e-12)


def _cell_centres():
    s, e = np.meshgrid(SHOULDER[:-1] + 5, ELBOW[:-1] + 5, indexing="ij")
    return np.stack([s.ravel(), e.ravel()], -1) * DEG


@pytest.mark.parametrize("name", MUSCLE_NAMES)
@pytest.mark.parametrize("tol_m", [0.5 * MM])
def test_no_oscillation_at_cell_centres(geometry, name, tol_m):
    """At cell centres the fit stays within 0.5 mm of the bilinear interpolation of the grid."""
    Lg = _on_grid(name, _grid()[1][name])
    bilinear = ((Lg[:-1, :-1] + Lg[1:, :-1] + Lg[:-1, 1:] + Lg[1:, 1:]) / 4).ravel()
    L = geometry.length(torch.tensor(_cell_centres()))[:, MUSCLE_NAMES.index(name)].numpy()
    assert np.abs(L - bilinear).max() < tol_m


@pytest.mark.parametrize("name", MUSCLE_NAMES)
@pytest.mark.parametrize("tol_m", [0.2 * MM])
def test_edge_midpoints_match_cubic_hermite(geometry, name, tol_m):
    """Halfway between neighbouring grid points (one joint moving) the fit agrees with the
    cubic Hermite interpolant of the OpenSim lengths and fd moment arms, a far tighter
    reference than bilinear interpolation. Edges starting at q = 0 are left out: the fd moment
    arm there is one-sided."""
    q, lengths, arms = _grid()
    Lg = _on_grid(name, lengths[name])
    h = 10 * DEG
    pts, ref = [], []
    for joint, (a, b) in enumerate([(SHOULDER, ELBOW), (ELBOW, SHOULDER)]):
        dL = -_on_grid(name, arms[name][:, joint])  # dL/dq = -R
        L_, dL_ = (Lg, dL) if joint == 0 else (Lg.T, dL.T)
        for i in range(1, a.size - 1):
            for j in range(b.size):
                mid = (L_[i, j] + L_[i + 1, j]) / 2 + h / 8 * (dL_[i, j] - dL_[i + 1, j])
                qm = [a[i] + 5, b[j]] if joint == 0 else [b[j], a[i] + 5]
                pts.append(qm)
                ref.append(mid)
    L = geometry.length(torch.tensor(np.array(pts) * DEG))[:, MUSCLE_NAMES.index(name)]
    assert np.abs(L.numpy() - np.array(ref)).max() < tol_m


@pytest.mark.parametrize("name", MUSCLE_NAMES)
@pytest.mark.parametrize("length_tol_m", [0.5 * MM])
def test_hold_out_every_other_grid_point(name, length_tol_m):
    """Fitted on a checkerboard half of the grid, the other half meets the same tolerances."""
    q, lengths, arms = _grid()
    i = np.rint(q[:, 0] / DEG / 10).astype(int)
    j = np.rint(q[:, 1] / DEG / 10).astype(int)
    keep = (i + j) % 2 == 0
    fit = GeometryFit()
    coef = _fit_muscle(name, fit, keep)
    L, R = _evaluate_np(name, fit, coef, q[~keep])
    assert np.abs(L - lengths[name][~keep]).max() < length_tol_m
    rms = np.sqrt(np.mean((R - arms[name][~keep]) ** 2, 0))
    assert (rms < RMS_TOL[name]).all()


def _test_points():
    g = torch.Generator().manual_seed(0)
    q = torch.rand(40, 2, generator=g, dtype=torch.float64) * torch.tensor([120.0, 130.0]) * DEG
    special = torch.tensor(
        [[30.0, 46.6], [80.0, 46.0], [55.0, 70.0], [52.0, 20.0], [95.0, 100.0], [59.0, 120.0]],
        dtype=torch.float64,
    )  # BRA's kink, inside TRIlong's jump cells
    return torch.cat([q, special * DEG])


@pytest.mark.parametrize("atol", [1e-10])
def test_moment_arms_are_minus_autograd_gradient(atol):
    # with the jump steps in the moment arm, R = -dL/dq exactly for every muscle
    geometry = MuscleGeometry(fit=GeometryFit(jump_in_moment_arm=True)).double()
    q = _test_points().requires_grad_(True)
    L, R = geometry.length_and_moment_arms(q)
    for m in range(len(MUSCLE_NAMES)):
        (g,) = torch.autograd.grad(L[:, m].sum(), q, retain_graph=True)
        torch.testing.assert_close(-g, R[:, m, :], atol=atol, rtol=0)


@pytest.mark.parametrize("atol", [1e-10])
def test_default_moment_arms_leave_out_only_the_trilong_jumps(geometry, atol):
    # default: R = -dL/dq for every muscle except TRIlong, whose R is -dL/dq of the fit without
    # the jump steps (OpenSim's torque ignores its wrap jumps); outside the two jump cells the
    # two agree
    q = _test_points().requires_grad_(True)
    L, R = geometry.length_and_moment_arms(q)
    tri = MUSCLE_NAMES.index("TRIlong")
    for m in range(len(MUSCLE_NAMES)):
        (g,) = torch.autograd.grad(L[:, m].sum(), q, retain_graph=True)
        if m != tri:
            torch.testing.assert_close(-g, R[:, m, :], atol=atol, rtol=0)
            continue
        sh = q[:, 0].detach() / DEG
        outside = ~(((sh > 50) & (sh < 60)) | ((sh > 90) & (sh < 100)))
        torch.testing.assert_close(-g[outside], R[outside, m, :], atol=atol, rtol=0)
        assert (-g[~outside, 0] - R[~outside, m, 0]).abs().max() > 1e-3  # the jump is left out


def test_gradcheck_float64(geometry):
    q = _test_points()[::4].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(geometry.length_and_moment_arms, (q,))
    assert torch.autograd.gradgradcheck(geometry.length_and_moment_arms, (q[:4],))


@pytest.mark.parametrize("rtol", [1e-5])
def test_float32_matches_float64(rtol):
    geometry = MuscleGeometry()
    q = _test_points()
    L64, R64 = geometry.length_and_moment_arms(q)
    L32, R32 = geometry.float().length_and_moment_arms(q.float())
    assert L32.dtype == torch.float32 and R32.dtype == torch.float32
    torch.testing.assert_close(L32.double(), L64, rtol=rtol, atol=0)
    torch.testing.assert_close(R32.double(), R64, rtol=0, atol=rtol * R64.abs().max().item())


def test_output_shapes_and_leading_dims(geometry):
    q = _test_points()[:6]
    L, R = geometry.length_and_moment_arms(q)
    assert L.shape == (6, 9) and R.shape == (6, 9, 2)
    L3, R3 = geometry.length_and_moment_arms(q.reshape(2, 3, 2))
    torch.testing.assert_close(L3.reshape(6, 9), L)
    torch.testing.assert_close(R3.reshape(6, 9, 2), R)


def test_muscle_selection(geometry):
    names = ("BRA", "DELT1", "TRIlong")
    sub = MuscleGeometry(muscles=names).double()
    assert sub.muscle_names == names
    assert geometry.muscle_names == MUSCLE_NAMES
    q = _test_points()
    L, R = geometry.length_and_moment_arms(q)
    Ls, Rs = sub.length_and_moment_arms(q)
    idx = [MUSCLE_NAMES.index(n) for n in names]
    torch.testing.assert_close(Ls, L[:, idx], atol=1e-15, rtol=0)
    torch.testing.assert_close(Rs, R[:, idx], atol=1e-15, rtol=0)
    assert set(sub.fit_report()) == set(names)


@pytest.mark.parametrize("muscles", [("BRA", "SUP"), ("BRA", "BRA"), ()])
def test_bad_muscle_selection_raises(muscles):
    with pytest.raises(ValueError, match="muscle"):
        MuscleGeometry(muscles=muscles)


@pytest.mark.parametrize("shape", [(3,), (5, 3), (2, 1)])
def test_bad_shape_raises(geometry, shape):
    with pytest.raises(ValueError, match=re.escape(str(shape))) as info:
        geometry.length(torch.zeros(shape, dtype=torch.float64))
    assert "(..., 2)" in str(info.value)


@pytest.mark.parametrize(
    "options",
    [
        {"degree": (8, -1)},
        {"max_total_degree": -1},
        {"derivative_weight_rad": -1.0},
        {"ridge": -1e-3},
        {"bra_hinge_width_rad": 0.0},
    ],
)
def test_bad_fit_options_raise(options):
    with pytest.raises(ValueError, match=next(iter(options))):
        GeometryFit(**options)


@pytest.mark.parametrize("threshold_m", [1 * MM])
def test_trilong_length_jumps_are_where_modelled(threshold_m):
    """The grid lengths change more than the fd moment arms explain (trapezoid rule) only in
    TRIlong's shoulder cells 50-60 and 90-100 deg: the cells that get smooth steps."""
    q, lengths, arms = _grid()
    found = set()
    for name in MUSCLE_NAMES:
        Lg = _on_grid(name, lengths[name])
        for joint, axis in ((0, SHOULDER), (1, ELBOW)):
            dL = -_on_grid(name, arms[name][:, joint])
            L_, dL_ = (Lg, dL) if joint == 0 else (Lg.T, dL.T)
            excess = np.diff(L_, axis=0) - 10 * DEG * (dL_[1:] + dL_[:-1]) / 2
            for c in np.unique(np.nonzero(np.abs(excess) > threshold_m)[0]):
                found.add((name, joint, axis[c]))
    assert found == {("TRIlong", 0, 50.0), ("TRIlong", 0, 90.0)}


@pytest.mark.parametrize("min_error_m", [2 * MM])
def test_trilong_needs_the_jump_steps(min_error_m):
    plain = MuscleGeometry(muscles=("TRIlong",), fit=GeometryFit(model_path_jumps=False))
    assert plain.fit_report()["TRIlong"].length_max_abs_m > min_error_m
