"""Thelen muscle model: OpenSim curves and equilibria, analytic properties, gradients, bad input."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch

from neuromotor.plant import curves as C
from neuromotor.plant.data import data_path, read_csv
from neuromotor.plant.muscle import (
    MUSCLE_NAMES,
    CompliantTendon,
    MuscleTable,
    RigidTendon,
    ThelenCurves,
    ThelenMuscles,
)

F64 = torch.float64
CURVE_SETS = {
    "arm26params": ThelenCurves.reduced_model(),
    "opensimdefaults": ThelenCurves.opensim_defaults(),
}


@pytest.fixture(scope="module")
def muscles() -> ThelenMuscles:
    return ThelenMuscles().to(F64)


@pytest.fixture(scope="module")
def equilibrium():
    """OpenSim's equilibrateMuscles table, as (rows, 9) arrays (rows = posture x activation)."""
    d = read_csv("thelen_static_equilibrium_9musc.csv")
    assert tuple(d["muscle"][:9]) == MUSCLE_NAMES
    return {k: v.reshape(-1, 9) for k, v in d.items() if k != "muscle"}


# --- curves against OpenSim's printCurveToCSVFile output -----------------------------------
def _grid(kind: str, c: ThelenCurves) -> np.ndarray:
    """The abscissae printCurveToCSVFile uses (the file prints them to 6 significant digits)."""
    i = np.arange(100.0)
    if kind == "FiberActiveForceLength":
        return i * 2.0 / 99.0
    if kind == "FiberPassiveForceLength":
        e0 = c.fiber_strain_at_max_isometric_force
        return 1.0 - 0.1 * e0 + i * 1.2 * e0 / 99.0
    e0 = c.tendon_strain_at_max_isometric_force  # TendonForceLength: normalized tendon length
    return 1.0 - 0.1 * e0 + i * 1.2 * e0 / 99.0


@pytest.mark.parametrize("tag", list(CURVE_SETS))
@pytest.mark.parametrize(
    "kind, x_col, y_col, dy_col, f, df",
    [
        ("FiberActiveForceLength", "lceN", "fal", "DfalDlceN",
         C.active_force_length, C.active_force_length_derivative),
        ("FiberPassiveForceLength", "lceN", "fpe", "DfpeDlceN",
         C.passive_force_length, C.passive_force_length_derivative),
        ("TendonForceLength", "ltN", "fse", "DfseDtlN",
         lambda x, c: C.tendon_force_length(x - 1.0, c),
         lambda x, c: C.tendon_force_length_derivative(x - 1.0, c)),
    ],
)  # fmt: skip
@pytest.mark.parametrize("atol, rtol_derivative", [(1e-5, 1e-5)])
def test_length_curves_match_opensim(tag, kind, x_col, y_col, dy_col, f, df, atol,
                                     rtol_derivative):  # fmt: skip
    c = CURVE_SETS[tag]
    d = read_csv(f"thelen_BIClong_{tag}_{kind}.csv")
    x = _grid(kind, c)
    np.testing.assert_allclose(x, d[x_col], rtol=1e-5)  # same abscissae, before rounding
    xt = torch.tensor(x, dtype=F64)
    np.testing.assert_allclose(f(xt, c).numpy(), d[y_col], rtol=0, atol=atol)
    np.testing.assert_allclose(df(xt, c).numpy(), d[dy_col], rtol=rtol_derivative, atol=1e-9)


@pytest.mark.parametrize("tag", list(CURVE_SETS))
@pytest.mark.parametrize("atol, rtol_derivative", [(1e-5, 1e-5)])
def test_force_velocity_matches_opensim(tag, atol, rtol_derivative):
    c = CURVE_SETS[tag]
    d = read_csv(f"thelen_BIClong_{tag}_FiberForceVelocity.csv")
    v = np.tile(-1.2 + np.arange(100.0) * 2.4 / 99.0, 10)  # 10 activations 0.1..1, fal = 1
    np.testing.assert_allclose(v, d["dlceN"], rtol=1e-5, atol=1e-6)
    a = torch.tensor(d["a"], dtype=F64)
    fv = C.force_velocity(torch.tensor(v, dtype=F64), a, c)
    np.testing.assert_allclose(fv.numpy(), d["fv"], rtol=0, atol=atol)
    # OpenSim prints 1 / (d v~ / d f_V); where f_V is clipped to 0 it is not the curve's slope
    slope = 1.0 / C.force_velocity_inverse_derivative(fv, a, c).numpy()
    live = d["fv"] > 0
    assert live.sum() > 700
    np.testing.assert_allclose(slope[live], d["DfvDdlceN"][live], rtol=rtol_derivative)


