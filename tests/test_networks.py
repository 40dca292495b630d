"""Tests of the preparation/execution RNNs: Tables I-II statistics, eqs. (7)-(12) by hand."""

from __future__ import annotations

import math

import pytest
import torch

from neuromotor.networks import (
    EXECUTION_STEPS,
    PREPARATION_STEPS,
    ExecutionInit,
    ExecutionRNN,
    OneRNN,
    PreparationInit,
    PreparationRNN,
    spectral_radius,
)

N = 200
F64 = torch.float64
Z = 5.0  # statistical tolerances in standard errors


def _zero_fraction_ok(t: torch.Tensor, p0: float) -> tuple[float, float]:
    n = t.numel()
    frac = float((t == 0).sum()) / n
    return frac, Z * math.sqrt(p0 * (1 - p0) / n)


@pytest.fixture(scope="module")
def prep() -> PreparationRNN:
    """Table I as written (the distribution tests below check its bounds)."""
    return PreparationRNN(PreparationInit.table1(), generator=123, dtype=torch.float64)


def test_bare_constructors_take_the_library_defaults():
    """``PreparationRNN()``/``ExecutionRNN()``/``OneRNN()`` draw what training draws."""
    from neuromotor.training import TrainingConfig, build

    p = PreparationRNN(generator=5)
    assert p.init == PreparationInit.default() != PreparationInit.table1()
    assert PreparationInit() == PreparationInit.table1()  # field defaults: Table I
    assert float(p.b_p.detach().abs().max()) <= PreparationInit.default().b_p_bound
    e = ExecutionRNN(generator=5)
    assert e.init == ExecutionInit.default() != ExecutionInit.table2()
    assert ExecutionInit() == ExecutionInit.table2()  # field defaults: Table II (radius 0.95)
    one = OneRNN(generator=5)
    assert one.prep_init == PreparationInit.default()
    assert one.exec_init == ExecutionInit.default()
    config = TrainingConfig.make(compile_plant=False)
    assert config.prep_init == p.init and config.exec_init == e.init
    s = build(config)
    assert torch.equal(ExecutionRNN(generator=config.seed).J_e, s.exec_net.J_e)


@pytest.fixture(scope="module", params=["table2", "default"])
def execution(request) -> ExecutionRNN:
    init = getattr(ExecutionInit, request.param)()
    return ExecutionRNN(init, generator=7, dtype=torch.float64)


@pytest.mark.parametrize("name", ["J_p", "B_p", "b_p"])
def test_preparation_zero_fraction(prep, name):
    frac, tol = _zero_fraction_ok(getattr(prep, name).detach(), 0.3)
    assert abs(frac - 0.3) < tol


@pytest.mark.parametrize("name, bound", [("B_p", 0.1), ("b_p", 0.6)])
def test_preparation_uniform_entries(prep, name, bound):
    v = getattr(prep, name).detach().flatten()
    v = v[v != 0]
    assert v.abs().max() <= bound
    # U(-a, a): mean 0, variance a^2 / 3; standard errors a / sqrt(3 n) and a^2 sqrt(4/45 / n)
    n = v.numel()
    assert abs(float(v.mean())) < Z * bound / math.sqrt(3 * n)
    assert abs(float(v.var()) - bound**2 / 3) < Z * bound**2 * math.sqrt(4 / 45 / n)
    assert float(v.abs().max()) > 0.9 * bound  # the range is used


def test_preparation_normal_entries(prep):
    v = prep.J_p.detach().flatten()
    v = v[v != 0]
    n = v.numel()
    assert abs(float(v.mean())) < Z * 0.1 / math.sqrt(n)
    assert abs(float(v.std()) - 0.1) < Z * 0.1 / math.sqrt(2 * n)


@pytest.mark.parametrize("name", ["J_e", "b_e", "V_e"])
def test_execution_zero_fraction(execution, name):
    if name == "b_e" and execution.init.rest_excitation is not None:
        pytest.skip("b_e is set by the resting point (ExecutionInit.rest_excitation), not drawn")
    frac, tol = _zero_fraction_ok(getattr(execution, name), execution.init.p0)
    assert abs(frac - execution.init.p0) < tol


