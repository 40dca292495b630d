"""Tests of the BPTT baseline: the exact gradient, the step rule's options, accounting, errors."""

from __future__ import annotations

import pytest
import torch

from neuromotor.learning import BPTT, BPTTConfig
from neuromotor.networks import (
    ExecutionInit,
    ExecutionRNN,
    OneRNN,
    PreparationInit,
    PreparationRNN,
)
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask

F64 = torch.float64
N, E = 20, 60
# a fixed execution init that suits N = 20 (independent of ExecutionInit.default())
SMALL_EXEC = ExecutionInit(spectral_radius=0.99, b_e_bound=0.08, V_e_bound=0.4)


@pytest.fixture(scope="module")
def arm64() -> Arm:
    return Arm().double()


@pytest.fixture(scope="module")
def task64(arm64) -> CenterOutTask:
    return CenterOutTask(arm64.kinematics)


def _setup(task, arm, one_rnn: bool = False):
    prep = PreparationRNN(PreparationInit.table1(), generator=0, n_neurons=N, dtype=F64)
    exe = ExecutionRNN(SMALL_EXEC, generator=1, n_neurons=N, dtype=F64)
    net = OneRNN.from_networks(prep, exe) if one_rnn else prep
    return net, Reacher(task, net if one_rnn else exe, arm, execution_steps=E)


def _mean_loss(net, reacher, targets) -> float:
    with torch.no_grad():
        return float(reacher.loss_from_inputs(net, targets)[0].mean())


@pytest.mark.parametrize("one_rnn", [False, True])
@pytest.mark.parametrize("repeats", [1, 2])
def test_step_is_adams_first_step_on_the_exact_gradient(task64, arm64, one_rnn, repeats):
    net, reacher = _setup(task64, arm64, one_rnn)
    targets = task64.targets(dtype=F64)[[0, 2, 5]]
    per_target = reacher.loss_from_inputs(net, targets)[0]
    loss = per_target.mean()
    grads = torch.autograd.grad(loss, [net.J_p, net.B_p, net.b_p])
    before = [p.detach().clone() for p in (net.J_p, net.B_p, net.b_p)]
    lr = 1e-5
    learner = BPTT(BPTTConfig(lr=lr, eps=1e-30, repeats=repeats), net, reacher, targets)
    out = learner.step(0.0)
    assert out["episodes"] == 3 * repeats == learner.episodes_per_update
    assert out["loss"] == pytest.approx(float(loss.detach()), rel=1e-12)
    torch.testing.assert_close(out["noise_free_loss"], per_target.detach(), rtol=1e-12, atol=0)
    for p, b, g in zip((net.J_p, net.B_p, net.b_p), before, grads, strict=True):
        d = (p - b).detach()
        nz = g != 0
        # Adam's first step: -lr * sign(g) coordinate-wise (eps negligible)
        torch.testing.assert_close(d[nz], -lr * torch.sign(g[nz]), rtol=1e-6, atol=1e-15)


def test_a_few_steps_lower_the_loss(task64, arm64):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[1, 4, 6]]
    start = _mean_loss(net, reacher, targets)
    learner = BPTT(BPTTConfig(lr=3e-3), net, reacher, targets)
    for _ in range(5):
        learner.step(0.0)
    assert _mean_loss(net, reacher, targets) < 0.9 * start