# --- analytic properties --------------------------------------------------------------------
@pytest.mark.parametrize("c", list(CURVE_SETS.values()))
def test_curve_anchor_values(c):
    one = torch.ones(1, dtype=F64)
    assert C.active_force_length(one, c).item() == 1.0
    assert C.passive_force_length(one, c).item() == 0.0
    assert C.passive_force_length(one + c.fiber_strain_at_max_isometric_force, c).item() == (
        pytest.approx(1.0, rel=1e-12)
    )
    eps0 = torch.tensor([c.tendon_strain_at_max_isometric_force], dtype=F64)
    assert C.tendon_force_length(eps0, c).item() == pytest.approx(1.0, rel=1e-12)
    assert C.tendon_force_length(-eps0, c).item() == 0.0


@pytest.mark.parametrize("c", list(CURVE_SETS.values()))
@pytest.mark.parametrize("a", [0.01, 0.2, 0.6, 1.0])
def test_force_velocity_shape_and_inverse(c, a, tol=1e-12):
    at = torch.tensor(a, dtype=F64)
    assert C.force_velocity(torch.zeros(1, dtype=F64), at, c).item() == 1.0
    v = torch.linspace(-1.5, 1.5, 3001, dtype=F64)
    fv = C.force_velocity(v, at, c)
    assert (fv.diff() >= 0).all() and fv.min() == 0.0
    live = fv > 0
    assert (fv[live].diff() > 0).all()  # strictly increasing where not clipped
    assert (C.force_velocity_inverse(fv, at, c)[live] - v[live]).abs().max() < tol
    f = torch.linspace(-0.5, 2.0 * c.flen, 2001, dtype=F64)  # includes both extrapolations
    v_of_f = C.force_velocity_inverse(f, at, c)
    assert (v_of_f.diff() > 0).all()
    back = C.force_velocity(v_of_f, at, c)
    assert (back[f >= 0] - f[f >= 0]).abs().max() < tol


def test_isometric_force_at_optimal_length(muscles):
    m = muscles
    alpha0 = torch.tensor(m.table.pennation_angle_at_optimal_rad, dtype=F64)
    l_opt, l_s, f0 = m.optimal_fiber_length_m, m.tendon_slack_length_m, m.max_isometric_force_N
    a = torch.ones(1, 9, dtype=F64)
    zero = torch.zeros(1, 9, dtype=F64)
    # rigid tendon: fibre at l_opt when l_MT = l_slack + l_opt cos(alpha0)
    out = RigidTendon().forces(m, a, zero, (l_s + l_opt * torch.cos(alpha0))[None], zero)
    torch.testing.assert_close(out.fiber_length_m[0], l_opt, rtol=1e-12, atol=0)
    torch.testing.assert_close(out.tendon_force_N[0], f0 * torch.cos(alpha0), rtol=1e-12, atol=0)
    torch.testing.assert_close(m.pennation(out.fiber_length_m)[0], alpha0, rtol=1e-10, atol=1e-12)
    # compliant tendon: stretch the tendon to carry F0 cos(alpha0) (linear region of f_T)
    c = m.curves
    strain = c.tendon_toe_strain + (torch.cos(alpha0) - 0.33) / c.tendon_linear_stiffness
    l_mt = l_opt * torch.cos(alpha0) + l_s * (1.0 + strain)
    out = CompliantTendon().forces(m, a, l_opt[None], l_mt[None], zero)
    torch.testing.assert_close(out.tendon_force_N[0], f0 * torch.cos(alpha0), rtol=1e-12, atol=0)
    assert out.fiber_velocity_mps.abs().max() < 1e-12


@pytest.mark.parametrize("u", [-0.3, 0.0, 0.005, 0.3, 0.77, 1.0, 1.4])
@pytest.mark.parametrize("a0", [0.01, 0.5, 1.0])
def test_activation_settles_to_clamped_excitation(muscles, u, a0, dt=1e-3, tol=1e-9):
    m = muscles
    a = torch.full((1, 9), a0, dtype=F64)
    ut = torch.full((1, 9), u, dtype=F64)
    for _ in range(2000):  # 2 s = 25 of the slowest time constant (tau_deact / 0.5 = 0.08 s)
        a = a + dt * m.activation_rate(ut, a)
    assert (a - min(max(u, 0.01), 1.0)).abs().max() < tol


