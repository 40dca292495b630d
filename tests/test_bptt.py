"""Tests of the BPTT baseline: the step follows the exact gradient, episode accounting, errors."""

from __future__ import annotations

import pytest
import torch

from neuromotor.learning import BPTT, BPTTConfig
from neuromotor.networks import ExecutionInit, ExecutionRNN, OneRNN, PreparationRNN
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
    prep = PreparationRNN(generator=0, n_neurons=N, dtype=F64)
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
    ],
)
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BPTTConfig(**kwargs)
