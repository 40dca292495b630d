"""Tests of perturbation in the potent subspace of x_e(0): the basis, the preparation's adjoint,
the estimators against the exact projected gradient, accounting, resume and errors."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from neuromotor.analysis.gramian import execution_system_matrix, observability_gramian
from neuromotor.learning import NodePerturbation, NodePerturbationConfig
from neuromotor.learning import node_perturbation as np_module
from neuromotor.learning.subspace import (
    SubspaceConfig,
    SubspacePerturbation,
    _prepare_linear,
    _vjp,
    gramian_basis,
)
from neuromotor.networks import ExecutionInit, ExecutionRNN, OneRNN, PreparationInit, PreparationRNN
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask
from neuromotor.training import TrainingConfig

F64 = torch.float64
N, E = 20, 60
SMALL_EXEC = ExecutionInit(spectral_radius=0.99, b_e_bound=0.08, V_e_bound=0.4)


@pytest.fixture(scope="module")
def arm64() -> Arm:
    return Arm().double()


@pytest.fixture(scope="module")
def task64(arm64) -> CenterOutTask:
    return CenterOutTask(arm64.kinematics)


def _setup(task, arm):
    prep = PreparationRNN(PreparationInit.table1(), generator=0, n_neurons=N, dtype=F64)
    exe = ExecutionRNN(SMALL_EXEC, generator=1, n_neurons=N, dtype=F64)
    return prep, Reacher(task, exe, arm, execution_steps=E)


def _exact_projected(net, reacher, targets, U):
    """The exact ``dL/dW`` of the mean loss with dL/dx_e(0) projected on U (autograd)."""
    u = reacher.task.input(targets)
    x = net.final_state(u)
    xl = x.detach().requires_grad_(True)
    (g_x,) = torch.autograd.grad(reacher.outcome(xl, targets).loss.mean(), xl)
    proj = g_x @ U @ U.T
    return torch.autograd.grad(x, [net.J_p, net.B_p, net.b_p], proj), g_x


def _cos(a, b) -> float:
    a = torch.cat([t.reshape(-1) for t in a])
    b = torch.cat([t.reshape(-1) for t in b])
    return float(a @ b / (a.norm() * b.norm()))


def test_gramian_basis_is_the_top_eigenvectors_of_eq_38():
    exe = ExecutionRNN(SMALL_EXEC, generator=1, n_neurons=N, dtype=F64)
    U = gramian_basis(exe, 5)
    Q = observability_gramian(execution_system_matrix(exe.J_e, exe.tau_s), exe.V_e)
    w = torch.linalg.eigvalsh(Q).flip(0)
    assert torch.allclose(U.T @ U, torch.eye(5, dtype=F64), atol=1e-10)
    # Q u_i = lambda_i u_i with the five largest eigenvalues, in descending order
    rayleigh = torch.einsum("ni,nm,mi->i", U, Q, U)
    assert torch.allclose(rayleigh, w[:5], rtol=1e-8)
    assert torch.allclose(Q @ U, U * rayleigh, atol=1e-8 * float(w[0]))


def test_preparation_adjoint_equals_autograd(task64, arm64):
    net, _ = _setup(task64, arm64)
    u = task64.input(task64.targets(dtype=F64)[:3])
    x, rates = _prepare_linear(net, u, 101)
    assert torch.allclose(x, net.final_state(u), atol=1e-12)
    lam = torch.randn(x.shape, generator=torch.Generator().manual_seed(3), dtype=F64)
    want = torch.autograd.grad(net.final_state(u), [net.J_p, net.B_p, net.b_p], lam)
    got = _vjp(net, u, rates, lam)
    for g, w in zip(got, want, strict=True):
        assert torch.allclose(g, w, rtol=1e-10, atol=1e-12)


def _rel(a, b) -> float:
    a = torch.cat([t.reshape(-1) for t in a])
    b = torch.cat([t.reshape(-1) for t in b])
    return float((a - b).norm() / b.norm())


# relative error measured at h = 1e-5 (float64): central 3.0e-10, one-sided 8.5e-6. From h = 1e-4
# up both sit near 1e-2: the probes then cross the kinks of the excitations' clip at 0 and 1.
@pytest.mark.parametrize(("estimator", "bound"), [("coordinate", 1e-9), ("forward", 2e-5)])
def test_difference_estimators_give_the_projected_gradient(task64, arm64, estimator, bound):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[0, 3, 6]]
    cfg = SubspaceConfig(k=4, estimator=estimator, h=1e-5, h_reference_mm=None)
    learner = SubspacePerturbation(cfg, net, reacher, targets, torch.Generator().manual_seed(0))
    p = learner.probe()
    got = learner.gradient_estimate(p)
    want, _ = _exact_projected(net, reacher, targets, learner.U)
    assert _rel(got, want) < bound
    assert p["loss_plus"].shape == (3, 4)
    assert (p["loss_minus"] is None) == (estimator == "forward")


def test_reward_estimator_is_unbiased_for_the_projected_gradient(task64, arm64):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[1]]
    cfg = SubspaceConfig(k=4, estimator="reward", pairs=2000, h=1e-3, h_reference_mm=None)
    learner = SubspacePerturbation(cfg, net, reacher, targets, torch.Generator().manual_seed(0))
    got = learner.gradient_estimate(learner.probe())
    want, _ = _exact_projected(net, reacher, targets, learner.U)
    # the mean of 2000 pairs of z z^T over k = 4 dimensions: measured cosine 0.9996
    assert _cos(got, want) > 0.995


def test_full_rank_identity_basis_gives_the_whole_gradient(task64, arm64):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[2]]
    cfg = SubspaceConfig(k=N, basis="identity", estimator="coordinate", h=1e-5, h_reference_mm=None)
    learner = SubspacePerturbation(cfg, net, reacher, targets, torch.Generator().manual_seed(0))
    got = learner.gradient_estimate(learner.probe())
    u = task64.input(targets)
    loss = reacher.loss_from_inputs(net, targets)[0].mean()
    want = torch.autograd.grad(loss, [net.J_p, net.B_p, net.b_p])
    assert _rel(got, want) < 1e-9  # measured 3e-10 for k = 4 at this h
    assert u.shape == (1, 2)


def test_step_accounts_episodes_and_lowers_the_loss(task64, arm64):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[0, 4]]
    cfg = SubspaceConfig(k=3, estimator="coordinate", h=1e-3)
    learner = SubspacePerturbation(cfg, net, reacher, targets, torch.Generator().manual_seed(0))
    first = learner.step(0.0)
    assert first["episodes"] == learner.episodes_per_update == 2 * (2 * 3 + 1)
    assert first["noise_free_error_mm"].shape == (2,)
    assert first["step_norm"] > 0 and not first["reset"]
    for _ in range(5):
        last = learner.step(0.0)
    assert float(last["noise_free_loss"].mean()) < float(first["noise_free_loss"].mean())


def test_resume_gives_the_same_run(task64, arm64):
    cfg = SubspaceConfig(k=3, estimator="reward", pairs=2, basis="random", h=1e-3)
    targets = task64.targets(dtype=F64)[[0, 5]]

    def learner():
        net, reacher = _setup(task64, arm64)
        gen = torch.Generator().manual_seed(4)
        return net, SubspacePerturbation(cfg, net, reacher, targets, gen)

    net_a, a = learner()
    for _ in range(3):
        a.step(0.0)
    net_b, b = learner()
    for _ in range(2):
        b.step(0.0)
    state = b.state_dict()
    weights = {k: v.clone() for k, v in net_b.state_dict().items()}
    net_c, c = learner()
    net_c.load_state_dict(weights)
    c.load_state_dict(state)
    c.step(0.0)
    for p, q in zip(net_a.parameters(), net_c.parameters(), strict=True):
        assert torch.equal(p, q)


def test_bad_configurations_are_refused(task64, arm64):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[:2]
    gen = torch.Generator()
    for bad, msg in [
        ({"k": 0}, "k must be"),
        ({"estimator": "newton"}, "estimator must be one of"),
        ({"basis": "pca"}, "basis must be one of"),
        ({"h": -1.0}, "h must be"),
        ({"pairs": 0}, "pairs must be"),
    ]:
        with pytest.raises(ValueError, match=msg):
            SubspaceConfig(**bad)
    with pytest.raises(ValueError, match="at most N"):
        SubspacePerturbation(SubspaceConfig(k=N + 1), net, reacher, targets, gen)
    with pytest.raises(ValueError, match='"identity" needs k = N'):
        SubspacePerturbation(SubspaceConfig(k=4, basis="identity"), net, reacher, targets, gen)
    exe = ExecutionRNN(SMALL_EXEC, generator=1, n_neurons=N, dtype=F64)
    one = OneRNN.from_networks(net, exe)
    with pytest.raises(ValueError, match="two-network model"):
        SubspacePerturbation(SubspaceConfig(k=4), one, Reacher(task64, one, arm64, E), targets, gen)
    with pytest.raises(ValueError, match="network='two-rnn'"):
        TrainingConfig.make("subspace", network="one-rnn")


def test_training_config_round_trips():
    cfg = TrainingConfig.make("subspace")
    assert cfg.method == "subspace"
    assert TrainingConfig.from_dict(cfg.to_dict()) == cfg
    changed = dataclasses.replace(cfg, learner=SubspaceConfig(k=4, estimator="forward"))
    assert TrainingConfig.from_dict(changed.to_dict()).learner.probes_per_target == 5


def test_single_step_node_perturbation_perturbs_only_the_last_step(task64, arm64, monkeypatch):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[:2]
    seen = {}
    original = np_module._perturbed_rollout

    def spy(reacher_, net_, targets_, noise):
        seen["noise"] = noise.clone()
        return original(reacher_, net_, targets_, noise)

    monkeypatch.setattr(np_module, "_perturbed_rollout", spy)
    cfg = dataclasses.replace(NodePerturbationConfig.single_step(), noise_draws=4)
    assert cfg.noise_steps == 1
    learner = NodePerturbation(cfg, net, reacher, targets, torch.Generator().manual_seed(0))
    learner.step(0.0)
    noise = seen["noise"][:, :8]  # the noisy episodes (the noise-free baseline follows)
    assert torch.count_nonzero(noise[:-1]) == 0
    assert bool((noise[-1] != 0).all())
    with pytest.raises(ValueError, match="noise_steps must be"):
        NodePerturbationConfig(noise_steps=0)


def test_switch_to_coordinate_differences_below_the_error(task64, arm64):
    net, reacher = _setup(task64, arm64)
    targets = task64.targets(dtype=F64)[[0, 4]]
    cfg = SubspaceConfig(k=3, pairs=2, h=1e-3, coordinate_below_mm=1e6)
    learner = SubspacePerturbation(cfg, net, reacher, targets, torch.Generator().manual_seed(0))
    assert learner.estimator == "reward"  # no error read yet
    assert learner.step(0.0)["episodes"] == 2 * (2 * 2 + 1)
    assert learner.estimator == "coordinate"
    assert learner.episodes_per_update == 2 * (2 * 3 + 1)
    assert learner.step(0.0)["episodes"] == 2 * (2 * 3 + 1)
    never = SubspaceConfig(k=3, pairs=2, h=1e-3, coordinate_below_mm=1e-9)
    other = SubspacePerturbation(never, net, reacher, targets, torch.Generator().manual_seed(0))
    other.step(0.0)
    assert other.estimator == "reward"
    with pytest.raises(ValueError, match="coordinate_below_mm must be"):
        SubspaceConfig(coordinate_below_mm=0.0)