@pytest.mark.parametrize("name, field", [("b_e", "b_e_bound"), ("V_e", "V_e_bound")])
def test_execution_uniform_entries(execution, name, field):
    if name == "b_e" and execution.init.rest_excitation is not None:
        pytest.skip("b_e is set by the resting point (ExecutionInit.rest_excitation), not drawn")
    bound = getattr(execution.init, field)
    v = getattr(execution, name).flatten()
    v = v[v != 0]
    assert float(v.abs().max()) <= bound
    n = v.numel()
    assert abs(float(v.var()) - bound**2 / 3) < Z * bound**2 * math.sqrt(4 / 45 / n)


def test_execution_spectral_radius(execution):
    rho = spectral_radius(execution.J_e)
    assert rho < 1.0
    assert rho == pytest.approx(execution.init.spectral_radius, abs=1e-9)
    # before the rescaling: circular law, radius ~ std sqrt((1 - p0) N) = 1.18 > 1
    raw = execution.raw_spectral_radius
    assert raw == pytest.approx(0.1 * math.sqrt(0.7 * N), rel=0.1)
    # the nonzero off-diagonal entries are N(0, 0.1^2) times one scale c: J_e = k I + c W
    # (k = self_coupling, 0 for Table II, where c = spectral_radius / raw)
    J = execution.J_e
    off = J[~torch.eye(N, dtype=torch.bool)]
    off = off[off != 0]
    k = execution.init.self_coupling
    diag = torch.diagonal(J)
    # J_e - k I = c W exactly, so c = rho(J_e - k I) / rho(W)
    c = spectral_radius(J - k * torch.eye(N, dtype=J.dtype)) / raw
    if k == 0:
        assert c == pytest.approx(execution.init.spectral_radius / raw, rel=1e-9)
    else:  # the diagonal is k + c W_ii: the nonzero W_ii follow the same N(0, 0.1^2)
        w = (diag[diag != k] - k) / c
        assert abs(float(w.std()) - 0.1) < Z * 0.1 / math.sqrt(2 * w.numel())
    v = off / c
    assert abs(float(v.std()) - 0.1) < Z * 0.1 / math.sqrt(2 * v.numel())


def test_execution_inits():
    t2, d = ExecutionInit.table2(), ExecutionInit.default()
    assert (t2.b_e_bound, t2.V_e_bound, t2.J_e_std, t2.p0) == (0.8, 0.2, 0.1, 0.3)
    assert t2.self_coupling == 0 and t2.rest_excitation is None
    # the chosen default (docs/execution_network.md): Table II's draws, J_e = 0.8 I + c W at
    # spectral radius 0.99, and b_e set so the network rests at excitation 0.2
    assert (d.J_e_std, d.V_e_bound, d.p0) == (0.1, 0.2, 0.3)
    assert (d.self_coupling, d.rest_excitation, d.spectral_radius) == (0.8, 0.2, 0.99)


@pytest.mark.parametrize(
    "cls, kwargs",
    [(PreparationRNN, {}), (ExecutionRNN, {}), (OneRNN, {})],
)
def test_determinism(cls, kwargs):
    a = cls(generator=5, **kwargs).state_dict()
    b = cls(generator=torch.Generator().manual_seed(5), **kwargs).state_dict()
    c = cls(generator=6, **kwargs).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_parameters_and_buffers(prep):
    assert {n for n, _ in prep.named_parameters()} == {"J_p", "B_p", "b_p"}
    e = ExecutionRNN(generator=0)
    assert list(e.parameters()) == []
    assert {n for n, _ in e.named_buffers()} == {"J_e", "b_e", "V_e"}
    one = OneRNN(generator=0)
    assert {n for n, _ in one.named_parameters()} == {"J_p", "B_p", "b_p"}
    assert {n for n, _ in one.named_buffers()} == {"V_e"}