def test_state_round_trip(task64, arm64):
    targets = task64.targets(dtype=F64)[[0, 3]]
    net_a, reacher = _setup(task64, arm64)
    a = BPTT(BPTTConfig(lr=1e-3), net_a, reacher, targets)
    a.step(0.0)
    state = a.state_dict()
    weights = {k: v.clone() for k, v in net_a.state_dict().items()}
    a.step(0.5)
    net_b, reacher_b = _setup(task64, arm64)
    net_b.load_state_dict(weights)
    b = BPTT(BPTTConfig(lr=1e-3), net_b, reacher_b, targets)
    b.load_state_dict(state)
    b.step(0.5)
    assert torch.equal(net_a.J_p, net_b.J_p) and torch.equal(net_a.b_p, net_b.b_p)
    with pytest.raises(ValueError, match="BPTT state"):
        b.load_state_dict({"nothing": 1})


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"lr": 0.0}, "lr"),
        ({"lr_final": -1.0}, "lr_final"),
        ({"beta2": 1.0}, "beta2"),
        ({"repeats": 0}, "repeats"),
        ({"repeats": True}, "repeats"),
        ({"max_grad_norm": 0.0}, "max_grad_norm"),
        ({"schedule": "linear"}, "schedule"),
        ({"warmup_updates": -1}, "warmup_updates"),
        ({"J_p_lr_factor": 0.0}, "J_p_lr_factor"),
        ({"error_reference_mm": -3.0}, "error_reference_mm"),
        ({"min_factor": 0.0}, "min_factor"),
        ({"divergence_ratio": 1.0}, "divergence_ratio"),
        ({"backoff": 1.0}, "backoff"),
        ({"recovery_updates": 0}, "recovery_updates"),
    ],
)
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BPTTConfig(**kwargs)