def test_activation_rate_time_constants(muscles):
    m = muscles
    u = torch.tensor([[1.0] * 9, [0.0] * 9, [0.5] * 9], dtype=F64)
    a = torch.tensor([[0.01] * 9, [1.0] * 9, [0.5] * 9], dtype=F64)
    rate = m.activation_rate(u, a)
    torch.testing.assert_close(rate[0], torch.full((9,), 0.99 / (0.01 * 0.515), dtype=F64))
    torch.testing.assert_close(rate[1], torch.full((9,), -1.0 / (0.04 / 2.0), dtype=F64))
    assert (rate[2] == 0).all()


def test_activation_stays_bounded(muscles, dt=1e-3):
    """Explicit Euler at 1 ms stays in [a_min, 1] up to one step's undershoot of the floor."""
    m = muscles
    g = torch.Generator().manual_seed(0)
    a = 0.01 + 0.99 * torch.rand((64, 9), generator=g, dtype=F64)
    relax = torch.arange(64)[:, None] < 32  # these rows get u <= 0 and decay onto a_min
    a_min, tau_deact = m.minimum_activation, m.deactivation_time_constant_s
    lower = a_min * (1.0 - dt * (0.5 + 1.5 * a_min) / tau_deact)
    below = 0
    for _ in range(300):
        u = torch.rand((64, 9), generator=g, dtype=F64) * 1.6 - 0.3  # includes u < 0 and u > 1
        u = torch.where(relax, -u.abs(), u)
        rate = m.activation_rate(u, a)
        assert (rate[a < a_min] > 0).all()  # pulled back up after an undershoot
        a = a + dt * rate
        assert (a >= lower - 1e-15).all() and a.max() <= 1.0
        below += int((a < a_min).sum())
    assert below > 0  # the undershoot case was exercised


@pytest.mark.parametrize("h, atol", [(1e-4, 3e-5)])
def test_activation_matches_opensim_forward_simulation(muscles, h, atol):
    """u = 0 from a = 0.05 (OpenSim 4.6, RK-Merson 1e-8): a decays and stops at a_min."""
    d = read_csv("thelen_forward_sim_passive.csv")
    ref = torch.tensor(np.stack([d[f"{n}_activation"] for n in MUSCLE_NAMES], 1))
    a, out = ref[:1].clone(), [ref[:1]]
    for _ in range(len(ref) - 1):
        for _ in range(round(0.002 / h)):
            a = a + h * muscles.activation_rate(torch.zeros_like(a), a)
        out.append(a)
    assert (torch.cat(out) - ref).abs().max() < atol
    assert ref[-1].eq(0.01).all()


# measured (20 sub-steps): fibre length within 1.34e-5 m; tendon force within 4.4% of the force
# where it exceeds 5 N (BRA), and within 8.8e-4 of each muscle's F0 everywhere (DELT1, 1.07 N of
# 1219 N; below 5 N, in the toe region, TRIlat's 0.57 N is off by 0.10 N)
@pytest.mark.parametrize("substeps, atol_m, rtol, rtol_F0", [(20, 2e-5, 0.065, 1.5e-3)])
def test_compliant_fiber_matches_opensim_forward_simulation(muscles, substeps, atol_m, rtol,
                                                            rtol_F0):  # fmt: skip
    """OpenSim's passive run: l_MT(t) recovered from its (l_M, F_T), our fibre ODE re-integrated."""
    m, c = muscles, muscles.curves
    d = read_csv("thelen_forward_sim_passive.csv")
    col = lambda s: torch.tensor(np.stack([d[f"{n}_{s}"] for n in MUSCLE_NAMES], 1))  # noqa: E731
    act, l_ref, f_ref = col("activation"), col("fiber_length_m"), col("tendon_force_N")
    f = f_ref / m.max_isometric_force_N  # invert f_T (all tendons taut here)
    toe = c.tendon_toe_strain / 3.0 * torch.log1p(f * math.expm1(3.0) / 0.33)
    strain = torch.where(
        f < 0.33, toe, c.tendon_toe_strain + (f - 0.33) / c.tendon_linear_stiffness
    )
    l_mt = m.tendon_slack_length_m * (1.0 + strain) + l_ref * m.fiber_geometry(l_ref)[2]
    tendon, dt = CompliantTendon(substeps=substeps), float(d["time_s"][1] - d["time_s"][0])
    l_m = tendon.initial_fiber_length(m, act[0], l_mt[0], 0 * l_mt[0])
    lengths = [l_m]
    for i in range(len(act) - 1):
        v_mt = (l_mt[i + 1] - l_mt[i]) / dt
        l_m = tendon.advance_fiber_length(m, 0.5 * (act[i] + act[i + 1]), l_m, l_mt[i], v_mt, dt)
        lengths.append(l_m)
    lengths = torch.stack(lengths)
    assert (lengths - l_ref).abs().max() < atol_m
    force = tendon.forces(m, act, lengths, l_mt, 0 * l_mt).tendon_force_N
    err = (force - f_ref).abs()
    large = f_ref.abs() > 5.0
    assert (err[large] / f_ref.abs()[large]).max() < rtol
    assert (err / m.max_isometric_force_N).max() < rtol_F0