def test_shapes(prep):
    u = torch.randn(3, 2, dtype=torch.float64)
    x = prep(u)
    assert x.shape == (PREPARATION_STEPS + 1, 3, N)
    assert torch.equal(x[0], torch.zeros(3, N, dtype=torch.float64))
    assert torch.allclose(prep.final_state(u), x[-1], atol=0, rtol=0)
    e = ExecutionRNN(generator=0, dtype=torch.float64)
    x_e, z = e(x[-1])
    assert x_e.shape == (EXECUTION_STEPS + 1, 3, N)
    assert z.shape == (EXECUTION_STEPS, 3, 9)
    assert torch.equal(x_e[0], x[-1])
    assert torch.equal(e.excitations(x[-1]), z)
    assert torch.equal(z[0], e.readout(x[-1]))
    assert float(z.detach().min()) >= 0 and float(z.detach().max()) <= 1


def _tiny(noise_in_drive: bool) -> PreparationRNN:
    net = PreparationRNN(
        generator=0, n_neurons=2, noise_in_drive=noise_in_drive, dtype=torch.float64
    )
    with torch.no_grad():
        net.J_p.copy_(torch.tensor([[0.5, -1.0], [2.0, 0.0]], dtype=torch.float64))
        net.B_p.copy_(torch.tensor([[1.0, 0.0], [0.0, -2.0]], dtype=torch.float64))
        net.b_p.copy_(torch.tensor([0.1, 0.2], dtype=torch.float64))
    return net


@pytest.mark.parametrize("noise_in_drive", [True, False])
def test_eq7_two_steps_by_hand(noise_in_drive):
    net = _tiny(noise_in_drive)
    u = torch.tensor([[1.0, 0.5]], dtype=torch.float64)
    g = torch.tensor([[[0.3, -0.4]], [[0.0, 0.0]]], dtype=torch.float64)
    x = net(u, noise=g)
    a = 0.1
    # Step 1 from x = 0: drive B u + b = (1.1, -0.8).
    if noise_in_drive:
        x1 = [a * (1.1 + 0.3), a * (-0.8 - 0.4)]
    else:
        x1 = [a * 1.1 + 0.3, a * -0.8 - 0.4]
    # Step 2 (no noise): x2 = 0.9 x1 + 0.1 (J tanh(x1) + B u + b).
    r = [math.tanh(v) for v in x1]
    x2 = [
        0.9 * x1[0] + a * (0.5 * r[0] - 1.0 * r[1] + 1.1),
        0.9 * x1[1] + a * (2.0 * r[0] - 0.8),
    ]
    assert x.shape == (3, 1, 2)
    assert x[1, 0].tolist() == pytest.approx(x1, abs=1e-14)
    assert x[2, 0].tolist() == pytest.approx(x2, abs=1e-14)
    assert net.noise_gain == (a if noise_in_drive else 1.0)


def test_eq9_11_one_step_by_hand():
    e = ExecutionRNN(
        ExecutionInit.table2(), generator=0, n_neurons=2, n_outputs=2, dtype=torch.float64
    )
    e.J_e.copy_(torch.tensor([[0.0, 0.5], [-0.5, 0.0]], dtype=torch.float64))
    e.b_e.copy_(torch.tensor([0.2, 0.0], dtype=torch.float64))
    e.V_e.copy_(torch.tensor([[1.0, 1.0], [-3.0, 0.0]], dtype=torch.float64))
    x0 = torch.tensor([[1.0, -0.5]], dtype=torch.float64)
    x_e, z = e(x0, steps=1)
    r = [math.tanh(1.0), math.tanh(-0.5)]
    x1 = [0.9 * 1.0 + 0.1 * (0.5 * r[1] + 0.2), 0.9 * -0.5 + 0.1 * (-0.5 * r[0])]
    assert x_e[1, 0].tolist() == pytest.approx(x1, abs=1e-14)
    # z = clip(V tanh(x0), 0, 1): row 1 is 0.7616 - 0.4621, row 2 is -2.28 -> 0
    assert z[0, 0].tolist() == pytest.approx([r[0] + r[1], 0.0], abs=1e-14)


def test_preparation_is_differentiable(prep):
    u = torch.randn(2, 2, dtype=torch.float64)
    prep.final_state(u, steps=5).sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in prep.parameters())
    prep.zero_grad()