# ---------------------------------------------------------------------- the exact gradient
def test_gradient_of_the_whole_rollout_matches_central_differences(task64, arm64):
    """Autograd through preparation, execution and the plant = finite differences (float64)."""
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[1, 6]]
    params = {"J_p": net.J_p, "B_p": net.B_p, "b_p": net.b_p}

    def mean_loss() -> torch.Tensor:
        return reacher.loss_from_inputs(net, targets)[0].mean()

    grads = dict(zip(params, torch.autograd.grad(mean_loss(), list(params.values())), strict=True))
    h = 1e-6
    for name, p in params.items():
        g = grads[name].flatten()
        # the two largest components and one of median size among the nonzero ones
        nz = torch.nonzero(g).flatten()
        order = nz[torch.argsort(g[nz].abs(), descending=True)]
        for i in (order[0], order[1], order[len(order) // 2]):
            i = int(i)
            with torch.no_grad():
                w = p.view(-1)
                w0 = float(w[i])
                w[i] = w0 + h
                up = float(mean_loss())
                w[i] = w0 - h
                down = float(mean_loss())
                w[i] = w0
            fd = (up - down) / (2 * h)
            assert fd == pytest.approx(float(g[i]), rel=1e-5, abs=1e-9 * float(g.abs().max())), (
                name,
                i,
            )


# ---------------------------------------------------------------------- the step's options
def test_clipping_rescales_the_gradient_to_the_maximum_norm(task64, arm64):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[0, 4]]
    raw = torch.autograd.grad(
        reacher.loss_from_inputs(net, targets)[0].mean(), [net.J_p, net.B_p, net.b_p]
    )
    norm = float(torch.sqrt(sum((g**2).sum() for g in raw)))
    c = BPTTConfig(lr=1e-6, max_grad_norm=0.25 * norm, beta2=0.999)
    learner = BPTT(c, net, reacher, targets)
    out = learner.step(0.0)
    assert out["grad_norm"] == pytest.approx(norm, rel=1e-10)  # reported before clipping
    for p, g in zip(learner.params, raw, strict=True):
        # what Adam saw: the same direction at a quarter of the norm, and so its second moment
        torch.testing.assert_close(p.grad, 0.25 * g, rtol=1e-10, atol=0)
        v = learner.optimizer.state[p]["exp_avg_sq"]
        torch.testing.assert_close(v, (1 - c.beta2) * (0.25 * g) ** 2, rtol=1e-10, atol=0)
    # a maximum above the norm leaves the gradient alone
    net2, reacher2 = _setup(task64, arm64)
    learner2 = BPTT(BPTTConfig(lr=1e-6, max_grad_norm=2 * norm), net2, reacher2, targets)
    learner2.step(0.0)
    for p, g in zip(learner2.params, raw, strict=True):
        torch.testing.assert_close(p.grad, g, rtol=1e-10, atol=0)


@pytest.mark.parametrize(
    "config, progress, update, expected",
    [
        (BPTTConfig(lr=1e-2), 0.7, 0, 1e-2),
        (BPTTConfig(lr=1e-2, lr_final=1e-4), 0.0, 0, 1e-2),
        (BPTTConfig(lr=1e-2, lr_final=1e-4), 0.5, 0, 1e-3),
        (BPTTConfig(lr=1e-2, lr_final=1e-4), 1.0, 0, 1e-4),
        (BPTTConfig(lr=1e-2, lr_final=1e-4), 1.5, 0, 1e-4),  # clamped to the budget
        (BPTTConfig(lr=1e-2, lr_final=1e-4, schedule="cosine"), 0.5, 0, 0.5 * (1e-2 + 1e-4)),
        (BPTTConfig(lr=1e-2, lr_final=0.0 + 1e-4, schedule="cosine"), 1.0, 0, 1e-4),
        (BPTTConfig(lr=1e-2, warmup_updates=4), 0.0, 0, 0.25e-2),
        (BPTTConfig(lr=1e-2, warmup_updates=4), 0.0, 3, 1e-2),
        (BPTTConfig(lr=1e-2, warmup_updates=4), 0.0, 10, 1e-2),
    ],
)
def test_step_size_schedule(config, progress, update, expected):
    assert config.lr_at(progress, update) == pytest.approx(expected, rel=1e-12)


def test_the_step_follows_the_schedule_and_the_error(task64, arm64):
    """Adam's first step moves every coordinate by the step size: it is the step used."""
    targets = task64.targets(dtype=F64)[[2, 5]]
    cases = [
        (BPTTConfig(lr=1e-5, lr_final=1e-7, eps=1e-30), 0.5, 1e-6),
        (BPTTConfig(lr=1e-5, lr_final=1e-7, eps=1e-30, schedule="cosine"), 1.0, 1e-7),
        (BPTTConfig(lr=1e-5, eps=1e-30, J_p_lr_factor=0.1), 0.0, 1e-5),
    ]
    for config, progress, lr in cases:
        net, reacher = _setup(task64, arm64)
        before = [p.detach().clone() for p in (net.J_p, net.B_p, net.b_p)]
        out = BPTT(config, net, reacher, targets).step(progress)
        assert out["lr"] == pytest.approx(lr, rel=1e-12)
        for name, p, b in zip(
            ("J_p", "B_p", "b_p"), (net.J_p, net.B_p, net.b_p), before, strict=True
        ):
            d = (p - b).detach().abs()
            factor = config.J_p_lr_factor if name == "J_p" else 1.0
            assert float(d.max()) == pytest.approx(lr * factor, rel=1e-6)
    # the error-scaled step: lr * clip(err / reference, min_factor, 1)
    net, reacher = _setup(task64, arm64)
    with torch.no_grad():
        err = float(reacher.final_error_mm(net.final_state(task64.input(targets)), targets).mean())
    ref = 4.0 * err
    out = BPTT(BPTTConfig(lr=1e-5, error_reference_mm=ref), net, reacher, targets).step(0.0)
    assert out["lr"] == pytest.approx(1e-5 * err / ref, rel=1e-9)
    net, reacher = _setup(task64, arm64)
    c = BPTTConfig(lr=1e-5, error_reference_mm=1e3 * err, min_factor=0.05)
    assert BPTT(c, net, reacher, targets).step(0.0)["lr"] == pytest.approx(5e-7, rel=1e-12)


def test_divergence_guard_returns_to_the_best_weights(task64, arm64):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[0, 3]]

    def error() -> float:
        with torch.no_grad():
            x0 = net.final_state(task64.input(targets))
            return float(reacher.final_error_mm(x0, targets).mean())

    err0 = error()
    with torch.no_grad():  # a step that overshot: the reaches end farther away
        net.b_p.sub_(6.0)
        err1 = error()
        net.b_p.add_(6.0)
    assert err1 > 1.02 * err0
    ratio = 0.5 * (1 + err1 / err0)  # between the two
    config = BPTTConfig(lr=1e-6, divergence_ratio=ratio, backoff=0.5)
    learner = BPTT(config, net, reacher, targets)
    first = learner.step(0.0)  # the initial weights are the best so far
    assert not first["reset"]
    best = [b.clone() for b in learner.best["params"]]
    with torch.no_grad():
        net.b_p.sub_(6.0)
    out = learner.step(0.1)
    assert out["reset"] and out["step_norm"] == 0.0 and learner.resets == 1
    assert float(out["noise_free_error_mm"].mean()) == pytest.approx(err1, rel=1e-3)
    for p, b in zip(learner.params, best, strict=True):
        assert torch.equal(p.detach(), b)
    assert learner.backoff_scale == 0.5 and learner.optimizer.state == {}
    after = learner.step(0.2)  # from the best weights again, at half the step
    assert not after["reset"]
    assert after["lr"] == pytest.approx(1e-6 * 0.5 * 2 ** (1 / 50), rel=1e-12)
    # the guard's state survives a checkpoint
    state = learner.state_dict()
    net_b, reacher_b = _setup(task64, arm64)
    other = BPTT(learner.config, net_b, reacher_b, targets)
    other.load_state_dict(state)
    assert other.resets == 1 and other.backoff_scale == learner.backoff_scale
    assert all(
        torch.equal(a, b) for a, b in zip(other.best["params"], learner.best["params"], strict=True)
    )