def test_pennation_bounds(muscles):
    m = muscles
    l_opt = m.optimal_fiber_length_m[None]
    alpha0 = torch.tensor(m.table.pennation_angle_at_optimal_rad, dtype=F64)
    torch.testing.assert_close(m.pennation(l_opt)[0], alpha0, rtol=1e-12, atol=1e-15)
    tiny = m.pennation(1e-4 * l_opt)[0]  # below l_min: capped at the maximum pennation angle
    pennate = alpha0 > 0
    torch.testing.assert_close(tiny[pennate], torch.full_like(tiny[pennate], math.acos(0.1)))
    assert (tiny[~pennate] == 0).all()


def test_rigid_fiber_velocity_is_derivative_of_length(muscles, h=1e-6):
    m = muscles
    g = torch.Generator().manual_seed(1)
    l_mt = m.tendon_slack_length_m + m.optimal_fiber_length_m * (
        0.6 + 0.8 * torch.rand((16, 9), generator=g, dtype=F64)
    )
    v_mt = torch.randn((16, 9), generator=g, dtype=F64) * 0.3
    out = RigidTendon().forces(m, torch.full_like(l_mt, 0.5), l_mt, l_mt, v_mt)
    fd = (m.rigid_fiber_length(l_mt + h * v_mt) - m.rigid_fiber_length(l_mt - h * v_mt)) / (2 * h)
    torch.testing.assert_close(out.fiber_velocity_mps, fd, rtol=1e-7, atol=1e-10)
    torch.testing.assert_close(
        RigidTendon().advance_fiber_length(m, None, None, l_mt, v_mt, 1e-3),
        m.rigid_fiber_length(l_mt + 1e-3 * v_mt),
    )


# --- compliant tendon: OpenSim equilibrium, stability -----------------------------------------
@pytest.mark.parametrize("atol_N, rtol, atol_m", [(1e-3, 1e-6, 1e-7)])
def test_static_equilibrium_matches_opensim(muscles, equilibrium, atol_N, rtol, atol_m):
    e = equilibrium
    l_mt = torch.tensor(e["mtu_length_m"])
    a = torch.tensor(e["activation"])
    tendon = CompliantTendon()
    l_m = tendon.initial_fiber_length(muscles, a, l_mt, torch.zeros_like(l_mt))
    out = tendon.forces(muscles, a, l_m, l_mt, torch.zeros_like(l_mt))
    f_ref = torch.tensor(e["tendon_force_N"])
    assert ((out.tendon_force_N - f_ref).abs() <= atol_N + rtol * f_ref).all()
    assert (l_m - torch.tensor(e["fiber_length_m"])).abs().max() <= atol_m
    torch.testing.assert_close(
        muscles.pennation(l_m), torch.tensor(e["pennation_angle_rad"]), rtol=0, atol=1e-6
    )
    assert out.fiber_velocity_mps.abs().max() < 1e-8  # forces() at the equilibrium: v_M ~ 0


