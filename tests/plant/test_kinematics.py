"""Hand forward and inverse kinematics against the OpenSim grid (MoBL-ARMS 4.1)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

from neuromotor.plant.kinematics import HandKinematics, KinematicsFit, _basis, _fit_points, _grid

DEG = math.pi / 180
MM = 1e-3
POINTS = ("shoulder", "elbow", "wrist", "hand")


@pytest.fixture(scope="module")
def kin():
    return HandKinematics()


def _random_q(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 2, generator=g, dtype=torch.float64) * torch.tensor([120.0, 130.0]) * DEG


@pytest.mark.parametrize("index", range(len(POINTS)))
@pytest.mark.parametrize("tol_m", [0.5 * MM])
def test_points_match_grid(kin, index, tol_m):
    q, xy = _grid()
    pts = kin.points(torch.tensor(q))
    assert tuple(pts) == POINTS == kin.point_names
    err = np.linalg.norm(pts[POINTS[index]].numpy() - xy[:, index], axis=-1).max()
    assert err < tol_m
    assert kin.fit_report()[POINTS[index]] == pytest.approx(err, abs=1e-12)


@pytest.mark.parametrize("tol_m", [0.5 * MM])
def test_hand_position_matches_grid_columns(kin, tol_m):
    from neuromotor.plant.data import read_csv

    d = read_csv("mobl41_grid_kinematics_thorax_frame.csv")
    q = torch.tensor(np.stack([d["shoulder_elv_deg"], d["elbow_flexion_deg"]], -1) * DEG)
    p = kin.position(q).numpy()
    ref = np.stack([d["hand_com_x"], d["hand_com_y"]], -1)
    assert np.linalg.norm(p - ref, axis=-1).max() < tol_m


@pytest.mark.parametrize("tol_m", [0.5 * MM])
def test_hold_out_every_other_grid_point(tol_m):
    q, xy = _grid()
    i = np.rint(q[:, 0] / DEG / 10).astype(int)
    j = np.rint(q[:, 1] / DEG / 10).astype(int)
    keep = (i + j) % 2 == 0
    fit = KinematicsFit()
    coef = _fit_points(fit, keep)
    phi, _ = _basis(fit).features_np(q[~keep])
    err = np.linalg.norm(np.einsum("nk,kpc->npc", phi, coef) - xy[~keep], axis=-1)
    assert err.max() < tol_m


@pytest.mark.parametrize("atol", [1e-12])
def test_jacobian_equals_autograd(kin, atol):
    q = _random_q(30).requires_grad_(True)
    p, J = kin.position_and_jacobian(q)
    for i in range(2):
        (g,) = torch.autograd.grad(p[:, i].sum(), q, retain_graph=True)
        torch.testing.assert_close(g, J[:, i, :], atol=atol, rtol=0)
    torch.testing.assert_close(p, kin.position(q), atol=0, rtol=0)
    torch.testing.assert_close(p, kin.points(q)["hand"], atol=1e-15, rtol=0)


def test_gradcheck_float64(kin):
    q = _random_q(6).requires_grad_(True)
    assert torch.autograd.gradcheck(kin.position_and_jacobian, (q,))
    assert torch.autograd.gradgradcheck(kin.position, (q,))


@pytest.mark.parametrize("h, atol", [(1e-5, 1e-8)])
def test_velocity_is_time_derivative_of_position(kin, h, atol):
    q = _random_q(20, seed=1)
    qd = torch.randn(20, 2, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    v = kin.velocity(q, qd)
    fd = (kin.position(q + h * qd) - kin.position(q - h * qd)) / (2 * h)
    torch.testing.assert_close(v, fd, atol=atol, rtol=0)


@pytest.mark.parametrize("tol_m", [1e-9])
def test_inverse_round_trip(kin, tol_m):
    q = _random_q(200, seed=3)
    p = kin.position(q)
    q_ik = kin.inverse(p)
    assert ((q_ik >= kin.q_min) & (q_ik <= kin.q_max)).all()
    assert (kin.position(q_ik) - p).norm(dim=-1).max() < tol_m
    # near full extension two postures may reach the same point; elsewhere the solution is unique
    unique = q[:, 1] > 10 * DEG
    torch.testing.assert_close(q_ik[unique], q[unique], atol=1e-7, rtol=0)


def test_inverse_from_guess_and_float32(kin):
    q = torch.tensor([[50.0, 90.0], [10.0, 30.0]], dtype=torch.float64) * DEG
    p = kin.position(q)
    q_ik = kin.inverse(p, q_guess=q + 0.2)
    torch.testing.assert_close(q_ik, q, atol=1e-9, rtol=0)
    q32 = kin.inverse(p.float())
    assert q32.dtype == torch.float32
    torch.testing.assert_close(q32, q.float(), atol=1e-5, rtol=0)


def test_unreachable_target_raises(kin):
    # a point 5 cm beyond the outstretched hand, and the thorax origin
    q_out = torch.tensor([[60.0, 0.0]], dtype=torch.float64) * DEG
    pts = kin.points(q_out)
    outward = pts["hand"] - pts["shoulder"]
    far = pts["hand"] + 0.05 * outward / outward.norm()
    targets = torch.cat([kin.position(q_out), far, torch.zeros(1, 2, dtype=torch.float64)])
    assert kin.reachable(targets).tolist() == [True, False, False]
    with pytest.raises(ValueError, match="residual") as info:
        kin.inverse(targets)
    assert "2 target(s)" in str(info.value)


@pytest.mark.parametrize("margin_deg", [5.0])
def test_reachable_margin(kin, margin_deg):
    q = torch.tensor([[2.0, 60.0], [60.0, 127.0], [60.0, 60.0]], dtype=torch.float64) * DEG
    p = kin.position(q)
    assert kin.reachable(p).tolist() == [True, True, True]
    assert kin.reachable(p, margin_rad=margin_deg * DEG).tolist() == [False, False, True]


@pytest.mark.parametrize("radius_m, margin_deg", [(0.14, 5.0)])
def test_center_out_circle_is_reachable(kin, radius_m, margin_deg):
    """The paper's 14 cm circle around the hand at (50, 90) deg fits inside the joint ranges."""
    p0 = kin.position(torch.tensor([[50.0, 90.0]], dtype=torch.float64) * DEG)
    angle = torch.linspace(0, 2 * math.pi, 73, dtype=torch.float64)[:-1]
    circle = p0 + radius_m * torch.stack([angle.cos(), angle.sin()], -1)
    assert kin.reachable(circle, margin_rad=margin_deg * DEG).all()


@pytest.mark.parametrize("shape", [(3,), (4, 3)])
def test_bad_shape_raises(kin, shape):
    x = torch.zeros(shape, dtype=torch.float64)
    for call in (kin.position, kin.position_and_jacobian, kin.points, kin.inverse):
        with pytest.raises(ValueError, match=re.escape(str(shape))):
            call(x)
    with pytest.raises(ValueError, match="qd"):
        kin.velocity(torch.zeros(4, 2, dtype=torch.float64), torch.zeros(3, 2))


@pytest.mark.parametrize("margin_rad", [-0.1, 2.0])
def test_bad_margin_raises(kin, margin_rad):
    with pytest.raises(ValueError, match="margin_rad"):
        kin.reachable(torch.zeros(1, 2, dtype=torch.float64), margin_rad=margin_rad)