def test_divergence_guard_can_keep_adams_second_moment(task64, arm64):
    """``reset_keeps_scale``: a reset restores the best weights and zeroes Adam's first moment
    but keeps its second moment and step count, so the next step is about a tenth of a sign
    step instead of a full one."""
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[0, 3]]
    config = BPTTConfig(lr=1e-6, divergence_ratio=1.02, backoff=0.5, reset_keeps_scale=True)
    learner = BPTT(config, net, reacher, targets)
    assert not learner.step(0.0)["reset"]
    assert not learner.step(0.0)["reset"]
    sq = {p: learner.optimizer.state[p]["exp_avg_sq"].clone() for p in learner.params}
    with torch.no_grad():
        net.b_p.sub_(6.0)
    out = learner.step(0.1)
    assert out["reset"] and learner.resets == 1 and learner.backoff_scale == 0.5
    for p in learner.params:
        st = learner.optimizer.state[p]
        assert torch.equal(st["exp_avg_sq"], sq[p]) and float(st["step"]) == 2
        assert not st["exp_avg"].any()
    after = learner.step(0.2)
    assert not after["reset"] and float(learner.optimizer.state[net.b_p]["step"]) == 3
    with pytest.raises(ValueError, match="reset_keeps_scale"):
        BPTTConfig(reset_keeps_scale=1)


def test_untuned_and_default_configurations():
    assert BPTTConfig.untuned() == BPTTConfig()  # the bare constructor is the plain step
    plain = BPTTConfig.untuned()
    assert plain.lr == 3e-3 and plain.lr_final is None and plain.max_grad_norm is None
    assert plain.divergence_ratio is None and plain.error_reference_mm is None
    assert BPTTConfig.default() != plain
    assert not BPTTConfig.default().reset_keeps_scale and not plain.reset_keeps_scale