@pytest.mark.parametrize("dtype, rtol", [(torch.float32, 1e-4)])
def test_float32_equilibrium(equilibrium, dtype, rtol):
    m = ThelenMuscles().to(dtype)
    l_mt = torch.tensor(equilibrium["mtu_length_m"], dtype=dtype)
    a = torch.tensor(equilibrium["activation"], dtype=dtype)
    tendon = CompliantTendon()
    l_m = tendon.initial_fiber_length(m, a, l_mt, torch.zeros_like(l_mt))
    f = tendon.forces(m, a, l_m, l_mt, torch.zeros_like(l_mt)).tendon_force_N
    assert l_m.dtype == dtype and f.dtype == dtype
    f_ref = torch.tensor(equilibrium["tendon_force_N"], dtype=dtype)
    assert ((f - f_ref).abs() <= 0.5 + rtol * f_ref).all()


@pytest.mark.parametrize("a_val", [0.01, 0.2, 1.0])
@pytest.mark.parametrize("start", [0.7, 1.3])
def test_semi_implicit_fiber_converges_at_1ms(muscles, equilibrium, a_val, start, tol=1e-4):
    m = muscles
    l_mt = torch.tensor(equilibrium["mtu_length_m"][::9])
    a = torch.full_like(l_mt, a_val)
    zero = torch.zeros_like(l_mt)
    tendon = CompliantTendon(substeps=1)
    l_eq = tendon.initial_fiber_length(m, a, l_mt, zero)
    l_m = l_eq * start
    for _ in range(300):
        l_m = tendon.advance_fiber_length(m, a, l_m, l_mt, zero, 1e-3)
        assert torch.isfinite(l_m).all()
    # slowest mode at equilibrium: |d v_M / d l_M| ~ 25 1/s, so 0.3 s leaves ~ e^-7.5
    assert ((l_m - l_eq).abs() / (l_eq * (start - 1.0)).abs()).max() < tol


@pytest.mark.parametrize("a_val", [0.1, 0.5])
@pytest.mark.parametrize("max_error, ratio_range", [(2e-3, (1.7, 2.3))])
def test_semi_implicit_is_first_order(muscles, equilibrium, a_val, max_error, ratio_range):
    """Sub-stepped linearly implicit Euler converges at order 1 to explicit Euler at 10 us."""
    m, dt = muscles, 1e-3
    l_mt0 = torch.tensor(equilibrium["mtu_length_m"][::27])
    a = torch.full_like(l_mt0, a_val)
    v_mt = torch.full_like(l_mt0, 0.05)  # the path lengthens during the 10 ms
    l_start = CompliantTendon().initial_fiber_length(m, a, l_mt0, 0 * l_mt0) * 1.05

    def run(tendon):
        l_m = l_start
        for i in range(10):
            l_m = tendon.advance_fiber_length(m, a, l_m, l_mt0 + v_mt * dt * i, v_mt, dt)
        return l_m

    ref = run(CompliantTendon(substeps=100, semi_implicit=False))
    errors = [
        ((run(CompliantTendon(substeps=k)) - ref).abs() / m.optimal_fiber_length_m).max()
        for k in (1, 2, 4)
    ]
    assert errors[0] < max_error
    for coarse, fine in zip(errors[:-1], errors[1:], strict=True):
        assert ratio_range[0] < coarse / fine < ratio_range[1]


# --- gradients ------------------------------------------------------------------------------
def _state(muscles, equilibrium, batch=2):
    l_mt = torch.tensor(equilibrium["mtu_length_m"][10 : 10 + batch])
    a = torch.tensor([[0.35], [0.7]], dtype=F64).expand(batch, 9).clone()
    l_m = CompliantTendon().initial_fiber_length(muscles, a, l_mt, 0 * l_mt) * 1.02
    v_mt = torch.tensor([[0.05], [-0.08]], dtype=F64).expand(batch, 9).clone()
    return a, l_m, l_mt, v_mt


def test_gradcheck_rigid(muscles, equilibrium):
    a, l_m, l_mt, v_mt = _state(muscles, equilibrium)
    fn = lambda a, l_mt, v_mt: RigidTendon().forces(muscles, a, l_m, l_mt, v_mt).tendon_force_N  # noqa: E731
    inputs = tuple(x.clone().requires_grad_() for x in (a, l_mt, v_mt))
    assert torch.autograd.gradcheck(fn, inputs)