def test_one_rnn_shares_weights_and_matches_pair():
    p = PreparationRNN(generator=1)
    e = ExecutionRNN(generator=2)
    one = OneRNN.from_networks(p, e)
    u = torch.randn(4, 2)
    # execution stage = the execution network it was copied from
    x0 = p.final_state(u)
    assert torch.equal(one.excitations(x0), e.excitations(x0))
    # preparation stage uses the shared J_p, b_p (not the preparation network's)
    expected = PreparationRNN(generator=1)
    with torch.no_grad():
        expected.J_p.copy_(e.J_e)
        expected.b_p.copy_(e.b_e)
    assert torch.equal(one.final_state(u), expected.final_state(u))
    # updating J_p changes the execution stage too (J = J_p = J_e)
    with torch.no_grad():
        one.J_p.mul_(0.5)
    assert not torch.equal(one.excitations(x0), e.excitations(x0))
    assert spectral_radius(OneRNN(generator=3).J_p) == pytest.approx(0.99, abs=1e-6)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda p, e: p(torch.zeros(4, 3)), r"u must have shape \(batch, 2\), got \(4, 3\)"),
        (lambda p, e: p(torch.zeros(2)), r"got \(2,\)"),
        (lambda p, e: p(torch.zeros(4, 2, dtype=torch.float64)), "dtype"),
        (
            lambda p, e: p(torch.zeros(4, 2), noise=torch.zeros(10, 3, 200)),
            r"noise must have shape \(batch, 4, 200\), got \(10, 3, 200\)",
        ),
        (lambda p, e: p(torch.zeros(4, 2), noise=torch.zeros(10, 4, 200), steps=11), "steps"),
        (lambda p, e: p(torch.zeros(4, 2), steps=0), "steps"),
        (lambda p, e: e(torch.zeros(4, 199)), r"x0 must have shape \(batch, 200\)"),
        (lambda p, e: e(torch.zeros(4, 200), steps=1.5), "steps"),
        (lambda p, e: e(torch.zeros(4, 200).tolist()), "tensor"),
    ],
)
def test_bad_inputs(call, match):
    p, e = PreparationRNN(generator=0), ExecutionRNN(generator=0)
    with pytest.raises(ValueError, match=match):
        call(p, e)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: PreparationInit(p0=1.0), "p0"),
        (lambda: PreparationInit(J_p_std=0.0), "J_p_std"),
        (lambda: ExecutionInit(spectral_radius=1.0), "spectral_radius"),
        (lambda: ExecutionInit(b_e_bound=-1.0), "b_e_bound"),
        (lambda: PreparationRNN(generator="seed"), "generator"),
        (lambda: PreparationRNN(generator=0, n_neurons=0), "n_neurons"),
        (lambda: ExecutionRNN(generator=0, dt_s=0.02), "dt_s"),
    ],
)
def test_bad_configuration(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("noise_in_drive, sigma", [(True, 1e-3), (False, 1e-4)])
def test_eligibility_scaling_of_node_perturbation(noise_in_drive, sigma):
    """E[(R - R0) sum_t gamma_t r_{t-1}^T] = sigma^2 dR/dJ_p (drive) or sigma^2/alpha dR/dJ_p."""
    net = PreparationRNN(generator=0, n_neurons=20, noise_in_drive=noise_in_drive, dtype=F64)
    u = torch.tensor([[0.6, -0.8]], dtype=F64)
    goal = torch.linspace(-1, 1, 20, dtype=F64)

    def reward(x):
        return -((x - goal) ** 2).sum(-1)

    r0 = reward(net.final_state(u, steps=20))
    (grad,) = torch.autograd.grad(r0.sum(), net.J_p)
    k = 40000
    noise = sigma * torch.randn(20, k, 20, generator=torch.Generator().manual_seed(1), dtype=F64)
    with torch.no_grad():
        x = net(u.expand(k, 2), noise=noise)
        e = torch.einsum("tki,tkj->kij", noise, torch.tanh(x[:-1]))  # eq. (13)
        estimate = ((reward(x[-1]) - r0).view(k, 1, 1) * e).mean(0)
    scale = sigma**2 if noise_in_drive else sigma**2 / net.alpha
    cos = torch.nn.functional.cosine_similarity(estimate.flatten(), grad.flatten(), dim=0)
    assert float(cos) > 0.99
    ratio = float((estimate * grad).sum() / (grad * grad).sum()) / scale
    assert ratio == pytest.approx(1.0, abs=0.05)