@pytest.mark.parametrize("gradient", ["fused", "autograd"])
def test_step_follows_the_whole_loss_with_trajectory_costs(arm64, gradient):
    """With trajectory costs the step's gradient is that of eq. (32) plus the costs: its norm
    equals autograd's of the whole loss and differs from eq. (32)'s alone."""
    from neuromotor.trajectory import TrajectoryCost

    costs = TrajectoryCost(duration_s=0.04, onset_s=0.01, effort_m2=1e-4, jerk_s6=1e-12)
    task = CenterOutTask(arm64.kinematics, trajectory=costs)
    net, reacher = _setup(task, arm64)
    targets = task.targets(dtype=F64)[[0, 3, 5]]
    params = [net.J_p, net.B_p, net.b_p]
    o = reacher.outcome(net.final_state(task.input(targets)), targets)
    whole = torch.autograd.grad(o.loss.mean(), params, retain_graph=True)
    alone = torch.autograd.grad((o.loss - o.trajectory_loss).mean(), params)
    norm = lambda gs: float(torch.sqrt(sum((g**2).sum() for g in gs)))  # noqa: E731
    assert abs(norm(whole) - norm(alone)) > 0.02 * norm(whole)  # the costs matter: 8.3%
    out = BPTT(BPTTConfig(lr=1e-5, gradient=gradient), net, reacher, targets).step(0.0)
    assert out["grad_norm"] == pytest.approx(norm(whole), rel=1e-14)  # measured 0 (both)


def test_random_targets_add_reaches_and_resume(task64, arm64):
    targets = task64.targets(dtype=F64)[[0, 3]]
    cfg = BPTTConfig(lr=1e-3, random_targets=5)
    net, reacher = _setup(task64, arm64)
    a = BPTT(cfg, net, reacher, targets, torch.Generator().manual_seed(7))
    pts = a._random_targets()
    p_S = task64.start_hand(dtype=F64)
    assert pts.shape == (5, 2) and bool(((pts - p_S).norm(dim=-1) <= task64.radius_m).all())
    assert a.episodes_per_update == 7
    out = a.step(0.0)
    assert out["episodes"] == 7 and out["noise_free_error_mm"].shape == (2,)
    state = a.state_dict()
    nxt = a._random_targets()
    b = BPTT(cfg, net, reacher, targets, torch.Generator().manual_seed(99))
    b.load_state_dict(state)
    assert torch.equal(b._random_targets(), nxt)  # the generator's state is resumed
    with pytest.raises(ValueError, match="random_targets"):
        BPTTConfig(random_targets=-1)


def test_random_targets_are_uniform_on_the_disk(task64, arm64):
    """Uniform on the disk: E[r^2] = R^2 / 2 (R^2 / 3 if r itself were uniform), angles even."""
    net, reacher = _setup(task64, arm64)
    cfg = BPTTConfig(random_targets=4000)
    learner = BPTT(
        cfg, net, reacher, task64.targets(dtype=F64)[:1], torch.Generator().manual_seed(1)
    )
    d = learner._random_targets() - task64.start_hand(dtype=F64)
    r2 = (d**2).sum(-1) / task64.radius_m**2
    # standard errors 0.0046 (r^2) and 0.011 (cos, sin): bounds at about 4 of them; measured
    # 0.4966, 0.008 and -0.002
    assert float(r2.mean()) == pytest.approx(0.5, abs=0.02)
    phi = torch.atan2(d[:, 1], d[:, 0])
    assert abs(float(torch.cos(phi).mean())) < 0.045 and abs(float(torch.sin(phi).mean())) < 0.045


def test_divergence_guard_fires_just_above_its_ratio():
    from neuromotor.learning._common import DivergenceGuard

    w = torch.nn.Parameter(torch.zeros(3))
    opt = torch.optim.Adam([w], lr=0.1)
    guard = DivergenceGuard(2.5, 0.5, 10)
    assert not guard.check(torch.tensor([2.0]), [w], opt)  # the best so far: 2 mm
    with torch.no_grad():
        w.fill_(1.0)
    assert not guard.check(torch.tensor([4.99]), [w], opt)  # below 2.5 x 2 mm: kept
    assert guard.scale == 1.0 and torch.equal(w, torch.ones(3))
    assert guard.check(torch.tensor([5.01]), [w], opt)  # above it: back to the best weights
    assert guard.resets == 1 and guard.scale == 0.5 and torch.equal(w, torch.zeros(3))
    assert not guard.check(torch.tensor([3.0]), [w], opt)
    assert guard.scale == pytest.approx(0.5 * 2 ** (1 / 10))  # recovery by 1/backoff^(1/10)