def test_gradcheck_compliant(muscles, equilibrium):
    a, l_m, l_mt, v_mt = _state(muscles, equilibrium)
    t = CompliantTendon()

    def fn(a, l_m, l_mt):
        out = t.forces(muscles, a, l_m, l_mt, v_mt)
        return out.tendon_force_N, out.fiber_velocity_mps

    inputs = tuple(x.clone().requires_grad_() for x in (a, l_m, l_mt))
    assert torch.autograd.gradcheck(fn, inputs)
    step = lambda a, l_m, l_mt: t.advance_fiber_length(muscles, a, l_m, l_mt, v_mt, 1e-3)  # noqa: E731
    assert torch.autograd.gradcheck(step, inputs)
    eq = lambda a, l_mt: t.initial_fiber_length(muscles, a, l_mt, v_mt)  # noqa: E731
    assert torch.autograd.gradcheck(eq, (inputs[0], inputs[2]))


@pytest.mark.parametrize("tendon", [RigidTendon(), CompliantTendon()])
def test_gradients_finite_at_extremes(muscles, tendon):
    m = muscles
    l_s, l_opt = m.tendon_slack_length_m, m.optimal_fiber_length_m
    a = torch.tensor([[0.0], [1.0], [-1.0], [2.0]], dtype=F64).expand(4, 9).clone()
    l_mt = torch.stack([l_s * 0.5, l_s + 3 * l_opt, l_s + 1e-5 * l_opt, l_s + l_opt])
    l_m = torch.stack([1e-6 * l_opt, 3 * l_opt, l_opt, 0.2 * l_opt])
    v_mt = torch.tensor([[-5.0], [5.0], [0.0], [-0.5]], dtype=F64).expand(4, 9).clone()
    inputs = [x.clone().requires_grad_() for x in (a, l_m, l_mt, v_mt)]
    out = tendon.forces(m, *inputs)
    total = (out.tendon_force_N + out.fiber_velocity_mps).sum()
    if tendon.has_state:
        total = total + tendon.advance_fiber_length(m, *inputs, 1e-3).sum()
    grads = torch.autograd.grad(total, inputs, allow_unused=True)
    assert torch.isfinite(out.tendon_force_N).all() and torch.isfinite(out.fiber_velocity_mps).all()
    assert all(g is None or torch.isfinite(g).all() for g in grads)


# --- tables and bad input ---------------------------------------------------------------------
def test_mobl41_table_matches_reduced_osim():
    table = MuscleTable.mobl41()
    assert table.names == MUSCLE_NAMES
    with data_path("mobl41_2dof_9musc_thelen.osim").open("r") as fh:
        osim = {m.get("name"): m for m in ET.parse(fh).getroot().iter("Thelen2003Muscle")}
    pairs = {
        "max_isometric_force_N": "max_isometric_force",
        "optimal_fiber_length_m": "optimal_fiber_length",
        "tendon_slack_length_m": "tendon_slack_length",
        "pennation_angle_at_optimal_rad": "pennation_angle_at_optimal",
        "max_contraction_velocity_lopt_per_s": "max_contraction_velocity",
        "activation_time_constant_s": "activation_time_constant",
        "deactivation_time_constant_s": "deactivation_time_constant",
        "minimum_activation": "minimum_activation",
    }
    for field, tag in pairs.items():
        expected = [float(osim[m].findtext(tag)) for m in MUSCLE_NAMES]
        np.testing.assert_allclose(getattr(table, field), expected, rtol=1e-12)
    c = ThelenCurves.reduced_model()
    for m in MUSCLE_NAMES:  # the shared curve constants are the reduced model's
        tags = ("FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive", "Af")
        got = [float(osim[m].findtext(t)) for t in (*tags, "Flen")]
        assert got == [c.tendon_strain_at_max_isometric_force,
                       c.fiber_strain_at_max_isometric_force, c.kshape_active,
                       c.kshape_passive, c.af, c.flen]  # fmt: skip


def test_muscle_subset(muscles):
    sub = ThelenMuscles(MuscleTable.mobl41(("BRA", "BIClong"))).to(F64)
    assert sub.names == ("BRA", "BIClong") and sub.n_muscles == 2
    idx = [MUSCLE_NAMES.index("BRA"), MUSCLE_NAMES.index("BIClong")]
    torch.testing.assert_close(sub.max_isometric_force_N, muscles.max_isometric_force_N[idx])
    l_mt = sub.tendon_slack_length_m[None] + sub.optimal_fiber_length_m[None]
    f = RigidTendon().forces(sub, torch.ones(3, 2, dtype=F64), l_mt, l_mt.expand(3, 2), 0 * l_mt)
    assert f.tendon_force_N.shape == (3, 2)


@pytest.mark.parametrize("tendon", [RigidTendon(), CompliantTendon()])
def test_float32_inputs_give_float32(muscles, equilibrium, tendon):
    assert muscles.max_isometric_force_N.dtype == F64  # constants stored in float64
    a, l_m, l_mt, v_mt = _state(muscles, equilibrium)
    ref = tendon.forces(muscles, a, l_m, l_mt, v_mt)
    out = tendon.forces(muscles, a.float(), l_m.float(), l_mt.float(), v_mt.float())
    for name in ("tendon_force_N", "fiber_length_m", "fiber_velocity_mps"):
        assert getattr(out, name).dtype == torch.float32
    torch.testing.assert_close(
        out.tendon_force_N.double(), ref.tendon_force_N, rtol=1e-3, atol=1e-2
    )
    rate = muscles.activation_rate(a.float(), a.float() * 0.5)
    assert rate.dtype == torch.float32


def test_unknown_muscle_name():
    with pytest.raises(ValueError, match=r"unknown muscle name.*'FOO'.*allowed.*DELT1"):
        MuscleTable.mobl41(("BIClong", "FOO"))


@pytest.mark.parametrize(
    "field, value",
    [
        ("tendon_strain_at_max_isometric_force", 0.0),
        ("fiber_strain_at_max_isometric_force", -0.6),
        ("kshape_active", float("nan")),
        ("kshape_passive", 0.0),
        ("af", -1.0),
        ("flen", 1.0),
        ("fv_linear_extrapolation_threshold", 0.5),
        ("fv_linear_extrapolation_threshold", 1.0),
        ("maximum_pennation_angle_rad", 2.0),
    ],
)
def test_invalid_curve_constants(field, value):
    with pytest.raises(ValueError, match=field):
        ThelenCurves(**{field: value})


@pytest.mark.parametrize(
    "field, value",
    [("max_isometric_force_N", -1.0), ("pennation_angle_at_optimal_rad", 1.6),
     ("minimum_activation", 0.0), ("activation_time_constant_s", 0.0)],
)  # fmt: skip
def test_invalid_table_values(field, value):
    table = MuscleTable.mobl41(("BIClong",))
    kwargs = {f: getattr(table, f) for f in table.__dataclass_fields__}
    kwargs[field] = (value,)
    with pytest.raises(ValueError, match=rf"{field} of BIClong is"):
        MuscleTable(**kwargs)


@pytest.mark.parametrize(
    "kwargs", [{"substeps": 0}, {"substeps": 1.5}, {"equilibrium_iterations": 0},
               {"semi_implicit": 1}]
)  # fmt: skip
def test_invalid_compliant_options(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        CompliantTendon(**kwargs)


def test_muscle_code_is_layout_agnostic_given_its_constants():
    # the batch-last step (plant/_batch_last.py) relies on this: with (n, 1) constants the same
    # code runs on (n, batch) tensors and gives the (batch, n) numbers, transposed
    from neuromotor.plant.muscle import MuscleConstants

    class BatchLast(ThelenMuscles):
        def constants(self, like):
            return MuscleConstants(*(c.unsqueeze(-1) for c in super().constants(like)))

    first, last = ThelenMuscles().to(F64), BatchLast().to(F64)
    g = torch.Generator().manual_seed(4)
    k = first.constants(torch.zeros(1, dtype=F64))
    L = k.tendon_slack_length_m + k.optimal_fiber_length_m * (
        0.7 + 0.6 * torch.rand(5, 9, generator=g, dtype=F64)
    )
    v = 0.3 * torch.randn(5, 9, generator=g, dtype=F64)
    a = torch.rand(5, 9, generator=g, dtype=F64)
    u = torch.rand(5, 9, generator=g, dtype=F64)
    ref = RigidTendon().forces(first, a, None, L, v)
    got = RigidTendon().forces(last, a.T, None, L.T, v.T)
    for name in ("tendon_force_N", "fiber_length_m", "fiber_velocity_mps"):
        torch.testing.assert_close(getattr(got, name).T, getattr(ref, name), rtol=1e-14, atol=0)
    torch.testing.assert_close(
        last.activation_rate(u.T, a.T).T, first.activation_rate(u, a), rtol=1e-14, atol=0
    )
